//! The extended Kalman filter over a pose history, and the propagation of its estimate over a horizon.

use dlp_data::{wrap_angle, Pose};
use serde::{Deserialize, Serialize};

use crate::config::EkfConfig;
use crate::error::{PhysicsError, Result};
use crate::linalg::{add5, identity5, inverse3, sandwich5, symmetrize5, M3, M5};
use crate::motion::{jacobian, process_noise, sinc, step, OMEGA, PSI, V, X, Y};

/// A pose given as `[x, y, psi]`, `(x, y, psi)` or a [`Pose`]: metres and radians, in any one frame.
pub trait PoseLike {
    /// `[x, y, psi]`.
    fn xy_psi(&self) -> [f64; 3];
}

impl PoseLike for [f64; 3] {
    fn xy_psi(&self) -> [f64; 3] {
        *self
    }
}

impl PoseLike for (f64, f64, f64) {
    fn xy_psi(&self) -> [f64; 3] {
        [self.0, self.1, self.2]
    }
}

impl PoseLike for Pose {
    fn xy_psi(&self) -> [f64; 3] {
        [self.position_m.x, self.position_m.y, self.heading_rad]
    }
}

/// The filter's estimate at the time of the last history pose: the CTRV state and its covariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EkfState {
    /// Position x, m.
    pub x_m: f64,
    /// Position y, m.
    pub y_m: f64,
    /// Heading, rad, wrapped to (−π, π].
    pub heading_rad: f64,
    /// Signed speed along the heading, m/s (negative when reversing).
    pub speed_mps: f64,
    /// Yaw rate, rad/s (positive counter-clockwise).
    pub yaw_rate_radps: f64,
    /// Covariance of `[x, y, psi, v, omega]`, row-major.
    pub covariance: [[f64; 5]; 5],
}

impl EkfState {
    /// The state vector `[x, y, psi, v, omega]`.
    pub fn vector(&self) -> [f64; 5] {
        [
            self.x_m,
            self.y_m,
            self.heading_rad,
            self.speed_mps,
            self.yaw_rate_radps,
        ]
    }

    /// `[x, y, psi]`.
    pub fn pose(&self) -> [f64; 3] {
        [self.x_m, self.y_m, self.heading_rad]
    }

    fn from_parts(x: [f64; 5], covariance: M5) -> Self {
        EkfState {
            x_m: x[X],
            y_m: x[Y],
            heading_rad: x[PSI],
            speed_mps: x[V],
            yaw_rate_radps: x[OMEGA],
            covariance,
        }
    }
}

/// An extended Kalman filter with the CTRV motion model (see [`motion`](crate::motion)) and direct measurements
/// of position and heading.
///
/// - **Initialisation** from the first pose, with speed and yaw rate from finite differences of the first two
///   poses (the chord between them projected on their mean heading and corrected by `sinc(θ/2)`, the ratio of
///   chord to arc; signed, so reversing gives a negative speed), and a diagonal covariance from the configured
///   standard deviations.
/// - **Prediction** `x ← f(x)`, `P ← F P Fᵀ + Q` (Q from white longitudinal and yaw acceleration).
/// - **Update** with each later pose: measurement `[x, y, psi]`, `H = [I₃ 0]`, `R = diag(σ_p², σ_p², σ_ψ²)`; the
///   heading innovation is wrapped to (−π, π] and the heading estimate re-wrapped; Joseph-form covariance update.
///
/// Everything happens in the frame of the input (world or the body frame at t = 0); nothing is learned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ekf {
    cfg: EkfConfig,
}

impl Ekf {
    /// A filter with a validated configuration.
    pub fn new(cfg: EkfConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Ekf { cfg })
    }

    /// The configuration.
    pub fn config(&self) -> &EkfConfig {
        &self.cfg
    }

    /// Filters a pose history (oldest first, evenly spaced `dt_s` apart) and returns the estimate at the time of
    /// its last pose. An empty history, a non-finite pose or a non-positive `dt_s` is an error.
    pub fn filter<P: PoseLike>(&self, history: &[P], dt_s: f64) -> Result<EkfState> {
        crate::error::check_positive("dt_s", dt_s)?;
        let poses = checked_poses(history)?;
        let cfg = &self.cfg;
        let first = poses[0];
        let (v0, omega0) = match poses.get(1) {
            Some(second) => finite_difference(&first, second, dt_s),
            None => (0.0, 0.0),
        };
        let mut x = [first[0], first[1], wrap_angle(first[2]), v0, omega0];
        let mut p = [[0.0; 5]; 5];
        p[X][X] = cfg.position_std_m.powi(2);
        p[Y][Y] = cfg.position_std_m.powi(2);
        p[PSI][PSI] = cfg.heading_std_rad.powi(2);
        p[V][V] = cfg.initial_speed_std_mps.powi(2);
        p[OMEGA][OMEGA] = cfg.initial_yaw_rate_std_radps.powi(2);
        let r = [
            cfg.position_std_m.powi(2),
            cfg.position_std_m.powi(2),
            cfg.heading_std_rad.powi(2),
        ];
        for z in &poses[1..] {
            // Predict.
            let f = jacobian(&x, dt_s);
            let q = process_noise(x[PSI], dt_s, cfg.accel_std_mps2, cfg.yaw_accel_std_radps2);
            x = step(&x, dt_s);
            p = add5(&sandwich5(&f, &p), &q);
            // Update.
            let innovation = [z[0] - x[X], z[1] - x[Y], wrap_angle(z[2] - x[PSI])];
            let mut s: M3 = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..3 {
                    s[i][j] = p[i][j];
                }
                s[i][i] += r[i];
            }
            let s_inv = inverse3(&s).ok_or(PhysicsError::Numerical {
                reason: "singular innovation covariance",
            })?;
            // K = P Hᵀ S⁻¹ = P[:, 0..3] S⁻¹ (5 × 3).
            let mut k = [[0.0; 3]; 5];
            for i in 0..5 {
                for j in 0..3 {
                    k[i][j] = (0..3).map(|m| p[i][m] * s_inv[m][j]).sum();
                }
            }
            for (i, xi) in x.iter_mut().enumerate() {
                *xi += (0..3).map(|j| k[i][j] * innovation[j]).sum::<f64>();
            }
            x[PSI] = wrap_angle(x[PSI]);
            // Joseph form: P = (I − KH) P (I − KH)ᵀ + K R Kᵀ.
            let mut ikh = identity5();
            for i in 0..5 {
                for j in 0..3 {
                    ikh[i][j] -= k[i][j];
                }
            }
            let mut krk = [[0.0; 5]; 5];
            for i in 0..5 {
                for j in 0..5 {
                    krk[i][j] = (0..3).map(|m| k[i][m] * r[m] * k[j][m]).sum();
                }
            }
            p = symmetrize5(&add5(&sandwich5(&ikh, &p), &krk));
            if x.iter().chain(p.iter().flatten()).any(|v| !v.is_finite()) {
                return Err(PhysicsError::Numerical {
                    reason: "non-finite state after an update",
                });
            }
        }
        Ok(EkfState::from_parts(x, p))
    }

    /// The poses `[x, y, psi]` at `dt_s, 2·dt_s, …, steps·dt_s` after `state`, under CTRV with the configured
    /// curvature limit, stop floor and speed decay (see [`EkfConfig`]). Headings are continuous (not wrapped), so a path turning past
    /// ±π stays smooth; wrap them where needed. `steps = 0` gives an empty path.
    pub fn propagate(&self, state: &EkfState, steps: usize, dt_s: f64) -> Result<Vec<[f64; 3]>> {
        crate::error::check_positive("dt_s", dt_s)?;
        let mut x = state.vector();
        if let Some((index, &value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(PhysicsError::NotFinite {
                what: "state",
                index,
                value,
            });
        }
        if let Some(kappa) = self.cfg.max_curvature_per_m {
            let limit = kappa * x[V].abs();
            x[OMEGA] = x[OMEGA].clamp(-limit, limit);
        }
        let decay = (-self.cfg.speed_decay_per_s * dt_s).exp();
        let mut path = Vec::with_capacity(steps);
        for _ in 0..steps {
            if x[V].abs() < self.cfg.stop_speed_mps {
                x[V] = 0.0;
                x[OMEGA] = 0.0;
            }
            x = step(&x, dt_s);
            x[V] *= decay;
            x[OMEGA] *= decay;
            path.push([x[X], x[Y], x[PSI]]);
        }
        Ok(path)
    }

    /// [`filter`](Self::filter) then [`propagate`](Self::propagate): the `steps` future poses after the last
    /// history pose.
    pub fn predict<P: PoseLike>(&self, history: &[P], steps: usize, dt_s: f64) -> Result<Vec<[f64; 3]>> {
        let state = self.filter(history, dt_s)?;
        self.propagate(&state, steps, dt_s)
    }
}

fn checked_poses<P: PoseLike>(history: &[P]) -> Result<Vec<[f64; 3]>> {
    if history.is_empty() {
        return Err(PhysicsError::Empty { what: "history" });
    }
    history
        .iter()
        .enumerate()
        .map(|(index, p)| {
            let q = p.xy_psi();
            match q.iter().find(|v| !v.is_finite()) {
                Some(&value) => Err(PhysicsError::NotFinite {
                    what: "history",
                    index,
                    value,
                }),
                None => Ok(q),
            }
        })
        .collect()
}

/// Speed and yaw rate from two poses `dt_s` apart, exact for a noiseless CTRV track.
fn finite_difference(a: &[f64; 3], b: &[f64; 3], dt_s: f64) -> (f64, f64) {
    let dpsi = wrap_angle(b[2] - a[2]);
    let mid = a[2] + dpsi / 2.0;
    let along = (b[0] - a[0]) * mid.cos() + (b[1] - a[1]) * mid.sin();
    // Chord = arc · sinc(θ/2) on a circle; sinc(θ/2) ≥ sin(π/2)/(π/2) ≈ 0.64 for |θ| ≤ π, so no division by ~0.
    (along / (dt_s * sinc(dpsi / 2.0)), dpsi / dt_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_difference_is_exact_on_an_arc() {
        let s = [0.0, 0.0, 0.3, 2.0, 0.8];
        let n = step(&s, 0.4);
        let (v, w) = finite_difference(&[0.0, 0.0, 0.3], &[n[0], n[1], n[2]], 0.4);
        assert!((v - 2.0).abs() < 1e-12 && (w - 0.8).abs() < 1e-12);
    }
}
