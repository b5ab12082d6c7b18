//! `cargo xtask`: the project's pipelines, one module per subcommand under `commands/` (demo, inspect, synth, render,
//! train and evaluate both models, reproduce, benchmarks, ci). Only this binary uses `anyhow`.

mod cli;
mod commands;
#[cfg(test)]
mod regression;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use commands::{
    bench_models, bench_peer, bench_realtime, ci, demo, eval_intent, eval_trajectory, fuzz, inspect, measure_child,
    render, reproduce, synth, train_intent, train_trajectory,
};

/// The project's pipelines.
#[derive(Parser)]
#[command(name = "xtask", about = "ParkPredict+ toolkit pipelines")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job on embedded defaults: a generated scene, the shipped models, prediction figures, a GIF and a summary.
    Demo,
    /// Summarises a DLP scene given by its prefix (e.g. data/DJI_0012), or one instance of it.
    Inspect(inspect::Args),
    /// Simulates DLP-format parking scenes into a folder and prints their statistics.
    Synth(synth::Args),
    /// Throughput of the paper architectures with candle's stock ops and with ours (`RESULT candle ...` lines).
    BenchModels(bench_models::Args),
    /// The README's performance table: `bench-models` against the PyTorch peer, alternating, with ratios.
    BenchPeer(bench_peer::Args),
    /// Runs a command and prints its peak resident memory (`bench-peer`'s wrapper of each side).
    #[command(hide = true)]
    MeasureChild(measure_child::Args),
    /// Renders a global semantic frame or an agent's crop as PNG (north up unless --raw).
    Render(render::Args),
    /// Synth -> train intent -> train the trajectory variants -> evaluate -> docs/RESULTS.md (resumable).
    Reproduce(reproduce::Args),
    /// Benchmarks trajectory runs on the held-out scenes (per-step errors vs the EKF, multimodal k = 3).
    EvalTrajectory(eval_trajectory::Args),
    /// Trains the trajectory model (teacher forcing, SGD with momentum, early stopping) on a scene-level split.
    TrainTrajectory(train_trajectory::Args),
    /// Trains the intent CNN on a folder of scenes (scene-level split, early stopping, resumable).
    TrainIntent(train_intent::Args),
    /// Top-1..5 intent accuracy of a run (default: the shipped weights) and the EKF baseline on test scenes.
    EvalIntent(eval_intent::Args),
    /// Per-frame latency of the realtime predictor replaying a busy generated scene.
    BenchRealtime(bench_realtime::Args),
    /// Seeded mutation fuzzing of the readers of users' files: executions, distinct failures, reproducers.
    Fuzz(fuzz::Args),
    /// What CI runs: fmt check, clippy -D warnings on all targets, tests, docs with warnings denied.
    Ci,
}

/// The workspace root (the parent of this crate's directory).
pub(crate) fn workspace_root() -> PathBuf {
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    here.parent().map(PathBuf::from).unwrap_or(here)
}

/// The commit checked out at the workspace root (git HEAD), or `unknown` outside a git checkout.
pub(crate) fn git_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(workspace_root())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".into())
}

/// The lot of `--lot FILE` (a `parking_map.yml`-style file), or the bundled DLP lot without one.
pub(crate) fn load_lot(path: Option<&std::path::Path>) -> anyhow::Result<dlp_data::Lot> {
    match path {
        Some(p) => Ok(dlp_data::Lot::load(p)?),
        None => Ok(dlp_data::Lot::dlp()),
    }
}

/// Says on stderr which scenes an evaluation leaves out, and why.
pub(crate) fn report_skipped(skipped: &[(String, String)]) {
    for (scene, why) in skipped {
        eprintln!("skipping scene {scene}: {why}");
    }
}

/// Writes an output file atomically ([`fsio::write_atomic`], the workspace's one atomic write).
pub(crate) fn write_file(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    fsio::write_atomic(path, bytes).map_err(|(p, e)| anyhow::anyhow!("writing {}: {e}", p.display()))
}

/// Writes an intent evaluation's outputs into `dir`: `topk.csv`, `groups.csv` and the bar chart `topk.png`
/// (what `eval-intent` and the demo leave behind).
pub(crate) fn write_intent_eval(dir: &std::path::Path, e: &intent::eval::Evaluation) -> anyhow::Result<()> {
    write_file(&dir.join("topk.csv"), e.topk_csv.as_bytes())?;
    write_file(&dir.join("groups.csv"), e.groups_csv.as_bytes())?;
    write_file(
        &dir.join("topk.png"),
        &report::chart::topk_png(&e.cnn.bars(), &e.ekf.bars())?,
    )
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Demo => demo::run(),
        Command::Inspect(args) => inspect::run(&args),
        Command::Synth(args) => synth::run(&args),
        Command::Render(args) => render::run(&args),
        Command::Ci => ci::run(),
        Command::Fuzz(args) => fuzz::run(&args),
        Command::BenchRealtime(args) => bench_realtime::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::BenchModels(args) => bench_models::run(&args),
        Command::BenchPeer(args) => bench_peer::run(&args),
        Command::MeasureChild(args) => measure_child::run(&args),
        Command::TrainTrajectory(args) => train_trajectory::run(&args),
        Command::TrainIntent(args) => train_intent::run(&args),
        Command::EvalIntent(args) => eval_intent::run(&args),
        Command::EvalTrajectory(args) => eval_trajectory::run(&args),
    }
}

#[cfg(test)]
mod cli_tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Command, String> {
        Cli::try_parse_from(std::iter::once("xtask").chain(args.iter().copied()))
            .map(|c| c.command)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn nonsense_flag_values_are_refused_with_the_flag_named() {
        let base_ti = ["train-intent", "--data", "d", "--out", "o"];
        let base_tt = ["train-trajectory", "--data", "d", "--out", "o"];
        let base_et = ["eval-trajectory", "--data", "d"];
        for (base, flag, value) in [
            (&base_ti[..], "--lr", "NaN"),
            (&base_ti[..], "--lr", "-1"),
            (&base_ti[..], "--epochs", "0"),
            (&base_ti[..], "--val-fraction", "2"),
            (&base_ti[..], "--test-fraction", "-0.5"),
            (&base_ti[..], "--batch-size", "0"),
            (&base_tt[..], "--val-fraction", "1.5"),
            (&base_tt[..], "--every-frames", "0"),
            (&base_tt[..], "--batch", "0"),
            (&base_et[..], "--batch", "0"),
            (&base_et[..], "--k", "0"),
            (&["synth", "--out", "o"][..], "--scenes", "0"),
        ] {
            // `--flag=value`, so that clap reads a negative value as the flag's (not as another flag).
            let pair = format!("{flag}={value}");
            let mut args = base.to_vec();
            args.push(&pair);
            let err = match parse(&args) {
                Ok(_) => panic!("{args:?} was accepted"),
                Err(e) => e,
            };
            assert!(err.contains(flag), "{args:?}: {err}");
        }
        // --steps shapes the --instance report only: alone it is refused, naming the flag it needs.
        let err = match parse(&["inspect", "fixtures/scenes/FIX_0001", "--steps", "7"]) {
            Ok(_) => panic!("--steps without --instance was accepted"),
            Err(e) => e,
        };
        assert!(err.contains("--instance"), "{err}");
        // The defaults and sensible values still parse.
        assert!(parse(&base_ti).is_ok());
        assert!(parse(&[&base_tt[..], &["--val-fraction", "0.3", "--every-frames", "5"]].concat()).is_ok());
    }

    #[test]
    fn bench_realtime_refuses_a_replay_with_no_timed_frames_and_ignored_paths() {
        for args in [
            &["bench-realtime", "--minutes", "1"][..],
            &["bench-realtime", "--minutes", "NaN"][..],
            &["bench-realtime", "--untrained", "cpu,tiny", "--intent", "/nonexistent"][..],
        ] {
            let Ok(Command::BenchRealtime(a)) = parse(args) else {
                panic!("{args:?} did not parse as bench-realtime");
            };
            let err = bench_realtime::run(&a).expect_err("must be refused");
            let msg = err.to_string();
            assert!(msg.contains("--minutes") || msg.contains("--untrained"), "{msg}");
        }
    }
}
