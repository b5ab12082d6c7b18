//! Turning round at the end of a dead-end aisle without a spot: planning the multi-point turn, taking it when
//! its region is free, and cruising back along the aisle afterwards.

use glam::DVec2;

use super::{Mode, Purpose, World};
use crate::geom::Obb;
use crate::layout::LanePath;
use crate::maneuver::plan_turnaround;

impl<'a> World<'a> {
    /// At the end of a dead-end aisle without a spot: plan a multi-point turn and take it when its region is free.
    pub(super) fn maybe_turn(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        if !matches!(v.mode, Mode::Cruise) || !v.route_dead || self.t < v.next_turn_try {
            return;
        }
        let (Some(lane), Some(a)) = (&v.lane, v.route_aisle) else {
            return;
        };
        let at_end = lane.path.length() - v.lane_s <= 1.0;
        let queued = v.wait_s > 3.0
            && self
                .layout
                .aisle_at(v.center(), DVec2::from_angle(v.kin.heading))
                .is_some_and(|(k, _, _)| Some(k) == v.route_aisle);
        if !(at_end || queued) || v.kin.speed > 0.3 {
            return;
        }
        let statics = self.statics_for(vi);
        let plan = plan_turnaround(self.lot, &statics, &v.body, v.kin.rear_axle, v.kin.heading);
        let t = self.t;
        // The turn must end in the aisle, facing along it (a turn that swings out through a junction into another
        // aisle would leave the vehicle off the lane it cruises back on).
        let ends_in_aisle = plan.as_ref().is_some_and(|pieces| {
            pieces.last().is_some_and(|last| {
                let end = self.sample_box(v, &last.path, last.path.length(), last.reverse);
                self.layout
                    .aisle_at(end.center_m, end.axis)
                    .is_some_and(|(k, _, _)| k == a)
            })
        });
        let Some(pieces) = plan.filter(|_| ends_in_aisle) else {
            self.vehicles[vi].next_turn_try = t + 2.0;
            return;
        };
        let region = self.region_of(v, &pieces, 0.0);
        let boxes: Vec<Obb> = region.iter().map(|r| r.2).collect();
        if !self.region_free(vi, &boxes, false) {
            self.vehicles[vi].next_turn_try = t + 0.5;
            return;
        }
        self.release_claim(vi);
        let v = &mut self.vehicles[vi];
        v.reservation = region;
        v.target = None;
        v.mode = Mode::maneuver(pieces, 0.3, Purpose::Turn(a));
    }

    /// After a turnaround in aisle `a`: cruise back along it towards its open end and search on the way.
    pub(super) fn after_turn(&mut self, vi: usize, a: usize) {
        let v = &self.vehicles[vi];
        let aisle = &self.layout.aisles[a];
        // Back on the aisle's centre line (the turn may end anywhere across it), heading the way out.
        let sign = if aisle.dead_end { -1.0 } else { 1.0 };
        let dir = aisle.dir * sign;
        let (along, _) = aisle.coords(v.kin.rear_axle);
        let center_line = aisle.start + aisle.dir * along;
        let ordered: Vec<usize> = if aisle.dead_end {
            aisle.nodes.iter().rev().copied().collect()
        } else {
            aisle.nodes.clone()
        };
        let open = *ordered.last().unwrap_or(&self.layout.gate_node);
        let mut raw = vec![center_line];
        raw.extend(
            ordered
                .iter()
                .map(|&n| self.node_pos(n))
                .filter(|p| (*p - center_line).dot(dir) > 2.0),
        );
        let radius = v.body.lane_corner_radius_m();
        let lane = LanePath::new(raw, self.cfg.lane_offset_m, radius);
        // No aisle node ahead to drive to: roll on a little and turn round again.
        let retry = lane.is_none();
        let lane = lane.or_else(|| {
            LanePath::new(
                vec![center_line, center_line + dir * 1.5],
                self.cfg.lane_offset_m,
                radius,
            )
        });
        let v = &mut self.vehicles[vi];
        v.mode = Mode::Cruise;
        v.lane_s = lane.as_ref().map_or(0.0, |l| l.path.project(v.kin.rear_axle, 0.0, 5.0));
        v.lane = lane;
        v.lane_last_node = open;
        v.route_dead = retry;
        v.route_aisle = Some(a);
        v.target = None;
    }
}
