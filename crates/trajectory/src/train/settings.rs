//! The optimisation settings of a run, the teacher-forced loss of a batch and the seeded sample order of an epoch.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use training::named::Named;
use training::optim::AdamConfig;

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
    /// Every optimizer, by its command-line (and config) name.
    pub const ALL: [(&'static str, OptimizerKind); 2] = [("sgd", OptimizerKind::Sgd), ("adam", OptimizerKind::Adam)];

    /// The learning rate a run uses unless told otherwise: the paper's 0.0025 for SGD, PyTorch's 1e-3 for Adam.
    pub fn default_learning_rate(self) -> f64 {
        match self {
            OptimizerKind::Sgd => TrainSettings::default().learning_rate,
            OptimizerKind::Adam => AdamConfig::default().lr,
        }
    }
}

impl Named for OptimizerKind {
    const NAMES: &'static [(&'static str, OptimizerKind)] = &OptimizerKind::ALL;
}

impl FromStr for OptimizerKind {
    type Err = Error;

    /// `sgd` or `adam` (for clap: an unknown name is refused while parsing the command line).
    fn from_str(s: &str) -> Result<OptimizerKind> {
        OptimizerKind::from_name(s).ok_or_else(|| Error::InvalidConfig {
            field: "optimizer",
            reason: format!("unknown optimizer {s:?} (known: {})", OptimizerKind::known()),
        })
    }
}

impl fmt::Display for OptimizerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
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
    /// Warm start: the run folder whose best weights initialise every variable of the same name (a fine-tune of
    /// that run on this run's data; `None`: fresh seeded weights). Absent in configs written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<String>,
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
            init_from: None,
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

/// Salt of the dropout seeds of the epochs ([`epoch_dropout_seed`]).
const DROPOUT_SALT: u64 = 0xD20F_0000;

/// The dropout seed of epoch `epoch` (the model's masks restart from it: [`crate::TrajectoryModel::reseed_dropout`]).
pub fn epoch_dropout_seed(seed: u64, epoch: usize) -> u64 {
    seeded::mix(seed, DROPOUT_SALT + epoch as u64)
}

/// Batches of an epoch: consecutive chunks of `order` of `batch_size` samples (the last may be shorter).
pub fn batches(order: &[usize], batch_size: usize) -> impl Iterator<Item = &[usize]> {
    order.chunks(batch_size.max(1))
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
    fn optimizer_kind_parses_and_old_configs_default_to_sgd() {
        for (name, kind) in OptimizerKind::ALL {
            assert_eq!(name.parse::<OptimizerKind>().expect("known"), kind);
            assert_eq!(kind.to_string(), name);
        }
        assert!(matches!(
            "lbfgs".parse::<OptimizerKind>(),
            Err(Error::InvalidConfig { field: "optimizer", .. })
        ));
        assert_eq!(OptimizerKind::Adam.default_learning_rate(), 1e-3);
        assert_eq!(OptimizerKind::Sgd.default_learning_rate(), 0.0025);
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
