//! `cargo xtask bench-peer`: the performance table of the README, issue 18's figures, in one command on one
//! machine: this binary's `bench-models` against the PyTorch peer `torch_bench.py`, in alternating child
//! processes, each process's peak memory read from the kernel, best of the rounds on each side, ratios.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use anyhow::Context;
use peer_bench::child::Invocation;
use peer_bench::compare::{self, Better, FigureSpec, Job, Pick};

/// Arguments of `bench-peer`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Runs of each side per figure; each figure's best run counts.
    #[arg(long, default_value_t = 2, value_parser = crate::cli::positive_count)]
    rounds: usize,
    /// Timed iterations per run (default: 3, and 5 for tf-infer).
    #[arg(long, value_parser = crate::cli::positive_count)]
    iters: Option<usize>,
    /// Which jobs to run.
    #[arg(long, value_delimiter = ',', default_values_t = JOBS.iter().map(|j| j.to_string()))]
    jobs: Vec<String>,
    /// The Python with PyTorch installed.
    #[arg(long, default_value = "python3")]
    python: OsString,
    /// The peer script (default: `shared/peers/torch_bench.py` in or beside the workspace).
    #[arg(long)]
    peer: Option<PathBuf>,
    /// Also write the readings of every round, the commands and the table as JSON here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run the peer with glibc's default allocator settings instead of ours (`GLIBC_TUNABLES` of
    /// `.cargo/config.toml`, which the peer gets by default so that both sides allocate alike). PyTorch ran
    /// slower without them on the AMD EPYC of the README's figures.
    #[arg(long)]
    peer_default_malloc: bool,
}

/// The jobs, in the README table's order.
const JOBS: [&str; 5] = ["cnn-fwd-400", "cnn-train-200", "cnn-train-400", "tf-train", "tf-infer"];

/// Our allocator and candle settings (`.cargo/config.toml`), which our side's figures are quoted with.
const OUR_ENV: [&str; 2] = [MALLOC_ENV, "CANDLE_NUM_THREADS"];

/// The allocator's settings: the peer's too unless `--peer-default-malloc`.
const MALLOC_ENV: &str = "GLIBC_TUNABLES";

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let peer_script = match &args.peer {
        Some(p) => p.clone(),
        None => default_peer()?,
    };
    anyhow::ensure!(peer_script.is_file(), "peer script {} not found", peer_script.display());
    let exe = std::env::current_exe().context("locating this binary")?;
    let threads = rayon::current_num_threads();
    let peer = Peer {
        python: &args.python,
        script: &peer_script,
        default_malloc: args.peer_default_malloc,
    };
    let jobs = args
        .jobs
        .iter()
        .map(|name| job(name, args.iters, &exe, &peer, threads))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let wrapper = Invocation::new(&exe, ["measure-child"]);
    let cpu = training::machine::cpu_model();
    for var in OUR_ENV.iter().filter(|v| std::env::var_os(v).is_none()) {
        eprintln!(
            "bench-peer: {var} is not set, so the runs lack the settings the figures are quoted with (ours, and \
             the peer's allocator); run it through cargo, which sets them from .cargo/config.toml: \
             `cargo run --release -p xtask -- bench-peer`"
        );
    }
    eprintln!("bench-peer on {cpu}, {threads} threads, {} rounds", args.rounds);
    let rows = compare::run(&jobs, args.rounds, Some(&wrapper), |c| eprintln!("  {c}"))?;
    let table = compare::markdown(&rows, "PyTorch");
    println!("{table}");
    if let Some(out) = &args.out {
        let report = serde_json::json!({
            "cpu": cpu,
            "threads": threads,
            "rounds": args.rounds,
            "peer_default_malloc": args.peer_default_malloc,
            "commit": crate::git_commit(),
            "jobs": jobs,
            "rows": rows,
            "table": table,
        });
        crate::write_file(out, serde_json::to_string_pretty(&report)?.as_bytes())?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

/// `shared/peers/torch_bench.py` inside the workspace or beside it.
fn default_peer() -> anyhow::Result<PathBuf> {
    let root = crate::workspace_root();
    let candidates = [
        root.join("shared/peers/torch_bench.py"),
        root.join("../shared/peers/torch_bench.py"),
    ];
    candidates.iter().find(|p| p.is_file()).cloned().ok_or_else(|| {
        anyhow::anyhow!(
            "no peer script at {} or {}: pass --peer PATH/torch_bench.py",
            candidates[0].display(),
            candidates[1].display()
        )
    })
}

/// How the peer runs.
struct Peer<'a> {
    python: &'a OsString,
    script: &'a Path,
    /// Without our allocator settings.
    default_malloc: bool,
}

/// Job `name`: our command, the peer's, and the figures read from them.
fn job(name: &str, iters: Option<usize>, exe: &Path, peer: &Peer<'_>, threads: usize) -> anyhow::Result<Job> {
    let (mode, size, batch, default_iters) = match name {
        "cnn-fwd-400" => ("cnn-fwd", 400, 32, 3),
        "cnn-train-200" => ("cnn-train", 200, 32, 3),
        "cnn-train-400" => ("cnn-train", 400, 32, 3),
        "tf-train" => ("tf-train", 100, 32, 3),
        "tf-infer" => ("tf-infer", 100, 1, 5),
        other => anyhow::bail!("unknown job {other:?} (one of {})", JOBS.join(", ")),
    };
    let iters = iters.unwrap_or(default_iters);
    let spec = |name: String, better, mode_ours: &str, field: &str, extras: &[&str]| FigureSpec {
        name,
        better,
        ours: Pick::new("candle", mode_ours, field),
        peer: Pick::new("torch", mode, field),
        extras: extras.iter().map(|s| s.to_string()).collect(),
    };
    let figures = match mode {
        "cnn-fwd" => vec![spec(
            format!("intent CNN forward, {size} px, batch {batch} (img/s)"),
            Better::Higher,
            mode,
            "img_per_s",
            &["ms_per_batch"],
        )],
        "cnn-train" => vec![spec(
            format!("intent CNN training step, {size} px, batch {batch} (samples/s)"),
            Better::Higher,
            mode,
            "samples_per_s",
            &["fwd_ms", "bwd_ms"],
        )],
        "tf-train" => vec![spec(
            format!("trajectory training step, 16 + 8 layers, {size} px, batch {batch} (samples/s)"),
            Better::Higher,
            mode,
            "samples_per_s",
            &["enc_ms", "dec_ms", "bwd_ms"],
        )],
        _ => vec![
            spec(
                format!("trajectory inference, {batch} sample, decoder re-run (ms)"),
                Better::Lower,
                mode,
                "latency_ms",
                &["encode_ms"],
            ),
            spec(
                format!("trajectory inference, {batch} sample, our cached decoder (ms)"),
                Better::Lower,
                "tf-infer-cached",
                "latency_ms",
                &[],
            ),
        ],
    };
    let (size, batch, iters) = (size.to_string(), batch.to_string(), iters.to_string());
    let ours = Invocation::new(
        exe,
        [
            "bench-models",
            "--modes",
            mode,
            "--sizes",
            &size,
            "--batch",
            &batch,
            "--iters",
            &iters,
            "--backends",
            "fast",
        ],
    );
    let mut peer_inv = Invocation::new(
        peer.python,
        [
            peer.script.as_os_str(),
            mode.as_ref(),
            size.as_ref(),
            batch.as_ref(),
            iters.as_ref(),
        ],
    );
    peer_inv
        .env_set
        .push(("TORCH_THREADS".into(), threads.to_string().into()));
    peer_inv.env_remove.push("CANDLE_NUM_THREADS".into());
    if peer.default_malloc {
        peer_inv.env_remove.push(MALLOC_ENV.into());
    }
    Ok(Job {
        ours,
        peer: peer_inv,
        figures,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_names_both_commands_and_its_figures() {
        let exe = Path::new("/bin/xtask");
        let python3 = OsString::from("python3");
        let peer = Peer {
            python: &python3,
            script: Path::new("/p/torch_bench.py"),
            default_malloc: false,
        };
        let all: Vec<Job> = JOBS
            .iter()
            .map(|n| job(n, None, exe, &peer, 2).expect("known job"))
            .collect();
        assert_eq!(all.iter().map(|j| j.figures.len()).sum::<usize>(), 6);
        let infer = &all[4];
        assert_eq!(
            infer.ours.display(),
            "/bin/xtask bench-models --modes tf-infer --sizes 100 --batch 1 --iters 5 --backends fast"
        );
        assert_eq!(
            infer.peer.display(),
            "TORCH_THREADS=2 python3 /p/torch_bench.py tf-infer 100 1 5"
        );
        assert_eq!(infer.peer.env_remove, [OsString::from("CANDLE_NUM_THREADS")]);
        assert_eq!(infer.figures[1].ours.mode, "tf-infer-cached");
        assert_eq!(infer.figures[1].peer.mode, "tf-infer");
        assert!(infer.figures.iter().all(|f| f.better == Better::Lower));
        let py = OsString::from("py");
        let plain = Peer {
            python: &py,
            script: Path::new("t.py"),
            default_malloc: true,
        };
        let train = job("cnn-train-400", Some(7), exe, &plain, 4).expect("known job");
        assert_eq!(train.peer.display(), "TORCH_THREADS=4 py t.py cnn-train 400 32 7");
        assert_eq!(
            train.peer.env_remove,
            OUR_ENV.map(OsString::from).iter().rev().cloned().collect::<Vec<_>>()
        );
        assert!(train.figures[0].name.contains("400 px"));
        let err = job("cnn-train-300", None, exe, &plain, 2).expect_err("unknown");
        assert!(err.to_string().contains("cnn-fwd-400"), "{err}");
    }
}
