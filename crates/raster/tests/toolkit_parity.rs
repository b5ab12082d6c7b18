//! Parity with the official toolkit's `SemanticVisualizer` on FIX_0001 (images made by
//! `fixtures/tools/make_raster_goldens.py`). The toolkit's drivable layer is its `base_map.png`, which is not
//! shipped, so only the class pixels are compared: every pixel that is neither background black nor drivable grey
//! in either image (free spots, obstacles, agents and their tails, the ego and its tail). In compatible mode at least
//! 99 % of them must be identical in every case.

mod common;

use dlp_data::geometry::Pose;
use dlp_data::token::InstanceToken;
use dlp_data::Lot;
use glam::DVec2;
use raster::{BevImage, RasterConfig, Renderer};
use serde_json::Value;

const BLACK: [u8; 3] = [0, 0, 0];
const GREY: [u8; 3] = [193, 193, 193];

/// (identical class pixels, class pixels in either image).
fn class_agreement(ours: &BevImage, theirs: &BevImage) -> (usize, usize) {
    assert_eq!((ours.width(), ours.height()), (theirs.width(), theirs.height()));
    let mut same = 0;
    let mut total = 0;
    for (a, b) in ours.as_raw().chunks_exact(3).zip(theirs.as_raw().chunks_exact(3)) {
        let class_a = a != BLACK && a != GREY;
        let class_b = b != BLACK && b != GREY;
        if class_a || class_b {
            total += 1;
            if a == b {
                same += 1;
            }
        }
    }
    (same, total)
}

#[test]
fn compatible_mode_matches_the_toolkit_on_class_pixels() {
    let manifest: Value =
        serde_json::from_str(&std::fs::read_to_string(common::golden_path("toolkit/manifest.json")).expect("manifest"))
            .expect("json");
    let ds = common::load("FIX_0001");
    let scene = common::scene(&ds);
    let lot = Lot::dlp();
    let mut report = Vec::new();
    let (mut all_same, mut all_total) = (0, 0);
    let mut frames: std::collections::HashMap<String, BevImage> = Default::default();
    for case in manifest["cases"].as_array().expect("cases") {
        let name = case["name"].as_str().expect("name");
        let cfg = RasterConfig {
            tail_steps: case["steps"].as_u64().expect("steps") as usize,
            tail_stride: case["stride"].as_u64().expect("stride") as usize,
            ..RasterConfig::toolkit()
        };
        let r = Renderer::new(&lot, cfg).expect("renderer");
        let k = case["frame"].as_u64().expect("frame") as usize;
        let frame = scene.frame_by_index(k).expect("frame");
        let theirs = BevImage::from_png(
            &std::fs::read(common::golden_path(&format!("toolkit/{name}.png"))).expect("toolkit png"),
        )
        .expect("decode");
        let key = format!("{k}_{}_{}", case["steps"], case["stride"]);
        let global = frames
            .entry(key)
            .or_insert_with(|| r.global_frame(scene, frame.token).expect("global frame"))
            .clone();
        let ours = if case["kind"] == "frame" {
            global
        } else {
            let inst: InstanceToken = case["instance"].as_str().expect("instance").parse().expect("token");
            let center = case["center_pose"].as_array().map(|p| {
                let v: Vec<f64> = p.iter().map(|x| x.as_f64().expect("f64")).collect();
                Pose::new(DVec2::new(v[0], v[1]), v[2])
            });
            let via_frame = r.crop_compat_from_frame(&global, scene, inst, center).expect("crop");
            let direct = match center {
                Some(c) => r.crop_at(scene, inst, c).expect("crop_at"),
                None => r.crop(scene, inst).expect("crop"),
            };
            assert_eq!(via_frame, direct, "{name}: crop_compat_from_frame and crop differ");
            direct
        };
        let (same, total) = class_agreement(&ours, &theirs);
        assert!(total > 100, "{name}: only {total} class pixels");
        all_same += same;
        all_total += total;
        let pct = 100.0 * same as f64 / total as f64;
        report.push(format!("{name}: {same}/{total} = {pct:.3} %"));
        assert!(
            pct >= 99.0,
            "{name}: {pct:.3} % of class pixels agree\n{}",
            report.join("\n")
        );
    }
    eprintln!(
        "{}\nall: {all_same}/{all_total} = {:.4} %",
        report.join("\n"),
        100.0 * all_same as f64 / all_total as f64
    );
}
