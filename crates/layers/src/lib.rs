//! Fast CPU building blocks for the ParkPredict+ models on candle: custom ops with forward and backward where stock
//! candle is slow on a CPU (convolution, batch norm, max pooling), and the layers both model crates share.
//!
//! Model code calls [`ops`] like ordinary candle functions; on a CUDA device (`--features cuda`) or another dtype
//! they fall back to candle's own ops.
//!
//! ```
//! use candle_core::{Device, Tensor};
//! # fn main() -> candle_core::Result<()> {
//! let x = Tensor::randn(0f32, 1.0, (2, 3, 16, 16), &Device::Cpu)?;
//! let w = Tensor::randn(0f32, 0.1, (8, 3, 5, 5), &Device::Cpu)?;
//! let b = Tensor::zeros(8, candle_core::DType::F32, &Device::Cpu)?;
//! let y = layers::ops::max_pool2x2(&layers::ops::conv2d(&x, &w, &b)?)?;
//! assert_eq!(y.dims(), &[2, 8, 6, 6]);
//! # Ok(())
//! # }
//! ```

pub mod conv_block;
pub mod conv_stack;
pub mod decoder_step;
pub mod dropout;
mod gemm;
pub mod ops;
pub mod readout;
pub mod simd;
pub mod threads;
pub mod transformer;

pub use conv_stack::{Backend, BlockConfig, ConvStack, ConvStackConfig};
