//! The shared convolutional stack of the paper's Table I: three blocks Conv → BatchNorm → Dropout → LeakyReLU →
//! MaxPool(2), then flatten. The intent model scores images with it; the trajectory model encodes each history
//! image with it.

use candle_core::{Module, ModuleT, Result, Tensor, Var};
use candle_nn::{Init, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::ops;

/// Which implementation runs the layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// This crate's fused CPU ops (falls back to candle's on other devices).
    #[default]
    Fast,
    /// candle's own ops only (`conv2d`, `candle_nn::BatchNorm`, `max_pool2d`): the baseline of the benchmarks.
    Stock,
}

/// One block: `in_channels → out_channels` with a square `kernel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlockConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Kernel size (stride 1, no padding).
    pub kernel: usize,
}

/// The stack's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvStackConfig {
    /// The blocks, in order.
    pub blocks: Vec<BlockConfig>,
    /// Dropout probability after each batch norm.
    pub dropout: f32,
    /// Negative slope of the LeakyReLU.
    pub leaky_slope: f64,
    /// Batch-norm epsilon.
    pub bn_eps: f64,
    /// Batch-norm running-statistics momentum (PyTorch convention: new = (1 − m)·old + m·batch).
    pub bn_momentum: f64,
    /// Implementation.
    pub backend: Backend,
}

impl ConvStackConfig {
    /// Table I: Conv 3→8 7×7, 8→8 5×5, 8→3 3×3; dropout 0.2; LeakyReLU 0.01; PyTorch's BN defaults.
    pub fn table_i() -> Self {
        let b = |i, o, k| BlockConfig {
            in_channels: i,
            out_channels: o,
            kernel: k,
        };
        ConvStackConfig {
            blocks: vec![b(3, 8, 7), b(8, 8, 5), b(8, 3, 3)],
            dropout: 0.2,
            leaky_slope: 0.01,
            bn_eps: 1e-5,
            bn_momentum: 0.1,
            backend: Backend::Fast,
        }
    }

    /// `(channels, height, width)` of the last block's output for an input of `height × width` pixels, or `None`
    /// if the image is too small.
    pub fn output_dims(&self, height: usize, width: usize) -> Option<(usize, usize, usize)> {
        let (mut h, mut w, mut c) = (height, width, self.blocks.first()?.in_channels);
        for b in &self.blocks {
            h = h.checked_sub(b.kernel - 1)? / 2;
            w = w.checked_sub(b.kernel - 1)? / 2;
            c = b.out_channels;
            if h == 0 || w == 0 {
                return None;
            }
        }
        Some((c, h, w))
    }

    /// Length of the flattened output (e.g. 3·47·47 = 6627 for 400×400 under Table I).
    pub fn flat_dim(&self, height: usize, width: usize) -> Option<usize> {
        self.output_dims(height, width).map(|(c, h, w)| c * h * w)
    }
}

/// Batch norm with running statistics, on this crate's ops (or candle's `BatchNorm` for [`Backend::Stock`]).
/// Variable names follow candle-nn and PyTorch: `weight`, `bias`, `running_mean`, `running_var`.
struct BatchNorm2d {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
    eps: f64,
    momentum: f64,
    stock: Option<candle_nn::BatchNorm>,
}

impl BatchNorm2d {
    fn new(c: usize, cfg: &ConvStackConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let running_mean = Var::from_tensor(&vb.get_with_hints(c, "running_mean", Init::Const(0.0))?)?;
        let running_var = Var::from_tensor(&vb.get_with_hints(c, "running_var", Init::Const(1.0))?)?;
        let weight = vb.get_with_hints(c, "weight", Init::Const(1.0))?;
        let bias = vb.get_with_hints(c, "bias", Init::Const(0.0))?;
        let stock = match cfg.backend {
            Backend::Fast => None,
            Backend::Stock => Some(candle_nn::batch_norm(
                c,
                candle_nn::BatchNormConfig {
                    eps: cfg.bn_eps,
                    remove_mean: true,
                    affine: true,
                    momentum: cfg.bn_momentum,
                },
                vb,
            )?),
        };
        Ok(BatchNorm2d {
            weight,
            bias,
            running_mean,
            running_var,
            eps: cfg.bn_eps,
            momentum: cfg.bn_momentum,
            stock,
        })
    }

    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        if let Some(bn) = &self.stock {
            return bn.forward_t(x, train);
        }
        let affine = Tensor::stack(&[&self.weight, &self.bias], 0)?;
        if train {
            let stats = ops::channel_stats(x)?;
            let n = (x.elem_count() / x.dim(1)?) as f64;
            let m = self.momentum;
            let mean = stats.get(0)?;
            let unbiased = (stats.get(1)? * (n / (n - 1.0).max(1.0)))?;
            self.running_mean
                .set(&((self.running_mean.as_tensor() * (1.0 - m))? + (mean * m)?)?)?;
            self.running_var
                .set(&((self.running_var.as_tensor() * (1.0 - m))? + (unbiased * m)?)?)?;
            ops::batch_norm(x, &stats, &affine, self.eps, true)
        } else {
            let stats = Tensor::stack(&[self.running_mean.as_tensor(), self.running_var.as_tensor()], 0)?;
            ops::batch_norm(x, &stats, &affine, self.eps, false)
        }
    }
}

struct Block {
    weight: Tensor,
    bias: Tensor,
    bn: BatchNorm2d,
}

/// The convolutional stack. Variables: `blocks.{i}.conv.{weight,bias}`, `blocks.{i}.bn.{weight,bias,running_mean,
/// running_var}`.
pub struct ConvStack {
    blocks: Vec<Block>,
    cfg: ConvStackConfig,
    dropout: candle_nn::Dropout,
}

impl ConvStack {
    /// Builds the stack; convolution weights use PyTorch's default initialisation (Kaiming-uniform bounds).
    pub fn new(cfg: &ConvStackConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let mut blocks = Vec::with_capacity(cfg.blocks.len());
        for (i, b) in cfg.blocks.iter().enumerate() {
            let vb = vb.pp(format!("blocks.{i}"));
            let fan_in = (b.in_channels * b.kernel * b.kernel) as f64;
            let bound = 1.0 / fan_in.sqrt();
            let weight = vb.pp("conv").get_with_hints(
                (b.out_channels, b.in_channels, b.kernel, b.kernel),
                "weight",
                Init::Uniform { lo: -bound, up: bound },
            )?;
            let bias = vb
                .pp("conv")
                .get_with_hints(b.out_channels, "bias", Init::Uniform { lo: -bound, up: bound })?;
            blocks.push(Block {
                weight,
                bias,
                bn: BatchNorm2d::new(b.out_channels, cfg, vb.pp("bn"))?,
            });
        }
        Ok(ConvStack {
            blocks,
            cfg: cfg.clone(),
            dropout: candle_nn::Dropout::new(cfg.dropout),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ConvStackConfig {
        &self.cfg
    }

    /// Runs the stack and flattens.
    ///
    /// # Shapes
    /// `x: [B, C_in, H, W]` → `[B, flat_dim(H, W)]`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let (b, _, _, _) = x.dims4()?;
        let mut h = x.clone();
        for block in &self.blocks {
            h = match self.cfg.backend {
                Backend::Fast => ops::conv2d(&h, &block.weight, &block.bias)?,
                Backend::Stock => h
                    .conv2d(&block.weight, 0, 1, 1, 1)?
                    .broadcast_add(&block.bias.reshape((1, (), 1, 1))?)?,
            };
            h = block.bn.forward_t(&h, train)?;
            h = self.dropout.forward_t(&h, train)?;
            h = candle_nn::ops::leaky_relu(&h, self.cfg.leaky_slope)?;
            h = match self.cfg.backend {
                Backend::Fast => ops::max_pool2x2(&h)?,
                Backend::Stock => h.max_pool2d(2)?,
            };
        }
        h.reshape((b, ()))
    }
}

impl Module for ConvStack {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }
}
