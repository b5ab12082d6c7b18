//! Deadlock back-off: who waits for whom (the vehicle in the way, or the one holding up a junction), cycles of
//! waiting vehicles, and the latest arrival among them reversing a few metres and holding.

use glam::DVec2;

use super::{Mode, Purpose, World};
use crate::geom::{Obb, Path};
use crate::maneuver::Piece;

impl<'a> World<'a> {
    /// The vehicle (or the owner of the reservation) first in the way along `vi`'s path within `reach` metres.
    fn blocker(&self, vi: usize, reach: f64) -> Option<usize> {
        let me = &self.vehicles[vi];
        let (path, s, reverse) = me.current_path()?;
        let my_c = me.center();
        let cruise = matches!(me.mode, Mode::Cruise);
        let near: Vec<(usize, Obb)> = self
            .vehicles
            .iter()
            .enumerate()
            .filter(|(j, o)| {
                *j != vi && o.active() && o.center().distance(my_c) < reach + 12.0 && !self.trails(o, me, reverse)
            })
            .flat_map(|(j, o)| {
                let mut boxes = vec![(j, o.obb())];
                if cruise && matches!(o.mode, Mode::Maneuver { .. }) {
                    boxes.extend(o.live_reservation().map(|b| (j, *b)));
                }
                boxes
            })
            .collect();
        let mut d = 0.5;
        while d <= reach {
            let b = self.sample_box(me, path, s + d, reverse).inflated(0.35, 0.05);
            if let Some((j, _)) = near.iter().find(|(_, o)| o.overlaps(&b)) {
                return Some(*j);
            }
            d += 0.5;
        }
        None
    }

    /// The vehicle `vi` waits for at the junction ahead it has not been granted: a holder of an area it needs, or
    /// one standing in an area or on the place just past them.
    fn junction_blocker(&self, vi: usize) -> Option<usize> {
        let v = &self.vehicles[vi];
        let &(j, d) = v
            .junction_ahead
            .iter()
            .find(|(k, _)| !self.junctions[*k].holders.iter().any(|h| h.0 == vi))?;
        if d > 3.0 {
            return None;
        }
        let (chain, _, swept) = self.junction_chain(vi, j);
        for &k in &chain {
            if let Some(h) = self.junctions[k].holders.iter().map(|h| h.0).find(|&h| h != vi) {
                return Some(h);
            }
            if let Some(o) = (0..self.vehicles.len())
                .find(|&o| o != vi && self.vehicles[o].active() && self.junctions[k].touches(&self.vehicles[o].obb()))
            {
                return Some(o);
            }
        }
        let probe = swept.last()?.inflated(1.0, 0.1);
        (0..self.vehicles.len())
            .find(|&o| o != vi && self.vehicles[o].active() && self.vehicles[o].obb().overlaps(&probe))
    }

    /// Finds cycles of vehicles waiting on each other and makes the latest arrival among the cruising members back
    /// off a few metres (and hold), so that no two vehicles wait on each other forever.
    pub(super) fn break_deadlocks(&mut self) {
        let n = self.vehicles.len();
        let mut next = vec![None; n];
        for (vi, slot) in next.iter_mut().enumerate() {
            let v = &self.vehicles[vi];
            if v.active() && v.wait_s > 4.0 {
                *slot = self.blocker(vi, 8.0).or_else(|| self.junction_blocker(vi));
            }
        }
        let mut handled = vec![false; n];
        for start in 0..n {
            if handled[start] || next[start].is_none() {
                continue;
            }
            // Follow the chain; a cycle exists when it returns to a member.
            let mut chain = vec![start];
            let mut cur = start;
            let mut cycle = None;
            while let Some(j) = next[cur] {
                if let Some(pos) = chain.iter().position(|&c| c == j) {
                    cycle = Some(chain[pos..].to_vec());
                    break;
                }
                if chain.len() > 8 || self.vehicles[j].wait_s <= 4.0 {
                    break;
                }
                chain.push(j);
                cur = j;
            }
            for &c in &chain {
                handled[c] = true;
            }
            let cycle = match cycle {
                Some(c) => c,
                // Fallback when the chain is not seen to close: a long wait behind a vehicle that also waits,
                // and the later arrival gives way.
                None => match next[start] {
                    Some(j)
                        if self.vehicles[start].wait_s > 12.0
                            && self.vehicles[j].wait_s > 4.0
                            && self.vehicles[start].id > self.vehicles[j].id =>
                    {
                        vec![start]
                    }
                    _ => continue,
                },
            };
            let mut members: Vec<usize> = cycle
                .into_iter()
                .filter(|&c| matches!(self.vehicles[c].mode, Mode::Cruise) && self.t >= self.vehicles[c].hold_until)
                .collect();
            members.sort_by_key(|&c| std::cmp::Reverse(self.vehicles[c].id));
            for c in members {
                if self.back_off(c) {
                    break;
                }
            }
        }
    }

    /// Reverses `vi` straight back up to 3 m when that is clear; true when it started.
    fn back_off(&mut self, vi: usize) -> bool {
        let v = &self.vehicles[vi];
        let back = -DVec2::from_angle(v.kin.heading);
        let p0 = v.kin.rear_axle;
        let statics = self.statics_for(vi);
        for len in [3.0, 2.0, 1.2] {
            let Some(path) = Path::new([p0, p0 + back * len]) else {
                continue;
            };
            let pieces = vec![Piece { path, reverse: true }];
            let region = self.region_of(v, &pieces, 0.0);
            let boxes: Vec<Obb> = region.iter().map(|r| r.2).collect();
            let on_ground = boxes.iter().all(|b| {
                self.lot.is_drivable(b.center_m)
                    && b.corners().iter().all(|&c| crate::on_pavement(self.lot, c))
                    && !statics.iter().any(|o| o.overlaps(b))
            });
            if !on_ground || !self.region_free(vi, &boxes, false) {
                continue;
            }
            let v = &mut self.vehicles[vi];
            v.reservation = region;
            v.wait_s = 0.0;
            v.mode = Mode::maneuver(pieces, 0.2, Purpose::BackOff);
            return true;
        }
        false
    }
}
