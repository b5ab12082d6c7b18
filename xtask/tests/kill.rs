//! Kill tests: each trainer runs as a child process (the `xtask` binary, as a user runs it), is killed with SIGKILL
//! at seeded random moments (before its first checkpoint, mid-epoch, while a checkpoint or the log is written) and
//! resumed with `--resume` after each kill, until it finishes. Its final checkpoint (weights and optimizer state),
//! best weights and log (less the timing columns) must equal an uninterrupted run's, bit for bit.
//!
//! `KILL_POINTS` sets the kills per trainer (default 3, for CI); the long run quoted in the docs used 20.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use candle_core::{DType, Device};

fn xtask(args: &[String]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_xtask"));
    c.args(args).stdout(Stdio::null()).stderr(Stdio::null());
    c
}

fn s(v: &[&str]) -> Vec<String> {
    v.iter().map(|x| x.to_string()).collect()
}

/// Three two-minute generated scenes in `dir`.
fn data(dir: &Path) {
    let d = dir.display().to_string();
    let status = xtask(&s(&[
        "synth",
        "--out",
        &d,
        "--scenes",
        "3",
        "--minutes",
        "1",
        "--seed",
        "3",
    ]))
    .status()
    .expect("synth");
    assert!(status.success());
}

/// The command line of a trainer writing into `out` (without `--resume`), `epochs` epochs without early stopping.
fn trainer(which: &str, data: &Path, out: &Path, root: &Path, epochs: usize) -> Vec<String> {
    let (d, o, e) = (
        data.display().to_string(),
        out.display().to_string(),
        epochs.to_string(),
    );
    let mut cmd = match which {
        "trajectory" => s(&[
            "train-trajectory",
            "--preset",
            "tiny",
            "--optimizer",
            "adam",
            "--batch",
            "8",
        ]),
        _ => {
            // The `cpu` preset at 32 px.
            let mut cfg = intent::IntentConfig::preset("cpu").expect("preset");
            cfg.raster.size_px = 32;
            cfg.raster.resolution_m_per_px = 1.25;
            cfg.raster.spot_window_half_px = 1;
            cfg.raster.tail_steps = 2;
            let path = root.join("tiny-intent.json");
            std::fs::write(&path, serde_json::to_string(&cfg).expect("json")).expect("config");
            let c = path.display().to_string();
            let mut cmd = s(&["train-intent", "--preset", "cpu", "--config", &c, "--loss", "bce"]);
            cmd.extend(s(&["--batch-size", "16", "--max-val-samples", "8"]));
            cmd
        }
    };
    cmd.extend(s(&[
        "--data",
        &d,
        "--out",
        &o,
        "--epochs",
        &e,
        "--patience",
        &e,
        "--max-samples",
        "40",
    ]));
    cmd.extend(s(&["--val-fraction", "0.34", "--test-fraction", "0", "--seed", "3"]));
    cmd
}

/// Every tensor of a safetensors file as raw f32 bits.
fn tensors(path: &Path) -> BTreeMap<String, Vec<u32>> {
    training::checkpoint::load_tensors(path, &Device::Cpu)
        .expect("tensors")
        .into_iter()
        .map(|(k, t)| {
            let v: Vec<f32> = t
                .to_dtype(DType::F32)
                .and_then(|t| t.flatten_all()?.to_vec1())
                .expect("values");
            (k, v.iter().map(|x| x.to_bits()).collect())
        })
        .collect()
}

/// The log without its last two columns (`items_per_s`, `train_s`: timings).
fn log(run: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(run.join("log.csv")).expect("log");
    text.lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            cells[..cells.len() - 2].join(",")
        })
        .collect()
}

/// `cmd`, with `--resume` once the run in `out` has started (its config exists).
fn start_or_resume(cmd: &[String], out: &Path) -> Vec<String> {
    let mut args = cmd.to_vec();
    if out.join("config.json").exists() {
        args.push("--resume".into());
    }
    args
}

/// Runs `cmd` in `out`, killing it at `kills` seeded moments and resuming after each, then lets it finish; with
/// `(start, epoch)` the time a start and an epoch take, a kill lands between `start / 2` and `start + 2·epoch` after
/// the spawn. Returns how many kills hit a running trainer.
fn run_with_kills(cmd: &[String], out: &Path, kills: usize, (start, epoch): (Duration, Duration), seed: u64) -> usize {
    let mut rng = seeded::SplitMix64::new(seed);
    let (mut hits, mut early) = (0, 0);
    for _ in 0..kills {
        let args = start_or_resume(cmd, out);
        let mut child = xtask(&args).spawn().expect("spawn trainer");
        let at = start.mul_f64(0.5) + (start.mul_f64(0.5) + epoch * 2).mul_f64(rng.unit_f64());
        let t0 = Instant::now();
        let finished = loop {
            if let Some(status) = child.try_wait().expect("wait") {
                assert!(status.success(), "{args:?} failed before its kill ({status})");
                break true;
            }
            if t0.elapsed() >= at {
                child.kill().expect("SIGKILL");
                child.wait().expect("reap");
                break false;
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        if finished {
            // The run completed before this kill: resuming a finished run must be a no-op.
            continue;
        }
        hits += 1;
        if !out.join("checkpoint.safetensors").exists() {
            early += 1;
        }
    }
    eprintln!("  {early} of the kills came before the run's first checkpoint");
    let args = start_or_resume(cmd, out);
    assert!(xtask(&args).status().expect("final run").success(), "{args:?}");
    hits
}

fn killed_run_equals_uninterrupted(which: &str, seed: u64) {
    let kills: usize = std::env::var("KILL_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let root = tempfile::tempdir().expect("tempdir");
    let d = root.path().join("data");
    data(&d);
    let (straight, killed): (PathBuf, PathBuf) = (root.path().join("straight"), root.path().join("killed"));
    // As many epochs as kills (at least 3). A resume of the finished run costs what every start costs (loading the
    // scenes, building the model, reading the checkpoint): each kill lands from halfway through that start
    // up to two epochs after it, so kills hit the start, the first epoch (before any checkpoint), mid-epoch and
    // mid-write, and every kill hits a running trainer.
    let epochs = kills.max(3);
    let t0 = Instant::now();
    let cmd = trainer(which, &d, &straight, root.path(), epochs);
    assert!(xtask(&cmd).status().expect("straight run").success());
    let span = t0.elapsed();
    let t1 = Instant::now();
    let mut again = cmd.clone();
    again.push("--resume".into());
    assert!(xtask(&again).status().expect("resume of a finished run").success());
    let start = t1.elapsed();
    let epoch = span.saturating_sub(start).div_f64(epochs as f64);
    let hits = run_with_kills(
        &trainer(which, &d, &killed, root.path(), epochs),
        &killed,
        kills,
        (start, epoch),
        seed,
    );
    assert!(hits > 0 || kills == 0, "{which}: no kill hit a running trainer");
    for file in ["checkpoint.safetensors", "model.safetensors"] {
        let (a, b) = (tensors(&straight.join(file)), tensors(&killed.join(file)));
        assert_eq!(a.len(), b.len(), "{which} {file}");
        for (name, bits) in &a {
            assert!(
                b.get(name) == Some(bits),
                "{which} {file}: {name} differs after {hits} kills"
            );
        }
    }
    assert_eq!(log(&straight), log(&killed), "{which}: log after {hits} kills");
    let strays: Vec<_> = std::fs::read_dir(&killed)
        .expect("list")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    // A kill mid-write leaves its temporary file; the resumed run removes it when it starts.
    assert!(strays.is_empty(), "{which}: temporary files left: {strays:?}");
    eprintln!(
        "kill test {which}: {hits} of {kills} kills hit a running trainer ({epochs} epochs in {:.2} s uninterrupted, \
         a start {:.2} s, an epoch {:.3} s); bit-identical; leftover temporary files: {strays:?}",
        span.as_secs_f64(),
        start.as_secs_f64(),
        epoch.as_secs_f64()
    );
}

#[cfg(unix)]
#[test]
fn a_trajectory_run_killed_and_resumed_ends_bit_identical() {
    killed_run_equals_uninterrupted("trajectory", 17);
}

#[cfg(unix)]
#[test]
fn an_intent_run_killed_and_resumed_ends_bit_identical() {
    killed_run_equals_uninterrupted("intent", 29);
}
