//! Routes through the lot: choosing the next aisle to search (driver preference, destination, visits), the
//! lane route into and through it along the one-way circulation, string pulling of the centre-line route, and
//! extending a cruising vehicle's lane before it runs out.

use glam::DVec2;

use super::{Mode, SpotState, World};
use crate::geom::turn_angle;
use crate::layout::LanePath;

/// How far before a dead end's last node the lane stops, m.
const DEAD_END_PULLBACK_M: f64 = 3.5;
/// A cruising vehicle chooses its next aisle when its lane has this much left, m (enough to see the junctions
/// it will cross next).
const ROUTE_EXTEND_M: f64 = 30.0;
/// Longest chord string pulling may lay across removed route points, m (corner connectors span less).
const PULL_CHORD_MAX_M: f64 = 9.0;
/// Route points this close to the entrance area are kept when a route is string-pulled, m.
const GATE_KEEP_M: f64 = 4.0;

impl<'a> World<'a> {
    fn free_in_aisle(&self, a: usize) -> usize {
        self.layout.aisles[a]
            .spots
            .iter()
            .filter(|&&id| self.spots[id as usize - 1] == SpotState::Free)
            .count()
    }

    /// A route from `from_node` through aisle `a`, as centre-line points after `prefix`, driving the circulation's
    /// directions (no U-turn where the route meets the aisle).
    pub(super) fn route_through_aisle(
        &self,
        vi: usize,
        prefix: Vec<DVec2>,
        from_node: usize,
        a: usize,
    ) -> Option<(LanePath, usize, bool)> {
        let aisle = &self.layout.aisles[a];
        let circ = &self.layout.circ;
        let first = aisle.nodes[0];
        let last = *aisle.nodes.last()?;
        let arrive = match prefix.as_slice() {
            [.., p, q] => Some((*q - *p).normalize_or_zero()),
            _ => None,
        };
        let arrive = arrive.or_else(|| (from_node == self.layout.gate_node).then_some(-self.layout.gate_out));
        let mut options = Vec::new();
        for (entry, from_end, dead_entry) in [(first, false, aisle.dead_start), (last, true, aisle.dead_end)] {
            if dead_entry || !self.layout.aisle_drivable(a, !from_end) {
                continue;
            }
            let second = if from_end {
                aisle.nodes[aisle.nodes.len() - 2]
            } else {
                aisle.nodes[1]
            };
            let into = (self.node_pos(second) - self.node_pos(entry)).normalize_or_zero();
            let Some((nodes, len)) = circ.route_into(from_node, entry, arrive, Some(into)) else {
                continue;
            };
            options.push((nodes, len, from_end));
        }
        let (route_nodes, _, from_end) = options.into_iter().min_by(|a, b| a.1.total_cmp(&b.1))?;
        let mut nodes = route_nodes;
        let through: Vec<usize> = if from_end {
            aisle.nodes.iter().rev().copied().collect()
        } else {
            aisle.nodes.clone()
        };
        nodes.extend(through.iter().skip(1));
        let dead = if from_end { aisle.dead_start } else { aisle.dead_end };
        let end_node = *nodes.last()?;
        let mut raw = prefix;
        let skip = usize::from(raw.last().is_some_and(|p| p.distance(self.node_pos(nodes[0])) < 1e-6));
        raw.extend(nodes.iter().skip(skip).map(|&n| self.node_pos(n)));
        if dead {
            // Stop short of the dead end so that the body stays on the drivable area and has room to turn round.
            let n = raw.len();
            if n >= 2 {
                let back = (raw[n - 2] - raw[n - 1]).normalize_or_zero();
                raw[n - 1] += back * DEAD_END_PULLBACK_M;
            }
        }
        self.pull_string(&mut raw);
        let radius = self.vehicles[vi].body.lane_corner_radius_m();
        let lane = LanePath::new(raw, self.cfg.lane_offset_m, radius)?;
        Some((lane, end_node, dead))
    }

    /// Drops the bends of a centre-line route that the lane can cut straight: an interior point goes when the chord
    /// between its neighbours keeps the whole lane (its offset, with a vehicle's half width and a margin on each
    /// side) on the drivable area. This irons out the zig-zags of corner connectors whose waypoints sit on the far
    /// side of a junction, which would otherwise swing the offset lane off the pavement.
    fn pull_string(&self, raw: &mut Vec<DVec2>) {
        self.pull_string_from(raw, 1);
    }

    /// [`Self::pull_string`] keeping the points before index `first` as they are.
    pub(super) fn pull_string_from(&self, raw: &mut Vec<DVec2>, first: usize) {
        let off = self.cfg.lane_offset_m;
        let clear = |a: DVec2, b: DVec2| {
            let d = b - a;
            let len = d.length();
            if len < 1e-6 {
                return true;
            }
            let right = DVec2::new(d.y, -d.x) / len;
            let n = (len / 0.5).ceil() as usize;
            (0..=n).all(|k| {
                let p = a + d * (k as f64 / n as f64);
                [off - 1.4, off, off + 1.4]
                    .iter()
                    .all(|&w| self.lot.is_drivable(p + right * w))
            })
        };
        let first = first.max(1);
        let mut k = first;
        while k + 1 < raw.len() {
            let a = (raw[k] - raw[k - 1]).normalize_or_zero();
            let b = (raw[k + 1] - raw[k]).normalize_or_zero();
            let bend = turn_angle(a, b);
            // The gate road and the bends into it stay as they are: arrivals and leavers pass there side by side.
            let ent = self.lot.entrance_area();
            let near_gate = raw[k].x > ent.min_m.x - GATE_KEEP_M
                && raw[k].x < ent.max_m.x + GATE_KEEP_M
                && raw[k].y > ent.min_m.y - GATE_KEEP_M
                && raw[k].y < ent.max_m.y + GATE_KEEP_M;
            // Short chords only: a corner keeps its place (and the room outside it that a turn needs).
            let short = raw[k - 1].distance(raw[k + 1]) <= PULL_CHORD_MAX_M;
            if bend > 0.05 && !near_gate && short && clear(raw[k - 1], raw[k + 1]) {
                raw.remove(k);
                k = k.saturating_sub(1).max(first);
            } else {
                k += 1;
            }
        }
    }

    pub(super) fn choose_aisle(&mut self, vi: usize) -> Option<usize> {
        let v = &self.vehicles[vi];
        let mut weights = Vec::with_capacity(self.layout.aisles.len());
        for (k, a) in self.layout.aisles.iter().enumerate() {
            let mut w = (v.aisle_pref[k] - a.mid().distance(v.dest) / 30.0 - 0.8 * f64::from(v.visits[k])).exp();
            if Some(k) == v.route_aisle {
                w = 0.0;
            }
            if (a.dead_start || a.dead_end) && self.free_in_aisle(k) < 2 {
                w = 0.0;
            }
            weights.push(w);
        }
        let total: f64 = weights.iter().sum();
        if total <= 0.0 {
            return None;
        }
        let mut x = self.rng.unit() * total;
        for (k, w) in weights.iter().enumerate() {
            if x < *w {
                return Some(k);
            }
            x -= w;
        }
        weights.iter().rposition(|w| *w > 0.0)
    }

    pub(super) fn extend_route(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        if !matches!(v.mode, Mode::Cruise) || v.route_dead {
            return;
        }
        let Some(lane) = &v.lane else { return };
        if lane.path.length() - v.lane_s > ROUTE_EXTEND_M {
            return;
        }
        let prefix = lane.raw_from(v.lane_s);
        let from = v.lane_last_node;
        let Some(a) = self.choose_aisle(vi) else { return };
        let Some((new_lane, end_node, dead)) = self.route_through_aisle(vi, prefix, from, a) else {
            return;
        };
        // Into a dead-end aisle only with a spot claimed there.
        if dead && self.spur_claim_candidate(vi, a).is_none() {
            return;
        }
        let v = &mut self.vehicles[vi];
        v.lane_s = new_lane.path.project(v.kin.rear_axle, 0.0, 15.0);
        v.lane = Some(new_lane);
        v.lane_last_node = end_node;
        v.route_aisle = Some(a);
        v.route_dead = dead;
        v.visits[a] += 1;
        if dead {
            self.claim_spur_spot(vi, a);
        }
    }
}
