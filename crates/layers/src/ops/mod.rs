//! Fast CPU ops with forward and backward, as candle custom ops (f32, NCHW, multithreaded with rayon). Each public
//! function dispatches to candle's own ops on any other device or dtype, so a CUDA build runs the same model code.

mod batch_norm;
mod conv2d;
mod max_pool;

pub use batch_norm::{batch_norm, channel_stats};
pub use conv2d::conv2d;
pub use max_pool::max_pool2x2;
