//! A trained model loaded from a run folder (`config.json` holding a [`TrajectoryRunConfig`], and
//! `model.safetensors`) or a model folder (a bare [`TrajectoryConfig`] beside the weights).

use candle_core::Device;
use candle_nn::VarMap;
use training::run_dir::RunDir;
use training::trained::{FromRunDir, Trained};

use super::run_config::TrajectoryRunConfig;
use crate::config::TrajectoryConfig;
use crate::error::{Error, Result};
use crate::model::TrajectoryModel;

/// A trained trajectory model on the CPU, with its folder and the run it came from (`None` for a model folder):
/// `TrainedModel::load(dir)`.
pub type TrainedModel = Trained<TrajectoryModel>;

impl FromRunDir for TrajectoryModel {
    type Run = Option<TrajectoryRunConfig>;
    type Config = TrajectoryConfig;
    type Error = Error;

    /// Loads the model of `dir` (see the module docs): the config is read (a newer run schema is refused, a parse
    /// error names the file and the field) and validated (an error names `config.json`); the weights must record
    /// the same model config, when they record one, and fit the model (missing, extra, mis-shaped or non-finite
    /// tensors are errors naming `model.safetensors`).
    fn from_run_dir(run_dir: &RunDir) -> Result<(Self::Run, VarMap, TrajectoryModel)> {
        let in_config = |e: Error| Error::InFile {
            path: run_dir.config_path(),
            source: Box::new(e),
        };
        let value: serde_json::Value = run_dir.read_config()?;
        let (cfg, run) = if value.get("model").is_some() {
            let run = TrajectoryRunConfig::read(run_dir)?;
            run.samples.validate().map_err(in_config)?;
            (run.model.clone(), Some(run))
        } else {
            (run_dir.read_config::<TrajectoryConfig>()?, None)
        };
        cfg.validate().map_err(in_config)?;
        let weights = run_dir.best_weights_path();
        let tensors = training::checkpoint::load_tensors_checked(&weights, &Device::Cpu, &cfg)?;
        let (varmap, model) = TrajectoryModel::from_weights(&cfg, &tensors).map_err(|e| Error::InFile {
            path: weights,
            source: Box::new(e),
        })?;
        Ok((run, varmap, model))
    }

    fn model_config(&self) -> &TrajectoryConfig {
        self.config()
    }
}
