//! `cargo xtask bench-peer`'s refusals before anything runs, and its hidden wrapper `measure-child`, which each
//! measured run goes through.

use std::process::{Command, Output};

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .output()
        .expect("run")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn measure_child_passes_output_and_exit_code_through_and_prints_the_peak() {
    let out = xtask(&[
        "measure-child",
        "--",
        "dd",
        "if=/dev/zero",
        "of=/dev/null",
        "bs=64M",
        "count=1",
        "status=none",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    let kib: u64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix(peer_bench::child::PEAK_RSS_MARKER))
        .expect("the marker line")
        .parse()
        .expect("KiB");
    assert!(kib >= 64 * 1024, "dd's 64 MiB block: {kib} KiB");
    let out = xtask(&["measure-child", "--", "sh", "-c", "echo hi; exit 4"]);
    assert_eq!(out.status.code(), Some(4));
    assert!(text(&out.stdout).starts_with("hi\n"), "{}", text(&out.stdout));
    // Output without a final newline keeps its last line, and the marker still has a line of its own (the
    // form bench-peer uses: no `--`).
    let out = xtask(&["measure-child", "sh", "-c", "printf no-newline"]);
    let stdout = text(&out.stdout);
    assert!(stdout.lines().any(|l| l == "no-newline"), "{stdout}");
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with(peer_bench::child::PEAK_RSS_MARKER)),
        "{stdout}"
    );
}

#[test]
fn bench_peer_refuses_a_missing_peer_or_an_unknown_job_before_running() {
    let out = xtask(&["bench-peer", "--peer", "/nonexistent/torch_bench.py"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("peer script /nonexistent/torch_bench.py not found"),
        "{}",
        text(&out.stderr)
    );
    let script = std::env::temp_dir().join(format!("peer-cli-{}.py", std::process::id()));
    std::fs::write(&script, "").expect("temp script");
    let out = xtask(&[
        "bench-peer",
        "--peer",
        script.to_str().expect("utf-8"),
        "--jobs",
        "cnn-train-300",
    ]);
    let _ = std::fs::remove_file(&script);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("unknown job \"cnn-train-300\""),
        "{}",
        text(&out.stderr)
    );
}
