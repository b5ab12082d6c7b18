//! Pieces of the training loop that do not touch the filesystem: the teacher-forced loss of a batch, the seeded
//! sample order of an epoch, the training settings and early stopping. `cargo xtask train-trajectory` runs the
//! loop (optimizer, checkpoints, logs).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::{l1_loss_wrapped, TrajectoryModel};
use crate::sample::Batch;

/// Which optimizer a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OptimizerKind {
    /// SGD with momentum (the paper's and the reference code's choice).
    #[default]
    Sgd,
    /// Adam (PyTorch semantics, betas 0.9 / 0.999); `momentum` is then unused.
    Adam,
}

impl OptimizerKind {
    /// Parses `sgd` or `adam`.
    pub fn parse(s: &str) -> Result<OptimizerKind> {
        match s {
            "sgd" => Ok(OptimizerKind::Sgd),
            "adam" => Ok(OptimizerKind::Adam),
            other => Err(Error::InvalidConfig {
                field: "optimizer",
                reason: format!("unknown optimizer {other:?} (expected sgd or adam)"),
            }),
        }
    }
}

/// The optimisation settings; the defaults are the paper's (SGD, learning rate 0.0025, momentum 0.9 as the
/// reference, batch 32).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSettings {
    /// The optimizer (absent in configs written before the choice existed: SGD).
    #[serde(default)]
    pub optimizer: OptimizerKind,
    /// Learning rate.
    pub learning_rate: f64,
    /// SGD momentum (unused by Adam).
    pub momentum: f64,
    /// Samples per batch.
    pub batch_size: usize,
    /// Most epochs to run.
    pub max_epochs: usize,
    /// Epochs without a validation improvement before stopping.
    pub patience: usize,
    /// Seed of the sample order (epoch `e` shuffles with a generator seeded from it and `e`).
    pub seed: u64,
    /// Step decay of the learning rate (absent in configs written before it existed: none).
    #[serde(default)]
    pub lr_decay: LrDecay,
}

/// Step decay of the learning rate, a function of the epoch alone (so a resumed run follows it exactly): epochs
/// before `from_epoch` use the base rate; from there on it is multiplied by `factor` once every `every_epochs`
/// epochs, starting with epoch `from_epoch` itself. `factor` 1.0 (the default) keeps the rate constant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LrDecay {
    /// Multiplier applied at each decay step, in (0, 1].
    pub factor: f64,
    /// The first (0-based) epoch with a decayed rate.
    pub from_epoch: usize,
    /// Epochs between decay steps (at least 1).
    pub every_epochs: usize,
}

impl Default for LrDecay {
    fn default() -> Self {
        LrDecay {
            factor: 1.0,
            from_epoch: 0,
            every_epochs: 1,
        }
    }
}

impl LrDecay {
    /// The learning rate of the (0-based) `epoch` for base rate `base`.
    pub fn rate(&self, base: f64, epoch: usize) -> f64 {
        if epoch < self.from_epoch {
            return base;
        }
        let steps = (epoch - self.from_epoch) / self.every_epochs.max(1) + 1;
        base * self.factor.powi(i32::try_from(steps).unwrap_or(i32::MAX))
    }
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            optimizer: OptimizerKind::Sgd,
            learning_rate: 0.0025,
            momentum: 0.9,
            batch_size: 32,
            max_epochs: 50,
            patience: 5,
            seed: 0,
            lr_decay: LrDecay::default(),
        }
    }
}

impl TrainSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", format!("{} is not positive", self.learning_rate));
        }
        if !(0.0..1.0).contains(&self.momentum) {
            return bad("momentum", format!("{} is not in [0, 1)", self.momentum));
        }
        if self.batch_size == 0 {
            return bad("batch_size", "must be positive".into());
        }
        if self.max_epochs == 0 {
            return bad("max_epochs", "must be positive".into());
        }
        let d = &self.lr_decay;
        if !(d.factor > 0.0 && d.factor <= 1.0) {
            return bad("lr_decay.factor", format!("{} is not in (0, 1]", d.factor));
        }
        if d.every_epochs == 0 {
            return bad("lr_decay.every_epochs", "must be positive".into());
        }
        Ok(())
    }
}

/// The teacher-forced L1 loss of a batch (headings wrapped); an [`Error::NonFinite`] if it is NaN or infinite.
pub fn batch_loss(model: &TrajectoryModel, batch: &Batch, train: bool) -> Result<candle_core::Tensor> {
    let pred = model.forward_t(&batch.input, &batch.future, train)?;
    let loss = l1_loss_wrapped(&pred, &batch.future)?;
    if !loss.to_scalar::<f32>()?.is_finite() {
        return Err(Error::NonFinite { what: "training loss" });
    }
    Ok(loss)
}

/// The sample order of epoch `epoch`: a permutation of `0..n` drawn from `seed` and `epoch` (the same on every
/// run and after a resume).
pub fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    seeded::shuffle(&mut order, seeded::mix(seed, epoch as u64));
    order
}

/// Batches of an epoch: consecutive chunks of `order` of `batch_size` samples (the last may be shorter).
pub fn batches(order: &[usize], batch_size: usize) -> impl Iterator<Item = &[usize]> {
    order.chunks(batch_size.max(1))
}

/// What early stopping decided after an epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// A new best validation loss: keep these weights.
    Improved,
    /// No improvement, patience left.
    Wait,
    /// No improvement for `patience` epochs: stop.
    Stop,
}

/// Early stopping on the validation loss (serde: saved in checkpoints so a resumed run stops where an
/// uninterrupted one would).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EarlyStopping {
    /// Epochs without improvement before stopping.
    pub patience: usize,
    /// The best validation loss so far.
    pub best: Option<f64>,
    /// The (0-based) epoch of the best loss.
    pub best_epoch: usize,
    /// Epochs since the best.
    pub bad_epochs: usize,
}

impl EarlyStopping {
    /// A fresh tracker.
    pub fn new(patience: usize) -> EarlyStopping {
        EarlyStopping {
            patience,
            best: None,
            best_epoch: 0,
            bad_epochs: 0,
        }
    }

    /// Records the validation loss of `epoch`.
    pub fn update(&mut self, epoch: usize, val_loss: f64) -> Verdict {
        if self.best.is_none_or(|b| val_loss < b) {
            self.best = Some(val_loss);
            self.best_epoch = epoch;
            self.bad_epochs = 0;
            Verdict::Improved
        } else {
            self.bad_epochs += 1;
            if self.bad_epochs >= self.patience {
                Verdict::Stop
            } else {
                Verdict::Wait
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epoch_order_is_a_seeded_permutation() {
        let a = epoch_order(50, 3, 0);
        let mut sorted = a.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..50).collect::<Vec<_>>());
        assert_eq!(a, epoch_order(50, 3, 0));
        assert_ne!(a, epoch_order(50, 3, 1));
        assert_ne!(a, epoch_order(50, 4, 0));
        let sizes: Vec<usize> = batches(&a, 16).map(<[usize]>::len).collect();
        assert_eq!(sizes, vec![16, 16, 16, 2]);
    }

    #[test]
    fn early_stopping_waits_for_patience() {
        let mut e = EarlyStopping::new(2);
        assert_eq!(e.update(0, 1.0), Verdict::Improved);
        assert_eq!(e.update(1, 0.5), Verdict::Improved);
        assert_eq!(e.update(2, 0.6), Verdict::Wait);
        assert_eq!(e.update(3, 0.4), Verdict::Improved);
        assert_eq!(e.update(4, 0.4), Verdict::Wait);
        assert_eq!(e.update(5, 0.9), Verdict::Stop);
        assert_eq!((e.best, e.best_epoch), (Some(0.4), 3));
    }

    #[test]
    fn optimizer_kind_parses_and_old_configs_default_to_sgd() {
        assert_eq!(OptimizerKind::parse("adam").expect("adam"), OptimizerKind::Adam);
        assert!(matches!(
            OptimizerKind::parse("lbfgs"),
            Err(Error::InvalidConfig { field: "optimizer", .. })
        ));
        let old = r#"{"learning_rate":0.0025,"momentum":0.9,"batch_size":32,"max_epochs":5,"patience":3,"seed":1}"#;
        let s: TrainSettings = serde_json::from_str(old).expect("old config");
        assert_eq!(s.optimizer, OptimizerKind::Sgd);
    }

    #[test]
    fn lr_decay_steps_from_its_epoch() {
        let d = LrDecay {
            factor: 0.5,
            from_epoch: 8,
            every_epochs: 2,
        };
        let rates: Vec<f64> = (6..13).map(|e| d.rate(1e-3, e)).collect();
        assert_eq!(rates, vec![1e-3, 1e-3, 5e-4, 5e-4, 2.5e-4, 2.5e-4, 1.25e-4]);
        assert_eq!(LrDecay::default().rate(0.1, 40), 0.1);
        let bad = TrainSettings {
            lr_decay: LrDecay { factor: 0.0, ..d },
            ..TrainSettings::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(Error::InvalidConfig {
                field: "lr_decay.factor",
                ..
            })
        ));
    }

    #[test]
    fn settings_validate() {
        TrainSettings::default().validate().expect("valid");
        let bad = TrainSettings {
            momentum: 1.0,
            ..TrainSettings::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(Error::InvalidConfig { field: "momentum", .. })
        ));
    }
}
