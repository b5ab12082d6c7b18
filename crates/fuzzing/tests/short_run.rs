//! A short fuzz run of every target finds no panic and no hang (CI's budget; the long run is quoted in
//! docs/RESULTS.md), the same seed gives the same report, and a planted panic is caught, keyed and shrunk.

use fuzzing::{fuzz, Target, TARGETS};

#[test]
fn every_target_survives_a_short_run() {
    let scratch = tempfile::tempdir().expect("tempdir");
    for (name, target) in TARGETS {
        let iters = if target == Target::Checkpoint { 100 } else { 300 };
        let report = fuzz(target, iters, 7, scratch.path()).expect("fuzz");
        assert_eq!(report.executions, iters, "{name}");
        assert!(report.failures.is_empty(), "{name}: {:#?}", report.failures);
    }
}

#[test]
fn a_planted_panic_is_caught_keyed_and_shrunk_and_runs_repeat_by_seed() {
    let scratch = tempfile::tempdir().expect("tempdir");
    let corpus = vec![br#"{"a": [1, 2, 3], "b": "text"}"#.to_vec()];
    let exec: fuzzing::Exec = std::sync::Arc::new(|input: &[u8], _: &std::path::Path| {
        if input.windows(2).any(|w| w == b"[[") {
            panic!("two brackets");
        }
    });
    let a = fuzzing::fuzz_with(
        "planted",
        &corpus,
        fuzzing::mutate::mutate,
        exec.clone(),
        400,
        3,
        scratch.path(),
    )
    .expect("fuzz");
    assert_eq!(a.failures.len(), 1, "{:#?}", a.failures);
    let f = &a.failures[0];
    assert!(
        f.key.contains("two brackets") && f.key.contains("short_run.rs"),
        "{}",
        f.key
    );
    assert_eq!(f.input, b"[[", "shrunk to the two bytes that matter");
    let b = fuzzing::fuzz_with(
        "planted",
        &corpus,
        fuzzing::mutate::mutate,
        exec,
        400,
        3,
        scratch.path(),
    )
    .expect("again");
    assert_eq!((a.failures, a.executions), (b.failures, b.executions));
}
