//! Seeded mutation fuzzing on stable Rust of the readers that take a user's files: the five DLP scene files, the
//! lot YAML, run configs, `--split` manifests, checkpoints, base-map PNGs, scene caches and simulator sidecars
//! ([`targets`]), and any other reader
//! through [`fuzz_with`] (xtask fuzzes its command line so, with [`argv`]). Each execution mutates a valid input
//! ([`mutate`], [`png`] for PNGs) and runs the reader; a reader's error is the right answer, a panic or a run over
//! the time limit is a failure. Failures are grouped by their panic message and location, each with an input shrunk to a minimal
//! reproducer. `cargo xtask fuzz --target T --iters N --seed S` runs it; the same seed gives the same inputs.
//!
//! ```
//! let report = fuzzing::fuzz(fuzzing::Target::Manifest, 50, 1, &std::env::temp_dir())?;
//! assert_eq!((report.executions, report.failures.len()), (50, 0));
//! # Ok::<(), std::io::Error>(())
//! ```

pub mod argv;
pub mod mutate;
pub mod png;
pub mod targets;

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub use targets::{Target, TARGETS};

/// An execution slower than this is a hang.
pub const HANG_LIMIT: Duration = Duration::from_secs(5);

/// One distinct failure: its key (panic message and location, or `hang`), how often it was hit and the smallest
/// input found that still triggers it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Failure {
    /// The panic's message and location, or `hang (over 5 s)`.
    pub key: String,
    /// Executions that hit it.
    pub hits: u64,
    /// A minimal reproducer.
    pub input: Vec<u8>,
}

/// What a fuzz run did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FuzzReport {
    /// The target's name.
    pub target: String,
    /// Executions run.
    pub executions: u64,
    /// The slowest execution.
    pub slowest: Duration,
    /// The largest input executed, in bytes (what a memory bound is stated against).
    pub largest_input: usize,
    /// Distinct failures, by key.
    pub failures: Vec<Failure>,
}

/// A reader under test: called with an input and a scratch folder.
pub type Exec = Arc<dyn Fn(&[u8], &Path) + Send + Sync>;

/// How a valid input becomes a mutated one ([`mutate::mutate`] for text, [`png::mutate_png`] for PNGs).
pub type Mutator = fn(&[u8], &mut seeded::SplitMix64) -> Vec<u8>;

/// The outcome of one execution: fine, a panic with its key, or a hang.
fn run_once(exec: &Exec, input: &[u8], dir: &Path, last_panic: &Arc<Mutex<String>>) -> (Option<String>, Duration) {
    let (tx, rx) = mpsc::channel();
    let (input, dir, last, exec) = (
        input.to_vec(),
        dir.to_path_buf(),
        Arc::clone(last_panic),
        Arc::clone(exec),
    );
    let t0 = Instant::now();
    std::thread::spawn(move || {
        let outcome = catch_unwind(AssertUnwindSafe(|| exec(&input, &dir)));
        let key = outcome
            .err()
            .map(|_| last.lock().map(|k| k.clone()).unwrap_or_default());
        let _ = tx.send(key);
    });
    match rx.recv_timeout(HANG_LIMIT) {
        Ok(key) => (key, t0.elapsed()),
        // The thread is left running: a hang cannot be interrupted from outside.
        Err(_) => (Some(format!("hang (over {} s)", HANG_LIMIT.as_secs())), t0.elapsed()),
    }
}

/// Greedy shrinking: removes ever smaller chunks of `input` while the failure `key` still occurs.
fn shrink(exec: &Exec, input: &[u8], key: &str, dir: &Path, last: &Arc<Mutex<String>>) -> Vec<u8> {
    let mut best = input.to_vec();
    let mut chunk = best.len().div_ceil(2).max(1);
    let mut budget = 400;
    while chunk >= 1 && budget > 0 {
        let mut at = 0;
        let mut shrunk = false;
        while at < best.len() && budget > 0 {
            budget -= 1;
            let end = (at + chunk).min(best.len());
            let candidate = [&best[..at], &best[end..]].concat();
            if run_once(exec, &candidate, dir, last).0.as_deref() == Some(key) {
                best = candidate;
                shrunk = true;
            } else {
                at = end;
            }
        }
        if !shrunk {
            if chunk == 1 {
                break;
            }
            chunk /= 2;
        }
    }
    best
}

/// Runs `iters` mutated inputs through `target` (seeded by `seed`), using `scratch` for the files a target
/// writes. Panics of the target are caught (and kept off stderr while the run lasts).
pub fn fuzz(target: Target, iters: u64, seed: u64, scratch: &Path) -> std::io::Result<FuzzReport> {
    let exec: Exec = Arc::new(move |input: &[u8], dir: &Path| target.exec(input, dir));
    fuzz_with(
        target.name(),
        &target.corpus(),
        target.mutator(),
        exec,
        iters,
        seed,
        scratch,
    )
}

/// [`fuzz`] of any reader `exec`, from the valid inputs `corpus` changed by `mutator`.
pub fn fuzz_with(
    name: &str,
    corpus: &[Vec<u8>],
    mutator: Mutator,
    exec: Exec,
    iters: u64,
    seed: u64,
    scratch: &Path,
) -> std::io::Result<FuzzReport> {
    // The panic hook is the process's: one fuzz run at a time.
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = scratch.join(format!("fuzz-{name}-{}-{seed}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let last = Arc::new(Mutex::new(String::new()));
    let hook_last = Arc::clone(&last);
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        let at = info
            .location()
            .map(|l| format!("{}:{}", l.file(), l.line()))
            .unwrap_or_default();
        if let Ok(mut k) = hook_last.lock() {
            *k = format!("panic at {at}: {message}");
        }
    }));
    let mut rng = seeded::SplitMix64::new(seeded::mix(seed, 0xF022));
    let mut found: BTreeMap<String, (u64, Vec<u8>)> = BTreeMap::new();
    let mut slowest = Duration::ZERO;
    let mut largest_input = 0;
    for _ in 0..iters {
        let Some(base) = corpus.get(mutate::below(&mut rng, corpus.len())) else {
            break;
        };
        let input = mutator(base, &mut rng);
        largest_input = largest_input.max(input.len());
        let (failure, took) = run_once(&exec, &input, &dir, &last);
        slowest = slowest.max(took);
        if let Some(key) = failure {
            let entry = found.entry(key).or_insert((0, input.clone()));
            entry.0 += 1;
            if input.len() < entry.1.len() {
                entry.1 = input;
            }
        }
    }
    let failures = found
        .into_iter()
        .map(|(key, (hits, input))| {
            let input = if key.starts_with("hang") {
                input
            } else {
                shrink(&exec, &input, &key, &dir, &last)
            };
            Failure { key, hits, input }
        })
        .collect();
    std::panic::set_hook(previous);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(FuzzReport {
        target: name.to_string(),
        executions: iters,
        slowest,
        largest_input,
        failures,
    })
}
