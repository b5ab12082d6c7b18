//! Samples and labels on the fixture scenes.

use dlp_data::dataset::load_scene;
use dlp_data::{LoadOptions, Lot, Scene};
use intent::dataset::{candidate_item, group_inputs, label_of, scene_samples, SampleConfig};
use intent::IntentConfig;
use raster::Renderer;

/// The fixture scene FIX_0001, the DLP lot and the `cpu` preset.
fn fix_0001() -> anyhow::Result<(Scene, Lot, IntentConfig)> {
    let prefix = format!("{}/../../fixtures/scenes/FIX_0001", env!("CARGO_MANIFEST_DIR"));
    let (scene, _) = load_scene(std::path::Path::new(&prefix), &LoadOptions::default())?;
    Ok((scene, Lot::dlp(), IntentConfig::preset("cpu")?))
}

#[test]
fn incoming_car_is_labelled_with_the_spot_it_parks_in() -> anyhow::Result<()> {
    let (owned, lot, cfg) = fix_0001()?;
    let scene = &owned;
    let renderer = Renderer::new(&lot, cfg.raster.clone())?;
    let samples = scene_samples(0, scene, &renderer, &SampleConfig::default())?;
    // Agent 1 is incoming on frames 0-48 and parks in spot 78; agent 4 (incoming, frames 20-99) never resolves
    // within the 4 s scene, everything else is not incoming.
    let car1: dlp_data::token::AgentToken = "9b1778d96e3db86af41585a94daab1b297a5920b".parse()?;
    let frames: Vec<usize> = samples.iter().map(|s| s.frame_index).collect();
    assert_eq!(frames, vec![0, 10, 20, 30, 40], "{samples:#?}");
    for s in &samples {
        assert_eq!(scene.instance(s.instance)?.agent, car1);
        assert!(!s.is_bypass());
        assert_eq!(s.spots[s.label].spot_id, 78, "frame {}", s.frame_index);
        assert_eq!(s.group_size(), s.spots.len() + 1);
    }
    Ok(())
}

#[test]
fn labels_follow_the_first_hit_and_the_window() -> anyhow::Result<()> {
    let (owned, lot, cfg) = fix_0001()?;
    let scene = &owned;
    let renderer = Renderer::new(&lot, cfg.raster.clone())?;
    let s = scene_samples(0, scene, &renderer, &SampleConfig::default())?
        .into_iter()
        .next()
        .ok_or_else(|| anyhow::anyhow!("no sample"))?;
    let limit = cfg.raster.sensing_limit_m();
    // Without its spot the car never passes within 1.25 m of another candidate, stays in the window and its
    // track runs to the scene's end: unresolved.
    let others: Vec<_> = s.spots.iter().filter(|c| c.spot_id != 78).cloned().collect();
    assert_eq!(label_of(scene, s.instance, &others, limit, 1.25)?, None);
    // With a tiny window the track leaves it: bypass.
    assert_eq!(label_of(scene, s.instance, &others, 2.0, 1.25)?, Some(others.len()));
    // A huge radius hits at the first point: the nearest candidate.
    let nearest = s
        .spots
        .iter()
        .enumerate()
        .min_by(|a, b| {
            let p = scene.instance(s.instance).map(|i| i.coords_m).unwrap_or_default();
            a.1.position_m.distance(p).total_cmp(&b.1.position_m.distance(p))
        })
        .map(|(k, _)| k);
    assert_eq!(label_of(scene, s.instance, &s.spots, limit, 1000.0)?, nearest);
    Ok(())
}

#[test]
fn rendered_items_match_the_group() -> anyhow::Result<()> {
    let (owned, lot, mut cfg) = fix_0001()?;
    let scene = &owned;
    cfg.raster.size_px = 64;
    cfg.raster.resolution_m_per_px = 40.0 / 64.0;
    cfg.raster.spot_window_half_px = 2;
    let renderer = Renderer::new(&lot, cfg.raster.clone())?;
    let samples = scene_samples(0, scene, &renderer, &SampleConfig::default())?;
    let s = samples.first().ok_or_else(|| anyhow::anyhow!("no sample"))?;
    let g = group_inputs(scene, &renderer, &cfg, s)?;
    assert_eq!(g.painted.len(), s.spots.len());
    assert_eq!(g.features.len(), s.group_size() * 2);
    for k in 0..s.group_size() {
        let (img, f, y) = candidate_item(scene, &renderer, &cfg, s, k)?;
        let want = g.painted.get(k).unwrap_or(&g.base).to_chw_f32();
        assert_eq!(img, want, "candidate {k}");
        assert_eq!(f, g.features[2 * k..2 * k + 2].to_vec());
        assert_eq!(y, if k == s.label { 1.0 } else { 0.0 });
    }
    // Paper features: distance / L and |bearing| / pi; the bypass candidate has zeros.
    let d0 = s.spots[0].distance_m / cfg.raster.sensing_limit_m();
    assert!((f64::from(g.features[0]) - d0).abs() < 1e-6);
    assert_eq!(&g.features[2 * s.spots.len()..], &[0.0, 0.0]);
    assert!(candidate_item(scene, &renderer, &cfg, s, s.group_size()).is_err());
    Ok(())
}

#[test]
fn bad_sample_config_is_named() {
    let cfg = SampleConfig {
        stride_frames: 0,
        ..SampleConfig::default()
    };
    let err = cfg.validate().expect_err("stride 0");
    assert!(err.to_string().contains("stride_frames"), "{err}");
    let cfg = SampleConfig {
        hit_radius_m: f64::NAN,
        ..SampleConfig::default()
    };
    assert!(cfg.validate().is_err());
}
