//! `cargo xtask reproduce [--scale small|full]`: synth -> train intent -> train the three trajectory variants ->
//! evaluate, then `docs/RESULTS.md` and its plots under `docs/img/`, from that run.
//!
//! Every stage runs as a child `xtask` process with the same flags a user would type. What made a stage's
//! output is recorded in its folder ([`stages::StageMark`]: command line, data fingerprint, code version): a stage done
//! with the same mark is skipped, one interrupted with the same mark resumes (training stages get `--resume`),
//! and a folder holding another mark's output is refused naming both marks, or redone with `--restart`.
//!
//! RESULTS.md is generated down to `report::markdown::HAND_WRITTEN`; what an existing RESULTS.md holds below that line
//! (status notes, known gaps, figures measured by hand) is copied unchanged into the new file
//! ([`keep_hand_written`]). Its sections are the evaluations' own (`IntentEval::results_markdown`,
//! `TrajectoryEval::results_markdown`).

mod stages;

use std::path::{Path, PathBuf};

use anyhow::Context;
use intent::eval::IntentEval;
use report::markdown::keep_hand_written;
use training::device::DeviceSpec;
use trajectory::eval::TrajectoryEval;
use trajectory::Variant;

use crate::workspace_root;
use stages::{json_stage, path, read_json, words, Stages};

/// Arguments of `cargo xtask reproduce`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// `small` ran end to end in 33.3 min on 2 otherwise idle CPU cores (dev machine, b1ba6cf); `full` is the
    /// paper-scale run (a GPU build).
    #[arg(long, default_value = "small")]
    scale: Scale,
    /// Working folder for data and runs (default `target/reproduce/<scale>`).
    #[arg(long)]
    work: Option<PathBuf>,
    /// Seed of the whole pipeline (scenes, splits, initialisation, shuffling).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where RESULTS.md and its images go (default `docs/`).
    #[arg(long)]
    docs: Option<PathBuf>,
    /// Device the training stages run on: cpu, cuda or cuda:N (CUDA needs a build with `--features cuda`: the
    /// stages run as child processes of this same binary). Evaluations run on the CPU. Not part of a stage's
    /// `.done` marker, so a reproduce may be resumed on another device.
    #[arg(long, default_value = "cpu")]
    device: DeviceSpec,
    /// Only write RESULTS.md and its plots from `DIR/eval-intent.json` and `DIR/eval-trajectory.json` (the
    /// evaluations' `--json` lines, e.g. of the shipped weights), with `DIR/SOURCE.md` saying where they came from.
    #[arg(long, value_name = "DIR")]
    report_from: Option<PathBuf>,
    /// Redo every stage whose folder holds the output of another command, data or code version (without it,
    /// such a stage is refused, naming both).
    #[arg(long)]
    restart: bool,
}

/// How big the reproduction is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Scale {
    /// CPU-sized: a handful of generated scenes, the CPU presets, capped samples and epochs.
    Small,
    /// Paper-sized: the paper presets on enough generated scenes for ~50k samples (for a GPU: a build with
    /// `--features cuda`, run with `--device cuda`).
    Full,
    /// A few minutes' check that every stage runs (figures meaningless; never written to docs/ unless asked).
    Smoke,
}

/// The knobs of one scale.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct Plan {
    scale: Scale,
    scenes: usize,
    minutes: f64,
    /// `train-intent --preset`: the dense model (issue 15). On 2 CPU cores its scalar form (`dense-scalars`) beat
    /// every picture model at equal training time (docs/RESULTS.md, "Equal-cost comparison"), so the CPU plans
    /// train it; the paper-scale plan, meant for a GPU, trains `dense` (its 400 px picture over the same scalars).
    intent_preset: &'static str,
    /// `train-intent --epochs` (with early stopping).
    intent_epochs: usize,
    /// `train-intent --patience` and `--max-val-samples`: the shipped model's (12, 4,000); with the defaults (5,
    /// 1,500) the same run stopped at epoch 12 with test top-1 0.785 instead of running to 0.819.
    intent_patience: usize,
    intent_max_val_samples: usize,
    intent_max_samples: Option<usize>,
    /// `train-intent --loss`: the listwise group softmax in every plan. On the same data and budget (2,000 groups,
    /// 3 epochs, preset `cpu`, the shipped trajectory data) it gave test top-1 0.642 / top-3 0.814 against BCE's
    /// 0.614 / 0.776.
    intent_loss: &'static str,
    trajectory_preset: &'static str,
    /// `train-trajectory --optimizer`: Adam in every plan. On the same data and budget (4,000 samples, 5 epochs,
    /// no-image variant) the paper's SGD left e_p(4 s) at 2.65 m and Adam reached 1.90 m.
    trajectory_optimizer: &'static str,
    /// `train-trajectory --lr-decay-factor/--lr-decay-from/--lr-decay-every` (1-based first decayed epoch).
    trajectory_lr_decay: Option<(f64, usize, usize)>,
    /// `train-trajectory --epochs`: the budget is epochs only (the same run on every machine). The small plan's 8
    /// fit the earlier 12-minute wall-clock cap per variant on 2 idle cores (about 80 s per epoch of 6,000 samples
    /// with images).
    trajectory_epochs: usize,
    trajectory_max_samples: Option<usize>,
}

impl Plan {
    pub(crate) fn of(scale: Scale) -> Plan {
        match scale {
            Scale::Small => Plan {
                scale,
                scenes: 8,
                minutes: 6.0,
                intent_preset: "dense-scalars",
                intent_epochs: 60,
                intent_patience: 12,
                intent_max_val_samples: 4000,
                intent_max_samples: None,
                intent_loss: "group-softmax",
                trajectory_preset: "small",
                trajectory_optimizer: "adam",
                trajectory_lr_decay: Some((0.5, 6, 1)),
                trajectory_epochs: 8,
                trajectory_max_samples: Some(6000),
            },
            Scale::Smoke => Plan {
                scale,
                scenes: 5,
                minutes: 1.5,
                intent_preset: "dense-scalars",
                intent_epochs: 1,
                intent_patience: 5,
                intent_max_val_samples: 1500,
                intent_max_samples: Some(60),
                intent_loss: "group-softmax",
                trajectory_preset: "small",
                trajectory_optimizer: "adam",
                trajectory_lr_decay: None,
                trajectory_epochs: 1,
                trajectory_max_samples: Some(60),
            },
            Scale::Full => Plan {
                scale,
                scenes: 40,
                minutes: 20.0,
                intent_preset: "dense",
                intent_epochs: 60,
                intent_patience: 12,
                intent_max_val_samples: 4000,
                intent_max_samples: None,
                intent_loss: "group-softmax",
                trajectory_preset: "paper",
                trajectory_optimizer: "adam",
                trajectory_lr_decay: Some((0.5, 31, 5)),
                trajectory_epochs: 60,
                trajectory_max_samples: None,
            },
        }
    }
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let plan = Plan::of(args.scale);
    let root = workspace_root();
    if let Some(dir) = &args.report_from {
        let intent: IntentEval = read_json(&dir.join("eval-intent.json"))?;
        let traj: TrajectoryEval = read_json(&dir.join("eval-trajectory.json"))?;
        let source_path = dir.join("SOURCE.md");
        let source = std::fs::read_to_string(&source_path)
            .with_context(|| format!("reading {} (where the evaluations came from)", source_path.display()))?;
        let docs = args.docs.clone().unwrap_or_else(|| root.join("docs"));
        write_plots(&docs.join("img"), &intent, &traj)?;
        write_results(
            &docs.join("RESULTS.md"),
            &results_markdown(source.trim(), &intent, &traj)?,
        )?;
        println!("wrote {}", docs.join("RESULTS.md").display());
        return Ok(());
    }
    // A device this build or machine cannot open stops the run before the first stage.
    args.device.open()?;
    let scale_name = format!("{:?}", args.scale).to_lowercase();
    let work = args
        .work
        .clone()
        .unwrap_or_else(|| root.join("target/reproduce").join(&scale_name));
    let docs = match (&args.docs, args.scale) {
        (Some(d), _) => d.clone(),
        (None, Scale::Smoke) => work.join("docs"),
        (None, _) => root.join("docs"),
    };
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    crate::write_file(
        &work.join("config.json"),
        serde_json::to_string_pretty(&serde_json::json!({"plan": plan, "seed": args.seed}))?.as_bytes(),
    )?;
    let stages = Stages::new(&work, args.seed, args.device.to_string(), args.restart);
    stages.synth(&plan)?;
    let fingerprint = dlp_data::folder_fingerprint(stages.data())?;
    let intent_run = stages.train_intent(&plan, &fingerprint)?;
    let traj_runs = Variant::ALL
        .iter()
        .map(|&v| stages.train_trajectory(&plan, v, &fingerprint))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let (data, intent_run) = (path(stages.data()), path(&intent_run));
    let eval_intent = ["eval-intent", "--data", &data, "--run", &intent_run, "--json"];
    let intent: IntentEval = json_stage(&work.join("eval-intent.json"), &words(&eval_intent))?;
    // The k-mode figures decode this reproduction's intent model, not the shipped one.
    let mut eval_traj = words(&[
        "eval-trajectory",
        "--data",
        &data,
        "--intent-run",
        &intent_run,
        "--json",
        "--runs",
    ]);
    eval_traj.extend(traj_runs.iter().map(|p| path(p)));
    let traj: TrajectoryEval = json_stage(&work.join("eval-trajectory.json"), &eval_traj)?;

    let img = docs.join("img");
    write_plots(&img, &intent, &traj)?;
    write_results(
        &docs.join("RESULTS.md"),
        &results_markdown(&plan_source(&plan, args.seed), &intent, &traj)?,
    )?;
    println!(
        "wrote {} and plots under {}",
        docs.join("RESULTS.md").display(),
        img.display()
    );
    Ok(())
}

/// Where the figures came from, for a full reproduction.
pub(crate) fn plan_source(plan: &Plan, seed: u64) -> String {
    format!(
        "Produced by `cargo xtask reproduce --scale {scale}` (seed {seed}): {n} generated scenes of {m} minutes from \
         `dlp-synth`, intent preset `{ip}` trained with the `{il}` loss, trajectory preset `{tp}` trained with \
         `{opt}`.",
        scale = format!("{:?}", plan.scale).to_lowercase(),
        n = plan.scenes,
        m = plan.minutes,
        ip = plan.intent_preset,
        il = plan.intent_loss,
        tp = plan.trajectory_preset,
        opt = plan.trajectory_optimizer,
    )
}

/// RESULTS.md from the two evaluation outputs: a header saying where they came from, then each crate's section.
pub(crate) fn results_markdown(source: &str, intent: &IntentEval, traj: &TrajectoryEval) -> anyhow::Result<String> {
    Ok(format!(
        "# Results\n\n{source} **The data is synthetic** (real DLP data is licensed and not used here), so our numbers \
         and the paper's (real DLP, one held-out scene) measure different things; they are shown side by side only \
         for orientation.\n\n{}\n{}",
        intent.results_markdown()?,
        traj.results_markdown()?
    ))
}

/// Writes RESULTS.md at `path` from its `generated` part, keeping the hand-written tail of the file there.
fn write_results(path: &Path, generated: &str) -> anyhow::Result<()> {
    let old = match std::fs::read_to_string(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        read => Some(read.with_context(|| format!("reading {} (to keep its hand-written part)", path.display()))?),
    };
    crate::write_file(path, keep_hand_written(old.as_deref(), generated).as_bytes())
}

/// The top-k chart (a line per model over k) and the per-step position error curves.
fn write_plots(img: &Path, intent: &IntentEval, traj: &TrajectoryEval) -> anyhow::Result<()> {
    let topk = report::chart::line_chart("top-k intent accuracy", "k", &intent.topk_series())?;
    crate::write_file(&img.join("intent_topk.png"), &topk)?;
    let curves = report::chart::line_chart("mean position error (m)", "t (s)", &traj.position_error_series()?)?;
    crate::write_file(&img.join("position_error.png"), &curves)
}

#[cfg(test)]
mod tests;
