//! Intent sources of the trajectory crate's [`IntentSource`], so [`trajectory::MultimodalPredictor::predict_top_k`]
//! can take its intents from the intent model ([`ModelIntents`] over [`intent::IntentPredictor`]: neither model
//! crate knows the other) or from the EKF intent baseline ([`EkfIntents`]: `physics::IntentBaseline` over the
//! raster's free spots and lane exits, its temperature fitted on training samples).

use dlp_data::token::InstanceToken;
use dlp_data::{Pose, Scene};
use glam::DVec2;
use intent::{IntentKind, IntentPrediction, IntentPredictor};
use physics::{Ekf, EkfConfig, IntentBaseline};
use raster::Renderer;
use trajectory::predictor::agent_history;
use trajectory::sample::Sample;
use trajectory::{IntentHypothesis, IntentSource, TrajectoryConfig};

use crate::error::{Error, Result};

/// The top-k intents of an [`IntentPrediction`] as trajectory hypotheses (spot ids kept for painting; lane and
/// bypass intents carry their point only).
pub fn hypotheses(prediction: &IntentPrediction, k: usize) -> Vec<IntentHypothesis> {
    prediction
        .intents
        .iter()
        .take(k)
        .map(|i| IntentHypothesis {
            position_m: i.position_m,
            spot_id: match i.kind {
                IntentKind::Spot { id } => Some(id),
                IntentKind::Lane { .. } | IntentKind::Bypass => None,
            },
            probability: i.probability,
        })
        .collect()
}

/// [`IntentPredictor`] as an [`IntentSource`].
pub struct ModelIntents<'p, 'l>(pub &'p IntentPredictor<'l>);

impl IntentSource for ModelIntents<'_, '_> {
    fn top_k(&self, scene: &Scene, inst: InstanceToken, k: usize) -> trajectory::Result<Vec<IntentHypothesis>> {
        let p = self.0.predict(scene, inst).map_err(|e| trajectory::Error::Input {
            reason: format!("intent model on instance {inst}: {e}"),
        })?;
        Ok(hypotheses(&p, k))
    }
}

/// One candidate intent: its world position and, for a spot, its id.
pub type Candidate = (DVec2, Option<u32>);

/// The EKF intent baseline as an [`IntentSource`]: the candidates are the free spots and lane exits of
/// `renderer`'s sensing window (e.g. the intent model's 400 px / 0.1 m window), each scored by
/// `softmax(−d / T)` of its distance `d` to the EKF path propagated from the agent's history on the trajectory
/// model's grid.
pub struct EkfIntents<'r> {
    baseline: IntentBaseline,
    renderer: &'r Renderer<'r>,
    grid: TrajectoryConfig,
}

impl<'r> EkfIntents<'r> {
    /// The baseline with the default EKF, propagated over `grid`'s horizon at its step, temperature 1 m until
    /// [`EkfIntents::fit`]; candidates from `renderer`.
    pub fn new(renderer: &'r Renderer<'r>, grid: &TrajectoryConfig) -> Result<EkfIntents<'r>> {
        Ok(EkfIntents {
            baseline: IntentBaseline {
                ekf: Ekf::new(EkfConfig::default())?,
                horizon_steps: grid.future_steps,
                dt_s: grid.dt_s(),
                temperature_m: 1.0,
            },
            renderer,
            grid: grid.clone(),
        })
    }

    /// The softmax temperature, m.
    pub fn temperature_m(&self) -> f64 {
        self.baseline.temperature_m
    }

    /// The candidates of the agent of `inst` at its frame: free spots, then lane exits.
    pub fn candidates(&self, scene: &Scene, inst: InstanceToken) -> Result<Vec<Candidate>> {
        let c = self.renderer.intent_candidates(scene, inst)?;
        Ok(c.spots
            .iter()
            .map(|s| (s.position_m, Some(s.spot_id)))
            .chain(c.lanes.iter().map(|l| (l.position_m, None)))
            .collect())
    }

    /// Fits the temperature (`physics::IntentBaseline::fit`, maximum likelihood) on `samples` of `scenes` (their
    /// [`Sample::scene`] indexing it): each sample's label is the candidate of its ground-truth intent (the same
    /// spot, else the nearest candidate); samples without candidates are left out. Returns the number of samples
    /// fitted on (with none, the temperature stays as it was).
    pub fn fit(&mut self, scenes: &[Scene], samples: &[Sample]) -> Result<usize> {
        let mut groups = Vec::new();
        for s in samples {
            let scene = scenes.get(s.scene).ok_or_else(|| Error::InvalidConfig {
                field: "samples",
                reason: format!("sample scene index {} of {} scenes", s.scene, scenes.len()),
            })?;
            let cands = self.candidates(scene, s.instance)?;
            let Some(label) = label_of(&cands, s) else { continue };
            let body = in_body_frame(&cands, &s.origin);
            groups.push((self.baseline.distances(&history_f64(&s.history), &body)?, label));
        }
        self.baseline.fit(&groups)?;
        Ok(groups.len())
    }

    /// Every candidate of the agent of `inst` with its probability, in candidate order.
    pub fn scored(&self, scene: &Scene, inst: InstanceToken) -> Result<Vec<IntentHypothesis>> {
        let h = agent_history(scene, inst, &self.grid).map_err(|e| Error::Trajectory {
            instance: inst.to_string(),
            source: Box::new(e),
        })?;
        let cands = self.candidates(scene, inst)?;
        if cands.is_empty() {
            return Ok(Vec::new());
        }
        let scores = self
            .baseline
            .score(&history_f64(&h.poses), &in_body_frame(&cands, &h.origin))?;
        Ok(cands
            .iter()
            .zip(scores)
            .map(|((p, id), s)| IntentHypothesis {
                position_m: *p,
                spot_id: *id,
                probability: s.probability,
            })
            .collect())
    }
}

impl IntentSource for EkfIntents<'_> {
    /// The `k` most probable candidates (none when the agent has no candidate).
    fn top_k(&self, scene: &Scene, inst: InstanceToken, k: usize) -> trajectory::Result<Vec<IntentHypothesis>> {
        let mut s = self.scored(scene, inst).map_err(|e| trajectory::Error::Input {
            reason: format!("EKF intents of instance {inst}: {e}"),
        })?;
        s.sort_by(|a, b| b.probability.total_cmp(&a.probability));
        s.truncate(k);
        Ok(s)
    }
}

fn history_f64(poses: &[[f32; 3]]) -> Vec<[f64; 3]> {
    poses.iter().map(|p| p.map(f64::from)).collect()
}

/// The candidates' positions in the body frame of `origin` (+x forward, +y left), m.
fn in_body_frame(cands: &[Candidate], origin: &Pose) -> Vec<[f64; 2]> {
    let e = origin.ego_from_world();
    cands
        .iter()
        .map(|(p, _)| {
            let q = e.transform_point2(*p);
            [q.x, q.y]
        })
        .collect()
}

/// The index of the candidate of a sample's ground-truth intent: the same spot, else the nearest candidate.
fn label_of(cands: &[Candidate], s: &Sample) -> Option<usize> {
    if let Some(id) = s.intent.spot_id {
        if let Some(i) = cands.iter().position(|(_, c)| *c == Some(id)) {
            return Some(i);
        }
    }
    let d = |p: &DVec2| p.distance(s.intent.position_m);
    cands
        .iter()
        .enumerate()
        .min_by(|a, b| d(&a.1 .0).total_cmp(&d(&b.1 .0)))
        .map(|(i, _)| i)
}
