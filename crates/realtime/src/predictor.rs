//! [`RealtimePredictor`]: intents and k trajectories for every moving vehicle of each frame of a stream.

use std::collections::HashMap;

use dlp_data::token::{AgentToken, FrameToken, InstanceToken};
use dlp_data::Scene;
use intent::{IntentPrediction, IntentPredictor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use trajectory::{Mode, MultimodalPredictor};

use crate::error::{Error, Result};
use crate::source::hypotheses;

/// What the predictor predicts for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealtimeConfig {
    /// Modes per vehicle (the top-k intents), at least 1.
    pub modes: usize,
    /// Vehicles slower than this (|speed|, m/s) are not predicted (parked or waiting).
    pub min_speed_mps: f64,
    /// A vehicle unseen for this long (s) is forgotten.
    pub forget_after_s: f64,
}

impl Default for RealtimeConfig {
    /// 3 modes, vehicles above 0.3 m/s, tracks forgotten after 10 s.
    fn default() -> Self {
        Self {
            modes: 3,
            min_speed_mps: 0.3,
            forget_after_s: 10.0,
        }
    }
}

impl RealtimeConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.modes == 0 {
            return Err(Error::InvalidConfig {
                field: "modes",
                reason: "must be at least 1".into(),
            });
        }
        if !(self.min_speed_mps.is_finite() && self.min_speed_mps >= 0.0) {
            return Err(Error::InvalidConfig {
                field: "min_speed_mps",
                reason: format!("{} is not a finite non-negative speed", self.min_speed_mps),
            });
        }
        if !(self.forget_after_s.is_finite() && self.forget_after_s > 0.0) {
            return Err(Error::InvalidConfig {
                field: "forget_after_s",
                reason: format!("{} is not a positive duration", self.forget_after_s),
            });
        }
        Ok(())
    }
}

/// The prediction for one vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentForecast {
    /// The vehicle.
    pub agent: AgentToken,
    /// Its instance in the frame.
    pub instance: InstanceToken,
    /// Its full intent distribution, most likely first.
    pub intents: IntentPrediction,
    /// One trajectory per top-k intent, in the intents' order (probabilities renormalised over the k).
    pub modes: Vec<Mode>,
    /// Seconds since the predictor first saw this vehicle.
    pub tracked_s: f64,
}

/// Why a moving vehicle of the frame got no prediction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Skipped {
    /// The vehicle.
    pub agent: AgentToken,
    /// Why (e.g. not enough history yet, no intent candidates).
    pub reason: String,
}

/// Everything predicted at one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameForecast {
    /// The frame.
    pub frame: FrameToken,
    /// Its timestamp, s.
    pub timestamp_s: f64,
    /// Predicted vehicles, in the frame's instance order.
    pub agents: Vec<AgentForecast>,
    /// Moving vehicles that could not be predicted, with the reason.
    pub skipped: Vec<Skipped>,
}

#[derive(Debug, Clone, Copy)]
struct Track {
    first_seen_s: f64,
    last_seen_s: f64,
}

/// Predicts a stream of frames: feed frames in time order with [`RealtimePredictor::step`]; each call uses only
/// the frame and the frames before it (the history on the model's grid), never the future.
///
/// Work shared inside a frame: each vehicle's intent candidates are scored from one set of base feature maps
/// (the intent crate's shared computation); its history is encoded once for all its modes (unless the model paints
/// each mode's spot into the images) and the k modes are decoded as one batch with cached keys and values.
/// Across frames the predictor keeps a track per vehicle (first and last time seen) and forgets vehicles that left.
pub struct RealtimePredictor<'p, 'l> {
    intents: &'p IntentPredictor<'l>,
    trajectories: &'p MultimodalPredictor<'l>,
    cfg: RealtimeConfig,
    tracks: HashMap<AgentToken, Track>,
}

impl<'p, 'l> RealtimePredictor<'p, 'l> {
    /// A predictor over the two models.
    pub fn new(
        intents: &'p IntentPredictor<'l>,
        trajectories: &'p MultimodalPredictor<'l>,
        cfg: RealtimeConfig,
    ) -> Result<Self> {
        cfg.validate()?;
        Ok(Self {
            intents,
            trajectories,
            cfg,
            tracks: HashMap::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &RealtimeConfig {
        &self.cfg
    }

    /// Vehicles currently tracked.
    pub fn tracked(&self) -> usize {
        self.tracks.len()
    }

    /// Predicts every moving vehicle of `frame`.
    pub fn step(&mut self, scene: &Scene, frame: FrameToken) -> Result<FrameForecast> {
        let f = scene.frame(frame)?;
        let now = f.timestamp_s;
        let mut movers: Vec<(AgentToken, InstanceToken)> = Vec::new();
        for &inst in &f.instances {
            let i = scene.instance(inst)?;
            let agent = scene.agent(i.agent)?;
            if !agent.agent_type.is_vehicle() {
                continue;
            }
            let t = self.tracks.entry(i.agent).or_insert(Track {
                first_seen_s: now,
                last_seen_s: now,
            });
            t.last_seen_s = now;
            if i.speed_mps.abs() >= self.cfg.min_speed_mps {
                movers.push((i.agent, inst));
            }
        }
        let forget = self.cfg.forget_after_s;
        self.tracks.retain(|_, t| now - t.last_seen_s <= forget);

        // Vehicles are independent: predict them in parallel (the decoder's small steps run single-threaded, so
        // two vehicles at once use two cores where one would leave a core idle).
        let outcomes: Vec<Result<Outcome>> = movers
            .par_iter()
            .map(|&(_, inst)| self.predict_agent(scene, inst))
            .collect();
        let mut agents = Vec::with_capacity(movers.len());
        let mut skipped = Vec::new();
        for (&(agent, inst), outcome) in movers.iter().zip(outcomes) {
            match outcome? {
                Outcome::Predicted(intents, modes) => {
                    let tracked_s = self.tracks.get(&agent).map_or(0.0, |t| now - t.first_seen_s);
                    agents.push(AgentForecast {
                        agent,
                        instance: inst,
                        intents,
                        modes,
                        tracked_s,
                    });
                }
                Outcome::Skipped(reason) => skipped.push(Skipped { agent, reason }),
            }
        }
        Ok(FrameForecast {
            frame,
            timestamp_s: now,
            agents,
            skipped,
        })
    }

    /// One vehicle. An agent the models cannot predict yet (too little history, nothing to choose from) is an
    /// [`Outcome::Skipped`]; a failure of the models themselves is an error.
    fn predict_agent(&self, scene: &Scene, inst: InstanceToken) -> Result<Outcome> {
        let tag = |e: &dyn std::fmt::Display| e.to_string();
        // The history check is cheap and the most common reason to skip (a vehicle that just appeared).
        match trajectory::predictor::agent_history(scene, inst, self.trajectories.model().config()) {
            Ok(_) => {}
            Err(trajectory::Error::Input { reason }) => return Ok(Outcome::Skipped(reason)),
            Err(source) => {
                return Err(Error::Trajectory {
                    instance: inst.to_string(),
                    source: Box::new(source),
                })
            }
        }
        let intents = match self.intents.predict(scene, inst) {
            Ok(p) => p,
            Err(intent::Error::NotPredictable { reason, .. }) => return Ok(Outcome::Skipped(reason)),
            Err(source) => {
                return Err(Error::Intent {
                    instance: inst.to_string(),
                    source: Box::new(source),
                })
            }
        };
        let hyps = hypotheses(&intents, self.cfg.modes);
        if hyps.is_empty() {
            return Ok(Outcome::Skipped("no intent candidates".into()));
        }
        let modes = self
            .trajectories
            .predict(scene, inst, &hyps)
            .map_err(|source| Error::Trajectory {
                instance: tag(&inst),
                source: Box::new(source),
            })?;
        Ok(Outcome::Predicted(intents, modes))
    }
}

enum Outcome {
    Predicted(IntentPrediction, Vec<Mode>),
    Skipped(String),
}
