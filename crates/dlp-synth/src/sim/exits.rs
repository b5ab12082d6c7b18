//! Leaving: unparking towards an aisle end that the circulation leads on to the gate from, and the way out to the
//! gate (or a turn-round first when the way out starts across the heading).

use glam::DVec2;

use super::{Goal, Mode, Purpose, World};
use crate::geom::Obb;
use crate::layout::LanePath;
use crate::maneuver::{plan_turnaround, plan_unpark, Checker};

/// How much of a way out must lie on the drivable area (from 1 m on), m.
const EXIT_START_CHECK_M: f64 = 8.0;
/// Largest angle between a leaving vehicle's heading and the start of its way out, rad.
const EXIT_START_MAX_TURN_RAD: f64 = 0.6;

impl<'a> World<'a> {
    pub(super) fn try_unpark(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        let (Some(id), Some(style)) = (v.outcome.spot, v.outcome.style) else {
            return;
        };
        // Near the gate, wait while an arrival is still on the gate road (the way out sweeps its lane).
        let gate_pos = self.node_pos(self.layout.gate_node);
        if v.center().distance(gate_pos) < 16.0
            && self
                .vehicles
                .iter()
                .any(|o| o.active() && o.goal == Goal::Park && self.lot.inside_entrance(o.center()))
        {
            let t = self.t;
            if let Mode::Parked { next_try, .. } = &mut self.vehicles[vi].mode {
                *next_try = t + 1.0;
            }
            return;
        }
        let Some(info) = self.layout.spot(id).cloned() else {
            return;
        };
        let Some(spot) = self.lot.spot(id) else { return };
        let aisle = &self.layout.aisles[info.aisle];
        let gate = self.layout.gate_node;
        let first = aisle.nodes[0];
        let last = aisle.nodes[aisle.nodes.len() - 1];
        // Leaving towards an aisle end: only the way the circulation allows, and only where the gate is reachable.
        let cost = |node: usize, dead: bool, forward: bool| {
            if dead || !self.layout.aisle_drivable(info.aisle, forward) {
                f64::INFINITY
            } else {
                let dir = if forward { aisle.dir } else { -aisle.dir };
                self.layout
                    .circ
                    .route(node, gate, Some(dir))
                    .map_or(f64::INFINITY, |r| r.1)
                    + self.node_pos(node).distance(info.mouth)
            }
        };
        let to_start = cost(first, aisle.dead_start, false);
        let to_end = cost(last, aisle.dead_end, true);
        let mut dirs = vec![];
        if to_end <= to_start {
            if to_end.is_finite() {
                dirs.push(aisle.dir);
            }
            if to_start.is_finite() {
                dirs.push(-aisle.dir);
            }
        } else {
            dirs.push(-aisle.dir);
            if to_end.is_finite() {
                dirs.push(aisle.dir);
            }
        }
        let statics = self.statics_for(vi);
        let checker = Checker {
            lot: self.lot,
            statics: &statics,
        };
        for d in dirs {
            let Some(pieces) = plan_unpark(&checker, &v.body, &info, spot, style, d, self.cfg.lane_offset_m) else {
                continue;
            };
            let region = self.region_of(v, &pieces, 0.0);
            let boxes: Vec<Obb> = region.iter().map(|r| r.2).collect();
            if !self.region_free(vi, &boxes, false) {
                continue;
            }
            let v = &mut self.vehicles[vi];
            v.reservation = region;
            v.goal = Goal::Exit;
            v.outcome.in_spot = false;
            v.mode = Mode::maneuver(pieces, 0.6, Purpose::Unpark);
            return;
        }
        let t = self.t;
        if let Mode::Parked { next_try, .. } = &mut self.vehicles[vi].mode {
            *next_try = t + 1.0;
        }
    }

    pub(super) fn start_exit(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        let dir = DVec2::from_angle(v.kin.heading);
        let center_line = v.kin.rear_axle + dir.perp() * self.cfg.lane_offset_m;
        let g = self.lot.lane_graph();
        // The nearest nodes ahead from which the circulation leads to the gate (heading on as now).
        let mut ahead: Vec<usize> = (0..g.node_count())
            .filter(|&n| (self.node_pos(n) - center_line).dot(dir) > 2.0)
            .collect();
        ahead.sort_by(|&a, &b| {
            let da = self.node_pos(a).distance(center_line);
            let db = self.node_pos(b).distance(center_line);
            da.total_cmp(&db).then(a.cmp(&b))
        });
        let gate = self.layout.gate_node;
        let gate_pos = self.node_pos(gate);
        let route = ahead
            .iter()
            .take(6)
            .find_map(|&n| self.layout.circ.route(n, gate, Some(dir)));
        let lane = route.and_then(|r| {
            let mut raw = vec![center_line];
            raw.extend(r.0.iter().map(|&n| self.node_pos(n)));
            raw.push(gate_pos + self.layout.gate_out * 3.2);
            // The first node ahead stays: the way out leaves straight on, not across the heading.
            self.pull_string_from(&mut raw, 2);
            LanePath::new(raw, self.cfg.lane_offset_m, v.body.lane_corner_radius_m())
        });
        // A way out that starts across the vehicle's heading (it stands in a junction, past the turn) would be
        // taken at full lock and run wide into the spots beyond: turn round instead.
        // Nor may it start across spots: its first metres (the rear axle's way) stay on the drivable area.
        let drivable_start = |l: &LanePath| {
            let end = l.path.length().min(EXIT_START_CHECK_M);
            (2..=(end / 0.5) as usize).all(|k| self.lot.is_drivable(l.path.point(0.5 * k as f64)))
        };
        let usable = lane
            .as_ref()
            .is_some_and(|l| l.path.tangent(0.0).dot(dir) > EXIT_START_MAX_TURN_RAD.cos() && drivable_start(l));
        if !usable {
            // Facing the wrong way (into a dead end): turn round first, then leave (see `finish_maneuver`).
            let statics = self.statics_for(vi);
            let aisle = self.layout.aisle_at(v.center(), dir).map(|(k, _, _)| k);
            if let (Some(a), Some(pieces)) = (
                aisle,
                plan_turnaround(self.lot, &statics, &v.body, v.kin.rear_axle, v.kin.heading),
            ) {
                let region = self.region_of(v, &pieces, 0.0);
                let v = &mut self.vehicles[vi];
                v.goal = Goal::Exit;
                v.outcome.left = true;
                v.reservation = region;
                v.mode = Mode::maneuver(pieces, 0.5, Purpose::Turn(a));
                return;
            }
        }
        // With no room to turn round either, take the way out as it is rather than stand for good.
        let v = &mut self.vehicles[vi];
        v.goal = Goal::Exit;
        v.mode = Mode::Cruise;
        v.outcome.left = true;
        v.lane_s = lane.as_ref().map_or(0.0, |l| l.path.project(v.kin.rear_axle, 0.0, 5.0));
        v.lane = lane;
        v.route_dead = true;
    }
}
