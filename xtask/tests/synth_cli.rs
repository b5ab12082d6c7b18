//! The machine-readable contract of `cargo xtask synth`, with the audit.

use std::process::Command;

use serde_json::Value;

#[test]
fn synth_json_reports_stats_and_the_audit() {
    let dir = std::env::temp_dir().join(format!("xtask-synth-cli-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(["synth", "--out"])
        .arg(&dir)
        .args(["--minutes", "0.5", "--seed", "3", "--audit", "--json"])
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("SYN_0001: audit clean"), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let v: Value = serde_json::from_str(stdout.lines().last().expect("a line")).expect("last line is JSON");
    let scene = &v["scenes"][0];
    assert_eq!(scene["frames"], 750);
    let audit = &scene["audit"];
    assert_eq!(audit["frames_checked"], 750);
    for key in [
        "vehicle_overlaps",
        "obstacle_overlaps",
        "speeding",
        "hard_acceleration",
        "heading_jumps",
        "off_pavement",
    ] {
        assert_eq!(audit[key]["count"], 0, "{key}: {audit}");
    }
    assert!(dir.join("SYN_0001_scene.json").is_file());
    std::fs::remove_dir_all(&dir).ok();
}
