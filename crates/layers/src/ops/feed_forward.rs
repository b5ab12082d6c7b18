//! A transformer layer's feed-forward block as one custom op: `y = (act(x W1ᵀ + b1) · m) W2ᵀ + b2`, with `m` the
//! seeded dropout multipliers of the hidden layer (the same mask as [`super::activation_dropout`] of the hidden
//! pre-activation).
//!
//! The composed ops (linear, activation + dropout, linear) leave candle two hidden-size tensors, `[rows, d_ff]`
//! (655 K values per trajectory layer at batch 32), whose gradients pass through candle's gradient store: each a
//! zero-filled tensor plus an add, about 1 ms a tensor on these machines (`perf` of an encoder layer's backward).
//! Here the hidden pre-activation is kept inside the op, the activation is recomputed in the backward, and the
//! hidden gradients are buffers of the backward.
//!
//! candle's custom ops take at most three inputs, so each weight travels with its bias as one more column:
//! `[W1 | b1]` (`[d_ff, d + 1]`) and `[W2 | b2]` (`[d, d_ff + 1]`), concatenated by [`feed_forward`] (two copies
//! of the weights' size, a sixth of one hidden tensor).

use std::sync::OnceLock;

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Storage, Tensor};

use super::activation::{self, Activation};
use super::drop_mask::DropMask;
use super::linear;
use crate::gemm::View;

/// Shapes of one call: `rows` inputs of `d_in`, `d_ff` hidden units, `d_out` outputs.
#[derive(Clone, Copy, Debug)]
struct Dims {
    rows: usize,
    d_in: usize,
    d_ff: usize,
    d_out: usize,
}

impl Dims {
    /// From `x [.., d_in]`, `[W1 | b1]` `[d_ff, d_in + 1]` and `[W2 | b2]` `[d_out, d_ff + 1]`.
    fn new(x: &Shape, w1b: &Shape, w2b: &Shape) -> Result<Dims> {
        let (d_ff, k1) = w1b.dims2()?;
        let (d_out, n1) = w2b.dims2()?;
        let d_in = *x.dims().last().unwrap_or(&0);
        if x.rank() == 0 || k1 != d_in + 1 || n1 != d_ff + 1 {
            candle_core::bail!(
                "feed_forward: input {x:?}, [W1 | b1] {w1b:?} and [W2 | b2] {w2b:?} do not chain \
                 (want [.., d], [d_ff, d + 1], [d_out, d_ff + 1])"
            );
        }
        Ok(Dims {
            rows: x.elem_count() / d_in.max(1),
            d_in,
            d_ff,
            d_out,
        })
    }

    /// The weight part of a `[W | b]` matrix of `rows × (cols + 1)`, as a view.
    fn weight(rows: usize, cols: usize) -> View {
        View {
            offset: 0,
            rows,
            cols,
            rs: cols + 1,
            cs: 1,
        }
    }
}

/// `a [rows, k] · Wᵀ + b` (`[rows, n]`) for `wb = [W | b]` (`[n, k + 1]`).
fn affine(a: &[f32], wb: &[f32], rows: usize, k: usize, n: usize) -> Vec<f32> {
    let bias: Vec<f32> = (0..n).map(|j| wb[j * (k + 1) + k]).collect();
    linear::forward(a, rows, (wb, Dims::weight(n, k)), &bias)
}

/// The gradient of `[W | b]` (`[n, k + 1]`) from the output gradient `g [rows, n]` and the input `a [rows, k]`:
/// the linear layer's `[grad_w ++ grad_b]`, each bias beside its weight row.
fn affine_grad(g: &[f32], a: &[f32], rows: usize, k: usize, n: usize) -> Vec<f32> {
    let packed = linear::grad_params(a, g, linear::Dims { m: rows, k, n });
    let (gw, gb) = packed.split_at(n * k);
    let mut out = Vec::with_capacity(n * (k + 1));
    for (j, b) in gb.iter().enumerate() {
        out.extend_from_slice(&gw[j * k..(j + 1) * k]);
        out.push(*b);
    }
    out
}

/// The op: inputs `(x, [W1 | b1], [W2 | b2])`; the hidden pre-activation of its forward (one per call) kept for
/// the backward.
struct FeedForward {
    act: Activation,
    mask: DropMask,
    hidden: OnceLock<Vec<f32>>,
}

impl CustomOp3 for FeedForward {
    fn name(&self) -> &'static str {
        "pp-feed-forward"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = Dims::new(lx.shape(), l1.shape(), l2.shape())?;
        let (x, w1b, w2b) = (
            super::f32_slice(sx, lx, "feed_forward", "input")?,
            super::f32_slice(s1, l1, "feed_forward", "[W1 | b1]")?,
            super::f32_slice(s2, l2, "feed_forward", "[W2 | b2]")?,
        );
        let h = affine(x, w1b, d.rows, d.d_in, d.d_ff);
        let mut a = vec![0f32; h.len()];
        activation::forward(self.act, self.mask, &h, &mut a);
        let y = affine(&a, w2b, d.rows, d.d_ff, d.d_out);
        if self.hidden.set(h).is_err() {
            candle_core::bail!("feed_forward: one op ran its forward twice");
        }
        Ok((CpuStorage::F32(y), super::with_last_dim(lx.shape(), d.d_out)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w1b: &Tensor,
        w2b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let d = Dims::new(x.shape(), w1b.shape(), w2b.shape())?;
        let grad = grad.contiguous()?;
        if grad.elem_count() != d.rows * d.d_out {
            candle_core::bail!(
                "feed_forward backward: gradient {:?} does not match {d:?}",
                grad.shape()
            );
        }
        let Some(h) = self.hidden.get() else {
            candle_core::bail!("feed_forward backward: the forward did not run on the CPU");
        };
        let want_gx = x.track_op();
        let (gx, g1, g2) = with_slices([x, w1b, w2b, &grad], |[x, w1b, w2b, g]| {
            let mut a = vec![0f32; h.len()];
            activation::forward(self.act, self.mask, h, &mut a);
            let g2 = affine_grad(g, &a, d.rows, d.d_ff, d.d_out);
            // The hidden gradient: g W2, then through the dropout and the activation (into `a`'s buffer).
            let ga = linear::grad_input(g, d.rows, (w2b, Dims::weight(d.d_out, d.d_ff)));
            activation::backward(self.act, self.mask, h, &ga, &mut a);
            let gh = a;
            let g1 = affine_grad(&gh, x, d.rows, d.d_in, d.d_ff);
            let gx = want_gx.then(|| linear::grad_input(&gh, d.rows, (w1b, Dims::weight(d.d_ff, d.d_in))));
            (gx, g1, g2)
        })?;
        let dev = x.device();
        let gx = gx.map(|v| Tensor::from_vec(v, x.shape(), dev)).transpose()?;
        Ok((
            gx,
            Some(Tensor::from_vec(g1, w1b.shape(), dev)?),
            Some(Tensor::from_vec(g2, w2b.shape(), dev)?),
        ))
    }
}

/// `f` on the f32 data of four contiguous CPU tensors.
fn with_slices<R>(ts: [&Tensor; 4], f: impl FnOnce([&[f32]; 4]) -> R) -> Result<R> {
    let guards: Vec<_> = ts.iter().map(|t| t.storage_and_layout()).collect();
    let mut slices: Vec<&[f32]> = Vec::with_capacity(4);
    for (g, what) in guards.iter().zip(["input", "[W1 | b1]", "[W2 | b2]", "gradient"]) {
        let (storage, layout) = (&*g.0, g.1);
        match storage {
            Storage::Cpu(s) => slices.push(super::f32_slice(s, layout, "feed_forward", what)?),
            _ => candle_core::bail!("feed_forward backward: {what} is not on the CPU"),
        }
    }
    Ok(f([slices[0], slices[1], slices[2], slices[3]]))
}

/// `(act(x W1ᵀ + b1) · m) W2ᵀ + b2` over the last dimension of `x`, with `m` the dropout multipliers of
/// probability `dropout` and seed `seed` on the hidden layer (none unless `train`), the same mask as
/// `activation_dropout(linear(x), act, dropout, seed, train)`.
///
/// # Shapes
/// `x: [.., d]`, `w1: [d_ff, d]`, `b1: [d_ff]`, `w2: [d_out, d_ff]`, `b2: [d_out]` → `[.., d_out]`.
///
/// On the CPU in f32, the fused op above; on any other device or dtype, the composed ops.
pub fn feed_forward(
    x: &Tensor,
    (w1, b1): (&Tensor, &Tensor),
    (w2, b2): (&Tensor, &Tensor),
    act: Activation,
    (dropout, seed, train): (f32, u64, bool),
) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        let pack = |w: &Tensor, b: &Tensor| -> Result<Tensor> {
            let n = w.dim(0)?;
            Tensor::cat(&[w, &b.reshape((n, 1))?], 1)?.contiguous()
        };
        return x.contiguous()?.apply_op3(
            &pack(w1, b1)?,
            &pack(w2, b2)?,
            FeedForward {
                act,
                mask: DropMask::of(dropout, seed, train),
                hidden: OnceLock::new(),
            },
        );
    }
    let lin = |x: &Tensor, w: &Tensor, b: &Tensor| x.broadcast_matmul(&w.t()?)?.broadcast_add(b);
    let h = super::activation_dropout(&lin(x, w1, b1)?, act, dropout, seed, train)?;
    lin(&h, w2, b2)
}
