//! The filter's tunable noise levels and propagation options, with documented defaults.

use serde::{Deserialize, Serialize};

use crate::error::{PhysicsError, Result};

/// Noise levels and propagation options of the [`Ekf`](crate::Ekf). Every field is used; [`Default`] gives the
/// values below, chosen for drone-annotated parking-lot traffic sampled every 0.4 s (DLP) and not learned.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EkfConfig {
    /// σ_a, standard deviation of the white longitudinal acceleration of the process noise, m/s². Default 1.0
    /// (parking-lot manoeuvres brake and accelerate at about 1 m/s²).
    pub accel_std_mps2: f64,
    /// σ_α, standard deviation of the white yaw acceleration of the process noise, rad/s². Default 0.3: on
    /// synthetic 0.4 s tracks with 5 cm / 0.02 rad noise (straight, constant turn, and turn entry with a ramping
    /// yaw rate), 0.1 halves the 4 s error on constant-turn-rate tracks but lags turn entries, and 0.5 follows
    /// noise; 0.3 is the compromise.
    pub yaw_accel_std_radps2: f64,
    /// Standard deviation of each measured coordinate, m. Default 0.1.
    pub position_std_m: f64,
    /// Standard deviation of the measured heading, rad. Default 0.05 (about 3°).
    pub heading_std_rad: f64,
    /// Standard deviation of the initial speed around its finite-difference estimate from the first two poses
    /// (or around 0 with a single pose), m/s. Default 1.0.
    pub initial_speed_std_mps: f64,
    /// Standard deviation of the initial yaw rate around its finite-difference estimate, rad/s. Default 0.3.
    pub initial_yaw_rate_std_radps: f64,
    /// Stop floor used when propagating: a vehicle whose filtered |speed| is below this (or falls below it under
    /// `speed_decay_per_s`) is predicted to stand still, with no turning in place. Default 0.3 m/s, above the
    /// speed that annotation jitter of a parked car produces. 0 disables the floor. The filter itself never
    /// applies it.
    pub stop_speed_mps: f64,
    /// Largest path curvature |ω / v| allowed when propagating, 1/m: a larger filtered yaw rate is clamped to
    /// `max_curvature_per_m · |v|`, so a slow car with a noisy yaw rate does not spin on the spot. Default
    /// `Some(0.25)`, a 4 m turning radius (a passenger car's tightest, measured at the rear axle, is 4-5 m); `None`
    /// disables the clamp. The filter itself never applies it.
    pub max_curvature_per_m: Option<f64>,
    /// Exponential decay rate of speed and yaw rate when propagating, 1/s: each step multiplies both by
    /// `exp(−rate·dt)`, which keeps the path's curvature and makes the vehicle coast to a stop (together with the
    /// stop floor). Default 0 (pure CTRV: constant speed and turn rate).
    pub speed_decay_per_s: f64,
}

impl Default for EkfConfig {
    fn default() -> Self {
        EkfConfig {
            accel_std_mps2: 1.0,
            yaw_accel_std_radps2: 0.3,
            position_std_m: 0.1,
            heading_std_rad: 0.05,
            initial_speed_std_mps: 1.0,
            initial_yaw_rate_std_radps: 0.3,
            stop_speed_mps: 0.3,
            max_curvature_per_m: Some(0.25),
            speed_decay_per_s: 0.0,
        }
    }
}

impl EkfConfig {
    /// Checks every field: the standard deviations and the curvature limit finite and positive, the stop floor and
    /// decay rate finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("accel_std_mps2", self.accel_std_mps2),
            ("yaw_accel_std_radps2", self.yaw_accel_std_radps2),
            ("position_std_m", self.position_std_m),
            ("heading_std_rad", self.heading_std_rad),
            ("initial_speed_std_mps", self.initial_speed_std_mps),
            ("initial_yaw_rate_std_radps", self.initial_yaw_rate_std_radps),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(PhysicsError::InvalidConfig {
                    field,
                    value,
                    reason: "must be finite and positive",
                });
            }
        }
        let non_negative = [
            ("stop_speed_mps", self.stop_speed_mps),
            ("speed_decay_per_s", self.speed_decay_per_s),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PhysicsError::InvalidConfig {
                    field,
                    value,
                    reason: "must be finite and non-negative",
                });
            }
        }
        if let Some(value) = self.max_curvature_per_m {
            if !(value.is_finite() && value > 0.0) {
                return Err(PhysicsError::InvalidConfig {
                    field: "max_curvature_per_m",
                    value,
                    reason: "must be finite and positive (None disables the clamp)",
                });
            }
        }
        Ok(())
    }
}
