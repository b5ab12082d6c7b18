//! The shipped weights (`fixtures/models/trajectory-*`, run configs of schema 1 with the earlier `image_*` model
//! fields) load through `TrainedModel::load`, record the configs they ship with, and predict three modes on the
//! fixture scene; a model folder with an invalid config names its config file.

use std::path::PathBuf;

use dlp_data::token::AgentToken;
use dlp_data::{Dataset, Lot};
use raster::{Palette, RasterConfig, RenderMode, SpotTest};
use trajectory::train::TrainedModel;
use trajectory::{IntentHypothesis, MultimodalPredictor, TrajectoryConfig, Variant};

fn models() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/models"))
}

#[test]
fn shipped_models_load_and_predict_three_modes_on_the_fixture_scene() {
    let mut ds = Dataset::new();
    ds.load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001"))
        .expect("scene");
    let scene = &ds.scenes()[0];
    let lot = Lot::dlp();
    // Car 1 at frame 95: 9 history steps of 10 frames behind it.
    let frame = scene.frame_by_index(95).expect("frame");
    let car1: AgentToken = "9b1778d96e3db86af41585a94daab1b297a5920b".parse().expect("token");
    let inst = frame
        .instances
        .iter()
        .copied()
        .find(|&i| scene.instance(i).map(|x| x.agent == car1).unwrap_or(false))
        .expect("car 1 at frame 95");
    let pose = scene.instance(inst).expect("inst");
    let intents: Vec<IntentHypothesis> = [(5.0, 0.0, 0.5), (3.0, 4.0, 0.3), (3.0, -4.0, 0.2)]
        .iter()
        .map(|&(dx, dy, p)| IntentHypothesis {
            position_m: pose.coords_m + glam::DVec2::new(dx, dy),
            spot_id: None,
            probability: p,
        })
        .collect();
    for (name, variant) in [
        ("trajectory-full", Variant::Full),
        ("trajectory-no-intent", Variant::NoIntent),
        ("trajectory-no-image", Variant::NoImage),
    ] {
        let dir = models().join(name);
        let trained = TrainedModel::load(&dir).expect("load");
        let cfg = trained.config();
        assert_eq!(cfg.variant, variant);
        assert!(
            training::checkpoint::check_config(&dir.join("model.safetensors"), cfg).expect("read"),
            "{name} records no config"
        );
        let run = trained.run.as_ref().expect("shipped models carry their run config");
        assert_eq!(run.schema_version, trajectory::train::RUN_SCHEMA_VERSION);
        assert!(!run.split.test.is_empty(), "{name} holds test scenes out");
        let predictor = MultimodalPredictor::new(&trained.model, &lot).expect("predictor");
        let modes = predictor.predict(scene, inst, &intents).expect("predict");
        assert_eq!(modes.len(), 3);
        let total: f64 = modes.iter().map(|m| m.probability).sum();
        assert!((total - 1.0).abs() < 1e-12);
        for m in &modes {
            assert_eq!(m.body.len(), cfg.future_steps);
            assert!(m
                .world
                .iter()
                .all(|p| p.position_m.is_finite() && p.heading_rad.is_finite()));
        }
    }
}

/// The raster config the shipped weights were trained with, spelled out here so that an edit of the raster preset
/// that would change what they see fails: the shipped configs (schema 2, which spell it out) and the schema-1
/// config the shipped weights were first trained with (`tests/data/schema1_run_config.json`: four `image_*`
/// fields, the rest from the `trajectory` raster preset; the weights were fine-tuned from it) both read as it.
#[test]
fn the_shipped_configs_read_as_their_spelled_out_raster() {
    let schema1 = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/schema1_run_config.json");
    let configs = ["trajectory-full", "trajectory-no-intent", "trajectory-no-image"]
        .map(|v| (v.to_string(), models().join(v).join("config.json")));
    for (v, path) in configs.into_iter().chain([("schema 1".to_string(), schema1.into())]) {
        let text = std::fs::read_to_string(&path).expect("config");
        let run: serde_json::Value = serde_json::from_str(&text).expect("json");
        let spelled = run["model"].get("raster").is_some();
        assert_eq!(spelled, v != "schema 1", "{v}");
        assert_eq!(run["model"].get("image_size_px").is_some(), !spelled, "{v}");
        let cfg: TrajectoryConfig = serde_json::from_value(run["model"].clone()).expect("model config");
        let expected = RasterConfig {
            size_px: 64,
            resolution_m_per_px: 0.625,
            spot_margin_m: 0.3,
            spot_window_half_px: 8,
            tail_steps: 10,
            tail_stride: 10,
            spot_test: SpotTest::Geometric,
            mode: RenderMode::Fast,
            skip_agent_types: vec!["Pedestrian".into(), "Bicycle".into(), "Undefined".into()],
            palette: Palette::default(),
        };
        assert_eq!(cfg.raster, expected, "{v}");
    }
}

#[test]
fn a_model_folder_with_an_invalid_config_names_its_config_file() {
    let shipped = models().join("trajectory-full");
    let dir = tempfile::tempdir().expect("dir");
    std::fs::copy(shipped.join("model.safetensors"), dir.path().join("model.safetensors")).expect("copy");
    let text = std::fs::read_to_string(shipped.join("config.json")).expect("config");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    // A bare model config (a model folder), with a zero kernel.
    let mut model = v["model"].clone();
    TrainedModel::load(&shipped).expect("the shipped run loads");
    model["conv"]["blocks"][0]["kernel"] = serde_json::json!(0);
    std::fs::write(dir.path().join("config.json"), model.to_string()).expect("write");
    let err = match TrainedModel::load(dir.path()) {
        Ok(_) => panic!("a zero kernel was accepted"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("config.json") && err.contains("kernel"), "{err}");
    // A run config of a newer schema is refused, naming the file.
    let mut newer = v.clone();
    newer["schema_version"] = serde_json::json!(99);
    std::fs::write(dir.path().join("config.json"), newer.to_string()).expect("write");
    let err = match TrainedModel::load(dir.path()) {
        Ok(_) => panic!("a newer schema was accepted"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("config.json") && err.contains("99"), "{err}");
}
