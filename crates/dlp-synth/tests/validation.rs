//! Validation of generated scenes: loading, round trip, frame order, determinism, config errors.

use std::collections::HashMap;

use dlp_data::{Lot, Scene};
use dlp_synth::{generate_scene, SynthConfig, SynthScene};

fn short_scene(seed: u64, seconds: f64) -> (SynthConfig, SynthScene) {
    let cfg = SynthConfig {
        duration_s: seconds,
        arrivals_per_min: 8.0,
        ..SynthConfig::with_seed(seed)
    };
    let out = generate_scene(&cfg, &Lot::dlp(), 1).expect("scene generates");
    (cfg, out)
}

#[test]
fn loads_round_trips_and_is_deterministic() {
    let (cfg, out) = short_scene(3, 40.0);
    let dir = tempfile::tempdir().expect("temp dir");
    let prefix = dir.path().join(&out.stats.name);
    out.scene.save_json(&prefix).expect("writes");
    let back = Scene::load_json(&prefix).expect("loads");
    assert_eq!(back.parts(), out.scene.parts());
    assert_eq!(back.frame_count(), 1000);
    // Frame instance lists in ascending agent order: agents are listed by raw id, so compare positions.
    let order: HashMap<_, usize> = back.agents().iter().enumerate().map(|(k, a)| (a.token, k)).collect();
    for f in back.frames() {
        let ks: Vec<usize> = f
            .instances
            .iter()
            .map(|&i| order[&back.instance(i).expect("instance").agent])
            .collect();
        assert!(ks.windows(2).all(|w| w[0] < w[1]));
    }
    let again = generate_scene(&cfg, &Lot::dlp(), 1).expect("scene generates");
    let prefix2 = dir.path().join("again").join(&again.stats.name);
    std::fs::create_dir_all(dir.path().join("again")).expect("dir");
    again.scene.save_json(&prefix2).expect("writes");
    for (a, b) in dlp_data::ScenePaths::from_prefix(&prefix)
        .all()
        .iter()
        .zip(dlp_data::ScenePaths::from_prefix(&prefix2).all())
    {
        assert_eq!(
            std::fs::read(a).expect("read"),
            std::fs::read(b).expect("read"),
            "{a:?}"
        );
    }
    let other = generate_scene(&SynthConfig { seed: 4, ..cfg }, &Lot::dlp(), 1).expect("scene generates");
    assert_ne!(other.scene.parts(), out.scene.parts());
}

#[test]
fn bad_config_is_an_error() {
    let cfg = SynthConfig {
        arrivals_per_min: -1.0,
        ..SynthConfig::default()
    };
    assert!(matches!(
        generate_scene(&cfg, &Lot::dlp(), 1),
        Err(dlp_synth::Error::InvalidConfig { .. })
    ));
}
