//! The ParkPredict+ intent model: the CNN of the paper's Table I that scores each candidate intent of a vehicle
//! (free spots in its ±L sensing window, and "bypass all spots"), the probability normalisation with the
//! lane-intent split, the [`IntentPredictor`], and the dataset of (vehicle, frame) samples whose images are
//! rendered on the fly.
//!
//! - [`IntentConfig`] (presets `paper`, `reference`, `cpu`) and [`IntentModel`] (candle pattern: `new(cfg, vb)`,
//!   [`IntentModel::forward_t`]) on the fast conv stack of the `layers` crate; the losses are [`bce_with_logits`]
//!   (the paper's) and the listwise [`group_softmax_loss`].
//! - [`features`]: the candidates' scalar features, raw and scaled; [`probs`]: scores to probabilities.
//! - [`shared`]: all candidates of a group scored with shared computation (the base image's feature maps once,
//!   then only the receptive field of each painted spot), equal to scoring each image from scratch.
//! - [`dataset`]: samples, labels, and the rendering of a sample's candidate images.
//! - [`train`]: the run config, the batcher and the [`train::IntentTrainer`] that `training::fit` runs;
//!   [`eval`]: top-k against the physics baseline, [`eval::IntentEval`] (the typed result of `eval-intent`).
//!
//! ```
//! use candle_core::{DType, Device, Tensor};
//! use candle_nn::{VarBuilder, VarMap};
//! use intent::{IntentConfig, IntentModel};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut cfg = IntentConfig::preset("cpu")?;
//! cfg.raster.size_px = 48; // a tiny picture for the example
//! let vm = VarMap::new();
//! let model = IntentModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
//! let images = Tensor::zeros((2, 3, 48, 48), DType::F32, &Device::Cpu)?;
//! let features = Tensor::zeros((2, 2), DType::F32, &Device::Cpu)?;
//! let logits = model.forward_t(&images, &features, false)?;
//! assert_eq!(logits.dims(), &[2]);
//! # Ok(())
//! # }
//! ```

pub mod config;
pub mod dataset;
pub mod dense;
pub mod error;
pub mod eval;
pub mod features;
pub mod model;
pub mod predictor;
pub mod probs;
pub mod run;
pub mod shared;
pub mod train;

pub use config::{FeatureSet, IntentConfig, Normalisation};
pub use error::{Error, Result};
pub use model::{bce_with_logits, group_softmax_loss, sigmoid, GroupSpan, IntentModel};
pub use predictor::{DenseScorer, IntentKind, IntentPrediction, IntentPredictor, IntentScorer, ScoredIntent};
pub use probs::{lane_weights, IntentDistribution};
pub use run::{is_dense_run, TrainedRun};
