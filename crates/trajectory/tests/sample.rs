//! Samples from the bundled fixture scene: grid, body frame, ground-truth intent, history images in the t = 0
//! window, batches.

use candle_core::Device;
use dlp_data::{Dataset, Lot, Scene};
use raster::Renderer;
use trajectory::sample::{extract_samples, make_batch, render_history, SampleConfig};
use trajectory::TrajectoryConfig;

fn fixture() -> Dataset {
    let prefix = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001");
    let mut ds = Dataset::new();
    ds.load(prefix).expect("load");
    ds
}

fn sample_config() -> SampleConfig {
    SampleConfig {
        every_frames: 5,
        ..SampleConfig::default()
    }
}

#[test]
fn samples_are_in_the_body_frame_at_t0_with_the_ground_truth_intent() {
    let ds = fixture();
    let scene: &Scene = &ds.scenes()[0];
    let lot = Lot::dlp();
    let cfg = TrajectoryConfig::tiny();
    let samples = extract_samples(scene, 0, &lot, &cfg, &sample_config()).expect("samples");
    assert!(!samples.is_empty());
    let car1: dlp_data::token::AgentToken = "9b1778d96e3db86af41585a94daab1b297a5920b".parse().expect("hex");
    let mut car1_samples = 0;
    for s in &samples {
        let inst = scene.instance(s.instance).expect("inst");
        let agent = scene.agent(inst.agent).expect("agent");
        assert!(matches!(
            agent.agent_type,
            dlp_data::types::AgentType::Car | dlp_data::types::AgentType::MediumVehicle
        ));
        assert_eq!(s.history.len(), cfg.history_steps);
        assert_eq!(s.future.len(), cfg.future_steps);
        assert_eq!(*s.history.last().expect("t0"), [0.0, 0.0, 0.0]);
        assert_eq!(*s.history_instances.last().expect("t0"), s.instance);
        // The last future pose, back in the world, is the instance `N * stride` frames later.
        let later = scene
            .walk_future(s.instance)
            .expect("walk")
            .nth(cfg.future_steps * cfg.stride_frames)
            .expect("later")
            .1;
        let world = s.future_world();
        let last = world.last().expect("last");
        assert!((last.position_m - later.coords_m).length() < 1e-4);
        assert!(dlp_data::wrap_angle(last.heading_rad - later.heading_rad).abs() < 1e-5);
        if inst.agent == car1 {
            car1_samples += 1;
            // Car 1 parks nose-in into spot 78, inside the sensing window throughout.
            assert_eq!(s.intent.spot_id, Some(78), "{:?}", s.intent);
            let c = lot.spots().iter().find(|p| p.id == 78).expect("spot").center();
            assert!((s.intent.position_m - c).length() < 1e-9);
        }
    }
    assert!(car1_samples > 0);
    // A standing-still filter: every sample moves at least the minimum displacement over the horizon.
    for s in &samples {
        let l = s.future.last().expect("last");
        assert!(l[0].hypot(l[1]) >= 1.0);
    }
}

#[test]
fn history_images_use_the_t0_window_and_batches_have_the_model_shapes() {
    let ds = fixture();
    let scene: &Scene = &ds.scenes()[0];
    let lot = Lot::dlp();
    let cfg = TrajectoryConfig {
        paint_intent_spot: true,
        ..TrajectoryConfig::tiny()
    };
    let renderer = Renderer::new(&lot, cfg.raster_config()).expect("renderer");
    let samples = extract_samples(scene, 0, &lot, &cfg, &sample_config()).expect("samples");
    let fast = samples
        .iter()
        .find(|s| s.history[0][0] < -3.0)
        .expect("a sample that moved > 3 m over its history");
    let mut imgs = Vec::new();
    render_history(&renderer, scene, fast, None, &mut imgs).expect("render");
    assert_eq!(imgs.len(), cfg.history_steps);
    let ego = renderer.config().palette.ego;
    let c = cfg.raster.size_px / 2;
    // At t = 0 the agent sits at the centre; in the oldest image it is drawn behind it (-x in the body frame).
    assert_eq!(imgs.last().expect("t0").get(c, c), Some(ego));
    let old = &imgs[0];
    assert_ne!(old.get(c, c), Some(ego));
    assert!(old.count(ego) > 0);
    let p = old.pixel_from_ego().transform_point2(glam::DVec2::new(
        f64::from(fast.history[0][0]),
        f64::from(fast.history[0][1]),
    ));
    assert_eq!(old.get(p.x as u32, p.y as u32), Some(ego), "ego drawn at its past pose");

    let spot_sample = samples
        .iter()
        .find(|s| s.intent.spot_id.is_some())
        .expect("spot intent");
    let refs = [spot_sample, fast];
    let scenes = [scene];
    let batch = make_batch(&cfg, Some(&renderer), &scenes, &refs, &Device::Cpu).expect("batch");
    let s = cfg.image_size_px();
    assert_eq!(
        batch.input.images.as_ref().expect("images").dims(),
        &[2, cfg.history_steps, 3, s, s]
    );
    assert_eq!(batch.input.history.dims(), &[2, cfg.history_steps, 3]);
    assert_eq!(batch.future.dims(), &[2, cfg.future_steps, 3]);
    let ib = spot_sample.intent_body();
    assert_eq!(batch.input.intent.to_vec2::<f32>().expect("v")[0], ib.to_vec());
    // The ground-truth spot is painted in training batches when the config asks for it.
    let mut painted = Vec::new();
    render_history(&renderer, scene, spot_sample, spot_sample.intent.spot_id, &mut painted).expect("paint");
    assert!(painted[0].count(renderer.config().palette.candidate) > 0);
    // No renderer for an image model is a typed error, not a panic.
    assert!(make_batch(&cfg, None, &scenes, &refs, &Device::Cpu).is_err());
    assert!(make_batch(&cfg, Some(&renderer), &scenes, &[], &Device::Cpu).is_err());
}

#[test]
fn the_geometric_spot_test_keeps_free_spots_at_coarse_resolutions() {
    let ds = fixture();
    let scene: &Scene = &ds.scenes()[0];
    let lot = Lot::dlp();
    let samples = extract_samples(scene, 0, &lot, &TrajectoryConfig::tiny(), &sample_config()).expect("samples");
    let s = samples.first().expect("a sample");
    let green = |spot_test| {
        let mut cfg = TrajectoryConfig::tiny();
        cfg.raster.spot_test = spot_test;
        let renderer = Renderer::new(&lot, cfg.raster_config()).expect("renderer");
        let mut imgs = Vec::new();
        render_history(&renderer, scene, s, None, &mut imgs).expect("render");
        imgs[imgs.len() - 1].count(renderer.config().palette.spot)
    };
    // The toolkit's 8-pixel occupancy window is 20 m at the tiny preset's 1.25 m/px (10 m at the small preset's
    // 0.625): it marks every spot near a parked car taken.
    assert!(green(raster::SpotTest::Geometric) > green(raster::SpotTest::OccupancyWindow));
}
