//! [`IntentPredictor`]: the intent distribution of a vehicle at a frame.

use dlp_data::token::{AgentToken, InstanceToken};
use dlp_data::{Lot, Scene};
use glam::DVec2;
use raster::Renderer;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::features::{group_features, VehicleContext};
use crate::model::IntentModel;
use crate::probs::IntentDistribution;

/// What an intent is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntentKind {
    /// Park in this spot (1-based id).
    Spot {
        /// The spot id.
        id: u32,
    },
    /// Pass every spot and leave the sensing window at this lane-graph node (waypoint index).
    Lane {
        /// The waypoint index.
        node: usize,
    },
    /// Pass every spot, when no lane exit is known: its position is the vehicle's own.
    Bypass,
}

/// One scored intent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoredIntent {
    /// What it is.
    pub kind: IntentKind,
    /// Its position, world metres (spot centre or lane waypoint).
    pub position_m: DVec2,
    /// Its position in the vehicle's body frame (+x forward, +y left), metres.
    pub ego_position_m: DVec2,
    /// Its probability (all intents of a prediction sum to one).
    pub probability: f64,
}

/// The intents of one vehicle at one frame, most probable first (ties: spots before lanes, then by id/node).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IntentPrediction {
    /// The vehicle's instance.
    pub instance: InstanceToken,
    /// The intents.
    pub intents: Vec<ScoredIntent>,
    /// The model's logits: one per spot candidate (the spots in raster order, nearest first), then bypass.
    pub logits: Vec<f32>,
}

/// Predicts intents with a trained model: renders the vehicle's crop and candidates, scores them with shared
/// computation ([`IntentModel::score_group_shared`]) and turns the scores into probabilities ([`crate::probs`]).
pub struct IntentPredictor<'a> {
    model: IntentModel,
    renderer: Renderer<'a>,
}

impl<'a> IntentPredictor<'a> {
    /// A predictor of `model` on `lot` (pictures from the model's raster configuration).
    pub fn new(model: IntentModel, lot: &'a Lot) -> Result<IntentPredictor<'a>> {
        let renderer = Renderer::new(lot, model.config().raster.clone())?;
        Ok(IntentPredictor { model, renderer })
    }

    /// The model.
    pub fn model(&self) -> &IntentModel {
        &self.model
    }

    /// The renderer.
    pub fn renderer(&self) -> &Renderer<'a> {
        &self.renderer
    }

    /// The intents of the vehicle of `inst` at its frame.
    pub fn predict(&self, scene: &Scene, inst: InstanceToken) -> Result<IntentPrediction> {
        let cfg = self.model.config();
        let cands = self.renderer.intent_candidates(scene, inst)?;
        let base = self.renderer.crop(scene, inst)?;
        let ids: Vec<u32> = cands.spots.iter().map(|s| s.spot_id).collect();
        let painted = self.renderer.candidate_images(&base, &ids)?;
        let v = VehicleContext::new(scene, inst, self.renderer.lot())?;
        let features = group_features(cfg, &v, self.renderer.lot(), &cands.spots);
        let logits = self.model.score_group_shared(&base, &painted, &features)?;
        let (spot_logits, bypass) = logits.split_at(cands.spots.len());
        let spot_logits: Vec<f64> = spot_logits.iter().map(|&x| f64::from(x)).collect();
        let bypass_logit = bypass.first().map_or(0.0, |&x| f64::from(x));
        let d = IntentDistribution::from_logits(&spot_logits, bypass_logit, cands.lanes.len(), cfg.normalisation);
        let mut intents: Vec<ScoredIntent> = cands
            .spots
            .iter()
            .zip(&d.spots)
            .map(|(s, &p)| ScoredIntent {
                kind: IntentKind::Spot { id: s.spot_id },
                position_m: s.position_m,
                ego_position_m: s.ego_position_m,
                probability: p,
            })
            .collect();
        if cands.lanes.is_empty() {
            intents.push(ScoredIntent {
                kind: IntentKind::Bypass,
                position_m: v.pose.position_m,
                ego_position_m: DVec2::ZERO,
                probability: d.bypass,
            });
        } else {
            intents.extend(cands.lanes.iter().zip(&d.lanes).map(|(l, &p)| ScoredIntent {
                kind: IntentKind::Lane { node: l.node },
                position_m: l.position_m,
                ego_position_m: l.ego_position_m,
                probability: p,
            }));
        }
        let rank = |k: &IntentKind| match *k {
            IntentKind::Spot { id } => (0, id as usize),
            IntentKind::Lane { node } => (1, node),
            IntentKind::Bypass => (2, 0),
        };
        intents.sort_by(|a, b| {
            b.probability
                .total_cmp(&a.probability)
                .then_with(|| rank(&a.kind).cmp(&rank(&b.kind)))
        });
        Ok(IntentPrediction {
            instance: inst,
            intents,
            logits,
        })
    }

    /// The intents of `agent` at frame `frame_index` of `scene`; an error if the agent is not in that frame.
    pub fn predict_at(&self, scene: &Scene, frame_index: usize, agent: AgentToken) -> Result<IntentPrediction> {
        let frame = scene.frame_by_index(frame_index).ok_or_else(|| Error::NotPredictable {
            instance: agent.to_string(),
            reason: format!("scene has no frame {frame_index} ({} frames)", scene.frame_count()),
        })?;
        for &t in &frame.instances {
            if scene.instance(t)?.agent == agent {
                return self.predict(scene, t);
            }
        }
        Err(Error::NotPredictable {
            instance: agent.to_string(),
            reason: format!("agent is not in frame {frame_index}"),
        })
    }
}
