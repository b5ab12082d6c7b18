//! The fast paths (shapes culled to the crop, chain walks by position, buffers reused) give exactly the pictures
//! and candidates of the full-frame paths, in busy synthetic frames with long tails.

use dlp_data::geometry::Pose;
use dlp_data::synthetic::random_walk_scene;
use dlp_data::{Lot, Scene};
use raster::{BevImage, RasterConfig, Renderer, SpotTest};

fn configs() -> Vec<(&'static str, RasterConfig)> {
    vec![
        ("intent", RasterConfig::intent()),
        ("trajectory", RasterConfig::trajectory()),
        (
            "paper_geometric",
            RasterConfig {
                spot_test: SpotTest::Geometric,
                ..RasterConfig::paper()
            },
        ),
        (
            "intent_long_tails",
            RasterConfig {
                tail_steps: 12,
                tail_stride: 25,
                ..RasterConfig::intent()
            },
        ),
    ]
}

fn busy() -> Scene {
    random_walk_scene("CULL", 400, 160, 30, 11).expect("scene")
}

/// The free spots whose inset rectangle lies inside the window, computed on the whole frame.
fn reference_spots(r: &Renderer<'_>, scene: &Scene, inst: dlp_data::token::InstanceToken) -> Vec<u32> {
    let i = scene.instance(inst).expect("inst");
    let pose = Pose::new(i.coords_m, i.heading_rad);
    let l = r.config().sensing_limit_m();
    let ego = pose.ego_from_world();
    let mut ids: Vec<u32> = r
        .free_spots(scene, i.frame)
        .expect("free")
        .into_iter()
        .filter(|&id| {
            let q = r.lot().spot(id).expect("spot").inset(r.config().spot_margin_m);
            q.iter().all(|&p| {
                let e = ego.transform_point2(p);
                e.x.abs() < l && e.y.abs() < l
            })
        })
        .collect();
    ids.sort_unstable();
    ids
}

#[test]
fn culled_crops_and_candidates_equal_the_full_frame_ones() {
    let scene = busy();
    let lot = Lot::dlp();
    let mut reused = BevImage::default();
    let mut checked = 0;
    for (name, cfg) in configs() {
        let r = Renderer::new(&lot, cfg).expect("renderer");
        for k in [30, 200, 390] {
            let frame = scene.frame_by_index(k).expect("frame");
            let prep = r.prepare(&scene, frame.token).expect("prep");
            for &inst in frame.instances.iter().step_by(9) {
                let full = r.crop_prepared(&scene, &prep, inst, None).expect("full");
                let culled = r.crop(&scene, inst).expect("culled");
                assert_eq!(culled, full, "{name} frame {k} {inst}");
                r.crop_into(&scene, inst, &mut reused).expect("into");
                assert_eq!(reused, full, "{name} frame {k} {inst} (reused buffer)");
                let i = scene.instance(inst).expect("inst");
                let off = Pose::new(i.coords_m + glam::DVec2::new(6.5, -4.25), i.heading_rad + 0.7);
                let full = r.crop_prepared(&scene, &prep, inst, Some(off)).expect("full");
                assert_eq!(r.crop_at(&scene, inst, off).expect("culled"), full, "{name} {k} offset");
                r.crop_at_into(&scene, inst, off, &mut reused).expect("into");
                assert_eq!(reused, full);
                let mut got: Vec<u32> = r
                    .intent_candidates(&scene, inst)
                    .expect("candidates")
                    .spots
                    .iter()
                    .map(|s| s.spot_id)
                    .collect();
                got.sort_unstable();
                assert_eq!(
                    got,
                    reference_spots(&r, &scene, inst),
                    "{name} frame {k} {inst} candidates"
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 40, "{checked}");
}

#[test]
fn into_variants_equal_the_allocating_ones() {
    let scene = busy();
    let lot = Lot::dlp();
    let r = Renderer::new(&lot, RasterConfig::trajectory()).expect("renderer");
    let frame = scene.frame_by_index(200).expect("frame");
    // A reused image of another size is reshaped.
    let mut out = BevImage::filled(3, 5, [1, 2, 3], glam::DAffine2::IDENTITY);
    r.global_frame_into(&scene, frame.token, &mut out).expect("into");
    assert_eq!(out, r.global_frame(&scene, frame.token).expect("frame"));
    let prep = r.prepare(&scene, frame.token).expect("prep");
    r.global_frame_prepared_into(&prep, &mut out);
    assert_eq!(out, r.global_frame_prepared(&prep));
    let inst = frame.instances[0];
    let crop = r.crop(&scene, inst).expect("crop");
    let mut out = BevImage::default();
    r.crop_prepared_into(&scene, &prep, inst, None, &mut out).expect("into");
    assert_eq!(out, crop);
    let ids: Vec<u32> = lot.spots().iter().take(7).map(|s| s.id).collect();
    let want = r.candidate_images(&crop, &ids).expect("images");
    assert_eq!(want.len(), 7);
    for start in [0, 3, 7, 12] {
        let mut bufs = vec![BevImage::filled(2, 2, [9, 9, 9], glam::DAffine2::IDENTITY); start];
        r.candidate_images_into(&crop, &ids, &mut bufs).expect("into");
        assert_eq!(bufs, want, "starting from {start} buffers");
    }
    let mut bufs = Vec::new();
    assert!(r.candidate_images_into(&crop, &[1, 99_999], &mut bufs).is_err());
}
