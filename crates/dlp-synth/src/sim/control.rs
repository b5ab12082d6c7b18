//! Speed and steering control: car following (the free distance ahead along the path, ignoring vehicles that
//! trail), the stopping profile, corner speeds, junction and spot-wait stops, pure-pursuit steering and the
//! acceleration budget.

use glam::DVec2;

use super::{Goal, Mode, Vehicle, World, COMFORT_DECEL, DT_S};
use crate::geom::{Obb, Path};
use crate::layout::LANE_CORNER_RADIUS_M;
use crate::vehicle::pursuit_steer;

/// Largest lateral acceleration the speed choice allows, m/s².
const MAX_LATERAL_MPS2: f64 = 2.0;
/// Largest total acceleration (tangential and lateral together) the controller commands, m/s².
const MAX_TOTAL_ACCEL_MPS2: f64 = 2.7;
/// A cruising vehicle is down to a corner's speed this far before the corner (pure pursuit starts turning a
/// look-ahead early and the steering needs a while to wind up), and keeps it this far past it, m.
const CORNER_LEAD_M: f64 = 4.0;

pub(super) enum Control {
    None,
    Drive { accel: f64, steer: f64, reverse: bool },
}

impl<'a> World<'a> {
    /// The distance along the path ahead to the first conflict (other vehicles, their reservations).
    fn free_distance(&self, vi: usize, path: &Path, s: f64, reverse: bool, horizon: f64, cruise: bool) -> f64 {
        let me = &self.vehicles[vi];
        let my_c = me.center();
        let mut motion = DVec2::from_angle(me.kin.heading);
        if reverse {
            motion = -motion;
        }
        let near: Vec<(Obb, bool)> = self
            .vehicles
            .iter()
            .enumerate()
            .filter(|(j, o)| *j != vi && o.active() && !self.trails(o, me, reverse))
            .map(|(_, o)| {
                (
                    o.obb(),
                    !o.reservation.is_empty() && matches!(o.mode, Mode::Maneuver { .. }),
                )
            })
            .filter(|(ob, _)| ob.center_m.distance(my_c) < horizon + 15.0)
            .filter(|(ob, _)| (ob.center_m - my_c).dot(motion) > -1.5)
            .collect();
        let reserved: Vec<Obb> = if cruise {
            self.vehicles
                .iter()
                .enumerate()
                .filter(|(j, o)| *j != vi && matches!(o.mode, Mode::Maneuver { .. }))
                .flat_map(|(_, o)| o.live_reservation().copied().collect::<Vec<_>>())
                .filter(|ob| ob.center_m.distance(my_c) < horizon + 8.0)
                .collect()
        } else {
            Vec::new()
        };
        if near.is_empty() && reserved.is_empty() {
            return horizon;
        }
        let mut d = 0.5;
        while d <= horizon {
            let b = self.sample_box(me, path, s + d, reverse).inflated(0.35, 0.05);
            if near.iter().any(|(o, _)| o.overlaps(&b)) || reserved.iter().any(|o| o.overlaps(&b)) {
                return d - 0.5;
            }
            d += 0.5;
        }
        horizon
    }

    /// True when `o` drives forward behind `me` (driving forward, `reverse` false) in about the same direction:
    /// then `o` is the one to yield, and `me` ignores it (two vehicles side by side in a merge would otherwise
    /// each wait for the other).
    pub(super) fn trails(&self, o: &Vehicle, me: &Vehicle, reverse: bool) -> bool {
        if reverse || o.kin.reverse {
            return false;
        }
        let (ob, mb) = (o.obb(), me.obb());
        ob.axis.dot(mb.axis) > 0.7 && (ob.center_m - mb.center_m).dot(mb.axis) < 0.0
    }

    pub(super) fn control(&self, vi: usize) -> Control {
        let v = &self.vehicles[vi];
        let cfg = self.cfg;
        let (path, s, reverse, cap, pause, cruise) = match &v.mode {
            Mode::Cruise => {
                let Some(l) = &v.lane else { return Control::None };
                let cap = if v.target.is_some() {
                    v.cruise_v.min(2.5)
                } else {
                    v.cruise_v
                };
                (&l.path, v.lane_s, false, cap, 0.0, true)
            }
            Mode::Maneuver {
                pieces, idx, s, pause, ..
            } => {
                let Some(p) = pieces.get(*idx) else {
                    return Control::None;
                };
                let cap = if p.reverse {
                    cfg.reverse_speed_mps
                } else {
                    cfg.maneuver_speed_mps
                };
                (&p.path, *s, p.reverse, cap, *pause, false)
            }
            _ => return Control::None,
        };
        let speed = v.kin.speed;
        let rem = path.length() - s;
        let mut v_des = cap;
        let exiting = cruise && v.goal == Goal::Exit;
        // The deceleration that stops the vehicle at the end of its path (or short of it, see `hold`), m/s².
        let mut stop_decel = 0.0;
        if !exiting {
            // A cruising driver still undecided about the next aisle waits where the arc of the next corner could
            // begin, not at the junction node (from there the turn would run wide).
            let hold = if cruise && !v.route_dead {
                LANE_CORNER_RADIUS_M
            } else {
                0.0
            };
            let rem = rem - hold;
            let stop = (2.0 * 1.2 * (rem - 0.03).max(0.0)).sqrt();
            v_des = v_des.min(if rem > 0.04 { stop.max(0.05) } else { 0.0 });
            if speed > stop && rem > 0.04 {
                stop_decel = speed * speed / (2.0 * (rem - 0.03).max(0.01));
            }
        }
        if cruise {
            for (sc, ang) in path.corners_between(s - CORNER_LEAD_M, s + 25.0) {
                if ang > 0.15 {
                    let vc = (3.2 - 2.0 * ang).clamp(1.0, 5.0);
                    v_des = v_des.min((vc * vc + 2.0 * 1.5 * (sc - s - CORNER_LEAD_M).max(0.0)).sqrt());
                }
            }
        }
        let horizon = speed * speed / (2.0 * COMFORT_DECEL) + 5.0;
        let free = self.free_distance(vi, path, s, reverse, horizon, cruise);
        if free < horizon {
            v_des = v_des.min((2.0 * COMFORT_DECEL * (free - 0.8).max(0.0)).sqrt());
        }
        if cruise {
            let unreserved = v
                .junction_ahead
                .iter()
                .find(|(j, d)| *d > 0.0 && !self.junctions[*j].holders.iter().any(|h| h.0 == vi));
            if let Some((_, d)) = unreserved {
                v_des = v_des.min((2.0 * COMFORT_DECEL * (d - 1.0).max(0.0)).sqrt());
            }
        }
        if cruise && v.spot_wait {
            if let (Some(id), Some((_, sign, along))) = (
                v.target,
                self.layout.aisle_at(v.center(), DVec2::from_angle(v.kin.heading)),
            ) {
                if let Some(info) = self.layout.spot(id) {
                    let rel = (info.along - along) * sign;
                    v_des = v_des.min((2.0 * COMFORT_DECEL * (rel - 9.0).max(0.0)).sqrt());
                }
            }
        }
        if pause > 0.0 || v.kin.reverse != reverse || (cruise && self.t < v.hold_until) {
            v_des = 0.0;
        }
        let steer = pursuit_steer(&v.kin, &v.body, path, s, reverse);
        // Keep the lateral acceleration of the commanded curvature gentle.
        let kappa = steer.abs().max(v.kin.steer.abs()).tan() / v.body.wheelbase;
        if kappa > 1e-6 {
            v_des = v_des.min((MAX_LATERAL_MPS2 / kappa).sqrt());
        }
        // The total (tangential and lateral) acceleration stays within MAX_TOTAL_ACCEL_MPS2.
        let lat = speed * speed * v.kin.steer.tan().abs() / v.body.wheelbase;
        let budget = (MAX_TOTAL_ACCEL_MPS2 * MAX_TOTAL_ACCEL_MPS2 - lat * lat)
            .max(0.5)
            .sqrt();
        // The speed loop lags its target by about 0.4 s; where the stopping profile binds, brake as hard as the
        // remaining distance needs, so manoeuvres end on their final pose instead of ~0.2 m past it.
        let mut p_term = 2.5 * (v_des - speed);
        if stop_decel > 0.0 {
            p_term = p_term.min(-stop_decel);
        }
        let mut accel = p_term
            .clamp(-cfg.max_decel_mps2, cfg.max_accel_mps2)
            .clamp(-budget, budget);
        if v_des < 0.05 && speed < 0.06 {
            accel = -speed / DT_S;
        }
        Control::Drive { accel, steer, reverse }
    }
}
