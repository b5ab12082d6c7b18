//! Progress after each kinematic step: arc length along the lane or manoeuvre piece, standstill times, leaving
//! through the gate, and what follows when the last piece of a manoeuvre ends.

use glam::DVec2;

use super::{Goal, Mode, Purpose, SpotState, World, DT_S};

/// A leaving vehicle is gone when its centre comes this close to the end of the paved gate road, m.
const GATE_LEAVE_MARGIN_M: f64 = 0.3;

impl<'a> World<'a> {
    pub(super) fn after_step(&mut self, vi: usize) {
        let t = self.t;
        let v = &mut self.vehicles[vi];
        let ra = v.kin.rear_axle;
        let speed = v.kin.speed;
        let paused = matches!(v.mode, Mode::Maneuver { pause, .. } if pause > 0.0);
        if v.spot_wait {
            v.spot_wait_s += DT_S;
        }
        if speed < 0.05 && !paused {
            v.wait_s += DT_S;
            if v.wait_s > v.outcome.longest_wait_s {
                v.outcome.longest_wait_s = v.wait_s;
                v.outcome.longest_wait_at = v.body.obb(ra, v.kin.heading).center_m;
            }
        } else {
            v.wait_s = 0.0;
        }
        let mut finished = false;
        match &mut v.mode {
            Mode::Cruise => {
                let Some(l) = &v.lane else { return };
                v.lane_s = l.path.project(ra, v.lane_s, 3.0 + speed * DT_S);
                // Out at the end of the way out, or where the centre is about to leave the paved gate road (a
                // margin ahead, so that the recorded centre, annotation noise included, stays on the pavement).
                let c = v.body.obb(ra, v.kin.heading).center_m;
                let next = c + DVec2::from_angle(v.kin.heading) * GATE_LEAVE_MARGIN_M;
                let out_of_gate = self.lot.inside_entrance(c) && !self.lot.is_drivable(next);
                if v.goal == Goal::Exit && (l.path.length() - v.lane_s < 0.8 || out_of_gate) {
                    v.mode = Mode::Gone;
                    v.outcome.left = true;
                }
            }
            Mode::Maneuver {
                pieces, idx, s, pause, ..
            } => {
                if *pause > 0.0 {
                    *pause -= DT_S;
                    return;
                }
                let Some(p) = pieces.get(*idx) else { return };
                *s = p.path.project(ra, *s, 2.0 + speed * DT_S);
                if p.path.length() - *s < 0.06 && speed < 0.06 {
                    v.kin.speed = 0.0;
                    *idx += 1;
                    *s = 0.0;
                    *pause = 0.5;
                    if *idx >= pieces.len() {
                        finished = true;
                    }
                }
            }
            _ => {}
        }
        if finished {
            self.finish_maneuver(vi, t);
        }
    }

    fn finish_maneuver(&mut self, vi: usize, t: f64) {
        let v = &mut self.vehicles[vi];
        let Mode::Maneuver { purpose, .. } = &v.mode else {
            return;
        };
        let purpose = *purpose;
        v.reservation.clear();
        match purpose {
            Purpose::Turn(_) if v.goal == Goal::Exit => self.start_exit(vi),
            Purpose::Turn(a) => self.after_turn(vi, a),
            Purpose::BackOff => {
                v.mode = Mode::Cruise;
                v.hold_until = t + 3.0;
                if let Some(l) = &v.lane {
                    v.lane_s = l.path.project(v.kin.rear_axle, (v.lane_s - 6.0).max(0.0), 10.0);
                }
            }
            Purpose::Park(id, style) => {
                v.outcome.spot = Some(id);
                v.outcome.style = Some(style);
                v.outcome.parked = true;
                v.outcome.in_spot = true;
                v.outcome.park_timing = v.park_timing.take();
                v.target = None;
                v.mode = Mode::Parked {
                    leave_at: v.will_leave.then_some(t + v.dwell_s),
                    next_try: t + v.dwell_s,
                };
                self.spots[id as usize - 1] = SpotState::Occupied;
            }
            Purpose::Unpark => {
                if let Some(id) = v.outcome.spot {
                    self.spots[id as usize - 1] = SpotState::Free;
                }
                self.start_exit(vi);
            }
        }
    }
}
