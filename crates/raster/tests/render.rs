//! Rendering behaviour on the fixture scene: goldens, orientation, every config field, candidates.

mod common;

use dlp_data::geometry::Pose;
use dlp_data::token::InstanceToken;
use dlp_data::{Lot, Scene};
use raster::{BevImage, Palette, RasterConfig, RenderMode, Renderer, SpotTest};

/// Agent 1 of FIX_0001 (the car that parks in spot 78) at frame `k`.
fn car1(scene: &Scene, k: usize) -> InstanceToken {
    let frame = scene.frame_by_index(k).expect("frame");
    *frame
        .instances
        .iter()
        .find(|&&t| {
            scene
                .instance(t)
                .expect("inst")
                .agent
                .to_string()
                .starts_with("9b1778d9")
        })
        .expect("agent 1 is in the frame")
}

/// Compares `img` (display orientation) with `fixtures/golden/raster/<name>.png`, or rewrites it when
/// `UPDATE_GOLDENS=1`.
fn check_golden(name: &str, img: &BevImage) {
    let path = common::golden_path(&format!("{name}.png"));
    let disp = img.to_display();
    if std::env::var("UPDATE_GOLDENS").is_ok_and(|v| v == "1") {
        std::fs::write(&path, disp.to_png().expect("encode")).expect("write golden");
        return;
    }
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e} (run with UPDATE_GOLDENS=1)", path.display()));
    let want = BevImage::from_png(&bytes).expect("decode golden");
    assert_eq!(
        (want.width(), want.height()),
        (disp.width(), disp.height()),
        "{name}: size"
    );
    let diff = want
        .as_raw()
        .chunks_exact(3)
        .zip(disp.as_raw().chunks_exact(3))
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(
        diff, 0,
        "{name}: {diff} pixels differ from the golden (UPDATE_GOLDENS=1 to accept)"
    );
}

#[test]
fn goldens() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    let inst = car1(scene, 50);
    let frame = scene.frame_by_index(50).expect("frame").token;
    let coarse = Renderer::new(&lot, RasterConfig::trajectory()).expect("renderer");
    check_golden("global_f050_r0.4", &coarse.global_frame(scene, frame).expect("frame"));
    check_golden("crop_f050_car1_trajectory", &coarse.crop(scene, inst).expect("crop"));
    let fast = Renderer::new(&lot, RasterConfig::intent()).expect("renderer");
    let crop = fast.crop(scene, inst).expect("crop");
    check_golden("crop_f050_car1_intent_fast", &crop);
    let free = fast.intent_candidates(scene, inst).expect("candidates");
    let first = free.spots.first().expect("a free spot in view").spot_id;
    check_golden(
        "crop_f050_car1_intent_candidate",
        &fast.paint_spot(&crop, first).expect("paint"),
    );
    let compat = Renderer::new(&lot, RasterConfig::toolkit()).expect("renderer");
    check_golden(
        "crop_f050_car1_toolkit_compat",
        &compat.crop(scene, inst).expect("crop"),
    );
}

#[test]
fn crop_centre_is_the_target_and_east_is_the_heading() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    for mode in [RenderMode::Fast, RenderMode::Compat] {
        for preset in [
            RasterConfig::intent(),
            RasterConfig::paper(),
            RasterConfig::trajectory(),
        ] {
            let cfg = RasterConfig {
                mode,
                tail_steps: 0,
                ..preset
            };
            let r = Renderer::new(&lot, cfg.clone()).expect("renderer");
            for k in [10, 30, 50] {
                let inst = car1(scene, k);
                let crop = r.crop(scene, inst).expect("crop");
                let s = cfg.size_px / 2;
                let ego = cfg.palette.ego;
                assert_eq!(crop.get(s, s), Some(ego), "{mode:?} {} frame {k}", cfg.size_px);
                // The car is 4.7 m long and 1.88 m wide: red reaches ±1.8 m along +col but not ±2.5 m along rows.
                let along = (1.8 / cfg.resolution_m_per_px) as u32;
                let across = (2.5 / cfg.resolution_m_per_px) as u32;
                assert_eq!(crop.get(s + along, s), Some(ego), "{mode:?} front");
                assert_eq!(crop.get(s - along, s), Some(ego), "{mode:?} rear");
                assert_ne!(crop.get(s, s + across), Some(ego), "{mode:?} left side");
                assert_ne!(crop.get(s, s - across), Some(ego), "{mode:?} right side");
                // The transform agrees: the car's front (2 m ahead in the world) is right of the centre.
                let i = scene.instance(inst).expect("inst");
                let ahead = Pose::new(i.coords_m, i.heading_rad)
                    .world_from_ego()
                    .transform_point2(glam::DVec2::new(2.0, 0.0));
                let p = crop.pixel_from_world().transform_point2(ahead);
                assert!((p.x - f64::from(s) - 2.0 / cfg.resolution_m_per_px).abs() < 1.5, "{p}");
                assert!((p.y - f64::from(s)).abs() < 1.5, "{p}");
            }
        }
    }
}

#[test]
fn a_crop_at_another_pose_moves_the_target() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    let r = Renderer::new(&lot, RasterConfig::intent()).expect("renderer");
    let inst = car1(scene, 50);
    let i = scene.instance(inst).expect("inst");
    // Centred 5 m behind the car, same heading: the car's centre is 50 px right of the crop centre.
    let center = Pose::new(i.coords_m - 5.0 * glam::DVec2::from_angle(i.heading_rad), i.heading_rad);
    let crop = r.crop_at(scene, inst, center).expect("crop_at");
    assert_eq!(crop.get(250, 200), Some(r.config().palette.ego));
    assert_ne!(crop.get(200, 200), Some(r.config().palette.ego));
}

fn outputs(lot: &Lot, scene: &Scene, cfg: &RasterConfig) -> Vec<BevImage> {
    let r = Renderer::new(lot, cfg.clone()).expect("renderer");
    let mut out = Vec::new();
    for k in [20, 50, 65, 75] {
        let inst = car1(scene, k);
        let crop = r.crop(scene, inst).expect("crop");
        out.push(r.paint_spot(&crop, 77).expect("paint"));
        out.push(crop);
        out.push(
            r.global_frame(scene, scene.frame_by_index(k).expect("frame").token)
                .expect("frame"),
        );
    }
    out
}

#[test]
fn every_config_field_changes_the_output() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    let base = RasterConfig::paper();
    let reference = outputs(&lot, scene, &base);
    let pal = base.palette;
    let variants: Vec<(&str, RasterConfig)> = vec![
        (
            "size_px",
            RasterConfig {
                size_px: 240,
                ..base.clone()
            },
        ),
        (
            "resolution_m_per_px",
            RasterConfig {
                resolution_m_per_px: 0.125,
                ..base.clone()
            },
        ),
        (
            "spot_margin_m",
            RasterConfig {
                spot_margin_m: 0.6,
                ..base.clone()
            },
        ),
        (
            "spot_window_half_px",
            RasterConfig {
                spot_window_half_px: 30,
                ..base.clone()
            },
        ),
        (
            "tail_steps",
            RasterConfig {
                tail_steps: 3,
                ..base.clone()
            },
        ),
        (
            "tail_stride",
            RasterConfig {
                tail_stride: 4,
                ..base.clone()
            },
        ),
        (
            "spot_test",
            RasterConfig {
                spot_test: SpotTest::Geometric,
                ..base.clone()
            },
        ),
        (
            "mode",
            RasterConfig {
                mode: RenderMode::Compat,
                ..base.clone()
            },
        ),
        (
            "skip_agent_types",
            RasterConfig {
                skip_agent_types: vec![],
                ..base.clone()
            },
        ),
        (
            "palette.background",
            RasterConfig {
                palette: Palette {
                    background: [9, 9, 9],
                    ..pal
                },
                ..base.clone()
            },
        ),
        (
            "palette.drivable",
            RasterConfig {
                palette: Palette {
                    drivable: [90, 90, 90],
                    ..pal
                },
                ..base.clone()
            },
        ),
        (
            "palette.spot",
            RasterConfig {
                palette: Palette {
                    spot: [0, 200, 0],
                    ..pal
                },
                ..base.clone()
            },
        ),
        (
            "palette.obstacle",
            RasterConfig {
                palette: Palette {
                    obstacle: [0, 0, 200],
                    ..pal
                },
                ..base.clone()
            },
        ),
        (
            "palette.agent",
            RasterConfig {
                palette: Palette {
                    agent: [200, 200, 0],
                    ..pal
                },
                ..base.clone()
            },
        ),
        (
            "palette.ego",
            RasterConfig {
                palette: Palette {
                    ego: [200, 0, 0],
                    ..pal
                },
                ..base.clone()
            },
        ),
        (
            "palette.candidate",
            RasterConfig {
                palette: Palette {
                    candidate: [1, 2, 3],
                    ..pal
                },
                ..base.clone()
            },
        ),
    ];
    // Every field of the serde schema is in the list.
    let fields = serde_json::to_value(&base).expect("json");
    let mut names: Vec<String> = Vec::new();
    for (k, v) in fields.as_object().expect("object") {
        match v.as_object() {
            Some(inner) => names.extend(inner.keys().map(|f| format!("{k}.{f}"))),
            None => names.push(k.clone()),
        }
    }
    for n in &names {
        assert!(
            variants.iter().any(|(v, _)| v == n),
            "config field {n} has no variant in this test"
        );
    }
    for (name, cfg) in variants {
        let out = outputs(&lot, scene, &cfg);
        assert_ne!(out, reference, "changing {name} changed nothing");
    }
}

#[test]
fn spot_tests_agree_on_clear_cases_and_differ_on_partial_overlap() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    let window = Renderer::new(&lot, RasterConfig::intent()).expect("renderer");
    let geo = Renderer::new(
        &lot,
        RasterConfig {
            spot_test: SpotTest::Geometric,
            ..RasterConfig::intent()
        },
    )
    .expect("r");
    let f0 = scene.frame_by_index(0).expect("frame").token;
    let free_w = window.free_spots(scene, f0).expect("free");
    let free_g = geo.free_spots(scene, f0).expect("free");
    // Obstacles in spots 77, 156, 46, the bus across area C, car 2 parked in 155: all occupied for both tests.
    for id in [46, 77, 155, 156] {
        assert!(!free_w.contains(&id) && !free_g.contains(&id), "spot {id}");
    }
    assert!(free_w.contains(&1) && free_g.contains(&1));
    // The geometric test also sees cars that touch a spot's edge, so it never finds more free spots here.
    assert!(free_g.len() <= free_w.len());
}

#[test]
fn intent_candidates_are_deterministic_and_inside_the_window() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    let r = Renderer::new(&lot, RasterConfig::intent()).expect("renderer");
    let inst = car1(scene, 30);
    let a = r.intent_candidates(scene, inst).expect("candidates");
    let b = r.intent_candidates(scene, inst).expect("candidates");
    assert_eq!(a, b);
    assert!(!a.spots.is_empty() && !a.lanes.is_empty(), "{a:?}");
    let l = r.config().sensing_limit_m();
    for s in &a.spots {
        assert!(s.ego_position_m.x.abs() < l && s.ego_position_m.y.abs() < l);
        assert!((s.distance_m - s.ego_position_m.length()).abs() < 1e-9);
        assert!((0.0..=std::f64::consts::PI).contains(&s.bearing_abs_rad));
    }
    assert!(a.spots.windows(2).all(|w| w[0].distance_m <= w[1].distance_m));
    // Spot 78, where car 1 is going, is free and in view at frame 30.
    assert!(
        a.spots.iter().any(|s| s.spot_id == 78),
        "{:?}",
        a.spots.iter().map(|s| s.spot_id).collect::<Vec<_>>()
    );
    for lane in &a.lanes {
        assert!(lane.ego_position_m.x.abs() < l && lane.ego_position_m.y.abs() < l);
        assert_eq!(lane.route.last(), Some(&lane.node));
        assert!(lane.route_length_m >= 0.0);
    }
    assert!(a
        .lanes
        .windows(2)
        .all(|w| w[0].steering_abs_rad <= w[1].steering_abs_rad));
}

#[test]
fn errors_not_panics() {
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    let r = Renderer::new(&lot, RasterConfig::intent()).expect("renderer");
    let crop = r.crop(scene, car1(scene, 10)).expect("crop");
    assert!(matches!(
        r.paint_spot(&crop, 9999),
        Err(raster::Error::UnknownSpot { id: 9999 })
    ));
    let inst = car1(scene, 10);
    let bad = Pose::new(glam::DVec2::new(f64::NAN, 1.0), 0.0);
    assert!(r.crop_at(scene, inst, bad).is_err());
    let prep = r
        .prepare(scene, scene.frame_by_index(11).expect("frame").token)
        .expect("prep");
    assert!(r.crop_prepared(scene, &prep, inst, None).is_err());
    assert!(Renderer::new(
        &lot,
        RasterConfig {
            resolution_m_per_px: 1e-5,
            ..RasterConfig::intent()
        }
    )
    .is_err());
    // A far-away pose gives an all-background crop, no panic.
    let far = r
        .crop_at(scene, inst, Pose::new(glam::DVec2::new(1e7, -1e7), 1.0))
        .expect("far crop");
    assert_eq!(far.count([0, 0, 0]), 400 * 400);
}
