//! The ParkPredict+ trajectory model: a CNN + Transformer conditioned on an intent, after Shen et al. (ITSC
//! 2022), with the reference implementation's defects corrected (positional encoding by time step, wrapped
//! headings, every predicted step a network output, each mode's own intent painted, scene-level splits).
//!
//! - [`config`]: [`TrajectoryConfig`] with presets `paper`, `small` (the shipped weights) and `tiny` (tests);
//!   [`Variant`] `full`, `no-intent`, `no-image`.
//! - [`model`]: [`TrajectoryModel`] (`new(cfg, vb)`, `forward_t` with teacher forcing), the wrapped L1 loss.
//! - [`decode`]: autoregressive prediction with a shared encoder, batched modes and cached keys/values, and the
//!   naive re-run-everything decoding it equals.
//! - [`sample`]: training and evaluation samples from DLP scenes (history, future, intent, images rendered in the
//!   fixed t = 0 window).
//! - [`predictor`]: [`MultimodalPredictor`], top-k intents to k trajectories in world and body frames.
//! - [`train`]: training runs: the run config, the data and its batch loader, the model as a trainee of the
//!   shared epoch loop (`training::fit`), the one entry point [`train::train`], and loading trained models.
//! - [`eval`]: the trajectory benchmark ([`eval::TrajectoryEval`], what `eval-trajectory --json` prints): per-step
//!   errors of each variant, input zeroing and the EKF with the ground-truth intent, k-mode metrics with
//!   predicted intents.
//!
//! ```
//! use candle_core::{Device, Tensor};
//! use trajectory::{ModelInput, TrajectoryConfig, TrajectoryModel};
//!
//! # fn main() -> trajectory::Result<()> {
//! let cfg = TrajectoryConfig::tiny();
//! let (_varmap, model) = TrajectoryModel::fresh(&cfg)?;
//! let (t, s) = (cfg.history_steps, cfg.image_size_px());
//! let input = ModelInput {
//!     images: Some(Tensor::zeros((1, t, 3, s, s), candle_core::DType::F32, &Device::Cpu)?),
//!     history: Tensor::zeros((1, t, 3), candle_core::DType::F32, &Device::Cpu)?,
//!     intent: Tensor::zeros((1, 2), candle_core::DType::F32, &Device::Cpu)?,
//! };
//! // Three intents (modes), one encoder pass, one batched cached decoding.
//! let intents = Tensor::new(&[[8f32, 0.0], [5.0, 5.0], [5.0, -5.0]], &Device::Cpu)?;
//! let modes = model.predict(&input, &intents)?;
//! assert_eq!(modes.dims(), &[3, cfg.future_steps, 3]);
//! # Ok(())
//! # }
//! ```

pub mod config;
pub mod decode;
pub mod error;
pub mod eval;
pub mod model;
pub mod predictor;
pub mod sample;
pub mod train;

pub use config::{OutputMode, TrajectoryConfig, Variant};
pub use error::{Error, Result};
pub use model::{InputMask, ModelInput, TrajectoryModel};
pub use predictor::{IntentHypothesis, IntentSource, Mode, MultimodalPredictor};
