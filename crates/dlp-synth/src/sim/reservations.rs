//! Manoeuvre reservations: the boxes a manoeuvre sweeps along its pieces, the obstacles (static and parked
//! vehicles) its plan must avoid, and whether its region is free of other vehicles, their stopping envelopes and
//! their own reservations.

use glam::DVec2;

use super::{Mode, Vehicle, World, COMFORT_DECEL};
use crate::geom::{Obb, Path};
use crate::maneuver::Piece;

impl<'a> World<'a> {
    pub(super) fn statics_for(&self, exclude: usize) -> Vec<Obb> {
        let mut out: Vec<Obb> = self.statics.iter().map(|s| s.obb).collect();
        out.extend(
            self.vehicles
                .iter()
                .enumerate()
                .filter(|(j, v)| *j != exclude && matches!(v.mode, Mode::Parked { .. }))
                .map(|(_, v)| v.obb()),
        );
        out
    }

    /// True when no other vehicle, its stopping envelope or its reservation touches `region`.
    pub(super) fn region_free(&self, vi: usize, region: &[Obb], followers_yield: bool) -> bool {
        if region.is_empty() {
            return true;
        }
        let c = region.iter().map(|o| o.center_m).sum::<DVec2>() / region.len() as f64;
        let reach = region
            .iter()
            .map(|o| o.center_m.distance(c) + o.radius_m())
            .fold(0.0, f64::max);
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == vi || !o.active() {
                continue;
            }
            let ob = o.obb();
            if ob.center_m.distance(c) > reach + 40.0 {
                continue;
            }
            if region.iter().any(|r| r.overlaps(&ob)) {
                return false;
            }
            // With `followers_yield` (a maneuver that only moves forward of `vi`'s box, like parking), a cruising
            // vehicle following `vi` in its lane stops for `vi` and its reservation (car following): its stopping
            // envelope does not hold the maneuver up.
            let me = &self.vehicles[vi];
            let follower = followers_yield
                && matches!(o.mode, Mode::Cruise)
                && me.active()
                && ob.axis.dot(me.obb().axis) > 0.9
                && (ob.center_m - me.center()).dot(me.obb().axis) < -1.0;
            if follower {
                continue;
            }
            if let Some((path, s, rev)) = o.current_path() {
                let horizon = o.kin.speed * o.kin.speed / (2.0 * COMFORT_DECEL) + 2.0;
                let mut d = 0.5;
                while d <= horizon {
                    let b = self.sample_box(o, path, s + d, rev);
                    if region.iter().any(|r| r.overlaps(&b)) {
                        return false;
                    }
                    d += 0.7;
                }
            }
            for rb in o.live_reservation() {
                if region.iter().any(|r| r.overlaps(rb)) {
                    return false;
                }
            }
        }
        true
    }

    pub(super) fn sample_box(&self, v: &Vehicle, path: &Path, s: f64, reverse: bool) -> Obb {
        let p = path.point(s);
        let mut h = path.tangent(s);
        if reverse {
            h = -h;
        }
        v.body.obb(p, h.y.atan2(h.x))
    }

    pub(super) fn region_of(&self, v: &Vehicle, pieces: &[Piece], skip_first_m: f64) -> Vec<(usize, f64, Obb)> {
        let mut out = Vec::new();
        for (k, p) in pieces.iter().enumerate() {
            let len = p.path.length();
            let mut s = if k == 0 { skip_first_m.min(len) } else { 0.0 };
            loop {
                out.push((k, s, self.sample_box(v, &p.path, s, p.reverse).inflated(0.3, 0.25)));
                if s >= len {
                    break;
                }
                s = (s + 0.5).min(len);
            }
        }
        out
    }
}
