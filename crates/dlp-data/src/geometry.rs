//! Poses and frame transforms shared by every crate: one `wrap_angle`, one `ego_from_world`.

use std::f64::consts::{PI, TAU};

use glam::{DAffine2, DVec2};
use serde::{Deserialize, Serialize};

/// Wraps an angle to (−π, π].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    let mut a = (angle_rad + PI).rem_euclid(TAU) - PI;
    if a <= -PI {
        a += TAU;
    }
    a
}

/// A planar pose in some frame: position in metres and heading in radians, counter-clockwise from +x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, m.
    pub position_m: DVec2,
    /// Heading, rad.
    pub heading_rad: f64,
}

impl Pose {
    /// A pose from its parts.
    pub fn new(position_m: DVec2, heading_rad: f64) -> Self {
        Pose {
            position_m,
            heading_rad,
        }
    }

    /// The transform from the world (DLP local) frame into this pose's body frame: +x forward, +y to the left,
    /// origin at the pose.
    pub fn ego_from_world(&self) -> DAffine2 {
        self.world_from_ego().inverse()
    }

    /// The transform from this pose's body frame into the world frame.
    pub fn world_from_ego(&self) -> DAffine2 {
        DAffine2::from_angle_translation(self.heading_rad, self.position_m)
    }

    /// This pose expressed in the body frame of `ego` (heading wrapped to (−π, π]).
    pub fn relative_to(&self, ego: &Pose) -> Pose {
        Pose {
            position_m: ego.ego_from_world().transform_point2(self.position_m),
            heading_rad: wrap_angle(self.heading_rad - ego.heading_rad),
        }
    }

    /// Unit vector along the heading.
    pub fn direction(&self) -> DVec2 {
        DVec2::from_angle(self.heading_rad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_range() {
        for (a, w) in [
            (0.0, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (-0.5, -0.5),
            (TAU + 0.25, 0.25),
            (-TAU - 0.25, -0.25),
        ] {
            assert!(
                (wrap_angle(a) - w).abs() < 1e-12,
                "wrap({a}) = {} want {w}",
                wrap_angle(a)
            );
        }
        for i in -1000..1000 {
            let w = wrap_angle(f64::from(i) * 0.037);
            assert!(w > -PI && w <= PI);
        }
    }

    #[test]
    fn ego_frame_axes() {
        let ego = Pose::new(DVec2::new(10.0, 5.0), PI / 2.0);
        let t = ego.ego_from_world();
        // A point 2 m in front (world +y) is at ego (2, 0); a point 1 m to the world −x is to the left: ego (0, 1).
        assert!((t.transform_point2(DVec2::new(10.0, 7.0)) - DVec2::new(2.0, 0.0)).length() < 1e-12);
        assert!((t.transform_point2(DVec2::new(9.0, 5.0)) - DVec2::new(0.0, 1.0)).length() < 1e-12);
        let back = ego.world_from_ego().transform_point2(DVec2::new(2.0, 0.0));
        assert!((back - DVec2::new(10.0, 7.0)).length() < 1e-12);
        let p = Pose::new(DVec2::new(10.0, 7.0), -PI).relative_to(&ego);
        assert!((p.heading_rad - PI / 2.0).abs() < 1e-12);
    }
}
