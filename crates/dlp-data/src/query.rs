//! The official toolkit's `Dataset` methods, on one scene, with the same semantics (documented per method) but
//! O(1) token and time lookups.

use glam::DVec2;

use crate::geometry::Pose;
use crate::token::{AgentToken, FrameToken, InstanceToken, ObstacleToken, SceneToken};
use crate::types::{Agent, AgentType, Frame, Instance, Obstacle, SceneRecord};
use crate::{Error, Result, Scene};

/// DLP's frame period, s: the drone videos are annotated at 25 frames per second, so frame `k` of a scene is at
/// about `k * FRAME_PERIOD_S` (timestamps are stored rounded to 0.01 s).
pub const FRAME_PERIOD_S: f64 = 0.04;
/// The toolkit's default tolerance of `get_frame_at_time`, s.
pub const FRAME_TIME_TOL_S: f64 = 0.039;
/// The toolkit's default speed below which an instance counts as static, m/s.
pub const STATIC_THRESHOLD_MPS: f64 = 0.02;
/// The toolkit's default type exclusions of `get_inst_at_location`.
pub const LOCATION_EXCLUDED_TYPES: &[AgentType] = &[AgentType::Pedestrian, AgentType::Undefined];

fn unknown(kind: &'static str, token: impl ToString) -> Error {
    Error::UnknownToken {
        kind,
        token: token.to_string(),
    }
}

impl Scene {
    /// The `_scene.json` record.
    pub fn record(&self) -> &SceneRecord {
        &self.parts.record
    }

    /// This scene's token.
    pub fn token(&self) -> SceneToken {
        self.parts.record.token
    }

    /// Frames in chain (time) order.
    pub fn frames(&self) -> impl ExactSizeIterator<Item = &Frame> + '_ {
        self.chain.iter().map(|&p| &self.parts.frames[p as usize])
    }

    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.chain.len()
    }

    /// Duration from the first to the last frame, s.
    pub fn duration_s(&self) -> f64 {
        match (
            self.frame_by_index(0),
            self.frame_by_index(self.chain.len().saturating_sub(1)),
        ) {
            (Some(a), Some(b)) => b.timestamp_s - a.timestamp_s,
            _ => 0.0,
        }
    }

    /// Agents in file order.
    pub fn agents(&self) -> &[Agent] {
        &self.parts.agents
    }

    /// Instances in file order.
    pub fn instances(&self) -> &[Instance] {
        &self.parts.instances
    }

    /// Obstacles in file order.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.parts.obstacles
    }

    /// The frame with this token (`get('frame', token)`).
    pub fn frame(&self, token: FrameToken) -> Result<&Frame> {
        self.frame_ix
            .get(&token)
            .map(|&i| &self.parts.frames[i as usize])
            .ok_or_else(|| unknown("frame", token))
    }

    /// The agent with this token.
    pub fn agent(&self, token: AgentToken) -> Result<&Agent> {
        self.agent_ix
            .get(&token)
            .map(|&i| &self.parts.agents[i as usize])
            .ok_or_else(|| unknown("agent", token))
    }

    /// The instance with this token.
    pub fn instance(&self, token: InstanceToken) -> Result<&Instance> {
        self.instance_ix
            .get(&token)
            .map(|&i| &self.parts.instances[i as usize])
            .ok_or_else(|| unknown("instance", token))
    }

    /// The obstacle with this token.
    pub fn obstacle(&self, token: ObstacleToken) -> Result<&Obstacle> {
        self.obstacle_ix
            .get(&token)
            .map(|&i| &self.parts.obstacles[i as usize])
            .ok_or_else(|| unknown("obstacle", token))
    }

    /// The frame at chain position `k` (0 = first frame).
    pub fn frame_by_index(&self, k: usize) -> Option<&Frame> {
        self.chain.get(k).map(|&p| &self.parts.frames[p as usize])
    }

    /// The chain position of a frame (0 = first frame).
    pub fn frame_index(&self, token: FrameToken) -> Result<usize> {
        self.frame_ix
            .get(&token)
            .map(|&i| self.chain_pos[i as usize] as usize)
            .ok_or_else(|| unknown("frame", token))
    }

    /// `get_frame_at_time`: the first frame in time order with |timestamp − t| < tol. The toolkit walks the whole
    /// chain; this guesses the index from the mean frame interval and checks its neighbours, falling back to a binary
    /// search, with the same result. Errors where the toolkit's assertion fails.
    pub fn frame_at_time(&self, time_s: f64, tol_s: f64) -> Result<&Frame> {
        let n = self.chain.len();
        let ts = |k: usize| self.parts.frames[self.chain[k] as usize].timestamp_s;
        let hit = |k: usize| (ts(k) - time_s).abs() < tol_s;
        let none = || Error::NoFrameAtTime {
            scene: self.token().to_string(),
            time_s,
            tol_s,
        };
        if n == 0 || !time_s.is_finite() || tol_s.is_nan() {
            return Err(none());
        }
        let (t0, t1) = (ts(0), ts(n - 1));
        let guess = if n > 1 && t1 > t0 {
            let k = ((time_s - t0) / ((t1 - t0) / (n - 1) as f64)).round();
            k.clamp(0.0, (n - 1) as f64) as usize
        } else {
            0
        };
        let found = (guess.saturating_sub(2)..=(guess + 2).min(n - 1))
            .find(|&k| hit(k))
            .or_else(|| {
                // Non-uniform spacing: the first frame not earlier than t − tol, and its neighbours.
                let first = self
                    .chain
                    .partition_point(|&p| self.parts.frames[p as usize].timestamp_s <= time_s - tol_s);
                (first.saturating_sub(1)..=(first + 1).min(n - 1)).find(|&k| hit(k))
            });
        let mut k = found.ok_or_else(none)?;
        while k > 0 && hit(k - 1) {
            k -= 1;
        }
        Ok(&self.parts.frames[self.chain[k] as usize])
    }

    fn resolve(&self, token: Option<InstanceToken>) -> Option<&Instance> {
        token
            .and_then(|t| self.instance_ix.get(&t))
            .map(|&i| &self.parts.instances[i as usize])
    }

    /// The agent's next instance, if it exists (a dangling link ends the chain).
    pub fn next_instance(&self, inst: &Instance) -> Option<&Instance> {
        self.resolve(inst.next)
    }

    /// The agent's previous instance, if it exists.
    pub fn prev_instance(&self, inst: &Instance) -> Option<&Instance> {
        self.resolve(inst.prev)
    }

    /// `get_agent_instances`: the agent's instances from `first_instance` along `next`.
    pub fn agent_instances(&self, agent: AgentToken) -> Result<Vec<&Instance>> {
        let a = self.agent(agent)?;
        let mut out = Vec::new();
        let mut cur = self.resolve(Some(a.first_instance));
        while let Some(i) = cur {
            out.push(i);
            cur = self.next_instance(i);
        }
        Ok(out)
    }

    fn instance_timeline(&self, token: InstanceToken, steps: usize, forward: bool) -> Result<Vec<&Instance>> {
        let mut cur = self.instance(token)?;
        let mut out = vec![cur];
        for _ in 0..steps {
            let next = if forward {
                self.next_instance(cur)
            } else {
                self.prev_instance(cur)
            };
            let Some(n) = next else { break };
            out.push(n);
            cur = n;
        }
        if !forward {
            out.reverse();
        }
        Ok(out)
    }

    /// `get_agent_future`: `[current, +1, ..., +steps]`, shorter at the chain's end.
    pub fn agent_future(&self, inst: InstanceToken, steps: usize) -> Result<Vec<&Instance>> {
        self.instance_timeline(inst, steps, true)
    }

    /// `get_agent_past`: `[−steps, ..., −1, current]` (oldest first), shorter at the chain's start.
    pub fn agent_past(&self, inst: InstanceToken, steps: usize) -> Result<Vec<&Instance>> {
        self.instance_timeline(inst, steps, false)
    }

    /// `get_future_frames`: `[current, +1, ..., +steps]`, clipped at the last frame.
    pub fn future_frames(&self, frame: FrameToken, steps: usize) -> Result<Vec<&Frame>> {
        let k = self.frame_index(frame)?;
        let end = k.saturating_add(steps).min(self.chain.len() - 1);
        Ok((k..=end).filter_map(|j| self.frame_by_index(j)).collect())
    }

    /// `get_past_frames`: `[−steps, ..., current]` (oldest first), clipped at the first frame.
    pub fn past_frames(&self, frame: FrameToken, steps: usize) -> Result<Vec<&Frame>> {
        let k = self.frame_index(frame)?;
        Ok((k.saturating_sub(steps)..=k)
            .filter_map(|j| self.frame_by_index(j))
            .collect())
    }

    /// `signed_speed`: +speed when the heading points along the motion from the previous to the next instance
    /// (a missing neighbour is replaced by the instance itself), else −speed. A static car therefore gets −0.0, and
    /// so does a car moving exactly sideways.
    pub fn signed_speed_of(&self, inst: &Instance) -> f64 {
        let next = self.next_instance(inst).unwrap_or(inst);
        let prev = self.prev_instance(inst).unwrap_or(inst);
        let motion = next.coords_m - prev.coords_m;
        let (s, c) = inst.heading_rad.sin_cos();
        if c * motion.x + s * motion.y > 0.0 {
            inst.speed_mps
        } else {
            -inst.speed_mps
        }
    }

    /// [`Scene::signed_speed_of`] by token.
    pub fn signed_speed(&self, inst: InstanceToken) -> Result<f64> {
        self.instance(inst).map(|i| self.signed_speed_of(i))
    }

    /// `get_future_traj`: rows `[x, y, heading, signed_speed]` from the current instance to the chain's end, with
    /// the static head and tail trimmed (|v| < `static_threshold_mps`). Exactly as the toolkit, the slice is
    /// end-exclusive, so **the last moving row is dropped**; when nothing moves, the single current row is returned.
    pub fn future_traj(&self, inst: InstanceToken, static_threshold_mps: f64) -> Result<Vec<[f64; 4]>> {
        let mut traj = Vec::new();
        let mut cur = Some(self.instance(inst)?);
        while let Some(i) = cur {
            traj.push([i.coords_m.x, i.coords_m.y, i.heading_rad, self.signed_speed_of(i)]);
            cur = self.next_instance(i);
        }
        let last = traj.len() - 1;
        let is_static = |row: &[f64; 4]| row[3].abs() < static_threshold_mps;
        let mut start = 0;
        while start < last && is_static(&traj[start]) {
            start += 1;
        }
        let mut end = last;
        while end > 0 && is_static(&traj[end]) {
            end -= 1;
        }
        if end > start {
            traj.truncate(end);
            traj.drain(..start);
        } else {
            traj.truncate(1);
        }
        Ok(traj)
    }

    /// `get_inst_at_location`: the instance of `frame` closest to `point_m` (squared distance, ties to the first
    /// in the frame's list) whose agent type is not in `exclude`; `None` if there is none.
    pub fn inst_at_location(
        &self,
        frame: FrameToken,
        point_m: DVec2,
        exclude: &[AgentType],
    ) -> Result<Option<&Instance>> {
        let f = self.frame(frame)?;
        let mut best: Option<(f64, &Instance)> = None;
        for &t in &f.instances {
            let inst = self.instance(t)?;
            let agent = self.agent(inst.agent)?;
            if exclude.contains(&agent.agent_type) {
                continue;
            }
            let d = (point_m.x - inst.coords_m.x).powi(2) + (point_m.y - inst.coords_m.y).powi(2);
            if best.is_none_or(|(b, _)| d < b) {
                best = Some((d, inst));
            }
        }
        Ok(best.map(|(_, i)| i))
    }

    /// The pose of an instance.
    pub fn pose_of(inst: &Instance) -> Pose {
        Pose::new(inst.coords_m, inst.heading_rad)
    }
}
