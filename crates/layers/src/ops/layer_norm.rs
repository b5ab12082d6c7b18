//! Layer norm over the last dimension as one custom op with its backward, `y = (x − μ) / √(σ² + ε) · γ + β` per
//! row. candle-nn's fused `layer_norm` has no backward and its differentiable `layer_norm_slow` is ten ops
//! (measured 2.5× PyTorch's backward at the trajectory model's `[80, 52]`, `bench-models --ops`).
//!
//! The backward recomputes each row's mean and inverse deviation (a row is one model width, 52 values) and returns
//! `dx = σ⁻¹ (ĝ − mean(ĝ) − x̂ · mean(ĝ x̂))` with `ĝ = g γ`, `dγ = Σ g x̂` and `dβ = Σ g` over rows.

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// Rows per task; the parameter gradients are summed per block of this many rows, then over blocks in order, so
/// the bits depend on the shape only, never on the thread count.
const ROWS_PER_TASK: usize = 256;

/// The mean and `1 / √(σ² + ε)` of one row (two passes, f32).
#[inline]
fn moments(row: &[f32], eps: f32) -> (f32, f32) {
    let n = row.len() as f32;
    let mean = row.iter().sum::<f32>() / n;
    let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + eps).sqrt())
}

fn width(x: &Shape, w: &Layout, b: &Layout) -> Result<usize> {
    let d = *x.dims().last().unwrap_or(&0);
    if d == 0 || w.shape().elem_count() != d || b.shape().elem_count() != d {
        candle_core::bail!(
            "layer_norm: input {x:?} does not end in the weight's {:?} / bias's {:?} width",
            w.shape(),
            b.shape()
        );
    }
    Ok(d)
}

/// Forward: `(x [.., d], γ [d], β [d]) → y`.
struct LayerNormFwd {
    eps: f32,
}

impl CustomOp3 for LayerNormFwd {
    fn name(&self) -> &'static str {
        "pp-layer-norm"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = width(lx.shape(), lw, lb)?;
        let x = super::f32_slice(sx, lx, "layer_norm", "input")?;
        let w = super::f32_slice(sw, lw, "layer_norm", "weight")?;
        let b = super::f32_slice(sb, lb, "layer_norm", "bias")?;
        let mut y = vec![0f32; x.len()];
        let run = |x: &[f32], y: &mut [f32]| {
            for (xr, yr) in x.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
                let (mean, inv) = moments(xr, self.eps);
                for (((o, &v), &g), &b) in yr.iter_mut().zip(xr).zip(w).zip(b) {
                    *o = (v - mean) * inv * g + b;
                }
            }
        };
        let block = ROWS_PER_TASK * d;
        if x.len() >= 2 * block && rayon::current_num_threads() > 1 {
            x.par_chunks(block)
                .zip(y.par_chunks_mut(block))
                .for_each(|(x, y)| run(x, y));
        } else {
            run(x, &mut y);
        }
        Ok((CpuStorage::F32(y), lx.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let d = w.elem_count();
        let n = x.elem_count();
        let packed = x.apply_op3_no_bwd(w, &grad.contiguous()?, &LayerNormBwd { eps: self.eps })?;
        Ok((
            Some(packed.narrow(0, 0, n)?.reshape(x.shape())?),
            Some(packed.narrow(0, n, d)?.reshape(w.shape())?),
            Some(packed.narrow(0, n + d, d)?.reshape(w.shape())?),
        ))
    }
}

/// Backward: `(x, γ, g) → [dx ++ dγ ++ dβ]`.
struct LayerNormBwd {
    eps: f32,
}

impl LayerNormBwd {
    /// `dx` of the rows of `x` into `dx`, and their `dγ`, `dβ` sums into `dgb = [dγ ++ dβ]`.
    fn rows(&self, (x, g, w): (&[f32], &[f32], &[f32]), dx: &mut [f32], dgb: &mut [f32]) {
        let d = w.len();
        let (dw, db) = dgb.split_at_mut(d);
        for ((xr, gr), dxr) in x.chunks_exact(d).zip(g.chunks_exact(d)).zip(dx.chunks_exact_mut(d)) {
            let (mean, inv) = moments(xr, self.eps);
            let (mut a, mut c) = (0f32, 0f32);
            for ((&v, &gv), &wv) in xr.iter().zip(gr).zip(w) {
                let gh = gv * wv;
                a += gh;
                c += gh * (v - mean) * inv;
            }
            let (a, c) = (a / d as f32, c / d as f32);
            for (i, ((&v, &gv), o)) in xr.iter().zip(gr).zip(dxr.iter_mut()).enumerate() {
                let xh = (v - mean) * inv;
                *o = inv * (gv * w[i] - a - xh * c);
                dw[i] += gv * xh;
                db[i] += gv;
            }
        }
    }
}

impl CustomOp3 for LayerNormBwd {
    fn name(&self) -> &'static str {
        "pp-layer-norm-grad"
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
        let x = super::f32_slice(sx, lx, "layer_norm", "input")?;
        let w = super::f32_slice(sw, lw, "layer_norm", "weight")?;
        let g = super::f32_slice(sg, lg, "layer_norm", "gradient")?;
        let d = w.len();
        if d == 0 || g.len() != x.len() || x.len() % d != 0 {
            candle_core::bail!(
                "layer_norm backward: input {:?}, weight {:?} and gradient {:?} disagree",
                lx.shape(),
                lw.shape(),
                lg.shape()
            );
        }
        let n = x.len();
        let mut out = vec![0f32; n + 2 * d];
        let (dx, dgb) = out.split_at_mut(n);
        let block = ROWS_PER_TASK * d;
        if n <= block {
            self.rows((x, g, w), dx, dgb);
        } else {
            // Per block partial sums (in parallel when there are threads), added in block order.
            let parts: Vec<Vec<f32>> = x
                .par_chunks(block)
                .zip(g.par_chunks(block))
                .zip(dx.par_chunks_mut(block))
                .map(|((x, g), dx)| {
                    let mut part = vec![0f32; 2 * d];
                    self.rows((x, g, w), dx, &mut part);
                    part
                })
                .collect();
            for part in parts {
                dgb.iter_mut().zip(&part).for_each(|(s, v)| *s += v);
            }
        }
        Ok((CpuStorage::F32(out), Shape::from(n + 2 * d)))
    }
}

/// Layer norm of `x` over its last dimension with weight `gamma` and bias `beta` (each of that width) and
/// `eps`. On the CPU in f32, the custom op above; elsewhere candle-nn's differentiable `layer_norm_slow`.
pub fn layer_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f32) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?
            .apply_op3(&gamma.contiguous()?, &beta.contiguous()?, LayerNormFwd { eps })
    } else {
        candle_nn::ops::layer_norm_slow(x, gamma, beta, eps)
    }
}
