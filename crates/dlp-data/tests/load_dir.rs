//! The folder loader: `scene_names`, `Dataset::load_dir`, `Dataset::load_named` and `Scene::name`.

mod common;

use std::path::{Path, PathBuf};

use dlp_data::dataset::load_scene;
use dlp_data::synthetic::random_walk_scene;
use dlp_data::{scene_names, CachePolicy, Dataset, Error, LoadOptions, Scene, FRAME_PERIOD_S};

/// Copies the fixture scene `fixture` into `dir` under the name `name` (same records, so the same scene token).
fn copy_as(fixture: &str, dir: &Path, name: &str) -> PathBuf {
    for suffix in dlp_data::paths::SUFFIXES {
        let from = common::scene_prefix(fixture).with_file_name(format!("{fixture}{suffix}"));
        std::fs::copy(&from, dir.join(format!("{name}{suffix}"))).expect("copy fixture");
    }
    dir.join(name)
}

/// Writes a synthetic scene named `name` (its token derives from the name) into `dir`.
fn write_synthetic(dir: &Path, name: &str, seed: u64) -> PathBuf {
    let prefix = dir.join(name);
    random_walk_scene(name, 40, 4, 2, seed)
        .expect("valid")
        .save_json(&prefix)
        .expect("save");
    prefix
}

/// A folder with three synthetic scenes and one fixture scene, written out of name order, plus files and a folder
/// that are not scenes. `LOT` and `LOT_2` sort differently as names than as file names.
fn mixed_folder() -> (tempfile::TempDir, Vec<String>) {
    let dir = tempfile::tempdir().expect("tempdir");
    write_synthetic(dir.path(), "SYN_0003", 3);
    write_synthetic(dir.path(), "LOT_2", 2);
    copy_as("FIX_0002", dir.path(), "FIX_0002");
    write_synthetic(dir.path(), "LOT", 1);
    std::fs::write(dir.path().join("README.md"), "not a scene").expect("write");
    std::fs::write(dir.path().join("notes_scene.txt"), "not a scene").expect("write");
    std::fs::create_dir(dir.path().join("sub")).expect("mkdir");
    write_synthetic(&dir.path().join("sub"), "NESTED", 9);
    let names = ["FIX_0002", "LOT", "LOT_2", "SYN_0003"].map(String::from).to_vec();
    (dir, names)
}

fn names_of(ds: &Dataset) -> Vec<&str> {
    ds.scenes().iter().map(Scene::name).collect()
}

fn assert_same_scene(a: &Scene, b: &Scene) {
    assert_eq!(a.name(), b.name());
    assert_eq!(a.token(), b.token());
    assert_eq!(a.paths(), b.paths());
    assert_eq!(a.parts(), b.parts());
}

#[test]
fn scene_names_lists_scenes_sorted_by_name() {
    let (dir, names) = mixed_folder();
    assert_eq!(scene_names(dir.path()).expect("names"), names);
}

#[test]
fn load_dir_keeps_name_order_and_equals_sequential_load_scene() {
    let (dir, names) = mixed_folder();
    let opts = LoadOptions::default();
    let ds = Dataset::load_dir(dir.path(), &opts).expect("load_dir");
    assert_eq!(names_of(&ds), names);
    assert_eq!(ds.scenes().len(), names.len());
    for (scene, name) in ds.scenes().iter().zip(&names) {
        let (one, _) = load_scene(&dir.path().join(name), &opts).expect("load_scene");
        assert_same_scene(scene, &one);
        assert_eq!(ds.scene(one.token()).expect("by token").name(), name.as_str());
    }
    // The fixture's frames are one frame period apart.
    let fix = ds.scenes()[0].frames().map(|f| f.timestamp_s).collect::<Vec<_>>();
    assert!(fix.len() > 10);
    for (k, t) in fix.iter().enumerate() {
        assert!((t - k as f64 * FRAME_PERIOD_S).abs() < 0.006, "frame {k} at {t} s");
    }
}

#[test]
fn load_dir_goes_through_the_cache() {
    let (dir, names) = mixed_folder();
    let opts = LoadOptions {
        cache: CachePolicy::Beside,
        ..LoadOptions::default()
    };
    let first = Dataset::load_dir(dir.path(), &opts).expect("first load");
    for name in &names {
        let cache = opts.cache.cache_path(&dir.path().join(name)).expect("cache path");
        assert!(cache.is_file(), "{} was not written", cache.display());
    }
    // The cache files beside the scenes are not scenes; the second load reads them and gives the same scenes.
    assert_eq!(scene_names(dir.path()).expect("names"), names);
    let second = Dataset::load_dir(dir.path(), &opts).expect("second load");
    assert_eq!(names_of(&second), names);
    for (a, b) in first.scenes().iter().zip(second.scenes()) {
        assert_same_scene(a, b);
    }
    let plain = Dataset::load_dir(dir.path(), &LoadOptions::default()).expect("plain load");
    for (a, b) in plain.scenes().iter().zip(second.scenes()) {
        assert_same_scene(a, b);
    }
}

#[test]
fn load_named_keeps_the_given_order() {
    let (dir, _) = mixed_folder();
    let names = ["SYN_0003", "FIX_0002", "LOT_2"].map(String::from);
    let ds = Dataset::load_named(dir.path(), &names, &LoadOptions::default()).expect("load_named");
    assert_eq!(names_of(&ds), names);
    for (scene, name) in ds.scenes().iter().zip(&names) {
        assert_same_scene(scene, &Scene::load_json(dir.path().join(name)).expect("load_json"));
    }
    let none = Dataset::load_named(dir.path(), &[], &LoadOptions::default()).expect("no names");
    assert!(none.scenes().is_empty());
}

#[test]
fn scene_name_is_the_prefix_file_name() {
    let dir = tempfile::tempdir().expect("tempdir");
    let synthetic = random_walk_scene("SYN_0001", 5, 1, 0, 1).expect("valid");
    assert_eq!(synthetic.name(), "SYN_0001");
    // A renamed copy is named by its files, not by its record.
    let prefix = copy_as("FIX_0001", dir.path(), "RENAMED");
    let scene = Scene::load_json(&prefix).expect("load");
    assert_eq!(scene.name(), "RENAMED");
    assert_eq!(scene.record().filename, "FIX_0001");
    let opts = LoadOptions {
        cache: CachePolicy::Dir(dir.path().join("cache")),
        ..LoadOptions::default()
    };
    for _ in 0..2 {
        // Rebuilt, then a cache hit.
        assert_eq!(load_scene(&prefix, &opts).expect("load").0.name(), "RENAMED");
    }
}

#[test]
fn empty_folder_is_an_error_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let check = |err: Error| match err {
        Error::NoScenes { dir: d } => assert_eq!(d, dir.path()),
        other => panic!("expected NoScenes, got {other:?}"),
    };
    check(scene_names(dir.path()).expect_err("empty"));
    check(Dataset::load_dir(dir.path(), &LoadOptions::default()).expect_err("empty"));
    // Files that are not scenes do not count.
    std::fs::write(dir.path().join("FIX_0001_frames.json"), "{}").expect("write");
    std::fs::write(dir.path().join("x_scene.json.tmp"), "{}").expect("write");
    check(scene_names(dir.path()).expect_err("still no scenes"));
}

#[test]
fn unreadable_folder_is_an_io_error_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("absent");
    match Dataset::load_dir(&missing, &LoadOptions::default()).expect_err("absent") {
        Error::Io { path, .. } => assert_eq!(path, missing),
        other => panic!("expected Io, got {other:?}"),
    }
}

#[test]
fn missing_sibling_files_are_an_error_naming_scene_and_files() {
    let (dir, _) = mixed_folder();
    std::fs::remove_file(dir.path().join("LOT_2_instances.json")).expect("rm");
    std::fs::remove_file(dir.path().join("LOT_2_agents.json")).expect("rm");
    let check = |err: Error| match err {
        Error::IncompleteScene { scene, missing, dir: d } => {
            assert_eq!(scene, "LOT_2");
            assert_eq!(missing, ["LOT_2_agents.json", "LOT_2_instances.json"]);
            assert_eq!(d, dir.path());
        }
        other => panic!("expected IncompleteScene, got {other:?}"),
    };
    check(scene_names(dir.path()).expect_err("incomplete"));
    check(Dataset::load_dir(dir.path(), &LoadOptions::default()).expect_err("incomplete"));
    let named = ["LOT", "LOT_2"].map(String::from);
    check(Dataset::load_named(dir.path(), &named, &LoadOptions::default()).expect_err("incomplete"));
    // Scenes not asked for may be incomplete.
    let others = ["SYN_0003", "LOT"].map(String::from);
    let ds = Dataset::load_named(dir.path(), &others, &LoadOptions::default()).expect("complete scenes");
    assert_eq!(names_of(&ds), others);
}

#[test]
fn unknown_name_is_an_error_naming_it_and_the_folder() {
    let (dir, _) = mixed_folder();
    for bad in ["NOPE", "LOT_", "sub/NESTED", "../x", "", "."] {
        let names = ["LOT".to_owned(), bad.to_owned()];
        match Dataset::load_named(dir.path(), &names, &LoadOptions::default()).expect_err(bad) {
            Error::UnknownScene { name, dir: d } => {
                assert_eq!(name, bad);
                assert_eq!(d, dir.path());
            }
            other => panic!("{bad:?}: expected UnknownScene, got {other:?}"),
        }
    }
}

#[test]
fn duplicate_scene_tokens_are_an_error_naming_both_prefixes() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_synthetic(dir.path(), "A_SYN", 1);
    let b = copy_as("FIX_0001", dir.path(), "B_COPY");
    let c = copy_as("FIX_0001", dir.path(), "C_COPY");
    let token = Scene::load_json(&b).expect("load").token().to_string();
    let check = |err: Error, first: &Path, second: &Path| match err {
        Error::DuplicateScene {
            token: t,
            first: f,
            second: s,
        } => {
            assert_eq!(t, token);
            assert_eq!(f, first);
            assert_eq!(s, second);
        }
        other => panic!("expected DuplicateScene, got {other:?}"),
    };
    check(
        Dataset::load_dir(dir.path(), &LoadOptions::default()).expect_err("dup"),
        &b,
        &c,
    );
    let names = ["C_COPY", "A_SYN", "B_COPY"].map(String::from);
    check(
        Dataset::load_named(dir.path(), &names, &LoadOptions::default()).expect_err("dup"),
        &c,
        &b,
    );
    let twice = ["A_SYN", "A_SYN"].map(String::from);
    let a = dir.path().join("A_SYN");
    match Dataset::load_named(dir.path(), &twice, &LoadOptions::default()).expect_err("twice") {
        Error::DuplicateScene { first, second, .. } => assert_eq!((first, second), (a.clone(), a)),
        other => panic!("expected DuplicateScene, got {other:?}"),
    }
}

#[test]
fn a_bad_scene_error_names_the_first_bad_scene_in_order() {
    let (dir, _) = mixed_folder();
    for name in ["LOT_2", "SYN_0003"] {
        std::fs::write(dir.path().join(format!("{name}_frames.json")), "{\"oops\": ").expect("write");
    }
    let expect = |err: Error, name: &str| match err {
        Error::Json { path, .. } => assert_eq!(path, dir.path().join(format!("{name}_frames.json"))),
        other => panic!("expected Json, got {other:?}"),
    };
    for _ in 0..5 {
        expect(
            Dataset::load_dir(dir.path(), &LoadOptions::default()).expect_err("bad"),
            "LOT_2",
        );
        let names = ["FIX_0002", "SYN_0003", "LOT_2"].map(String::from);
        expect(
            Dataset::load_named(dir.path(), &names, &LoadOptions::default()).expect_err("bad"),
            "SYN_0003",
        );
    }
}

#[test]
fn a_folder_fingerprint_follows_the_scenes_not_the_other_files() {
    let (dir, _) = mixed_folder();
    let first = dlp_data::folder_fingerprint(dir.path()).expect("fingerprint");
    assert_eq!(first.len(), 40);
    // Other files do not count; a copy of the same scenes elsewhere has the same fingerprint.
    std::fs::write(dir.path().join("README.md"), "edited").expect("write");
    assert_eq!(dlp_data::folder_fingerprint(dir.path()).expect("again"), first);
    let copy = tempfile::tempdir().expect("tempdir");
    for name in scene_names(dir.path()).expect("names") {
        for suffix in dlp_data::paths::SUFFIXES {
            let file = format!("{name}{suffix}");
            std::fs::copy(dir.path().join(&file), copy.path().join(&file)).expect("copy");
        }
    }
    assert_eq!(dlp_data::folder_fingerprint(copy.path()).expect("copy"), first);
    // Another scene (same name, other content), or a scene more, changes it.
    write_synthetic(copy.path(), "SYN_0003", 4);
    let other = dlp_data::folder_fingerprint(copy.path()).expect("other");
    assert_ne!(other, first);
    write_synthetic(copy.path(), "SYN_0004", 4);
    assert_ne!(dlp_data::folder_fingerprint(copy.path()).expect("more"), other);
}

#[test]
fn held_out_scenes_are_recognised_by_content_not_by_name() {
    use dlp_data::split::{SceneSplit, SplitConfig};
    // A run trained on SYN_0001 and validated on SYN_0002 of one seed.
    let train_dir = tempfile::tempdir().expect("tempdir");
    write_synthetic(train_dir.path(), "SYN_0001", 1);
    write_synthetic(train_dir.path(), "SYN_0002", 2);
    let names = scene_names(train_dir.path()).expect("names");
    let cfg = SplitConfig {
        val_fraction: 0.5,
        test_fraction: 0.0,
        seed: 1,
    };
    let split = SceneSplit::new(&names, &cfg)
        .with_identities(train_dir.path())
        .expect("identities");
    assert_eq!(split.identities.len(), 2);
    // Another seed's scenes under the same names are new scenes: all evaluated. A training scene copied under
    // another name is still the training scene: skipped, naming it.
    let eval_dir = tempfile::tempdir().expect("tempdir");
    write_synthetic(eval_dir.path(), "SYN_0001", 11);
    write_synthetic(eval_dir.path(), "SYN_0002", 12);
    for suffix in dlp_data::paths::SUFFIXES {
        let from = train_dir.path().join(format!("{}{suffix}", split.train[0]));
        std::fs::copy(from, eval_dir.path().join(format!("COPY{suffix}"))).expect("copy");
    }
    let eval_names = scene_names(eval_dir.path()).expect("names");
    let held = split.held_out(eval_dir.path(), &eval_names).expect("held out");
    assert_eq!(held.test, vec!["SYN_0001".to_string(), "SYN_0002".to_string()]);
    assert_eq!(held.skipped.len(), 1);
    assert_eq!(held.skipped[0].0, "COPY");
    assert!(
        held.skipped[0]
            .1
            .contains(&format!("training scene {}", split.train[0])),
        "{:?}",
        held.skipped
    );
    // A run without identities (an older one) matches by name, and says so.
    let old = SceneSplit {
        identities: Default::default(),
        ..split.clone()
    };
    let held = old.held_out(eval_dir.path(), &eval_names).expect("by name");
    assert_eq!(held.test, vec!["COPY".to_string()]);
    assert!(
        held.skipped.iter().all(|(_, why)| why.contains("matched by name")),
        "{:?}",
        held.skipped
    );
    // The identities survive the run config's JSON, and an old config without them still reads.
    let json = serde_json::to_string(&split).expect("json");
    assert_eq!(serde_json::from_str::<SceneSplit>(&json).expect("back"), split);
    let old_json = r#"{"train": ["A"], "val": [], "test": []}"#;
    assert!(serde_json::from_str::<SceneSplit>(old_json)
        .expect("old")
        .identities
        .is_empty());
}

#[test]
fn split_manifests_name_the_parts_and_refuse_what_they_cannot_split() {
    use dlp_data::split_manifest::{SplitManifest, SplitSource};
    // A folder with the real data's names: the paper's protocol splits it as the paper did.
    let dir = tempfile::tempdir().expect("tempdir");
    for (i, n) in [12, 13, 14, 15, 16, 17, 18, 21].iter().enumerate() {
        write_synthetic(dir.path(), &format!("DJI_{n:04}"), i as u64);
    }
    let split = SplitSource::parse("paper").split_of(dir.path()).expect("paper split");
    assert_eq!(
        split.train,
        ["DJI_0012", "DJI_0013", "DJI_0014", "DJI_0015", "DJI_0016"]
    );
    assert_eq!(
        (split.val, split.test),
        (vec!["DJI_0017".to_string()], vec!["DJI_0021".to_string()])
    );
    assert_eq!(
        split.identities.len(),
        6,
        "training and validation scenes are identified"
    );
    // A manifest file; its parts are sorted.
    let manifest = dir.path().join("split.json");
    std::fs::write(
        &manifest,
        r#"{"train": ["DJI_0014", "DJI_0012"], "val": ["DJI_0013"], "test": ["DJI_0021"]}"#,
    )
    .expect("write");
    let split = SplitSource::parse(manifest.to_str().expect("utf-8"))
        .split_of(dir.path())
        .expect("file split");
    assert_eq!(
        (split.train.clone(), split.test.len()),
        (vec!["DJI_0012".into(), "DJI_0014".into()], 1)
    );
    // Refusals name the manifest and the scene or field.
    let names = scene_names(dir.path()).expect("names");
    let refuse = |m: SplitManifest, want: &str| {
        let err = m.to_split(&manifest, &names, dir.path()).expect_err(want).to_string();
        assert!(err.contains("split.json") && err.contains(want), "{err}");
    };
    let base = SplitManifest::paper();
    refuse(
        SplitManifest {
            test: vec!["DJI_0030".into()],
            ..base.clone()
        },
        "DJI_0030, which",
    );
    refuse(
        SplitManifest {
            val: vec!["DJI_0012".into()],
            ..base.clone()
        },
        "DJI_0012 is named twice",
    );
    refuse(
        SplitManifest {
            val: vec![],
            ..base.clone()
        },
        "`val` names no scene",
    );
    std::fs::write(&manifest, r#"{"train": ["DJI_0012"], "val": "DJI_0013"}"#).expect("write");
    let err = SplitManifest::load(&manifest)
        .expect_err("val is not a list")
        .to_string();
    assert!(err.contains("split.json") && err.contains("`val`"), "{err}");
    std::fs::write(&manifest, r#"{"train": [], "val": [], "tset": []}"#).expect("write");
    assert!(SplitManifest::load(&manifest)
        .expect_err("unknown field")
        .to_string()
        .contains("tset"));
}

#[test]
fn an_oversized_split_manifest_is_refused_before_it_is_read() {
    use dlp_data::split_manifest::{SplitManifest, MAX_MANIFEST_BYTES};
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("split.json");
    let padding = " ".repeat(MAX_MANIFEST_BYTES as usize);
    std::fs::write(&path, format!("{{\"train\": [], \"val\": [], \"test\": []{padding}}}")).expect("write");
    match SplitManifest::load(&path) {
        Err(Error::Io { path: p, source }) => {
            assert_eq!(p, path);
            assert!(source.to_string().contains("MAX_MANIFEST_BYTES"), "{source}");
        }
        other => panic!("expected an Io error naming the limit, got {other:?}"),
    }
}
