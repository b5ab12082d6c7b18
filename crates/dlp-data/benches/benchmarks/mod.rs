pub mod load;
pub mod query;

use std::path::PathBuf;

use dlp_data::synthetic::random_walk_scene;

/// Frames, agents and obstacles of the large benchmark scene (about 510k instances, ~240 MB of instance JSON).
pub const LARGE: (usize, usize, usize) = (3000, 340, 150);

/// Writes (once) and returns the prefix of the large benchmark scene under `target/bench-data/`.
pub fn large_scene_prefix() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/bench-data");
    std::fs::create_dir_all(&dir).expect("bench dir");
    let prefix = dir.join("SYN_LARGE");
    let marker = dir.join("SYN_LARGE.done");
    if !marker.exists() {
        let (frames, agents, obstacles) = LARGE;
        let scene = random_walk_scene("SYN_LARGE", frames, agents, obstacles, 1).expect("valid scene");
        scene.save_json(&prefix).expect("write bench scene");
        std::fs::write(&marker, b"").expect("marker");
    }
    prefix
}
