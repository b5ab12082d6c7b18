//! The fully convolutional models' block as one custom op: a same-padded convolution with bias, batch norm and
//! LeakyReLU ([`crate::conv_block::ConvBnLeaky`]).
//!
//! As three ops, candle's backward passes two full-resolution gradients (the batch norm's output's and the
//! convolution's output's) through its gradient store, each a zero-filled tensor plus an add. Here both stay
//! buffers inside the op's backward. The passes are the three ops' own slice functions, so the results equal theirs.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};

use super::batch_norm;
use super::conv2d::{self, Geom};

/// The op's settings.
#[derive(Debug, Clone, Copy)]
struct Settings {
    pad: usize,
    eps: f64,
    slope: f32,
    train: bool,
}

/// What the forward keeps for the backward: the convolution output and `[mean; var; gamma; beta]`.
struct Saved {
    z: Vec<f32>,
    packed: Vec<f32>,
}

type Record = Arc<Mutex<Option<Arc<Saved>>>>;

/// The LeakyReLU as `activation_dropout` computes it (`x` where `x > 0`, else `slope · x`).
#[inline]
fn leaky(t: f32, slope: f32) -> f32 {
    if t > 0.0 {
        t
    } else {
        t * slope
    }
}

/// `(x [B,C,H,W], w [O,C,K,K], [bias; gamma; beta] [3,O]) → [B, O, H + 2·pad − K + 1, W + 2·pad − K + 1]`.
struct ConvBnLeakyFwd {
    s: Settings,
    /// Running `[mean; var]` (evaluation); `None`: the batch statistics (training).
    running: Option<Vec<f32>>,
    record: Record,
}

impl CustomOp3 for ConvBnLeakyFwd {
    fn name(&self) -> &'static str {
        "pp-conv-bn-leaky"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sp: &CpuStorage,
        lp: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = Geom::new(lx.shape(), lw.shape(), self.s.pad)?;
        let (b, o, ho, wo) = g.out_dims();
        let (x, w, p) = (
            super::f32_slice(sx, lx, "conv_bn_leaky", "input")?,
            super::f32_slice(sw, lw, "conv_bn_leaky", "weight")?,
            super::f32_slice(sp, lp, "conv_bn_leaky", "bias and affine")?,
        );
        if p.len() != 3 * o {
            candle_core::bail!(
                "conv_bn_leaky: [bias; gamma; beta] {:?} does not hold 3 x {o} values for kernel {:?}",
                lp.shape(),
                lw.shape()
            );
        }
        let (bias, affine) = p.split_at(o);
        let z = conv2d::forward(&g, x, w, bias);
        let plane = ho * wo;
        let stats = match &self.running {
            Some(r) if r.len() == 2 * o => r.clone(),
            Some(r) => candle_core::bail!("conv_bn_leaky: {} running statistics for {o} channels", r.len()),
            None => batch_norm::channel_stats_of(&z, b, o, plane),
        };
        let slope = self.s.slope;
        let y = batch_norm::apply(&z, o, plane, &stats, affine, self.s.eps, |t| leaky(t, slope));
        let mut packed = stats;
        packed.extend_from_slice(affine);
        if let Ok(mut slot) = self.record.lock() {
            *slot = Some(Arc::new(Saved { z, packed }));
        }
        Ok((CpuStorage::F32(y), Shape::from((b, o, ho, wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _p: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let Some(saved) = self.record.lock().ok().and_then(|s| s.clone()) else {
            candle_core::bail!("conv_bn_leaky backward: no forward record of this call");
        };
        let g = Geom::new(x.shape(), w.shape(), self.s.pad)?;
        let input_grad = x.track_op();
        let out = x.apply_op3_no_bwd(
            w,
            &grad.contiguous()?,
            &ConvBnLeakyBwd {
                g,
                s: self.s,
                saved,
                input_grad,
            },
        )?;
        let (n_x, n_w, o) = (
            if input_grad { x.elem_count() } else { 0 },
            w.elem_count(),
            g.out_dims().1,
        );
        let gx = if input_grad {
            Some(out.narrow(0, 0, n_x)?.reshape(x.shape())?)
        } else {
            None
        };
        let gw = out.narrow(0, n_x, n_w)?.reshape(w.shape())?;
        let gp = out.narrow(0, n_x + n_w, 3 * o)?.reshape((3, o))?;
        Ok((gx, Some(gw), Some(gp)))
    }
}

/// `(x, w, grad_y) → [grad_x (if asked) ++ grad_w ++ grad_bias ++ grad_gamma ++ grad_beta]`.
struct ConvBnLeakyBwd {
    g: Geom,
    s: Settings,
    saved: Arc<Saved>,
    input_grad: bool,
}

impl CustomOp3 for ConvBnLeakyBwd {
    fn name(&self) -> &'static str {
        "pp-conv-bn-leaky-bwd"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sg: &CpuStorage,
        lg: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.g;
        let (x, w, gy) = (
            super::f32_slice(sx, lx, "conv_bn_leaky", "input")?,
            super::f32_slice(sw, lw, "conv_bn_leaky", "weight")?,
            super::f32_slice(sg, lg, "conv_bn_leaky", "gradient")?,
        );
        let (b, o, ho, wo) = g.out_dims();
        let (z, packed) = (&self.saved.z, &self.saved.packed);
        if gy.len() != z.len() {
            candle_core::bail!("conv_bn_leaky backward: {} gradients for {} outputs", gy.len(), z.len());
        }
        let plane = ho * wo;
        // The LeakyReLU's backward on the recomputed batch-norm output (the forward's formula, the same bits).
        let slope = self.s.slope;
        let mut g_bn = batch_norm::apply(z, o, plane, &packed[..2 * o], &packed[2 * o..], self.s.eps, |t| {
            if t > 0.0 {
                1.0
            } else {
                slope
            }
        });
        for (d, &gv) in g_bn.iter_mut().zip(gy) {
            *d *= gv;
        }
        let gz_affine = batch_norm::backward(z, &g_bn, (b, o, plane), packed, self.s.eps, self.s.train);
        drop(g_bn);
        let (gz, g_affine) = gz_affine.split_at(z.len());
        let gw_bias = conv2d::grad_weight_bias(&g, x, gz);
        let mut out = if self.input_grad {
            conv2d::grad_input(&g, w, gz)
        } else {
            Vec::new()
        };
        out.extend_from_slice(&gw_bias);
        out.extend_from_slice(g_affine);
        let n = out.len();
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }
}

/// `LeakyReLU(BatchNorm(conv2d_padded(x, w, bias, pad)))` with `bias_affine = [bias; gamma; beta]` (`[3, O]`),
/// the LeakyReLU's negative slope `slope`. In training (`train`) the batch norm uses the batch statistics and
/// `running` must be `None`; in evaluation it uses `running = [mean; var]` (`[2, O]`). Returns the output and the
/// statistics it normalised with (`[2, O]`, without gradient).
///
/// f32 on the CPU runs the fused op; any other device or dtype composes [`super::conv2d_padded`],
/// [`super::batch_norm`] and [`super::activation_dropout`].
pub fn conv_bn_leaky(
    x: &Tensor,
    w: &Tensor,
    bias_affine: &Tensor,
    running: Option<&Tensor>,
    (pad, eps, slope, train): (usize, f64, f32, bool),
) -> Result<(Tensor, Tensor)> {
    if running.is_some() == train {
        candle_core::bail!(
            "conv_bn_leaky: training uses the batch statistics and evaluation the running ones (train = {train}, \
             running statistics {})",
            if running.is_some() { "given" } else { "missing" }
        );
    }
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        let running = running.map(|r| r.flatten_all()?.to_vec1::<f32>()).transpose()?;
        let record = Record::default();
        let y = x.contiguous()?.apply_op3(
            &w.contiguous()?,
            &bias_affine.contiguous()?,
            ConvBnLeakyFwd {
                s: Settings { pad, eps, slope, train },
                running,
                record: Arc::clone(&record),
            },
        )?;
        let o = w.dim(0)?;
        let stats = record
            .lock()
            .ok()
            .and_then(|s| s.as_ref().map(|s| s.packed[..2 * o].to_vec()))
            .ok_or_else(|| candle_core::Error::Msg("conv_bn_leaky: the forward left no record".into()))?;
        Ok((y, Tensor::from_vec(stats, (2, o), x.device())?))
    } else {
        let z = super::conv2d_padded(x, w, &bias_affine.get(0)?, pad)?;
        let stats = match running {
            Some(r) => r.clone(),
            None => super::channel_stats(&z)?,
        };
        let y = super::batch_norm(&z, &stats, &bias_affine.narrow(0, 1, 2)?, eps, train)?;
        let y = super::activation_dropout(&y, super::Activation::LeakyRelu { slope }, 0.0, 0, false)?;
        Ok((y, stats))
    }
}
