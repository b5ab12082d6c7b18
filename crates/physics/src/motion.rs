//! The constant turn rate and velocity (CTRV) motion model and its Jacobian, free of the ω → 0 singularity.
//!
//! State `[x, y, psi, v, omega]`: position (m), heading (rad, counter-clockwise from +x), signed speed along the
//! heading (m/s, negative when reversing) and yaw rate (rad/s). Over a step `dt` with `θ = ω·dt`:
//!
//! ```text
//! x'   = x + v·dt·(cos psi · S(θ) − sin psi · C(θ))        S(θ) = sin θ / θ
//! y'   = y + v·dt·(sin psi · S(θ) + cos psi · C(θ))        C(θ) = (1 − cos θ) / θ
//! psi' = psi + θ,   v' = v,   omega' = omega
//! ```
//!
//! which is the textbook `x + v/ω·(sin(psi + θ) − sin psi)` rewritten so that S and C (and their derivatives)
//! have Taylor series at θ = 0: straight driving (ω = 0) is the limit, not a special case, and the Jacobian is
//! continuous through it.

/// Index of x (m) in the state vector.
pub const X: usize = 0;
/// Index of y (m).
pub const Y: usize = 1;
/// Index of the heading psi (rad).
pub const PSI: usize = 2;
/// Index of the signed speed v (m/s).
pub const V: usize = 3;
/// Index of the yaw rate omega (rad/s).
pub const OMEGA: usize = 4;

/// Below this |θ| the series are used (their truncation error is below 1e-18 there).
const SERIES_BELOW: f64 = 1e-3;

/// `(S, C, S', C')` at θ.
fn arc_terms(theta: f64) -> (f64, f64, f64, f64) {
    let t2 = theta * theta;
    if theta.abs() < SERIES_BELOW {
        (
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            theta / 2.0 - theta * t2 / 24.0,
            -theta / 3.0 + theta * t2 / 30.0,
            0.5 - t2 / 8.0,
        )
    } else {
        let (s, c) = theta.sin_cos();
        (
            s / theta,
            (1.0 - c) / theta,
            (theta * c - s) / t2,
            (theta * s - 1.0 + c) / t2,
        )
    }
}

/// `sin(u) / u`, 1 at 0.
pub(crate) fn sinc(u: f64) -> f64 {
    arc_terms(u).0
}

/// The state after `dt_s` under CTRV (heading not wrapped).
pub fn step(state: &[f64; 5], dt_s: f64) -> [f64; 5] {
    let (s, c, _, _) = arc_terms(state[OMEGA] * dt_s);
    let (sin_psi, cos_psi) = state[PSI].sin_cos();
    let d = state[V] * dt_s;
    [
        state[X] + d * (cos_psi * s - sin_psi * c),
        state[Y] + d * (sin_psi * s + cos_psi * c),
        state[PSI] + state[OMEGA] * dt_s,
        state[V],
        state[OMEGA],
    ]
}

/// The Jacobian `∂step/∂state` at `state`, row-major.
pub fn jacobian(state: &[f64; 5], dt_s: f64) -> [[f64; 5]; 5] {
    let (s, c, ds, dc) = arc_terms(state[OMEGA] * dt_s);
    let (sin_psi, cos_psi) = state[PSI].sin_cos();
    let d = state[V] * dt_s;
    let mut f = crate::linalg::identity5();
    f[X][PSI] = -d * (sin_psi * s + cos_psi * c);
    f[Y][PSI] = d * (cos_psi * s - sin_psi * c);
    f[X][V] = dt_s * (cos_psi * s - sin_psi * c);
    f[Y][V] = dt_s * (sin_psi * s + cos_psi * c);
    f[X][OMEGA] = d * dt_s * (cos_psi * ds - sin_psi * dc);
    f[Y][OMEGA] = d * dt_s * (sin_psi * ds + cos_psi * dc);
    f[PSI][OMEGA] = dt_s;
    f
}

/// The discrete process noise of white longitudinal acceleration (σ_a) and yaw acceleration (σ_α) held over a
/// step: `Q = G · diag(σ_a², σ_α²) · Gᵀ` with `G = [[½dt² cos psi, 0], [½dt² sin psi, 0], [0, ½dt²], [dt, 0],
/// [0, dt]]`.
pub fn process_noise(psi: f64, dt_s: f64, accel_std: f64, yaw_accel_std: f64) -> [[f64; 5]; 5] {
    let h = 0.5 * dt_s * dt_s;
    let (sin_psi, cos_psi) = psi.sin_cos();
    let g = [
        [h * cos_psi, 0.0],
        [h * sin_psi, 0.0],
        [0.0, h],
        [dt_s, 0.0],
        [0.0, dt_s],
    ];
    let var = [accel_std * accel_std, yaw_accel_std * yaw_accel_std];
    let mut q = [[0.0; 5]; 5];
    for i in 0..5 {
        for j in 0..5 {
            q[i][j] = (0..2).map(|k| g[i][k] * var[k] * g[j][k]).sum();
        }
    }
    q
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // matrix checks read best indexed by (row, column)
mod tests {
    use super::*;

    #[test]
    fn straight_limit_and_full_circle() {
        let s = [1.0, 2.0, 0.5, 3.0, 0.0];
        let n = step(&s, 0.4);
        assert!((n[X] - (1.0 + 1.2 * 0.5f64.cos())).abs() < 1e-12);
        assert!((n[Y] - (2.0 + 1.2 * 0.5f64.sin())).abs() < 1e-12);
        // Tiny ω is continuous with ω = 0 (series branch) and with the exact branch just above the switch.
        for omega in [1e-9, 0.99e-3 / 0.4, 1.01e-3 / 0.4] {
            let m = step(&[1.0, 2.0, 0.5, 3.0, omega], 0.4);
            assert!((m[X] - n[X]).abs() < 1e-3 && (m[Y] - n[Y]).abs() < 1e-3);
        }
        // A full circle at v = 2, ω = 1 (radius 2) returns to the start.
        let mut c = [0.0, 0.0, 0.0, 2.0, 1.0];
        for _ in 0..100 {
            c = step(&c, std::f64::consts::TAU / 100.0);
        }
        assert!(c[X].abs() < 1e-9 && c[Y].abs() < 1e-9, "{c:?}");
        // Quarter circle from the origin heading +x, turning left: ends at (2, 2).
        let q = step(&[0.0, 0.0, 0.0, 2.0, 1.0], std::f64::consts::FRAC_PI_2);
        assert!((q[X] - 2.0).abs() < 1e-12 && (q[Y] - 2.0).abs() < 1e-12, "{q:?}");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for omega in [0.0, 1e-6, 2e-3, 0.4, -1.3] {
            let s = [1.0, -2.0, 0.7, 2.5, omega];
            let f = jacobian(&s, 0.4);
            for j in 0..5 {
                let h = 1e-6;
                let (mut a, mut b) = (s, s);
                a[j] += h;
                b[j] -= h;
                let (fa, fb) = (step(&a, 0.4), step(&b, 0.4));
                for i in 0..5 {
                    let fd = (fa[i] - fb[i]) / (2.0 * h);
                    assert!(
                        (fd - f[i][j]).abs() < 1e-6,
                        "ω {omega} ∂{i}/∂{j}: fd {fd} vs {}",
                        f[i][j]
                    );
                }
            }
        }
    }

    #[test]
    fn process_noise_is_symmetric_and_scaled() {
        let q = process_noise(0.3, 0.4, 1.0, 0.5);
        for i in 0..5 {
            for j in 0..5 {
                assert!((q[i][j] - q[j][i]).abs() < 1e-15);
            }
        }
        assert!((q[V][V] - 0.16).abs() < 1e-12);
        assert!((q[OMEGA][OMEGA] - 0.04).abs() < 1e-12);
        assert!((sinc(0.0) - 1.0).abs() < 1e-15);
    }
}
