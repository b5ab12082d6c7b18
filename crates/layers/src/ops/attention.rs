//! Scaled dot-product attention with dropout on its weights as one custom op, for the trajectory model's small
//! sequences (10 steps, 4 heads of 13): `ctx = dropout(softmax(q kᵀ / √d_h + mask)) v`, every head at once.
//!
//! The queries come in and the context goes out in the model's `[B, T, D]` layout (head `h` is columns
//! `h·d_h ..`), so the head split of the queries and the merge of the context are index arithmetic, not copies.
//! The backward recomputes the softmax from `q` and `k` (a 10 × 10 matrix per head) and regenerates the dropout
//! mask from its seed; it replaces the dozen candle ops of the composed attention (two batched products, the
//! softmax's five, the scaling, the mask, the dropout, two transposes) and their backward nodes.

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::drop_mask::DropMask;

/// Sizes of one call: `q [b, tq, h·dh]`, `k, v [b, h, tk, dh]`.
#[derive(Debug, Clone, Copy)]
struct Dims {
    b: usize,
    h: usize,
    tq: usize,
    tk: usize,
    dh: usize,
}

impl Dims {
    fn new(q: &Shape, k: &Shape, v: &Shape, heads: usize) -> Result<Dims> {
        let (b, tq, d) = q.dims3()?;
        let (bk, h, tk, dh) = k.dims4()?;
        if bk != b || h != heads || h * dh != d || v.dims() != k.dims() {
            candle_core::bail!("attention: queries {q:?} do not match keys {k:?} / values {v:?} over {heads} heads");
        }
        Ok(Dims { b, h, tq, tk, dh })
    }

    fn d(&self) -> usize {
        self.h * self.dh
    }
}

/// The op's constants: head count, score scale, an optional additive `[tq, tk]` mask, the weights' dropout.
#[derive(Clone)]
struct Spec {
    heads: usize,
    scale: f32,
    mask: Option<Vec<f32>>,
    drop: DropMask,
}

impl Spec {
    /// The softmax row `p[..tk]` of query `i` of head `(bi, hi)` (before dropout), from the scores.
    #[inline]
    fn probs(&self, d: Dims, q_row: &[f32], k_head: &[f32], i: usize, p: &mut [f32]) {
        let mut max = f32::NEG_INFINITY;
        for (j, pj) in p.iter_mut().enumerate() {
            let kj = &k_head[j * d.dh..(j + 1) * d.dh];
            let mut s = q_row.iter().zip(kj).map(|(a, b)| a * b).sum::<f32>() * self.scale;
            if let Some(m) = &self.mask {
                s += m[i * d.tk + j];
            }
            *pj = s;
            max = max.max(s);
        }
        let mut sum = 0f32;
        for pj in p.iter_mut() {
            *pj = (*pj - max).exp();
            sum += *pj;
        }
        let inv = 1.0 / sum;
        p.iter_mut().for_each(|pj| *pj *= inv);
    }
}

/// Batch items per task: calls with fewer than two run on the calling thread.
fn items_per_task(d: Dims) -> usize {
    let per_item = d.h * d.tq * d.tk * d.dh;
    (1 << 16) / per_item.max(1) + 1
}

/// Forward: `(q, k, v) → ctx [b, tq, d]`.
struct AttnFwd(Spec);

impl CustomOp3 for AttnFwd {
    fn name(&self) -> &'static str {
        "pp-attention"
    }

    fn cpu_fwd(
        &self,
        sq: &CpuStorage,
        lq: &Layout,
        sk: &CpuStorage,
        lk: &Layout,
        sv: &CpuStorage,
        lv: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let spec = &self.0;
        let d = Dims::new(lq.shape(), lk.shape(), lv.shape(), spec.heads)?;
        spec.check_mask(d)?;
        let q = super::f32_slice(sq, lq, "attention", "queries")?;
        let k = super::f32_slice(sk, lk, "attention", "keys")?;
        let v = super::f32_slice(sv, lv, "attention", "values")?;
        let (dm, head) = (d.d(), d.tk * d.dh);
        let mut ctx = vec![0f32; d.b * d.tq * dm];
        let item = |bi: usize, out: &mut [f32]| {
            let mut p = vec![0f32; d.tk];
            let mut m = vec![0f32; d.tk];
            for hi in 0..d.h {
                let kh = &k[(bi * d.h + hi) * head..][..head];
                let vh = &v[(bi * d.h + hi) * head..][..head];
                for i in 0..d.tq {
                    let q_row = &q[(bi * d.tq + i) * dm + hi * d.dh..][..d.dh];
                    spec.probs(d, q_row, kh, i, &mut p);
                    spec.drop.fill((((bi * d.h + hi) * d.tq + i) * d.tk) as u64, &mut m);
                    let o = &mut out[i * dm + hi * d.dh..][..d.dh];
                    for j in 0..d.tk {
                        let w = p[j] * m[j];
                        o.iter_mut()
                            .zip(&vh[j * d.dh..(j + 1) * d.dh])
                            .for_each(|(o, v)| *o += w * v);
                    }
                }
            }
        };
        let per = items_per_task(d);
        if d.b >= 2 * per && rayon::current_num_threads() > 1 {
            ctx.par_chunks_mut(per * d.tq * dm).enumerate().for_each(|(c, out)| {
                for (n, o) in out.chunks_mut(d.tq * dm).enumerate() {
                    item(c * per + n, o);
                }
            });
        } else {
            for (bi, o) in ctx.chunks_mut(d.tq * dm).enumerate() {
                item(bi, o);
            }
        }
        Ok((CpuStorage::F32(ctx), lq.shape().clone()))
    }

    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let d = Dims::new(q.shape(), k.shape(), v.shape(), self.0.heads)?;
        // The queries and the output gradient share a shape: one input of the backward op holds both.
        let qg = Tensor::stack(&[q, &grad.contiguous()?], 0)?;
        let packed = qg.apply_op3_no_bwd(k, v, &AttnBwd(self.0.clone()))?;
        let nq = d.b * d.tq * d.d();
        let nk = d.b * d.h * d.tk * d.dh;
        Ok((
            Some(packed.narrow(0, 0, nq)?.reshape(q.shape())?),
            Some(packed.narrow(0, nq, nk)?.reshape(k.shape())?),
            Some(packed.narrow(0, nq + nk, nk)?.reshape(v.shape())?),
        ))
    }
}

impl Spec {
    fn check_mask(&self, d: Dims) -> Result<()> {
        match &self.mask {
            Some(m) if m.len() != d.tq * d.tk => {
                candle_core::bail!("attention: mask of {} values for {} × {} scores", m.len(), d.tq, d.tk)
            }
            _ => Ok(()),
        }
    }
}

/// Backward: `([q; g], k, v) → [dq ++ dk ++ dv]`.
struct AttnBwd(Spec);

impl CustomOp3 for AttnBwd {
    fn name(&self) -> &'static str {
        "pp-attention-grad"
    }

    fn cpu_fwd(
        &self,
        sqg: &CpuStorage,
        lqg: &Layout,
        sk: &CpuStorage,
        lk: &Layout,
        sv: &CpuStorage,
        lv: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let spec = &self.0;
        let qg_dims = lqg.shape().dims();
        if qg_dims.len() != 4 || qg_dims[0] != 2 {
            candle_core::bail!("attention backward: expected [2, B, T, D] queries and gradient, got {qg_dims:?}");
        }
        let q_shape = Shape::from(&qg_dims[1..]);
        let d = Dims::new(&q_shape, lk.shape(), lv.shape(), spec.heads)?;
        spec.check_mask(d)?;
        let qg = super::f32_slice(sqg, lqg, "attention", "queries and gradient")?;
        let k = super::f32_slice(sk, lk, "attention", "keys")?;
        let v = super::f32_slice(sv, lv, "attention", "values")?;
        let (dm, head) = (d.d(), d.tk * d.dh);
        let nq = d.b * d.tq * dm;
        let (q, g) = qg.split_at(nq);
        let nk = d.b * d.h * head;
        let mut out = vec![0f32; nq + 2 * nk];
        let (dq, dkv) = out.split_at_mut(nq);
        let (dk, dv) = dkv.split_at_mut(nk);
        // One batch item: its rows of dq, its heads of dk and dv.
        let item = |bi: usize, dq: &mut [f32], dk: &mut [f32], dv: &mut [f32]| {
            let (mut p, mut m, mut dp) = (vec![0f32; d.tk], vec![0f32; d.tk], vec![0f32; d.tk]);
            for hi in 0..d.h {
                let kh = &k[(bi * d.h + hi) * head..][..head];
                let vh = &v[(bi * d.h + hi) * head..][..head];
                let dkh = &mut dk[hi * head..][..head];
                let dvh = &mut dv[hi * head..][..head];
                for i in 0..d.tq {
                    let row = (bi * d.tq + i) * dm + hi * d.dh;
                    let (q_row, g_row) = (&q[row..][..d.dh], &g[row..][..d.dh]);
                    spec.probs(d, q_row, kh, i, &mut p);
                    spec.drop.fill((((bi * d.h + hi) * d.tq + i) * d.tk) as u64, &mut m);
                    // dP = (g vᵀ) ⊙ mask; dv += (p ⊙ mask)ᵀ g.
                    let mut dot = 0f32;
                    for j in 0..d.tk {
                        let vj = &vh[j * d.dh..(j + 1) * d.dh];
                        dp[j] = g_row.iter().zip(vj).map(|(a, b)| a * b).sum::<f32>() * m[j];
                        dot += dp[j] * p[j];
                        let w = p[j] * m[j];
                        dvh[j * d.dh..(j + 1) * d.dh]
                            .iter_mut()
                            .zip(g_row)
                            .for_each(|(o, g)| *o += w * g);
                    }
                    // dS = p ⊙ (dP − ⟨dP, p⟩), then dq = scale · dS k and dk += scale · dSᵀ q.
                    let dq_row = &mut dq[i * dm + hi * d.dh..][..d.dh];
                    for j in 0..d.tk {
                        let ds = p[j] * (dp[j] - dot) * spec.scale;
                        if ds == 0.0 {
                            continue;
                        }
                        let kj = &kh[j * d.dh..(j + 1) * d.dh];
                        dq_row.iter_mut().zip(kj).for_each(|(o, k)| *o += ds * k);
                        dkh[j * d.dh..(j + 1) * d.dh]
                            .iter_mut()
                            .zip(q_row)
                            .for_each(|(o, q)| *o += ds * q);
                    }
                }
            }
        };
        let per = items_per_task(d);
        let (q_item, kv_item) = (d.tq * dm, d.h * head);
        if d.b >= 2 * per && rayon::current_num_threads() > 1 {
            dq.par_chunks_mut(per * q_item)
                .zip(dk.par_chunks_mut(per * kv_item))
                .zip(dv.par_chunks_mut(per * kv_item))
                .enumerate()
                .for_each(|(c, ((dq, dk), dv))| {
                    for n in 0..dq.len() / q_item {
                        item(
                            c * per + n,
                            &mut dq[n * q_item..][..q_item],
                            &mut dk[n * kv_item..][..kv_item],
                            &mut dv[n * kv_item..][..kv_item],
                        );
                    }
                });
        } else {
            for bi in 0..d.b {
                item(
                    bi,
                    &mut dq[bi * q_item..][..q_item],
                    &mut dk[bi * kv_item..][..kv_item],
                    &mut dv[bi * kv_item..][..kv_item],
                );
            }
        }
        let n = out.len();
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }
}

/// Attention of the queries `q [B, Tq, H·dh]` (already projected, heads side by side) over the split-head keys
/// and values `k, v [B, H, Tk, dh]`, with an optional additive mask `[Tq, Tk]` and dropout `dropout` on the
/// weights with mask seed `seed` (none unless `train`); the context `[B, Tq, H·dh]`, heads side by side.
///
/// The dropout mask is that of a [`crate::dropout::SeededDropout`] call on the `[B, H, Tq, Tk]` weights with the
/// same seed. On the CPU in f32, the custom op above; on any other device or dtype, the same attention composed
/// of candle's ops (`composed` below).
pub fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: usize,
    mask: Option<&Tensor>,
    (dropout, seed, train): (f32, u64, bool),
) -> Result<Tensor> {
    let d = Dims::new(q.shape(), k.shape(), v.shape(), heads)?;
    let drop = DropMask::of(dropout, seed, train);
    let scale = 1.0 / (d.dh as f32).sqrt();
    if !(q.device().is_cpu() && q.dtype() == candle_core::DType::F32) {
        return composed((q, k, v), d, mask, scale, drop, train);
    }
    let mask = match mask {
        Some(m) => Some(m.to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1::<f32>()?),
        None => None,
    };
    let spec = Spec {
        heads,
        scale,
        mask,
        drop,
    };
    q.contiguous()?
        .apply_op3(&k.contiguous()?, &v.contiguous()?, AttnFwd(spec))
}

/// The attention of [`attention`] from candle's ops, for devices and dtypes the custom op does not take: split
/// heads, scaled scores plus the mask, softmax (candle's fused last-dim kernel in inference, which has no
/// backward), the dropout multipliers, the product with the values, merged heads.
fn composed(
    (q, k, v): (&Tensor, &Tensor, &Tensor),
    d: Dims,
    mask: Option<&Tensor>,
    scale: f32,
    drop: DropMask,
    train: bool,
) -> Result<Tensor> {
    let q = q.reshape((d.b, d.tq, d.h, d.dh))?.transpose(1, 2)?.contiguous()?;
    let mut scores = (q.matmul(&k.t()?)? * f64::from(scale))?;
    if let Some(m) = mask {
        scores = scores.broadcast_add(&m.to_dtype(scores.dtype())?)?;
    }
    let probs = if train {
        candle_nn::ops::softmax(&scores, candle_core::D::Minus1)?
    } else {
        candle_nn::ops::softmax_last_dim(&scores)?
    };
    let weights = if drop.is_identity() {
        probs
    } else {
        (&probs
            * drop
                .tensor(probs.shape())?
                .to_device(probs.device())?
                .to_dtype(probs.dtype())?)?
    };
    weights.matmul(v)?.transpose(1, 2)?.reshape((d.b, d.tq, d.d()))
}
