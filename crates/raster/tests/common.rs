//! Shared helpers of the integration tests (included with `mod common;`).
#![allow(dead_code)]

use dlp_data::{Dataset, Scene};

/// Loads a bundled fixture scene (`FIX_0001`, `FIX_0002`).
pub fn load(name: &str) -> Dataset {
    let prefix = format!("{}/../../fixtures/scenes/{name}", env!("CARGO_MANIFEST_DIR"));
    let mut ds = Dataset::new();
    ds.load(prefix).expect("fixture scene loads");
    ds
}

/// The first scene of a dataset.
pub fn scene(ds: &Dataset) -> &Scene {
    &ds.scenes()[0]
}

/// `fixtures/golden/raster/<rel>`.
pub fn golden_path(rel: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(format!(
        "{}/../../fixtures/golden/raster/{rel}",
        env!("CARGO_MANIFEST_DIR")
    ))
}
