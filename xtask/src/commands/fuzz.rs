//! `cargo xtask fuzz [--target T|all] [--iters N] [--seed S] [--out DIR] [--json]`: seeded mutation fuzzing of the
//! readers of users' files (`fuzzing`): executions, distinct failures (panics and hangs over 5 s) and a minimised
//! reproducer for each, written to `DIR/<target>/failure-<k>.bin`. Exits with an error when anything failed.

use std::path::PathBuf;

use anyhow::bail;
use fuzzing::{Target, TARGETS};

/// Arguments of `cargo xtask fuzz`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// A target (scene, lot, run-config, manifest, checkpoint) or `all`.
    #[arg(long, default_value = "all", value_parser = target)]
    target: Which,
    /// Executions per target.
    #[arg(long, default_value_t = 10_000, value_parser = crate::cli::positive_count)]
    iters: usize,
    /// Seed of the mutations (the same seed runs the same inputs).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where reproducers go (default: target/fuzz).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print one JSON object per target.
    #[arg(long)]
    json: bool,
}

/// The targets of a run: one, or all (`None`).
#[derive(Clone, Copy)]
struct Which(Option<Target>);

/// A target name, or `all`.
fn target(s: &str) -> Result<Which, String> {
    if s == "all" {
        return Ok(Which(None));
    }
    let known: Vec<&str> = TARGETS.iter().map(|(n, _)| *n).collect();
    Target::from_name(s)
        .map(|t| Which(Some(t)))
        .ok_or_else(|| format!("unknown target {s:?} (known: all, {})", known.join(", ")))
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::workspace_root().join("target/fuzz"));
    let targets: Vec<Target> = match args.target.0 {
        Some(t) => vec![t],
        None => TARGETS.iter().map(|(_, t)| *t).collect(),
    };
    let mut failed = 0;
    for t in targets {
        let report = fuzzing::fuzz(t, args.iters as u64, args.seed, &std::env::temp_dir())?;
        for (k, f) in report.failures.iter().enumerate() {
            let path = out.join(t.name()).join(format!("failure-{k}.bin"));
            crate::write_file(&path, &f.input)?;
            eprintln!(
                "{}: {} ({} hits), reproducer {}",
                t.name(),
                f.key,
                f.hits,
                path.display()
            );
        }
        failed += report.failures.len();
        let line = serde_json::json!({
            "target": t.name(),
            "executions": report.executions,
            "failures": report.failures.len(),
            "slowest_ms": report.slowest.as_secs_f64() * 1e3,
            "seed": args.seed,
        });
        if args.json {
            println!("{line}");
        } else {
            println!(
                "{}: {} executions, {} distinct failures, slowest {:.1} ms",
                t.name(),
                report.executions,
                report.failures.len(),
                report.slowest.as_secs_f64() * 1e3
            );
        }
    }
    if failed > 0 {
        bail!("{failed} distinct failures (reproducers under {})", out.display());
    }
    Ok(())
}
