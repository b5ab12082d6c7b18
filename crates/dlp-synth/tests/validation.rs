//! Validation of generated scenes: loading, round trip, frame order, determinism, config errors, physical
//! plausibility (overlaps, speed, acceleration, heading continuity, pavement, final poses) and non-trivial spot
//! choice.

use std::collections::HashMap;

use dlp_data::{wrap_angle, Lot, Scene};
use dlp_synth::{audit_scene, generate_scene, AuditLimits, Range, SynthConfig, SynthScene};

fn short_scene(seed: u64, seconds: f64) -> (SynthConfig, SynthScene) {
    let cfg = SynthConfig {
        duration_s: seconds,
        arrivals_per_min: 8.0,
        ..SynthConfig::with_seed(seed)
    };
    let out = generate_scene(&cfg, &Lot::dlp(), 1).expect("scene generates");
    (cfg, out)
}

#[test]
fn loads_round_trips_and_is_deterministic() {
    let (cfg, out) = short_scene(3, 40.0);
    let dir = tempfile::tempdir().expect("temp dir");
    let prefix = dir.path().join(&out.stats.name);
    out.scene.save_json(&prefix).expect("writes");
    let back = Scene::load_json(&prefix).expect("loads");
    assert_eq!(back.parts(), out.scene.parts());
    assert_eq!(back.frame_count(), 1000);
    // Frame instance lists in ascending agent order: agents are listed by raw id, so compare positions.
    let order: HashMap<_, usize> = back.agents().iter().enumerate().map(|(k, a)| (a.token, k)).collect();
    for f in back.frames() {
        let ks: Vec<usize> = f
            .instances
            .iter()
            .map(|&i| order[&back.instance(i).expect("instance").agent])
            .collect();
        assert!(ks.windows(2).all(|w| w[0] < w[1]));
    }
    let again = generate_scene(&cfg, &Lot::dlp(), 1).expect("scene generates");
    let prefix2 = dir.path().join("again").join(&again.stats.name);
    std::fs::create_dir_all(dir.path().join("again")).expect("dir");
    again.scene.save_json(&prefix2).expect("writes");
    for (a, b) in dlp_data::ScenePaths::from_prefix(&prefix)
        .all()
        .iter()
        .zip(dlp_data::ScenePaths::from_prefix(&prefix2).all())
    {
        assert_eq!(
            std::fs::read(a).expect("read"),
            std::fs::read(b).expect("read"),
            "{a:?}"
        );
    }
    let other = generate_scene(&SynthConfig { seed: 4, ..cfg }, &Lot::dlp(), 1).expect("scene generates");
    assert_ne!(other.scene.parts(), out.scene.parts());
}

#[test]
fn bad_config_is_an_error() {
    let cfg = SynthConfig {
        arrivals_per_min: -1.0,
        ..SynthConfig::default()
    };
    assert!(matches!(
        generate_scene(&cfg, &Lot::dlp(), 1),
        Err(dlp_synth::Error::InvalidConfig { .. })
    ));
}

/// Every config field changes the generated scene (style guide: no dead options).
#[test]
fn every_config_field_changes_the_output() {
    let base = SynthConfig {
        duration_s: 40.0,
        arrivals_per_min: 20.0,
        initial_leaver_share: 0.3,
        leave_share: 0.8,
        dwell_s: Range { min: 5.0, max: 10.0 },
        ..SynthConfig::with_seed(21)
    };
    let lot = Lot::dlp();
    let reference = generate_scene(&base, &lot, 1).expect("scene").scene.parts().clone();
    let variants: Vec<(&str, SynthConfig)> = vec![
        (
            "seed",
            SynthConfig {
                seed: 22,
                ..base.clone()
            },
        ),
        (
            "duration_s",
            SynthConfig {
                duration_s: 41.0,
                ..base.clone()
            },
        ),
        (
            "name_prefix",
            SynthConfig {
                name_prefix: "ALT".into(),
                ..base.clone()
            },
        ),
        (
            "obstacle_share",
            SynthConfig {
                obstacle_share: Range { min: 0.1, max: 0.2 },
                ..base.clone()
            },
        ),
        (
            "max_buses",
            SynthConfig {
                max_buses: 0,
                ..base.clone()
            },
        ),
        (
            "medium_vehicle_share",
            SynthConfig {
                medium_vehicle_share: 0.9,
                ..base.clone()
            },
        ),
        (
            "arrivals_per_min",
            SynthConfig {
                arrivals_per_min: 10.0,
                ..base.clone()
            },
        ),
        (
            "initial_leaver_share",
            SynthConfig {
                initial_leaver_share: 0.0,
                ..base.clone()
            },
        ),
        (
            "cruise_speed_mps",
            SynthConfig {
                cruise_speed_mps: Range { min: 1.0, max: 1.5 },
                ..base.clone()
            },
        ),
        (
            "maneuver_speed_mps",
            SynthConfig {
                maneuver_speed_mps: 0.8,
                ..base.clone()
            },
        ),
        (
            "reverse_speed_mps",
            SynthConfig {
                reverse_speed_mps: 0.5,
                ..base.clone()
            },
        ),
        (
            "max_accel_mps2",
            SynthConfig {
                max_accel_mps2: 0.8,
                ..base.clone()
            },
        ),
        (
            "max_decel_mps2",
            SynthConfig {
                max_decel_mps2: 1.2,
                ..base.clone()
            },
        ),
        (
            "sensing_range_m",
            SynthConfig {
                sensing_range_m: 12.0,
                ..base.clone()
            },
        ),
        (
            "pickiness",
            SynthConfig {
                pickiness: Range { min: 3.0, max: 4.0 },
                ..base.clone()
            },
        ),
        (
            "impatience_per_min",
            SynthConfig {
                impatience_per_min: 60.0,
                ..base.clone()
            },
        ),
        (
            "lane_offset_m",
            SynthConfig {
                lane_offset_m: 1.0,
                ..base.clone()
            },
        ),
        (
            "position_noise_m",
            SynthConfig {
                position_noise_m: 0.05,
                ..base.clone()
            },
        ),
        (
            "position_noise_tau_s",
            SynthConfig {
                position_noise_tau_s: 0.0,
                ..base.clone()
            },
        ),
        (
            "max_moving",
            SynthConfig {
                max_moving: 1,
                ..base.clone()
            },
        ),
    ];
    let mut dead = Vec::new();
    for (name, cfg) in variants {
        let out = generate_scene(&cfg, &lot, 1).expect("scene");
        if out.scene.parts() == &reference {
            dead.push(name);
        }
    }
    assert!(dead.is_empty(), "fields without effect: {dead:?}");
}

#[test]
fn physical_plausibility() {
    let (_, out) = short_scene(5, 120.0);
    let lot = Lot::dlp();
    let scene = &out.scene;
    // Parked vehicles end inside their spot, aligned with it.
    for p in &out.parked_at_end {
        let agent = scene.agent(p.agent).expect("agent");
        let last = scene.instance(agent.last_instance).expect("instance");
        let spot = lot.spot(p.spot_id).expect("spot");
        assert!(spot.contains(last.coords_m), "{p:?} at {:?}", last.coords_m);
        let err = wrap_angle(2.0 * (last.heading_rad - spot.heading_rad())).abs() / 2.0;
        assert!(err < 0.09, "{p:?} heading error {err}");
    }
    // Bounds, continuity, pavement and no overlaps (every 5th frame, 10 cm of penetration with noise).
    let report = audit_scene(scene, &lot, &AuditLimits::default());
    assert!(report.frames_checked == 600, "{report:?}");
    assert!(report.is_clean(), "{report:#?}");
}

/// A full busy 10-minute scene, every frame: the corners of the lane paths are arcs a vehicle can track, drivers
/// still undecided wait short of the junction, and a way out never starts across the heading. Before those, this
/// scene had overlaps in 1,009 of its 15,000 frames (worst 2.3 m, cars running wide into parked ones at corners).
#[test]
fn full_length_scene_is_physically_plausible() {
    let cfg = SynthConfig {
        duration_s: 600.0,
        ..SynthConfig::with_seed(1)
    };
    let lot = Lot::dlp();
    let out = generate_scene(&cfg, &lot, 1).expect("scene generates");
    assert!(out.stats.agents >= 40, "{:?}", out.stats);
    let limits = AuditLimits {
        frame_stride: 1,
        ..AuditLimits::default()
    };
    let report = audit_scene(&out.scene, &lot, &limits);
    assert_eq!(report.frames_checked, 15_000);
    assert!(report.is_clean(), "{report:#?}");
}

#[test]
fn drivers_pass_free_spots() {
    let (_, out) = short_scene(11, 150.0);
    let s = &out.stats;
    assert!(s.parked >= 5, "{s:?}");
    assert!(
        s.passed_free_spot as f64 >= 0.3 * s.parked as f64,
        "only {} of {} passed a free spot",
        s.passed_free_spot,
        s.parked
    );
}

/// The fields that act only once vehicles park (and leave): a scene long enough for arrivals to park and leave.
#[test]
fn parking_dependent_config_fields_change_the_output() {
    let base = SynthConfig {
        duration_s: 100.0,
        arrivals_per_min: 10.0,
        initial_leaver_share: 0.0,
        leave_share: 0.8,
        dwell_s: Range { min: 5.0, max: 10.0 },
        ..SynthConfig::with_seed(21)
    };
    let lot = Lot::dlp();
    let reference = generate_scene(&base, &lot, 1).expect("scene");
    // The premise: arrivals park and leave within the scene.
    assert!(
        reference.stats.parked >= 2 && reference.stats.left >= 1,
        "{:?}",
        reference.stats
    );
    let reference = reference.scene.parts().clone();
    for (name, cfg) in [
        (
            "leave_share",
            SynthConfig {
                leave_share: 0.0,
                ..base.clone()
            },
        ),
        (
            "dwell_s",
            SynthConfig {
                dwell_s: Range { min: 1.0, max: 2.0 },
                ..base.clone()
            },
        ),
        (
            "reverse_in_share",
            SynthConfig {
                reverse_in_share: 1.0,
                ..base.clone()
            },
        ),
        // Acts only where drivers weigh spots against each other.
        (
            "utility_noise",
            SynthConfig {
                utility_noise: 5.0,
                ..base.clone()
            },
        ),
    ] {
        let out = generate_scene(&cfg, &lot, 1).expect("scene");
        assert_ne!(out.scene.parts(), &reference, "{name} has no effect");
    }
}

/// The audit finds what it is for: one instance moved onto an obstacle, another made to speed, a heading flipped
/// and a centre put off the pavement are each reported, with the instance's place.
#[test]
fn audit_reports_planted_violations() {
    let (_, out) = short_scene(5, 20.0);
    let lot = Lot::dlp();
    let clean = audit_scene(&out.scene, &lot, &AuditLimits::default());
    assert!(clean.is_clean(), "{clean:#?}");
    let mut parts = out.scene.parts().clone();
    let obstacle = parts.obstacles[0].clone();
    let n = parts.instances.len();
    // Every instance of the first vehicle sits on the obstacle, so a checked frame holds the overlap.
    let first = parts.instances[0].agent;
    for i in parts.instances.iter_mut().filter(|i| i.agent == first) {
        i.coords_m = obstacle.coords_m;
        i.heading_rad = obstacle.heading_rad;
    }
    parts.instances[n - 1].speed_mps = 9.0;
    parts.instances[n - 2].coords_m = glam::DVec2::new(-5.0, -5.0);
    parts.instances[n - 4].heading_rad = wrap_angle(parts.instances[n - 4].heading_rad + 3.0);
    let paths = dlp_data::ScenePaths::from_prefix(std::path::Path::new("/tmp/AUDIT"));
    let scene = Scene::from_parts(parts, paths).expect("scene");
    let r = audit_scene(&scene, &lot, &AuditLimits::default());
    assert!(!r.is_clean());
    assert!(r.obstacle_overlaps.count >= 1, "{r:#?}");
    let worst = r.obstacle_overlaps.worst.as_ref().expect("worst");
    assert_eq!(worst.tokens[1], obstacle.token.to_string());
    assert!(worst.value > 1.0);
    assert_eq!(r.speeding.count, 1);
    assert_eq!(r.off_pavement.count, 1);
    assert_eq!(r.off_pavement.worst.as_ref().map(|v| v.at_m), Some([-5.0, -5.0]));
    // The flipped heading is a jump into it and one out of it.
    assert_eq!(r.heading_jumps.count, 2);
}

/// Tracker output is smooth: with the correlated annotation noise, speeds from finite differences of the
/// coordinates agree with the speed field to a median of at most 0.2 m/s (white noise of the same size, τ = 0,
/// misses by over 0.3 m/s, as the first simulator did). Both noises have the configured standard deviation.
#[test]
fn coordinates_agree_with_the_speed_field_like_a_tracker_s() {
    let cfg = SynthConfig {
        duration_s: 120.0,
        arrivals_per_min: 12.0,
        ..SynthConfig::with_seed(5)
    };
    let lot = Lot::dlp();
    let smooth = generate_scene(&cfg, &lot, 1).expect("scene");
    let white = generate_scene(
        &SynthConfig {
            position_noise_tau_s: 0.0,
            ..cfg.clone()
        },
        &lot,
        1,
    )
    .expect("scene");
    let clean = generate_scene(
        &SynthConfig {
            position_noise_m: 0.0,
            ..cfg.clone()
        },
        &lot,
        1,
    )
    .expect("scene");
    let e_smooth = dlp_synth::fd_speed_error_median(&smooth.scene).expect("agents move");
    let e_white = dlp_synth::fd_speed_error_median(&white.scene).expect("agents move");
    assert!(e_smooth <= 0.2, "correlated noise: median {e_smooth:.3} m/s");
    assert!(e_white > 0.3, "white noise: median {e_white:.3} m/s");
    eprintln!("median |fd speed - speed|: correlated {e_smooth:.3} m/s, white {e_white:.3} m/s");
    // The noise's size per axis: the coordinates' deviation from the noise-free run's.
    let deviation = |noisy: &SynthScene| {
        let pairs: Vec<f64> = noisy
            .scene
            .instances()
            .iter()
            .zip(clean.scene.instances())
            .map(|(a, b)| a.coords_m.x - b.coords_m.x)
            .collect();
        (pairs.iter().map(|d| d * d).sum::<f64>() / pairs.len() as f64).sqrt()
    };
    for (name, s) in [("correlated", &smooth), ("white", &white)] {
        let sd = deviation(s);
        assert!((sd - cfg.position_noise_m).abs() < 0.004, "{name}: sd {sd:.4} m");
    }
}
