//! A trained intent run of either kind (Table I or the dense model), loaded from its folder: the one place that
//! tells the kinds apart by their `config.json`, so that every consumer (evaluation, the demo, the regression
//! check, the predictor) runs whichever model a folder holds.

use std::path::Path;

use training::run_dir::RunDir;
use training::trained::FromRunDir;

use crate::dense::DenseModel;
use crate::error::Result;
use crate::eval::Evaluation;
use crate::model::IntentModel;
use crate::predictor::{DenseScorer, IntentScorer};
use crate::train::{DenseRunConfig, IntentRunConfig};

/// A trained intent model on the CPU with the run config that made it.
pub enum TrainedRun {
    /// Table I's CNN.
    TableI {
        /// What made it.
        run: Box<IntentRunConfig>,
        /// The model.
        model: Box<IntentModel>,
    },
    /// The dense model.
    Dense {
        /// What made it.
        run: Box<DenseRunConfig>,
        /// The model.
        model: Box<DenseModel>,
    },
}

/// Whether the run folder holds a dense model (its `config.json` parses as a [`DenseRunConfig`]).
pub fn is_dense_run(dir: &RunDir) -> bool {
    dir.read_config::<DenseRunConfig>().is_ok()
}

impl TrainedRun {
    /// The model of the run folder `dir`, whichever its kind, with its weights checked against the config they
    /// record.
    pub fn load(dir: &Path) -> Result<TrainedRun> {
        let dir = RunDir::new(dir);
        if is_dense_run(&dir) {
            let (run, _, model) = crate::dense::load_dense(&dir)?;
            return Ok(TrainedRun::Dense {
                run: Box::new(run),
                model: Box::new(model),
            });
        }
        let (run, _, model) = IntentModel::from_run_dir(&dir)?;
        Ok(TrainedRun::TableI {
            run: Box::new(run),
            model: Box::new(model),
        })
    }

    /// The scene split the run trained on.
    pub fn split(&self) -> &dlp_data::split::SceneSplit {
        match self {
            TrainedRun::TableI { run, .. } => &run.split,
            TrainedRun::Dense { run, .. } => &run.split,
        }
    }

    /// The lot file the run's scenes are of (`None`: the bundled DLP lot).
    pub fn lot(&self) -> Option<&Path> {
        match self {
            TrainedRun::TableI { run, .. } => run.lot.as_deref(),
            TrainedRun::Dense { run, .. } => run.lot.as_deref(),
        }
    }

    /// The scenes among `names` of `dir` the run neither trained nor validated on ([`IntentRunConfig::held_out`]).
    pub fn held_out(&self, dir: &Path, names: &[String]) -> Result<dlp_data::split::HeldOut> {
        Ok(self.split().held_out(dir, names)?)
    }

    /// Whether the weights file `weights` records this run's model config (and it is the same).
    pub fn weights_record_config(&self, weights: &Path) -> Result<bool> {
        Ok(match self {
            TrainedRun::TableI { run, .. } => training::checkpoint::check_config(weights, &run.model)?,
            TrainedRun::Dense { run, .. } => training::checkpoint::check_config(weights, &run.model)?,
        })
    }

    /// Evaluates the model on the scenes `test` of `data`, at most `max_samples` groups
    /// ([`crate::eval::evaluate_dir`], [`crate::dense::evaluate_dense_dir`]): the same figures and JSON keys for
    /// both kinds (`cnn` is the run's model).
    pub fn evaluate_dir(
        &self,
        data: &Path,
        test: Vec<String>,
        lot: &dlp_data::Lot,
        max_samples: Option<usize>,
    ) -> Result<Evaluation> {
        match self {
            TrainedRun::TableI { run, model } => crate::eval::evaluate_dir(run, model, data, test, lot, max_samples),
            TrainedRun::Dense { run, model } => {
                crate::dense::evaluate_dense_dir(run, model, data, test, lot, max_samples)
            }
        }
    }

    /// The model as the predictor's scorer (the dense one with its run's baseline and stride).
    pub fn into_scorer(self) -> IntentScorer {
        match self {
            TrainedRun::TableI { model, .. } => IntentScorer::TableI(model),
            TrainedRun::Dense { run, model } => DenseScorer {
                model: *model,
                baseline: run.baseline,
                stride_frames: run.samples.stride_frames,
            }
            .into(),
        }
    }
}
