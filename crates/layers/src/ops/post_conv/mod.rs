//! The fused tail of a conv block, `MaxPool2×2(LeakyReLU(Dropout(BatchNorm(x))))`, as one custom op: the forward
//! reads the convolution output once and writes only the pooled quarter; the backward recomputes the window
//! maxima and the dropout mask instead of storing four full-size intermediates.
//!
//! Dropout is deterministic: element `i` of a call with seed `s` is kept iff `hash(s, i) ≥ p` (SplitMix64), so the
//! backward regenerates the forward's mask, and a run is reproducible from its seed.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::drop_mask::DropMask;

mod forward;

/// Parameters of one fused call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostConvParams {
    /// Batch-norm epsilon.
    pub eps: f64,
    /// Dropout probability (ignored unless `train`).
    pub dropout: f32,
    /// LeakyReLU negative slope.
    pub slope: f32,
    /// Training mode: batch statistics (their gradient included) and dropout; else running statistics, no dropout.
    pub train: bool,
    /// Seed of this call's dropout mask.
    pub seed: u64,
}

impl PostConvParams {
    /// This call's dropout mask (nothing dropped unless training).
    pub(crate) fn mask(&self) -> DropMask {
        DropMask::of(self.dropout, self.seed, self.train)
    }
}

/// The `[B, C, H, W]` dropout multipliers of a call (for the fallback path and for tests).
pub fn dropout_multipliers(shape: &Shape, params: &PostConvParams) -> Result<Tensor> {
    params.mask().tensor(shape)
}

/// The shapes of one call: `c` planes of `h × w` pooled to `ho × wo`.
pub(in crate::ops) struct Dims {
    c: usize,
    h: usize,
    w: usize,
    ho: usize,
    wo: usize,
}

impl Dims {
    /// The shapes of `[B, C, H, W]` input `shape`, and `B`.
    pub(in crate::ops) fn new(shape: &Shape) -> Result<(usize, Dims)> {
        let (b, c, h, w) = shape.dims4()?;
        if h < 2 || w < 2 {
            candle_core::bail!("post_conv: input {shape:?} is smaller than the 2×2 pooling window");
        }
        Ok((
            b,
            Dims {
                c,
                h,
                w,
                ho: h / 2,
                wo: w / 2,
            },
        ))
    }

    /// Values of the pooled output of `b` items.
    pub(in crate::ops) fn out_len(&self, b: usize) -> usize {
        b * self.c * self.ho * self.wo
    }
}

/// Per-channel `(scale, shift, mean, inv_std)` of the batch norm.
fn channel_coefs(st: &[f32], af: &[f32], c: usize, eps: f64) -> Vec<(f32, f32, f32, f32)> {
    (0..c)
        .map(|ch| {
            let inv = (1.0 / (f64::from(st[c + ch]) + eps).sqrt()) as f32;
            let scale = af[ch] * inv;
            (scale, af[c + ch] - st[ch] * scale, st[ch], inv)
        })
        .collect()
}

/// The forward on slices: `x` (`b` items of `d`), `st = [mean; var]`, `af = [gamma; beta]` → the pooled output
/// and the winners' codes.
pub(in crate::ops) fn forward(
    x: &[f32],
    b: usize,
    d: &Dims,
    st: &[f32],
    af: &[f32],
    p: &PostConvParams,
) -> (Vec<f32>, Vec<u8>) {
    let coefs = channel_coefs(st, af, d.c, p.eps);
    let (plane, oplane) = (d.h * d.w, d.ho * d.wo);
    let mut y = vec![0f32; b * d.c * oplane];
    let mut codes = vec![0u8; y.len()];
    let mask = p.mask();
    y.par_chunks_mut(oplane)
        .zip(codes.par_chunks_mut(oplane))
        .enumerate()
        .for_each_init(
            || forward::Scratch::new(d.wo),
            |scratch, (pi, (yp, cp))| {
                let (scale, shift, _, _) = coefs[pi % d.c];
                crate::simd::dispatch(forward::PlaneForward {
                    x: &x[pi * plane..(pi + 1) * plane],
                    w: d.w,
                    wo: d.wo,
                    scale,
                    shift,
                    slope: p.slope,
                    mask,
                    base: (pi * plane) as u64,
                    y: yp,
                    codes: cp,
                    scratch,
                });
            },
        );
    (y, codes)
}

/// The forward op. It keeps, per pooled output, a code of the window's winner for its backward: bits 0–1 the
/// position in the window, bit 2 set when the winner's pre-activation is negative, bit 3 set when it was dropped.
struct PostConvFwd {
    params: PostConvParams,
    winners: Mutex<Arc<[u8]>>,
}

impl CustomOp3 for PostConvFwd {
    fn name(&self) -> &'static str {
        "pp-post-conv"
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
        let (b, d) = Dims::new(lx.shape())?;
        let (x, st, af) = super::norm_inputs("post_conv", (sx, lx), (ss, ls), (sa, la), d.c)?;
        let p = &self.params;
        let (y, codes) = forward(x, b, &d, st, af, p);
        if let Ok(mut slot) = self.winners.lock() {
            *slot = codes.into();
        }
        Ok((CpuStorage::F32(y), Shape::from((b, d.c, d.ho, d.wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        stats: &Tensor,
        affine: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let packed = Tensor::cat(&[stats, affine], 0)?;
        let winners = self
            .winners
            .lock()
            .map(|w| Arc::clone(&w))
            .unwrap_or_else(|_| Arc::from([]));
        if winners.len() != grad.elem_count() {
            candle_core::bail!("post_conv backward: no forward record of this call");
        }
        let out = x.apply_op3_no_bwd(&grad.contiguous()?, &packed, &PostConvBwd::new(self.params, winners))?;
        let (gx, g_affine) = super::split_input_and_affine_grads(&out, x, affine.dim(1)?)?;
        Ok((Some(gx), None, Some(g_affine)))
    }
}

/// `(x, grad_y, [mean; var; gamma; beta]) → [grad_x (flattened) ++ grad_gamma ++ grad_beta]`.
pub(in crate::ops) struct PostConvBwd {
    params: PostConvParams,
    winners: Arc<[u8]>,
    /// The kept elements' dropout scale, worked out once (it was once per window, each with a libm `round`).
    kept: f32,
}

impl PostConvBwd {
    /// The backward of a forward call with `params` whose winners' codes are `winners`.
    pub(in crate::ops) fn new(params: PostConvParams, winners: Arc<[u8]>) -> PostConvBwd {
        PostConvBwd {
            params,
            winners,
            kept: params.mask().kept(),
        }
    }

    /// For the pooled output at (i, j) of a plane with code `c`: the winner's index in the plane and the gradient
    /// with respect to the batch-norm output there.
    #[inline]
    fn winner(&self, d: &Dims, i: usize, j: usize, c: u8, gy: f32) -> (usize, f32) {
        let w = usize::from(c & 3);
        let k = (2 * i + (w >> 1)) * d.w + 2 * j + (w & 1);
        let slope = if c & 4 == 0 { 1.0 } else { self.params.slope };
        let m = if c & 8 != 0 { 0.0 } else { self.kept };
        (k, gy * slope * m)
    }

    /// The backward on slices: `x` (`b` items of `d`), the output gradient `g`, `pk = [mean; var; gamma; beta]`
    /// → `[grad_x ++ grad_gamma ++ grad_beta]`.
    pub(in crate::ops) fn backward(&self, x: &[f32], g: &[f32], b: usize, d: &Dims, pk: &[f32]) -> Result<Vec<f32>> {
        let c = d.c;
        let p = &self.params;
        if g.len() != d.out_len(b) || pk.len() != 4 * c || x.len() != b * c * d.h * d.w {
            candle_core::bail!(
                "post_conv backward: {} gradients, {} params and {} inputs do not fit {b} items of {c} planes of {} x {}",
                g.len(),
                pk.len(),
                x.len(),
                d.h,
                d.w
            );
        }
        if self.winners.len() != g.len() {
            candle_core::bail!(
                "post_conv backward: {} winner codes for {} gradients",
                self.winners.len(),
                g.len()
            );
        }
        let coefs = channel_coefs(&pk[..2 * c], &pk[2 * c..], c, p.eps);
        let gamma = &pk[2 * c..3 * c];
        let (plane, oplane) = (d.h * d.w, d.ho * d.wo);
        // Pass 1: per channel Σ dbn and Σ dbn·x̂ (dbn is non-zero only at window winners).
        let sums: Vec<(f64, f64)> = (0..c)
            .into_par_iter()
            .map(|ch| {
                let (_, _, mean, inv) = coefs[ch];
                let (mut s1, mut s2) = (0f64, 0f64);
                for item in 0..b {
                    let pi = item * c + ch;
                    let xp = &x[pi * plane..(pi + 1) * plane];
                    let gp = &g[pi * oplane..(pi + 1) * oplane];
                    let cp = &self.winners[pi * oplane..(pi + 1) * oplane];
                    let (mut a1, mut a2) = (0f32, 0f32);
                    for i in 0..d.ho {
                        for j in 0..d.wo {
                            let o = i * d.wo + j;
                            let (k, dbn) = self.winner(d, i, j, cp[o], gp[o]);
                            a1 += dbn;
                            a2 += dbn * (xp[k] - mean) * inv;
                        }
                        s1 += f64::from(a1);
                        s2 += f64::from(a2);
                        (a1, a2) = (0.0, 0.0);
                    }
                }
                (s1, s2)
            })
            .collect();
        let n = (b * plane) as f64;
        let mut out = vec![0f32; x.len() + 2 * c];
        let (gx, gaff) = out.split_at_mut(x.len());
        for ch in 0..c {
            gaff[ch] = sums[ch].1 as f32;
            gaff[c + ch] = sums[ch].0 as f32;
        }
        // Pass 2: grad_x = γ·inv·(dbn − mean(dbn) − x̂·mean(dbn·x̂)) in training, γ·inv·dbn otherwise.
        gx.par_chunks_mut(plane).enumerate().for_each(|(pi, gxp)| {
            let ch = pi % c;
            let (_, _, mean, inv) = coefs[ch];
            let k_ch = gamma[ch] * inv;
            let xp = &x[pi * plane..(pi + 1) * plane];
            let gp = &g[pi * oplane..(pi + 1) * oplane];
            let cp = &self.winners[pi * oplane..(pi + 1) * oplane];
            let (a, bb) = if p.train {
                ((sums[ch].0 / n) as f32, (sums[ch].1 / n) as f32)
            } else {
                (0.0, 0.0)
            };
            if p.train {
                for (o, &xv) in gxp.iter_mut().zip(xp) {
                    *o = -k_ch * (a + (xv - mean) * inv * bb);
                }
            }
            for i in 0..d.ho {
                for j in 0..d.wo {
                    let o = i * d.wo + j;
                    let (k, dbn) = self.winner(d, i, j, cp[o], gp[o]);
                    gxp[k] += k_ch * dbn;
                }
            }
        });
        Ok(out)
    }
}

impl CustomOp3 for PostConvBwd {
    fn name(&self) -> &'static str {
        "pp-post-conv-bwd"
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
        let (b, d) = Dims::new(lx.shape())?;
        let (x, g, pk) = (
            super::f32_slice(sx, lx, "post_conv", "input")?,
            super::f32_slice(sg, lg, "post_conv", "gradient")?,
            super::f32_slice(sp, lp, "post_conv", "params")?,
        );
        let out = self.backward(x, g, b, &d, pk).map_err(|e| {
            e.context(format!(
                "gradient {:?}, params {:?}, input {:?}",
                lg.shape(),
                lp.shape(),
                lx.shape()
            ))
        })?;
        let n = out.len();
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }
}

/// `MaxPool2×2(LeakyReLU(Dropout(BatchNorm(x))))` with `stats = [mean; var]` (`[2, C]`, batch statistics when
/// `params.train`, running statistics otherwise) and `affine = [gamma; beta]`.
///
/// # Shapes
/// `x: [B, C, H, W]` → `[B, C, H/2, W/2]` (floor).
pub fn bn_dropout_leaky_pool(x: &Tensor, stats: &Tensor, affine: &Tensor, params: &PostConvParams) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op3(
            &stats.contiguous()?,
            &affine.contiguous()?,
            PostConvFwd {
                params: *params,
                winners: Mutex::new(Arc::from([])),
            },
        )
    } else {
        let h = super::batch_norm(x, stats, affine, params.eps, params.train)?;
        let h = if params.train && params.dropout > 0.0 {
            let m = dropout_multipliers(x.shape(), params)?
                .to_device(x.device())?
                .to_dtype(x.dtype())?;
            (h * m)?
        } else {
            h
        };
        super::max_pool2x2(&candle_nn::ops::leaky_relu(&h, f64::from(params.slope))?)
    }
}
