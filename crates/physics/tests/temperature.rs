//! The intent scores: distances to the path, softmax, and the temperature fit on seeded synthetic samples.

use physics::{
    distance_to_path, fit_temperature, log_likelihood, softmax_probabilities, Ekf, EkfConfig, IntentBaseline,
    PhysicsError,
};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

#[test]
fn distance_to_path_by_hand() {
    let path = [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 4.0, 1.57]];
    for (c, d) in [
        ([2.0, 1.0], 1.0),  // beside the first segment, not a vertex
        ([-3.0, 4.0], 5.0), // beyond the start
        ([5.0, 2.0], 1.0),  // beside the second segment
        ([4.0, 0.0], 0.0),
        ([7.0, 8.0], 5.0), // beyond the end (3-4-5)
    ] {
        let got = distance_to_path(&path, c).expect("valid");
        assert!((got - d).abs() < 1e-12, "{c:?}: {got} vs {d}");
    }
    assert_eq!(distance_to_path(&[[1.0, 1.0, 0.0]], [4.0, 5.0]), Ok(5.0));
    assert_eq!(
        distance_to_path::<[f64; 3]>(&[], [0.0, 0.0]),
        Err(PhysicsError::Empty { what: "path" })
    );
}

#[test]
fn softmax_by_hand() {
    // d = (0, 2), T = 2: weights 1 and e⁻¹.
    let p = softmax_probabilities(&[0.0, 2.0], 2.0).expect("valid");
    let e = (-1.0f64).exp();
    assert!((p[0] - 1.0 / (1.0 + e)).abs() < 1e-12 && (p[1] - e / (1.0 + e)).abs() < 1e-12);
    // Stable for far-away candidates.
    let far = softmax_probabilities(&[1e4, 1e4 + 1.0], 0.01).expect("valid");
    assert!(far.iter().all(|x| x.is_finite()) && far[0] > 0.99);
    assert!(softmax_probabilities(&[1.0], 0.0).is_err());
    assert!(matches!(
        softmax_probabilities(&[1.0, f64::NAN], 1.0),
        Err(PhysicsError::NotFinite { index: 1, .. })
    ));
}

/// Groups of 2..=8 candidates at uniform distances in [0, 15] m, labels drawn from softmax(−d / T).
fn synthetic_groups(t_true: f64, n: usize, seed: u64) -> Vec<(Vec<f64>, usize)> {
    let mut rng = Pcg64::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let m = rng.random_range(2..=8);
            let d: Vec<f64> = (0..m).map(|_| rng.random_range(0.0..15.0)).collect();
            let p = softmax_probabilities(&d, t_true).expect("valid");
            let u: f64 = rng.random();
            let mut acc = 0.0;
            let label = p
                .iter()
                .position(|&pi| {
                    acc += pi;
                    u < acc
                })
                .unwrap_or(m - 1);
            (d, label)
        })
        .collect()
}

#[test]
fn fit_recovers_a_known_temperature() {
    for (t_true, seed) in [(2.5, 1), (0.7, 2), (6.0, 3)] {
        let groups = synthetic_groups(t_true, 4000, seed);
        let t = fit_temperature(&groups).expect("valid groups");
        assert!((t / t_true - 1.0).abs() < 0.1, "true {t_true}, fitted {t}");
        // It is a maximum: nearby temperatures are no more likely.
        let ll = log_likelihood(&groups, t).expect("valid");
        for f in [0.97, 1.03] {
            assert!(log_likelihood(&groups, t * f).expect("valid") <= ll);
        }
        // Deterministic.
        assert_eq!(fit_temperature(&groups), Ok(t));
    }
}

#[test]
fn fit_edge_cases() {
    // Every label strictly nearest: the likelihood grows as T → 0, the fit returns the lower end.
    let nearest = vec![(vec![0.0, 5.0], 0), (vec![3.0, 1.0], 1)];
    assert_eq!(fit_temperature(&nearest), Ok(physics::intent::MIN_TEMPERATURE_M));
    assert_eq!(fit_temperature(&[]), Err(PhysicsError::Empty { what: "groups" }));
    assert!(matches!(
        fit_temperature(&[(vec![0.0, 1.0], 2)]),
        Err(PhysicsError::LabelOutOfRange {
            group: 0,
            label: 2,
            len: 2
        })
    ));
    assert!(matches!(
        fit_temperature(&[(vec![0.0, 1.0], 0), (vec![f64::INFINITY], 0)]),
        Err(PhysicsError::NotFinite { index: 1, .. })
    ));
}

#[test]
fn baseline_prefers_the_spot_ahead_on_a_turn() {
    // Turning left at 2 m/s, 0.5 rad/s (radius 4 m): a spot on the arc beats one straight ahead.
    let mut s = [0.0, -4.0, 0.0, 2.0, 0.5];
    let mut history = Vec::new();
    for _ in 0..10 {
        history.push([s[0], s[1], s[2]]);
        s = physics::motion::step(&s, 0.4);
    }
    let baseline = IntentBaseline {
        ekf: Ekf::new(EkfConfig::default()).expect("valid"),
        horizon_steps: 10,
        dt_s: 0.4,
        temperature_m: 1.0,
    };
    // The circle is centred at the origin; history ends at heading 1.8 rad; the spot is where the heading reaches 3 rad (a propagated pose).
    let on_arc = [
        4.0 * (3.0f64 - std::f64::consts::FRAC_PI_2).cos(),
        4.0 * (3.0f64 - std::f64::consts::FRAC_PI_2).sin(),
    ];
    let last = history[9];
    let straight_ahead = [last[0] + 6.0 * last[2].cos(), last[1] + 6.0 * last[2].sin()];
    let scores = baseline.score(&history, &[straight_ahead, on_arc]).expect("valid");
    assert!(scores[1].distance_m < 1e-3, "{scores:?}");
    assert!(scores[1].probability > 0.9, "{scores:?}");
    assert!((scores.iter().map(|c| c.probability).sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(baseline.score(&history, &[]).is_err());
}
