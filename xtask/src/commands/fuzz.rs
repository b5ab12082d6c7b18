//! `cargo xtask fuzz [--target T|all] [--iters N] [--seed S] [--out DIR] [--json]`: seeded mutation fuzzing of the
//! readers of users' files (`fuzzing`) and of this binary's own flags (target `cli`, whose parser lives here):
//! executions, distinct failures (panics and hangs over 5 s) and a minimised
//! reproducer for each, written to `DIR/<target>/failure-<k>.bin`. Exits with an error when anything failed.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::bail;
use clap::Parser;
use fuzzing::{Target, TARGETS};

/// Arguments of `cargo xtask fuzz`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// A target (scene, lot, run-config, manifest, checkpoint, base-map, cache, sidecar, cli) or `all`.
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
struct Which(Option<Pick>);

/// One target: a file reader of `fuzzing`, or the command line.
#[derive(Clone, Copy)]
enum Pick {
    Reader(Target),
    Cli,
}

/// The name of the command-line target.
const CLI: &str = "cli";

/// A target name, or `all`.
fn target(s: &str) -> Result<Which, String> {
    if s == "all" {
        return Ok(Which(None));
    }
    if s == CLI {
        return Ok(Which(Some(Pick::Cli)));
    }
    let known: Vec<&str> = TARGETS.iter().map(|(n, _)| *n).collect();
    Target::from_name(s)
        .map(|t| Which(Some(Pick::Reader(t))))
        .ok_or_else(|| format!("unknown target {s:?} (known: all, {}, {CLI})", known.join(", ")))
}

/// Valid command lines (one per subcommand and most flags), the `cli` target's corpus.
const COMMAND_LINES: &[&[&str]] = &[
    &["demo"],
    &[
        "inspect",
        "fixtures/scenes/FIX_0001",
        "--instance",
        "abc",
        "--steps",
        "10",
        "--json",
    ],
    &[
        "render",
        "fixtures/scenes/FIX_0001",
        "--frame",
        "50",
        "--out",
        "f.png",
        "--raw",
    ],
    &[
        "synth",
        "--out",
        "data/syn",
        "--scenes",
        "8",
        "--minutes",
        "6",
        "--seed",
        "3",
        "--audit",
        "--json",
    ],
    &[
        "train-intent",
        "--data",
        "d",
        "--out",
        "r",
        "--preset",
        "cpu",
        "--loss",
        "group-softmax",
        "--epochs",
        "2",
    ],
    &[
        "train-intent",
        "--data",
        "d",
        "--out",
        "r",
        "--split",
        "paper",
        "--lot",
        "l.yml",
        "--resume",
        "--lr",
        "0.01",
    ],
    &[
        "train-trajectory",
        "--data",
        "d",
        "--out",
        "r",
        "--preset",
        "small",
        "--variant",
        "full",
        "--optimizer",
        "adam",
    ],
    &[
        "train-trajectory",
        "--data",
        "d",
        "--out",
        "r",
        "--val-fraction",
        "0.3",
        "--every-frames",
        "5",
        "--restart",
    ],
    &[
        "eval-intent",
        "--data",
        "d",
        "--run",
        "r",
        "--split",
        "m.json",
        "--json",
    ],
    &["eval-trajectory", "--data", "d", "--json"],
    &["reproduce", "--scale", "small", "--restart"],
    &["bench-realtime", "--minutes", "3", "--json"],
    &["bench-models", "--backends", "fast"],
    &[
        "bench-peer",
        "--rounds",
        "3",
        "--jobs",
        "tf-train,tf-infer",
        "--out",
        "p.json",
    ],
    &["measure-child", "--", "sh", "-c", "true"],
    &["fuzz", "--target", "all", "--iters", "20000", "--seed", "1", "--json"],
    &["ci"],
];

/// Parses a NUL-joined command line as `cargo xtask` would (the value parsers run; no command does).
fn parse_command_line(input: &[u8], _: &Path) {
    let args = fuzzing::argv::split_argv(input);
    let _ = crate::Cli::try_parse_from(std::iter::once("xtask".to_string()).chain(args));
}

/// Fuzzes one target.
fn fuzz_one(pick: Pick, iters: u64, seed: u64) -> std::io::Result<fuzzing::FuzzReport> {
    let scratch = std::env::temp_dir();
    match pick {
        Pick::Reader(t) => fuzzing::fuzz(t, iters, seed, &scratch),
        Pick::Cli => {
            let corpus: Vec<Vec<u8>> = COMMAND_LINES.iter().map(|l| fuzzing::argv::join_argv(l)).collect();
            let exec: fuzzing::Exec = Arc::new(parse_command_line);
            fuzzing::fuzz_with(CLI, &corpus, fuzzing::argv::mutate_argv, exec, iters, seed, &scratch)
        }
    }
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| crate::workspace_root().join("target/fuzz"));
    let targets: Vec<Pick> = match args.target.0 {
        Some(t) => vec![t],
        None => TARGETS
            .iter()
            .map(|(_, t)| Pick::Reader(*t))
            .chain([Pick::Cli])
            .collect(),
    };
    let mut failed = 0;
    for pick in targets {
        training::memory::reset_peak_rss();
        let start_rss_mb = training::memory::peak_rss_bytes().map(|b| b as f64 / 1e6);
        let report = fuzz_one(pick, args.iters as u64, args.seed)?;
        let peak_rss_mb = training::memory::peak_rss_bytes().map(|b| b as f64 / 1e6);
        let name = report.target.as_str();
        for (k, f) in report.failures.iter().enumerate() {
            let path = out.join(name).join(format!("failure-{k}.bin"));
            crate::write_file(&path, &f.input)?;
            eprintln!("{name}: {} ({} hits), reproducer {}", f.key, f.hits, path.display());
        }
        failed += report.failures.len();
        let line = serde_json::json!({
            "target": name,
            "executions": report.executions,
            "failures": report.failures.len(),
            "slowest_ms": report.slowest.as_secs_f64() * 1e3,
            "largest_input_bytes": report.largest_input,
            "start_rss_mb": start_rss_mb,
            "peak_rss_mb": peak_rss_mb,
            "seed": args.seed,
        });
        if args.json {
            println!("{line}");
        } else {
            println!(
                "{name}: {} executions, {} distinct failures, slowest {:.1} ms, largest input {} B, peak RSS {}",
                report.executions,
                report.failures.len(),
                report.slowest.as_secs_f64() * 1e3,
                report.largest_input,
                peak_rss_mb.map_or("unknown".into(), |m| format!("{m:.1} MB")),
            );
        }
    }
    if failed > 0 {
        bail!("{failed} distinct failures (reproducers under {})", out.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_corpus_command_line_parses_and_a_short_cli_run_finds_nothing() {
        for line in COMMAND_LINES {
            let argv = std::iter::once("xtask").chain(line.iter().copied());
            if let Err(e) = crate::Cli::try_parse_from(argv) {
                panic!("{line:?} is not a valid command line: {e}");
            }
        }
        let report = fuzz_one(Pick::Cli, 300, 5).expect("fuzz");
        assert_eq!((report.target.as_str(), report.executions), (CLI, 300));
        assert!(report.failures.is_empty(), "{:#?}", report.failures);
    }
}
