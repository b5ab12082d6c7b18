//! The filter on synthetic straight, turning, stopping and reversing tracks, noiseless and with seeded noise.

use physics::{motion, Ekf, EkfConfig, EkfState};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

const DT: f64 = 0.4;

/// `n` poses of an exact CTRV track ending at `end` time (the last pose is the current one).
fn ctrv_track(start: [f64; 5], n: usize) -> Vec<[f64; 3]> {
    let mut s = start;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        out.push([s[0], s[1], s[2]]);
        s = motion::step(&s, DT);
    }
    out
}

/// The `steps` exact CTRV poses after the last pose of `ctrv_track(start, n)`.
fn ctrv_future(start: [f64; 5], n: usize, steps: usize) -> Vec<[f64; 3]> {
    let all = ctrv_track(start, n + steps);
    all[n..].to_vec()
}

/// Gaussian noise by Box-Muller (the test needs no distribution crate).
fn gauss(rng: &mut Pcg64, std: f64) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    std * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn noisy(track: &[[f64; 3]], seed: u64, pos_std: f64, heading_std: f64) -> Vec<[f64; 3]> {
    let mut rng = Pcg64::seed_from_u64(seed);
    track
        .iter()
        .map(|p| {
            [
                p[0] + gauss(&mut rng, pos_std),
                p[1] + gauss(&mut rng, pos_std),
                p[2] + gauss(&mut rng, heading_std),
            ]
        })
        .collect()
}

fn max_position_error(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

fn ekf() -> Ekf {
    Ekf::new(EkfConfig::default()).expect("default config is valid")
}

#[test]
fn straight_track_recovers_speed_and_zero_turn_rate() {
    let start = [3.0, -1.0, 0.3, 5.0, 0.0];
    let history = ctrv_track(start, 10);
    let state = ekf().filter(&history, DT).expect("valid history");
    assert!((state.speed_mps - 5.0).abs() < 1e-9, "{state:?}");
    assert!(state.yaw_rate_radps.abs() < 1e-9, "{state:?}");
    let future = ekf().propagate(&state, 10, DT).expect("valid state");
    assert!(max_position_error(&future, &ctrv_future(start, 10, 10)) < 1e-6);

    // With 5 cm / 0.02 rad noise: speed within 0.2 m/s, turn rate within 0.05 rad/s, 4 s error below 10% of the
    // 20 m driven (a turn-rate error of 0.03 rad/s alone gives ½·0.03·4²·5 = 1.2 m).
    let noisy_history = noisy(&history, 7, 0.05, 0.02);
    let state = ekf().filter(&noisy_history, DT).expect("valid history");
    assert!((state.speed_mps - 5.0).abs() < 0.2, "{state:?}");
    assert!(state.yaw_rate_radps.abs() < 0.05, "{state:?}");
    let future = ekf().propagate(&state, 10, DT).expect("valid state");
    let err = max_position_error(&future, &ctrv_future(start, 10, 10));
    assert!(err < 2.0, "4 s error {err}");
}

#[test]
fn turning_track_recovers_turn_rate() {
    let start = [0.0, 0.0, -0.4, 3.0, 0.25];
    let history = ctrv_track(start, 10);
    let truth = ctrv_future(start, 10, 10);
    let state = ekf().filter(&history, DT).expect("valid history");
    assert!((state.speed_mps - 3.0).abs() < 1e-6, "{state:?}");
    assert!((state.yaw_rate_radps - 0.25).abs() < 1e-6, "{state:?}");
    let future = ekf().propagate(&state, 10, DT).expect("valid state");
    assert!(max_position_error(&future, &truth) < 1e-5);
    // Headings are continuous: after 4 s the heading has grown by ω·4 s = 1 rad.
    assert!((future[9][2] - (state.heading_rad + 1.0)).abs() < 1e-6);

    // Noisy: the turn rate is still found, and the turn matters: a straight extrapolation at the same speed
    // misses the 4 s position by metres.
    let state = ekf()
        .filter(&noisy(&history, 11, 0.05, 0.02), DT)
        .expect("valid history");
    assert!((state.yaw_rate_radps - 0.25).abs() < 0.05, "{state:?}");
    let future = ekf().propagate(&state, 10, DT).expect("valid state");
    let err = max_position_error(&future, &truth);
    let straight = EkfState {
        yaw_rate_radps: 0.0,
        ..state
    };
    let straight_err = max_position_error(&ekf().propagate(&straight, 10, DT).expect("valid"), &truth);
    assert!(err < 1.0 && straight_err > 3.0, "ctrv {err}, straight {straight_err}");
}

#[test]
fn heading_innovation_is_wrapped_across_pi() {
    // Turning left through psi = π: the measured headings jump from +π to −π, the filter must not see a 2π error.
    let start = [0.0, 0.0, std::f64::consts::PI - 0.6, 2.0, 0.3];
    let history: Vec<[f64; 3]> = ctrv_track(start, 10)
        .into_iter()
        .map(|p| [p[0], p[1], dlp_data::wrap_angle(p[2])])
        .collect();
    assert!(history.iter().any(|p| p[2] < 0.0) && history[0][2] > 0.0);
    let state = ekf().filter(&history, DT).expect("valid history");
    assert!((state.yaw_rate_radps - 0.3).abs() < 1e-6, "{state:?}");
    assert!((state.speed_mps - 2.0).abs() < 1e-6, "{state:?}");
}

#[test]
fn stopping_track_is_predicted_to_stand_still() {
    // Braking from 3 m/s at 1.25 m/s² (stopped after 2.4 s), then standing for 1.6 s, with 2 cm jitter.
    let mut history = Vec::new();
    let (mut x, mut v) = (0.0, 3.0);
    for _ in 0..10 {
        history.push([x, 0.0, 0.0]);
        let v_next = (v - 1.25 * DT).max(0.0);
        x += 0.5 * (v + v_next) * DT;
        v = v_next;
    }
    let history = noisy(&history, 3, 0.02, 0.01);
    let last = history[9];
    let state = ekf().filter(&history, DT).expect("valid history");
    assert!(state.speed_mps.abs() < EkfConfig::default().stop_speed_mps, "{state:?}");
    let future = ekf().propagate(&state, 10, DT).expect("valid state");
    // Below the stop floor the prediction stands exactly at the filtered position, without turning in place.
    for p in &future {
        assert_eq!(*p, [state.x_m, state.y_m, state.heading_rad]);
    }
    assert!((state.x_m - last[0]).hypot(state.y_m - last[1]) < 0.2);
    // Without the floor the same state creeps (the test would fail if the floor were ignored).
    let no_floor = Ekf::new(EkfConfig {
        stop_speed_mps: 0.0,
        ..EkfConfig::default()
    })
    .expect("valid config");
    let creeping = no_floor.propagate(&state, 10, DT).expect("valid state");
    if state.speed_mps != 0.0 {
        assert_ne!(creeping[9], future[9]);
    }
}

#[test]
fn speed_decay_coasts_along_the_same_curve() {
    let state = EkfState {
        x_m: 0.0,
        y_m: 0.0,
        heading_rad: 0.0,
        speed_mps: 2.0,
        yaw_rate_radps: 0.0,
        covariance: [[0.0; 5]; 5],
    };
    let rate = 0.5;
    let decaying = Ekf::new(EkfConfig {
        speed_decay_per_s: rate,
        stop_speed_mps: 0.0,
        ..EkfConfig::default()
    })
    .expect("valid config");
    let path = decaying.propagate(&state, 3, DT).expect("valid state");
    // By hand: x_n = Σ_{k<n} v·dt·r^k with r = exp(−0.2).
    let r = (-rate * DT).exp();
    let expected = [0.8, 0.8 * (1.0 + r), 0.8 * (1.0 + r + r * r)];
    for (p, e) in path.iter().zip(expected) {
        assert!((p[0] - e).abs() < 1e-12 && p[1].abs() < 1e-12, "{p:?} vs {e}");
    }
    // A turning car keeps its curvature ω/v while slowing: it stays on the same circle of radius 5, centre (0, 5).
    let turning = EkfState {
        yaw_rate_radps: 0.4,
        ..state
    };
    for p in decaying.propagate(&turning, 20, DT).expect("valid state") {
        assert!((p[0].hypot(p[1] - 5.0) - 5.0).abs() < 1e-9, "{p:?}");
    }
}

#[test]
fn reversing_gives_negative_speed() {
    let start = [0.0, 0.0, 1.0, -1.5, 0.1];
    let state = ekf().filter(&ctrv_track(start, 10), DT).expect("valid history");
    assert!((state.speed_mps + 1.5).abs() < 1e-6, "{state:?}");
    assert!((state.yaw_rate_radps - 0.1).abs() < 1e-6, "{state:?}");
}

#[test]
fn poses_and_single_pose_history() {
    let history = [dlp_data::Pose::new(glam::DVec2::new(1.0, 2.0), 0.5)];
    let state = ekf().filter(&history, DT).expect("one pose is enough");
    assert_eq!(state.pose(), [1.0, 2.0, 0.5]);
    assert_eq!(state.speed_mps, 0.0);
    let tuples = [(0.0, 0.0, 0.0), (0.8, 0.0, 0.0)];
    assert_eq!(ekf().predict(&tuples, 2, DT).expect("valid").len(), 2);
}

#[test]
fn bad_inputs_are_typed_errors() {
    use physics::PhysicsError;
    let e = ekf();
    assert_eq!(
        e.filter::<[f64; 3]>(&[], DT),
        Err(PhysicsError::Empty { what: "history" })
    );
    assert!(matches!(
        e.filter(&[[0.0, 0.0, 0.0], [1.0, f64::NAN, 0.0]], DT),
        Err(PhysicsError::NotFinite { index: 1, .. })
    ));
    assert!(matches!(
        e.filter(&[[0.0, 0.0, 0.0]], 0.0),
        Err(PhysicsError::NotPositive { what: "dt_s", .. })
    ));
    assert!(matches!(
        e.propagate(&e.filter(&[[0.0, 0.0, 0.0]], DT).expect("valid"), 3, f64::NAN),
        Err(PhysicsError::NotPositive { .. })
    ));
    for cfg in [
        EkfConfig {
            position_std_m: 0.0,
            ..EkfConfig::default()
        },
        EkfConfig {
            stop_speed_mps: -1.0,
            ..EkfConfig::default()
        },
        EkfConfig {
            accel_std_mps2: f64::INFINITY,
            ..EkfConfig::default()
        },
    ] {
        assert!(matches!(Ekf::new(cfg), Err(PhysicsError::InvalidConfig { .. })));
    }
}

#[test]
fn every_noise_field_changes_the_estimate() {
    // A noisy turning track: each noise level, changed alone, changes the filtered state.
    let history = noisy(&ctrv_track([0.0, 0.0, 0.2, 3.0, 0.2], 10), 5, 0.05, 0.02);
    let base = ekf().filter(&history, DT).expect("valid");
    let variants = [
        EkfConfig {
            accel_std_mps2: 3.0,
            ..EkfConfig::default()
        },
        EkfConfig {
            yaw_accel_std_radps2: 2.0,
            ..EkfConfig::default()
        },
        EkfConfig {
            position_std_m: 0.3,
            ..EkfConfig::default()
        },
        EkfConfig {
            heading_std_rad: 0.2,
            ..EkfConfig::default()
        },
        EkfConfig {
            initial_speed_std_mps: 3.0,
            ..EkfConfig::default()
        },
        EkfConfig {
            initial_yaw_rate_std_radps: 1.0,
            ..EkfConfig::default()
        },
    ];
    for cfg in variants {
        let s = Ekf::new(cfg).expect("valid").filter(&history, DT).expect("valid");
        assert_ne!(s.vector(), base.vector(), "{cfg:?}");
    }
}

#[test]
fn curvature_limit_clamps_the_yaw_rate() {
    let slow_spinning = EkfState {
        x_m: 0.0,
        y_m: 0.0,
        heading_rad: 0.0,
        speed_mps: 1.0,
        yaw_rate_radps: 1.0,
        covariance: [[0.0; 5]; 5],
    };
    // Default limit 0.25 / m at 1 m/s: the heading grows by 0.25 rad/s, i.e. 1 rad in 4 s, not 4 rad.
    let path = ekf().propagate(&slow_spinning, 10, DT).expect("valid state");
    assert!((path[9][2] - 1.0).abs() < 1e-12, "{:?}", path[9]);
    let unclamped = Ekf::new(EkfConfig {
        max_curvature_per_m: None,
        ..EkfConfig::default()
    })
    .expect("valid config");
    let path = unclamped.propagate(&slow_spinning, 10, DT).expect("valid state");
    assert!((path[9][2] - 4.0).abs() < 1e-12, "{:?}", path[9]);
    assert!(Ekf::new(EkfConfig {
        max_curvature_per_m: Some(0.0),
        ..EkfConfig::default()
    })
    .is_err());
}
