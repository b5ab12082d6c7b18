//! [`IntentPredictor`]: the intent distribution of a vehicle at a frame.

use dlp_data::token::{AgentToken, InstanceToken};
use dlp_data::{Lot, Scene};
use glam::DVec2;
use raster::Renderer;
use serde::{Deserialize, Serialize};

use crate::config::Normalisation;
use crate::dataset::Sample;
use crate::dense::{dense_group, DenseModel};
use crate::error::{Error, Result};
use crate::features::{group_features, VehicleContext};
use crate::model::IntentModel;
use crate::probs::IntentDistribution;
use crate::train::BaselineSettings;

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

/// The dense model with what its inputs need beyond the scene: the run's fitted EKF baseline (one of its
/// features) and the sample stride of its history features.
pub struct DenseScorer {
    /// The model.
    pub model: DenseModel,
    /// The run's fitted baseline.
    pub baseline: BaselineSettings,
    /// Frames between the poses of its history features (the run's `samples.stride_frames`).
    pub stride_frames: usize,
}

/// A trained intent model of either kind.
pub enum IntentScorer {
    /// Table I's CNN: one picture per candidate, scored with shared computation.
    TableI(Box<IntentModel>),
    /// The dense model: one picture per group.
    Dense(Box<DenseScorer>),
}

impl From<IntentModel> for IntentScorer {
    fn from(m: IntentModel) -> Self {
        IntentScorer::TableI(Box::new(m))
    }
}

impl From<DenseScorer> for IntentScorer {
    fn from(d: DenseScorer) -> Self {
        IntentScorer::Dense(Box::new(d))
    }
}

impl IntentScorer {
    /// The pictures the model sees.
    pub fn raster(&self) -> &raster::RasterConfig {
        match self {
            IntentScorer::TableI(m) => &m.config().raster,
            IntentScorer::Dense(d) => &d.model.config().raster,
        }
    }

    /// The model's preset name (`cpu`, `paper`, `dense-scalars`, ...).
    pub fn preset(&self) -> &str {
        match self {
            IntentScorer::TableI(m) => &m.config().preset,
            IntentScorer::Dense(d) => &d.model.config().preset,
        }
    }

    /// How its logits become probabilities (the dense model trains listwise: softmax).
    pub fn normalisation(&self) -> Normalisation {
        match self {
            IntentScorer::TableI(m) => m.config().normalisation,
            IntentScorer::Dense(_) => Normalisation::Softmax,
        }
    }

    /// The model of a run folder, whichever its kind (its `config.json` says), on the CPU.
    pub fn load(run_dir: &training::run_dir::RunDir) -> Result<IntentScorer> {
        Ok(crate::run::TrainedRun::load(run_dir.root())?.into_scorer())
    }
}

/// Predicts intents with a trained model of either kind: renders the vehicle's crop and candidates, scores them
/// (Table I with shared computation, [`IntentModel::score_group_shared`]; the dense model in one pass) and turns
/// the scores into probabilities ([`crate::probs`]).
pub struct IntentPredictor<'a> {
    scorer: IntentScorer,
    renderer: Renderer<'a>,
}

impl<'a> IntentPredictor<'a> {
    /// A predictor of `model` (an [`IntentModel`], a [`DenseScorer`] or an [`IntentScorer`]) on `lot` (pictures
    /// from the model's raster configuration).
    pub fn new(model: impl Into<IntentScorer>, lot: &'a Lot) -> Result<IntentPredictor<'a>> {
        let scorer = model.into();
        let renderer = Renderer::new(lot, scorer.raster().clone())?;
        Ok(IntentPredictor { scorer, renderer })
    }

    /// The model.
    pub fn scorer(&self) -> &IntentScorer {
        &self.scorer
    }

    /// Table I's model, when the predictor runs one.
    pub fn table_i(&self) -> Option<&IntentModel> {
        match &self.scorer {
            IntentScorer::TableI(m) => Some(m.as_ref()),
            IntentScorer::Dense(_) => None,
        }
    }

    /// The renderer.
    pub fn renderer(&self) -> &Renderer<'a> {
        &self.renderer
    }

    /// The intents of the vehicle of `inst` at its frame.
    pub fn predict(&self, scene: &Scene, inst: InstanceToken) -> Result<IntentPrediction> {
        let cands = self.renderer.intent_candidates(scene, inst)?;
        let v = VehicleContext::new(scene, inst, self.renderer.lot())?;
        let logits = match &self.scorer {
            IntentScorer::TableI(model) => {
                let base = self.renderer.crop(scene, inst)?;
                let ids: Vec<u32> = cands.spots.iter().map(|s| s.spot_id).collect();
                let painted = self.renderer.candidate_images(&base, &ids)?;
                let features = group_features(model.config(), &v, self.renderer.lot(), &cands.spots);
                model.score_group_shared(&base, &painted, &features)?
            }
            IntentScorer::Dense(d) => {
                let i = scene.instance(inst)?;
                // What is taken is unknown at prediction time: the label slot holds the bypass, unread.
                let sample = Sample {
                    scene: 0,
                    instance: inst,
                    frame_index: scene.frame_index(i.frame)?,
                    spots: cands.spots.clone(),
                    lane_positions_m: cands.lanes.iter().map(|l| l.position_m).collect(),
                    label: cands.spots.len(),
                };
                let cfg = d.model.config();
                let g = dense_group(cfg, scene, &self.renderer, &sample, &d.baseline, d.stride_frames)?;
                d.model
                    .score_groups(std::slice::from_ref(&g))?
                    .pop()
                    .ok_or_else(|| Error::Shape {
                        what: "dense scores",
                        expected: "one group".into(),
                        got: "none".into(),
                    })?
            }
        };
        let (spot_logits, bypass) = logits.split_at(cands.spots.len());
        let spot_logits: Vec<f64> = spot_logits.iter().map(|&x| f64::from(x)).collect();
        let bypass_logit = bypass.first().map_or(0.0, |&x| f64::from(x));
        let d = IntentDistribution::from_logits(
            &spot_logits,
            bypass_logit,
            cands.lanes.len(),
            self.scorer.normalisation(),
        );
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
