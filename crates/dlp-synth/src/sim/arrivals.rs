//! Vehicles entering the scene: the initial population of the lot (static vehicles and buses in a share of
//! the spots, parked vehicles that will leave) and Poisson arrivals at the gate, which wait while the gate road or
//! the junction area it ends in is busy.

use dlp_data::types::AgentType;
use glam::DVec2;

use super::{Goal, Mode, SpotState, StaticVehicle, World};
use crate::geom::Obb;
use crate::maneuver::{parked_pose, ParkStyle};
use crate::vehicle::Body;

impl<'a> World<'a> {
    /// Static vehicles, buses and the parked vehicles that will leave.
    pub(super) fn populate(&mut self) {
        let share = self.rng.range(self.cfg.obstacle_share.min, self.cfg.obstacle_share.max);
        let buses = if self.cfg.max_buses > 0 {
            self.rng.index(self.cfg.max_buses as usize + 1)
        } else {
            0
        };
        // Buses cover 2×2 blocks of two-row areas.
        let mut blocks = Vec::new();
        for area in self.lot.parking_areas() {
            for sub in &area.sub_areas {
                if sub.rows == 2 && sub.cols >= 2 {
                    let base = area.spot_ids.start;
                    for c in 0..sub.cols - 1 {
                        let c = c as u32;
                        let cols = sub.cols as u32;
                        blocks.push([base + c, base + c + 1, base + cols + c, base + cols + c + 1]);
                    }
                }
            }
        }
        for _ in 0..buses {
            if blocks.is_empty() {
                break;
            }
            let b = blocks[self.rng.index(blocks.len())];
            if b.iter()
                .any(|&id| self.spots.get(id as usize - 1) != Some(&SpotState::Free))
            {
                continue;
            }
            let spots: Vec<_> = b.iter().filter_map(|&id| self.lot.spot(id)).collect();
            if spots.len() != 4 {
                continue;
            }
            let center = spots.iter().map(|s| s.center()).sum::<DVec2>() / 4.0;
            let axis = spots[0].heading_rad()
                + if self.rng.chance(0.5) {
                    std::f64::consts::PI
                } else {
                    0.0
                };
            let body = Body::sample(AgentType::Bus, &mut self.rng);
            let heading = dlp_data::wrap_angle(axis + 0.01 * self.rng.normal());
            let id = self.new_id();
            let obb = Obb::new(center, heading, body.length, body.width);
            for &s in &b {
                self.spots[s as usize - 1] = SpotState::Static;
            }
            self.statics.push(StaticVehicle { id, body, obb, heading });
        }
        for k in 0..self.spots.len() {
            if self.spots[k] != SpotState::Free {
                continue;
            }
            let id = k as u32 + 1;
            let info = self.layout.spot(id).cloned();
            if self.rng.chance(share) || info.is_none() {
                let kind = self.kind();
                let body = Body::sample(kind, &mut self.rng);
                let Some(spot) = self.lot.spot(id) else { continue };
                let (axis, across) = match &info {
                    Some(i) => (i.n, i.t),
                    None => (
                        DVec2::from_angle(spot.heading_rad()),
                        DVec2::from_angle(spot.heading_rad()).perp(),
                    ),
                };
                let depth = info.as_ref().map_or(5.0, |i| i.depth);
                let width = info.as_ref().map_or(2.5, |i| i.width);
                let slack_l = ((depth - body.length) / 2.0 - 0.05).clamp(0.0, 0.3);
                let slack_w = ((width - body.width) / 2.0 - 0.12).clamp(0.0, 0.15);
                let center = spot.center()
                    + axis * self.rng.range(-slack_l, slack_l)
                    + across * self.rng.range(-slack_w, slack_w);
                let flip = if self.rng.chance(0.6) { -1.0 } else { 1.0 };
                let h = axis * flip;
                let heading = dlp_data::wrap_angle(h.y.atan2(h.x) + 0.012 * self.rng.normal());
                let sid = self.new_id();
                self.spots[k] = SpotState::Static;
                self.statics.push(StaticVehicle {
                    id: sid,
                    obb: Obb::new(center, heading, body.length, body.width),
                    body,
                    heading,
                });
            } else if self.rng.chance(self.cfg.initial_leaver_share) {
                let Some(info) = info else { continue };
                let kind = self.kind();
                let body = Body::sample(kind, &mut self.rng);
                let style = if self.rng.chance(0.4) {
                    ParkStyle::ReverseIn
                } else {
                    ParkStyle::NoseIn
                };
                let (ra, heading) = parked_pose(&info, &body, style);
                let leave_at = self.rng.range(3.0, (self.cfg.duration_s * 0.8).max(3.0));
                let mut v = self.new_vehicle(body, ra, heading, Goal::Exit);
                v.mode = Mode::Parked {
                    leave_at: Some(leave_at),
                    next_try: leave_at,
                };
                v.outcome.spot = Some(id);
                v.outcome.style = Some(style);
                v.first_frame = 0;
                self.spots[k] = SpotState::Occupied;
                self.vehicles.push(v);
            }
        }
    }

    pub(super) fn arrivals(&mut self, k: usize) {
        while self.next_arrival <= self.t {
            self.pending += 1;
            self.next_arrival += self.rng.exponential(60.0 / self.cfg.arrivals_per_min.max(1e-9));
        }
        if self.pending == 0 {
            return;
        }
        let moving = self.vehicles.iter().filter(|v| v.active()).count();
        if moving >= self.cfg.max_moving as usize {
            return;
        }
        let gate = self.node_pos(self.layout.gate_node);
        let spawn_raw = gate + self.layout.gate_out * 2.6;
        if self
            .vehicles
            .iter()
            .any(|v| v.active() && v.center().distance(spawn_raw) < 10.0)
        {
            return;
        }
        // Leavers about to drive out through the gate go first (their turn onto the gate road sweeps the lane
        // where an arrival would stand).
        let gate_pos = self.node_pos(self.layout.gate_node);
        if self
            .vehicles
            .iter()
            .any(|v| v.active() && v.goal == Goal::Exit && v.center().distance(gate_pos) < 16.0)
        {
            return;
        }
        // A spawn well inside a junction area takes the area, so it waits until the area is free and nobody
        // queues. A spawn at the edge of an area (a gate road ending in a junction) enters standing and queues
        // for the area like any other arrival: the traffic circulating past the gate does not lock it.
        let spawn_box = Obb::new(
            spawn_raw - self.layout.gate_out * 1.4,
            (-self.layout.gate_out).to_angle(),
            5.4,
            2.1,
        );
        let busy = |w: &World<'_>, j: usize| {
            !w.junctions[j].holders.is_empty()
                || !w.junctions[j].queue.is_empty()
                || w.vehicles
                    .iter()
                    .any(|o| o.active() && w.junctions[j].touches(&o.obb()))
        };
        let spawn_junction = (0..self.junctions.len()).find(|&j| self.junctions[j].holds(&spawn_box));
        if spawn_junction.is_some_and(|j| busy(self, j)) {
            return;
        }
        let edge: Vec<usize> = (0..self.junctions.len())
            .filter(|&j| self.junctions[j].touches(&spawn_box))
            .collect();
        // Nor while a leaver holds or waits for that area: it is on its way up the gate road.
        let leaver_at = |j: usize| {
            let jn = &self.junctions[j];
            jn.holders
                .iter()
                .map(|h| h.0)
                .chain(jn.queue.iter().copied())
                .any(|h| self.vehicles[h].goal == Goal::Exit)
        };
        if edge.iter().any(|&j| leaver_at(j)) {
            return;
        }
        let start_standing = edge.iter().any(|&j| busy(self, j));
        let kind = self.kind();
        let body = Body::sample(kind, &mut self.rng);
        let mut v = self.new_vehicle(body, spawn_raw, 0.0, Goal::Park);
        self.vehicles.push(v.clone());
        let vi = self.vehicles.len() - 1;
        let Some(a) = self.choose_aisle(vi) else {
            self.vehicles.pop();
            return;
        };
        let Some((lane, end_node, dead)) = self.route_through_aisle(vi, vec![spawn_raw], self.layout.gate_node, a)
        else {
            self.vehicles.pop();
            return;
        };
        // Into a dead-end aisle only with a spot claimed there.
        let claim = if dead { self.spur_claim_candidate(vi, a) } else { None };
        if dead && claim.is_none() {
            self.vehicles.pop();
            return;
        }
        v = self.vehicles.pop().unwrap_or(v);
        let p0 = lane.path.point(0.0);
        let t0 = lane.path.tangent(0.0);
        v.kin.rear_axle = p0;
        v.kin.heading = t0.y.atan2(t0.x);
        v.kin.speed = if start_standing { 0.0 } else { v.cruise_v.min(2.5) };
        v.lane = Some(lane);
        v.lane_s = 0.0;
        v.lane_last_node = end_node;
        v.route_aisle = Some(a);
        v.route_dead = dead;
        v.visits[a] += 1;
        v.first_frame = k;
        v.search_t0 = self.t;
        self.pending -= 1;
        if let Some(id) = claim {
            self.spots[id as usize - 1] = SpotState::Claimed(v.id);
            v.claim = Some(id);
        }
        self.vehicles.push(v);
        if let Some(j) = spawn_junction {
            self.junctions[j].holders.push((self.vehicles.len() - 1, self.t));
        }
    }
}
