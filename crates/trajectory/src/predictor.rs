//! Multimodal prediction for one agent: top-k intents in, k trajectories out, in the world and body frames, with
//! the intents' probabilities.
//!
//! The intents come from any [`IntentSource`] (the intent model's top-k, the EKF's scores, or ground truth for
//! evaluation), so this module does not depend on how they are scored. Each mode's images show that mode's own
//! candidate spot when the model paints spots ([`TrajectoryConfig::paint_intent_spot`]); the ground truth is never
//! consulted (the reference paints the ground-truth spot into every mode: its defect 4). Without painting, the
//! history is encoded once and shared by all modes.

use candle_core::{Device, Tensor};
use dlp_data::geometry::Pose;
use dlp_data::token::InstanceToken;
use dlp_data::Scene;
use glam::DVec2;
use raster::{BevImage, Renderer};
use serde::{Deserialize, Serialize};

use crate::config::TrajectoryConfig;
use crate::error::{Error, Result};
use crate::model::{ModelInput, TrajectoryModel};
use crate::sample::body_to_world;

/// One intent hypothesis: a point to head for, with its probability.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IntentHypothesis {
    /// The intent point, world metres (a spot centre or a lane point at the sensing boundary).
    pub position_m: DVec2,
    /// The parking spot, for spot intents (painted into the mode's images when the model paints spots).
    pub spot_id: Option<u32>,
    /// The intent's probability, in [0, 1].
    pub probability: f64,
}

/// Anything that ranks the intents of an agent: the intent model, a physics baseline, the ground truth.
pub trait IntentSource {
    /// At most `k` intents of the agent of `inst` at its frame, most likely first.
    fn top_k(&self, scene: &Scene, inst: InstanceToken, k: usize) -> Result<Vec<IntentHypothesis>>;
}

/// One predicted mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mode {
    /// The intent the mode was decoded for.
    pub intent: IntentHypothesis,
    /// The mode's probability: the intent's probability renormalised over the returned modes (sums to 1).
    pub probability: f64,
    /// Poses `(x, y, ψ)` at `dt, 2·dt, ...` in the body frame at t = 0.
    pub body: Vec<[f32; 3]>,
    /// The same poses in the world frame.
    pub world: Vec<Pose>,
}

/// An agent's history on the model's grid, in its body frame at t = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentHistory {
    /// The world pose at t = 0.
    pub origin: Pose,
    /// The history instances, oldest first, ending with the current one.
    pub instances: Vec<InstanceToken>,
    /// History poses `(x, y, ψ)` in the body frame, oldest first.
    pub poses: Vec<[f32; 3]>,
    /// Signed speed at t = 0, m/s.
    pub speed_mps: f64,
}

/// The history of `inst` on the grid of `cfg`, or an [`Error::Input`] if the agent has not existed long enough.
pub fn agent_history(scene: &Scene, inst: InstanceToken, cfg: &TrajectoryConfig) -> Result<AgentHistory> {
    let grid = scene.states_on_grid(inst, cfg.history_steps - 1, 0, cfg.stride_frames)?;
    let states: Vec<_> = grid.states.iter().flatten().collect();
    if states.len() != cfg.history_steps {
        return Err(Error::Input {
            reason: format!(
                "instance {inst} has {} of the {} history poses the model needs",
                states.len(),
                cfg.history_steps
            ),
        });
    }
    let current = states[cfg.history_steps - 1];
    let origin = current.pose;
    Ok(AgentHistory {
        origin,
        instances: states.iter().map(|s| s.instance).collect(),
        poses: states
            .iter()
            .map(|s| {
                let r = s.pose.relative_to(&origin);
                [r.position_m.x as f32, r.position_m.y as f32, r.heading_rad as f32]
            })
            .collect(),
        speed_mps: current.signed_speed_mps,
    })
}

/// The trajectory model with its renderer: predicts k modes for one agent.
pub struct MultimodalPredictor<'a> {
    model: &'a TrajectoryModel,
    renderer: Option<Renderer<'a>>,
    device: Device,
}

impl<'a> MultimodalPredictor<'a> {
    /// A predictor for `model`; `lot` gives the history images' background (unused by the no-image variant).
    pub fn new(model: &'a TrajectoryModel, lot: &'a dlp_data::Lot) -> Result<MultimodalPredictor<'a>> {
        let cfg = model.config();
        let renderer = if cfg.uses_images() {
            Some(Renderer::new(lot, cfg.raster_config())?)
        } else {
            None
        };
        Ok(MultimodalPredictor {
            model,
            renderer,
            device: Device::Cpu,
        })
    }

    /// The model.
    pub fn model(&self) -> &TrajectoryModel {
        self.model
    }

    /// The renderer of the history images (`None` for the no-image variant).
    pub fn renderer(&self) -> Option<&Renderer<'a>> {
        self.renderer.as_ref()
    }

    /// The history images of `history`, `spot` painted in each when given, as `[T, 3, H, W]` floats.
    fn images(
        &self,
        scene: &Scene,
        history: &AgentHistory,
        spot: Option<u32>,
        buf: &mut Vec<BevImage>,
    ) -> Result<Vec<f32>> {
        let Some(renderer) = &self.renderer else {
            return Ok(Vec::new());
        };
        crate::sample::render_crops(renderer, scene, &history.instances, history.origin, spot, buf)?;
        Ok(buf.iter().flat_map(|img| img.to_chw_f32()).collect())
    }

    /// Predicts one mode per intent for the agent of `inst` at its frame (modes in the intents' order).
    pub fn predict(&self, scene: &Scene, inst: InstanceToken, intents: &[IntentHypothesis]) -> Result<Vec<Mode>> {
        let cfg = self.model.config();
        if intents.is_empty() {
            return Err(Error::Input {
                reason: "no intents".into(),
            });
        }
        if let Some(bad) = intents
            .iter()
            .find(|i| !(i.position_m.is_finite() && (0.0..=1.0).contains(&i.probability)))
        {
            return Err(Error::Input {
                reason: format!("intent {bad:?} is not finite or its probability is not in [0, 1]"),
            });
        }
        let history = agent_history(scene, inst, cfg)?;
        let m = intents.len();
        let t = cfg.history_steps;
        let px = cfg.image_size_px();
        let ego_from_world = history.origin.ego_from_world();
        let body_intents: Vec<f32> = intents
            .iter()
            .flat_map(|i| {
                let p = ego_from_world.transform_point2(i.position_m);
                [p.x as f32, p.y as f32]
            })
            .collect();
        let intents_t = Tensor::from_vec(body_intents, (m, 2), &self.device)?;
        let hist: Vec<f32> = history.poses.iter().flatten().copied().collect();
        let mut buf = Vec::new();
        let out = if cfg.paint_intent_spot && self.renderer.is_some() {
            // Each mode's images carry its own candidate spot: one encoder pass over the batch of modes.
            let mut data = Vec::with_capacity(m * t * 3 * px * px);
            for i in intents {
                data.extend(self.images(scene, &history, i.spot_id, &mut buf)?);
            }
            let input = ModelInput {
                images: Some(Tensor::from_vec(data, (m, t, 3, px, px), &self.device)?),
                history: Tensor::from_vec(hist.repeat(m), (m, t, 3), &self.device)?,
                intent: intents_t,
            };
            self.model.predict_batch(&input)?
        } else {
            let images = match self.renderer {
                Some(_) => Some(Tensor::from_vec(
                    self.images(scene, &history, None, &mut buf)?,
                    (1, t, 3, px, px),
                    &self.device,
                )?),
                None => None,
            };
            let input = ModelInput {
                images,
                history: Tensor::from_vec(hist, (1, t, 3), &self.device)?,
                intent: intents_t.narrow(0, 0, 1)?,
            };
            self.model.predict(&input, &intents_t)?
        };
        let poses = out.to_vec3::<f32>()?;
        let total: f64 = intents.iter().map(|i| i.probability).sum();
        Ok(intents
            .iter()
            .zip(poses)
            .map(|(intent, p)| {
                let body: Vec<[f32; 3]> = p.iter().map(|q| [q[0], q[1], q[2]]).collect();
                Mode {
                    intent: *intent,
                    probability: if total > 0.0 {
                        intent.probability / total
                    } else {
                        1.0 / m as f64
                    },
                    world: body_to_world(&history.origin, &body),
                    body,
                }
            })
            .collect())
    }

    /// Predicts the top-`k` modes of the agent of `inst` with intents from `source`.
    pub fn predict_top_k(
        &self,
        scene: &Scene,
        inst: InstanceToken,
        source: &dyn IntentSource,
        k: usize,
    ) -> Result<Vec<Mode>> {
        let intents = source.top_k(scene, inst, k)?;
        self.predict(scene, inst, &intents)
    }
}
