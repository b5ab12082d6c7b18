//! The binary scene cache: built on first load, used while valid, rebuilt when stale or corrupt.

mod common;

use dlp_data::{CacheOutcome, CachePolicy, Dataset, LoadOptions, Scene};

fn load(prefix: &std::path::Path, policy: &CachePolicy) -> (Scene, CacheOutcome) {
    dlp_data::dataset::load_scene(
        prefix,
        &LoadOptions {
            cache: policy.clone(),
            ..LoadOptions::default()
        },
    )
    .expect("load")
}

#[test]
fn cache_lifecycle() {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = common::copy_scene("FIX_0001", dir.path());
    let policy = CachePolicy::Beside;
    let cache = policy.cache_path(&prefix).expect("path");
    let json = Scene::load_json(&prefix).expect("json");

    let (a, o) = load(&prefix, &policy);
    assert!(matches!(o, CacheOutcome::Rebuilt(_)), "{o:?}");
    assert!(cache.exists());
    let (b, o) = load(&prefix, &policy);
    assert_eq!(o, CacheOutcome::Hit);
    assert_eq!(a.parts(), json.parts());
    assert_eq!(b.parts(), json.parts());

    // Corrupt one payload byte: the checksum catches it.
    let mut bytes = std::fs::read(&cache).expect("read");
    let n = bytes.len();
    bytes[n - 100] ^= 0x55;
    std::fs::write(&cache, &bytes).expect("write");
    let (c, o) = load(&prefix, &policy);
    assert!(
        matches!(&o, CacheOutcome::Rebuilt(r) if r.contains("checksum")),
        "{o:?}"
    );
    assert_eq!(c.parts(), json.parts());

    // Truncate it.
    let bytes = std::fs::read(&cache).expect("read");
    std::fs::write(&cache, &bytes[..bytes.len() / 2]).expect("write");
    let (_, o) = load(&prefix, &policy);
    assert!(matches!(o, CacheOutcome::Rebuilt(_)), "{o:?}");
    let (_, o) = load(&prefix, &policy);
    assert_eq!(o, CacheOutcome::Hit);

    // Garbage and a wrong magic.
    std::fs::write(&cache, b"not a cache at all").expect("write");
    let (_, o) = load(&prefix, &policy);
    assert!(matches!(o, CacheOutcome::Rebuilt(_)), "{o:?}");
}

#[test]
fn stale_cache_is_rebuilt_when_a_source_changes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = common::copy_scene("FIX_0002", dir.path());
    let policy = CachePolicy::Dir(dir.path().join("cache"));
    let _ = load(&prefix, &policy);
    // Rewrite the obstacles file with a moved obstacle (different size on disk).
    let path = dir.path().join("FIX_0002_obstacles.json");
    let text = std::fs::read_to_string(&path).expect("read");
    let i = text.find("\"coords\": [").expect("coords") + 11;
    std::fs::write(&path, format!("{}1{}", &text[..i], &text[i..])).expect("write");
    let (scene, o) = load(&prefix, &policy);
    assert!(matches!(&o, CacheOutcome::Rebuilt(r) if r.contains("changed")), "{o:?}");
    assert_eq!(scene.parts(), Scene::load_json(&prefix).expect("json").parts());
}

#[test]
fn unwritable_cache_dir_still_loads() {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = common::copy_scene("FIX_0002", dir.path());
    // A regular file where the cache directory should be.
    let blocker = dir.path().join("blocker");
    std::fs::write(&blocker, b"x").expect("write");
    let mut ds = Dataset::new();
    let report = ds
        .load_with(
            &prefix,
            &LoadOptions {
                cache: CachePolicy::Dir(blocker.join("sub")),
                ..LoadOptions::default()
            },
        )
        .expect("load");
    assert!(
        matches!(report.cache, CacheOutcome::WriteFailed(_)),
        "{:?}",
        report.cache
    );
    assert_eq!(ds.list_scenes(), vec![report.scene]);
}

#[test]
fn reloading_a_scene_replaces_it_in_place() {
    let mut ds = Dataset::new();
    let a = ds.load(common::scene_prefix("FIX_0001")).expect("load");
    let b = ds.load(common::scene_prefix("FIX_0002")).expect("load");
    let a2 = ds.load(common::scene_prefix("FIX_0001")).expect("load");
    assert_eq!(a, a2);
    assert_eq!(ds.list_scenes(), vec![a, b]);
}

#[test]
fn a_resealed_corrupt_payload_reaches_the_payload_check_and_is_rebuilt() {
    let dir = tempfile::tempdir().expect("tempdir");
    let prefix = common::copy_scene("FIX_0001", dir.path());
    let policy = CachePolicy::Beside;
    let cache = policy.cache_path(&prefix).expect("path");
    let json = Scene::load_json(&prefix).expect("json");
    load(&prefix, &policy);
    let paths = dlp_data::ScenePaths::from_prefix(&prefix);
    // Resealing a valid cache changes nothing a reader sees.
    let valid = std::fs::read(&cache).expect("read");
    std::fs::write(&cache, dlp_data::cache::reseal(&valid, &paths).expect("reseal")).expect("write");
    assert_eq!(load(&prefix, &policy).1, CacheOutcome::Hit);
    // A payload cut short, resealed: past the checksum, the payload itself is refused and the scene rebuilt.
    let cut = &valid[..valid.len() - 300];
    std::fs::write(&cache, dlp_data::cache::reseal(cut, &paths).expect("reseal")).expect("write");
    let (scene, o) = load(&prefix, &policy);
    assert!(
        matches!(&o, CacheOutcome::Rebuilt(r) if r.contains("corrupt payload")),
        "{o:?}"
    );
    assert_eq!(scene.parts(), json.parts());
}
