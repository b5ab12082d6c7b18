//! `cargo xtask train-trajectory --data DIR --out RUN_DIR [--preset P] [--variant full|no-intent|no-image]
//! [--epochs N] [--max-samples K] [--optimizer sgd|adam] [--resume]`: trains the trajectory model with teacher
//! forcing (wrapped L1, SGD with momentum as the paper or Adam, early stopping on the validation loss), images
//! rendered on the fly in the fixed t = 0 window, on a scene-level split of DIR (the scenes left out of training
//! and validation are the test scenes of `eval-trajectory`).
//!
//! RUN_DIR gets `config.json` (model, sample and training settings, seed, split), `model.safetensors` (the best
//! validation weights), `checkpoint/` (last epoch's weights, optimizer state and loop state, for `--resume`),
//! `log.csv`, `curves.png` and `provenance.json`. Every file is written atomically.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use candle_core::Device;
use candle_nn::VarMap;
use dlp_data::split::{SceneSplit, SplitConfig};
use dlp_data::{Lot, Scene};
use training::checkpoint::{
    load_tensors, load_tensors_checked, load_varmap, save_tensors, save_varmap, save_varmap_with_config,
};
use training::device::DeviceSpec;
use training::loader::Prefetcher;
use training::optim::{named_vars, Adam, AdamConfig, Optimizer, SgdMomentum};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use raster::Renderer;
use serde::{Deserialize, Serialize};
use trajectory::sample::{extract_samples, make_batch, Batch, Sample, SampleConfig};
use trajectory::train::{batch_loss, epoch_order, EarlyStopping, LrDecay, OptimizerKind, TrainSettings, Verdict};
use trajectory::{TrajectoryConfig, TrajectoryModel, Variant};

use crate::fsio::write_atomic;
use crate::runlog::{plot_curves, progress_bar, write_config, CsvLog};

/// Arguments of `train-trajectory`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Folder of DLP scenes (`<NAME>_scene.json`, ...), e.g. from `cargo xtask synth`.
    #[arg(long)]
    data: PathBuf,
    /// Run folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Model preset: paper, small, tiny.
    #[arg(long, default_value = "small")]
    preset: String,
    /// Which inputs the model sees: full, no-intent, no-image.
    #[arg(long, default_value = "full")]
    variant: String,
    /// Most epochs.
    #[arg(long, default_value_t = 30, value_parser = crate::cli::positive_count)]
    epochs: usize,
    /// Cap on training samples (a seeded subset); validation is capped at a quarter of it.
    #[arg(long)]
    max_samples: Option<usize>,
    /// Samples per batch.
    #[arg(long, default_value_t = 32, value_parser = crate::cli::positive_count)]
    batch: usize,
    /// Optimizer: sgd (SGD with momentum 0.9, the paper's) or adam.
    #[arg(long, default_value = "sgd")]
    optimizer: String,
    /// Learning rate (default: 0.0025 for sgd, the paper's; 0.001 for adam).
    #[arg(long)]
    lr: Option<f64>,
    /// Step decay of the learning rate: multiply it by this factor every --lr-decay-every epochs from epoch
    /// --lr-decay-from (1-based) on; 1.0 keeps it constant.
    #[arg(long, default_value_t = 1.0)]
    lr_decay_factor: f64,
    /// First epoch (1-based) with a decayed learning rate.
    #[arg(long, default_value_t = 1)]
    lr_decay_from: usize,
    /// Epochs between decay steps.
    #[arg(long, default_value_t = 1)]
    lr_decay_every: usize,
    /// Early-stopping patience, epochs.
    #[arg(long, default_value_t = 5)]
    patience: usize,
    /// Fraction of the scenes for validation (at least one scene).
    #[arg(long, default_value_t = 0.2, value_parser = crate::cli::fraction)]
    val_fraction: f64,
    /// Fraction of the scenes held out as test scenes (never loaded here).
    #[arg(long, default_value_t = 0.2, value_parser = crate::cli::fraction)]
    test_fraction: f64,
    /// Frames between the t = 0 instants of consecutive samples of one agent.
    #[arg(long, default_value_t = 25, value_parser = crate::cli::positive_count)]
    every_frames: usize,
    /// Stop after the first epoch that ends past this many minutes of training (checkpointed; `--resume` goes on).
    #[arg(long)]
    max_minutes: Option<f64>,
    /// Seed of the split, the weights and the sample order.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Feed the decoder the history poses before z(0) (see `TrajectoryConfig::decoder_history_prefix`).
    #[arg(long)]
    decoder_history_prefix: bool,
    /// Device to train on: cpu, cuda or cuda:N (CUDA needs a build with `--features cuda`). Not part of the
    /// run's config: a run may be resumed on another device.
    #[arg(long, default_value = "cpu")]
    device: DeviceSpec,
    /// Continue the run in RUN_DIR from its last checkpoint (its config.json wins over these flags, except
    /// --epochs and --max-minutes).
    #[arg(long)]
    resume: bool,
}

/// Everything a run was made with (`config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct RunConfig {
    /// The model.
    pub(crate) model: TrajectoryConfig,
    /// Which samples.
    pub(crate) samples: SampleConfig,
    /// Optimisation.
    pub(crate) train: TrainSettings,
    /// Cap on training samples.
    pub(crate) max_samples: Option<usize>,
    /// The data folder.
    pub(crate) data: PathBuf,
    /// How the scenes were split (absent in runs made before the shared split existed).
    #[serde(default)]
    pub(crate) split_config: Option<SplitConfig>,
    /// The scene split.
    pub(crate) split: SceneSplit,
}

/// The loop state saved with each checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct LoopState {
    /// Epochs completed.
    epochs_done: usize,
    early: EarlyStopping,
    stopped: bool,
    /// Training seconds so far.
    train_s: f64,
    /// Training samples processed so far.
    samples_seen: usize,
}

/// Columns of `log.csv`.
const LOG_COLUMNS: [&str; 5] = ["epoch", "train_loss", "val_loss", "samples_per_s", "elapsed_s"];

/// The scene prefixes (`DIR/<NAME>`) of a data folder, sorted by name.
pub(crate) fn scene_prefixes(dir: &Path) -> anyhow::Result<Vec<(String, PathBuf)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let path = entry.with_context(|| format!("listing {}", dir.display()))?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        if let Some(stem) = name.strip_suffix("_scene.json") {
            out.push((stem.to_owned(), dir.join(stem)));
        }
    }
    out.sort();
    if out.is_empty() {
        bail!("no *_scene.json files in {}", dir.display());
    }
    Ok(out)
}

/// Loads the named scenes of `dir`, in the given order.
pub(crate) fn load_scenes(dir: &Path, names: &[String]) -> anyhow::Result<Vec<Scene>> {
    names
        .iter()
        .map(|n| {
            let prefix = dir.join(n);
            Scene::load_json(&prefix).with_context(|| format!("loading {}", prefix.display()))
        })
        .collect()
}

/// Samples of `scenes` (indices into that slice), capped at `cap` by a seeded subset (kept in extraction order).
pub(crate) fn samples_of(
    scenes: &[Scene],
    lot: &Lot,
    cfg: &TrajectoryConfig,
    sc: &SampleConfig,
    cap: Option<usize>,
    seed: u64,
) -> anyhow::Result<Vec<Sample>> {
    let mut all = Vec::new();
    for (i, s) in scenes.iter().enumerate() {
        all.extend(extract_samples(s, i, lot, cfg, sc)?);
    }
    if let Some(cap) = cap.filter(|&c| c < all.len()) {
        let mut idx: Vec<usize> = (0..all.len()).collect();
        idx.shuffle(&mut rand_pcg::Pcg64Mcg::seed_from_u64(seed));
        idx.truncate(cap);
        idx.sort_unstable();
        all = idx.into_iter().map(|i| all[i].clone()).collect();
    }
    Ok(all)
}

/// Loads a trained model from a run or model folder (`config.json` with a `model` field or a bare model config,
/// and `model.safetensors`).
pub(crate) fn load_model(dir: &Path) -> anyhow::Result<(TrajectoryConfig, Option<RunConfig>, VarMap, TrajectoryModel)> {
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let (cfg, run) = if value.get("model").is_some() {
        let run: RunConfig = serde_json::from_value(value).with_context(|| format!("parsing {}", path.display()))?;
        run.samples.validate().with_context(|| format!("{}", path.display()))?;
        (run.model.clone(), Some(run))
    } else {
        let cfg: TrajectoryConfig =
            serde_json::from_value(value).with_context(|| format!("parsing {}", path.display()))?;
        (cfg, None)
    };
    cfg.validate().with_context(|| format!("{}", path.display()))?;
    let weights = load_tensors_checked(&dir.join("model.safetensors"), &Device::Cpu, &cfg)?;
    let (varmap, model) = TrajectoryModel::from_weights(&cfg, &weights)
        .with_context(|| format!("loading the weights of {}", dir.display()))?;
    Ok((cfg, run, varmap, model))
}

pub(crate) fn git_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(crate::workspace_root())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".into())
}

/// The data a batch-producing worker needs (owned: the loader's workers outlive any borrow).
struct BatchSource {
    cfg: TrajectoryConfig,
    lot: Lot,
    scenes: Vec<Scene>,
    samples: Vec<Sample>,
}

impl BatchSource {
    /// The batch of samples `idx` (images rendered on the fly when the model uses them).
    fn batch(&self, idx: &[usize]) -> anyhow::Result<Batch> {
        let renderer = if self.cfg.uses_images() {
            Some(Renderer::new(&self.lot, self.cfg.raster_config())?)
        } else {
            None
        };
        let scenes: Vec<&Scene> = self.scenes.iter().collect();
        let refs: Vec<&Sample> = idx.iter().map(|&i| &self.samples[i]).collect();
        Ok(make_batch(&self.cfg, renderer.as_ref(), &scenes, &refs, &Device::Cpu)?)
    }

    /// The batches of `order` in chunks of `batch_size`, produced one worker ahead of the consumer.
    fn loader(self: &Arc<Self>, order: Vec<usize>, batch_size: usize) -> Prefetcher<anyhow::Result<Batch>> {
        let n = order.len().div_ceil(batch_size);
        let src = Arc::clone(self);
        Prefetcher::new(n, 1, 2, move |bi| {
            let end = ((bi + 1) * batch_size).min(order.len());
            src.batch(&order[bi * batch_size..end])
        })
    }
}

/// Mean teacher-forced loss over all samples of `src` (inference mode), weighted by batch size.
fn mean_loss(
    model: &TrajectoryModel,
    src: &Arc<BatchSource>,
    batch_size: usize,
    device: &Device,
) -> anyhow::Result<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for batch in src.loader((0..src.samples.len()).collect(), batch_size) {
        let batch = batch?.to_device(device)?;
        let b = batch.future.dim(0)?;
        sum += f64::from(batch_loss(model, &batch, false)?.to_scalar::<f32>()?) * b as f64;
        n += b;
    }
    Ok(sum / n.max(1) as f64)
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    // Before anything is written: a device this build or machine cannot open stops the run here.
    let device = args.device.open()?;
    let out = &args.out;
    // The code that trains: HEAD when the run starts (HEAD may move while a long run goes on).
    let commit = git_commit();
    let config_path = out.join("config.json");
    let run_cfg: RunConfig = if args.resume {
        let text =
            std::fs::read_to_string(&config_path).with_context(|| format!("reading {}", config_path.display()))?;
        let mut c: RunConfig =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", config_path.display()))?;
        c.train.max_epochs = args.epochs;
        c
    } else {
        if out.join("checkpoint").exists() {
            bail!(
                "{} already holds a run: pass --resume to continue it, or choose another --out",
                out.display()
            );
        }
        let variant = Variant::parse(&args.variant)
            .with_context(|| format!("unknown variant {:?} (full, no-intent, no-image)", args.variant))?;
        let preset = TrajectoryConfig::preset(&args.preset)
            .with_context(|| format!("unknown preset {:?} ({:?})", args.preset, TrajectoryConfig::PRESETS))?;
        let model = TrajectoryConfig {
            seed: args.seed,
            decoder_history_prefix: args.decoder_history_prefix,
            ..preset.with_variant(variant)
        };
        let optimizer = OptimizerKind::parse(&args.optimizer)?;
        let names: Vec<String> = scene_prefixes(&args.data)?.into_iter().map(|(n, _)| n).collect();
        let split_config = SplitConfig {
            val_fraction: args.val_fraction,
            test_fraction: args.test_fraction,
            seed: args.seed,
        };
        let split = SceneSplit::new(&names, &split_config);
        if split.train.is_empty() || split.val.is_empty() {
            bail!("{} scenes give no training or no validation scene", names.len());
        }
        RunConfig {
            samples: SampleConfig {
                every_frames: args.every_frames,
                sensing_limit_m: model.raster_config().sensing_limit_m(),
                ..SampleConfig::default()
            },
            model,
            train: TrainSettings {
                optimizer,
                learning_rate: args.lr.unwrap_or(match optimizer {
                    OptimizerKind::Sgd => TrainSettings::default().learning_rate,
                    OptimizerKind::Adam => AdamConfig::default().lr,
                }),
                batch_size: args.batch,
                max_epochs: args.epochs,
                patience: args.patience,
                seed: args.seed,
                lr_decay: LrDecay {
                    factor: args.lr_decay_factor,
                    from_epoch: args.lr_decay_from.saturating_sub(1),
                    every_epochs: args.lr_decay_every,
                },
                ..TrainSettings::default()
            },
            max_samples: args.max_samples,
            data: args.data.clone(),
            split_config: Some(split_config),
            split,
        }
    };
    run_cfg.model.validate()?;
    run_cfg.samples.validate()?;
    run_cfg.train.validate()?;
    write_config(out, &run_cfg)?;
    let cfg = &run_cfg.model;
    let ts = &run_cfg.train;

    let lot = Lot::dlp();
    let t_load = Instant::now();
    let train_scenes = load_scenes(&run_cfg.data, &run_cfg.split.train)?;
    let val_scenes = load_scenes(&run_cfg.data, &run_cfg.split.val)?;
    let train = samples_of(&train_scenes, &lot, cfg, &run_cfg.samples, run_cfg.max_samples, ts.seed)?;
    let val_cap = run_cfg.max_samples.map(|m| (m / 4).max(1));
    let val = samples_of(&val_scenes, &lot, cfg, &run_cfg.samples, val_cap, ts.seed ^ 1)?;
    if train.is_empty() || val.is_empty() {
        bail!("no training ({}) or validation ({}) samples", train.len(), val.len());
    }
    eprintln!(
        "train-trajectory {} {}: {} train samples ({} scenes), {} val samples ({} scenes), {} test scenes held out; \
         loaded in {:.1} s",
        args.preset,
        cfg.variant.as_str(),
        train.len(),
        train_scenes.len(),
        val.len(),
        val_scenes.len(),
        run_cfg.split.test.len(),
        t_load.elapsed().as_secs_f64()
    );
    let (n_train, n_val) = (train.len(), val.len());
    let train_src = Arc::new(BatchSource {
        cfg: cfg.clone(),
        lot: lot.clone(),
        scenes: train_scenes,
        samples: train,
    });
    let val_src = Arc::new(BatchSource {
        cfg: cfg.clone(),
        lot,
        scenes: val_scenes,
        samples: val,
    });

    let (varmap, model) = TrajectoryModel::fresh_on(cfg, &device)?;
    let mut opt: Box<dyn Optimizer> = match ts.optimizer {
        OptimizerKind::Sgd => Box::new(SgdMomentum::new(named_vars(&varmap), ts.learning_rate, ts.momentum)),
        OptimizerKind::Adam => Box::new(Adam::new(
            named_vars(&varmap),
            AdamConfig {
                lr: ts.learning_rate,
                ..AdamConfig::default()
            },
        )?),
    };
    let ckpt = out.join("checkpoint");
    let log_path = out.join("log.csv");
    let mut state = LoopState {
        epochs_done: 0,
        early: EarlyStopping::new(ts.patience),
        stopped: false,
        train_s: 0.0,
        samples_seen: 0,
    };
    let mut log = CsvLog::new(&log_path, &LOG_COLUMNS);
    if args.resume {
        load_varmap(&varmap, &ckpt.join("model.safetensors"))?;
        opt.load_state(&load_tensors(&ckpt.join("optimizer.safetensors"), &Device::Cpu)?)?;
        let p = ckpt.join("state.json");
        state = serde_json::from_str(&std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?)
            .with_context(|| format!("parsing {}", p.display()))?;
        log = CsvLog::load(&log_path, &LOG_COLUMNS)?;
        // Rows of an epoch that finished after the last checkpoint are dropped (that epoch is re-run).
        log.truncate(state.epochs_done)?;
        eprintln!("resuming after epoch {}", state.epochs_done);
    }
    let started = Instant::now();
    let budget_s = args.max_minutes.map(|m| m * 60.0);
    while !state.stopped && state.epochs_done < ts.max_epochs {
        let epoch = state.epochs_done;
        opt.set_learning_rate(ts.lr_decay.rate(ts.learning_rate, epoch));
        let order = epoch_order(n_train, ts.seed, epoch);
        let n_batches = order.len().div_ceil(ts.batch_size);
        let bar = progress_bar(n_batches as u64, &format!("epoch {}", epoch + 1));
        let t0 = Instant::now();
        let (mut sum, mut n) = (0.0, 0usize);
        for batch in train_src.loader(order, ts.batch_size) {
            let batch = batch?.to_device(&device)?;
            let b = batch.future.dim(0)?;
            let loss = batch_loss(&model, &batch, true)?;
            opt.step(&loss.backward()?)?;
            sum += f64::from(loss.to_scalar::<f32>()?) * b as f64;
            n += b;
            bar.set_message(format!("loss {:.4}", sum / n as f64));
            bar.inc(1);
        }
        bar.finish_and_clear();
        let epoch_s = t0.elapsed().as_secs_f64();
        state.train_s += epoch_s;
        state.samples_seen += n;
        let val_loss = mean_loss(&model, &val_src, ts.batch_size, &device)?;
        let train_loss = sum / n.max(1) as f64;
        let rate = n as f64 / epoch_s.max(1e-9);
        eprintln!(
            "epoch {:>3}: train {train_loss:.4}  val {val_loss:.4}  {rate:.1} samples/s  {epoch_s:.0} s",
            epoch + 1
        );
        log.push(vec![(epoch + 1) as f64, train_loss, val_loss, rate, state.train_s])?;
        state.epochs_done += 1;
        match state.early.update(epoch, val_loss) {
            Verdict::Improved => save_varmap_with_config(&varmap, cfg, &out.join("model.safetensors"))?,
            Verdict::Wait => {}
            Verdict::Stop => state.stopped = true,
        }
        save_varmap(&varmap, &ckpt.join("model.safetensors"))?;
        save_tensors(&opt.state_tensors()?, &ckpt.join("optimizer.safetensors"))?;
        write_atomic(
            &ckpt.join("state.json"),
            serde_json::to_string_pretty(&state)?.as_bytes(),
        )?;
        plot_curves(
            &out.join("curves.png"),
            &format!("trajectory {} {}: L1 loss", args.preset, cfg.variant.as_str()),
            "epoch",
            &[
                ("train", log.series("train_loss")?),
                ("validation", log.series("val_loss")?),
            ],
        )?;
        if budget_s.is_some_and(|b| started.elapsed().as_secs_f64() >= b) {
            eprintln!("stopping: --max-minutes reached (continue with --resume)");
            break;
        }
    }
    let provenance = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "commit": commit,
        "seed": ts.seed,
        "preset": args.preset,
        "variant": cfg.variant.as_str(),
        "data": run_cfg.data,
        "split": run_cfg.split,
        "train_samples": n_train,
        "val_samples": n_val,
        "epochs": state.epochs_done,
        "stopped_early": state.stopped,
        "best_epoch": state.early.best_epoch + 1,
        "best_val_loss": state.early.best,
        "train_seconds": state.train_s,
        "train_samples_per_s": state.samples_seen as f64 / state.train_s.max(1e-9),
        "threads": rayon::current_num_threads(),
        "device": args.device.to_string(),
    });
    write_atomic(
        &out.join("provenance.json"),
        serde_json::to_string_pretty(&provenance)?.as_bytes(),
    )?;
    println!("{}", serde_json::to_string(&provenance)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A data folder with two copies of the bundled fixture scene (one trains, one validates).
    fn data_dir() -> tempfile::TempDir {
        let dir = tempfile::tempdir().expect("tempdir");
        let src = crate::workspace_root().join("fixtures/scenes");
        for copy in ["FIXA", "FIXB"] {
            for part in ["scene", "frames", "agents", "instances", "obstacles"] {
                std::fs::copy(
                    src.join(format!("FIX_0001_{part}.json")),
                    dir.path().join(format!("{copy}_{part}.json")),
                )
                .expect("copy");
            }
        }
        dir
    }

    fn args(data: &Path, out: &Path, epochs: usize, resume: bool) -> Args {
        Args {
            optimizer: "sgd".into(),
            data: data.to_path_buf(),
            out: out.to_path_buf(),
            preset: "tiny".into(),
            variant: "full".into(),
            epochs,
            max_samples: Some(12),
            batch: 4,
            lr: Some(0.01),
            lr_decay_factor: 1.0,
            lr_decay_from: 1,
            lr_decay_every: 1,
            patience: 10,
            val_fraction: 0.5,
            test_fraction: 0.0,
            every_frames: 5,
            max_minutes: None,
            seed: 3,
            decoder_history_prefix: false,
            device: DeviceSpec::Cpu,
            resume,
        }
    }

    fn weights_of(dir: &Path) -> Vec<(String, Vec<f32>)> {
        let t = load_tensors(&dir.join("checkpoint/model.safetensors"), &Device::Cpu).expect("read");
        let mut v: Vec<(String, Vec<f32>)> = t
            .iter()
            .map(|(k, x)| (k.clone(), x.flatten_all().and_then(|f| f.to_vec1()).expect("vec")))
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// Trains 3 epochs straight and 1 + 2 resumed epochs on the fixture data, both with `optimizer` (learning
    /// rate: the optimizer's default when `lr` is `None`), checks that they end identical, and returns the data
    /// folder, the output folder and the resumed run's folder.
    fn resumed_run(optimizer: &str, lr: Option<f64>) -> (tempfile::TempDir, tempfile::TempDir, PathBuf) {
        let data_dir = data_dir();
        let out = tempfile::tempdir().expect("out");
        let (data, straight, split) = (data_dir.path(), out.path().join("straight"), out.path().join("split"));
        let with = |out: &Path, epochs: usize, resume: bool| Args {
            optimizer: optimizer.into(),
            lr,
            // A decay step between the first epoch and the resumed ones: the resumed run must follow it too.
            lr_decay_factor: 0.5,
            lr_decay_from: 2,
            ..args(data, out, epochs, resume)
        };
        run(&with(&straight, 3, false)).expect("straight run");
        run(&with(&split, 1, false)).expect("first epoch");
        // A second run into the same folder without --resume is refused.
        assert!(run(&with(&split, 1, false)).is_err());
        run(&with(&split, 3, true)).expect("resumed");
        let (a, b) = (weights_of(&straight), weights_of(&split));
        assert_eq!(a.len(), b.len());
        for ((na, wa), (nb, wb)) in a.iter().zip(&b) {
            assert_eq!(na, nb);
            assert_eq!(wa, wb, "{na} differs after resuming");
        }
        let log_a = std::fs::read_to_string(straight.join("log.csv")).expect("log");
        let log_b = std::fs::read_to_string(split.join("log.csv")).expect("log");
        let losses = |s: &str| {
            s.lines()
                .map(|l| l.split(',').take(3).collect::<Vec<_>>().join(","))
                .collect::<Vec<_>>()
        };
        assert_eq!(losses(&log_a), losses(&log_b));
        assert_eq!(log_a.lines().count(), 4, "header + 3 epochs");
        (data_dir, out, split)
    }

    #[test]
    fn resumed_training_equals_an_uninterrupted_run() {
        let (_data, _out, split) = resumed_run("sgd", Some(0.01));
        for f in ["model.safetensors", "config.json", "curves.png", "provenance.json"] {
            assert!(split.join(f).exists(), "{f}");
        }
        // The run's weights load back into a model.
        let (cfg, run_cfg, _vm, _model) = load_model(&split).expect("load");
        assert_eq!(
            cfg,
            TrajectoryConfig {
                seed: 3,
                ..TrajectoryConfig::tiny()
            }
        );
        let split_cfg = run_cfg.expect("run config").split;
        assert_eq!(
            (split_cfg.train.len(), split_cfg.val.len(), split_cfg.test.len()),
            (1, 1, 0)
        );
    }

    #[test]
    fn adam_runs_resume_exactly_and_record_their_optimizer() {
        let (data, out, split) = resumed_run("adam", None);
        let (_, run_cfg, _, _) = load_model(&split).expect("load");
        let train = run_cfg.expect("run config").train;
        assert_eq!(train.optimizer, OptimizerKind::Adam);
        assert_eq!(train.learning_rate, AdamConfig::default().lr);
        // An unknown optimizer is refused before anything is written.
        let bad = out.path().join("bad");
        let err = run(&Args {
            optimizer: "rmsprop".into(),
            ..args(data.path(), &bad, 1, false)
        })
        .expect_err("unknown optimizer");
        assert!(format!("{err:#}").contains("rmsprop"), "{err:#}");
        assert!(!bad.join("config.json").exists());
    }

    #[test]
    fn weights_refuse_a_config_they_were_not_trained_with() {
        let data = data_dir();
        let out = tempfile::tempdir().expect("out");
        let dir = out.path().join("run");
        run(&args(data.path(), &dir, 1, false)).expect("train");
        load_model(&dir).expect("its own config loads");
        // Valid, same tensor shapes, another meaning: the recorded config says so.
        let path = dir.join("config.json");
        let text = std::fs::read_to_string(&path).expect("config");
        let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
        let steps = v["model"]["future_steps"].as_u64().expect("future_steps");
        v["model"]["future_steps"] = serde_json::json!(steps * 3);
        std::fs::write(&path, v.to_string()).expect("write");
        let err = match load_model(&dir) {
            Ok(_) => panic!("a config with another horizon was accepted"),
            Err(e) => format!("{e:#}"),
        };
        assert!(
            err.contains("model.safetensors") && err.contains(&format!("future_steps: {steps} (weights)")),
            "{err}"
        );
    }

    #[test]
    fn a_model_folder_with_an_invalid_config_names_its_config_file() {
        let shipped = crate::workspace_root().join("fixtures/models/trajectory-full");
        let dir = tempfile::tempdir().expect("dir");
        std::fs::copy(shipped.join("model.safetensors"), dir.path().join("model.safetensors")).expect("copy");
        let text = std::fs::read_to_string(shipped.join("config.json")).expect("config");
        let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
        let model = if v.get("model").is_some() {
            &mut v["model"]
        } else {
            &mut v
        };
        model["conv"]["blocks"][0]["kernel"] = serde_json::json!(0);
        std::fs::write(dir.path().join("config.json"), v.to_string()).expect("write");
        let err = match load_model(dir.path()) {
            Ok(_) => panic!("a zero kernel was accepted"),
            Err(e) => format!("{e:#}"),
        };
        assert!(err.contains("config.json") && err.contains("kernel"), "{err}");
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_cuda_device_without_a_cuda_build_is_refused_before_anything_is_written() {
        let data = data_dir();
        let out = tempfile::tempdir().expect("out");
        let dir = out.path().join("run");
        let err = run(&Args {
            device: DeviceSpec::Cuda(0),
            ..args(data.path(), &dir, 1, false)
        })
        .expect_err("no CUDA in this build");
        assert!(format!("{err:#}").contains("--features cuda"), "{err:#}");
        assert!(!dir.join("config.json").exists());
    }

    #[test]
    fn the_learning_rate_decays_from_its_epoch() {
        let data = data_dir();
        let out = tempfile::tempdir().expect("out");
        let (constant, decayed) = (out.path().join("constant"), out.path().join("decayed"));
        run(&args(data.path(), &constant, 2, false)).expect("constant rate");
        run(&Args {
            lr_decay_factor: 0.1,
            lr_decay_from: 2,
            ..args(data.path(), &decayed, 2, false)
        })
        .expect("decayed rate");
        let first_epoch = |dir: &Path| {
            let log = std::fs::read_to_string(dir.join("log.csv")).expect("log");
            log.lines()
                .nth(1)
                .expect("epoch 1")
                .split(',')
                .take(3)
                .collect::<Vec<_>>()
                .join(",")
        };
        // Epoch 1 runs at the base rate in both; epoch 2 at a tenth of it in one of them.
        assert_eq!(first_epoch(&constant), first_epoch(&decayed));
        assert_ne!(weights_of(&constant), weights_of(&decayed));
    }
}
