//! `cargo xtask train-intent --data DIR --out RUN_DIR [--preset P] [--loss L] [--epochs N] [--resume] ...`:
//! trains the intent CNN on the scenes of a folder ([`intent::train`]).
//!
//! Scenes are split by scene name (recorded in `config.json`); groups are every incoming vehicle on the 0.4 s
//! grid; Adam (lr 1e-3); after each epoch the validation groups are ranked and early stopping watches top-1. The
//! run folder ([`training::run_dir::RunDir`]) holds `config.json`, `model.safetensors` (the best epoch's
//! weights), `checkpoint.safetensors` (the last epoch: weights, optimizer state and loop state in one file),
//! `log.csv` and `curves.png`. Every random draw comes from `--seed` and the epoch number, so `--resume`
//! continues an interrupted run exactly.

use std::path::PathBuf;

use anyhow::{bail, Context};
use dlp_data::split::{SceneSplit, SplitConfig};
use dlp_data::{Dataset, LoadOptions, Lot};
use intent::train::{IntentLoss, IntentRunConfig, TrainSettings, TrainSummary};
use intent::IntentConfig;
use training::device::DeviceSpec;
use training::optim::AdamConfig;
use training::run_dir::RunDir;

/// Arguments of `train-intent`.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct Args {
    /// Folder of DLP scenes (`<NAME>_scene.json`, ...), e.g. from `cargo xtask synth`.
    #[arg(long)]
    pub(crate) data: PathBuf,
    /// Run folder (created).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Model preset: paper, reference or cpu.
    #[arg(long, default_value = "cpu", value_parser = crate::cli::intent_preset)]
    pub(crate) preset: String,
    /// An `IntentConfig` JSON file used instead of the preset.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Maximum number of epochs.
    #[arg(long, default_value_t = 30, value_parser = crate::cli::positive_count)]
    pub(crate) epochs: usize,
    /// At most this many training groups (a seeded random subset).
    #[arg(long, value_parser = crate::cli::positive_count)]
    pub(crate) max_samples: Option<usize>,
    /// At most this many validation groups (a seeded random subset).
    #[arg(long, default_value_t = 1500, value_parser = crate::cli::positive_count)]
    pub(crate) max_val_samples: usize,
    /// With `--max-samples`, the share of the training groups drawn from groups labelled with a spot (as far as
    /// there are): rebalances the data when most groups are "bypass" (validation and test keep their natural mix).
    #[arg(long, value_parser = crate::cli::share)]
    pub(crate) spot_share: Option<f64>,
    /// Batch size (candidate images; at least 2, for batch norm).
    #[arg(long, default_value_t = 32, value_parser = crate::cli::batch_size)]
    pub(crate) batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3, value_parser = crate::cli::positive_finite)]
    pub(crate) lr: f64,
    /// Loss: `bce` (the paper's: each candidate image alone, batches of shuffled images) or `group-softmax`
    /// (listwise: softmax cross-entropy over each group's candidates, batches of whole groups).
    #[arg(long, default_value = "bce")]
    pub(crate) loss: IntentLoss,
    /// Stop after this many epochs without a better validation top-1.
    #[arg(long, default_value_t = 5, value_parser = crate::cli::positive_count)]
    pub(crate) patience: usize,
    /// Seed of the split, the shuffles, dropout and initialisation.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Share of scenes for validation.
    #[arg(long, default_value_t = 0.2, value_parser = crate::cli::fraction)]
    pub(crate) val_fraction: f64,
    /// Share of scenes held out for testing.
    #[arg(long, default_value_t = 0.2, value_parser = crate::cli::fraction)]
    pub(crate) test_fraction: f64,
    /// Image-rendering worker threads.
    #[arg(long, default_value_t = 1, value_parser = crate::cli::positive_count)]
    pub(crate) workers: usize,
    /// Device to train on: cpu, cuda or cuda:N (CUDA needs a build with `--features cuda`). Not part of the
    /// run's config: a run may be resumed on another device. Images are rendered on the CPU either way.
    #[arg(long, default_value = "cpu")]
    pub(crate) device: DeviceSpec,
    /// Continue the run in `--out` (its config.json wins over the other flags, except `--epochs`).
    #[arg(long)]
    pub(crate) resume: bool,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let summary = train(args)?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// The run config of a new run from the flags (nothing is written).
fn new_run(args: &Args, names: &[String]) -> anyhow::Result<IntentRunConfig> {
    let model: IntentConfig = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?
        }
        None => IntentConfig::preset(&args.preset)?,
    };
    let split_config = SplitConfig {
        val_fraction: args.val_fraction,
        test_fraction: args.test_fraction,
        seed: args.seed,
    };
    let train = TrainSettings {
        epochs: args.epochs,
        max_samples: args.max_samples,
        max_val_samples: args.max_val_samples,
        spot_share: args.spot_share,
        batch_size: args.batch_size,
        loss: args.loss,
        adam: AdamConfig {
            lr: args.lr,
            ..AdamConfig::default()
        },
        patience: args.patience,
        seed: args.seed,
    };
    let split = SceneSplit::new(names, &split_config);
    Ok(IntentRunConfig::new(
        model,
        split_config,
        split,
        train,
        args.data.display().to_string(),
    ))
}

/// Trains; returns the summary.
pub(crate) fn train(args: &Args) -> anyhow::Result<TrainSummary> {
    // Every refusal before anything is written: the device, the folder's state, the config, the split.
    let device = args.device.open()?;
    let run_dir = RunDir::new(&args.out);
    let names = dlp_data::scene_names(&args.data)?;
    let mut run = if args.resume {
        run_dir.check_schema(true)?;
        let mut run: IntentRunConfig = run_dir.read_config()?;
        run.train.epochs = args.epochs;
        run
    } else {
        run_dir.check_new()?;
        new_run(args, &names)?
    };
    run.validate()
        .with_context(|| format!("{}", run_dir.config_path().display()))?;
    if run.split.train.is_empty() {
        bail!("no training scenes: {} scenes in {}", names.len(), args.data.display());
    }
    if run.split.val.is_empty() {
        bail!(
            "no validation scenes among the {} of {}: early stopping and the best epoch need them (more scenes, or \
             a larger --val-fraction)",
            names.len(),
            args.data.display()
        );
    }
    let wanted: Vec<String> = run.split.train.iter().chain(&run.split.val).cloned().collect();
    let scenes = Dataset::load_named(&args.data, &wanted, &LoadOptions::default())?;
    let lot: &'static Lot = Box::leak(Box::new(Lot::dlp()));
    let curves = run_dir.file("curves.png");
    let summary = intent::train::train(
        &run_dir,
        &mut run,
        intent::train::TrainingData {
            scenes: scenes.into_scenes(),
            lot,
            workers: args.workers,
        },
        &device,
        args.resume,
        |log| {
            let png = report::chart::line_chart(
                "intent training",
                "epoch",
                &[
                    ("train loss", log.series("train_loss")?),
                    ("val top-1", log.series("val_top1")?),
                    ("val top-3", log.series("val_top3")?),
                ],
            )?;
            crate::write_file(&curves, &png).map_err(|e| format!("{e:#}").into())
        },
    )?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};
    use intent::IntentModel;
    use std::collections::HashMap;
    use std::path::Path;

    fn load_run(dir: &Path) -> anyhow::Result<(IntentRunConfig, IntentModel)> {
        Ok(intent::train::load_run(&RunDir::new(dir))?)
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
        let shipped = crate::workspace_root().join("fixtures/models/intent");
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
}
