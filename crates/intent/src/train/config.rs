//! What an intent training run is made of (`config.json` of its run folder): the model, the samples, the scene
//! split, the optimisation settings and the fitted physics baseline.

use std::fmt;
use std::str::FromStr;

use dlp_data::split::{SceneSplit, SplitConfig};
use physics::{Ekf, EkfConfig, IntentBaseline};
use serde::{Deserialize, Serialize};
use training::named::Named;
use training::optim::AdamConfig;

use crate::config::{IntentConfig, Normalisation};
use crate::dataset::SampleConfig;
use crate::error::{Error, Result};

use training::run_dir::{schema_v1, RUN_SCHEMA_VERSION};

/// The training loss of the intent CNN.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntentLoss {
    /// Binary cross-entropy of each candidate image against 1 (taken) or 0 (the paper's).
    #[default]
    Bce,
    /// Softmax cross-entropy over each group's candidates ([`crate::group_softmax_loss`]).
    GroupSoftmax,
}

impl IntentLoss {
    /// Every loss, by its command-line name.
    pub const ALL: [(&'static str, IntentLoss); 2] =
        [("bce", IntentLoss::Bce), ("group-softmax", IntentLoss::GroupSoftmax)];

    /// How the logits of a model trained with this loss become probabilities.
    pub fn normalisation(self) -> Normalisation {
        match self {
            IntentLoss::Bce => Normalisation::Sigmoid,
            IntentLoss::GroupSoftmax => Normalisation::Softmax,
        }
    }
}

impl Named for IntentLoss {
    const NAMES: &'static [(&'static str, IntentLoss)] = &IntentLoss::ALL;
}

impl FromStr for IntentLoss {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        IntentLoss::from_name(s).ok_or_else(|| Error::InvalidConfig {
            field: "loss",
            reason: format!("unknown loss `{s}` (known: {})", IntentLoss::known()),
        })
    }
}

impl fmt::Display for IntentLoss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Training settings that shape the result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSettings {
    /// Most epochs.
    pub epochs: usize,
    /// At most this many training groups (a seeded subset).
    pub max_samples: Option<usize>,
    /// At most this many validation groups (a seeded subset).
    pub max_val_samples: usize,
    /// Share of spot-labelled training groups (with `max_samples`); `None`: the natural mix.
    #[serde(default)]
    pub spot_share: Option<f64>,
    /// Candidate images per batch (BCE), or the most images of whole groups per batch (group softmax).
    pub batch_size: usize,
    /// The loss (runs written before it existed read as BCE).
    #[serde(default)]
    pub loss: IntentLoss,
    /// Adam.
    pub adam: AdamConfig,
    /// Epochs without a better validation top-1 before stopping.
    pub patience: usize,
    /// Seed of the subsets, the epoch orders, dropout and initialisation.
    pub seed: u64,
    /// A training-time budget, minutes (validation excluded, over every session of the run): no epoch starts
    /// once it is spent, so models can be compared at equal cost. `None`: only `epochs` and early stopping.
    #[serde(default)]
    pub max_train_minutes: Option<f64>,
    /// Warm start: the run folder whose best weights initialise every variable of the same name (a dense model
    /// from a `dense-scalars` run's heads, say); `None`: seeded initialisation only.
    #[serde(default)]
    pub init_from: Option<String>,
}

impl TrainSettings {
    /// Checks every field (a hand-edited `config.json` must not reach a division by zero or a NaN step).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        if self.epochs == 0 {
            return bad("train.epochs", "must be at least 1".into());
        }
        if self.batch_size < 2 {
            return bad(
                "train.batch_size",
                format!("{} (batch norm needs at least 2)", self.batch_size),
            );
        }
        if self.max_val_samples == 0 || self.max_samples == Some(0) {
            return bad("train.max_samples", "a cap of 0 groups".into());
        }
        if let Some(s) = self.spot_share.filter(|s| !(0.0..=1.0).contains(s)) {
            return bad("train.spot_share", format!("{s} is not in [0, 1]"));
        }
        if !(self.adam.lr.is_finite() && self.adam.lr > 0.0) {
            return bad("train.adam.lr", format!("{} is not positive and finite", self.adam.lr));
        }
        if let Some(m) = self.max_train_minutes.filter(|m| !(m.is_finite() && *m > 0.0)) {
            return bad("train.max_train_minutes", format!("{m} is not positive and finite"));
        }
        Ok(())
    }

    /// The epoch budget of [`training::fit::fit`] these settings ask for.
    pub fn fit_plan(&self) -> training::fit::FitPlan {
        training::fit::FitPlan {
            max_epochs: self.epochs,
            patience: self.patience,
            max_train_s: self.max_train_minutes.map(|m| m * 60.0),
        }
    }
}

/// The physics baseline of the evaluation, fitted on the training groups.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineSettings {
    /// The filter.
    pub ekf: EkfConfig,
    /// History poses before the current one.
    pub history_steps: usize,
    /// Propagated steps.
    pub horizon_steps: usize,
    /// Time between poses, s.
    pub dt_s: f64,
    /// Softmax temperature fitted on the training groups, m.
    pub temperature_m: f64,
    /// The bypass candidate's constant distance, fitted on the training groups, m.
    pub bypass_distance_m: f64,
    /// Groups the temperature was fitted on.
    pub fitted_on_groups: usize,
}

impl Default for BaselineSettings {
    /// The paper's horizon (10 steps of 0.4 s) on 9 history poses; unfitted temperature 1 m and bypass 5 m.
    fn default() -> Self {
        BaselineSettings {
            ekf: EkfConfig::default(),
            history_steps: 9,
            horizon_steps: 10,
            dt_s: 0.4,
            temperature_m: 1.0,
            bypass_distance_m: 5.0,
            fitted_on_groups: 0,
        }
    }
}

impl BaselineSettings {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        if let Err(e) = self.ekf.validate() {
            return bad("baseline.ekf", e.to_string());
        }
        if self.history_steps == 0 {
            return bad("baseline.history_steps", "must be at least 1".into());
        }
        if self.horizon_steps == 0 {
            return bad("baseline.horizon_steps", "must be at least 1".into());
        }
        for (field, v) in [
            ("baseline.dt_s", self.dt_s),
            ("baseline.temperature_m", self.temperature_m),
            ("baseline.bypass_distance_m", self.bypass_distance_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} is not positive and finite"));
            }
        }
        Ok(())
    }

    /// The baseline these settings describe.
    pub fn baseline(&self) -> Result<IntentBaseline> {
        Ok(IntentBaseline {
            ekf: Ekf::new(self.ekf).map_err(|e| Error::InvalidConfig {
                field: "baseline.ekf",
                reason: e.to_string(),
            })?,
            horizon_steps: self.horizon_steps,
            dt_s: self.dt_s,
            temperature_m: self.temperature_m,
        })
    }
}

/// A model configuration a run can hold: it checks itself and says what pictures it sees.
pub trait RunModel {
    /// Checks every field (the error names it).
    fn validate_model(&self) -> Result<()>;
    /// The model's pictures (the renderer of its groups).
    fn raster(&self) -> &raster::RasterConfig;
}

impl RunModel for IntentConfig {
    fn validate_model(&self) -> Result<()> {
        self.validate()
    }

    fn raster(&self) -> &raster::RasterConfig {
        &self.raster
    }
}

impl RunModel for crate::dense::DenseConfig {
    fn validate_model(&self) -> Result<()> {
        self.validate()
    }

    fn raster(&self) -> &raster::RasterConfig {
        &self.raster
    }
}

/// `config.json` of an intent run, of the Table I model ([`IntentConfig`], the default) or the dense one
/// ([`DenseRunConfig`]); both configs refuse each other's fields, so a run folder's file says which it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IntentRunConfig<M = IntentConfig> {
    /// The schema of this file (absent: 1; see [`RUN_SCHEMA_VERSION`]).
    #[serde(default = "schema_v1")]
    pub schema_version: u32,
    /// The model.
    pub model: M,
    /// Which groups.
    pub samples: SampleConfig,
    /// How the scenes were split.
    pub split_config: SplitConfig,
    /// The scene split.
    pub split: SceneSplit,
    /// Where an explicit split came from (`--split`; `None`: `split_config` split the folder's scenes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_source: Option<dlp_data::split_manifest::SplitSource>,
    /// The lot file the scenes are of (`None`: the bundled DLP lot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lot: Option<std::path::PathBuf>,
    /// Optimisation.
    pub train: TrainSettings,
    /// The physics baseline.
    pub baseline: BaselineSettings,
    /// The data folder trained on (informative).
    pub data: String,
}

/// The run configuration of a dense intent model (issue 15).
pub type DenseRunConfig = IntentRunConfig<crate::dense::DenseConfig>;

impl DenseRunConfig {
    /// A new dense run (always the listwise group-softmax loss), the baseline unfitted.
    pub fn new_dense(
        model: crate::dense::DenseConfig,
        split_config: SplitConfig,
        split: SceneSplit,
        mut train: TrainSettings,
        data: String,
    ) -> Self {
        train.loss = IntentLoss::GroupSoftmax;
        IntentRunConfig::of_model(model, split_config, split, train, data)
    }
}

impl IntentRunConfig {
    /// A new run: the model's normalisation follows the loss, the baseline is unfitted.
    pub fn new(
        mut model: IntentConfig,
        split_config: SplitConfig,
        split: SceneSplit,
        train: TrainSettings,
        data: String,
    ) -> Self {
        model.normalisation = train.loss.normalisation();
        IntentRunConfig::of_model(model, split_config, split, train, data)
    }
}

impl<M: RunModel> IntentRunConfig<M> {
    /// A new run of `model` as given: the default samples, no explicit split source or lot, the baseline
    /// unfitted.
    fn of_model(model: M, split_config: SplitConfig, split: SceneSplit, train: TrainSettings, data: String) -> Self {
        IntentRunConfig {
            schema_version: RUN_SCHEMA_VERSION,
            model,
            samples: SampleConfig::default(),
            split_config,
            split,
            split_source: None,
            lot: None,
            train,
            baseline: BaselineSettings::default(),
            data,
        }
    }

    /// The scenes among `names` of `dir` that the run neither trained nor validated on (its test scenes there),
    /// and those it did, with why ([`SceneSplit::held_out`]: by content where the run records its scenes'
    /// identities, else by name).
    pub fn held_out(&self, dir: &std::path::Path, names: &[String]) -> Result<dlp_data::split::HeldOut> {
        Ok(self.split.held_out(dir, names)?)
    }

    /// Checks every part (the error names the field).
    pub fn validate(&self) -> Result<()> {
        if self.schema_version > RUN_SCHEMA_VERSION {
            return Err(Error::InvalidConfig {
                field: "schema_version",
                reason: format!(
                    "{} is newer than this build's {RUN_SCHEMA_VERSION}: update the toolkit",
                    self.schema_version
                ),
            });
        }
        self.model.validate_model()?;
        self.samples.validate()?;
        self.train.validate()?;
        self.baseline.validate()
    }
}
