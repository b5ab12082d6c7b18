//! The ParkPredict+ trajectory model (not yet implemented; see the trajectory issue).
//!
//! This crate will own: the CNN + Transformer model conditioned on an intent, teacher-forced training,
//! autoregressive decoding with a shared encoder and cached keys/values, the `MultimodalPredictor` (top-k intents
//! to k trajectories), and the EKF physics baseline.
