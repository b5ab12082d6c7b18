//! The epoch loop every trainer of the workspace shares, on a [`RunDir`]: resume from the last checkpoint,
//! train an epoch, validate, log a row, keep the best weights, early-stop, checkpoint, and call back (curves).
//! A trainer supplies only what differs ([`Trainee`]): how an epoch trains and how it validates.
//!
//! Everything a resumed run needs to continue bit for bit is in the checkpoint: the weights, the optimizer state
//! and the [`LoopState`]; the trainee must draw its randomness from its config and the epoch number only.

use std::time::Instant;

use candle_nn::VarMap;
use serde::{Deserialize, Serialize};

use crate::csv_log::CsvLog;
use crate::early_stop::{EarlyStopping, Verdict};
use crate::optim::Optimizer;
use crate::run_dir::{RunDir, RunDirError};

/// One epoch's training: mean loss and the number of items (samples, candidate images) it saw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochTraining {
    /// Mean training loss over the items.
    pub loss: f64,
    /// Items trained on.
    pub items: usize,
}

/// One epoch's validation.
#[derive(Debug, Clone, PartialEq)]
pub struct Validation {
    /// One figure per [`Trainee::validation_columns`] entry (logged).
    pub figures: Vec<f64>,
    /// The early-stopping score, lower is better (a loss, or a negated accuracy).
    pub score: f64,
}

/// What a trainer supplies to [`fit`].
pub trait Trainee {
    /// The trainer's error type.
    type Error: From<RunDirError> + From<candle_core::Error>;
    /// Names of the validation figures: `log.csv`'s columns between `train_loss` and `items_per_s`.
    fn validation_columns(&self) -> Vec<&'static str>;
    /// The trained variables and their optimizer.
    fn parts(&mut self) -> (&VarMap, &mut dyn Optimizer);
    /// Trains epoch `epoch` (0-based).
    fn train_epoch(&mut self, epoch: usize) -> Result<EpochTraining, Self::Error>;
    /// Validates after epoch `epoch`.
    fn validate(&mut self, epoch: usize) -> Result<Validation, Self::Error>;
}

/// Where a run stands after its last finished epoch (saved in each checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    /// Epochs finished.
    pub epochs_done: usize,
    /// Early stopping.
    pub early: EarlyStopping,
    /// Early stopping ended the run.
    pub stopped: bool,
    /// Seconds spent training (validation excluded), over every session of the run.
    pub train_s: f64,
    /// Items trained on, over every session of the run.
    pub items_seen: usize,
}

impl LoopState {
    /// The state of a run that has finished no epoch.
    pub fn new(patience: usize) -> Self {
        LoopState {
            epochs_done: 0,
            early: EarlyStopping::new(patience),
            stopped: false,
            train_s: 0.0,
            items_seen: 0,
        }
    }

    /// The 1-based number of the best epoch (0 before the first).
    pub fn best_epoch(&self) -> usize {
        if self.early.best.is_some() {
            self.early.best_epoch + 1
        } else {
            0
        }
    }
}

/// The budget of one [`fit`] call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitPlan {
    /// Train until this many epochs are done (over every session of the run).
    pub max_epochs: usize,
    /// Early-stopping patience (used when the run starts).
    pub patience: usize,
    /// A training-time budget, seconds (validation excluded, summed over every session of the run): no epoch
    /// starts once [`LoopState::train_s`] has reached it, so the last epoch may overrun it. `None`: no budget.
    pub max_train_s: Option<f64>,
}

impl FitPlan {
    /// Whether a run in `state` may start another epoch under this plan.
    pub fn allows_epoch(&self, state: &LoopState) -> bool {
        !state.stopped
            && state.epochs_done < self.max_epochs
            && self.max_train_s.is_none_or(|budget| state.train_s < budget)
    }
}

/// Columns of `log.csv` around the trainee's validation columns.
fn columns(validation: &[&'static str]) -> Vec<&'static str> {
    let mut c = vec!["epoch", "train_loss"];
    c.extend_from_slice(validation);
    c.extend_from_slice(&["items_per_s", "train_s"]);
    c
}

/// What an [`fit`] callback may fail with (drawing a curve, printing): the caller's own error, boxed.
pub type CallbackError = Box<dyn std::error::Error + Send + Sync>;

/// Runs (or resumes) the epochs of `trainee` in `run`, whose config must already be written: the best epoch's
/// weights go to `model.safetensors` recording `model_config`; after each epoch the checkpoint is written (one
/// file, atomically) and `after_epoch` is called with the log (e.g. to draw curves; its error ends the run as a
/// [`RunDirError::Callback`]). Returns the final state.
pub fn fit<T: Trainee, C: Serialize>(
    run: &RunDir,
    trainee: &mut T,
    plan: FitPlan,
    model_config: &C,
    mut after_epoch: impl FnMut(&CsvLog) -> Result<(), CallbackError>,
) -> Result<LoopState, T::Error> {
    let header = columns(&trainee.validation_columns());
    run.remove_stale_temporaries()?;
    let mut state = {
        let (vm, opt) = trainee.parts();
        run.load_checkpoint::<LoopState>(vm, opt)?
    }
    .unwrap_or_else(|| LoopState::new(plan.patience));
    let mut log = run.log(&header, state.epochs_done)?;
    while plan.allows_epoch(&state) {
        let epoch = state.epochs_done;
        let t0 = Instant::now();
        let trained = trainee.train_epoch(epoch)?;
        let train_s = t0.elapsed().as_secs_f64();
        let val = trainee.validate(epoch)?;
        state.train_s += train_s;
        state.items_seen += trained.items;
        let mut row = vec![(epoch + 1) as f64, trained.loss];
        row.extend_from_slice(&val.figures);
        row.extend_from_slice(&[trained.items as f64 / train_s.max(1e-9), state.train_s]);
        log.push(row).map_err(RunDirError::from)?;
        state.epochs_done += 1;
        let (vm, opt) = trainee.parts();
        match state.early.update(epoch, val.score) {
            Verdict::Improved => run.save_best(vm, model_config)?,
            Verdict::Wait => {}
            Verdict::Stop => state.stopped = true,
        }
        run.save_checkpoint(vm, opt, &state)?;
        after_epoch(&log).map_err(|e| RunDirError::Callback {
            epoch: state.epochs_done,
            message: e.to_string(),
        })?;
    }
    Ok(state)
}
