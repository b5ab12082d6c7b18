//! The realtime predictor on a short generated scene with tiny untrained models: what it predicts for, the shape
//! and probabilities of its output, and typed errors for bad configs.

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use dlp_data::{Lot, Scene};
use intent::{IntentConfig, IntentModel, IntentPredictor};
use realtime::{RealtimeConfig, RealtimePredictor};
use trajectory::{MultimodalPredictor, TrajectoryConfig, TrajectoryModel};

fn scene(lot: &Lot) -> anyhow::Result<Scene> {
    let cfg = dlp_synth::SynthConfig {
        duration_s: 45.0,
        arrivals_per_min: 12.0,
        ..dlp_synth::SynthConfig::with_seed(3)
    };
    Ok(dlp_synth::generate_scene(&cfg, lot, 1)?.scene)
}

fn intent_model() -> anyhow::Result<IntentModel> {
    let mut cfg = IntentConfig::preset("cpu")?;
    cfg.raster.size_px = 48;
    let vm = VarMap::new();
    let model = IntentModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    training::init::init_uniform_fan_in(&vm, 5)?;
    Ok(model)
}

#[test]
fn predicts_every_moving_vehicle_with_enough_history() -> anyhow::Result<()> {
    let lot = Lot::dlp();
    let scene = scene(&lot)?;
    let ip = IntentPredictor::new(intent_model()?, &lot)?;
    let tcfg = TrajectoryConfig::tiny();
    let (_vm, tm) = TrajectoryModel::fresh(&tcfg)?;
    let mp = MultimodalPredictor::new(&tm, &lot)?;
    let cfg = RealtimeConfig::default();
    let mut rt = RealtimePredictor::new(&ip, &mp, cfg.clone())?;
    let (mut predicted, mut skipped) = (0, 0);
    for idx in (0..scene.frame_count()).step_by(10) {
        let frame = scene.frame_by_index(idx).expect("frame").token;
        let out = rt.step(&scene, frame)?;
        // Every moving vehicle of the frame is either predicted or skipped with a reason; nothing else is.
        let f = scene.frame(frame)?;
        let mut moving = 0;
        for &inst in &f.instances {
            let i = scene.instance(inst)?;
            if scene.agent(i.agent)?.agent_type.is_vehicle() && i.speed_mps.abs() >= cfg.min_speed_mps {
                moving += 1;
            }
        }
        assert_eq!(out.agents.len() + out.skipped.len(), moving, "frame {idx}");
        for a in &out.agents {
            assert!(!a.modes.is_empty() && a.modes.len() <= cfg.modes);
            let total: f64 = a.modes.iter().map(|m| m.probability).sum();
            assert!((total - 1.0).abs() < 1e-9, "mode probabilities sum to {total}");
            let all: f64 = a.intents.intents.iter().map(|i| i.probability).sum();
            assert!((all - 1.0).abs() < 1e-6, "intent probabilities sum to {all}");
            for m in &a.modes {
                assert_eq!(m.body.len(), tcfg.future_steps);
                assert!(m.world.iter().all(|p| p.position_m.is_finite()));
            }
            // The first mode follows the most likely intent.
            assert_eq!(a.modes[0].intent.position_m, a.intents.intents[0].position_m);
        }
        for s in &out.skipped {
            assert!(!s.reason.is_empty());
        }
        predicted += out.agents.len();
        skipped += out.skipped.len();
    }
    assert!(predicted > 0, "nothing was predicted ({skipped} skipped)");
    // The short history of newly arrived vehicles is the reason some are skipped.
    assert!(skipped > 0);
    Ok(())
}

#[test]
fn bad_configs_are_typed_errors() -> anyhow::Result<()> {
    let lot = Lot::dlp();
    let ip = IntentPredictor::new(intent_model()?, &lot)?;
    let (_vm, tm) = TrajectoryModel::fresh(&TrajectoryConfig::tiny())?;
    let mp = MultimodalPredictor::new(&tm, &lot)?;
    for (cfg, field) in [
        (
            RealtimeConfig {
                modes: 0,
                ..Default::default()
            },
            "modes",
        ),
        (
            RealtimeConfig {
                min_speed_mps: f64::NAN,
                ..Default::default()
            },
            "min_speed_mps",
        ),
        (
            RealtimeConfig {
                forget_after_s: 0.0,
                ..Default::default()
            },
            "forget_after_s",
        ),
    ] {
        let err = RealtimePredictor::new(&ip, &mp, cfg)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains(field), "{err}");
    }
    Ok(())
}
