//! The weight gradient of a stride-1 convolution without im2col:
//! `dW[o][c][ky][kx] = Σ_b Σ_y Σ_x G[b][o][y][x] · X[b][c][y + ky][x + kx]`.
//!
//! A register tile of output channels × kernel columns holds the partial sums, one SIMD lane per output column,
//! over a block of output rows; the input row is read at each column shift straight from the input (no copy).
//! [`crate::simd`] picks the vector width at run time (AVX-512 or AVX2 + FMA where the CPU has it, else
//! scalar); the columns past the last full vector are read as the vector that ends the row, the lanes summed
//! already zeroed by a select. Narrow rows are summed a block at a time as one run
//! ([`super::WIDE_BLOCK_FLOATS`]).
//!
//! Work is split into tasks of (a fixed group of batch items, a range of input channels). A channel's sums do not
//! depend on the task that computes them or on the thread count, and the groups' sums are added in group order,
//! so neither do the result's bits.

use pulp::{Simd, WithSimd};
use rayon::prelude::*;

use super::Geom;

/// Output channels per register tile, at most.
const TILE_O: usize = 3;
/// Kernel columns per register tile, at most: `TILE_O × TILE_KX` accumulators plus `TILE_O` gradient vectors and
/// one input vector fill AVX2's 16 registers.
const TILE_KX: usize = 4;

/// `dW` in the weight's `[O, C, K, K]` layout, summed over the batch in groups of `items_per_group` items.
pub(super) fn weight_grad(g: &Geom, x: &[f32], gout: &[f32], items_per_group: usize) -> Vec<f32> {
    let ipg = items_per_group.max(1);
    let groups = g.b.div_ceil(ipg);
    // Input channels per task: all of them when the groups alone give every thread a few tasks, so a block's
    // widened gradient rows (below) serve every channel; fewer when they do not. A channel's sums do not depend
    // on which task computes it, so neither do the bits.
    let per_task =
        g.c.div_ceil((4 * super::threads()).div_ceil(groups).clamp(1, g.c.max(1)));
    let chunks = g.c.div_ceil(per_task);
    let sums: Vec<Vec<f32>> = (0..groups * chunks)
        .into_par_iter()
        .map(|t| {
            let (group, chunk) = (t / chunks, t % chunks);
            crate::simd::dispatch(GroupTask {
                g: *g,
                x,
                gout,
                items: group * ipg..((group + 1) * ipg).min(g.b),
                channels: chunk * per_task..((chunk + 1) * per_task).min(g.c),
            })
        })
        .collect();
    let k = g.k;
    let per_channel = k * g.o * k;
    let mut dw = vec![0f32; g.o * g.ckk()];
    // A group's tasks hold its channels in order, so their sums side by side are one per channel.
    for group_sums in sums.chunks_exact(chunks) {
        let per_c = group_sums.iter().flat_map(|s| s.chunks_exact(per_channel));
        for (c, s) in per_c.enumerate() {
            for ky in 0..k {
                for o in 0..g.o {
                    for kx in 0..k {
                        dw[((o * g.c + c) * k + ky) * k + kx] += s[(ky * g.o + o) * k + kx];
                    }
                }
            }
        }
    }
    dw
}

/// One task: the sums of input `channels` over `items`, laid out `[channel][ky][o][kx]`.
struct GroupTask<'a> {
    g: Geom,
    x: &'a [f32],
    gout: &'a [f32],
    items: std::ops::Range<usize>,
    channels: std::ops::Range<usize>,
}

impl WithSimd for GroupTask<'_> {
    type Output = Vec<f32>;

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) -> Vec<f32> {
        let GroupTask {
            g,
            x,
            gout,
            items,
            channels,
        } = self;
        let (k, lanes) = (g.k, S::F32_LANES);
        let per_channel = k * g.o * k;
        let mut acc = vec![simd.splat_f32s(0.0); channels.len() * per_channel];
        let plane = g.ho * g.wo;
        let wide = super::widen_rows(g.w, g.wo, lanes);
        let rows_per_block = if wide {
            (super::WIDE_BLOCK_FLOATS / (g.o * g.w).max(1)).clamp(1, g.ho.max(1))
        } else {
            ROWS_PER_BLOCK
        };
        let pitch = rows_per_block * g.w;
        // The widened block's planes, `pitch` apart; the columns past `wo` are never written, so stay zero.
        let mut widened = if wide { vec![0f32; g.o * pitch] } else { Vec::new() };
        let mut buf = Vec::new();
        let in_plane = g.ih * g.iw;
        for b in items {
            let gb = &gout[b * g.out_item()..(b + 1) * g.out_item()];
            let xs = g.padded(
                &x[b * g.in_item() + channels.start * in_plane..][..channels.len() * in_plane],
                &mut buf,
            );
            for y0 in (0..g.ho).step_by(rows_per_block) {
                let rows = rows_per_block.min(g.ho - y0);
                if wide {
                    for (o, dst) in widened.chunks_exact_mut(pitch).enumerate() {
                        for (src, d) in gb[o * plane + y0 * g.wo..][..rows * g.wo]
                            .chunks_exact(g.wo)
                            .zip(dst.chunks_exact_mut(g.w))
                        {
                            d[..g.wo].copy_from_slice(src);
                        }
                    }
                }
                for cl in 0..channels.len() {
                    let xc = &xs[cl * g.h * g.w..][..g.h * g.w];
                    let acc_c = &mut acc[cl * per_channel..][..per_channel];
                    for (o0, p) in even_tiles(g.o, TILE_O) {
                        for ky in 0..k {
                            for (kx0, q) in even_tiles(k, TILE_KX) {
                                let x = &xc[(y0 + ky) * g.w + kx0..];
                                let t = if wide {
                                    Stream {
                                        grad: &widened[o0 * pitch..],
                                        plane_pitch: pitch,
                                        x,
                                        rows: 1,
                                        grad_pitch: 0,
                                        x_pitch: 0,
                                        n: (rows - 1) * g.w + g.wo,
                                    }
                                } else {
                                    Stream {
                                        grad: &gb[o0 * plane + y0 * g.wo..],
                                        plane_pitch: plane,
                                        x,
                                        rows,
                                        grad_pitch: g.wo,
                                        x_pitch: g.w,
                                        n: g.wo,
                                    }
                                };
                                let acc_tile = &mut acc_c[(ky * g.o + o0) * k + kx0..];
                                match (p, q) {
                                    (3, 4) => t.run::<S, 3, 4>(simd, acc_tile, k),
                                    (3, 3) => t.run::<S, 3, 3>(simd, acc_tile, k),
                                    (3, 2) => t.run::<S, 3, 2>(simd, acc_tile, k),
                                    (3, _) => t.run::<S, 3, 1>(simd, acc_tile, k),
                                    (2, 4) => t.run::<S, 2, 4>(simd, acc_tile, k),
                                    (2, 3) => t.run::<S, 2, 3>(simd, acc_tile, k),
                                    (2, 2) => t.run::<S, 2, 2>(simd, acc_tile, k),
                                    (2, _) => t.run::<S, 2, 1>(simd, acc_tile, k),
                                    (_, 4) => t.run::<S, 1, 4>(simd, acc_tile, k),
                                    (_, 3) => t.run::<S, 1, 3>(simd, acc_tile, k),
                                    (_, 2) => t.run::<S, 1, 2>(simd, acc_tile, k),
                                    (_, _) => t.run::<S, 1, 1>(simd, acc_tile, k),
                                }
                            }
                        }
                    }
                }
            }
        }
        acc.iter().map(|v| simd.reduce_sum_f32s(*v)).collect()
    }
}

/// Output rows summed per register tile before its sums go back to memory, one row at a time: the tile's
/// gradient rows (a few KiB per channel) stay in L1 while every kernel row and column shift reads them.
///
/// Measured once, not derived from the cache sizes: at 400 px the first layer's block (8 rows of 3 channels'
/// gradients, 394 columns, plus 14 input rows of 400 columns: about 60 KiB) outgrows a 32 KiB L1, yet 1, 2, 4, 8,
/// 16 and 32 rows per block timed the same within the noise (its backward, 400 and 200 px, batch 32, min of 15,
/// two interleaved rounds, AMD EPYC family 25 model 17: 197–256 ms at 400 px, 57–69 ms at 200 px, no trend). Per
/// vector step the tile makes 3 + 4 loads for 12 fused multiply-adds, which L2 sustains as well as L1.
const ROWS_PER_BLOCK: usize = 8;

/// One register tile's work over a block: `acc[p·K + q] += Σ_r Σ_i grad[p·plane_pitch + r·grad_pitch + i] ·
/// x[r·x_pitch + q + i]` for `r < rows`, `i < n`.
struct Stream<'a> {
    /// The tile's first gradient plane at the block's first row; the next planes `plane_pitch` apart.
    grad: &'a [f32],
    plane_pitch: usize,
    /// The input at the block's first row, kernel row and kernel column.
    x: &'a [f32],
    /// Runs summed, one per row (`grad_pitch` and `x_pitch` apart), or one for a widened block.
    rows: usize,
    grad_pitch: usize,
    x_pitch: usize,
    /// A run's length.
    n: usize,
}

impl Stream<'_> {
    /// The sums in registers for the whole block; a run's values past its last full vector come from the vector
    /// that ends the run (see below).
    #[inline(always)]
    fn run<S: Simd, const P: usize, const Q: usize>(&self, simd: S, acc: &mut [S::f32s], k: usize) {
        let n = self.n;
        let full = n / S::F32_LANES;
        let tail = full * S::F32_LANES;
        let n_tail = n - tail;
        let mut a: [[S::f32s; Q]; P] = std::array::from_fn(|p| std::array::from_fn(|q| acc[p * k + q]));
        // A run's last partial vector, read as the full vector that ends the run, its first `lanes − n` lanes
        // (already summed) zeroed in the gradient: plain loads and a select, where masked loads cost a function
        // call each (pulp's). Runs narrower than a vector use masked loads.
        let overlap = n_tail > 0 && n >= S::F32_LANES;
        let keep = simd
            .mask_between_m32s((S::F32_LANES - n_tail) as u32, S::F32_LANES as u32)
            .mask();
        let zero = simd.splat_f32s(0.0);
        for r in 0..self.rows {
            let grow: [&[f32]; P] =
                std::array::from_fn(|p| &self.grad[p * self.plane_pitch + r * self.grad_pitch..][..n]);
            let xrow = &self.x[r * self.x_pitch..][..n + Q - 1];
            let gs: [&[S::f32s]; P] = std::array::from_fn(|p| &S::as_simd_f32s(grow[p]).0[..full]);
            let xs: [&[S::f32s]; Q] = std::array::from_fn(|q| &S::as_simd_f32s(&xrow[q..]).0[..full]);
            for j in 0..full {
                let gv: [S::f32s; P] = std::array::from_fn(|p| gs[p][j]);
                for (q, xq) in xs.iter().enumerate() {
                    let xv = xq[j];
                    for (ap, &gp) in a.iter_mut().zip(&gv) {
                        ap[q] = simd.mul_add_e_f32s(gp, xv, ap[q]);
                    }
                }
            }
            if overlap {
                let off = n - S::F32_LANES;
                let mut gv = [zero; P];
                for (v, row) in gv.iter_mut().zip(&grow) {
                    *v = simd.select_f32s(keep, S::as_simd_f32s(&row[off..]).0[0], zero);
                }
                for q in 0..Q {
                    let xv = S::as_simd_f32s(&xrow[off + q..][..S::F32_LANES]).0[0];
                    for (ap, &gp) in a.iter_mut().zip(&gv) {
                        ap[q] = simd.mul_add_e_f32s(gp, xv, ap[q]);
                    }
                }
            } else if n_tail > 0 {
                let mut gv = [zero; P];
                for (v, row) in gv.iter_mut().zip(&grow) {
                    *v = simd.partial_load_f32s(&row[tail..]);
                }
                for q in 0..Q {
                    let xv = simd.partial_load_f32s(&xrow[tail + q..][..n_tail]);
                    for (ap, &gp) in a.iter_mut().zip(&gv) {
                        ap[q] = simd.mul_add_e_f32s(gp, xv, ap[q]);
                    }
                }
            }
        }
        for (p, ap) in a.iter().enumerate() {
            acc[p * k..p * k + Q].copy_from_slice(ap);
        }
    }
}

/// `n` split into tiles of at most `max`, as even as possible: `(start, len)` of each (7 by 4 gives 3 + 4, 5 by
/// 4 gives 3 + 2: a tile of one would waste its loads).
pub(super) fn even_tiles(n: usize, max: usize) -> impl Iterator<Item = (usize, usize)> {
    let count = n.div_ceil(max.max(1));
    (0..count).map(move |i| {
        let (start, end) = (i * n / count, (i + 1) * n / count);
        (start, end - start)
    })
}

#[cfg(test)]
mod tests {
    use super::even_tiles;

    #[test]
    fn even_tiles_cover_the_range_in_near_equal_parts() {
        for (n, max, want) in [
            (7, 4, vec![(0, 3), (3, 4)]),
            (5, 4, vec![(0, 2), (2, 3)]),
            (8, 3, vec![(0, 2), (2, 3), (5, 3)]),
            (3, 3, vec![(0, 3)]),
            (1, 4, vec![(0, 1)]),
        ] {
            assert_eq!(even_tiles(n, max).collect::<Vec<_>>(), want, "{n} by {max}");
        }
    }
}
