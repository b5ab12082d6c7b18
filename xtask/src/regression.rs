//! The shipped weights' figures on a fixed generated scene, checked against `fixtures/models/regression.json`:
//! a re-shipped model (or a change in the code around it) that does worse than the recorded figures by more than
//! the stated tolerance fails the test. After re-shipping weights on purpose, print the new figures with
//! `cargo test -p xtask shipped_weights -- --nocapture` and update the file.

use std::path::Path;

use anyhow::Context;
use candle_core::Device;
use dlp_data::{Lot, Scene};
use metrics::TrajectoryErrors;
use raster::Renderer;
use serde::{Deserialize, Serialize};
use trajectory::sample::{extract_samples, make_batch, SampleConfig};

/// The recorded figures and their tolerances.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Regression {
    /// dlp-synth seed of the scene.
    seed: u64,
    /// Its length, s.
    duration_s: f64,
    /// Its arrivals per minute.
    arrivals_per_min: f64,
    /// The intent CNN's top-3 accuracy on the scene (eval-intent), and how much lower it may go.
    intent_top3: f64,
    intent_top3_tolerance: f64,
    /// The full trajectory model's mean position error at the last step with the ground-truth intent, m, and how
    /// much higher it may go.
    trajectory_full_final_error_m: f64,
    trajectory_full_final_error_tolerance_m: f64,
}

/// The scene of `r`, written as DLP files under `dir` (named `REG_0001`, never a training scene's name).
fn scene(r: &Regression, dir: &Path) -> anyhow::Result<Scene> {
    let cfg = dlp_synth::SynthConfig {
        duration_s: r.duration_s,
        arrivals_per_min: r.arrivals_per_min,
        name_prefix: "REG".into(),
        ..dlp_synth::SynthConfig::with_seed(r.seed)
    };
    let out = dlp_synth::generate_scene(&cfg, &Lot::dlp(), 1)?;
    std::fs::create_dir_all(dir)?;
    out.scene.save_json(dir.join(&out.stats.name))?;
    Ok(out.scene)
}

/// (intent top-3, full model's final-step error, the whole intent evaluation) of the shipped weights on the scene
/// of `r`.
pub(crate) fn measure(r: &Regression, dir: &Path) -> anyhow::Result<(f64, f64, intent::eval::IntentEval)> {
    let root = crate::workspace_root();
    let scene = scene(r, &dir.join("scene"))?;
    let run = intent::TrainedRun::load(&root.join("fixtures/models/intent"))?;
    let scene_dir = dir.join("scene");
    let test = run.held_out(&scene_dir, &dlp_data::scene_names(&scene_dir)?)?.test;
    let v = run.evaluate_dir(&scene_dir, test, &Lot::dlp(), None)?.figures;
    let top3 = *v.models.cnn.get(2).context("eval-intent top-3")?;

    let trained = trajectory::train::TrainedModel::load(&root.join("fixtures/models/trajectory-full"))?;
    let (cfg, model) = (trained.config().clone(), trained.model);
    let lot = Lot::dlp();
    let renderer = if cfg.uses_images() {
        Some(Renderer::new(&lot, cfg.raster_config())?)
    } else {
        None
    };
    let samples = extract_samples(
        &scene,
        0,
        &lot,
        &cfg,
        &SampleConfig {
            every_frames: 25,
            ..SampleConfig::default()
        },
    )?;
    anyhow::ensure!(!samples.is_empty(), "the regression scene has no trajectory samples");
    let mut errors = TrajectoryErrors::new(cfg.future_steps);
    for chunk in samples.chunks(32) {
        let refs: Vec<_> = chunk.iter().collect();
        let batch = make_batch(&cfg, renderer.as_ref(), &[&scene], &refs, &Device::Cpu)?;
        let pred = model.predict_batch(&batch.input)?.to_vec3::<f32>()?;
        let truth = batch.future.to_vec3::<f32>()?;
        for (p, t) in pred.iter().zip(&truth) {
            let f = |v: &Vec<Vec<f32>>| {
                v.iter()
                    .map(|q| [f64::from(q[0]), f64::from(q[1]), f64::from(q[2])])
                    .collect::<Vec<_>>()
            };
            errors.push(&f(p), &f(t))?;
        }
    }
    let last = errors
        .summary()
        .position_error_m
        .last()
        .map(|m| m.mean)
        .context("no steps")?;
    Ok((top3, last, v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_weights_record_the_configs_they_ship_with() -> anyhow::Result<()> {
        let models = crate::workspace_root().join("fixtures/models");
        let run = intent::TrainedRun::load(&models.join("intent"))?;
        let weights = models.join("intent/model.safetensors");
        assert!(run.weights_record_config(&weights)?, "intent records no config");
        for v in ["trajectory-full", "trajectory-no-intent", "trajectory-no-image"] {
            let cfg = trajectory::train::TrainedModel::load(&models.join(v))?.config().clone();
            let weights = models.join(v).join("model.safetensors");
            assert!(
                training::checkpoint::check_config(&weights, &cfg)?,
                "{v} records no config"
            );
        }
        Ok(())
    }

    #[test]
    fn shipped_weights_do_not_regress_on_the_fixed_scene() -> anyhow::Result<()> {
        let root = crate::workspace_root();
        let path = root.join("fixtures/models/regression.json");
        let r: Regression = serde_json::from_str(&std::fs::read_to_string(&path)?)?;
        let dir = std::env::temp_dir().join(format!("xtask-regression-{}", std::process::id()));
        let (top3, final_err, intent) = measure(&r, &dir)?;
        // The intent evaluation splits its groups by label: spot-labelled plus bypass-labelled are all of them,
        // and the always-bypass floor is the bypass share.
        let (n, bypass) = (intent.samples, intent.bypass_labels);
        assert_eq!(intent.spot_labelled.samples, n - bypass);
        assert!((intent.always_bypass_top1 - bypass as f64 / n as f64).abs() < 1e-12);
        let spot_top = |k: usize| intent.spot_labelled.cnn[k].expect("spot top-k");
        assert!(spot_top(0) <= spot_top(2) && spot_top(2) <= spot_top(4), "{intent:?}");
        println!("intent top-3 {top3:.4}, trajectory-full e_p(last) {final_err:.4} m");
        assert!(
            top3 >= r.intent_top3 - r.intent_top3_tolerance,
            "intent top-3 {top3} < recorded {} - {}",
            r.intent_top3,
            r.intent_top3_tolerance
        );
        assert!(
            final_err <= r.trajectory_full_final_error_m + r.trajectory_full_final_error_tolerance_m,
            "trajectory final error {final_err} > recorded {} + {}",
            r.trajectory_full_final_error_m,
            r.trajectory_full_final_error_tolerance_m
        );
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}

#[cfg(test)]
mod held_out {
    use super::*;

    /// The shipped runs record what their training and validation scenes were, so freshly generated scenes of
    /// another seed are evaluated even where their names (`SYN_0001`, ...) are those of training scenes.
    #[test]
    fn fresh_scenes_under_training_scene_names_are_test_scenes_of_the_shipped_runs() -> anyhow::Result<()> {
        let models = crate::workspace_root().join("fixtures/models");
        let dir = tempfile::tempdir()?;
        let cfg = dlp_synth::SynthConfig {
            duration_s: 20.0,
            ..dlp_synth::SynthConfig::with_seed(60613)
        };
        for index in 1..=2 {
            let out = dlp_synth::generate_scene(&cfg, &Lot::dlp(), index)?;
            out.scene.save_json(dir.path().join(&out.stats.name))?;
        }
        let names = dlp_data::scene_names(dir.path())?;
        assert_eq!(names, ["SYN_0001", "SYN_0002"]);
        let intent = intent::TrainedRun::load(&models.join("intent"))?;
        assert!(
            intent.split().train.contains(&names[1]),
            "SYN_0002 is a training scene's name"
        );
        let held = intent.held_out(dir.path(), &names)?;
        assert_eq!((held.test, held.skipped), (names.clone(), Vec::new()));
        for v in ["trajectory-full", "trajectory-no-intent", "trajectory-no-image"] {
            let run = trajectory::train::TrainedModel::load(&models.join(v))?
                .run
                .context("a run folder")?;
            assert_eq!(run.split.held_out(dir.path(), &names)?.test, names, "{v}");
        }
        Ok(())
    }
}
