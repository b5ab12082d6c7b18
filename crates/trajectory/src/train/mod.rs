//! Training the trajectory model: the run config ([`TrajectoryRunConfig`], `config.json` of a run folder), its
//! data ([`TrainingData`], batches rendered on a loader thread), the model as a `training::fit::Trainee`
//! ([`TrajectoryTrainer`]: teacher-forced wrapped L1, SGD with momentum or Adam with a step decay, early
//! stopping on the validation loss) and the one entry point [`train`], which runs (or resumes) a run in a
//! `training::run_dir::RunDir` through the shared epoch loop `training::fit::fit`. [`TrainedModel`] loads a
//! finished run for prediction and evaluation.
//!
//! The run folder holds `config.json` (written before the first epoch, so a run interrupted before its first
//! checkpoint resumes from scratch), `checkpoint.safetensors` (weights, optimizer state and loop state of the last
//! epoch, one atomic file), `model.safetensors` (the best validation weights, recording the model config) and
//! `log.csv` (`epoch, train_loss, val_loss, items_per_s, train_s`). Training is deterministic for presets without
//! dropout: a resumed run continues bit for bit.
//!
//! ```no_run
//! use trajectory::train::{train, TrainingData, TrajectoryRunConfig};
//! # fn main() -> trajectory::Result<()> {
//! let run = training::run_dir::RunDir::new("runs/full");
//! let cfg = TrajectoryRunConfig::resume(&run, 20)?;
//! let data = TrainingData::load(&cfg, &dlp_data::Lot::dlp())?;
//! let summary = train(&run, &cfg, data, &candle_core::Device::Cpu, true, |_log| Ok(()))?;
//! println!("best epoch {} of {}", summary.best_epoch, summary.epochs);
//! # Ok(())
//! # }
//! ```

mod data;
mod run_config;
mod settings;
mod trained;
mod trainer;

use std::path::PathBuf;

use candle_core::Device;
use dlp_data::split::SceneSplit;
use serde::{Deserialize, Serialize};
use training::csv_log::CsvLog;
use training::fit::{fit, FitPlan};
use training::run_dir::RunDir;

pub use data::{BatchSource, TrainingData};
pub use run_config::{TrajectoryRunConfig, RUN_SCHEMA_VERSION};
pub use settings::{batch_loss, batches, epoch_dropout_seed, epoch_order, LrDecay, OptimizerKind, TrainSettings};
pub use trained::TrainedModel;
pub use trainer::TrajectoryTrainer;

use crate::config::Variant;
use crate::error::{Error, Result};

/// What a training run reports (`train-trajectory` prints it and writes it into `provenance.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The run's seed (split, weights, sample order).
    pub seed: u64,
    /// The preset of the model config (`None` for runs that did not record it).
    pub preset: Option<String>,
    /// Which inputs the model sees.
    pub variant: Variant,
    /// The data folder.
    pub data: PathBuf,
    /// The scene split.
    pub split: SceneSplit,
    /// Training samples.
    pub train_samples: usize,
    /// Validation samples.
    pub val_samples: usize,
    /// Epochs finished (over every session of the run).
    pub epochs: usize,
    /// Early stopping ended the run.
    pub stopped_early: bool,
    /// The 1-based best epoch (its weights are `model.safetensors`).
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: Option<f64>,
    /// Seconds spent training (validation excluded), over every session.
    pub train_seconds: f64,
    /// Training samples per second over those seconds.
    pub train_samples_per_s: f64,
}

/// Trains the run `cfg` in `run` on `data` (prepared for `cfg`) on `device`, or resumes it (`resume`: from its
/// last checkpoint, or from scratch when it has none). A new run refuses a folder that already holds one
/// ([`TrajectoryRunConfig::check_new`]) and writes `config.json` before the first epoch. `after_epoch` is called
/// with the log after every epoch (e.g. to draw curves).
pub fn train(
    run: &RunDir,
    cfg: &TrajectoryRunConfig,
    data: TrainingData,
    device: &Device,
    resume: bool,
    after_epoch: impl FnMut(&CsvLog) -> Result<(), training::fit::CallbackError>,
) -> Result<TrainSummary> {
    cfg.validate()?;
    if data.model != cfg.model {
        return Err(Error::Input {
            reason: "the training data were prepared for another model config".into(),
        });
    }
    if !resume {
        TrajectoryRunConfig::check_new(run)?;
        run.write_config(cfg)?;
    }
    let mut trainer = TrajectoryTrainer::new(&cfg.model, &cfg.train, &data, device)?;
    let plan = FitPlan {
        max_epochs: cfg.train.max_epochs,
        patience: cfg.train.patience,
        max_train_s: None,
    };
    let state = fit(run, &mut trainer, plan, &cfg.model, after_epoch)?;
    Ok(TrainSummary {
        seed: cfg.train.seed,
        preset: cfg.preset.clone(),
        variant: cfg.model.variant,
        data: cfg.data.clone(),
        split: cfg.split.clone(),
        train_samples: data.train.len(),
        val_samples: data.val.len(),
        epochs: state.epochs_done,
        stopped_early: state.stopped,
        best_epoch: state.best_epoch(),
        best_val_loss: state.early.best,
        train_seconds: state.train_s,
        train_samples_per_s: state.items_seen as f64 / state.train_s.max(1e-9),
    })
}
