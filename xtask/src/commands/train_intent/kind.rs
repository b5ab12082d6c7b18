//! The two intent models `train-intent` trains: Table I (`IntentConfig`, the `paper`, `reference` and `cpu`
//! presets) and the dense model (`DenseConfig`, the `dense` presets). Each says how its config comes from the
//! flags, how a run of it starts, and which trainer of the intent crate runs it.

use dlp_data::split::{SceneSplit, SplitConfig};
use intent::dense::DenseConfig;
use intent::train::{IntentRunConfig, RunModel, TrainSettings, TrainSummary, TrainingData};
use intent::IntentConfig;
use serde::de::DeserializeOwned;
use serde::Serialize;
use training::fit::CallbackError;
use training::run_dir::RunDir;

/// A model `train-intent` can train.
pub(crate) trait CliModel:
    RunModel + Serialize + DeserializeOwned + Clone + PartialEq + std::fmt::Debug
{
    /// The model config of a preset.
    fn preset(name: &str) -> anyhow::Result<Self>;
    /// A new run of `model`.
    fn new_run(
        model: Self,
        split_config: SplitConfig,
        split: SceneSplit,
        train: TrainSettings,
        data: String,
    ) -> IntentRunConfig<Self>;
    /// Trains (or resumes) `run` in `run_dir`.
    fn train(
        run_dir: &RunDir,
        run: &mut IntentRunConfig<Self>,
        data: TrainingData,
        device: &candle_core::Device,
        resume: bool,
        after_epoch: impl FnMut(&training::csv_log::CsvLog) -> Result<(), CallbackError>,
    ) -> anyhow::Result<TrainSummary>;
}

impl CliModel for IntentConfig {
    fn preset(name: &str) -> anyhow::Result<Self> {
        Ok(IntentConfig::preset(name)?)
    }

    fn new_run(
        model: Self,
        split_config: SplitConfig,
        split: SceneSplit,
        train: TrainSettings,
        data: String,
    ) -> IntentRunConfig<Self> {
        IntentRunConfig::new(model, split_config, split, train, data)
    }

    fn train(
        run_dir: &RunDir,
        run: &mut IntentRunConfig<Self>,
        data: TrainingData,
        device: &candle_core::Device,
        resume: bool,
        after_epoch: impl FnMut(&training::csv_log::CsvLog) -> Result<(), CallbackError>,
    ) -> anyhow::Result<TrainSummary> {
        Ok(intent::train::train(run_dir, run, data, device, resume, after_epoch)?)
    }
}

impl CliModel for DenseConfig {
    fn preset(name: &str) -> anyhow::Result<Self> {
        Ok(DenseConfig::preset(name)?)
    }

    fn new_run(
        model: Self,
        split_config: SplitConfig,
        split: SceneSplit,
        train: TrainSettings,
        data: String,
    ) -> IntentRunConfig<Self> {
        IntentRunConfig::new_dense(model, split_config, split, train, data)
    }

    fn train(
        run_dir: &RunDir,
        run: &mut IntentRunConfig<Self>,
        data: TrainingData,
        device: &candle_core::Device,
        resume: bool,
        after_epoch: impl FnMut(&training::csv_log::CsvLog) -> Result<(), CallbackError>,
    ) -> anyhow::Result<TrainSummary> {
        Ok(intent::dense::train_dense(
            run_dir,
            run,
            data,
            device,
            resume,
            after_epoch,
        )?)
    }
}

/// Whether a preset name or a `--config` file asks for the dense model (a config file is dense when it parses as
/// a `DenseConfig`; the two configs refuse each other's fields).
pub(crate) fn is_dense(preset: &str, config_text: Option<&str>) -> bool {
    match config_text {
        Some(text) => serde_json::from_str::<DenseConfig>(text).is_ok(),
        None => DenseConfig::PRESETS.contains(&preset),
    }
}
