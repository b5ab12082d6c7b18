//! `train-intent` through its command line: runs, resumes and refusals.

use super::*;
use candle_core::{Device, Tensor};
use intent::IntentModel;
use std::collections::HashMap;
use std::path::Path;

fn load_run(dir: &Path) -> anyhow::Result<(IntentRunConfig, IntentModel)> {
    let t = intent::train::TrainedIntent::load(dir)?;
    Ok((t.run, t.model))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("xtask-train-intent-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Three one-minute generated scenes.
fn data(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)?;
    let cfg = dlp_synth::SynthConfig {
        duration_s: 60.0,
        ..dlp_synth::SynthConfig::with_seed(3)
    };
    for i in 1..=3 {
        let out = dlp_synth::generate_scene(&cfg, &Lot::dlp(), i)?;
        out.scene.save_json(dir.join(&out.stats.name))?;
    }
    Ok(())
}

fn tiny_args(data: &Path, out: &Path, cfg: &Path, epochs: usize) -> Args {
    Args {
        data: data.to_path_buf(),
        out: out.to_path_buf(),
        preset: "cpu".into(),
        config: Some(cfg.to_path_buf()),
        epochs,
        max_train_minutes: None,
        init_from: None,
        max_samples: Some(12),
        max_val_samples: 8,
        spot_share: Some(0.5),
        batch_size: 8,
        lr: 1e-3,
        loss: IntentLoss::Bce,
        patience: 10,
        seed: 5,
        val_fraction: 0.34,
        test_fraction: 0.0,
        workers: 1,
        device: DeviceSpec::Cpu,
        resume: false,
        restart: false,
        split: None,
        lot: None,
    }
}

/// The tensors of a run's checkpoint (model and optimizer state).
fn checkpoint(run: &Path) -> anyhow::Result<HashMap<String, Tensor>> {
    Ok(training::checkpoint::load_tensors(
        &run.join("checkpoint.safetensors"),
        &Device::Cpu,
    )?)
}

/// Asserts that runs `a` and `b` hold bit-identical checkpoints (weights and optimizer state).
fn same_checkpoints(a: &Path, b: &Path) -> anyhow::Result<()> {
    let (wa, wb) = (checkpoint(a)?, checkpoint(b)?);
    assert_eq!(wa.len(), wb.len());
    for (name, t) in &wa {
        let u = wb.get(name).ok_or_else(|| anyhow::anyhow!("{name} missing"))?;
        let f64s = |x: &Tensor| x.to_dtype(candle_core::DType::F64)?.flatten_all()?.to_vec1::<f64>();
        assert_eq!(f64s(t)?, f64s(u)?, "{name} differs");
    }
    Ok(())
}

/// A tiny model config (32 px pictures) written to `root/tiny.json`.
fn tiny_config(root: &Path) -> anyhow::Result<(IntentConfig, PathBuf)> {
    let mut cfg = IntentConfig::preset("cpu")?;
    cfg.raster.size_px = 32;
    cfg.raster.resolution_m_per_px = 1.25;
    cfg.raster.spot_window_half_px = 1;
    cfg.raster.tail_steps = 2;
    std::fs::create_dir_all(root)?;
    let path = root.join("tiny.json");
    std::fs::write(&path, serde_json::to_string(&cfg)?)?;
    Ok((cfg, path))
}

/// The log without its timing columns.
fn log_rows(run: &Path) -> anyhow::Result<Vec<String>> {
    let text = std::fs::read_to_string(run.join("log.csv"))?;
    Ok(text
        .lines()
        .map(|l| l.split(',').take(6).collect::<Vec<_>>().join(","))
        .collect())
}

#[test]
fn group_softmax_run_resumes_exactly_and_reads_its_logits_as_softmax() -> anyhow::Result<()> {
    let root = tmp("group-loss");
    let d = root.join("data");
    data(&d)?;
    let (_, cfg_path) = tiny_config(&root)?;
    let args = |out: &Path, epochs: usize| Args {
        loss: IntentLoss::GroupSoftmax,
        ..tiny_args(&d, out, &cfg_path, epochs)
    };
    layers::threads::single_threaded(|| -> anyhow::Result<()> {
        let (a, b) = (root.join("a"), root.join("b"));
        train(&args(&a, 2))?;
        train(&args(&b, 1))?;
        train(&Args {
            resume: true,
            ..args(&b, 2)
        })?;
        same_checkpoints(&a, &b)?;
        let (run, model) = load_run(&a)?;
        assert_eq!(run.train.loss, IntentLoss::GroupSoftmax);
        assert_eq!(model.config().normalisation, intent::Normalisation::Softmax);
        // The same run under BCE trains other weights.
        let c = root.join("c");
        train(&Args {
            loss: IntentLoss::Bce,
            ..args(&c, 2)
        })?;
        let w = "model/fc1.weight";
        let diff = (&checkpoint(&c)?[w] - &checkpoint(&b)?[w])?
            .abs()?
            .flatten_all()?
            .max(0)?
            .to_scalar::<f32>()?;
        assert!(diff > 0.0, "the loss changed nothing");
        assert_eq!(load_run(&c)?.1.config().normalisation, intent::Normalisation::Sigmoid);
        // The weights record their config: read under the other normalisation, they are refused.
        let path = c.join("config.json");
        let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path)?)?;
        v["model"]["normalisation"] = serde_json::json!("softmax");
        std::fs::write(&path, v.to_string())?;
        let err = match load_run(&c) {
            Ok(_) => panic!("another normalisation was accepted"),
            Err(e) => format!("{e:#}"),
        };
        assert!(err.contains("normalisation: \"sigmoid\" (weights)"), "{err}");
        Ok(())
    })?;
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
}

#[test]
fn resumed_run_equals_uninterrupted_run() -> anyhow::Result<()> {
    let root = tmp("resume");
    let d = root.join("data");
    data(&d)?;
    let (cfg, cfg_path) = tiny_config(&root)?;
    layers::threads::single_threaded(|| -> anyhow::Result<()> {
        let a = root.join("a");
        train(&tiny_args(&d, &a, &cfg_path, 2))?;
        // Interrupted before its first checkpoint (only config.json written): resumes from scratch.
        let b = root.join("b");
        train(&tiny_args(&d, &b, &cfg_path, 1))?;
        std::fs::remove_file(b.join("checkpoint.safetensors"))?;
        train(&Args {
            resume: true,
            ..tiny_args(&d, &b, &cfg_path, 1)
        })?;
        train(&Args {
            resume: true,
            ..tiny_args(&d, &b, &cfg_path, 2)
        })?;
        same_checkpoints(&a, &b)?;
        assert_eq!(log_rows(&a)?, log_rows(&b)?);
        assert_eq!(log_rows(&a)?.len(), 3);
        // The best weights were saved and the run reloads.
        assert!(b.join("model.safetensors").exists());
        let (run, _model) = load_run(&a)?;
        assert_eq!(run.model.raster, cfg.raster);
        assert!(
            run.split.train.len() == 2 && run.split.val.len() == 1,
            "{:?}",
            run.split
        );
        // A second start on the same folder without --resume is refused, and so is a resume of nothing.
        let err = train(&tiny_args(&d, &a, &cfg_path, 2)).expect_err("existing run");
        assert!(format!("{err:#}").contains("--resume"), "{err:#}");
        let err = train(&Args {
            resume: true,
            ..tiny_args(&d, &root.join("none"), &cfg_path, 2)
        })
        .expect_err("nothing to resume");
        assert!(format!("{err:#}").contains("holds no config.json"), "{err:#}");
        // A run of the old layout (schema 1: its checkpoints elsewhere) is refused, not silently restarted.
        let old = root.join("old");
        std::fs::create_dir_all(&old)?;
        let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(a.join("config.json"))?)?;
        v.as_object_mut()
            .ok_or_else(|| anyhow::anyhow!("config is not an object"))?
            .remove("schema_version");
        std::fs::write(old.join("config.json"), v.to_string())?;
        let err = train(&Args {
            resume: true,
            ..tiny_args(&d, &old, &cfg_path, 2)
        })
        .expect_err("schema 1");
        assert!(format!("{err:#}").contains("schema 1"), "{err:#}");
        // A resume that asks for another run (another seed) is refused naming the field; --restart starts the
        // run over with the new flags.
        let err = train(&Args {
            resume: true,
            seed: 9,
            ..tiny_args(&d, &b, &cfg_path, 2)
        })
        .expect_err("another seed");
        assert!(format!("{err:#}").contains("`train.seed`: stored"), "{err:#}");
        train(&Args {
            restart: true,
            seed: 9,
            ..tiny_args(&d, &b, &cfg_path, 1)
        })?;
        let (restarted, _) = load_run(&b)?;
        assert_eq!((restarted.train.seed, log_rows(&b)?.len()), (9, 2));
        Ok(())
    })?;
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
}

#[cfg(not(feature = "cuda"))]
#[test]
fn a_cuda_device_without_a_cuda_build_is_refused_before_anything_is_written() {
    let root = tmp("cuda");
    let out = root.join("run");
    let args = Args {
        device: DeviceSpec::Cuda(0),
        ..tiny_args(&root.join("data"), &out, &root.join("cfg.json"), 1)
    };
    let err = train(&args).expect_err("no CUDA in this build");
    assert!(format!("{err:#}").contains("--features cuda"), "{err:#}");
    assert!(!out.exists(), "the run folder was created");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_run_without_validation_scenes_is_refused_before_anything_is_written() -> anyhow::Result<()> {
    let root = tmp("noval");
    let d = root.join("data");
    data(&d)?;
    let (_, cfg) = tiny_config(&root)?;
    let args = Args {
        val_fraction: 0.0,
        ..tiny_args(&d, &root.join("run"), &cfg, 1)
    };
    let err = train(&args).expect_err("no validation scene");
    assert!(format!("{err:#}").contains("validation scenes"), "{err:#}");
    assert!(!root.join("run").exists());
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
}

#[test]
fn a_hand_edited_run_config_is_refused_naming_file_and_field() -> anyhow::Result<()> {
    let shipped = crate::workspace_root().join("fixtures/models/intent-table-i");
    let text = std::fs::read_to_string(shipped.join("config.json"))?;
    for (field, pointer, value) in [
        ("dt_s", "/baseline/dt_s", serde_json::json!(0.0)),
        ("horizon_steps", "/baseline/horizon_steps", serde_json::json!(0)),
        ("feature_scale", "/model/feature_scale/0", serde_json::json!(0.0)),
        ("batch_size", "/train/batch_size", serde_json::json!(0)),
        ("lr", "/train/adam/lr", serde_json::json!(-1.0)),
    ] {
        let dir = tempfile::tempdir()?;
        std::fs::copy(shipped.join("model.safetensors"), dir.path().join("model.safetensors"))?;
        let mut v: serde_json::Value = serde_json::from_str(&text)?;
        *v.pointer_mut(pointer).ok_or_else(|| anyhow::anyhow!("{pointer}"))? = value;
        std::fs::write(dir.path().join("config.json"), v.to_string())?;
        let err = match load_run(dir.path()) {
            Ok(_) => panic!("{field} edit accepted"),
            Err(e) => format!("{e:#}"),
        };
        assert!(err.contains("config.json") && err.contains(field), "{field}: {err}");
    }
    Ok(())
}

#[test]
fn the_dense_preset_trains_through_the_same_command_and_resumes_exactly() -> anyhow::Result<()> {
    let root = tmp("dense");
    let d = root.join("data");
    data(&d)?;
    let args = |out: &Path, epochs: usize| Args {
        preset: "dense-tiny".into(),
        config: None,
        batch_size: 4,
        ..tiny_args(&d, out, &root, epochs)
    };
    let (a, b) = (root.join("a"), root.join("b"));
    let summary = train(&args(&a, 2))?;
    assert_eq!(summary.epochs_done, 2);
    train(&args(&b, 1))?;
    train(&Args {
        resume: true,
        ..args(&b, 2)
    })?;
    same_checkpoints(&a, &b)?;
    let run: intent::train::DenseRunConfig = RunDir::new(&a).read_config()?;
    assert_eq!(
        (run.model.preset.as_str(), run.train.loss),
        ("dense-tiny", IntentLoss::GroupSoftmax)
    );
    assert!(a.join("curves.png").is_file() && a.join("log.csv").is_file());
    // A resume that asks for the Table I model is refused: the stored run is a dense one.
    let err = train(&Args {
        resume: true,
        preset: "cpu".into(),
        ..args(&b, 3)
    })
    .expect_err("another model kind");
    assert!(format!("{err:#}").contains("config.json"), "{err:#}");
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
}

#[test]
fn a_time_budget_ends_the_run_after_the_epoch_that_spends_it_and_a_resume_may_extend_it() -> anyhow::Result<()> {
    let root = tmp("budget");
    let d = root.join("data");
    data(&d)?;
    let (_, cfg_path) = tiny_config(&root)?;
    let out = root.join("run");
    layers::threads::single_threaded(|| -> anyhow::Result<()> {
        // A budget any epoch spends: one of the three epochs runs.
        let s = train(&Args {
            max_train_minutes: Some(1e-9),
            ..tiny_args(&d, &out, &cfg_path, 3)
        })?;
        let images = s.items_seen; // one epoch's candidate images
        assert_eq!(s.epochs_done, 1, "{s:?}");
        assert!(images > s.train_groups, "{s:?}");
        assert!(s.train_minutes > 0.0);
        let run: IntentRunConfig = RunDir::new(&out).read_config()?;
        assert_eq!(run.train.max_train_minutes, Some(1e-9), "the budget is recorded");
        // Resumed without a budget, the run goes on to its epoch cap.
        let s = train(&Args {
            resume: true,
            ..tiny_args(&d, &out, &cfg_path, 3)
        })?;
        assert_eq!((s.epochs_done, s.items_seen), (3, 3 * images), "{s:?}");
        Ok(())
    })?;
    let _ = std::fs::remove_dir_all(&root);
    Ok(())
}
