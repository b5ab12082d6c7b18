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
///
/// One read of `x`: each plane's sum, then its squared deviations from its own mean while the plane is in cache
/// (planes in parallel), then per channel the planes' moments combined in item order in f64 (Chan et al.'s
/// pairwise update), so the bits do not depend on the thread count. Deviations from each plane's mean keep the
/// variance of a large-mean channel exact, as two passes over the whole channel did; those two passes (a
/// closure call per value, not vectorised) took 26 ms for the first block's output at 100 px, batch 320 (90 MB).
pub(super) fn channel_stats_of(x: &[f32], b: usize, c: usize, plane: usize) -> Vec<f32> {
    let moments: Vec<(f64, f64)> = if plane == 0 {
        vec![(0.0, 0.0); b * c]
    } else {
        x.par_chunks_exact(plane).map(plane_moments).collect()
    };
    let n_plane = plane as f64;
    let n = (b * plane).max(1) as f64;
    let mut out = vec![0f32; 2 * c];
    for ch in 0..c {
        let planes = || (0..b).map(|i| moments[i * c + ch]);
        let mean = planes().map(|(m, _)| m * n_plane).sum::<f64>() / n;
        let m2: f64 = planes().map(|(m, m2)| m2 + n_plane * (m - mean) * (m - mean)).sum();
        out[ch] = mean as f32;
        out[c + ch] = (m2 / n) as f32;
    }
    out
}

/// One plane's mean and sum of squared deviations from it (`M2`), in f64: a first pass for a rough mean `m0`,
/// then the sums of `v − m0` and its square, small values whose f32 sums stay accurate however large the mean
/// (the shifted-data formula `M2 = Σd² − (Σd)²/n`).
fn plane_moments(p: &[f32]) -> (f64, f64) {
    let n = p.len() as f64;
    let m0 = (super::sums::sum(p) / n) as f32;
    let (s1, s2) = super::sums::shifted_sums(p, m0);
    (f64::from(m0) + s1 / n, (s2 - s1 * s1 / n).max(0.0))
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
            (0..b).fold((0f64, 0f64), |(sdy, sdyx), i| {
                let off = (i * c + ch) * plane;
                let (a, q) = super::sums::pair_sums(&x[off..off + plane], &g[off..off + plane], |xv, dy| {
                    (dy, dy * (xv - m) * inv)
                });
                (sdy + a, sdyx + q)
            })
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

#[cfg(test)]
mod tests {
    use super::channel_stats_of;

    /// Mean and biased variance of channel `ch` in f64, two passes over its values.
    fn reference(x: &[f32], (b, c, plane): (usize, usize, usize), ch: usize) -> (f64, f64) {
        let vals: Vec<f64> = (0..b)
            .flat_map(|i| x[(i * c + ch) * plane..][..plane].iter().map(|&v| f64::from(v)))
            .collect();
        let n = vals.len() as f64;
        let mean = vals.iter().sum::<f64>() / n;
        (mean, vals.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n)
    }

    #[test]
    fn stats_match_two_f64_passes_for_large_means_and_any_thread_count() {
        // Planes shorter than the 16 lanes, not a multiple of them, longer than a chunk of 1024; channels with a
        // mean of 10⁴ and a spread of 10⁻² (the variance of f32 values that large is 8 orders below the mean's
        // square), planes of different means within a channel.
        let mut state = 99u64;
        for (b, c, plane) in [(3usize, 2usize, 5usize), (4, 3, 37), (2, 2, 2500)] {
            let x: Vec<f32> = (0..b * c * plane)
                .map(|i| {
                    state = seeded::mix(state, 1);
                    let u = (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
                    let (item, ch) = (i / (c * plane), i / plane % c);
                    match ch {
                        0 => 1e4 + 1e-2 * u,
                        1 => u * (1.0 + item as f32),
                        _ => 3.0 * item as f32 + u,
                    }
                })
                .collect();
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("pool");
                pool.install(|| channel_stats_of(&x, b, c, plane))
            };
            let got = run(1);
            assert_eq!(got, run(3), "{b}x{c}x{plane}: thread count changed the bits");
            for ch in 0..c {
                let (mean, var) = reference(&x, (b, c, plane), ch);
                let (gm, gv) = (f64::from(got[ch]), f64::from(got[c + ch]));
                assert!(
                    (gm - mean).abs() <= 1e-6 * mean.abs().max(1.0),
                    "{b}x{c}x{plane} ch {ch}: mean {gm} vs {mean}"
                );
                assert!(
                    (gv - var).abs() <= 1e-4 * var,
                    "{b}x{c}x{plane} ch {ch}: var {gv} vs {var}"
                );
            }
        }
    }
}
