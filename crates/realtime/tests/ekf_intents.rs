//! The EKF intent baseline as an intent source on a generated scene: its temperature is fitted by
//! `physics::IntentBaseline::fit` on labelled samples, and its top k are the most probable candidates, spots
//! carrying their ids.

use dlp_data::Lot;
use physics::{fit_temperature, Ekf, EkfConfig, IntentBaseline};
use raster::{RasterConfig, Renderer};
use realtime::EkfIntents;
use trajectory::sample::{extract_subset, SampleConfig};
use trajectory::{IntentSource, TrajectoryConfig};

#[test]
fn the_temperature_is_fitted_and_the_top_k_are_the_most_probable_candidates() -> anyhow::Result<()> {
    let lot = Lot::dlp();
    let synth = dlp_synth::SynthConfig {
        duration_s: 60.0,
        arrivals_per_min: 12.0,
        ..dlp_synth::SynthConfig::with_seed(3)
    };
    let scenes = vec![dlp_synth::generate_scene(&synth, &lot, 1)?.scene];
    let grid = TrajectoryConfig::tiny();
    let samples = extract_subset(&scenes, &lot, &grid, &SampleConfig::default(), Some(40), 7)?;
    assert!(!samples.is_empty());
    let renderer = Renderer::new(&lot, RasterConfig::intent())?;
    let mut source = EkfIntents::new(&renderer, &grid)?;
    assert_eq!(source.temperature_m(), 1.0);
    let fitted_on = source.fit(&scenes, &samples)?;
    assert!(fitted_on > 0 && fitted_on <= samples.len());
    let t = source.temperature_m();
    assert!(t.is_finite() && t > 0.0 && t != 1.0, "temperature {t}");
    // The same fit by hand: labels are the ground-truth spot's candidate, else the nearest one.
    let baseline = IntentBaseline {
        ekf: Ekf::new(EkfConfig::default())?,
        horizon_steps: grid.future_steps,
        dt_s: grid.dt_s(),
        temperature_m: 1.0,
    };
    let mut groups = Vec::new();
    for s in &samples {
        let cands = source.candidates(&scenes[0], s.instance)?;
        if cands.is_empty() {
            continue;
        }
        let e = s.origin.ego_from_world();
        let body: Vec<[f64; 2]> = cands
            .iter()
            .map(|(p, _)| {
                let q = e.transform_point2(*p);
                [q.x, q.y]
            })
            .collect();
        let label = cands
            .iter()
            .position(|(_, id)| id.is_some() && *id == s.intent.spot_id)
            .unwrap_or_else(|| {
                let d = |i: usize| cands[i].0.distance(s.intent.position_m);
                (0..cands.len())
                    .min_by(|&a, &b| d(a).total_cmp(&d(b)))
                    .expect("a candidate")
            });
        let hist: Vec<[f64; 3]> = s.history.iter().map(|p| p.map(f64::from)).collect();
        groups.push((baseline.distances(&hist, &body)?, label));
    }
    assert_eq!(groups.len(), fitted_on);
    assert_eq!(t, fit_temperature(&groups)?);

    for s in samples.iter().take(10) {
        let all = source.scored(&scenes[0], s.instance)?;
        let top = source.top_k(&scenes[0], s.instance, 3)?;
        assert_eq!(top.len(), all.len().min(3));
        assert!(top.windows(2).all(|w| w[0].probability >= w[1].probability));
        let best = all.iter().map(|h| h.probability).fold(0.0, f64::max);
        if let Some(first) = top.first() {
            assert_eq!(first.probability, best);
        }
        let total: f64 = all.iter().map(|h| h.probability).sum();
        assert!(all.is_empty() || (total - 1.0).abs() < 1e-9, "{total}");
    }
    Ok(())
}
