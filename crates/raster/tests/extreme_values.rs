//! Pixel arithmetic on extreme but accepted inputs: crop centres far off the lot, lots at the edge of the pixel
//! range, and lots beyond it (refused with a typed error). Nothing here may panic with overflow.

mod common;

use std::path::Path;

use dlp_data::geometry::Pose;
use dlp_data::{Lot, Scene, MAX_ABS_COORD_M};
use glam::DVec2;
use raster::{global_pixel, Error, RasterConfig, RenderMode, Renderer};

/// The first instance of the middle frame.
fn some_instance(scene: &Scene) -> dlp_data::token::InstanceToken {
    let frame = scene.frame_by_index(scene.frames().len() / 2).expect("frame");
    *frame.instances.first().expect("the frame has instances")
}

/// A lot with one spot and one waypoint near `(MAX_ABS_COORD_M, MAX_ABS_COORD_M)`, on a tiny map.
fn far_lot(map_size_m: f64) -> Lot {
    let (a, b) = (MAX_ABS_COORD_M - 10.0, MAX_ABS_COORD_M);
    let text = format!(
        "MAP_SIZE: {{'x': {map_size_m}, 'y': {map_size_m}}}\n\
         PARKING_AREAS: {{'Z': {{'bounds': [[{a}, {b}], [{b}, {b}], [{b}, {a}], [{a}, {a}]], \
         'areas': [{{'shape': [1, 1], 'coords': null}}]}}}}\n\
         WAYPOINTS: {{'W': {{'bounds': [[{a}, {a}], [{a}, {a}]], 'nums': 1}}}}\n"
    );
    Lot::from_yaml_str(&text, Path::new("far.yml")).expect("the far lot is within the lot limits")
}

#[test]
fn global_pixel_saturates() {
    assert_eq!(global_pixel(DVec2::new(12.34, -0.05), 0.1), [123, 0]);
    assert_eq!(global_pixel(DVec2::new(1e12, -1e12), 0.1), [i32::MAX, i32::MIN]);
    assert_eq!(global_pixel(DVec2::new(f64::NAN, f64::INFINITY), 0.1), [0, i32::MAX]);
    assert_eq!(
        global_pixel(DVec2::new(1.0, 1.0), f64::MIN_POSITIVE),
        [i32::MAX, i32::MAX]
    );
}

#[test]
fn crops_centred_far_off_the_lot_are_background() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    let inst = some_instance(scene);
    let far = [
        (1e12, 1e12),
        (-1e12, -1e12),
        (1e300, -1e300),
        (-MAX_ABS_COORD_M, MAX_ABS_COORD_M),
        (f64::MAX, f64::MIN),
    ];
    for cfg in [RasterConfig::paper(), RasterConfig::toolkit()] {
        let mode = cfg.mode;
        let n = cfg.size_px as usize;
        let bg = cfg.palette.background;
        let candidate = cfg.palette.candidate;
        let r = Renderer::new(&lot, cfg).expect("renderer");
        for &(x, y) in &far {
            for heading in [0.0, 1.0, 1e300] {
                let center = Pose::new(DVec2::new(x, y), heading);
                let img = r
                    .crop_at(scene, inst, center)
                    .unwrap_or_else(|e| panic!("{mode:?} at {center:?}: {e}"));
                assert_eq!(img.count(bg), n * n, "{mode:?} at {center:?}");
                let painted = r.paint_spot(&img, 1).expect("spot 1 exists");
                assert_eq!(painted.count(candidate), 0, "{mode:?} at {center:?}");
            }
        }
        let global = r
            .global_frame(scene, scene.frame_by_index(0).expect("frame").token)
            .expect("frame");
        let far_center = Some(Pose::new(DVec2::new(-1e12, 1e12), 0.5));
        let img = r
            .crop_compat_from_frame(&global, scene, inst, far_center)
            .expect("far crop");
        assert_eq!(img.count(bg), n * n);
        let nan = Some(Pose::new(DVec2::new(f64::NAN, 0.0), 0.0));
        assert!(matches!(
            r.crop_compat_from_frame(&global, scene, inst, nan),
            Err(Error::NonFinite { .. })
        ));
    }
}

#[test]
fn lots_beyond_the_pixel_range_are_refused() {
    // 0.5 m map at 16 384 px a side: 3.05e-5 m/px, so the spot at 100 km would be 3.3e9 px, past i32.
    let lot = far_lot(0.5);
    let cfg = RasterConfig {
        resolution_m_per_px: 0.5 / 16_384.0,
        ..RasterConfig::paper()
    };
    match Renderer::new(&lot, cfg) {
        Err(Error::InvalidConfig { field, reason }) => {
            assert_eq!(field, "resolution_m_per_px");
            assert!(reason.contains("2^28"), "{reason}");
        }
        other => panic!("expected InvalidConfig, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn lots_at_the_edge_of_the_pixel_range_render() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let inst = some_instance(scene);
    let frame = scene.instance(inst).expect("instance").frame;
    // The spot's far corner at 99% of 2^28 px; the 0.05 m map gives a 133 px canvas.
    let res = MAX_ABS_COORD_M / (0.99 * f64::from(1u32 << 28));
    let lot = far_lot(0.05);
    let spot_center = lot.spot(1).expect("one spot").center();
    for mode in [RenderMode::Fast, RenderMode::Compat] {
        let cfg = RasterConfig {
            resolution_m_per_px: res,
            mode,
            ..RasterConfig::paper()
        };
        let spot = cfg.palette.spot;
        let r = Renderer::new(&lot, cfg).expect("the lot is within the pixel range");
        assert_eq!(r.free_spots(scene, frame).expect("free spots"), vec![1]);
        r.global_frame(scene, frame).expect("global frame");
        let img = r
            .crop_at(scene, inst, Pose::new(spot_center, 0.3))
            .expect("crop at the spot");
        if mode == RenderMode::Fast {
            // The crop (±3.8 cm around the spot centre) lies inside the free spot.
            assert_eq!(img.count(spot), img.width() as usize * img.height() as usize);
        }
    }
}
