//! MultimodalPredictor on the fixture scene: one mode per intent, probabilities renormalised, world and body frames
//! agree, each mode's own spot painted (never another mode's or the ground truth), typed errors.

use dlp_data::token::{AgentToken, InstanceToken};
use dlp_data::{Dataset, Lot, Scene};
use glam::DVec2;
use trajectory::predictor::agent_history;
use trajectory::{IntentHypothesis, MultimodalPredictor, TrajectoryConfig, TrajectoryModel};

fn fixture() -> Dataset {
    let prefix = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001");
    let mut ds = Dataset::new();
    ds.load(prefix).expect("load");
    ds
}

/// Car 1 (parks in spot 78) at frame 50.
fn car1_at_50(scene: &Scene) -> InstanceToken {
    let car1: AgentToken = "9b1778d96e3db86af41585a94daab1b297a5920b".parse().expect("token");
    scene
        .frame_by_index(50)
        .expect("frame")
        .instances
        .iter()
        .copied()
        .find(|&i| scene.instance(i).map(|x| x.agent == car1).unwrap_or(false))
        .expect("car 1")
}

fn spot(lot: &Lot, id: u32, p: f64) -> IntentHypothesis {
    IntentHypothesis {
        position_m: lot.spots().iter().find(|s| s.id == id).expect("spot").center(),
        spot_id: Some(id),
        probability: p,
    }
}

fn close(a: &[[f32; 3]], b: &[[f32; 3]]) -> bool {
    a.iter()
        .flatten()
        .zip(b.iter().flatten())
        .all(|(x, y)| (x - y).abs() <= 1e-5)
}

#[test]
fn modes_follow_their_own_intents_in_both_frames() {
    let ds = fixture();
    let scene = &ds.scenes()[0];
    let lot = Lot::dlp();
    let inst = car1_at_50(scene);
    for paint in [false, true] {
        let cfg = TrajectoryConfig {
            paint_intent_spot: paint,
            seed: 5,
            ..TrajectoryConfig::tiny()
        };
        let (_vm, model) = TrajectoryModel::fresh(&cfg).expect("model");
        let predictor = MultimodalPredictor::new(&model, &lot).expect("predictor");
        let intents = [spot(&lot, 78, 0.6), spot(&lot, 77, 0.2), spot(&lot, 79, 0.2)];
        let modes = predictor.predict(scene, inst, &intents).expect("predict");
        assert_eq!(modes.len(), 3);
        assert!((modes.iter().map(|m| m.probability).sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((modes[0].probability - 0.6).abs() < 1e-12);
        let origin = agent_history(scene, inst, &cfg).expect("history").origin;
        for (m, i) in modes.iter().zip(&intents) {
            assert_eq!(m.intent, *i);
            assert_eq!(m.body.len(), cfg.future_steps);
            for (b, w) in m.body.iter().zip(&m.world) {
                let back = origin.ego_from_world().transform_point2(w.position_m);
                assert!((back - DVec2::new(f64::from(b[0]), f64::from(b[1]))).length() < 1e-4);
            }
        }
        // Each mode depends on its own intent only: predicted alone, a mode is the same as in the batch.
        for (k, i) in intents.iter().enumerate() {
            let alone = predictor.predict(scene, inst, &[*i]).expect("alone");
            assert!(
                close(&alone[0].body, &modes[k].body),
                "paint {paint}: mode {k} depends on the others"
            );
        }
        // Modes for different spots differ.
        assert!(!close(&modes[0].body, &modes[1].body));
        if paint {
            // Same point, another painted spot: the images (and so the prediction) change with the mode's own spot.
            let moved = IntentHypothesis {
                spot_id: Some(80),
                ..intents[0]
            };
            let other = predictor.predict(scene, inst, &[moved]).expect("other spot");
            assert!(
                !close(&other[0].body, &modes[0].body),
                "the painted spot is the mode's own"
            );
        }
    }
}

#[test]
fn bad_requests_are_typed_errors() {
    let ds = fixture();
    let scene = &ds.scenes()[0];
    let lot = Lot::dlp();
    let (_vm, model) = TrajectoryModel::fresh(&TrajectoryConfig::tiny()).expect("model");
    let predictor = MultimodalPredictor::new(&model, &lot).expect("predictor");
    let inst = car1_at_50(scene);
    assert!(predictor.predict(scene, inst, &[]).is_err());
    let nan = IntentHypothesis {
        position_m: DVec2::new(f64::NAN, 0.0),
        spot_id: None,
        probability: 0.5,
    };
    assert!(predictor.predict(scene, inst, &[nan]).is_err());
    let bad_p = IntentHypothesis {
        probability: 1.5,
        ..spot(&lot, 78, 0.5)
    };
    assert!(predictor.predict(scene, inst, &[bad_p]).is_err());
    // An agent at frame 5 has no full history.
    let early = scene.frame_by_index(5).expect("frame").instances[0];
    assert!(matches!(
        predictor.predict(scene, early, &[spot(&lot, 78, 1.0)]),
        Err(trajectory::Error::Input { .. })
    ));
}
