//! `cargo xtask demo` runs on embedded defaults (generated scene, shipped weights) and writes its figures, GIF and
//! summary.

use std::process::Command;

#[test]
fn demo_runs_and_writes_figures_gif_and_summary() {
    // A figure left by an earlier run must not survive this one.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let demo_dir = root.join("target/demo");
    std::fs::create_dir_all(&demo_dir).expect("demo dir");
    let stale = demo_dir.join("lot_t999.9.png");
    std::fs::write(&stale, b"stale").expect("stale file");
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .arg("demo")
        .output()
        .expect("run demo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let wrote: Vec<&str> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("wrote "))
        .map(|l| l.split(" (").next().expect("path"))
        .collect();
    let (mut png, mut gif, mut md) = (0, 0, 0);
    for path in &wrote {
        let bytes = std::fs::read(path).expect("demo output exists");
        if path.ends_with(".png") {
            assert_eq!(&bytes[1..4], b"PNG", "{path}");
            png += 1;
        } else if path.ends_with(".gif") {
            assert_eq!(&bytes[..6], b"GIF89a", "{path}");
            gif += 1;
        } else if path.ends_with("summary.md") {
            let text = String::from_utf8_lossy(&bytes);
            // The intent table names the shipped model's preset, whatever its kind.
            let cfg: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(root.join("fixtures/models/intent/config.json")).expect("shipped config"),
            )
            .expect("config json");
            let preset = cfg["model"]["preset"].as_str().expect("preset");
            let row = format!("| shipped (`{preset}`) |");
            assert!(text.contains(&row) && text.contains("| EKF |"), "{row} in {text}");
            md += 1;
        }
    }
    assert!(png >= 4, "{stdout}");
    assert_eq!((gif, md), (1, 1), "{stdout}");
    assert!(stdout.contains("predicted "), "{stdout}");
    assert!(!stale.exists(), "a stale figure survived the demo");
}
