//! `cargo xtask demo` runs on embedded defaults and writes its pictures.

use std::process::Command;

#[test]
fn demo_runs_and_writes_pngs() {
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .arg("demo")
        .output()
        .expect("run demo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("364 spots, 258 waypoints"), "{stdout}");
    assert!(stdout.contains("ends in spot 78"), "{stdout}");
    for line in stdout.lines().filter_map(|l| l.strip_prefix("wrote ")) {
        let path = line.split(" (").next().expect("path");
        let bytes = std::fs::read(path).expect("demo output exists");
        assert_eq!(&bytes[1..4], b"PNG", "{path}");
    }
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("wrote ")).count(),
        2,
        "{stdout}"
    );
}
