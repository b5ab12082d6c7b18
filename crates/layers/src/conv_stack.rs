//! The shared convolutional stack of the paper's Table I: three blocks Conv → BatchNorm → Dropout → LeakyReLU →
//! MaxPool(2), then flatten. The intent model scores images with it; the trajectory model encodes each history
//! image with it.

use candle_core::{Module, ModuleT, Result, Tensor, Var};
use candle_nn::{Init, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::dropout::DropoutClock;

use crate::ops::{self, PostConvParams};

/// Which implementation runs the layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// This crate's fused CPU ops (falls back to candle's on other devices).
    #[default]
    Fast,
    /// candle's own ops only (`conv2d`, `candle_nn::BatchNorm`, `max_pool2d`): the baseline of the benchmarks. Not
    /// a training path: candle 0.11.1's `max_pool2d` backward scales the gradient by 1/4 per pool.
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
    /// Seed of the dropout masks of the fast backend (call `k` of block `i` uses a seed derived from it, `k`, `i`).
    #[serde(default)]
    pub dropout_seed: u64,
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
            dropout_seed: 0,
        }
    }

    /// Checks the stack for RGB input: at least one block, the first taking 3 channels, each block's inputs equal
    /// to the previous block's outputs, no zero kernel or channel count, dropout in [0, 1), a positive finite
    /// batch-norm epsilon, a momentum in [0, 1] and a finite slope. The error is `(field, reason)`, the field
    /// named as in a model config that holds the stack as `conv` (`conv.blocks`, `conv.dropout`, `conv.bn_eps`,
    /// `conv.bn_momentum`, `conv.leaky_slope`), as both models' configs do.
    pub fn check(&self) -> std::result::Result<(), (&'static str, String)> {
        let Some(first) = self.blocks.first() else {
            return Err(("conv.blocks", "no blocks".into()));
        };
        if first.in_channels != 3 {
            return Err((
                "conv.blocks",
                format!("the first block takes {} channels, images have 3", first.in_channels),
            ));
        }
        for w in self.blocks.windows(2) {
            if w[0].out_channels != w[1].in_channels {
                return Err((
                    "conv.blocks",
                    format!(
                        "{} output channels feed a block of {} inputs",
                        w[0].out_channels, w[1].in_channels
                    ),
                ));
            }
        }
        if self.blocks.iter().any(|b| b.kernel == 0 || b.out_channels == 0) {
            return Err(("conv.blocks", "a kernel or channel count is 0".into()));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(("conv.dropout", format!("{} is not in [0, 1)", self.dropout)));
        }
        if !(self.bn_eps.is_finite() && self.bn_eps > 0.0) {
            return Err(("conv.bn_eps", format!("{} is not positive and finite", self.bn_eps)));
        }
        if !(0.0..=1.0).contains(&self.bn_momentum) {
            return Err(("conv.bn_momentum", format!("{} is not in [0, 1]", self.bn_momentum)));
        }
        if !self.leaky_slope.is_finite() {
            return Err(("conv.leaky_slope", format!("{} is not finite", self.leaky_slope)));
        }
        Ok(())
    }

    /// `(channels, height, width)` of the last block's output for an input of `height × width` pixels, or `None`
    /// if the image is too small (or a kernel is 0).
    pub fn output_dims(&self, height: usize, width: usize) -> Option<(usize, usize, usize)> {
        let (mut h, mut w, mut c) = (height, width, self.blocks.first()?.in_channels);
        for b in &self.blocks {
            h = h.checked_sub(b.kernel.checked_sub(1)?)? / 2;
            w = w.checked_sub(b.kernel.checked_sub(1)?)? / 2;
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
pub(crate) struct BatchNorm2d {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
    momentum: f64,
    stock: Option<candle_nn::BatchNorm>,
}

impl BatchNorm2d {
    /// A batch norm of `c` channels for the fast ops only (its statistics and affine parameters feed
    /// [`ops::batch_norm`] or the fused post-conv op), with running-statistics momentum `momentum`.
    pub(crate) fn fast(c: usize, momentum: f64, vb: VarBuilder<'_>) -> Result<Self> {
        Ok(BatchNorm2d {
            running_mean: Var::from_tensor(&vb.get_with_hints(c, "running_mean", Init::Const(0.0))?)?,
            running_var: Var::from_tensor(&vb.get_with_hints(c, "running_var", Init::Const(1.0))?)?,
            weight: vb.get_with_hints(c, "weight", Init::Const(1.0))?,
            bias: vb.get_with_hints(c, "bias", Init::Const(0.0))?,
            momentum,
            stock: None,
        })
    }

    fn new(c: usize, cfg: &ConvStackConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let mut bn = BatchNorm2d::fast(c, cfg.bn_momentum, vb.clone())?;
        if cfg.backend == Backend::Stock {
            bn.stock = Some(candle_nn::batch_norm(
                c,
                candle_nn::BatchNormConfig {
                    eps: cfg.bn_eps,
                    remove_mean: true,
                    affine: true,
                    momentum: cfg.bn_momentum,
                },
                vb,
            )?);
        }
        Ok(bn)
    }

    /// `([mean; var], [gamma; beta])` for the fast ops: batch statistics (updating the running ones) in training,
    /// running statistics otherwise.
    pub(crate) fn stats_and_affine(&self, x: &Tensor, train: bool) -> Result<(Tensor, Tensor)> {
        let affine = Tensor::stack(&[&self.weight, &self.bias], 0)?;
        if !train {
            return Ok((self.running_stats()?, affine));
        }
        let stats = ops::channel_stats(x)?;
        self.update_running(&stats, x.elem_count() / x.dim(1)?)?;
        Ok((stats, affine))
    }

    /// The running statistics `[mean; var]` (`[2, C]`).
    pub(crate) fn running_stats(&self) -> Result<Tensor> {
        Tensor::stack(&[self.running_mean.as_tensor(), self.running_var.as_tensor()], 0)
    }

    /// Moves the running statistics towards the batch statistics `stats = [mean; biased var]` of `n` values per
    /// channel (the variance made unbiased, as PyTorch does).
    pub(crate) fn update_running(&self, stats: &Tensor, n: usize) -> Result<()> {
        let n = n as f64;
        let m = self.momentum;
        let unbiased = (stats.get(1)? * (n / (n - 1.0).max(1.0)))?;
        self.running_mean
            .set(&((self.running_mean.as_tensor() * (1.0 - m))? + (stats.get(0)? * m)?)?)?;
        self.running_var
            .set(&((self.running_var.as_tensor() * (1.0 - m))? + (unbiased * m)?)?)
    }
}

/// A per-call, per-block dropout seed.
fn mix_seed(seed: u64, call: u64, block: u64) -> u64 {
    seeded::mix(seeded::mix(seed, call), block)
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
    clock: DropoutClock,
}

impl ConvStack {
    /// Builds the stack; convolution weights use PyTorch's default initialisation (Kaiming-uniform bounds). Its
    /// dropout masks come from a clock of its own at `cfg.dropout_seed`.
    pub fn new(cfg: &ConvStackConfig, vb: VarBuilder<'_>) -> Result<Self> {
        Self::with_clock(cfg, &DropoutClock::new(cfg.dropout_seed), vb)
    }

    /// [`ConvStack::new`] with the fast backend's dropout masks from `clock` (shared with the other layers of a
    /// model, reseeded by its trainer every epoch): call `k` since the last reseed, block `i`, seed `s` draw the
    /// masks of seed `mix(mix(s, k), i)`.
    pub fn with_clock(cfg: &ConvStackConfig, clock: &DropoutClock, vb: VarBuilder<'_>) -> Result<Self> {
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
            clock: clock.clone(),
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
        let (seed, call) = if train {
            self.clock.tick()
        } else {
            (self.cfg.dropout_seed, 0)
        };
        let mut h = x.clone();
        for (i, block) in self.blocks.iter().enumerate() {
            h = match self.cfg.backend {
                Backend::Fast => {
                    // The block as one op: candle never holds the convolution output's gradient.
                    let params = PostConvParams {
                        eps: self.cfg.bn_eps,
                        dropout: self.cfg.dropout,
                        slope: self.cfg.leaky_slope as f32,
                        train,
                        seed: mix_seed(seed, call, i as u64),
                    };
                    let p3 = Tensor::stack(&[&block.bias, &block.bn.weight, &block.bn.bias], 0)?;
                    let running = if train { None } else { Some(block.bn.running_stats()?) };
                    let (y, stats) =
                        ops::conv_bn_dropout_leaky_pool(&h, &block.weight, &p3, running.as_ref(), &params)?;
                    if train {
                        let (_, _, hh, ww) = h.dims4()?;
                        let k = block.weight.dim(3)?;
                        block.bn.update_running(&stats, b * (hh + 1 - k) * (ww + 1 - k))?;
                    }
                    y
                }
                Backend::Stock => {
                    let z = h
                        .conv2d(&block.weight, 0, 1, 1, 1)?
                        .broadcast_add(&block.bias.reshape((1, (), 1, 1))?)?;
                    let z = block
                        .bn
                        .stock
                        .as_ref()
                        .map_or(Ok(z.clone()), |bn| bn.forward_t(&z, train))?;
                    let z = self.dropout.forward_t(&z, train)?;
                    candle_nn::ops::leaky_relu(&z, self.cfg.leaky_slope)?.max_pool2d(2)?
                }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_names_the_bad_field() {
        assert_eq!(ConvStackConfig::table_i().check(), Ok(()));
        let field = |edit: &dyn Fn(&mut ConvStackConfig)| {
            let mut c = ConvStackConfig::table_i();
            edit(&mut c);
            c.check().map_err(|(f, _)| f)
        };
        assert_eq!(field(&|c| c.blocks.clear()), Err("conv.blocks"));
        assert_eq!(field(&|c| c.blocks[0].in_channels = 1), Err("conv.blocks"));
        assert_eq!(field(&|c| c.blocks[1].in_channels = 4), Err("conv.blocks"));
        assert_eq!(field(&|c| c.blocks[2].kernel = 0), Err("conv.blocks"));
        assert_eq!(field(&|c| c.dropout = 1.0), Err("conv.dropout"));
        assert_eq!(field(&|c| c.bn_eps = 0.0), Err("conv.bn_eps"));
        assert_eq!(field(&|c| c.bn_eps = f64::NAN), Err("conv.bn_eps"));
        assert_eq!(field(&|c| c.bn_momentum = 1.5), Err("conv.bn_momentum"));
        assert_eq!(field(&|c| c.leaky_slope = f64::INFINITY), Err("conv.leaky_slope"));
        // A zero kernel has no output size (instead of an overflow).
        let mut c = ConvStackConfig::table_i();
        c.blocks[0].kernel = 0;
        assert_eq!(c.output_dims(100, 100), None);
    }

    /// The fast backend (one fused op per block) against candle's stock ops, without dropout: the same outputs,
    /// gradients (candle's scaled max-pool gradient corrected) and running statistics, to rounding.
    #[test]
    fn the_fast_stack_matches_the_stock_stack() {
        use candle_core::{DType, Device};
        use candle_nn::VarMap;
        let dev = Device::Cpu;
        let build = |backend: Backend, vm: &VarMap| {
            let cfg = ConvStackConfig {
                dropout: 0.0,
                backend,
                ..ConvStackConfig::table_i()
            };
            ConvStack::new(&cfg, VarBuilder::from_varmap(vm, DType::F32, &dev)).expect("stack")
        };
        let (vm_fast, vm_stock) = (VarMap::new(), VarMap::new());
        let (fast, stock) = (build(Backend::Fast, &vm_fast), build(Backend::Stock, &vm_stock));
        // The same initial values in both.
        let fast_vars = vm_fast.data().lock().expect("vars").clone();
        for (name, v) in vm_stock.data().lock().expect("vars").iter() {
            v.set(fast_vars[name].as_tensor()).expect("set");
        }
        let x = Tensor::rand(0f32, 1.0, (3, 3, 30, 30), &dev).expect("x");
        let max_abs = |t: &Tensor| -> f32 {
            let m = t.abs().and_then(|a| a.max_all()).and_then(|m| m.to_scalar::<f32>());
            m.expect("max |t|")
        };
        let close = |a: &Tensor, b: &Tensor, what: &str| {
            let (d, m) = (max_abs(&(a - b).expect("difference")), max_abs(b));
            assert!(d <= 1e-4 * (1.0 + m), "{what}: max difference {d}, scale {m}");
        };
        for train in [true, false] {
            let (yf, ys) = (
                fast.forward_t(&x, train).expect("fast"),
                stock.forward_t(&x, train).expect("stock"),
            );
            close(&yf, &ys, &format!("output, train={train}"));
            if train {
                let r = Tensor::rand(-1f32, 1.0, yf.shape(), &dev).expect("r");
                let gf = (&yf * &r).expect("m").sum_all().expect("s").backward().expect("bwd");
                let gs = (&ys * &r).expect("m").sum_all().expect("s").backward().expect("bwd");
                let stock_vars = vm_stock.data().lock().expect("vars").clone();
                for (name, v) in &fast_vars {
                    if let Some(g) = gf.get(v.as_tensor()) {
                        // candle 0.11.1's max_pool2d backward scales the gradient by 1/4 (see
                        // `tests/grad_check.rs`): block i's parameters sit under 3 − i of its pools.
                        let block: i32 = name["blocks.".len()..][..1].parse().expect("block index");
                        let want = gs.get(stock_vars[name].as_tensor()).expect("stock gradient");
                        let want = (want * 4f64.powi(3 - block)).expect("scale");
                        close(g, &want, &format!("gradient of {name}"));
                    } else {
                        assert!(name.contains("running"), "no gradient for {name}");
                    }
                }
                for (name, v) in &stock_vars {
                    if name.contains("running") {
                        close(fast_vars[name].as_tensor(), v.as_tensor(), name);
                    }
                }
            }
        }
    }
}
