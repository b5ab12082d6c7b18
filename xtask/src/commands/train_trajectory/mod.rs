//! `cargo xtask train-trajectory --data DIR --out RUN_DIR [--preset P] [--variant full|no-intent|no-image]
//! [--epochs N] [--max-samples K] [--optimizer sgd|adam] [--resume]`: trains the trajectory model
//! (`trajectory::train`: teacher forcing, wrapped L1, SGD with momentum as the paper or Adam, early stopping on
//! the validation loss, images rendered on the fly) on a scene-level split of DIR (the scenes left out of training
//! and validation are the test scenes of `eval-trajectory`). The budget is epochs only, so a run's length does
//! not depend on the machine.
//!
//! RUN_DIR is a `training::run_dir::RunDir`: `config.json` (a `TrajectoryRunConfig`), `checkpoint.safetensors`
//! (for `--resume`), `model.safetensors` (the best validation weights), `log.csv`; beside them `curves.png` and
//! `provenance.json` (the run's `TrainSummary` with the command, commit, threads and device). Every refusal (flag
//! values, a started folder without `--resume`, an unusable config, no data) comes before any file is written.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use dlp_data::split::SplitConfig;
use serde::Serialize;
use training::csv_log::CsvLog;
use training::device::DeviceSpec;
use training::run_dir::RunDir;
use trajectory::train::{
    train, LrDecay, OptimizerKind, TrainSettings, TrainSummary, TrainingData, TrajectoryRunConfig,
};
use trajectory::{TrajectoryConfig, Variant};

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
    #[arg(long, default_value = "small", value_parser = preset_name)]
    preset: String,
    /// Which inputs the model sees: full, no-intent, no-image.
    #[arg(long, default_value = "full")]
    variant: Variant,
    /// Most epochs (over every session of the run: `--resume` trains until this many are done).
    #[arg(long, default_value_t = 30, value_parser = crate::cli::positive_count)]
    epochs: usize,
    /// Cap on training samples (a seeded subset); validation is capped at a quarter of it.
    #[arg(long, value_parser = crate::cli::positive_count)]
    max_samples: Option<usize>,
    /// Samples per batch.
    #[arg(long, default_value_t = 32, value_parser = crate::cli::positive_count)]
    batch: usize,
    /// Optimizer: sgd (SGD with momentum 0.9, the paper's) or adam.
    #[arg(long, default_value = "sgd")]
    optimizer: OptimizerKind,
    /// Learning rate (default: 0.0025 for sgd, the paper's; 0.001 for adam).
    #[arg(long, value_parser = crate::cli::positive_finite)]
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
    /// Continue the run in RUN_DIR from its last checkpoint. The other flags must ask for the run that is there
    /// (a difference is refused, naming each field), except --epochs and --device.
    #[arg(long, conflicts_with = "restart")]
    resume: bool,
    /// Explicit split: `paper` (train DJI_0012-DJI_0016, validate DJI_0017, test DJI_0021) or a manifest file
    /// (`{"train": [...], "val": [...], "test": [...]}`); recorded in the run. Without it, `--val-fraction` and
    /// `--test-fraction` split the folder's scenes.
    #[arg(long, value_name = "FILE|paper", value_parser = crate::cli::split_source)]
    split: Option<dlp_data::split_manifest::SplitSource>,
    /// Lot file in the `parking_map.yml` format (default: the bundled DLP lot); recorded in the run.
    #[arg(long, value_name = "FILE")]
    lot: Option<PathBuf>,
    /// Start the run in RUN_DIR over: its config, checkpoint, best weights and log are removed first.
    #[arg(long)]
    restart: bool,
    /// Warm start (a fine-tune): a run folder of the same preset and variant whose best weights initialise every
    /// variable of the same name; recorded in the run.
    #[arg(long, value_name = "RUN")]
    init_from: Option<PathBuf>,
}

/// A model preset name of [`TrajectoryConfig::PRESETS`] (refused by clap otherwise, with the flag named).
fn preset_name(s: &str) -> Result<String, String> {
    if TrajectoryConfig::PRESETS.contains(&s) {
        Ok(s.to_owned())
    } else {
        Err(format!(
            "unknown preset (known: {})",
            TrajectoryConfig::PRESETS.join(", ")
        ))
    }
}

/// `provenance.json`: the run's summary and where it ran.
#[derive(Serialize)]
struct Provenance<'a> {
    command: String,
    commit: String,
    #[serde(flatten)]
    summary: &'a TrainSummary,
    threads: usize,
    device: String,
}

/// The config of a new run from the flags, validated.
fn new_run(args: &Args) -> anyhow::Result<TrajectoryRunConfig> {
    let preset = TrajectoryConfig::preset(&args.preset).context("unknown preset")?;
    let model = TrajectoryConfig {
        seed: args.seed,
        decoder_history_prefix: args.decoder_history_prefix,
        ..preset.with_variant(args.variant)
    };
    let train = TrainSettings {
        optimizer: args.optimizer,
        learning_rate: args.lr.unwrap_or(args.optimizer.default_learning_rate()),
        batch_size: args.batch,
        max_epochs: args.epochs,
        patience: args.patience,
        seed: args.seed,
        lr_decay: LrDecay {
            factor: args.lr_decay_factor,
            from_epoch: args.lr_decay_from.saturating_sub(1),
            every_epochs: args.lr_decay_every,
        },
        init_from: args.init_from.as_ref().map(|p| p.display().to_string()),
        ..TrainSettings::default()
    };
    let split = SplitConfig {
        val_fraction: args.val_fraction,
        test_fraction: args.test_fraction,
        seed: args.seed,
    };
    let names = dlp_data::scene_names(&args.data)?;
    let mut cfg = TrajectoryRunConfig::new(&args.preset, model, train, args.data.clone(), &names, split);
    match &args.split {
        Some(source) => {
            cfg.split = source.split_of(&args.data)?;
            cfg.split_config = None;
        }
        None => cfg.split = cfg.split.with_identities(&args.data)?,
    }
    cfg.split_source = args.split.clone();
    cfg.lot = args.lot.clone();
    cfg.samples.every_frames = args.every_frames;
    cfg.max_samples = args.max_samples;
    cfg.validate()
        .with_context(|| format!("{} scenes of {}", names.len(), args.data.display()))?;
    Ok(cfg)
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    // Before anything is written: a device this build or machine cannot open stops the run here.
    let device = args.device.open()?;
    let run = RunDir::new(&args.out);
    // The code that trains: HEAD when the run starts (HEAD may move while a long run goes on).
    let commit = crate::git_commit();
    let asked = new_run(args)?;
    let cfg = if args.resume {
        let stored = TrajectoryRunConfig::resume(&run, args.epochs)?;
        run.check_resumed_config(&stored, &asked)?;
        stored
    } else {
        if args.restart {
            run.restart()?;
        }
        TrajectoryRunConfig::check_new(&run)?;
        asked
    };
    let lot = crate::load_lot(cfg.lot.as_deref())?;
    let t_load = Instant::now();
    let data = TrainingData::load(&cfg, &lot)?;
    let label = format!(
        "{} {}",
        cfg.preset.as_deref().unwrap_or("(preset not recorded)"),
        cfg.model.variant
    );
    eprintln!(
        "train-trajectory {label}: {} train samples ({} scenes), {} val samples ({} scenes), {} test scenes held \
         out; loaded in {:.1} s",
        data.train().len(),
        cfg.split.train.len(),
        data.val().len(),
        cfg.split.val.len(),
        cfg.split.test.len(),
        t_load.elapsed().as_secs_f64()
    );
    let curves = run.file(training::run_dir::CURVES);
    let title = format!("trajectory {label}: L1 loss");
    let draw = |log: &CsvLog| -> anyhow::Result<()> {
        let series = [
            ("train", log.series("train_loss")?),
            ("validation", log.series("val_loss")?),
        ];
        crate::write_file(&curves, &report::chart::line_chart(&title, "epoch", &series)?)
    };
    let summary = train(&run, &cfg, data, &device, args.resume, |log| {
        if let Some(r) = log.rows().last() {
            eprintln!(
                "epoch {:>3}: train {:.4}  val {:.4}  {:.1} samples/s  {:.0} s",
                r[0], r[1], r[2], r[3], r[4]
            );
        }
        draw(log).map_err(|e| format!("drawing {}: {e:#}", curves.display()).into())
    })?;
    let provenance = Provenance {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        commit,
        summary: &summary,
        threads: rayon::current_num_threads(),
        device: args.device.to_string(),
    };
    run.write_json("provenance.json", &provenance)?;
    println!("{}", serde_json::to_string(&provenance)?);
    Ok(())
}

#[cfg(test)]
mod tests;
