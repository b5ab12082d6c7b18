//! 2-D convolution, stride 1, f32 NCHW on the CPU, without im2col: SIMD kernels that read the input in place
//! ([`crate::simd`] picks AVX-512, AVX2 + FMA or scalar code at run time); zero padding, when asked for, is
//! added per item inside the op.
//! - Forward: a direct correlation of the input with the kernel plus the bias ([`direct`]).
//! - Input gradient: the same correlation of the output gradient, zero-padded by K − 1 − pad, with the flipped,
//!   transposed kernel, straight into the input's planes (a padding wider than K − 1 is cropped from the padded
//!   input's); skipped when the input does not need a gradient (e.g. the first layer's image).
//! - Weight gradient: its own kernel ([`weight_grad`]), summed over fixed groups of items in a fixed order.
//!
//! im2col + gemm, the design before these kernels, measured 1.3-3.3x slower forwards and slower gradients at
//! the models' shapes (few channels, kernels of 3-7): its copy and gemm's packing moved more bytes than the
//! products needed.

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

mod direct;
mod scratch;
mod weight_grad;

/// Shapes of one convolution. `h × w` is the input plane after the zero padding (`pad` per side), which the
/// kernels see; the tensors hold `ih × iw` planes.
#[derive(Clone, Copy, Debug)]
pub(in crate::ops) struct Geom {
    b: usize,
    c: usize,
    ih: usize,
    iw: usize,
    pad: usize,
    h: usize,
    w: usize,
    o: usize,
    k: usize,
    ho: usize,
    wo: usize,
}

impl Geom {
    /// The shapes of `x` (`[B, C, H, W]`) convolved with `w` (`[O, C, K, K]`) after a zero padding of `pad`.
    pub(in crate::ops) fn new(x: &Shape, w: &Shape, pad: usize) -> Result<Geom> {
        let (b, c, ih, iw) = x.dims4()?;
        let (o, c2, kh, kw) = w.dims4()?;
        let padded = |n: usize| pad.checked_mul(2).and_then(|p| p.checked_add(n));
        let (Some(h), Some(wd)) = (padded(ih), padded(iw)) else {
            candle_core::bail!("conv2d: padding {pad} of input {x:?} overflows");
        };
        if c != c2 || kh != kw || kh > h || kw > wd || kh == 0 {
            candle_core::bail!(
                "conv2d: input {x:?} (padding {pad}) and kernel {w:?} do not fit (square kernels, stride 1)"
            );
        }
        Ok(Geom {
            b,
            c,
            ih,
            iw,
            pad,
            h,
            w: wd,
            o,
            k: kh,
            ho: h - kh + 1,
            wo: wd - kw + 1,
        })
    }

    /// The output's `(B, O, ho, wo)`.
    pub(in crate::ops) fn out_dims(&self) -> (usize, usize, usize, usize) {
        (self.b, self.o, self.ho, self.wo)
    }

    /// Weights per output channel (C·K·K).
    fn ckk(&self) -> usize {
        self.c * self.k * self.k
    }

    /// Values of one input item as the tensor holds it (unpadded).
    fn in_item(&self) -> usize {
        self.c * self.ih * self.iw
    }

    fn out_item(&self) -> usize {
        self.o * self.ho * self.wo
    }

    /// The input planes `src` as the kernels read them: borrowed when there is no padding, else padded into `buf`.
    fn padded<'a>(&self, src: &'a [f32], buf: &'a mut Vec<f32>) -> &'a [f32] {
        if self.pad == 0 {
            src
        } else {
            pad_planes(src, (self.ih, self.iw), self.pad, buf);
            buf
        }
    }
}

/// Planes of `rows × cols` in `src` into `dst` as `(rows + 2·pad) × (cols + 2·pad)` planes, zeros around.
fn pad_planes(src: &[f32], (rows, cols): (usize, usize), pad: usize, dst: &mut Vec<f32>) {
    let (prows, pcols) = (rows + 2 * pad, cols + 2 * pad);
    let planes = src.len() / (rows * cols).max(1);
    dst.clear();
    dst.resize(planes * prows * pcols, 0.0);
    for (s, d) in src.chunks_exact(rows * cols).zip(dst.chunks_exact_mut(prows * pcols)) {
        for (r, row) in s.chunks_exact(cols).enumerate() {
            d[(r + pad) * pcols + pad..][..cols].copy_from_slice(row);
        }
    }
}

/// Values a widened block of rows holds at most: 16 KiB, half the smallest L1d of the x86-64 CPUs these machines
/// come in (32 KiB), so the block stays in L1 while every kernel row and column shift reads it. A block is at
/// least one row.
///
/// Widened rows: with output rows at the input's row pitch `w` (the `k − 1` columns past the output's width
/// zeros in a gradient, or computed and dropped in an output), `Σ_ky Σ_kx` over a block of rows is one
/// contiguous run, so a register tile runs once per block instead of once per row, and only the block's last
/// vector is partial. At the trajectory model's 100 px images the rows after the first layer are 19–47 columns,
/// three to six vectors, where the per-row start and the partial last vector were a large part of the work.
const WIDE_BLOCK_FLOATS: usize = 4096;

/// Whether output rows `out_w` wide, read from input rows `in_w` wide, are widened to the input's pitch: when
/// they are at most [`WIDE_MAX_VECTORS`] vectors of `lanes` and widened rows compute fewer lanes than rows one at
/// a time (each rounded up to whole vectors).
fn widen_rows(in_w: usize, out_w: usize, lanes: usize) -> bool {
    out_w <= WIDE_MAX_VECTORS * lanes && in_w < out_w.div_ceil(lanes) * lanes
}

/// The widest rows, in vectors, that are widened. On wider rows the per-row costs are small and the copy is
/// not: conv2 at 400 px (193 columns) forward took 47–60 ms widened against 38–47 ms one row at a time (batch
/// 32, min of 8, four interleaved rounds, AMD EPYC family 25 model 1), while at 100 px (43 columns) widening
/// took it from 31–36 to 21–25 ms.
const WIDE_MAX_VECTORS: usize = 8;

fn threads() -> usize {
    rayon::current_num_threads()
}

/// Runs `f(item, out_item, parallel_inside)` for every batch item: in parallel over items when there are enough
/// of them, else one item at a time with `parallel_inside` set, so the item's own work is split instead.
fn for_items(out: &mut [f32], item_len: usize, b: usize, f: impl Fn(usize, &mut [f32], bool) + Sync) {
    if b >= threads() {
        out.par_chunks_mut(item_len)
            .enumerate()
            .for_each(|(i, o)| f(i, o, false));
    } else {
        out.chunks_mut(item_len).enumerate().for_each(|(i, o)| f(i, o, true));
    }
}

/// Forward: `(x [B,C,H,W], w [O,C,K,K], bias [O]) → [B,O,H+2P−K+1,W+2P−K+1]`, `P` the zero padding per side.
struct Conv2dFwd {
    pad: usize,
}

impl CustomOp3 for Conv2dFwd {
    fn name(&self) -> &'static str {
        "pp-conv2d"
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
        let g = Geom::new(lx.shape(), lw.shape(), self.pad)?;
        let (x, w, bias) = (
            super::f32_slice(sx, lx, "conv2d", "input")?,
            super::f32_slice(sw, lw, "conv2d", "weight")?,
            super::f32_slice(sb, lb, "conv2d", "bias")?,
        );
        if bias.len() != g.o {
            candle_core::bail!("conv2d: bias has {} values for {} output channels", bias.len(), g.o);
        }
        let out = forward(&g, x, w, bias);
        Ok((CpuStorage::F32(out), Shape::from((g.b, g.o, g.ho, g.wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let g = Geom::new(x.shape(), w.shape(), self.pad)?;
        if grad.dims() != [g.b, g.o, g.ho, g.wo] {
            candle_core::bail!(
                "conv2d backward: gradient {:?} does not match the output of {g:?}",
                grad.shape()
            );
        }
        let input_grad = x.track_op();
        let packed = x.apply_op3_no_bwd(w, &grad, &Conv2dGrads { g, input_grad })?;
        let (gx, gw, rest) = unpack_grads(&packed, x, w, input_grad)?;
        Ok((gx, Some(gw), Some(rest.narrow(0, 0, w.dim(0)?)?)))
    }
}

/// The input gradient (when `input_grad`) and the weight gradient, in the shapes of `x` and `w`, from the front of
/// the packed gradients `[dx ++ dW ++ ...]` of [`grads`], and what follows them (the bias gradient and whatever a
/// fused op packed after it).
pub(in crate::ops) fn unpack_grads(
    packed: &Tensor,
    x: &Tensor,
    w: &Tensor,
    input_grad: bool,
) -> Result<(Option<Tensor>, Tensor, Tensor)> {
    let (n_x, n_w) = (if input_grad { x.elem_count() } else { 0 }, w.elem_count());
    let gx = if input_grad {
        Some(packed.narrow(0, 0, n_x)?.reshape(x.shape())?)
    } else {
        None
    };
    let gw = packed.narrow(0, n_x, n_w)?.reshape(w.shape())?;
    let rest = packed.narrow(0, n_x + n_w, packed.dim(0)? - n_x - n_w)?;
    Ok((gx, gw, rest))
}

/// Items whose weight gradients are accumulated together before the groups' sums are added (in group order, so
/// the bits do not depend on the thread count).
const GRAD_ITEMS_PER_GROUP: usize = 4;

/// `(x, w, grad_out) → [grad_x (if asked) ++ grad_w (O·C·K·K, flattened) ++ grad_bias (O)]`.
struct Conv2dGrads {
    /// The forward's shapes.
    g: Geom,
    /// Whether the input needs its gradient (not the first layer's image).
    input_grad: bool,
}

impl CustomOp3 for Conv2dGrads {
    fn name(&self) -> &'static str {
        "pp-conv2d-grads"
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
        let (x, w, gout) = (
            super::f32_slice(sx, lx, "conv2d", "input")?,
            super::f32_slice(sw, lw, "conv2d", "weight")?,
            super::f32_slice(sg, lg, "conv2d", "gradient")?,
        );
        let out = grads(&self.g, x, w, gout, self.input_grad);
        let n = out.len();
        Ok((CpuStorage::F32(out), Shape::from(n)))
    }
}

/// Every gradient of the convolution from the output gradient `gout`: `[dx (when input_grad) ++ dW (O·C·K·K) ++
/// dbias (O)]`. The weight and input gradients run side by side on the rayon pool (`rayon::join`), so the
/// threads that finish one kernel's last tasks take the other's instead of waiting; neither kernel's sums change
/// order, so the bits do not depend on the thread count.
pub(in crate::ops) fn grads(g: &Geom, x: &[f32], w: &[f32], gout: &[f32], input_grad: bool) -> Vec<f32> {
    if !input_grad {
        return grad_weight_bias(g, x, gout);
    }
    // The input gradient's buffer, the one large allocation, is made on the calling thread, as before the join,
    // and of the input's size exactly, so the allocator reuses the blocks that the step's other input-sized
    // tensors free. (Room reserved for the values packed after it made every such block a misfit: the CNN step's
    // peak RSS at 200 px grew from 150-153 to 179-182 MB, three rounds.) The append below may copy the gradient
    // into a larger block, and that frees a block of the input's size just before candle's gradient store
    // allocates its zero-filled tensor of that size. Returning the gradients as tensors of their own instead,
    // without the copy, gave that tensor and the sum after it new memory: peak RSS 152 → 179 MB (CNN step, 200
    // px), 491 → 556 MB (trajectory step), 600 → 710 MB (CNN step, 400 px), no step faster (2cd05f2, reverted).
    let mut out = zeros(g.b * g.in_item());
    let ((), wb) = rayon::join(
        || grad_input_into(g, w, gout, &mut out),
        || grad_weight_bias(g, x, gout),
    );
    out.extend_from_slice(&wb);
    out
}

/// `n` zeros, allocated on the calling thread and written by the rayon pool: the kernels overwrite every value,
/// but the zero-fills were serial (memset was a tenth of the profile's samples for conv3's backward at 400 px).
fn zeros(n: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(n);
    v.par_extend(rayon::iter::repeat_n(0f32, n));
    v
}

/// The forward: `x` (`[B, C, ih, iw]`) convolved with `w` plus `bias`, `[B, O, ho, wo]`.
pub(in crate::ops) fn forward(g: &Geom, x: &[f32], w: &[f32], bias: &[f32]) -> Vec<f32> {
    let g = *g;
    let mut out = zeros(g.b * g.out_item());
    for_items(&mut out, g.out_item(), g.b, |i, out_b, parallel| {
        let mut buf = scratch::take(&scratch::PADDED);
        let corr = direct::Correlation {
            inp: g.padded(&x[i * g.in_item()..(i + 1) * g.in_item()], &mut buf),
            planes_in: g.c,
            ih: g.h,
            iw: g.w,
            k: g.k,
            wt: w,
            init: Some(bias),
        };
        corr.run_all(out_b, parallel);
        scratch::give_back(&scratch::PADDED, buf);
    });
    out
}

/// The weight and bias gradients from the output gradient `gout`: `[dW (O·C·K·K) ++ dbias (O)]`.
pub(in crate::ops) fn grad_weight_bias(g: &Geom, x: &[f32], gout: &[f32]) -> Vec<f32> {
    let g = *g;
    let plane = g.ho * g.wo;
    let mut total = weight_grad::weight_grad(&g, x, gout, GRAD_ITEMS_PER_GROUP);
    // The bias gradient: per output channel, the sum of the output gradient.
    let gb: Vec<f32> = (0..g.o)
        .into_par_iter()
        .map(|o| {
            (0..g.b)
                .map(|i| {
                    let start = i * g.out_item() + o * plane;
                    super::sums::sum(&gout[start..start + plane])
                })
                .sum::<f64>() as f32
        })
        .collect();
    total.extend_from_slice(&gb);
    total
}

/// The input gradient from the output gradient `gout` into `gx` (`[B, C, ih, iw]`, every value overwritten).
fn grad_input_into(g: &Geom, w: &[f32], gout: &[f32], gx: &mut [f32]) {
    let g = *g;
    let k = g.k;
    // The kernel flipped and transposed: wt[c][o][ky][kx] = w[o][c][K−1−ky][K−1−kx].
    let mut wt = vec![0f32; g.c * g.o * k * k];
    for o in 0..g.o {
        for c in 0..g.c {
            for ky in 0..k {
                for kx in 0..k {
                    wt[((c * g.o + o) * k + ky) * k + kx] = w[((o * g.c + c) * k + (k - 1 - ky)) * k + (k - 1 - kx)];
                }
            }
        }
    }
    // The input's gradient is the output gradient, zero-padded by K − 1 on every side, correlated with `wt`,
    // over the padded input's planes; of those only the inner `ih × iw` is the input's. A padding of `pad` ≤ K − 1
    // pads the output gradient by K − 1 − pad instead, which gives that inner part and nothing else: no
    // gradient of the border to compute, copy out and drop (the dense model's 3 × 3 layers at 100 px: an item's
    // 16 planes of 102 × 102 for 100 × 100). A wider padding takes the whole and crops it.
    let crop = k - 1 < g.pad;
    let grad_pad = if crop { k - 1 } else { k - 1 - g.pad };
    let (ph, pw) = (g.ho + 2 * grad_pad, g.wo + 2 * grad_pad);
    for_items(gx, g.in_item(), g.b, |i, gx_b, parallel| {
        let mut padded = scratch::take(&scratch::PADDED);
        let gout_b = &gout[i * g.out_item()..(i + 1) * g.out_item()];
        let inp: &[f32] = if grad_pad == 0 {
            gout_b
        } else {
            pad_planes(gout_b, (g.ho, g.wo), grad_pad, &mut padded);
            &padded
        };
        let corr = direct::Correlation {
            inp,
            planes_in: g.o,
            ih: ph,
            iw: pw,
            k,
            wt: &wt,
            init: None,
        };
        if crop {
            let mut full = vec![0f32; g.c * g.h * g.w];
            corr.run_all(&mut full, parallel);
            for (d, s) in gx_b.chunks_exact_mut(g.ih * g.iw).zip(full.chunks_exact(g.h * g.w)) {
                for (r, row) in d.chunks_exact_mut(g.iw).enumerate() {
                    row.copy_from_slice(&s[(r + g.pad) * g.w + g.pad..][..g.iw]);
                }
            }
        } else {
            corr.run_all(gx_b, parallel);
        }
        scratch::give_back(&scratch::PADDED, padded);
    });
}

/// Convolution with bias, stride 1, no padding: `x [B,C,H,W]`, `w [O,C,K,K]`, `bias [O]` → `[B,O,H−K+1,W−K+1]`.
/// f32 on the CPU runs the custom op; any other device or dtype uses candle's own conv2d.
pub fn conv2d(x: &Tensor, w: &Tensor, bias: &Tensor) -> Result<Tensor> {
    conv2d_padded(x, w, bias, 0)
}

/// [`conv2d`] of `x` zero-padded by `pad` on each side of its planes: `[B,O,H+2·pad−K+1,W+2·pad−K+1]`. The op
/// pads each item while it works on it, so neither pass builds a padded copy of the batch or leaves candle a
/// padding node to differentiate.
pub fn conv2d_padded(x: &Tensor, w: &Tensor, bias: &Tensor, pad: usize) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?
            .apply_op3(&w.contiguous()?, &bias.contiguous()?, Conv2dFwd { pad })
    } else {
        x.conv2d(w, pad, 1, 1, 1)?.broadcast_add(&bias.reshape((1, (), 1, 1))?)
    }
}

#[cfg(test)]
mod tests {
    use super::{grad_input_into, grads, Geom};
    use candle_core::Shape;

    /// The packed gradients are the input gradient, then the weight and bias gradients, whether or not the input
    /// gradient is asked for.
    #[test]
    fn grads_pack_the_input_gradient_before_the_weight_and_bias_gradients() {
        let g = Geom::new(&Shape::from((2, 3, 9, 11)), &Shape::from((4, 3, 3, 3)), 0).expect("shapes fit");
        let x: Vec<f32> = (0..2 * 3 * 9 * 11).map(|i| (i as f32 * 0.23).sin()).collect();
        let w: Vec<f32> = (0..4 * 3 * 9).map(|i| (i as f32 * 0.37).sin()).collect();
        let gout: Vec<f32> = (0..2 * 4 * 7 * 9).map(|i| (i as f32 * 0.11).cos()).collect();
        let wb = grads(&g, &x, &w, &gout, false);
        assert_eq!(wb.len(), 4 * 3 * 9 + 4);
        let all = grads(&g, &x, &w, &gout, true);
        let mut gx = vec![0f32; 2 * 3 * 9 * 11];
        grad_input_into(&g, &w, &gout, &mut gx);
        assert_eq!(all.len(), gx.len() + wb.len());
        assert_eq!(&all[..gx.len()], &gx[..]);
        assert_eq!(&all[gx.len()..], &wb[..]);
    }
}
