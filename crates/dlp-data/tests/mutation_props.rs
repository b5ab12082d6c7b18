//! Property tests: mutated scene files and lot files give an error or a valid result, never a panic or a hang.

mod common;

use dlp_data::lot::Lot;
use dlp_data::Scene;
use proptest::prelude::*;

/// One edit of a byte string.
#[derive(Debug, Clone)]
enum Mutation {
    Truncate(usize),
    Flip(usize, u8),
    Delete(usize, usize),
    Insert(usize, Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let junk = prop::collection::vec(
        prop_oneof![
            Just(b'"'),
            Just(b','),
            Just(b'{'),
            Just(b']'),
            Just(b'-'),
            Just(b'e'),
            Just(b'9'),
            any::<u8>()
        ],
        1..6,
    );
    prop_oneof![
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Flip(i, b)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Mutation::Delete(i, n)),
        (any::<usize>(), junk).prop_map(|(i, s)| Mutation::Insert(i, s)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let n = bytes.len().max(1);
    match m {
        Mutation::Truncate(i) => bytes.truncate(i % n),
        Mutation::Flip(i, b) => {
            if let Some(x) = bytes.get_mut(i % n) {
                *x ^= b | 1;
            }
        }
        Mutation::Delete(i, len) => {
            let start = i % n;
            let end = (start + len).min(bytes.len());
            bytes.drain(start.min(end)..end);
        }
        Mutation::Insert(i, s) => {
            let at = (i % n).min(bytes.len());
            bytes.splice(at..at, s.iter().copied());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]

    #[test]
    fn mutated_scene_files_never_panic(file in 0usize..5, edits in prop::collection::vec(mutation(), 1..4)) {
        let dir = tempfile::tempdir().expect("tempdir");
        let prefix = common::copy_scene("FIX_0002", dir.path());
        let path = dir.path().join(format!("FIX_0002{}", dlp_data::paths::SUFFIXES[file]));
        let mut bytes = std::fs::read(&path).expect("read");
        for e in &edits {
            apply(&mut bytes, e);
        }
        std::fs::write(&path, &bytes).expect("write");
        match Scene::load_json(&prefix) {
            Err(e) => prop_assert!(!e.to_string().is_empty()),
            Ok(scene) => {
                // A scene that loads must answer every query without panicking.
                for inst in scene.instances() {
                    let _ = scene.future_traj(inst.token, 0.02).expect("valid token");
                    let _ = scene.agent_past(inst.token, 3).expect("valid token");
                }
                for agent in scene.agents() {
                    let _ = scene.agent_modes(agent.token, &Lot::dlp(), 0.02).expect("valid token");
                }
            }
        }
    }

    #[test]
    fn mutated_lot_files_never_panic(edits in prop::collection::vec(mutation(), 1..4)) {
        let path = common::fixtures().join("maps/dlp.yml");
        let mut bytes = std::fs::read(&path).expect("read");
        for e in &edits {
            apply(&mut bytes, e);
        }
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(lot) = Lot::from_yaml_str(&text, &path) {
            let _ = lot.lane_graph().route(glam::DVec2::new(14.0, 75.0), glam::DVec2::new(100.0, 30.0));
        }
    }
}
