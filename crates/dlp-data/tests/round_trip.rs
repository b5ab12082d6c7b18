//! Load → save → load gives an identical scene, in the official file layout.

mod common;

use dlp_data::token::TokenScheme;
use dlp_data::Scene;

#[test]
fn load_save_load_is_identical() {
    let dir = tempfile::tempdir().expect("tempdir");
    for name in ["FIX_0001", "FIX_0002"] {
        let a = Scene::load_json(common::scene_prefix(name)).expect("fixture loads");
        let prefix = dir.path().join(name);
        a.save_json(&prefix).expect("save");
        let b = Scene::load_json(&prefix).expect("saved scene loads");
        assert_eq!(a.parts(), b.parts(), "{name}");
        // Saving the reloaded scene gives the same bytes again (a fixed point).
        let prefix2 = dir.path().join(format!("{name}_again"));
        b.save_json(&prefix2).expect("save again");
        for (x, y) in a
            .save_json(&prefix)
            .expect("save")
            .all()
            .iter()
            .zip(b.save_json(&prefix2).expect("save").all())
        {
            assert_eq!(
                std::fs::read(x).expect("read"),
                std::fs::read(y).expect("read"),
                "{}",
                x.display()
            );
        }
    }
}

#[test]
fn written_files_match_the_python_layout_byte_for_byte() {
    // The fixtures were written by Python's json.dump; our writer must reproduce them exactly (same key order,
    // separators, "" links, float formatting) for these values.
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = Scene::load_json(common::scene_prefix("FIX_0001")).expect("fixture loads");
    let out = scene.save_json(dir.path().join("FIX_0001")).expect("save");
    let src = dlp_data::ScenePaths::from_prefix(common::scene_prefix("FIX_0001"));
    for (ours, theirs) in out.all().iter().zip(src.all()) {
        let a = std::fs::read(ours).expect("read");
        let b = std::fs::read(theirs).expect("read");
        if let Some(i) = a
            .iter()
            .zip(&b)
            .position(|(x, y)| x != y)
            .or((a.len() != b.len()).then(|| a.len().min(b.len())))
        {
            let ctx = |v: &[u8]| String::from_utf8_lossy(&v[i.saturating_sub(60)..(i + 60).min(v.len())]).into_owned();
            panic!(
                "{} differs from the Python-written file at byte {i}:\n ours: {}\n theirs: {}",
                theirs.display(),
                ctx(&a),
                ctx(&b)
            );
        }
    }
}

#[test]
fn fixture_tokens_follow_the_official_scheme() {
    let scene = Scene::load_json(common::scene_prefix("FIX_0001")).expect("fixture loads");
    let r = scene.record();
    let scheme = TokenScheme::new(&r.filename, &r.timestamp);
    assert_eq!(scheme.scene(), r.token);
    for (k, f) in scene.frames().enumerate() {
        assert_eq!(scheme.frame(k as u64), f.token, "frame {k}");
    }
}
