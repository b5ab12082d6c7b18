//! `cargo xtask eval-intent --data DIR [--run RUN_DIR] [--json]`: top-1..5 intent accuracy with 95% Wilson
//! intervals for the CNN and the physics (EKF) baseline on the test scenes of `DIR`: every scene the run neither
//! trained nor validated on. Writes `topk.csv`, a bar chart `topk.png` (like the paper's figure) and `groups.csv`
//! (one row per group: label, its distance and bearing, each model's rank of it) to `--out`.
//! With `--json` the last stdout line is `{"samples": N, "models": {"cnn": [A1..A5], "ekf": [A1..A5]}, ...}`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use intent::eval::IntentEval;

/// Arguments of `eval-intent`.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct Args {
    /// Folder of DLP scenes.
    #[arg(long)]
    pub(crate) data: PathBuf,
    /// Run folder with config.json and model.safetensors (default: the shipped fixtures/models/intent).
    #[arg(long)]
    pub(crate) run: Option<PathBuf>,
    /// Where topk.csv and topk.png go (default: target/eval-intent under the workspace).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// At most this many test groups (a seeded subset).
    #[arg(long)]
    pub(crate) max_samples: Option<usize>,
    /// Print the figures as one JSON object on the last line.
    #[arg(long)]
    pub(crate) json: bool,
    /// Evaluate the test scenes of a split manifest (`paper` or a file) instead of every scene of `--data`; scenes
    /// the run trained or validated on are still left out.
    #[arg(long, value_name = "FILE|paper", value_parser = crate::cli::split_source)]
    pub(crate) split: Option<dlp_data::split_manifest::SplitSource>,
    /// Lot file of the scenes (default: the lot the run records, else the bundled DLP lot).
    #[arg(long, value_name = "FILE")]
    pub(crate) lot: Option<PathBuf>,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let root = crate::workspace_root();
    let run_dir = args.run.clone().unwrap_or_else(|| root.join("fixtures/models/intent"));
    let out = args.out.clone().unwrap_or_else(|| root.join("target/eval-intent"));
    let v = evaluate(
        &args.data,
        args.split.as_ref(),
        args.lot.as_deref(),
        &run_dir,
        &out,
        args.max_samples,
    )?;
    println!("intent top-k on {} test groups ({})", v.samples, run_dir.display());
    for (name, acc, ci) in [("CNN", &v.models.cnn, &v.ci95.cnn), ("EKF", &v.models.ekf, &v.ci95.ekf)] {
        let mut line = format!("  {name:<4}");
        for (k, (a, [lo, hi])) in acc.iter().zip(ci).enumerate() {
            write!(line, "  top-{}: {a:.3} [{lo:.3}, {hi:.3}]", k + 1)?;
        }
        println!("{line}");
    }
    let spots = &v.spot_labelled;
    let top = |a: &[Option<f64>], k: usize| a.get(k).copied().flatten();
    match (
        top(&spots.cnn, 0),
        top(&spots.cnn, 2),
        top(&spots.ekf, 0),
        top(&spots.ekf, 2),
    ) {
        (Some(c1), Some(c3), Some(e1), Some(e3)) => println!(
            "  spot-labelled groups ({}): CNN top-1 {c1:.3} top-3 {c3:.3}, EKF top-1 {e1:.3} top-3 {e3:.3}; \
             always-bypass top-1 {:.3}",
            spots.samples, v.always_bypass_top1
        ),
        _ => println!("  spot-labelled groups: none (every test group is labelled bypass)"),
    }
    println!(
        "wrote {} and {}",
        out.join("topk.csv").display(),
        out.join("topk.png").display()
    );
    if args.json {
        println!("{}", json_line(&v)?);
    }
    Ok(())
}

/// The `--json` line: `{"samples": N, "models": {"cnn": [...], "ekf": [...]}` first, in that order, then the
/// other keys (alphabetical).
pub(crate) fn json_line(eval: &IntentEval) -> anyhow::Result<String> {
    let v = serde_json::to_value(eval)?;
    let obj = v.as_object().context("evaluation figures are not an object")?;
    let mut line = format!(
        "{{\"samples\": {}, \"models\": {{\"cnn\": {}, \"ekf\": {}}}",
        v["samples"],
        serde_json::to_string(&v["models"]["cnn"])?,
        serde_json::to_string(&v["models"]["ekf"])?
    );
    for (k, x) in obj.iter().filter(|(k, _)| *k != "samples" && *k != "models") {
        write!(line, ", {}: {}", serde_json::to_string(k)?, serde_json::to_string(x)?)?;
    }
    line.push('}');
    Ok(line)
}

/// Evaluates `run_dir` on the test scenes of `data` (every scene its split neither trained nor validated on);
/// writes `topk.csv`, `groups.csv` and `topk.png` into `out`; returns the figures.
pub(crate) fn evaluate(
    data: &Path,
    split: Option<&dlp_data::split_manifest::SplitSource>,
    lot: Option<&Path>,
    run_dir: &Path,
    out: &Path,
    max_samples: Option<usize>,
) -> anyhow::Result<IntentEval> {
    let run = intent::TrainedRun::load(run_dir)?;
    let (test, lot) = test_scenes(data, split, lot, run_dir, &run)?;
    let e = run.evaluate_dir(data, test, &lot, max_samples)?;
    crate::write_intent_eval(out, &e)?;
    Ok(e.figures)
}

/// The scenes of `data` a run may be tested on (those it neither trained nor validated on, among the split's
/// test part when one is given; the others said on stderr), and the lot (`--lot`, else the run's).
fn test_scenes(
    data: &Path,
    split: Option<&dlp_data::split_manifest::SplitSource>,
    lot: Option<&Path>,
    run_dir: &Path,
    run: &intent::TrainedRun,
) -> anyhow::Result<(Vec<String>, dlp_data::Lot)> {
    let names = match split {
        Some(source) => source.test_scenes(data)?,
        None => dlp_data::scene_names(data)?,
    };
    let held_out = run.held_out(data, &names)?;
    crate::report_skipped(&held_out.skipped);
    let test = held_out.test;
    if test.is_empty() {
        bail!(
            "{}: every scene was used for training or validation by {}",
            data.display(),
            run_dir.display()
        );
    }
    Ok((test, crate::load_lot(lot.or(run.lot()))?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlp_data::Lot;

    #[test]
    fn the_shipped_model_evaluates_on_a_new_scene_and_prints_its_json_contract() -> anyhow::Result<()> {
        let root = tempfile::tempdir()?;
        let data = root.path().join("data");
        std::fs::create_dir_all(&data)?;
        let cfg = dlp_synth::SynthConfig {
            duration_s: 60.0,
            ..dlp_synth::SynthConfig::with_seed(31)
        };
        // Named as no scene of the shipped run's split is.
        let out = dlp_synth::generate_scene(&cfg, &Lot::dlp(), 901)?;
        out.save(data.join(&out.stats.name))?;
        let shipped = crate::workspace_root().join("fixtures/models/intent");
        // A second scene, left out by a split manifest whose test part names only the first.
        let other = dlp_synth::generate_scene(&cfg, &Lot::dlp(), 902)?;
        other.scene.save_json(data.join(&other.stats.name))?;
        let manifest = root.path().join("split.json");
        let text = format!(
            r#"{{"train": ["{n}"], "val": ["{n}"], "test": ["{n}"]}}"#,
            n = out.stats.name
        );
        std::fs::write(&manifest, text)?;
        let source = dlp_data::split_manifest::SplitSource::File(manifest);
        let v = evaluate(
            &data,
            Some(&source),
            None,
            &shipped,
            &root.path().join("eval"),
            Some(20),
        )?;
        assert_eq!(v.test_scenes, vec![out.stats.name.clone()]);
        let line = json_line(&v)?;
        let head = format!("{{\"samples\": {}, \"models\": {{\"cnn\": [", v.samples);
        assert!(line.starts_with(&head), "{line}");
        let parsed: serde_json::Value = serde_json::from_str(&line)?;
        for m in ["cnn", "ekf"] {
            let a = parsed["models"][m].as_array().ok_or_else(|| anyhow::anyhow!("{m}"))?;
            let a: Vec<f64> = a.iter().filter_map(|x| x.as_f64()).collect();
            assert_eq!(a.len(), 5);
            assert!(a.windows(2).all(|w| w[0] <= w[1]), "{a:?}");
            assert!(a.iter().all(|x| (0.0..=1.0).contains(x)), "{a:?}");
        }
        // The JSON line reads back as the typed figures.
        let back: IntentEval = serde_json::from_str(&line)?;
        assert_eq!(back.samples, v.samples);
        let eval = root.path().join("eval");
        assert!(eval.join("topk.csv").exists() && eval.join("topk.png").exists());
        // groups.csv: a row per group, whose ranks give back the top-k figures.
        let groups = std::fs::read_to_string(eval.join("groups.csv"))?;
        let rows: Vec<Vec<&str>> = groups.lines().skip(1).map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), v.samples, "{groups}");
        for (col, figures) in [(8, &v.models.cnn), (9, &v.models.ekf)] {
            for k in 1..=5usize {
                let hits = rows
                    .iter()
                    .filter(|r| r[col].parse::<usize>().is_ok_and(|x| x < k))
                    .count();
                assert!(
                    (hits as f64 / rows.len() as f64 - figures[k - 1]).abs() < 1e-12,
                    "col {col} top-{k}"
                );
            }
        }
        let bypass = rows.iter().filter(|r| r[5] == "bypass").count();
        assert_eq!(bypass, v.bypass_labels);
        // The distance bins partition the spot-labelled groups.
        let binned: usize = v.spot_labelled_by_distance.iter().map(|b| b.samples).sum();
        assert_eq!(binned, v.spot_labelled.samples);
        // The scene has its sidecar: the phases partition the groups, and their top-1 adds up to the whole.
        let phases: Vec<&str> = v.by_phase.iter().map(|r| r.phase.as_str()).collect();
        assert_eq!(phases, ["undecided", "committed", "manoeuvring"]);
        assert_eq!(v.by_phase.iter().map(|r| r.groups).sum::<usize>(), v.samples);
        let hits: f64 = v
            .by_phase
            .iter()
            .map(|r| r.groups as f64 * r.cnn[0].unwrap_or(0.0))
            .sum();
        assert!((hits / v.samples as f64 - v.models.cnn[0]).abs() < 1e-9);
        assert!(parsed["by_phase"][0]["cnn"].is_array(), "{line}");
        // The manoeuvre's two parts partition its groups.
        let parts: Vec<&str> = v.manoeuvring_by_reversal.iter().map(|r| r.part.as_str()).collect();
        assert_eq!(parts, ["before_reversing", "after_reversing"]);
        assert_eq!(
            v.manoeuvring_by_reversal.iter().map(|r| r.groups).sum::<usize>(),
            v.by_phase[2].groups
        );
        // Without it (a real scene), no phase table and no `by_phase` key.
        std::fs::remove_file(dlp_data::sidecar::SynthSidecar::path_of(&data.join(&out.stats.name)))?;
        let real = evaluate(
            &data,
            Some(&source),
            None,
            &shipped,
            &root.path().join("eval2"),
            Some(20),
        )?;
        assert!(real.by_phase.is_empty() && real.manoeuvring_by_reversal.is_empty());
        assert!(!json_line(&real)?.contains("by_phase"));
        Ok(())
    }

    #[test]
    fn a_dense_run_evaluates_like_a_table_i_run_on_a_scene_it_never_saw() -> anyhow::Result<()> {
        use dlp_data::split::{SceneSplit, SplitConfig};
        use intent::train::{DenseRunConfig, TrainSettings};
        let root = tempfile::tempdir()?;
        let (data, test) = (root.path().join("data"), root.path().join("test"));
        std::fs::create_dir_all(&data)?;
        std::fs::create_dir_all(&test)?;
        let cfg = dlp_synth::SynthConfig {
            duration_s: 60.0,
            ..dlp_synth::SynthConfig::with_seed(12)
        };
        for (dir, i) in [(&data, 1), (&data, 2), (&test, 3)] {
            let out = dlp_synth::generate_scene(&cfg, &Lot::dlp(), i)?;
            out.save(dir.join(&out.stats.name))?;
        }
        let names = vec!["SYN_0001".to_string(), "SYN_0002".to_string()];
        let split = SceneSplit {
            train: vec![names[0].clone()],
            val: vec![names[1].clone()],
            test: vec![],
            identities: Default::default(),
        }
        .with_identities(&data)?;
        let settings = TrainSettings {
            epochs: 1,
            max_samples: Some(8),
            max_val_samples: 4,
            spot_share: None,
            batch_size: 4,
            loss: intent::train::IntentLoss::GroupSoftmax,
            adam: training::optim::AdamConfig::default(),
            patience: 3,
            seed: 2,
            max_train_minutes: None,
            init_from: None,
        };
        let split_config = SplitConfig {
            val_fraction: 0.5,
            test_fraction: 0.0,
            seed: 2,
        };
        let model = intent::dense::DenseConfig::preset("dense-tiny")?;
        let mut run = DenseRunConfig::new_dense(model, split_config, split, settings, data.display().to_string());
        let run_dir = training::run_dir::RunDir::new(root.path().join("run"));
        let scenes = dlp_data::Dataset::load_named(&data, &names, &dlp_data::LoadOptions::default())?;
        let lot: &'static Lot = Box::leak(Box::new(Lot::dlp()));
        let data_in = intent::train::TrainingData {
            scenes: scenes.into_scenes(),
            lot,
            workers: 1,
        };
        intent::dense::train_dense(
            &run_dir,
            &mut run,
            data_in,
            &candle_core::Device::Cpu,
            false,
            |_| Ok(()),
        )?;
        let v = evaluate(&test, None, None, run_dir.root(), &root.path().join("eval"), Some(10))?;
        assert_eq!(v.test_scenes, ["SYN_0003"]);
        assert!(
            v.samples > 0 && v.models.cnn.len() == 5 && v.models.ekf.len() == 5,
            "{v:?}"
        );
        assert_eq!(
            v.by_phase.iter().map(|r| r.groups).sum::<usize>(),
            v.samples,
            "the test scene's sidecar"
        );
        assert!(root.path().join("eval/groups.csv").is_file());
        Ok(())
    }
}
