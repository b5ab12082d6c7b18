//! A whole Table I block as one custom op: convolution with bias, then batch norm, dropout, LeakyReLU and the 2×2
//! max pool (the fused tail of [`super::bn_dropout_leaky_pool`]).
//!
//! As two ops, candle's backward hands the convolution output's gradient, the block's largest tensor (9.6 M values
//! for the first block at 200 px, batch 32), from one op to the other through its gradient store: a zero-filled
//! tensor of that size plus an add, before the convolution's backward reads it. Here that gradient is one buffer
//! inside the op's backward: the tail's backward writes it, the convolution's weight, bias and input gradients read
//! it. The passes are the same functions as the two ops', so the results equal theirs.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};

use super::conv2d::{self, Geom};
use super::post_conv::{self, Dims, PostConvBwd, PostConvParams};

/// What the forward keeps for the backward.
struct Saved {
    /// The convolution output, `[B, O, ho, wo]` (the tail's input).
    z: Vec<f32>,
    /// The tail's winner codes.
    codes: Arc<[u8]>,
    /// `[mean; var; gamma; beta]` as the forward used them.
    packed: Vec<f32>,
}

/// A forward call's record, shared between the op (for its backward) and the caller (for the statistics).
type Record = Arc<Mutex<Option<Arc<Saved>>>>;

/// `(x [B,C,H,W], w [O,C,K,K], [bias; gamma; beta] [3,O]) → [B, O, (H−K+1)/2, (W−K+1)/2]`.
struct ConvTailFwd {
    params: PostConvParams,
    /// Running `[mean; var]` (evaluation); `None`: the batch statistics (training).
    running: Option<Vec<f32>>,
    record: Record,
}

/// The inputs' shapes and data: input, weight, `[bias; gamma; beta]`.
type Inputs<'a> = (Geom, &'a [f32], &'a [f32], &'a [f32]);

/// The three inputs' data, checked against each other.
fn inputs<'a>(
    (sx, lx): (&'a CpuStorage, &Layout),
    (sw, lw): (&'a CpuStorage, &Layout),
    (sp, lp): (&'a CpuStorage, &Layout),
) -> Result<Inputs<'a>> {
    let g = Geom::new(lx.shape(), lw.shape(), 0)?;
    let o = g.out_dims().1;
    let (x, w, p) = (
        super::f32_slice(sx, lx, "conv_tail", "input")?,
        super::f32_slice(sw, lw, "conv_tail", "weight")?,
        super::f32_slice(sp, lp, "conv_tail", "bias and affine")?,
    );
    if p.len() != 3 * o {
        candle_core::bail!(
            "conv_tail: [bias; gamma; beta] {:?} does not hold 3 x {} values for kernel {:?}",
            lp.shape(),
            o,
            lw.shape()
        );
    }
    Ok((g, x, w, p))
}

impl CustomOp3 for ConvTailFwd {
    fn name(&self) -> &'static str {
        "pp-conv-tail"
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
        let (g, x, w, p) = inputs((sx, lx), (sw, lw), (sp, lp))?;
        let (b, o, ho, wo) = g.out_dims();
        let (bias, affine) = p.split_at(o);
        let z = conv2d::forward(&g, x, w, bias);
        let (_, d) = Dims::new(&Shape::from((b, o, ho, wo)))?;
        let stats = match &self.running {
            Some(r) if r.len() == 2 * o => r.clone(),
            Some(r) => candle_core::bail!("conv_tail: {} running statistics for {o} channels", r.len()),
            None => super::batch_norm::channel_stats_of(&z, b, o, ho * wo),
        };
        let (y, codes) = post_conv::forward(&z, b, &d, &stats, affine, &self.params);
        let mut packed = stats;
        packed.extend_from_slice(affine);
        if let Ok(mut slot) = self.record.lock() {
            *slot = Some(Arc::new(Saved {
                z,
                codes: codes.into(),
                packed,
            }));
        }
        Ok((CpuStorage::F32(y), Shape::from((b, o, ho / 2, wo / 2))))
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
            candle_core::bail!("conv_tail backward: no forward record of this call");
        };
        let g = Geom::new(x.shape(), w.shape(), 0)?;
        let input_grad = x.track_op();
        let out = x.apply_op3_no_bwd(
            w,
            &grad.contiguous()?,
            &ConvTailBwd {
                g,
                params: self.params,
                saved,
                input_grad,
            },
        )?;
        let (gx, gw, rest) = conv2d::unpack_grads(&out, x, w, input_grad)?;
        let o = g.out_dims().1;
        let gp = rest.narrow(0, 0, 3 * o)?.reshape((3, o))?;
        Ok((gx, Some(gw), Some(gp)))
    }
}

/// `(x, w, grad_y) → [grad_x (if asked) ++ grad_w ++ grad_bias ++ grad_gamma ++ grad_beta]`.
struct ConvTailBwd {
    g: Geom,
    params: PostConvParams,
    saved: Arc<Saved>,
    /// Whether the block's input needs its gradient (not the first block's image).
    input_grad: bool,
}

impl CustomOp3 for ConvTailBwd {
    fn name(&self) -> &'static str {
        "pp-conv-tail-bwd"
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
            super::f32_slice(sx, lx, "conv_tail", "input")?,
            super::f32_slice(sw, lw, "conv_tail", "weight")?,
            super::f32_slice(sg, lg, "conv_tail", "gradient")?,
        );
        let s = &self.saved;
        let (b, d) = Dims::new(&Shape::from(g.out_dims()))?;
        let tail = PostConvBwd::new(self.params, Arc::clone(&s.codes));
        let gz_affine = tail.backward(&s.z, gy, b, &d, &s.packed)?;
        let (gz, g_affine) = gz_affine.split_at(s.z.len());
        let mut out = conv2d::grads(&g, x, w, gz, self.input_grad);
        out.extend_from_slice(g_affine);
        let n = out.len();
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }
}

/// One block: `MaxPool2×2(LeakyReLU(Dropout(BatchNorm(conv2d(x, w) + bias))))`, with `bias_affine = [bias; gamma;
/// beta]` (`[3, O]`). In training (`params.train`) the batch norm uses the batch statistics and `running` must be
/// `None`; in evaluation it uses `running = [mean; var]` (`[2, O]`). Returns the pooled output and the statistics
/// it normalised with (`[2, O]`, without gradient), from which the caller updates its running statistics.
///
/// f32 on the CPU runs the fused op; any other device or dtype composes [`super::conv2d`],
/// [`super::channel_stats`] and [`super::bn_dropout_leaky_pool`].
///
/// # Shapes
/// `x: [B, C, H, W]`, `w: [O, C, K, K]` → `[B, O, (H−K+1)/2, (W−K+1)/2]`.
pub fn conv_bn_dropout_leaky_pool(
    x: &Tensor,
    w: &Tensor,
    bias_affine: &Tensor,
    running: Option<&Tensor>,
    params: &PostConvParams,
) -> Result<(Tensor, Tensor)> {
    if running.is_some() == params.train {
        candle_core::bail!(
            "conv_tail: training uses the batch statistics and evaluation the running ones (train = {}, running \
             statistics {})",
            params.train,
            if running.is_some() { "given" } else { "missing" }
        );
    }
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        let running = running.map(|r| r.flatten_all()?.to_vec1::<f32>()).transpose()?;
        let record = Record::default();
        let y = x.contiguous()?.apply_op3(
            &w.contiguous()?,
            &bias_affine.contiguous()?,
            ConvTailFwd {
                params: *params,
                running,
                record: Arc::clone(&record),
            },
        )?;
        let o = w.dim(0)?;
        let stats = record
            .lock()
            .ok()
            .and_then(|s| s.as_ref().map(|s| s.packed[..2 * o].to_vec()))
            .ok_or_else(|| candle_core::Error::Msg("conv_tail: the forward left no record".into()))?;
        Ok((y, Tensor::from_vec(stats, (2, o), x.device())?))
    } else {
        let z = super::conv2d(x, w, &bias_affine.get(0)?)?;
        let stats = match running {
            Some(r) => r.clone(),
            None => super::channel_stats(&z)?,
        };
        let y = super::bn_dropout_leaky_pool(&z, &stats, &bias_affine.narrow(0, 1, 2)?, params)?;
        Ok((y, stats))
    }
}
