//! One "same"-padded convolution followed by batch norm and LeakyReLU, on the fast ops: the building block of
//! fully convolutional models (encoder-decoders), where [`crate::ConvStack`]'s blocks always pool.

use candle_core::{Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::conv_stack::BatchNorm2d;
use crate::ops;

/// `leaky(bn(conv(pad(x))))` with an odd `kernel` and `(kernel − 1) / 2` zero padding per side, so the output
/// has the input's height and width. Variables: `conv.{weight,bias}`, `bn.{weight,bias,running_mean,running_var}`.
pub struct ConvBnLeaky {
    weight: Tensor,
    bias: Tensor,
    bn: BatchNorm2d,
    pad: usize,
    eps: f64,
    slope: f64,
}

/// The batch-norm and activation settings a [`ConvBnLeaky`] shares with its model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BnLeaky {
    /// Batch-norm epsilon.
    pub eps: f64,
    /// Running-statistics momentum (PyTorch convention).
    pub momentum: f64,
    /// Negative slope of the LeakyReLU.
    pub slope: f64,
}

impl ConvBnLeaky {
    /// A block from `c_in` to `c_out` channels with a `kernel × kernel` convolution (odd), PyTorch's default
    /// initialisation (Kaiming-uniform bounds).
    pub fn new(c_in: usize, c_out: usize, kernel: usize, act: BnLeaky, vb: VarBuilder<'_>) -> Result<Self> {
        if kernel % 2 == 0 || c_in == 0 || c_out == 0 {
            candle_core::bail!("ConvBnLeaky: kernel {kernel} must be odd and channels {c_in} -> {c_out} positive");
        }
        let bound = 1.0 / ((c_in * kernel * kernel) as f64).sqrt();
        let init = Init::Uniform { lo: -bound, up: bound };
        Ok(ConvBnLeaky {
            weight: vb
                .pp("conv")
                .get_with_hints((c_out, c_in, kernel, kernel), "weight", init)?,
            bias: vb.pp("conv").get_with_hints(c_out, "bias", init)?,
            bn: BatchNorm2d::fast(c_out, act.momentum, vb.pp("bn"))?,
            pad: kernel / 2,
            eps: act.eps,
            slope: act.slope,
        })
    }

    /// Runs the block; `train` uses (and updates) batch statistics.
    ///
    /// # Shapes
    /// `[B, c_in, H, W]` → `[B, c_out, H, W]`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let z = ops::conv2d_padded(x, &self.weight, &self.bias, self.pad)?;
        let (stats, affine) = self.bn.stats_and_affine(&z, train)?;
        let y = ops::batch_norm(&z, &stats, &affine, self.eps, train)?;
        ops::activation_dropout(
            &y,
            ops::Activation::LeakyRelu {
                slope: self.slope as f32,
            },
            0.0,
            0,
            false,
        )
    }
}
