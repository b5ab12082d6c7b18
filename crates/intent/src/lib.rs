//! The ParkPredict+ intent model (not yet implemented; see the intent issue).
//!
//! This crate will own: the CNN of the paper's Table I that scores each candidate intent (free spots in view and
//! "bypass"), its dataset of (vehicle, frame) samples with on-the-fly rendered images, training, the probability
//! normalisation with the lane-intent split, and the `IntentPredictor`.
