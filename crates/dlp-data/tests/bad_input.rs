//! Malformed input gives a typed error naming the file and the token or field; never a panic.

mod common;

use std::path::Path;

use dlp_data::{Error, Scene};

/// Copies FIX_0002 into a temp dir, applies `edit` to the file with `suffix`, and loads it.
fn load_edited(suffix: &str, edit: impl FnOnce(String) -> String) -> (tempfile::TempDir, Error) {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = common::copy_scene("FIX_0002", dir.path());
    let path = dir.path().join(format!("FIX_0002{suffix}"));
    let text = std::fs::read_to_string(&path).expect("read");
    std::fs::write(&path, edit(text)).expect("write");
    let err = Scene::load_json(&prefix).expect_err("edited scene must not load");
    (dir, err)
}

fn names_file(err: &Error, suffix: &str) {
    let msg = err.to_string();
    assert!(
        msg.contains(&format!("FIX_0002{suffix}")),
        "error does not name the file: {msg}"
    );
}

fn first_instance_token(text: &str) -> String {
    text[2..42].to_owned()
}

#[test]
fn missing_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = common::copy_scene("FIX_0002", dir.path());
    std::fs::remove_file(dir.path().join("FIX_0002_agents.json")).expect("rm");
    let err = Scene::load_json(&prefix).expect_err("missing file");
    assert!(matches!(err, Error::Io { .. }), "{err:?}");
    names_file(&err, "_agents.json");
}

#[test]
fn truncated_json_names_the_record() {
    let (_d, err) = load_edited("_instances.json", |t| t[..t.len() / 2].to_owned());
    assert!(matches!(err, Error::Json { .. }), "{err:?}");
    names_file(&err, "_instances.json");
}

#[test]
fn wrong_field_type_names_token_and_field() {
    let mut tok = String::new();
    let (_d, err) = load_edited("_instances.json", |t| {
        tok = first_instance_token(&t);
        t.replacen("\"speed\": ", "\"speed\": \"fast\", \"x\": ", 1)
    });
    let msg = err.to_string();
    assert!(matches!(err, Error::Json { .. }), "{err:?}");
    assert!(msg.contains(&tok) && msg.contains("speed"), "{msg}");
}

#[test]
fn missing_field_names_token() {
    let mut tok = String::new();
    let (_d, err) = load_edited("_instances.json", |t| {
        tok = first_instance_token(&t);
        t.replacen("\"heading\": ", "\"headin\": ", 1)
    });
    let msg = err.to_string();
    assert!(msg.contains(&tok) && msg.contains("heading"), "{msg}");
}

#[test]
fn nan_and_infinity_are_rejected() {
    for bad in ["NaN", "Infinity", "1e999"] {
        let (_d, err) = load_edited("_instances.json", |t| {
            t.replacen("\"heading\": ", &format!("\"heading\": {bad}, \"h\": "), 1)
        });
        names_file(&err, "_instances.json");
    }
}

#[test]
fn negative_size_and_speed() {
    let (_d, err) = load_edited("_agents.json", |t| t.replacen("\"size\": [", "\"size\": [-", 1));
    match &err {
        Error::InvalidField { field, .. } => assert_eq!(field, "size"),
        other => panic!("{other:?}"),
    }
    let (_d, err) = load_edited("_instances.json", |t| {
        let i = t.find("\"speed\": ").expect("speed") + 9;
        format!("{}-{}", &t[..i], &t[i..])
    });
    match &err {
        Error::InvalidField { field, token, .. } => {
            assert_eq!(field, "speed");
            assert_eq!(token.len(), 40);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn bad_token_string() {
    let (_d, err) = load_edited("_instances.json", |t| {
        t.replacen("\"agent_token\": \"", "\"agent_token\": \"zz", 1)
    });
    match &err {
        Error::InvalidField { field, .. } => assert_eq!(field, "agent_token"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn dangling_agent_token() {
    let (_d, err) = load_edited("_instances.json", |t| {
        let i = t.find("\"agent_token\": \"").expect("agent") + 16;
        format!("{}{}{}", &t[..i], "0".repeat(40), &t[i + 40..])
    });
    match &err {
        Error::DanglingToken { field, target_kind, .. } => {
            assert_eq!((field.as_str(), *target_kind), ("agent_token", "agent"))
        }
        other => panic!("{other:?}"),
    }
    names_file(&err, "_instances.json");
}

#[test]
fn dangling_frame_instance() {
    let (_d, err) = load_edited("_frames.json", |t| {
        let i = t.find("\"instances\": [\"").expect("instances") + 15;
        format!("{}{}{}", &t[..i], "f".repeat(40), &t[i + 40..])
    });
    assert!(
        matches!(
            err,
            Error::DanglingToken {
                target_kind: "instance",
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn duplicate_token() {
    let (_d, err) = load_edited("_agents.json", |t| {
        // Repeat the first record under its own key.
        let end = t.find("}, \"").map(|i| i + 1).expect("two agents");
        format!("{}, {}", &t[..end], &t[1..])
    });
    assert!(matches!(err, Error::DuplicateToken { .. }), "{err:?}");
}

#[test]
fn key_differs_from_record_token() {
    let (_d, err) = load_edited("_obstacles.json", |t| format!("{{\"{}{}", "1".repeat(40), &t[42..]));
    assert!(matches!(err, Error::KeyMismatch { .. }), "{err:?}");
}

#[test]
fn frames_out_of_order() {
    // Swap the timestamps of two consecutive frames.
    let (_d, err) = load_edited("_frames.json", |t| {
        t.replacen("\"timestamp\": 0.04", "\"timestamp\": 9.99", 1)
    });
    assert!(matches!(err, Error::FrameOrder { .. }), "{err:?}");
    names_file(&err, "_frames.json");
}

#[test]
fn dangling_instance_next_is_tolerated_and_counted() {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = common::copy_scene("FIX_0002", dir.path());
    let path = dir.path().join("FIX_0002_instances.json");
    let text = std::fs::read_to_string(&path).expect("read");
    // Point the last instance's `next` (""), of the first agent, at a missing token.
    let fixed = text.replacen("\"next\": \"\"", &format!("\"next\": \"{}\"", "a".repeat(40)), 1);
    std::fs::write(&path, fixed).expect("write");
    let scene = Scene::load_json(&prefix).expect("dangling next is tolerated");
    assert_eq!(scene.dangling_links(), 1);
    let agent = scene.agents()[0].token;
    let chain = scene.agent_instances(agent).expect("chain");
    assert_eq!(chain.len(), chain.len().min(scene.instances().len()));
    assert!(scene.future_traj(chain[0].token, 0.02).is_ok());
}

#[test]
fn not_a_file_path() {
    let err = Scene::load_json(Path::new("/nonexistent/dir/X")).expect_err("no files");
    assert!(err.to_string().contains("/nonexistent/dir/X_scene.json"), "{err}");
}

#[test]
fn coordinates_and_sizes_beyond_any_lot_are_rejected() {
    // Finite but absurd values (a corrupt file) would overflow pixel arithmetic in the rasterizer.
    for (suffix, from, to, field) in [
        (
            "_instances.json",
            "\"coords\": [",
            "\"coords\": [1e9, 0.0], \"c\": [",
            "coords",
        ),
        (
            "_instances.json",
            "\"coords\": [",
            "\"coords\": [3.0, -123456789.0], \"c\": [",
            "coords",
        ),
        (
            "_obstacles.json",
            "\"coords\": [",
            "\"coords\": [1e300, 0.0], \"c\": [",
            "coords",
        ),
        (
            "_agents.json",
            "\"size\": [",
            "\"size\": [1e300, 1.0], \"s\": [",
            "size",
        ),
        (
            "_obstacles.json",
            "\"size\": [",
            "\"size\": [4.0, 2e3], \"s\": [",
            "size",
        ),
    ] {
        let (_d, err) = load_edited(suffix, |t| t.replacen(from, to, 1));
        names_file(&err, suffix);
        match &err {
            Error::InvalidField {
                field: f,
                reason,
                token,
                ..
            } => {
                assert_eq!(f, field, "{err}");
                assert!(reason.contains("plausible"), "{err}");
                assert_eq!(token.len(), 40, "{err}");
            }
            other => panic!("{suffix} {to}: {other:?}"),
        }
    }
}
