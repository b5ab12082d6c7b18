//! `cargo xtask train-intent --data DIR --out RUN_DIR [--preset P] [--loss L] [--epochs N] [--resume] ...`:
//! trains an intent model on the scenes of a folder: Table I ([`intent::train`]) or, with `--preset dense` (or a
//! `DenseConfig` as `--config`), the dense model ([`intent::dense::train_dense`]) into the same run folder.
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
    /// Model preset: Table I's paper, reference or cpu, or the dense model's dense (or dense-tiny).
    #[arg(long, default_value = "cpu", value_parser = crate::cli::intent_preset)]
    pub(crate) preset: String,
    /// An `IntentConfig` JSON file used instead of the preset.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Maximum number of epochs.
    #[arg(long, default_value_t = 30, value_parser = crate::cli::positive_count)]
    pub(crate) epochs: usize,
    /// A training-time budget in minutes (validation excluded): no epoch starts once it is spent (the last one
    /// may overrun it). May change on `--resume`, like `--epochs`.
    #[arg(long, value_parser = crate::cli::positive_finite)]
    pub(crate) max_train_minutes: Option<f64>,
    /// Warm start: a run folder whose best weights initialise every variable of the same name (for the dense
    /// model, a `dense-scalars` run's heads); recorded in the run.
    #[arg(long, value_name = "RUN")]
    pub(crate) init_from: Option<PathBuf>,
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
    /// Continue the run in `--out` from its last checkpoint. The other flags must ask for the run that is there
    /// (a difference is refused, naming each field), except `--epochs`, `--max-train-minutes`, `--workers`
    /// and `--device`.
    #[arg(long, conflicts_with = "restart")]
    pub(crate) resume: bool,
    /// Explicit split: `paper` (train DJI_0012-DJI_0016, validate DJI_0017, test DJI_0021) or a manifest file
    /// (`{"train": [...], "val": [...], "test": [...]}`); recorded in the run. Without it, `--val-fraction` and
    /// `--test-fraction` split the folder's scenes.
    #[arg(long, value_name = "FILE|paper", value_parser = crate::cli::split_source)]
    pub(crate) split: Option<dlp_data::split_manifest::SplitSource>,
    /// Lot file in the `parking_map.yml` format (default: the bundled DLP lot); recorded in the run.
    #[arg(long, value_name = "FILE")]
    pub(crate) lot: Option<PathBuf>,
    /// Start the run in `--out` over: its config, checkpoint, best weights and log are removed first.
    #[arg(long)]
    pub(crate) restart: bool,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let summary = train(args)?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// The `--config` file's text, if one is given.
fn config_text(args: &Args) -> anyhow::Result<Option<String>> {
    args.config
        .as_ref()
        .map(|p| std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display())))
        .transpose()
}

/// The run config of a new run from the flags (nothing is written).
fn new_run<M: CliModel>(args: &Args, names: &[String]) -> anyhow::Result<IntentRunConfig<M>> {
    let model: M = match (&args.config, config_text(args)?) {
        (Some(p), Some(text)) => serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?,
        _ => M::preset(&args.preset)?,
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
        max_train_minutes: args.max_train_minutes,
        init_from: args.init_from.as_ref().map(|p| p.display().to_string()),
    };
    let split = match &args.split {
        Some(source) => source.split_of(&args.data)?,
        None => SceneSplit::new(names, &split_config).with_identities(&args.data)?,
    };
    let mut run = M::new_run(model, split_config, split, train, args.data.display().to_string());
    run.split_source = args.split.clone();
    run.lot = args.lot.clone();
    Ok(run)
}

/// Trains the model the preset or `--config` asks for; returns the summary.
pub(crate) fn train(args: &Args) -> anyhow::Result<TrainSummary> {
    // An unreadable --config is reported by the run itself, after the device check.
    if kind::is_dense(&args.preset, config_text(args).ok().flatten().as_deref()) {
        train_model::<intent::dense::DenseConfig>(args)
    } else {
        train_model::<IntentConfig>(args)
    }
}

/// Trains a run of model kind `M`.
fn train_model<M: CliModel>(args: &Args) -> anyhow::Result<TrainSummary> {
    // Every refusal before anything is written: the device, the folder's state, the config, the split.
    let device = args.device.open()?;
    let run_dir = RunDir::new(&args.out);
    let names = dlp_data::scene_names(&args.data)?;
    let asked = new_run::<M>(args, &names)?;
    let mut run = if args.resume {
        run_dir.check_schema(true)?;
        let mut stored: IntentRunConfig<M> = run_dir.read_config()?;
        stored.train.epochs = args.epochs;
        stored.train.max_train_minutes = args.max_train_minutes;
        // The baseline is fitted by the run, not asked for by the flags.
        let asked = IntentRunConfig {
            baseline: stored.baseline.clone(),
            ..asked
        };
        run_dir.check_resumed_config(&stored, &asked)?;
        stored
    } else {
        asked.validate()?;
        if args.restart {
            run_dir.restart()?;
        }
        run_dir.check_new()?;
        asked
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
    let scenes = training::progress::counted(wanted.len(), "loading scenes", |t| {
        Dataset::load_named_observed(&args.data, &wanted, &LoadOptions::default(), &|s| {
            t.tick_noting(s.dangling_summary())
        })
    })?;
    let lot: &'static Lot = Box::leak(Box::new(crate::load_lot(run.lot.as_deref())?));
    let curves = run_dir.file(training::run_dir::CURVES);
    let summary = M::train(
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

mod kind;
#[cfg(test)]
mod tests;

use kind::CliModel;
