//! An agent's states on a regular grid of frames (e.g. every 10 frames = 0.4 s), with validity, as the models need.

use serde::{Deserialize, Serialize};

use crate::geometry::Pose;
use crate::token::InstanceToken;
use crate::types::Instance;
use crate::{Result, Scene};

/// One agent's state at one grid point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// The instance sampled.
    pub instance: InstanceToken,
    /// Its frame's chain position.
    pub frame_index: usize,
    /// Its frame's timestamp, s.
    pub time_s: f64,
    /// Position and heading (as stored) in the world frame.
    pub pose: Pose,
    /// [`Scene::signed_speed_of`], m/s.
    pub signed_speed_mps: f64,
}

/// States at frame offsets `−past·stride, ..., −stride, 0, +stride, ..., +future·stride` from an instance; `None`
/// where the agent does not exist at that frame (its track starts later or ends earlier).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateGrid {
    /// Frames between grid points.
    pub stride_frames: usize,
    /// Number of grid points before the current one.
    pub past_steps: usize,
    /// Oldest first; index `past_steps` is the current instance (always `Some`).
    pub states: Vec<Option<AgentState>>,
}

impl StateGrid {
    /// The current state (grid offset 0).
    pub fn current(&self) -> Option<&AgentState> {
        self.states.get(self.past_steps).and_then(Option::as_ref)
    }

    /// The past states, oldest first, ending with the current one.
    pub fn past(&self) -> &[Option<AgentState>] {
        &self.states[..=self.past_steps.min(self.states.len().saturating_sub(1))]
    }

    /// The future states, excluding the current one.
    pub fn future(&self) -> &[Option<AgentState>] {
        self.states.get(self.past_steps + 1..).unwrap_or(&[])
    }

    /// Whether every grid point has a state.
    pub fn is_complete(&self) -> bool {
        self.states.iter().all(Option::is_some)
    }
}

impl Scene {
    fn state_of(&self, inst: &Instance) -> Result<AgentState> {
        let frame_index = self.frame_index(inst.frame)?;
        Ok(AgentState {
            instance: inst.token,
            frame_index,
            time_s: self.frame(inst.frame)?.timestamp_s,
            pose: Scene::pose_of(inst),
            signed_speed_mps: self.signed_speed_of(inst),
        })
    }

    /// Samples the agent of `inst` every `stride_frames` frames around it: `past_steps` points before, the current
    /// one, and `future_steps` after. A grid point is `Some` only if the instance found by walking the agent's chain
    /// lies at exactly the expected frame (gaps in a track give `None`, never a neighbouring state).
    pub fn states_on_grid(
        &self,
        inst: InstanceToken,
        past_steps: usize,
        future_steps: usize,
        stride_frames: usize,
    ) -> Result<StateGrid> {
        let stride = stride_frames.max(1);
        let current = self.instance(inst)?;
        let k0 = self.frame_index(current.frame)?;
        let mut states = vec![None; past_steps + 1 + future_steps];
        for (forward, steps) in [(false, past_steps), (true, future_steps)] {
            let mut cur = current;
            for step in 1..=steps {
                let mut ok = true;
                for _ in 0..stride {
                    match if forward {
                        self.next_instance(cur)
                    } else {
                        self.prev_instance(cur)
                    } {
                        Some(n) => cur = n,
                        None => {
                            ok = false;
                            break;
                        }
                    }
                }
                if !ok {
                    break;
                }
                let state = self.state_of(cur)?;
                let expected = if forward {
                    k0.checked_add(step * stride)
                } else {
                    k0.checked_sub(step * stride)
                };
                let slot = if forward { past_steps + step } else { past_steps - step };
                if Some(state.frame_index) == expected {
                    states[slot] = Some(state);
                }
            }
        }
        states[past_steps] = Some(self.state_of(current)?);
        Ok(StateGrid {
            stride_frames: stride,
            past_steps,
            states,
        })
    }
}
