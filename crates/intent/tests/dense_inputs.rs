//! The dense model's inputs on the fixture scene: each spot's pixel is where the renderer paints that spot, the
//! features are the candidates' own, and a batch runs through the model into groups.

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use dlp_data::dataset::load_scene;
use dlp_data::{LoadOptions, Lot};
use intent::dataset::{scene_samples, SampleConfig};
use intent::dense::{dense_group, group_logits, DenseBatch, DenseConfig, DenseModel, SPOT_FEATURES};
use intent::train::BaselineSettings;
use raster::Renderer;

#[test]
fn spot_pixels_sit_on_the_painted_spots_and_a_batch_scores_as_groups() -> anyhow::Result<()> {
    let prefix = format!("{}/../../fixtures/scenes/FIX_0001", env!("CARGO_MANIFEST_DIR"));
    let (scene, _) = load_scene(std::path::Path::new(&prefix), &LoadOptions::default())?;
    let lot = Lot::dlp();
    let cfg = DenseConfig::preset("dense-tiny")?;
    let renderer = Renderer::new(&lot, cfg.raster.clone())?;
    let sample_cfg = SampleConfig::default();
    let samples = scene_samples(0, &scene, &renderer, &sample_cfg)?;
    assert!(samples.len() >= 3, "{}", samples.len());
    let baseline = BaselineSettings::default();
    let limit = cfg.raster.sensing_limit_m();
    let mut groups = Vec::new();
    let mut checked = 0;
    for s in &samples {
        let g = dense_group(&cfg, &scene, &renderer, s, &baseline, sample_cfg.stride_frames)?;
        assert_eq!(
            (g.pixels.len(), g.spot_features.len()),
            (s.spots.len(), s.spots.len() * SPOT_FEATURES)
        );
        assert_eq!(g.label, s.label);
        let base = renderer.crop(&scene, s.instance)?;
        let ids: Vec<u32> = s.spots.iter().map(|c| c.spot_id).collect();
        for ((painted, pixel), (spot, f)) in renderer
            .candidate_images(&base, &ids)?
            .iter()
            .zip(&g.pixels)
            .zip(s.spots.iter().zip(g.spot_features.chunks(SPOT_FEATURES)))
        {
            // The centroid of the pixels painting changed is the spot's pixel (within a pixel, 0.8 m).
            let (mut n, mut sc, mut sr) = (0.0, 0.0, 0.0);
            for row in 0..base.height() {
                for col in 0..base.width() {
                    if painted.get(col, row) != base.get(col, row) {
                        n += 1.0;
                        sc += f64::from(col) + 0.5;
                        sr += f64::from(row) + 0.5;
                    }
                }
            }
            if n > 0.0 {
                checked += 1;
                let d = ((sc / n - pixel[0]).powi(2) + (sr / n - pixel[1]).powi(2)).sqrt();
                assert!(
                    d < 1.0,
                    "spot {} painted around ({}, {}), read at {pixel:?}",
                    spot.spot_id,
                    sc / n,
                    sr / n
                );
            }
            assert!((f64::from(f[0]) - spot.distance_m / limit).abs() < 1e-5);
            assert!((f64::from(f[1]) - spot.bearing_abs_rad / std::f64::consts::PI).abs() < 1e-5);
            // The nearest spot ranks first; a prediction t seconds ahead lies within |v| t of the vehicle, so its
            // distance to the spot differs from the spot's by at most that.
            let nearest = s.spots.iter().all(|o| o.distance_m >= spot.distance_m);
            assert_eq!(f[9] == 1.0, nearest, "rank feature {} of spot {}", f[9], spot.spot_id);
            let v = f64::from(g.vehicle_features[3]).abs() * 5.0;
            for (k, t) in intent::dense::CTRV_HORIZONS_S.iter().enumerate() {
                let d = f64::from(f[10 + k]) * limit;
                assert!(
                    (d - spot.distance_m).abs() <= v * t + 1e-3,
                    "{d} vs {} at {v} m/s",
                    spot.distance_m
                );
            }
            // Over the approach window the vehicle moved at most 2 m/s-ish per second: bounded change.
            assert!(f64::from(f[8]).abs() * limit < 30.0);
            // The past path includes the present: it came at least as close as the spot is now, and the spot's
            // position in the oldest body frame is as far from that pose as the spot is from the path's start.
            let closest = f64::from(f[14]) * limit;
            assert!(closest <= spot.distance_m + 1e-3, "{closest} > {}", spot.distance_m);
            let then = (f64::from(f[12]).powi(2) + f64::from(f[13]).powi(2)).sqrt() * limit;
            assert!(then + 1e-3 >= closest, "{then} < {closest}");
            assert!(f.iter().all(|x| x.is_finite()));
        }
        groups.push(g);
    }
    assert!(checked >= samples.len(), "painted spots compared: {checked}");
    let batch = DenseBatch::new(&groups, &cfg, &Device::Cpu)?;
    let vm = VarMap::new();
    let model = DenseModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    let out = model.forward_batch(&batch, false)?;
    let (logits, spans) = group_logits(&out, &batch.spots, &batch.labels)?;
    let total: usize = samples.iter().map(|s| s.group_size()).sum();
    assert_eq!((logits.dims1()?, spans.len()), (total, samples.len()));
    for (span, s) in spans.iter().zip(&samples) {
        assert_eq!((span.len, span.label), (s.group_size(), s.label));
    }
    assert!(DenseBatch::new(&[], &cfg, &Device::Cpu).is_err());

    // Without the picture the same groups keep their pixels and features but no image, and score through the
    // heads alone.
    let blind = DenseConfig {
        picture: false,
        ..cfg.clone()
    };
    let mut blind_groups = Vec::new();
    for (s, g) in samples.iter().zip(&groups) {
        let b = dense_group(&blind, &scene, &renderer, s, &baseline, sample_cfg.stride_frames)?;
        assert!(b.image.is_empty());
        assert_eq!(
            (&b.pixels, &b.spot_features, b.label),
            (&g.pixels, &g.spot_features, g.label)
        );
        blind_groups.push(b);
    }
    let batch = DenseBatch::new(&blind_groups, &blind, &Device::Cpu)?;
    assert_eq!(batch.images.dims(), [samples.len(), 0]);
    // A batch with pictures is refused by the model that sees none.
    assert!(DenseBatch::new(&groups, &blind, &Device::Cpu).is_err());
    let vm = VarMap::new();
    let model = DenseModel::new(&blind, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    let out = model.forward_batch(&batch, false)?;
    assert_eq!(out.spots.dims1()?, batch.spots.len());
    Ok(())
}
