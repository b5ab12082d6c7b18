//! Evaluation metrics (not yet implemented; see the intent and trajectory issues).
//!
//! This crate will own: top-k intent accuracy, per-step position and wrapped heading errors with confidence
//! intervals, and the standard multimodal metrics (minADE/minFDE, miss rate, brier-FDE) with the convention each
//! follows stated. It knows nothing of candle.
