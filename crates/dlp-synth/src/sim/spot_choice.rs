//! Progressive stochastic spot choice: the utility of a spot for a driver, the search for a free spot within
//! sensing range while cruising, committing to a parking manoeuvre when its region is free, and giving a spot up.

use glam::DVec2;

use super::{Goal, Mode, Purpose, SpotState, Vehicle, World};
use crate::geom::Obb;
use crate::layout::SpotInfo;
use crate::maneuver::{plan_park, Checker};
use crate::rng::hash_normal;

/// How long a driver waits short of its claimed spot for the maneuver region to clear before giving it up, s.
const SPOT_WAIT_MAX_S: f64 = 10.0;

impl<'a> World<'a> {
    pub(super) fn utility(&self, v: &Vehicle, info: &SpotInfo) -> f64 {
        1.5 - info.center.distance(v.dest) / 30.0
            + v.aisle_pref[info.aisle]
            + self.cfg.utility_noise * hash_normal(self.scene_seed, v.id, u64::from(info.id))
    }

    pub(super) fn search(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        let dir = DVec2::from_angle(v.kin.heading);
        let Some((a, sign, along)) = self.layout.aisle_at(v.center(), dir) else {
            return;
        };
        let remaining = v.lane.as_ref().map_or(0.0, |l| l.path.length() - v.lane_s);
        let forced = v.route_dead && v.goal == Goal::Park;
        let _ = remaining;
        let tau = v.pickiness - self.cfg.impatience_per_min * (self.t - v.search_t0) / 60.0;
        let mut target = v.target;
        let mut mind_change = false;
        if let Some(tg) = target {
            if !self.free_for(tg, v.id) {
                target = None;
                mind_change = true;
            }
        }
        let mut passed = false;
        let mut best: Option<(f64, u32)> = None;
        for &id in &self.layout.aisles[a].spots {
            let Some(info) = self.layout.spot(id) else { continue };
            let rel = (info.along - along) * sign;
            if !(-3.0..=self.cfg.sensing_range_m).contains(&rel) {
                continue;
            }
            let free = self.free_for(id, v.id);
            if !free {
                continue;
            }
            if rel.abs() < 1.3 && Some(id) != target {
                passed = true;
            }
            if target.is_none() && rel >= 9.0 && !v.rejected.contains(&id) {
                let u = self.utility(v, info);
                if (u >= tau || forced) && best.is_none_or(|(bu, _)| u > bu) {
                    best = Some((u, id));
                }
            }
        }
        if target.is_none() {
            target = best.map(|(_, id)| id);
        }
        {
            let v = &mut self.vehicles[vi];
            v.outcome.passed_free |= passed;
            if mind_change {
                v.outcome.mind_changes += 1;
            }
            if target.is_some() && target != v.target {
                v.target_since_s = self.t;
            }
            v.target = target;
        }
        let Some(tg) = target else { return };
        let Some(info) = self.layout.spot(tg).cloned() else {
            return;
        };
        let rel = (info.along - along) * sign;
        if rel > 17.0 {
            return;
        }
        self.try_commit(vi, &info, dir, rel);
    }

    fn try_commit(&mut self, vi: usize, info: &SpotInfo, dir: DVec2, rel: f64) {
        let statics = self.statics_for(vi);
        let Some(spot) = self.lot.spot(info.id) else { return };
        let checker = Checker {
            lot: self.lot,
            statics: &statics,
        };
        let v = &self.vehicles[vi];
        let plan = plan_park(
            &checker,
            &v.body,
            info,
            spot,
            v.kin.rear_axle,
            dir,
            self.cfg.lane_offset_m,
            v.prefer,
        );
        let Some((pieces, style)) = plan else {
            self.reject(vi, info.id);
            return;
        };
        let lead = (rel - 12.0).max(0.0);
        let region = self.region_of(v, &pieces, lead);
        let boxes: Vec<Obb> = region.iter().map(|r| r.2).collect();
        if !self.region_free(vi, &boxes, true) {
            // A claimed spot is worth waiting for (short of it, see `control`), for a while.
            let v = &mut self.vehicles[vi];
            if v.claim == Some(info.id) && rel >= 8.5 && v.spot_wait_s < SPOT_WAIT_MAX_S {
                v.spot_wait = true;
                return;
            }
            if rel < 9.0 {
                self.reject(vi, info.id);
            }
            return;
        }
        self.vehicles[vi].spot_wait = false;
        if self.vehicles[vi].claim == Some(info.id) {
            self.vehicles[vi].claim = None;
        } else {
            self.release_claim(vi);
        }
        self.spots[info.id as usize - 1] = SpotState::Reserved;
        let v = &mut self.vehicles[vi];
        v.reservation = region;
        v.park_timing = Some(super::ParkTiming {
            committed_s: v.target_since_s,
            maneuver_s: self.t,
        });
        v.mode = Mode::maneuver(pieces, 0.0, Purpose::Park(info.id, style));
    }

    /// `vi` gives up on spot `id` (it cannot plan or clear the maneuver in time).
    fn reject(&mut self, vi: usize, id: u32) {
        let lost_claim = self.vehicles[vi].claim == Some(id);
        let v = &mut self.vehicles[vi];
        v.spot_wait = false;
        v.spot_wait_s = 0.0;
        v.rejected.push(id);
        v.target = None;
        if lost_claim {
            // Claim another spot further along the dead-end aisle, so that it still need not turn round.
            if let Some(a) = self.vehicles[vi].route_aisle {
                self.claim_spur_spot(vi, a);
            } else {
                self.release_claim(vi);
            }
        }
    }
}
