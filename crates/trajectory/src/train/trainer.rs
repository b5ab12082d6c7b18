//! The trajectory model as a [`Trainee`] of `training::fit`: one epoch of teacher-forced training in the seeded
//! order of the epoch, at the learning rate of its step decay, and the mean validation loss as the score.

use std::sync::Arc;

use candle_core::Device;
use candle_nn::VarMap;
use training::fit::{EpochTraining, Trainee, Validation};
use training::optim::{named_vars, Adam, AdamConfig, Optimizer, SgdMomentum};

use super::data::{BatchSource, TrainingData};
use super::settings::{batch_loss, epoch_dropout_seed, epoch_order, OptimizerKind, TrainSettings};
use crate::config::TrajectoryConfig;
use crate::error::{Error, Result};
use crate::model::TrajectoryModel;

/// The trajectory model, its optimizer and its data (see the module docs).
pub struct TrajectoryTrainer {
    varmap: VarMap,
    model: TrajectoryModel,
    opt: Box<dyn Optimizer>,
    settings: TrainSettings,
    train: Arc<BatchSource>,
    val: Arc<BatchSource>,
    device: Device,
}

impl TrajectoryTrainer {
    /// A fresh model of `model` (weights seeded by its config) on `device`, trained with `settings` on `data`.
    pub fn new(
        model: &TrajectoryConfig,
        settings: &TrainSettings,
        data: &TrainingData,
        device: &Device,
    ) -> Result<TrajectoryTrainer> {
        let (varmap, net) = TrajectoryModel::fresh_on(model, device)?;
        if let Some(dir) = &settings.init_from {
            training::checkpoint::warm_start_from_run(&varmap, std::path::Path::new(dir))?;
        }
        let vars = named_vars(&varmap);
        let opt: Box<dyn Optimizer> = match settings.optimizer {
            OptimizerKind::Sgd => Box::new(SgdMomentum::new(vars, settings.learning_rate, settings.momentum)),
            OptimizerKind::Adam => Box::new(Adam::new(
                vars,
                AdamConfig {
                    lr: settings.learning_rate,
                    ..AdamConfig::default()
                },
            )?),
        };
        Ok(TrajectoryTrainer {
            varmap,
            model: net,
            opt,
            settings: settings.clone(),
            train: Arc::clone(data.train()),
            val: Arc::clone(data.val()),
            device: device.clone(),
        })
    }

    /// The model being trained.
    pub fn model(&self) -> &TrajectoryModel {
        &self.model
    }

    /// Mean teacher-forced loss over every sample of `src` (inference mode), weighted by batch size.
    pub fn mean_loss(&self, src: &Arc<BatchSource>) -> Result<f64> {
        let (mut sum, mut n) = (0.0, 0usize);
        for batch in src.loader((0..src.len()).collect(), self.settings.batch_size) {
            let batch = batch?.to_device(&self.device)?;
            let b = batch.future.dim(0)?;
            sum += f64::from(batch_loss(&self.model, &batch, false)?.to_scalar::<f32>()?) * b as f64;
            n += b;
        }
        if n < src.len() {
            return Err(incomplete("validation", n, src.len()));
        }
        Ok(sum / n.max(1) as f64)
    }
}

/// The loader ended before the last batch (a worker panicked).
fn incomplete(what: &str, done: usize, all: usize) -> Error {
    Error::NoData {
        what: format!("{what}: the loader produced {done} of {all} samples"),
    }
}

impl Trainee for TrajectoryTrainer {
    type Error = Error;

    fn validation_columns(&self) -> Vec<&'static str> {
        vec!["val_loss"]
    }

    fn parts(&mut self) -> (&VarMap, &mut dyn Optimizer) {
        (&self.varmap, self.opt.as_mut())
    }

    fn train_epoch(&mut self, epoch: usize) -> Result<EpochTraining> {
        let ts = &self.settings;
        self.opt.set_learning_rate(ts.lr_decay.rate(ts.learning_rate, epoch));
        let order = epoch_order(self.train.len(), ts.seed, epoch);
        self.model.reseed_dropout(epoch_dropout_seed(ts.seed, epoch));
        let n_batches = order.len().div_ceil(ts.batch_size);
        let bar = training::progress::bar(n_batches as u64, &format!("epoch {}", epoch + 1));
        let (mut sum, mut n) = (0.0, 0usize);
        for batch in self.train.loader(order, ts.batch_size) {
            let batch = batch?.to_device(&self.device)?;
            let b = batch.future.dim(0)?;
            let loss = batch_loss(&self.model, &batch, true)?;
            self.opt.step(&loss.backward()?)?;
            sum += f64::from(loss.to_scalar::<f32>()?) * b as f64;
            n += b;
            bar.set_message(format!("epoch {} loss {:.4}", epoch + 1, sum / n as f64));
            bar.inc(1);
        }
        bar.finish_and_clear();
        if n < self.train.len() {
            return Err(incomplete(&format!("epoch {}", epoch + 1), n, self.train.len()));
        }
        Ok(EpochTraining {
            loss: sum / n.max(1) as f64,
            items: n,
        })
    }

    fn validate(&mut self, _epoch: usize) -> Result<Validation> {
        let val = Arc::clone(&self.val);
        let loss = self.mean_loss(&val)?;
        Ok(Validation {
            figures: vec![loss],
            score: loss,
        })
    }
}
