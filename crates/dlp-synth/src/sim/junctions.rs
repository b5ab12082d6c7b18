//! Junction reservations: the junction areas of the lane graph (nodes of degree three or more and sharp bends,
//! merged when close), the areas along a cruising lane, and the first-come-first-served grants of an area together
//! with the areas that follow too closely to stop between, all or none.

use dlp_data::Lot;
use glam::DVec2;

use super::{Goal, Mode, Vehicle, World};
use crate::geom::Obb;

/// Radius of a junction area around each lane-graph node of degree three or more (or sharp bend), m.
const JUNCTION_RADIUS_M: f64 = 4.0;
/// A queued vehicle that has stood this long at a junction is overtaken by no later arrival, s.
const JUNCTION_STARVE_S: f64 = 15.0;
/// How far ahead along its lane a cruising vehicle looks for the next junction, m.
const JUNCTION_LOOKAHEAD_M: f64 = 16.0;
/// A cruising vehicle joins a junction's queue when its box is this close (along its lane) to the area, m.
const JUNCTION_APPROACH_M: f64 = 10.0;
/// A holder that has not entered its junction after this long, standing still, gives the grant up, s.
const JUNCTION_GRANT_TIMEOUT_S: f64 = 8.0;

/// A junction area (lane-graph nodes of degree three or more, merged when their discs nearly touch): a mutex that
/// cruising vehicles reserve before entering, granted in arrival order.
#[derive(Debug, Clone)]
pub(super) struct Junction {
    nodes: Vec<DVec2>,
    /// The vehicle (index) holding the area, and when it was granted.
    pub(super) holders: Vec<(usize, f64)>,
    /// Vehicles (indices) waiting, in arrival order.
    pub(super) queue: Vec<usize>,
}

impl Junction {
    pub(super) fn touches(&self, b: &Obb) -> bool {
        self.nodes
            .iter()
            .any(|&c| obb_distance(b, c) <= JUNCTION_RADIUS_M + 1.0)
    }

    /// Distance from the box to the nearest node of the area, m.
    fn distance(&self, b: &Obb) -> f64 {
        self.nodes
            .iter()
            .map(|&c| obb_distance(b, c))
            .fold(f64::INFINITY, f64::min)
    }

    /// True when `b` reaches well into the area (more than a creep past its edge).
    pub(super) fn holds(&self, b: &Obb) -> bool {
        self.nodes
            .iter()
            .any(|&c| obb_distance(b, c) <= JUNCTION_RADIUS_M - 0.5)
    }
}

/// Distance from `p` to the box `b` (zero inside), m.
fn obb_distance(b: &Obb, p: DVec2) -> f64 {
    let d = p - b.center_m;
    let x = (d.dot(b.axis).abs() - b.half_length_m).max(0.0);
    let y = (d.dot(b.axis.perp()).abs() - b.half_width_m).max(0.0);
    x.hypot(y)
}

/// The junction areas of the lane graph.
pub(super) fn junction_areas(lot: &Lot) -> Vec<Junction> {
    let g = lot.lane_graph();
    // Nodes of degree three or more, and sharp bends (where the two lanes of a bend cut into each other).
    let sharp = |n: usize| {
        let nb = g.neighbors(n);
        let (Some(p), [a, b]) = (g.position_m(n), nb) else {
            return false;
        };
        let (Some(pa), Some(pb)) = (g.position_m(a.to), g.position_m(b.to)) else {
            return false;
        };
        (pa - p).normalize_or_zero().dot((pb - p).normalize_or_zero()) > -0.5
    };
    let centers: Vec<DVec2> = (0..g.node_count())
        .filter(|&n| g.neighbors(n).len() >= 3 || sharp(n))
        .filter_map(|n| g.position_m(n))
        .collect();
    let mut group: Vec<usize> = (0..centers.len()).collect();
    fn root(group: &mut [usize], mut k: usize) -> usize {
        while group[k] != k {
            group[k] = group[group[k]];
            k = group[k];
        }
        k
    }
    for a in 0..centers.len() {
        for b in a + 1..centers.len() {
            if centers[a].distance(centers[b]) < 2.0 * JUNCTION_RADIUS_M + 1.0 {
                let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                group[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut out: Vec<(usize, Junction)> = Vec::new();
    for (k, &c) in centers.iter().enumerate() {
        let r = root(&mut group, k);
        match out.iter_mut().find(|(g, _)| *g == r) {
            Some((_, j)) => j.nodes.push(c),
            None => out.push((
                r,
                Junction {
                    nodes: vec![c],
                    holders: Vec::new(),
                    queue: Vec::new(),
                },
            )),
        }
    }
    out.into_iter().map(|(_, j)| j).collect()
}

impl<'a> World<'a> {
    /// The junctions along `vi`'s cruising lane within the look-ahead, in order, each with the distance (rear axle,
    /// along the lane) at which the box first touches it; zero for one the vehicle is already well inside. An area
    /// the box touches while driving away from it is being left and is not listed.
    fn junctions_ahead(&self, vi: usize) -> Vec<(usize, f64)> {
        let v = &self.vehicles[vi];
        let mut out = Vec::new();
        let (Mode::Cruise, Some(l)) = (&v.mode, v.lane.as_ref()) else {
            return out;
        };
        let len = l.path.length();
        let near: Vec<usize> = (0..self.junctions.len())
            .filter(|&j| {
                self.junctions[j]
                    .nodes
                    .iter()
                    .any(|c| c.distance(v.kin.rear_axle) < JUNCTION_LOOKAHEAD_M + JUNCTION_RADIUS_M + 8.0)
            })
            .collect();
        if near.is_empty() {
            return out;
        }
        let now = v.obb();
        let later = self.sample_box(v, &l.path, v.lane_s + 1.5, false);
        let leaving: Vec<usize> = near
            .iter()
            .copied()
            .filter(|&j| {
                let jn = &self.junctions[j];
                jn.touches(&now) && !jn.holds(&now) && jn.distance(&later) > jn.distance(&now)
            })
            .collect();
        let mut d = 0.0;
        while d <= JUNCTION_LOOKAHEAD_M && v.lane_s + d <= len + 0.5 {
            let b = self.sample_box(v, &l.path, v.lane_s + d, false);
            for &j in &near {
                if !leaving.contains(&j) && !out.iter().any(|(k, _)| *k == j) && self.junctions[j].touches(&b) {
                    let inside = self.junctions[j].holds(&now);
                    out.push((j, if inside { 0.0 } else { d.max(0.25) }));
                }
            }
            d += 0.5;
        }
        out
    }

    /// The junctions `vi` must hold together to pass junction `j` without stopping in between (the next area
    /// starts before there is room to stand between them), and whether the place just past them is free.
    pub(super) fn junction_chain(&self, vi: usize, j: usize) -> (Vec<usize>, bool, Vec<Obb>) {
        let v = &self.vehicles[vi];
        let mut chain = vec![j];
        let mut swept = vec![v.obb()];
        let Some(l) = &v.lane else { return (chain, true, swept) };
        let len = l.path.length();
        let mut seen = false;
        let mut gap = 0.0;
        let mut d = 0.0;
        while d <= 3.0 * JUNCTION_LOOKAHEAD_M {
            if v.lane_s + d > len {
                // The lane ends inside the chain: clear only when it ends there for good.
                return (chain, v.route_dead || !seen || gap > 0.0 || v.goal == Goal::Exit, swept);
            }
            let b = self.sample_box(v, &l.path, v.lane_s + d, false);
            swept.push(b);
            let hit = (0..self.junctions.len()).find(|&k| self.junctions[k].touches(&b) && (seen || k == j));
            match hit {
                Some(k) => {
                    seen = true;
                    gap = 0.0;
                    // (Areas it already holds are its own.)
                    if !chain.contains(&k) && !self.junctions[k].holders.iter().any(|h| h.0 == vi) {
                        chain.push(k);
                    }
                }
                None if seen => {
                    gap += 0.5;
                    if gap >= 1.5 {
                        let probe = b.inflated(1.0, 0.1);
                        let clear = !self
                            .vehicles
                            .iter()
                            .enumerate()
                            .any(|(k, o)| k != vi && o.active() && o.obb().overlaps(&probe));
                        return (chain, clear, swept);
                    }
                }
                None => {}
            }
            d += 0.5;
        }
        (chain, true, swept)
    }

    /// True when a vehicle whose way through is `q_swept` may cross junction areas together with their holder `h`:
    /// the ways do not touch, or it follows `h` (`h` stands on its way, heading the same way, and both leave at the
    /// same place).
    fn junction_compatible(&self, h: usize, q_swept: &[Obb]) -> bool {
        let hv = &self.vehicles[h];
        if !hv.active() {
            return true;
        }
        let Some(&hj) = hv.junction_ahead.first().map(|(k, _)| k) else {
            // Leaving: only its own box matters.
            let hb = hv.obb().inflated(0.3, 0.2);
            return !q_swept.iter().any(|b| b.overlaps(&hb));
        };
        let (_, _, h_swept) = self.junction_chain(h, hj);
        let touch = q_swept
            .iter()
            .any(|b| h_swept.iter().any(|o| o.inflated(0.3, 0.2).overlaps(b)));
        if !touch {
            return true;
        }
        let hb = hv.obb();
        let on_way = q_swept.iter().any(|b| b.overlaps(&hb) && b.axis.dot(hb.axis) > 0.95);
        let same_exit = match (q_swept.last(), h_swept.last()) {
            (Some(a), Some(b)) => a.center_m.distance(b.center_m) < 2.0 && a.axis.dot(b.axis) > 0.95,
            _ => false,
        };
        on_way && same_exit
    }

    /// True when an active vehicle other than `except` touches junction `j`.
    fn junction_occupied(&self, j: usize, except: &[usize]) -> bool {
        self.vehicles
            .iter()
            .enumerate()
            .any(|(k, o)| !except.contains(&k) && o.active() && self.junctions[j].touches(&o.obb()))
    }

    /// Junction right of way: releases areas their holders have left, queues approaching vehicles in arrival order
    /// and grants each free area to the first queued vehicle whose way out is clear (together with the areas it
    /// must cross right after, all or none, so that nobody waits holding one area for another).
    pub(super) fn update_junctions(&mut self) {
        let t = self.t;
        for vi in 0..self.vehicles.len() {
            let ahead = self.junctions_ahead(vi);
            self.vehicles[vi].junction_ahead = ahead;
        }
        let wants = |v: &Vehicle, j: usize| v.junction_ahead.iter().any(|(k, _)| *k == j);
        let holds: Vec<Vec<usize>> = self
            .junctions
            .iter()
            .map(|jn| jn.holders.iter().map(|h| h.0).collect())
            .collect();
        // The first junction ahead a vehicle does not hold, with its distance.
        let next_unheld =
            |vi: usize, v: &Vehicle| v.junction_ahead.iter().copied().find(|(k, _)| !holds[*k].contains(&vi));
        let first_is = |vi: usize, v: &Vehicle, j: usize| next_unheld(vi, v).is_some_and(|(k, _)| k == j);
        for j in 0..self.junctions.len() {
            let mut kept = Vec::new();
            for &(h, since) in &self.junctions[j].holders {
                let v = &self.vehicles[h];
                let touching = v.active() && self.junctions[j].touches(&v.obb());
                let still_wanted = wants(v, j);
                // A holder standing outside all the areas it holds, long after the grant, gives them up.
                let inside_held = v.active()
                    && (0..self.junctions.len()).any(|k| holds[k].contains(&h) && self.junctions[k].touches(&v.obb()));
                let stale = !inside_held && t - since > JUNCTION_GRANT_TIMEOUT_S && v.wait_s > 3.0;
                if touching || (still_wanted && !stale) {
                    kept.push((h, since));
                }
            }
            self.junctions[j].holders = kept;
            let holding: Vec<usize> = self.junctions[j].holders.iter().map(|h| h.0).collect();
            let vehicles = &self.vehicles;
            self.junctions[j]
                .queue
                .retain(|&q| !holding.contains(&q) && first_is(q, &vehicles[q], j));
            for vi in 0..self.vehicles.len() {
                let v = &self.vehicles[vi];
                if first_is(vi, v, j)
                    && next_unheld(vi, v).is_some_and(|(_, d)| d < JUNCTION_APPROACH_M)
                    && !holding.contains(&vi)
                    && !self.junctions[j].queue.contains(&vi)
                {
                    self.junctions[j].queue.push(vi);
                }
            }
        }
        for j in 0..self.junctions.len() {
            if self.junctions[j].queue.is_empty() {
                continue;
            }
            let queue = self.junctions[j].queue.clone();
            let insiders: Vec<usize> = queue
                .iter()
                .copied()
                .filter(|&q| self.vehicles[q].junction_ahead.iter().any(|&(k, d)| k == j && d == 0.0))
                .collect();
            // An area is free for `q` when nobody else is in it but its holders, all of whom `q` may cross with.
            let free = |w: &World<'_>, k: usize, q: usize, swept: &[Obb]| {
                let hs: Vec<usize> = w.junctions[k].holders.iter().map(|h| h.0).collect();
                let mut except = hs.clone();
                except.push(q);
                // Vehicles queued at the edge of the area, not yet in it, do not hold it up unless they stand on
                // the way through.
                except.extend(w.junctions[k].queue.iter().copied().filter(|&x| {
                    let xb = w.vehicles[x].obb().inflated(1.0, 0.8);
                    w.vehicles[x].junction_ahead.iter().any(|&(kk, d)| kk == k && d > 0.0)
                        && !swept.iter().any(|b| b.overlaps(&xb))
                }));
                if k == j {
                    except.extend(insiders.iter().copied());
                }
                !w.junction_occupied(k, &except) && hs.iter().all(|&h| h == q || w.junction_compatible(h, swept))
            };
            let mut grant = None;
            if let Some(&q) = insiders.first() {
                let (chain, _, swept) = self.junction_chain(q, j);
                grant = Some((
                    q,
                    chain
                        .into_iter()
                        .filter(|&k| k == j || free(self, k, q, &swept))
                        .collect(),
                ));
            } else {
                // In arrival order, those already holding an area first (they must get out): the first whose way
                // out is clear.
                let holding_any = |q: usize| self.junctions.iter().any(|jn| jn.holders.iter().any(|h| h.0 == q));
                let order: Vec<usize> = queue
                    .iter()
                    .copied()
                    .filter(|&q| holding_any(q))
                    .chain(queue.iter().copied().filter(|&q| !holding_any(q)))
                    .collect();
                for q in order {
                    let (chain, clear, swept) = self.junction_chain(q, j);
                    if clear && chain.iter().all(|&k| free(self, k, q, &swept)) {
                        grant = Some((q, chain));
                        break;
                    }
                    // Nobody overtakes a vehicle that has waited long at the area: it drains for it.
                    if self.vehicles[q].wait_s > JUNCTION_STARVE_S {
                        break;
                    }
                }
            }
            if let Some((q, chain)) = grant {
                let chain: Vec<usize> = chain;
                for k in chain {
                    if !self.junctions[k].holders.iter().any(|h| h.0 == q) {
                        self.junctions[k].holders.push((q, t));
                    }
                    self.junctions[k].queue.retain(|&x| x != q);
                }
            }
        }
    }
}
