//! Bird's-eye-view semantic rasterizer (not yet implemented; see the raster issue).
//!
//! This crate will own: the global semantic frame of a scene (drivable area, free spots, obstacles, agents with
//! fading tails, the target vehicle), instance-centric crops in the target's body frame (toolkit-compatible and
//! fast modes), candidate-spot painting, intent-candidate detection, and the `BevImage` type with its conversion to
//! the `[B, 3, H, W]` / `[B, T, 3, H, W]` tensors the models consume. It depends on `dlp-data` and knows nothing of
//! models.
