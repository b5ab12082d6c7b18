//! A replay scored against the scene's ground truth: for every predicted vehicle-frame with a full future on the
//! model's grid, the per-step errors of the most likely mode and of the EKF baseline, and the k-mode metrics of both
//! (what `cargo xtask demo` reports).

use dlp_data::{Pose, Scene};
use metrics::{MultimodalAccumulator, MultimodalSummary, TrajectoryErrorSummary, TrajectoryErrors};
use physics::{Ekf, EkfConfig};
use trajectory::TrajectoryConfig;

use crate::error::Result;
use crate::predictor::FrameForecast;

/// The scores of a replay.
#[derive(Debug, Clone)]
pub struct ReplayScore {
    /// Vehicle-frames scored.
    pub samples: u64,
    /// Per-step errors of each forecast's most likely mode.
    pub most_likely: TrajectoryErrorSummary,
    /// Per-step errors of the EKF from the same history.
    pub ekf: TrajectoryErrorSummary,
    /// k-mode metrics of the forecasts (their modes and probabilities).
    pub modes: MultimodalSummary,
    /// The EKF as one mode of probability 1.
    pub ekf_modes: MultimodalSummary,
}

impl ReplayScore {
    /// Scores `forecasts` of `scene` (made by a predictor of a model with `cfg`, at most `k` modes each); the
    /// vehicle-frames without a full history and future on the model's grid are left out.
    pub fn of(scene: &Scene, forecasts: &[FrameForecast], cfg: &TrajectoryConfig, k: usize) -> Result<ReplayScore> {
        let (n, h) = (cfg.future_steps, cfg.history_steps);
        let ekf = Ekf::new(EkfConfig::default())?;
        let (mut top1, mut ekf_err) = (TrajectoryErrors::new(n), TrajectoryErrors::new(n));
        let (mut mm, mut mm_ekf) = (MultimodalAccumulator::new(k)?, MultimodalAccumulator::new(1)?);
        for a in forecasts.iter().flat_map(|f| &f.agents) {
            let g = scene.states_on_grid(a.instance, h - 1, n, cfg.stride_frames)?;
            let Some(states) = g.states.iter().copied().collect::<Option<Vec<_>>>() else {
                continue;
            };
            let origin: Pose = states[h - 1].pose;
            let body = |p: &Pose| -> [f64; 3] {
                let r = p.relative_to(&origin);
                [r.position_m.x, r.position_m.y, r.heading_rad]
            };
            let hist: Vec<[f64; 3]> = states[..h].iter().map(|s| body(&s.pose)).collect();
            let fut: Vec<[f64; 3]> = states[h..].iter().map(|s| body(&s.pose)).collect();
            let modes: Vec<Vec<[f64; 3]>> = a
                .modes
                .iter()
                .map(|m| m.body.iter().map(|q| q.map(f64::from)).collect())
                .collect();
            let probs: Vec<f64> = a.modes.iter().map(|m| m.probability).collect();
            top1.push(&modes[0], &fut)?;
            mm.push(&modes, &probs, &fut)?;
            let e = ekf.predict(&hist, n, cfg.dt_s())?;
            ekf_err.push(&e, &fut)?;
            mm_ekf.push(&[e], &[1.0], &fut)?;
        }
        Ok(ReplayScore {
            samples: top1.samples(),
            most_likely: top1.summary(),
            ekf: ekf_err.summary(),
            modes: mm.summary(),
            ekf_modes: mm_ekf.summary(),
        })
    }
}
