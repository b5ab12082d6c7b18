//! Helpers shared by the integration tests (included with `mod common;`).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The workspace's `fixtures/` directory.
pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures")
}

/// Prefix of a bundled fixture scene, e.g. `scene_prefix("FIX_0001")`.
pub fn scene_prefix(name: &str) -> PathBuf {
    fixtures().join("scenes").join(name)
}

/// Copies a fixture scene's five files into `dir` and returns the new prefix.
pub fn copy_scene(name: &str, dir: &Path) -> PathBuf {
    for suffix in [
        "_scene.json",
        "_frames.json",
        "_agents.json",
        "_instances.json",
        "_obstacles.json",
    ] {
        let from = fixtures().join("scenes").join(format!("{name}{suffix}"));
        std::fs::copy(&from, dir.join(format!("{name}{suffix}"))).expect("copy fixture");
    }
    dir.join(name)
}
