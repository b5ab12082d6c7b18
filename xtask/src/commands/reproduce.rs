//! `cargo xtask reproduce [--scale small|full]`: synth -> train intent -> train the three trajectory variants ->
//! evaluate, then `docs/RESULTS.md` and its plots under `docs/img/`, from that run.
//!
//! Every stage runs as a child `xtask` process with the same flags a user would type, and is skipped when its
//! output is already complete (a `.done` marker holding the stage's command line), so an interrupted reproduce
//! resumes where it stopped; training stages get `--resume`.
//!
//! RESULTS.md is generated down to [`HAND_WRITTEN`]; what an existing RESULTS.md holds below that line
//! (status notes, known gaps, figures measured by hand) is copied unchanged into the new file
//! ([`keep_hand_written`]).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context};
use intent::eval::IntentEval;
use serde::de::DeserializeOwned;

use training::device::DeviceSpec;
use trajectory::eval::{Predictor, TrajectoryEval};
use trajectory::Variant;

use crate::workspace_root;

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
    intent_preset: &'static str,
    intent_epochs: usize,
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
                intent_preset: "cpu",
                intent_epochs: 5,
                intent_max_samples: Some(3500),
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
                intent_preset: "cpu",
                intent_epochs: 1,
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
                intent_preset: "paper",
                intent_epochs: 60,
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

/// The trajectory variants, in the order of the paper's figure.
pub(crate) const VARIANTS: [&str; 3] = ["full", "no-intent", "no-image"];

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let plan = Plan::of(args.scale);
    let root = workspace_root();
    if let Some(dir) = &args.report_from {
        let intent_json: IntentEval = read_json(&dir.join("eval-intent.json"))?;
        let traj_json: TrajectoryEval = read_json(&dir.join("eval-trajectory.json"))?;
        let source_path = dir.join("SOURCE.md");
        let source = std::fs::read_to_string(&source_path)
            .with_context(|| format!("reading {} (where the evaluations came from)", source_path.display()))?;
        let docs = args.docs.clone().unwrap_or_else(|| root.join("docs"));
        write_plots(&docs.join("img"), &intent_json, &traj_json)?;
        write_results(
            &docs.join("RESULTS.md"),
            results_markdown(source.trim(), &intent_json, &traj_json)?,
        )?;
        println!("wrote {}", docs.join("RESULTS.md").display());
        return Ok(());
    }
    // A device this build or machine cannot open stops the run before the first stage.
    args.device.open()?;
    let on_device = [String::from("--device"), args.device.to_string()];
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
    let data = work.join("data");
    let runs = work.join("runs");
    let seed = args.seed.to_string();
    let s = |v: &str| v.to_string();

    stage(
        &data,
        &[
            s("synth"),
            s("--out"),
            path(&data),
            s("--scenes"),
            plan.scenes.to_string(),
            s("--minutes"),
            plan.minutes.to_string(),
            s("--seed"),
            seed.clone(),
        ],
    )?;

    let intent_run = runs.join("intent");
    let mut cmd = vec![
        s("train-intent"),
        s("--data"),
        path(&data),
        s("--out"),
        path(&intent_run),
        s("--preset"),
        s(plan.intent_preset),
        s("--epochs"),
        plan.intent_epochs.to_string(),
        s("--seed"),
        seed.clone(),
    ];
    if let Some(k) = plan.intent_max_samples {
        cmd.extend([s("--max-samples"), k.to_string()]);
    }
    cmd.extend([s("--loss"), s(plan.intent_loss)]);
    train_stage(&intent_run, cmd, &on_device)?;

    let mut traj_runs = Vec::new();
    for v in VARIANTS {
        let run = runs.join(format!("trajectory-{v}"));
        let mut cmd = vec![
            s("train-trajectory"),
            s("--data"),
            path(&data),
            s("--out"),
            path(&run),
            s("--preset"),
            s(plan.trajectory_preset),
            s("--variant"),
            s(v),
            s("--optimizer"),
            s(plan.trajectory_optimizer),
            s("--decoder-history-prefix"),
            s("--epochs"),
            plan.trajectory_epochs.to_string(),
            s("--seed"),
            seed.clone(),
        ];
        if let Some(k) = plan.trajectory_max_samples {
            cmd.extend([s("--max-samples"), k.to_string()]);
        }
        if let Some((factor, from, every)) = plan.trajectory_lr_decay {
            cmd.extend([
                s("--lr-decay-factor"),
                factor.to_string(),
                s("--lr-decay-from"),
                from.to_string(),
                s("--lr-decay-every"),
                every.to_string(),
            ]);
        }
        train_stage(&run, cmd, &on_device)?;
        traj_runs.push(run);
    }

    let intent_json: IntentEval = json_stage(
        &work.join("eval-intent.json"),
        &[
            s("eval-intent"),
            s("--data"),
            path(&data),
            s("--run"),
            path(&intent_run),
            s("--json"),
        ],
    )?;
    let mut cmd = vec![s("eval-trajectory"), s("--data"), path(&data), s("--json"), s("--runs")];
    cmd.extend(traj_runs.iter().map(|p| path(p)));
    let traj_json: TrajectoryEval = json_stage(&work.join("eval-trajectory.json"), &cmd)?;

    let img = docs.join("img");
    write_plots(&img, &intent_json, &traj_json)?;
    let md = results_markdown(&plan_source(&plan, args.seed), &intent_json, &traj_json)?;
    write_results(&docs.join("RESULTS.md"), md)?;
    println!(
        "wrote {} and plots under {}",
        docs.join("RESULTS.md").display(),
        img.display()
    );
    Ok(())
}

fn path(p: &Path) -> String {
    p.display().to_string()
}

/// Runs `xtask <args>` unless `out/.done` records the same command.
fn stage(out: &Path, args: &[String]) -> anyhow::Result<()> {
    if is_done(out, args) {
        println!("reproduce: {} already done", args[0]);
        return Ok(());
    }
    run_xtask(args)?;
    mark_done(out, args)
}

/// Whether `out/.done` records the command line `args`.
fn is_done(out: &Path, args: &[String]) -> bool {
    std::fs::read_to_string(out.join(".done")).ok() == Some(args.join(" "))
}

/// Records the command line `args` in `out/.done`.
fn mark_done(out: &Path, args: &[String]) -> anyhow::Result<()> {
    crate::write_file(&out.join(".done"), args.join(" ").as_bytes())
}

/// A training stage: resumes an interrupted run (its folder exists without a `.done` marker). `extra` (the
/// device) is passed on but left out of the marker: it is not part of the run's config.
fn train_stage(out: &Path, args: Vec<String>, extra: &[String]) -> anyhow::Result<()> {
    let Some(command) = train_stage_command(out, &args, extra) else {
        println!("reproduce: {} already done", args[0]);
        return Ok(());
    };
    run_xtask(&command)?;
    mark_done(out, &args)
}

/// The command line a training stage in `out` runs, `None` when its `.done` marker records `args` (whatever
/// `extra` is): `args`, then `extra`, then `--resume` when the run folder already holds a config.
fn train_stage_command(out: &Path, args: &[String], extra: &[String]) -> Option<Vec<String>> {
    if is_done(out, args) {
        return None;
    }
    let mut command = [args, extra].concat();
    if out.join("config.json").exists() {
        command.push("--resume".into());
    }
    Some(command)
}

/// Reads a saved evaluation output (`--report-from`) as its typed result ([`IntentEval`], [`TrajectoryEval`]).
fn read_json<T: DeserializeOwned>(p: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}

/// Runs an evaluation with `--json`, keeps its last stdout line as `out`, and returns it parsed as its typed
/// result (`eval-intent` prints an [`IntentEval`], `eval-trajectory` a [`TrajectoryEval`]).
fn json_stage<T: DeserializeOwned + serde::Serialize>(out: &Path, args: &[String]) -> anyhow::Result<T> {
    let stdout = run_xtask_capture(args)?;
    let last = stdout
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .context("the evaluation printed nothing")?;
    let v: T =
        serde_json::from_str(last).with_context(|| format!("{}: last line is not its result: {last}", args[0]))?;
    crate::write_file(out, serde_json::to_string_pretty(&v)?.as_bytes())?;
    Ok(v)
}

fn xtask_command(args: &[String]) -> anyhow::Result<Command> {
    let exe = std::env::current_exe().context("locating the xtask binary")?;
    println!("reproduce: xtask {}", args.join(" "));
    let mut c = Command::new(exe);
    c.args(args).current_dir(workspace_root());
    Ok(c)
}

fn run_xtask(args: &[String]) -> anyhow::Result<()> {
    let status = xtask_command(args)?
        .status()
        .with_context(|| format!("starting xtask {}", args[0]))?;
    if !status.success() {
        bail!("xtask {} failed ({status})", args.join(" "));
    }
    Ok(())
}

fn run_xtask_capture(args: &[String]) -> anyhow::Result<String> {
    let out = xtask_command(args)?
        .stderr(std::process::Stdio::inherit())
        .output()
        .with_context(|| format!("starting xtask {}", args[0]))?;
    if !out.status.success() {
        bail!("xtask {} failed ({})", args.join(" "), out.status);
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The paper's numbers on real DLP data (ParkPredict+, ITSC 2022), for the side-by-side tables.
mod paper {
    pub(super) const TOPK_CNN: [f64; 3] = [0.754, 1.000, 1.000];
    pub(super) const TOPK_EKF: [f64; 3] = [0.602, 0.873, 0.991];
    pub(super) const POSITION_ERROR_M: [(&str, [f64; 10]); 4] = [
        (
            "full",
            [0.054, 0.141, 0.275, 0.449, 0.658, 0.900, 1.169, 1.465, 1.786, 2.129],
        ),
        (
            "no_intent",
            [0.054, 0.184, 0.395, 0.674, 1.018, 1.421, 1.878, 2.381, 2.922, 3.492],
        ),
        (
            "no_image",
            [0.054, 0.359, 0.869, 1.525, 2.318, 3.234, 4.264, 5.415, 6.657, 7.944],
        ),
        (
            "ekf",
            [0.125, 0.32, 0.5, 0.77, 1.124, 1.502, 1.946, 2.446, 3.003, 3.616],
        ),
    ];
}

/// The trajectory predictors of the tables and plots, in the paper's order.
const TABLED: [Predictor; 4] = [
    Predictor::Model(Variant::Full),
    Predictor::Model(Variant::NoIntent),
    Predictor::Model(Variant::NoImage),
    Predictor::Ekf,
];

/// The per-step means of `key` in `series` (the eval-trajectory field `what`).
fn per_step<'a>(series: &'a trajectory::eval::PerStep, key: Predictor, what: &str) -> anyhow::Result<&'a Vec<f64>> {
    series
        .get(&key)
        .with_context(|| format!("eval-trajectory's {what} has no {key}"))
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

/// The header and our two rows (CNN, EKF) of a top-1..5 table; `cnn` and `ekf` hold at least 5 values.
fn topk_table(md: &mut String, cnn: &[f64], ekf: &[f64]) -> std::fmt::Result {
    use std::fmt::Write;
    writeln!(
        md,
        "| model | top-1 | top-2 | top-3 | top-4 | top-5 |\n|---|---|---|---|---|---|"
    )?;
    for (name, v) in [("CNN (ours, synthetic)", cnn), ("EKF (ours, synthetic)", ekf)] {
        writeln!(
            md,
            "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            v[0], v[1], v[2], v[3], v[4]
        )?;
    }
    Ok(())
}

/// RESULTS.md from the two evaluation outputs (the `--json` lines of eval-intent and eval-trajectory).
pub(crate) fn results_markdown(source: &str, intent: &IntentEval, traj: &TrajectoryEval) -> anyhow::Result<String> {
    use std::fmt::Write;
    let mut md = String::new();
    let (cnn, ekf) = (&intent.models.cnn, &intent.models.ekf);
    anyhow::ensure!(
        cnn.len() >= 5 && ekf.len() >= 5,
        "eval-intent gave fewer than 5 top-k values"
    );
    writeln!(md, "# Results\n")?;
    writeln!(
        md,
        "{source} **The data is synthetic** (real DLP data is licensed and not used here), so our numbers and the \
         paper's (real DLP, one held-out scene) measure different things; they are shown side by side only for \
         orientation.\n"
    )?;
    writeln!(md, "## Intent: top-k accuracy\n")?;
    writeln!(
        md,
        "Held-out test scenes, {} (vehicle, frame) groups.\n",
        intent.samples
    )?;
    topk_table(&mut md, cnn, ekf)?;
    let [c1, c3, c5] = paper::TOPK_CNN;
    let [e1, e3, e5] = paper::TOPK_EKF;
    writeln!(
        md,
        "| ParkPredict+ CNN (paper, real DLP) | {c1:.3} | | {c3:.3} | | {c5:.3} |"
    )?;
    writeln!(
        md,
        "| \"EKF\" (paper, constants typed into a notebook) | {e1:.3} | | {e3:.3} | | {e5:.3} |\n"
    )?;
    // Top-1 is read against the share of bypass labels (what always answering "bypass" scores), and beside it the
    // ranking of the spot a driver takes, on the spot-labelled groups alone.
    {
        let floor = intent.always_bypass_top1;
        writeln!(
            md,
            "{:.1}% of the groups are labelled bypass, so a predictor that always answers \"bypass\" scores top-1 \
             {floor:.3}.",
            100.0 * floor
        )?;
        let spots = &intent.spot_labelled;
        let nan = |v: &[Option<f64>]| v.iter().map(|x| x.unwrap_or(f64::NAN)).collect::<Vec<_>>();
        let (c, e) = (nan(&spots.cnn), nan(&spots.ekf));
        if spots.samples > 0 && c.len() >= 5 && e.len() >= 5 {
            writeln!(md, "On the {} spot-labelled groups alone:\n", spots.samples)?;
            topk_table(&mut md, &c, &e)?;
        }
        writeln!(
            md,
            "\nThe same groups by the distance from the vehicle to the spot it takes:\n\n\
             | distance | groups | CNN top-1 | CNN top-3 | EKF top-1 | EKF top-3 |\n|---|---|---|---|---|---|"
        )?;
        let cell = |v: Option<f64>| v.map_or("–".to_string(), |x| format!("{x:.3}"));
        for b in &intent.spot_labelled_by_distance {
            let range = match b.to_m {
                Some(to) => format!("{:.0}–{to:.0} m", b.from_m),
                None => format!("≥ {:.0} m", b.from_m),
            };
            writeln!(
                md,
                "| {range} | {} | {} | {} | {} | {} |",
                b.samples,
                cell(b.cnn[0]),
                cell(b.cnn[1]),
                cell(b.ekf[0]),
                cell(b.ekf[1])
            )?;
        }
        writeln!(md)?;
    }
    writeln!(md, "![top-k](img/intent_topk.png)\n")?;

    writeln!(md, "## Trajectory: mean position error per step, ground-truth intent\n")?;
    writeln!(
        md,
        "Held-out test scenes, {} samples; metres at t = 0.4 ... 4.0 s.\n",
        traj.samples
    )?;
    let steps: Vec<String> = (1..=10).map(|i| format!("{:.1}", 0.4 * i as f64)).collect();
    writeln!(md, "| model | {} |\n|---|{}", steps.join(" | "), "---|".repeat(10))?;
    for key in TABLED {
        let v = per_step(&traj.position_error_m, key, "position_error_m")?;
        let cells: Vec<String> = v.iter().map(|x| format!("{x:.3}")).collect();
        writeln!(md, "| {key} (ours) | {} |", cells.join(" | "))?;
    }
    for (key, v) in paper::POSITION_ERROR_M {
        let cells: Vec<String> = v.iter().map(|x| format!("{x:.3}")).collect();
        writeln!(md, "| {key} (paper) | {} |", cells.join(" | "))?;
    }
    writeln!(md, "\n![position error](img/position_error.png)\n")?;
    writeln!(md, "## Trajectory: mean heading error per step (wrapped, rad)\n")?;
    writeln!(md, "| model | {} |\n|---|{}", steps.join(" | "), "---|".repeat(10))?;
    for key in TABLED {
        let v = per_step(&traj.heading_error_rad, key, "heading_error_rad")?;
        let cells: Vec<String> = v.iter().map(|x| format!("{x:.3}")).collect();
        writeln!(md, "| {key} | {} |", cells.join(" | "))?;
    }
    writeln!(
        md,
        "\n## Multimodal prediction, predicted intents (k = 3, Argoverse 2 conventions)\n"
    )?;
    writeln!(
        md,
        "| model | minADE (m) | minFDE (m) | MR (2 m) | brier-minFDE |\n|---|---|---|---|---|"
    )?;
    let mm = traj.multimodal_k3.as_ref();
    for (key, m) in [("model", mm.map(|m| &m.model)), ("ekf", mm.map(|m| &m.ekf))] {
        let g = |x: Option<f64>| {
            x.filter(|x| x.is_finite())
                .map(|x| format!("{x:.3}"))
                .unwrap_or_else(|| "n/a".into())
        };
        writeln!(
            md,
            "| {key} | {} | {} | {} | {} |",
            g(m.map(|m| m.min_ade_m)),
            g(m.map(|m| m.min_fde_m)),
            g(m.map(|m| m.miss_rate)),
            g(m.map(|m| m.brier_min_fde))
        )?;
    }
    Ok(md)
}

/// The line of RESULTS.md below which the text is written by hand and kept by every regeneration.
pub(crate) const HAND_WRITTEN: &str = "<!-- Below this line is hand-written: cargo xtask reproduce keeps it. -->";

/// The new RESULTS.md: the `generated` part (cut at a marker if it held one), the [`HAND_WRITTEN`] marker line,
/// then everything after the first marker line of the `old` file, byte for byte. Without an old file, or with one
/// that has no marker, nothing follows the marker.
pub(crate) fn keep_hand_written(old: Option<&str>, generated: String) -> String {
    let ours = generated.split(HAND_WRITTEN).next().unwrap_or_default().trim_end();
    let tail = old
        .and_then(|o| o.split_once(HAND_WRITTEN))
        .and_then(|(_, t)| t.split_once('\n'));
    format!("{ours}\n\n{HAND_WRITTEN}\n{}", tail.map_or("", |(_, t)| t))
}

/// Writes RESULTS.md at `path` from its `generated` part, keeping the hand-written tail of the file there.
fn write_results(path: &Path, generated: String) -> anyhow::Result<()> {
    let old = match std::fs::read_to_string(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        read => Some(read.with_context(|| format!("reading {} (to keep its hand-written part)", path.display()))?),
    };
    crate::write_file(path, keep_hand_written(old.as_deref(), generated).as_bytes())
}

/// The top-k bar chart (drawn as lines per model over k) and the per-step error curves.
fn write_plots(img: &Path, intent: &IntentEval, traj: &TrajectoryEval) -> anyhow::Result<()> {
    let k_series = |v: &[f64]| -> anyhow::Result<Vec<(f64, f64)>> {
        Ok(v.iter().enumerate().map(|(i, &a)| ((i + 1) as f64, a)).collect())
    };
    crate::write_file(
        &img.join("intent_topk.png"),
        &report::chart::line_chart(
            "top-k intent accuracy",
            "k",
            &[
                ("CNN", k_series(&intent.models.cnn)?),
                ("EKF", k_series(&intent.models.ekf)?),
            ],
        )?,
    )?;
    let mut series = Vec::new();
    let labels = TABLED.map(|p| p.to_string());
    for (key, label) in TABLED.iter().zip(&labels) {
        let v = per_step(&traj.position_error_m, *key, "position_error_m")?;
        series.push((
            label.as_str(),
            v.iter()
                .enumerate()
                .map(|(i, &e)| (0.4 * (i + 1) as f64, e))
                .collect::<Vec<_>>(),
        ));
    }
    crate::write_file(
        &img.join("position_error.png"),
        &report::chart::line_chart("mean position error (m)", "t (s)", &series)?,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_outputs() -> (serde_json::Value, TrajectoryEval) {
        let intent = serde_json::json!({"samples": 12, "models": {"cnn": [0.8, 0.9, 1.0, 1.0, 1.0], "ekf": [0.5, 0.7, 0.9, 1.0, 1.0]},
            "ci95": {"cnn": [], "ekf": []}, "ci_method": "Wilson score, 95%", "always_bypass_top1": 0.75,
            "spot_labelled": {"samples": 3, "cnn": [0.33, 0.66, 1.0, 1.0, 1.0], "ekf": [0.0, 0.33, 0.66, 1.0, 1.0]},
            "spot_labelled_by_distance": [
                {"from_m": 0.0, "to_m": 5.0, "samples": 2, "cnn": [0.5, 1.0], "ekf": [0.0, 1.0]},
                {"from_m": 5.0, "to_m": null, "samples": 0, "cnn": [null, null], "ekf": [null, null]}],
            "test_scenes": ["T"], "bypass_labels": 9, "mean_candidates": 4.0, "ekf_temperature_m": 1.0,
            "ekf_bypass_distance_m": 5.0});
        let ten = |a: f64| (1..=10).map(|i| a * i as f64).collect::<Vec<_>>();
        let per = serde_json::json!({"full": ten(0.1), "no_intent": ten(0.2), "no_image": ten(0.3), "ekf": ten(0.25)});
        let mm = serde_json::json!({"minADE": 0.5, "minFDE": 1.0, "MR": 0.1, "brier_minFDE": 1.2, "agents": 7,
            "nuscenes": {"minADE": 0.5, "minFDE": 1.0, "MR": 0.1}});
        let multimodal = serde_json::json!({"model": mm, "ekf": mm,
            "intents": {"source": "s", "temperature_m": 2.0, "top1_is_ground_truth_spot": 0.5},
            "predict_ms": {"p50": 1.0, "p95": 2.0, "includes": "i"}});
        let traj = serde_json::json!({"samples": 7, "dt_s": 0.4, "test_scenes": ["T"], "position_error_m": per,
            "heading_error_rad": per, "heading_error_unwrapped_rad": per, "multimodal_k3": multimodal, "k": 3,
            "runs": ["r"]});
        (intent, serde_json::from_value(traj).expect("a TrajectoryEval"))
    }

    #[test]
    fn markdown_holds_our_numbers_and_the_papers_labelled() -> anyhow::Result<()> {
        let (intent, traj) = sample_outputs();
        let typed: IntentEval = serde_json::from_value(intent.clone())?;
        let md = results_markdown(&plan_source(&Plan::of(Scale::Small), 3), &typed, &traj)?;
        assert!(
            md.contains("| CNN (ours, synthetic) | 0.800 | 0.900 | 1.000 | 1.000 | 1.000 |"),
            "{md}"
        );
        assert!(md.contains("| full (ours) | 0.100 | 0.200 |"));
        assert!(md.contains("| full (paper) | 0.054 |"));
        assert!(md.contains("**The data is synthetic**"));
        assert!(md.contains("| model | 0.500 | 1.000 | 0.100 | 1.200 |"));
        // The floor, the spot-labelled table and the distance bins (an empty bin shows dashes).
        assert!(md.contains("| 0–5 m | 2 | 0.500 | 1.000 | 0.000 | 1.000 |"), "{md}");
        assert!(md.contains("| ≥ 5 m | 0 | – | – | – | – |"), "{md}");
        assert!(md.contains("75.0% of the groups are labelled bypass"), "{md}");
        assert!(md.contains("On the 3 spot-labelled groups alone"), "{md}");
        assert!(
            md.contains("| EKF (ours, synthetic) | 0.000 | 0.330 | 0.660 | 1.000 | 1.000 |"),
            "{md}"
        );
        // A malformed evaluation output is refused when it is read, naming the field.
        let mut bad = intent.clone();
        bad["models"]["cnn"] = serde_json::json!([0.8, "x"]);
        assert!(serde_json::from_value::<IntentEval>(bad).is_err());
        Ok(())
    }

    #[test]
    fn training_stages_pass_the_device_on_resume_and_keep_it_out_of_their_marker() -> anyhow::Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-reproduce-stage-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)?;
        let args: Vec<String> = ["train-intent", "--data", "d", "--seed", "1"]
            .map(String::from)
            .to_vec();
        let cpu = ["--device", "cpu"].map(String::from);
        let cuda = ["--device", "cuda:0"].map(String::from);
        let line = |c: Option<Vec<String>>| c.map(|c| c.join(" "));
        // A fresh stage runs with the device; an interrupted one (config written, no marker) resumes.
        assert_eq!(
            line(train_stage_command(&dir, &args, &cpu)).as_deref(),
            Some("train-intent --data d --seed 1 --device cpu")
        );
        std::fs::write(dir.join("config.json"), "{}")?;
        assert_eq!(
            line(train_stage_command(&dir, &args, &cuda)).as_deref(),
            Some("train-intent --data d --seed 1 --device cuda:0 --resume")
        );
        // Done with the same arguments: skipped on any device; other arguments run again.
        std::fs::write(dir.join(".done"), args.join(" "))?;
        assert_eq!(train_stage_command(&dir, &args, &cuda), None);
        assert_eq!(train_stage_command(&dir, &args, &cpu), None);
        let other: Vec<String> = ["train-intent", "--data", "d", "--seed", "2"]
            .map(String::from)
            .to_vec();
        assert!(train_stage_command(&dir, &other, &cpu).is_some());
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn regeneration_keeps_the_hand_written_tail_once() -> anyhow::Result<()> {
        let (m, new) = (HAND_WRITTEN, || String::from("# Results\n\nnew figures\n"));
        // No old file, or one without a marker: the generated part, the marker, nothing after it.
        for old in [None, Some("# Results\n\nold figures\n")] {
            assert_eq!(
                keep_hand_written(old, new()),
                format!("# Results\n\nnew figures\n\n{m}\n")
            );
        }
        // The tail after the old marker line is kept byte for byte; the old generated part is not.
        let tail = "\n## dlp-synth\n\nKnown gaps: seed 3 (0.97 m).\n\n  trailing  \n";
        let md = keep_hand_written(Some(&format!("# Results\n\nold figures\n\n{m}\n{tail}")), new());
        assert_eq!(md, format!("# Results\n\nnew figures\n\n{m}\n{tail}"));
        // Regenerating changes nothing and never duplicates the marker, even from generated text holding one.
        assert_eq!(keep_hand_written(Some(&md), new()), md);
        let again = keep_hand_written(Some(&md), format!("{}\n{m}\nstray\n", new()));
        assert_eq!((again.matches(m).count(), again == md), (1, true));
        // On disk: a missing file is no error, and a second write keeps what was added below the marker.
        let dir = tempfile::tempdir()?;
        let path = dir.path().join("RESULTS.md");
        write_results(&path, new())?;
        std::fs::write(&path, format!("{}{tail}", std::fs::read_to_string(&path)?))?;
        write_results(&path, "# Results\n\nsecond\n".into())?;
        assert_eq!(
            std::fs::read_to_string(&path)?,
            format!("# Results\n\nsecond\n\n{m}\n{tail}")
        );
        Ok(())
    }

    #[test]
    fn plots_are_written() -> anyhow::Result<()> {
        let (intent, traj) = sample_outputs();
        let dir = std::env::temp_dir().join(format!("xtask-reproduce-{}", std::process::id()));
        write_plots(&dir, &serde_json::from_value(intent)?, &traj)?;
        assert!(dir.join("intent_topk.png").exists() && dir.join("position_error.png").exists());
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
