//! `cargo xtask`: the project's pipelines (demo, inspect, synth, render, bench-models, ci). Only this binary uses `anyhow`.

mod bench_models;
mod bench_realtime;
mod ci;
mod demo;
mod eval_intent;
mod eval_trajectory;
mod fsio;
mod inspect;
#[cfg(test)]
mod regression;
mod render;
mod reproduce;
// Used by the training pipelines (train-intent, train-trajectory).
#[allow(dead_code)]
mod runlog;
mod synth;
mod train_intent;
mod train_trajectory;
mod viz;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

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
    /// What CI runs: fmt check, clippy -D warnings on all targets, tests, docs with warnings denied.
    Ci,
}

/// The workspace root (the parent of this crate's directory).
pub(crate) fn workspace_root() -> PathBuf {
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    here.parent().map(PathBuf::from).unwrap_or(here)
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Demo => demo::run(),
        Command::Inspect(args) => inspect::run(&args),
        Command::Synth(args) => synth::run(&args),
        Command::Render(args) => render::run(&args),
        Command::Ci => ci::run(),
        Command::BenchRealtime(args) => bench_realtime::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::BenchModels(args) => bench_models::run(&args),
        Command::TrainTrajectory(args) => train_trajectory::run(&args),
        Command::TrainIntent(args) => train_intent::run(&args),
        Command::EvalIntent(args) => eval_intent::run(&args),
        Command::EvalTrajectory(args) => eval_trajectory::run(&args),
    }
}
