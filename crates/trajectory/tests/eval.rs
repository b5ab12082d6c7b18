//! `trajectory::eval` on a generated scene with tiny untrained models: which predictors the report holds, its
//! shape, that it reads back as the same typed value from its JSON (the contract of `eval-trajectory --json`),
//! and the refusals of runs that do not fit together.

use dlp_data::token::InstanceToken;
use dlp_data::{Dataset, Lot, Scene};
use trajectory::eval::{evaluate, EvalRuns, ModeIntents, Predictor, TestSet, TrajectoryEval};
use trajectory::sample::{extract_subset, SampleConfig};
use trajectory::train::TrainedModel;
use trajectory::{Error, IntentHypothesis, IntentSource, TrajectoryConfig, TrajectoryModel, Variant};

/// Three points around the agent, most likely first.
struct AroundTheAgent;

impl IntentSource for AroundTheAgent {
    fn top_k(&self, scene: &Scene, inst: InstanceToken, k: usize) -> trajectory::Result<Vec<IntentHypothesis>> {
        let p = scene.instance(inst)?.coords_m;
        Ok([(5.0, 0.0, 0.5), (3.0, 4.0, 0.3), (3.0, -4.0, 0.2)]
            .iter()
            .take(k)
            .map(|&(dx, dy, probability)| IntentHypothesis {
                position_m: p + glam::DVec2::new(dx, dy),
                spot_id: None,
                probability,
            })
            .collect())
    }
}

fn untrained(variant: Variant, cfg: TrajectoryConfig) -> TrainedModel {
    let (varmap, model) = TrajectoryModel::fresh(&cfg.with_variant(variant)).expect("model");
    TrainedModel {
        dir: format!("untrained-{variant}").into(),
        run: None,
        varmap,
        model,
    }
}

#[test]
fn the_report_holds_every_predictor_and_reads_back_from_its_json() {
    let lot = Lot::dlp();
    let synth = dlp_synth::SynthConfig {
        duration_s: 45.0,
        ..dlp_synth::SynthConfig::with_seed(5)
    };
    let scene = dlp_synth::generate_scene(&synth, &lot, 1).expect("scene").scene;
    let name = scene.name().to_owned();
    let mut scenes = Dataset::new();
    scenes.insert(scene);
    let runs = EvalRuns::new(vec![
        untrained(Variant::Full, TrajectoryConfig::tiny()),
        untrained(Variant::NoImage, TrajectoryConfig::tiny()),
    ])
    .expect("runs");
    let samples =
        extract_subset(scenes.scenes(), &lot, runs.grid(), &SampleConfig::default(), Some(6), 1).expect("samples");
    assert_eq!(samples.len(), 6);
    let test = TestSet {
        names: vec![name.clone()],
        scenes,
        samples,
        skipped: Vec::new(),
    };
    let intents = ModeIntents {
        source: &AroundTheAgent,
        description: "three points around the agent".into(),
        ekf_temperature_m: 2.5,
    };
    let eval = evaluate(&runs, &test, &lot, Some(&intents), 3, 4).expect("evaluate");
    let r = &eval.report;
    assert_eq!((r.samples, r.k, r.test_scenes.clone()), (6, 3, vec![name]));
    let keys: Vec<String> = r.position_error_m.keys().map(Predictor::to_string).collect();
    assert_eq!(
        keys,
        [
            "full",
            "no_image",
            "ekf",
            "full_zeroed_intent",
            "full_zeroed_images",
            "full_teacher_forced",
            "no_image_teacher_forced"
        ]
    );
    let n = runs.grid().future_steps;
    for (p, v) in r.position_error_m.iter().chain(&r.heading_error_rad) {
        assert_eq!(v.len(), n, "{p}");
        assert!(v.iter().all(|e| e.is_finite() && *e >= 0.0), "{p}: {v:?}");
        assert_eq!(eval.per_step[p].position_error_m.len(), n);
    }
    let mm = r.multimodal_k3.as_ref().expect("a full model decodes k modes");
    assert_eq!((mm.model.agents, mm.ekf.agents), (6, 6));
    assert_eq!(mm.intents.temperature_m, 2.5);
    assert!(mm.model.argoverse.min_ade_m.is_finite() && mm.ekf.argoverse.min_fde_m.is_finite());
    // The JSON keeps the pipelines' key names and reads back as the same value.
    let json = serde_json::to_value(r).expect("json");
    for key in [
        "samples",
        "dt_s",
        "test_scenes",
        "heading_error_unwrapped_rad",
        "k",
        "runs",
    ] {
        assert!(json.get(key).is_some(), "{key}");
    }
    assert!(json["position_error_m"]["no_image"].is_array());
    assert!(json["multimodal_k3"]["model"]["minADE"].is_number());
    assert!(json["multimodal_k3"]["ekf"]["nuscenes"]["MR"].is_number());
    assert!(json["multimodal_k3"]["predict_ms"]["p50"].is_number());
    let back: TrajectoryEval = serde_json::from_value(json).expect("read back");
    assert_eq!(&back, r);

    // Without intents there are no k-mode figures, written as an empty object.
    let plain = evaluate(&runs, &test, &lot, None, 3, 4).expect("evaluate");
    assert_eq!(plain.report.multimodal_k3, None);
    assert_eq!(
        serde_json::to_value(&plain.report).expect("json")["multimodal_k3"],
        serde_json::json!({})
    );
}

#[test]
fn runs_that_do_not_fit_together_are_refused() {
    let tiny = TrajectoryConfig::tiny;
    let e = EvalRuns::new(vec![untrained(Variant::Full, tiny()), untrained(Variant::Full, tiny())]);
    assert!(matches!(e, Err(Error::Runs { .. })));
    let longer = TrajectoryConfig {
        future_steps: 6,
        ..tiny()
    };
    let e = EvalRuns::new(vec![
        untrained(Variant::Full, tiny()),
        untrained(Variant::NoImage, longer),
    ]);
    assert!(matches!(e, Err(Error::Runs { .. })));
    assert!(matches!(EvalRuns::new(Vec::new()), Err(Error::Runs { .. })));
}
