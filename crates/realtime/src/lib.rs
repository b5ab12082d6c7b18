//! The ParkPredict+ predictor for a stream of frames, as it would run on board: for every moving vehicle of a
//! frame, the intent model's distribution over its candidate spots and lanes, then the trajectory model's k modes
//! (one per top-k intent, with the intents' probabilities).
//!
//! - [`RealtimePredictor`] ([`predictor`]): feed frames in time order; each step uses only the past.
//! - [`source`]: the intent model as the trajectory crate's `IntentSource` (the two model crates do not know each
//!   other; this crate joins them).
//!
//! `cargo xtask bench-realtime` replays a busy generated scene through it and reports per-frame latency.

pub mod error;
pub mod predictor;
pub mod source;

pub use error::{Error, Result};
pub use predictor::{AgentForecast, FrameForecast, RealtimeConfig, RealtimePredictor, Skipped};
pub use source::{hypotheses, ModelIntents};
