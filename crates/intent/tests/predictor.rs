//! The predictor's distribution on a fixture scene.

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use dlp_data::dataset::load_scene;
use dlp_data::token::AgentToken;
use dlp_data::{LoadOptions, Lot, Scene};
use intent::{IntentConfig, IntentKind, IntentModel, IntentPredictor, IntentScorer};

/// The fixture scene FIX_0001 and its car 1 (incoming, parks in spot 78).
fn fix_0001_car1() -> anyhow::Result<(Scene, AgentToken)> {
    let prefix = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001");
    let (scene, _) = load_scene(std::path::Path::new(prefix), &LoadOptions::default())?;
    Ok((scene, "9b1778d96e3db86af41585a94daab1b297a5920b".parse()?))
}

#[test]
fn predictions_are_sorted_distributions_over_the_candidates() -> anyhow::Result<()> {
    let mut cfg = IntentConfig::preset("cpu")?;
    cfg.raster.size_px = 64;
    cfg.raster.resolution_m_per_px = 40.0 / 64.0;
    cfg.raster.spot_window_half_px = 2;
    let vm = VarMap::new();
    let model = IntentModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    training::init::init_uniform_fan_in(&vm, 1)?;
    let lot = Lot::dlp();
    let predictor = IntentPredictor::new(model, &lot)?;
    let (owned, car1) = fix_0001_car1()?;
    let scene = &owned;
    let p = predictor.predict_at(scene, 10, car1)?;
    let cands = predictor.renderer().intent_candidates(scene, p.instance)?;
    assert_eq!(p.logits.len(), cands.spots.len() + 1);
    let n_lanes = cands.lanes.len().max(1);
    assert_eq!(p.intents.len(), cands.spots.len() + n_lanes);
    let total: f64 = p.intents.iter().map(|i| i.probability).sum();
    assert!((total - 1.0).abs() < 1e-9, "{total}");
    assert!(p.intents.windows(2).all(|w| w[0].probability >= w[1].probability));
    for c in &cands.spots {
        let i = p
            .intents
            .iter()
            .find(|i| i.kind == IntentKind::Spot { id: c.spot_id })
            .ok_or_else(|| anyhow::anyhow!("spot {} missing", c.spot_id))?;
        assert_eq!(i.position_m, c.position_m);
        assert_eq!(i.ego_position_m, c.ego_position_m);
    }
    // The lane intents share the bypass mass in the arithmetic-sequence ratio.
    let lanes: Vec<f64> = cands
        .lanes
        .iter()
        .map(|l| {
            p.intents
                .iter()
                .find(|i| i.kind == IntentKind::Lane { node: l.node })
                .map_or(f64::NAN, |i| i.probability)
        })
        .collect();
    let w = intent::lane_weights(lanes.len());
    let bypass: f64 = lanes.iter().sum();
    for (p_lane, w) in lanes.iter().zip(&w) {
        assert!((p_lane - w * bypass).abs() < 1e-12);
    }
    // Shared scoring is what the predictor uses: it equals the from-scratch logits.
    let base = predictor.renderer().crop(scene, p.instance)?;
    let ids: Vec<u32> = cands.spots.iter().map(|s| s.spot_id).collect();
    let painted = predictor.renderer().candidate_images(&base, &ids)?;
    let v = intent::features::VehicleContext::new(scene, p.instance, &lot)?;
    let f = intent::features::group_features(predictor.table_i().expect("Table I").config(), &v, &lot, &cands.spots);
    let full = predictor
        .table_i()
        .expect("Table I")
        .score_group_full(&base, &painted, &f)?;
    for (a, b) in full.iter().zip(&p.logits) {
        assert!((a - b).abs() <= 1e-5);
    }
    // An agent absent from the frame is an error, not a panic.
    let ped_only: dlp_data::token::AgentToken = "fadd90175cf509779baf5395b9118fed4da59b5d".parse()?;
    assert!(predictor.predict_at(scene, 0, ped_only).is_err());
    assert!(predictor.predict_at(scene, 10_000, car1).is_err());
    Ok(())
}

#[test]
fn reference_features_are_computed() -> anyhow::Result<()> {
    let lot = Lot::dlp();
    let (owned, _) = fix_0001_car1()?;
    let scene = &owned;
    let cfg = IntentConfig::preset("reference")?;
    let renderer = raster::Renderer::new(&lot, cfg.raster.clone())?;
    let inst = scene
        .frame_by_index(10)
        .ok_or_else(|| anyhow::anyhow!("frame"))?
        .instances[0];
    let cands = renderer.intent_candidates(scene, inst)?;
    let spot = cands.spots.first().ok_or_else(|| anyhow::anyhow!("no spot"))?;
    let v = intent::features::VehicleContext::new(scene, inst, &lot)?;
    let raw = intent::features::spot_features_raw(cfg.features, &v, &lot, spot);
    assert_eq!(raw.len(), 5);
    assert!((-1.0..=1.0).contains(&raw[0]), "cosine {}", raw[0]);
    // The route is at least the straight-line distance.
    assert!(raw[1] >= spot.distance_m - 1e-9, "{} < {}", raw[1], spot.distance_m);
    let i = scene.instance(inst)?;
    assert_eq!(raw[2], i.speed_mps);
    // 0.4 s after the scene's start (frame 10), the car has been in the scene for 0.4 s.
    assert!((raw[4] - 0.4 / 60.0).abs() < 1e-9, "{}", raw[4]);
    let by = intent::features::bypass_features_raw(cfg.features, &v);
    assert_eq!(&by[..2], &[0.0, 0.0]);
    assert_eq!(&by[2..], &raw[2..]);
    Ok(())
}

#[test]
fn the_shipped_model_loads_whatever_its_kind_and_predicts_a_distribution() -> anyhow::Result<()> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/models/intent");
    let scorer = intent::IntentScorer::load(&training::run_dir::RunDir::new(dir))?;
    let lot = Lot::dlp();
    let predictor = IntentPredictor::new(scorer, &lot)?;
    let (scene, car1) = fix_0001_car1()?;
    for frame in [5, 20, 40] {
        let p = predictor.predict_at(&scene, frame, car1)?;
        let total: f64 = p.intents.iter().map(|i| i.probability).sum();
        assert!((total - 1.0).abs() < 1e-9, "frame {frame}: {total}");
        assert!(p.logits.iter().all(|x| x.is_finite()));
        assert!(p.intents.windows(2).all(|w| w[0].probability >= w[1].probability));
    }
    Ok(())
}

/// Table I's CNN trained by this pipeline (kept beside the shipped model as the paper's model; trained on scenes
/// of an earlier simulator): with trained batch-norm statistics, shared scoring equals scoring from scratch.
#[test]
fn table_i_trained_weights_load_and_score_consistently() -> anyhow::Result<()> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/models/intent-table-i");
    let intent::train::TrainedIntent { run, model, .. } =
        intent::train::TrainedIntent::load(std::path::Path::new(dir))?;
    let cfg = run.model;
    let lot = Lot::dlp();
    let predictor = IntentPredictor::new(model, &lot)?;
    let (owned, car1) = fix_0001_car1()?;
    let scene = &owned;
    let p = predictor.predict_at(scene, 20, car1)?;
    let total: f64 = p.intents.iter().map(|i| i.probability).sum();
    assert!((total - 1.0).abs() < 1e-9 && p.logits.iter().all(|x| x.is_finite()));
    // With trained batch-norm statistics, shared scoring still equals scoring from scratch.
    let cands = predictor.renderer().intent_candidates(scene, p.instance)?;
    let base = predictor.renderer().crop(scene, p.instance)?;
    let ids: Vec<u32> = cands.spots.iter().map(|s| s.spot_id).collect();
    let painted = predictor.renderer().candidate_images(&base, &ids)?;
    let v = intent::features::VehicleContext::new(scene, p.instance, &lot)?;
    let f = intent::features::group_features(&cfg, &v, &lot, &cands.spots);
    let full = predictor
        .table_i()
        .expect("Table I")
        .score_group_full(&base, &painted, &f)?;
    assert_eq!(full.len(), p.logits.len());
    for (a, b) in full.iter().zip(&p.logits) {
        assert!((a - b).abs() <= 1e-5, "{a} vs {b}");
    }
    Ok(())
}

#[test]
fn the_dense_model_predicts_what_its_evaluation_scores() -> anyhow::Result<()> {
    use intent::dense::{dense_group, group_logits, DenseBatch, DenseConfig, DenseModel};
    let cfg = DenseConfig::preset("dense-tiny")?;
    let vm = VarMap::new();
    let model = DenseModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    training::init::init_uniform_fan_in(&vm, 3)?;
    let baseline = intent::train::BaselineSettings::default();
    let stride = intent::dataset::SampleConfig::default().stride_frames;
    let lot = Lot::dlp();
    let predictor = IntentPredictor::new(
        intent::DenseScorer {
            model,
            baseline: baseline.clone(),
            stride_frames: stride,
        },
        &lot,
    )?;
    assert!(predictor.table_i().is_none());
    let (scene, car1) = fix_0001_car1()?;
    let p = predictor.predict_at(&scene, 20, car1)?;
    let total: f64 = p.intents.iter().map(|i| i.probability).sum();
    assert!((total - 1.0).abs() < 1e-9, "{total}");
    assert!(p.intents.windows(2).all(|w| w[0].probability >= w[1].probability));
    // The same group as the evaluation builds it (its sample at that frame) scores the same logits.
    let samples = intent::dataset::scene_samples(0, &scene, predictor.renderer(), &Default::default())?;
    let s = samples
        .iter()
        .find(|s| s.instance == p.instance)
        .expect("the vehicle's group at frame 20");
    let IntentScorer::Dense(d) = predictor.scorer() else {
        anyhow::bail!("a dense predictor");
    };
    let g = dense_group(&cfg, &scene, predictor.renderer(), s, &baseline, stride)?;
    let b = DenseBatch::new(std::slice::from_ref(&g), &cfg, &Device::Cpu)?;
    let out = d.model.forward_batch(&b, false)?;
    let logits: Vec<f32> = group_logits(&out, &b.spots, &b.labels)?.0.to_vec1()?;
    assert_eq!(logits, p.logits);
    // A vehicle with no free spot in view (which no training group has) is scored on the bypass alone.
    let alone = intent::dataset::Sample {
        spots: Vec::new(),
        label: 0,
        ..s.clone()
    };
    let g = dense_group(&cfg, &scene, predictor.renderer(), &alone, &baseline, stride)?;
    assert!(g.pixels.is_empty() && g.spot_features.is_empty());
    assert_eq!(d.model.score_groups(std::slice::from_ref(&g))?[0].len(), 1);
    Ok(())
}
