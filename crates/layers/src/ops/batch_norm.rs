//! Batch normalisation over (batch, height, width) per channel, f32 NCHW on the CPU: one pass for the statistics,
//! one fused normalise-scale-shift pass, and a two-pass backward, instead of candle's chain of transposes,
//! copies and broadcasts.

use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// `(b, c, plane)` of an NCHW (or NC) tensor.
fn dims(l: &Layout) -> Result<(usize, usize, usize)> {
    let d = l.dims();
    if d.len() < 2 {
        candle_core::bail!("batch_norm: input {:?} needs at least 2 dimensions", l.shape());
    }
    Ok((d[0], d[1], d[2..].iter().product()))
}

/// Per-channel sums over all items: `f(channel, plane slices)`.
fn per_channel<T: Send>(
    x: &[f32],
    b: usize,
    c: usize,
    plane: usize,
    f: impl Fn(usize, &mut dyn Iterator<Item = &[f32]>) -> T + Sync,
) -> Vec<T> {
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let mut planes = (0..b).map(|i| &x[(i * c + ch) * plane..(i * c + ch + 1) * plane]);
            f(ch, &mut planes)
        })
        .collect()
}

/// `x → [2, C]`: per-channel mean and biased variance (f64 accumulation).
struct ChannelStats;

impl CustomOp1 for ChannelStats {
    fn name(&self) -> &'static str {
        "pp-channel-stats"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (b, c, plane) = dims(l)?;
        let x = super::f32_slice(s, l, "batch_norm", "input")?;
        Ok((CpuStorage::F32(channel_stats_of(x, b, c, plane)), Shape::from((2, c))))
    }
}

/// `[mean; biased variance]` per channel of `b` items of `c` planes of `plane` values.
pub(super) fn channel_stats_of(x: &[f32], b: usize, c: usize, plane: usize) -> Vec<f32> {
    let n = (b * plane).max(1) as f64;
    let stats = per_channel(x, b, c, plane, |_, planes| {
        // Two passes (mean, then squared deviations) in f64 partial sums: no cancellation for large means.
        let planes: Vec<&[f32]> = planes.collect();
        let sum = |f: &dyn Fn(f32) -> f32| -> f64 {
            planes
                .iter()
                .flat_map(|p| p.chunks(1024))
                .map(|v| f64::from(v.iter().map(|&x| f(x)).sum::<f32>()))
                .sum()
        };
        let mean = sum(&|x| x) / n;
        let m = mean as f32;
        (mean, sum(&|x| (x - m) * (x - m)) / n)
    });
    let mut out = vec![0f32; 2 * c];
    for (ch, (m, v)) in stats.into_iter().enumerate() {
        out[ch] = m as f32;
        out[c + ch] = v as f32;
    }
    out
}

/// `(x, stats [2,C] = mean/var, affine [2,C] = gamma/beta) → y`. With `train`, the backward treats the statistics as
/// functions of `x` (batch statistics); otherwise as constants (running statistics).
struct BatchNormApply {
    eps: f64,
    train: bool,
}

impl CustomOp3 for BatchNormApply {
    fn name(&self) -> &'static str {
        "pp-batch-norm"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        ss: &CpuStorage,
        ls: &Layout,
        sa: &CpuStorage,
        la: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (b, c, plane) = dims(lx)?;
        let (x, st, af) = super::norm_inputs("batch_norm", (sx, lx), (ss, ls), (sa, la), c)?;
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(plane).enumerate().for_each(|(p, yp)| {
            let ch = p % c;
            let scale = af[ch] / (st[c + ch] + self.eps as f32).sqrt();
            let shift = af[c + ch] - st[ch] * scale;
            for (o, v) in yp.iter_mut().zip(&x[p * plane..(p + 1) * plane]) {
                *o = v * scale + shift;
            }
        });
        let _ = b;
        Ok((CpuStorage::F32(y), lx.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        stats: &Tensor,
        affine: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let op = BatchNormGrad {
            eps: self.eps,
            train: self.train,
        };
        let packed = Tensor::cat(&[stats, affine], 0)?;
        let out = x.apply_op3_no_bwd(&grad, &packed, &op)?;
        let (gx, g_affine) = super::split_input_and_affine_grads(&out, x, affine.dim(1)?)?;
        Ok((Some(gx), None, Some(g_affine)))
    }
}

/// `(x, grad_y, [mean; var; gamma; beta]) → [grad_x (flattened) ++ grad_gamma ++ grad_beta]`.
struct BatchNormGrad {
    eps: f64,
    train: bool,
}

impl CustomOp3 for BatchNormGrad {
    fn name(&self) -> &'static str {
        "pp-batch-norm-grad"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sg: &CpuStorage,
        lg: &Layout,
        sp: &CpuStorage,
        lp: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (b, c, plane) = dims(lx)?;
        let (x, g, p) = (
            super::f32_slice(sx, lx, "batch_norm", "input")?,
            super::f32_slice(sg, lg, "batch_norm", "gradient")?,
            super::f32_slice(sp, lp, "batch_norm", "params")?,
        );
        let (mean, var, gamma) = (&p[..c], &p[c..2 * c], &p[2 * c..3 * c]);
        let n = (b * plane) as f64;
        // Per channel: Σ dy and Σ dy·x̂.
        let sums = per_channel_pairs(x, g, b, c, plane, mean, var, self.eps);
        let mut out = vec![0f32; x.len() + 2 * c];
        let (gx, gaff) = out.split_at_mut(x.len());
        for ch in 0..c {
            gaff[ch] = sums[ch].1 as f32;
            gaff[c + ch] = sums[ch].0 as f32;
        }
        gx.par_chunks_mut(plane).enumerate().for_each(|(pi, gp)| {
            let ch = pi % c;
            let inv = 1.0 / (f64::from(var[ch]) + self.eps).sqrt();
            let k = (f64::from(gamma[ch]) * inv) as f32;
            let xs = &x[pi * plane..(pi + 1) * plane];
            let gs = &g[pi * plane..(pi + 1) * plane];
            if self.train {
                let (sdy, sdyx) = sums[ch];
                let (a, bb) = ((sdy / n) as f32, (sdyx / n) as f32);
                let (m, invf) = (mean[ch], inv as f32);
                for ((o, &xv), &dy) in gp.iter_mut().zip(xs).zip(gs) {
                    let xhat = (xv - m) * invf;
                    *o = k * (dy - a - xhat * bb);
                }
            } else {
                for (o, &dy) in gp.iter_mut().zip(gs) {
                    *o = k * dy;
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from(x.len() + 2 * c)))
    }
}

#[allow(clippy::too_many_arguments)]
fn per_channel_pairs(
    x: &[f32],
    g: &[f32],
    b: usize,
    c: usize,
    plane: usize,
    mean: &[f32],
    var: &[f32],
    eps: f64,
) -> Vec<(f64, f64)> {
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let inv = (1.0 / (f64::from(var[ch]) + eps).sqrt()) as f32;
            let m = mean[ch];
            let (mut sdy, mut sdyx) = (0f64, 0f64);
            for i in 0..b {
                let off = (i * c + ch) * plane;
                for (xs, gs) in x[off..off + plane].chunks(1024).zip(g[off..off + plane].chunks(1024)) {
                    let (mut a, mut q) = (0f32, 0f32);
                    for (&xv, &dy) in xs.iter().zip(gs) {
                        a += dy;
                        q += dy * (xv - m) * inv;
                    }
                    sdy += f64::from(a);
                    sdyx += f64::from(q);
                }
            }
            (sdy, sdyx)
        })
        .collect()
}

/// Per-channel `[mean; biased variance]` of an `[B, C, ...]` tensor, as a `[2, C]` tensor without gradient.
pub fn channel_stats(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1_no_bwd(&ChannelStats)
    } else {
        let c = x.dim(1)?;
        let xt = x.transpose(0, 1)?.flatten_from(1)?.contiguous()?;
        let mean = xt.mean(1)?;
        let var = xt.broadcast_sub(&mean.reshape((c, 1))?)?.sqr()?.mean(1)?;
        Tensor::stack(&[mean, var], 0)?.detach().reshape((2, c))
    }
}

/// `y = (x − mean) / sqrt(var + eps) · gamma + beta` per channel, with `stats = [mean; var]` (`[2, C]`, treated as
/// batch statistics of `x` in the backward when `train`, as constants otherwise) and `affine = [gamma; beta]`.
pub fn batch_norm(x: &Tensor, stats: &Tensor, affine: &Tensor, eps: f64, train: bool) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op3(
            &stats.contiguous()?,
            &affine.contiguous()?,
            BatchNormApply { eps, train },
        )
    } else {
        let c = x.dim(1)?;
        let shape: Vec<usize> = (0..x.rank()).map(|d| if d == 1 { c } else { 1 }).collect();
        let (mean, var) = if train {
            // Differentiable batch statistics on the fallback path.
            let xt = x.transpose(0, 1)?.flatten_from(1)?;
            let mean = xt.mean(1)?;
            let var = xt.broadcast_sub(&mean.reshape((c, 1))?)?.sqr()?.mean(1)?;
            (mean, var)
        } else {
            (stats.get(0)?, stats.get(1)?)
        };
        let scale = (affine.get(0)? / (var + eps)?.sqrt()?)?;
        let xn = x.broadcast_sub(&mean.reshape(shape.as_slice())?)?;
        xn.broadcast_mul(&scale.reshape(shape.as_slice())?)?
            .broadcast_add(&affine.get(1)?.reshape(shape.as_slice())?)
    }
}
