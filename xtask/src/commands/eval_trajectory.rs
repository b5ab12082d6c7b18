//! `cargo xtask eval-trajectory --data DIR [--runs RUN...] [--json]`: the trajectory benchmark
//! (`trajectory::eval`) on the test scenes of DIR (every scene no run trained or validated on).
//!
//! With the ground-truth intent: `e_p(t)` and `e_a(t)` per step for each run (keyed by its variant: `full`,
//! `no_intent`, `no_image`), the full model with its intent or its images zeroed (`full_zeroed_intent`,
//! `full_zeroed_images`), the EKF, and each run teacher-forced (`<variant>_teacher_forced`). With predicted intents,
//! k modes: the intent CNN's top k (`--intent-run`, default the shipped weights; `--intent-run ekf`: the EKF
//! intent baseline's top k over the raster's candidates, `realtime::EkfIntents`, its temperature fitted on the
//! runs' training scenes) decoded by the full model. Writes `per_step.csv`, `position_error.png`,
//! `heading_error.png` (CI bands) and `summary.json` (a `TrajectoryEval`) to `--out`; with `--json` the last
//! stdout line is the same summary.

use std::path::{Path, PathBuf};

use anyhow::Context;
use dlp_data::{Dataset, LoadOptions};
use metrics::{MeanCi, TrajectoryErrorSummary};
use raster::{RasterConfig, Renderer};
use trajectory::eval::{evaluate, EvalRuns, Evaluation, ModeIntents, Predictor, TestSet};
use trajectory::sample::extract_subset;
use trajectory::train::TrainedModel;
use trajectory::{IntentSource, Variant};

/// Arguments of `eval-trajectory`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Folder of DLP scenes; its scenes that no run trained or validated on are the test scenes.
    #[arg(long)]
    data: PathBuf,
    /// Run or model folders (config.json + model.safetensors); default: the shipped weights.
    #[arg(long, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "target/eval-trajectory")]
    out: PathBuf,
    /// Cap on test samples (a seeded subset).
    #[arg(long, default_value_t = 2000, value_parser = crate::cli::positive_count)]
    max_samples: usize,
    /// Number of modes of the multimodal figures.
    #[arg(long, default_value_t = 3, value_parser = crate::cli::positive_count)]
    k: usize,
    /// Samples per model batch.
    #[arg(long, default_value_t = 32, value_parser = crate::cli::positive_count)]
    batch: usize,
    /// Seed of the test subset.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Intent run for the k-mode figures (default: the shipped `fixtures/models/intent/`; `ekf` uses the EKF
    /// intent baseline's scores instead).
    #[arg(long)]
    intent_run: Option<String>,
    /// Print the summary as one JSON object on the last line.
    #[arg(long)]
    json: bool,
    /// Evaluate the test scenes of a split manifest (`paper` or a file) instead of every scene of `--data`; scenes
    /// a run trained or validated on are still left out.
    #[arg(long, value_name = "FILE|paper", value_parser = crate::cli::split_source)]
    split: Option<dlp_data::split_manifest::SplitSource>,
    /// Lot file of the scenes (default: the lot the first run that records one records, else the bundled DLP lot).
    #[arg(long, value_name = "FILE")]
    lot: Option<PathBuf>,
}

/// Training samples the EKF intent baseline's temperature is fitted on (a seeded subset).
const EKF_FIT_SAMPLES: usize = 400;

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let root = crate::workspace_root();
    let dirs: Vec<PathBuf> = if args.runs.is_empty() {
        ["trajectory-full", "trajectory-no-intent", "trajectory-no-image"]
            .iter()
            .map(|n| root.join("fixtures/models").join(n))
            .collect()
    } else {
        args.runs.clone()
    };
    let models = dirs
        .iter()
        .map(|d| TrainedModel::load(d))
        .collect::<Result<Vec<_>, _>>()?;
    let runs = EvalRuns::new(models)?;
    let recorded = runs
        .models()
        .iter()
        .find_map(|m| m.run.as_ref().and_then(|r| r.lot.clone()));
    let lot = crate::load_lot(args.lot.as_deref().or(recorded.as_deref()))?;
    let names = dlp_data::scene_names(&args.data)?;
    let candidates = match &args.split {
        Some(source) => source.test_scenes(&args.data)?,
        None => names.clone(),
    };
    let test = TestSet::load(&args.data, &candidates, &runs, &lot, args.max_samples, args.seed)?;
    crate::report_skipped(&test.skipped);
    eprintln!(
        "eval-trajectory: {} samples from test scenes {:?}",
        test.samples.len(),
        test.names
    );

    // The k modes' intents (with a full model only): the EKF intent baseline is fitted on the training scenes
    // either way (its temperature is reported); the intent CNN's top k, unless `--intent-run ekf`.
    // Candidates as the intent model sees them: the toolkit's 400 px / 0.1 m window and its free-spot test.
    let cand_renderer = Renderer::new(&lot, RasterConfig::intent())?;
    let mut ekf = realtime::EkfIntents::new(&cand_renderer, runs.grid())?;
    let intent_dir = match args.intent_run.as_deref() {
        Some("ekf") => None,
        Some(d) => Some(PathBuf::from(d)),
        None => Some(root.join("fixtures/models/intent")),
    };
    let intent_predictor = match (&intent_dir, runs.full()) {
        (Some(d), Some(_)) => {
            let m = intent::IntentScorer::load(&training::run_dir::RunDir::new(d))
                .with_context(|| format!("loading the intent run {}", d.display()))?;
            Some(intent::IntentPredictor::new(m, &lot)?)
        }
        _ => None,
    };
    if runs.full().is_some() {
        let wanted = runs.train_scenes(&names);
        let train = training::progress::counted(wanted.len(), "loading scenes", |t| {
            Dataset::load_named_observed(&args.data, &wanted, &LoadOptions::default(), &|s| {
                t.tick_noting(s.dangling_summary())
            })
        })?;
        let fit = extract_subset(
            train.scenes(),
            &lot,
            runs.grid(),
            &runs.sample_config(),
            Some(EKF_FIT_SAMPLES),
            args.seed ^ 7,
        )?;
        let n = ekf.fit(train.scenes(), &fit)?;
        eprintln!(
            "EKF intent temperature {:.3} m fitted on {n} training samples",
            ekf.temperature_m()
        );
    }
    let model_intents = intent_predictor.as_ref().map(realtime::ModelIntents);
    let (source, description): (&dyn IntentSource, String) = match (&model_intents, &intent_dir) {
        (Some(m), Some(d)) => (
            m,
            format!("intent CNN {}: top-k of free spots and lane exits", d.display()),
        ),
        _ => (
            &ekf,
            "EKF intent baseline (distance softmax), top-k of free spots and lane exits".into(),
        ),
    };
    let intents = ModeIntents {
        source,
        description,
        ekf_temperature_m: ekf.temperature_m(),
    };
    let eval = evaluate(&runs, &test, &lot, Some(&intents), args.k, args.batch)?;
    write_outputs(&args.out, &eval)?;
    eprintln!("wrote {}", args.out.display());
    if args.json {
        println!("{}", serde_json::to_string(&eval.report)?);
    } else {
        println!("{}", serde_json::to_string_pretty(&eval.report)?);
    }
    Ok(())
}

/// The predictors of the plots, in their legend order.
const PLOTTED: [Predictor; 6] = [
    Predictor::Model(Variant::Full),
    Predictor::Model(Variant::NoIntent),
    Predictor::Model(Variant::NoImage),
    Predictor::Ekf,
    Predictor::FullZeroedIntent,
    Predictor::FullZeroedImages,
];

/// `per_step.csv`, the two error plots and `summary.json` under `out`.
fn write_outputs(out: &Path, eval: &Evaluation) -> anyhow::Result<()> {
    let dt = eval.report.dt_s;
    let mut csv = String::from(
        "predictor,step,t_s,position_error_m,position_ci95_lo,position_ci95_hi,heading_error_rad,heading_ci95_lo,\
         heading_ci95_hi,heading_error_unwrapped_rad\n",
    );
    for (p, s) in &eval.per_step {
        let steps = s
            .position_error_m
            .iter()
            .zip(&s.heading_error_rad)
            .zip(&s.heading_error_unwrapped_rad);
        for (k, ((a, b), u)) in steps.enumerate() {
            csv.push_str(&format!(
                "{p},{},{:.1},{},{},{},{},{},{},{}\n",
                k + 1,
                dt * (k + 1) as f64,
                a.mean,
                a.ci95_lo,
                a.ci95_hi,
                b.mean,
                b.ci95_lo,
                b.ci95_hi,
                u.mean
            ));
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    crate::write_file(&out.join("per_step.csv"), csv.as_bytes())?;
    let pick = |f: fn(&TrajectoryErrorSummary) -> &Vec<MeanCi>| -> Vec<(String, Vec<MeanCi>)> {
        PLOTTED
            .iter()
            .filter_map(|p| eval.per_step.get(p).map(|s| (p.to_string(), f(s).clone())))
            .collect()
    };
    let position = pick(|s| &s.position_error_m);
    let heading = pick(|s| &s.heading_error_rad);
    for (file, title, y_label, series) in [
        (
            "position_error.png",
            "mean position error, ground-truth intent (95% CI)",
            "e_p (m)",
            &position,
        ),
        (
            "heading_error.png",
            "mean heading error (wrapped), ground-truth intent (95% CI)",
            "e_a (rad)",
            &heading,
        ),
    ] {
        plot_errors(&out.join(file), title, y_label, dt, series)?;
    }
    crate::write_file(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&eval.report)?.as_bytes(),
    )
}

/// A plot of per-step means with 95% bands, one series per predictor, written to `path`.
fn plot_errors(
    path: &Path,
    title: &str,
    y_label: &str,
    dt_s: f64,
    series: &[(String, Vec<MeanCi>)],
) -> anyhow::Result<()> {
    let bands: Vec<report::chart::BandSeries> = series
        .iter()
        .map(|(l, v)| (l.clone(), v.iter().map(|m| (m.mean, m.ci95_lo, m.ci95_hi)).collect()))
        .collect();
    crate::write_file(path, &report::chart::band_chart(title, y_label, dt_s, &bands)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlp_data::Lot;

    #[test]
    fn the_shipped_weights_evaluate_on_a_generated_scene_and_print_a_trajectory_eval() -> anyhow::Result<()> {
        let data = tempfile::tempdir()?;
        let out = tempfile::tempdir()?;
        let synth = dlp_synth::SynthConfig {
            duration_s: 45.0,
            name_prefix: "EVT".into(),
            ..dlp_synth::SynthConfig::with_seed(11)
        };
        let scene = dlp_synth::generate_scene(&synth, &Lot::dlp(), 1)?;
        scene.scene.save_json(data.path().join(&scene.stats.name))?;
        let args = Args {
            data: data.path().to_path_buf(),
            runs: Vec::new(),
            out: out.path().to_path_buf(),
            max_samples: 12,
            k: 3,
            batch: 8,
            seed: 1,
            intent_run: Some("ekf".into()),
            json: true,
            split: None,
            lot: None,
        };
        run(&args)?;
        let text = std::fs::read_to_string(out.path().join("summary.json"))?;
        let eval: trajectory::eval::TrajectoryEval = serde_json::from_str(&text)?;
        assert_eq!(
            (eval.samples, eval.test_scenes.clone()),
            (12, vec![scene.stats.name.clone()])
        );
        for p in PLOTTED.iter().take(4) {
            assert_eq!(eval.position_error_m[p].len(), 10, "{p}");
        }
        let mm = eval.multimodal_k3.as_ref().expect("the full model decodes k modes");
        assert!(mm.intents.source.starts_with("EKF"));
        // The EKF has no training scene of these runs in this folder: its temperature stays unfitted.
        assert_eq!(mm.intents.temperature_m, 1.0);
        let csv = std::fs::read_to_string(out.path().join("per_step.csv"))?;
        assert!(csv.lines().any(|l| l.starts_with("no_intent,10,4.0,")), "{csv}");
        for f in ["position_error.png", "heading_error.png"] {
            assert!(out.path().join(f).exists(), "{f}");
        }
        Ok(())
    }
}
