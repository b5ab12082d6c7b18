//! The ParkPredict+ predictor for a stream of frames, as it would run on board: for every moving vehicle of a
//! frame, the intent model's distribution over its candidate spots and lanes, then the trajectory model's k modes
//! (one per top-k intent, with the intents' probabilities).
//!
//! - [`RealtimePredictor`] ([`predictor`]): feed frames in time order; each step uses only the past.
//! - [`source`]: the intent model ([`ModelIntents`]) and the EKF intent baseline ([`EkfIntents`]) as the
//!   trajectory crate's `IntentSource` (the two model crates do not know each other; this crate joins them).
//!
//! `cargo xtask bench-realtime` replays a busy generated scene through it and reports per-frame latency.
//!
//! ```
//! use candle_core::{DType, Device};
//! use candle_nn::{VarBuilder, VarMap};
//! use dlp_data::Lot;
//! use intent::{IntentConfig, IntentModel, IntentPredictor};
//! use realtime::{RealtimeConfig, RealtimePredictor};
//! use trajectory::{MultimodalPredictor, TrajectoryConfig, TrajectoryModel};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let lot = Lot::dlp();
//! let synth = dlp_synth::SynthConfig { duration_s: 30.0, arrivals_per_min: 12.0, ..dlp_synth::SynthConfig::with_seed(3) };
//! let scene = dlp_synth::generate_scene(&synth, &lot, 1)?.scene;
//! // Tiny untrained models (load trained ones from a run folder in practice).
//! let mut icfg = IntentConfig::preset("cpu")?;
//! icfg.raster.size_px = 48;
//! let vm = VarMap::new();
//! let intents = IntentPredictor::new(IntentModel::new(&icfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?, &lot)?;
//! let (_weights, tm) = TrajectoryModel::fresh(&TrajectoryConfig::tiny())?;
//! let trajectories = MultimodalPredictor::new(&tm, &lot)?;
//! let mut rt = RealtimePredictor::new(&intents, &trajectories, RealtimeConfig::default())?;
//! for idx in (0..scene.frame_count()).step_by(10) {
//!     let frame = scene.frame_by_index(idx).expect("frame").token;
//!     for a in rt.step(&scene, frame)?.agents {
//!         assert!(a.modes.len() <= 3);
//!         println!("{}: top intent {:.0}%", a.agent, 100.0 * a.modes[0].probability);
//!     }
//! }
//! # Ok(())
//! # }
//! ```

pub mod error;
pub mod predictor;
pub mod score;
pub mod source;

pub use error::{Error, Result};
pub use predictor::{AgentForecast, FrameForecast, RealtimeConfig, RealtimePredictor, Skipped};
pub use score::ReplayScore;
pub use source::{hypotheses, EkfIntents, ModelIntents};
