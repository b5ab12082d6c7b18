//! The machine-readable contract of `cargo xtask inspect`.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn inspect(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .arg("inspect")
        .args(args)
        .current_dir(root())
        .output()
        .expect("run");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn last_json(stdout: &str) -> Value {
    serde_json::from_str(stdout.lines().last().expect("a line")).expect("last line is JSON")
}

#[test]
fn scene_summary_json() {
    let (ok, out, err) = inspect(&["fixtures/scenes/FIX_0001", "--json"]);
    assert!(ok, "{err}");
    let v = last_json(&out);
    assert_eq!(v["scene_token"], "c0baf2918661111668ef39fc6ea1b6cd6f4e564d");
    assert_eq!(v["frames"], 100);
    assert_eq!(v["agents"], 7);
    assert_eq!(v["instances"], 465);
    assert_eq!(v["obstacles"], 5);
    assert!((v["duration_s"].as_f64().expect("f64") - 3.96).abs() < 1e-9);
}

#[test]
fn instance_json_matches_the_toolkit() {
    let golden: Value =
        serde_json::from_str(&std::fs::read_to_string(root().join("fixtures/scenes/golden.json")).expect("golden"))
            .expect("parses");
    let has_5_steps = |key: &str, tok: &str| {
        golden[key]
            .as_array()
            .expect("cases")
            .iter()
            .any(|c| c["instance"] == tok && c["timesteps"] == 5)
    };
    // Agent 2 of FIX_0001 reverses out of its spot: a negative signed speed.
    let (tok, speed) = golden["signed_speed"]
        .as_object()
        .expect("object")
        .iter()
        .find(|(t, v)| {
            v.as_f64().expect("f64") < -0.5 && has_5_steps("agent_past", t) && has_5_steps("agent_future", t)
        })
        .expect("a reversing instance with 5-step goldens");
    let (ok, out, err) = inspect(&["fixtures/scenes/FIX_0001", "--instance", tok, "--json"]);
    assert!(ok, "{err}");
    let v = last_json(&out);
    assert_eq!(v["instance_token"], tok.as_str());
    assert_eq!(v["signed_speed"], *speed);
    assert_eq!(v["mode"], golden["inst_mode"][tok]);
    let find = |key: &str| {
        golden[key]
            .as_array()
            .expect("cases")
            .iter()
            .find(|c| c["instance"] == tok.as_str() && c["timesteps"] == 5)
            .map(|c| c["result"].clone())
            .expect("golden case")
    };
    assert_eq!(v["past"], find("agent_past"));
    assert_eq!(v["future"], find("agent_future"));
    assert!(v["future_traj"]
        .as_array()
        .expect("rows")
        .iter()
        .all(|r| r.as_array().map(Vec::len) == Some(4)));
}

#[test]
fn bad_prefix_fails_naming_the_file() {
    let (ok, _, err) = inspect(&["fixtures/scenes/NOPE", "--json"]);
    assert!(!ok);
    assert!(err.contains("NOPE_scene.json"), "{err}");
    let (ok, _, err) = inspect(&["fixtures/scenes/FIX_0001", "--instance", "xyz"]);
    assert!(!ok);
    assert!(err.contains("xyz"), "{err}");
}

#[test]
fn a_tolerated_dangling_link_is_named_on_stderr_and_listed_in_the_json() {
    let dir = tempfile::tempdir().expect("tempdir");
    for suffix in dlp_data::paths::SUFFIXES {
        let from = root().join(format!("fixtures/scenes/FIX_0001{suffix}"));
        std::fs::copy(from, dir.path().join(format!("GAP_0001{suffix}"))).expect("copy");
    }
    let path = dir.path().join("GAP_0001_instances.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&path).expect("read")).expect("json");
    let missing = "ab".repeat(20);
    let (token, record) = v
        .as_object_mut()
        .expect("keyed")
        .iter_mut()
        .find(|(_, r)| r["next"] == "")
        .expect("an instance ending its track");
    let token = token.clone();
    record["next"] = Value::String(missing.clone());
    std::fs::write(&path, serde_json::to_vec(&v).expect("encode")).expect("write");
    let prefix = dir.path().join("GAP_0001");
    let (ok, out, err) = inspect(&[prefix.to_str().expect("utf-8"), "--json"]);
    assert!(ok, "a dangling link is tolerated: {err}");
    for part in [
        "GAP_0001_instances.json",
        token.as_str(),
        "field `next`",
        missing.as_str(),
    ] {
        assert!(err.contains(part), "stderr names {part}: {err}");
    }
    let v = last_json(&out);
    assert_eq!(v["dangling_links"], 1);
    assert_eq!(v["dangling"][0]["instance"], token.as_str());
    assert_eq!(v["dangling"][0]["field"], "next");
    assert_eq!(v["dangling"][0]["target"], missing.as_str());
}
