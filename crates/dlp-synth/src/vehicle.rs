//! Vehicle bodies, the kinematic bicycle model and the pure-pursuit path tracker.

use dlp_data::types::AgentType;
use glam::DVec2;

use crate::geom::{Obb, Path};
use crate::rng::SimRng;

/// Largest road-wheel angle, rad.
pub(crate) const MAX_STEER_RAD: f64 = 0.68;
/// Largest steering rate, rad/s.
pub(crate) const MAX_STEER_RATE_RPS: f64 = 1.2;

/// Largest outward swing of a vehicle's front corner beyond its side in a lane corner, m.
pub(crate) const FRONT_SWING_MAX_M: f64 = 1.2;

/// A vehicle's footprint and axle geometry.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Body {
    pub(crate) kind: AgentType,
    pub(crate) length: f64,
    pub(crate) width: f64,
    pub(crate) wheelbase: f64,
    /// Distance from the rear axle forward to the box centre, m.
    pub(crate) rear_to_center: f64,
}

impl Body {
    pub(crate) fn sample(kind: AgentType, rng: &mut SimRng) -> Body {
        let (length, width) = match kind {
            AgentType::Bus => (rng.range(10.2, 10.8), rng.range(2.9, 3.1)),
            AgentType::MediumVehicle => (rng.range(4.9, 5.3), rng.range(1.9, 2.05)),
            _ => (rng.range(4.2, 4.95), rng.range(1.72, 1.92)),
        };
        let round4 = |v: f64| (v * 1e4).round() / 1e4;
        let (length, width) = (round4(length), round4(width));
        let wheelbase = 0.6 * length;
        let rear_overhang = 0.45 * (length - wheelbase);
        Body {
            kind,
            length,
            width,
            wheelbase,
            rear_to_center: length / 2.0 - rear_overhang,
        }
    }

    /// The radius of the arcs that round this vehicle's lane corners, m: at least
    /// [`crate::layout::LANE_CORNER_RADIUS_M`], and wide enough that the outer front corner swings out at most
    /// [`FRONT_SWING_MAX_M`] beyond the body's side while the rear axle follows the arc (for a front overhang `f`
    /// from the rear axle and half width `w`, the swing is `sqrt((R + w)^2 + f^2) - (R + w)`): long vehicles take
    /// corners wider, as their drivers do.
    pub(crate) fn lane_corner_radius_m(&self) -> f64 {
        let f = self.rear_to_center + self.length / 2.0;
        let w = self.width / 2.0;
        let s = FRONT_SWING_MAX_M;
        let needed = (f * f - s * s) / (2.0 * s) - w;
        needed.max(crate::layout::LANE_CORNER_RADIUS_M)
    }

    /// The box of this body with its rear axle at `rear_axle` and heading `heading`.
    pub(crate) fn obb(&self, rear_axle: DVec2, heading: f64) -> Obb {
        Obb::new(
            rear_axle + DVec2::from_angle(heading) * self.rear_to_center,
            heading,
            self.length,
            self.width,
        )
    }
}

/// The bicycle state: rear-axle position, heading, unsigned speed, gear and steering angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Kin {
    pub(crate) rear_axle: DVec2,
    pub(crate) heading: f64,
    pub(crate) speed: f64,
    pub(crate) reverse: bool,
    pub(crate) steer: f64,
}

impl Kin {
    /// Signed speed (negative in reverse).
    pub(crate) fn signed_speed(&self) -> f64 {
        if self.reverse {
            -self.speed
        } else {
            self.speed
        }
    }

    /// Yaw rate, rad/s.
    pub(crate) fn yaw_rate(&self, wheelbase: f64) -> f64 {
        self.signed_speed() * self.steer.tan() / wheelbase
    }

    /// One step of `dt` seconds with acceleration `accel` (on the unsigned speed) and steering command.
    pub(crate) fn step(&mut self, body: &Body, accel: f64, steer_cmd: f64, dt: f64) {
        let max_d = MAX_STEER_RATE_RPS * dt;
        let target = steer_cmd.clamp(-MAX_STEER_RAD, MAX_STEER_RAD);
        self.steer += (target - self.steer).clamp(-max_d, max_d);
        self.speed = (self.speed + accel * dt).max(0.0);
        let v = self.signed_speed();
        let omega = v * self.steer.tan() / body.wheelbase;
        let mid = self.heading + omega * dt / 2.0;
        self.rear_axle += DVec2::from_angle(mid) * (v * dt);
        self.heading = dlp_data::wrap_angle(self.heading + omega * dt);
    }
}

/// Pure pursuit: the steering angle that takes the rear axle through the path point `lookahead` metres ahead of
/// arc length `s`, driving forward or in reverse.
pub(crate) fn pursuit_steer(kin: &Kin, body: &Body, path: &Path, s: f64, reverse: bool) -> f64 {
    let lookahead = if reverse { 1.1 } else { 1.3 + 0.35 * kin.speed };
    let target = path.point(s + lookahead);
    let mut dir = DVec2::from_angle(kin.heading);
    if reverse {
        dir = -dir;
    }
    let d = target - kin.rear_axle;
    let dist = d.length().max(0.3);
    let alpha = dir.perp_dot(d).atan2(dir.dot(d));
    let kappa = 2.0 * alpha.sin() / dist;
    let delta = (body.wheelbase * kappa).atan();
    let delta = if reverse { -delta } else { delta };
    delta.clamp(-MAX_STEER_RAD, MAX_STEER_RAD)
}
