//! Direct valid cross-correlation of a few planes with a small square kernel, in SIMD registers: the conv's
//! forward pass, and its input gradient (the output gradient, zero-padded, correlated with the flipped, transposed
//! kernel).
//!
//! `out[p][y][x] = init[p] + Σ_r Σ_ky Σ_kx wt[p][r][ky][kx] · inp[r][y + ky][x + kx]`.
//!
//! A register tile holds up to 4 output planes × 2 vectors of one output row (3 × 3 for tiles of 3 planes or
//! fewer); every input row the tile needs is read straight from the input at each column shift (no im2col copy)
//! and each weight is broadcast from memory.
//! [`crate::simd`] picks the vector width at run time (AVX-512 or AVX2 + FMA where the CPU has it, else
//! scalar). A row's last, partial vector is recomputed over the row's last full vector width (same operations in
//! the same order, so the overlap is written with the same bits); rows narrower than one vector run in scalar
//! code. Narrow rows run a block at a time as one run at the input's pitch ([`super::WIDE_BLOCK_FLOATS`]), each
//! output again the same operations in the same order. Every output is computed by one task from start to end,
//! so the bits do not depend on the thread count.

use pulp::{Simd, WithSimd};
use rayon::prelude::*;

use super::weight_grad::even_tiles;

/// Output planes per register tile, at most.
const TILE_P: usize = 4;
/// Vectors per register tile along an output row for tiles of [`TILE_P`] planes: 4 × 2 accumulators, 2 input
/// vectors and a broadcast weight leave AVX2's 16 registers room (4 × 3 filled all 16 and the compiler spilled an
/// accumulator to the stack: conv1's forward at 200 px took 78-90 ms against 40-55).
const TILE_Q: usize = 2;
/// Vectors per register tile for tiles of at most 3 planes (conv3's three output channels): 3 × 3 accumulators,
/// 3 input vectors and a weight fill 13 registers, and 9 independent sums cover the 8 multiply-adds in flight
/// that two FMA units of 4 cycles' latency need, where 3 × 2 left a quarter of them idle (conv3's forward at 200
/// px, one thread: 0.49-0.50 ms against 0.64-0.65, AMD EPYC family 25 model 1).
const TILE_Q_FEW_PLANES: usize = 3;

/// One correlation's operands and shapes.
#[derive(Clone, Copy)]
pub(super) struct Correlation<'a> {
    /// `R` input planes of `ih × iw`, contiguous.
    pub inp: &'a [f32],
    /// `R`.
    pub planes_in: usize,
    /// Input plane height.
    pub ih: usize,
    /// Input plane width.
    pub iw: usize,
    /// Kernel side.
    pub k: usize,
    /// `[P][R][K][K]`.
    pub wt: &'a [f32],
    /// Each output plane's starting value (a bias), or zero.
    pub init: Option<&'a [f32]>,
}

impl Correlation<'_> {
    /// Output plane height.
    pub fn oh(&self) -> usize {
        self.ih - self.k + 1
    }

    /// Output plane width.
    pub fn ow(&self) -> usize {
        self.iw - self.k + 1
    }

    /// Output planes `p0 .. p0 + out.len() / plane` into `out`.
    pub fn run(&self, p0: usize, out: &mut [f32]) {
        crate::simd::dispatch(Planes { c: *self, p0, out });
    }

    /// Every output plane into `out`: the register tiles' planes in parallel when `parallel`, else on this thread.
    pub fn run_all(&self, out: &mut [f32], parallel: bool) {
        if !parallel {
            return self.run(0, out);
        }
        let plane = self.oh() * self.ow();
        let mut parts = Vec::new();
        let mut rest = out;
        for (p0, n) in even_tiles(rest.len() / plane.max(1), TILE_P) {
            let (part, tail) = rest.split_at_mut(n * plane);
            parts.push((p0, part));
            rest = tail;
        }
        parts.into_par_iter().for_each(|(p0, part)| self.run(p0, part));
    }
}

/// [`Correlation::run`] with the SIMD type chosen.
struct Planes<'a, 'b> {
    c: Correlation<'a>,
    p0: usize,
    out: &'b mut [f32],
}

impl WithSimd for Planes<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let Planes { c, p0, out } = self;
        let (oh, ow) = (c.oh(), c.ow());
        let plane = oh * ow;
        let n_planes = out.len() / plane.max(1);
        let lanes = S::F32_LANES;
        if ow < lanes {
            scalar(&c, p0, out);
            return;
        }
        let kk = c.k * c.k;
        let mut packed = super::scratch::take(&super::scratch::PACKED);
        let mut wide = super::scratch::take(&super::scratch::WIDE);
        for (pl, p) in even_tiles(n_planes, TILE_P) {
            packed.clear();
            for i in 0..c.planes_in * kk {
                packed.extend((0..p).map(|j| c.wt[(p0 + pl + j) * c.planes_in * kk + i]));
            }
            let o = &mut out[pl * plane..];
            let tiles = Tiles {
                c: &c,
                packed: &packed,
                p0: p0 + pl,
                p,
            };
            if super::widen_rows(c.iw, ow, lanes) {
                // Narrow rows: a block of output rows as one run at the input's pitch `iw` (outputs at flat
                // offset `i` read the input from `i` on), so the tiles span rows instead of restarting with a
                // partial vector on each; the `k − 1` values that straddle two rows are computed and dropped.
                let rows_per_block = (super::WIDE_BLOCK_FLOATS / (p * c.iw)).clamp(1, oh);
                wide.resize(p * rows_per_block * c.iw, 0.0);
                for y0 in (0..oh).step_by(rows_per_block) {
                    let rows = rows_per_block.min(oh - y0);
                    let pitch = rows * c.iw;
                    tiles.run(simd, &mut wide, pitch, (y0 * c.iw, 0), (rows - 1) * c.iw + ow);
                    for j in 0..p {
                        for r in 0..rows {
                            o[j * plane + (y0 + r) * ow..][..ow].copy_from_slice(&wide[j * pitch + r * c.iw..][..ow]);
                        }
                    }
                }
            } else {
                for y in 0..oh {
                    tiles.run(simd, o, plane, (y * c.iw, y * ow), ow);
                }
            }
        }
        super::scratch::give_back(&super::scratch::PACKED, packed);
        super::scratch::give_back(&super::scratch::WIDE, wide);
    }
}

/// One tile of planes' runs of outputs.
struct Tiles<'a, 'b> {
    c: &'b Correlation<'a>,
    packed: &'b [f32],
    p0: usize,
    p: usize,
}

impl Tiles<'_, '_> {
    /// `n` outputs of each plane, whose inputs start at offset `src` of each input plane, stored from offset `at`
    /// of planes `dst_plane` apart in `out`: register tiles of `TILE_Q` vectors (`TILE_Q_FEW_PLANES` for tiles of
    /// at most 3 planes on runs that long), then either one more that ends
    /// at the run's end or tiles of one vector, the last one ending at the run's end (a method, not a closure,
    /// for the SIMD target features: see [`RowTile::dispatch`]).
    #[inline(always)]
    fn run<S: Simd>(&self, simd: S, out: &mut [f32], dst_plane: usize, (src, at): (usize, usize), n: usize) {
        let lanes = S::F32_LANES;
        let tile = |x0| RowTile {
            c: self.c,
            packed: self.packed,
            p0: self.p0,
            src: src + x0,
            at: at + x0,
        };
        let tq = if self.p <= 3 && n >= TILE_Q_FEW_PLANES * lanes {
            TILE_Q_FEW_PLANES
        } else {
            TILE_Q
        };
        let mut x0 = 0;
        while x0 + tq * lanes <= n {
            tile(x0).dispatch(simd, self.p, tq, out, dst_plane);
            x0 += tq * lanes;
        }
        // More than one vector left after a full tile: one full tile that ends at the run's end, over outputs
        // already written (the same operations in the same order, so the same bits), instead of two of one
        // vector, which make more loads per multiply-add.
        if x0 > 0 && n - x0 > lanes {
            tile(n - tq * lanes).dispatch(simd, self.p, tq, out, dst_plane);
            return;
        }
        while x0 + lanes <= n {
            tile(x0).dispatch(simd, self.p, 1, out, dst_plane);
            x0 += lanes;
        }
        if x0 < n {
            tile(n - lanes).dispatch(simd, self.p, 1, out, dst_plane);
        }
    }
}

/// Output planes `p0 .. p0 + P`, `Q · lanes` outputs from offset `at` of their planes, whose inputs start at
/// offset `src` of each input plane (`y · iw + x` for output row `y`, column `x`).
struct RowTile<'a, 'b> {
    c: &'b Correlation<'a>,
    /// The tile's weights `[r][ky][kx][p]`: the `P` weights of one input position side by side.
    packed: &'b [f32],
    p0: usize,
    src: usize,
    at: usize,
}

impl RowTile<'_, '_> {
    /// [`RowTile::run`] for `p` planes and `q` vectors (a match, not a closure: a closure would not inherit the
    /// SIMD target features and would make every intrinsic a call). The two full tiles of 3 × 3 kernels run
    /// with the side a constant, so their kernel loops unroll: the dense model's 3 × 3 layer (16 → 16
    /// channels, 200 px, batch 32) took its forward from 48.8-49.4 to 40.6-40.9 ms (min of 20, two interleaved
    /// rounds, AMD EPYC family 25 model 1; docs/RESULTS.md). Every other tile reads the side from the
    /// correlation, which keeps the kernels' code (and compile time) from doubling.
    #[inline(always)]
    fn dispatch<S: Simd>(&self, simd: S, p: usize, q: usize, o: &mut [f32], plane: usize) {
        match (p, q, self.c.k) {
            (3, 3, 3) => self.run::<S, 3, 3, 3>(simd, o, plane),
            (4, 2, 3) => self.run::<S, 4, 2, 3>(simd, o, plane),
            (3, 3, _) => self.run::<S, 3, 3, 0>(simd, o, plane),
            (2, 3, _) => self.run::<S, 2, 3, 0>(simd, o, plane),
            (1, 3, _) => self.run::<S, 1, 3, 0>(simd, o, plane),
            (4, 2, _) => self.run::<S, 4, 2, 0>(simd, o, plane),
            (3, 2, _) => self.run::<S, 3, 2, 0>(simd, o, plane),
            (2, 2, _) => self.run::<S, 2, 2, 0>(simd, o, plane),
            (_, 2, _) => self.run::<S, 1, 2, 0>(simd, o, plane),
            (4, _, _) => self.run::<S, 4, 1, 0>(simd, o, plane),
            (3, _, _) => self.run::<S, 3, 1, 0>(simd, o, plane),
            (2, _, _) => self.run::<S, 2, 1, 0>(simd, o, plane),
            (_, _, _) => self.run::<S, 1, 1, 0>(simd, o, plane),
        }
    }

    /// Sums the tile in registers and stores it into `out` (planes from `p0`, `plane` values apart). With `K`
    /// nonzero (the correlation's side), the kernel loops have constant trip counts and unroll.
    #[inline(always)]
    fn run<S: Simd, const P: usize, const Q: usize, const K: usize>(&self, simd: S, out: &mut [f32], plane: usize) {
        let c = self.c;
        let (k, lanes) = (if K == 0 { c.k } else { K }, S::F32_LANES);
        let kk = k * k;
        let init: [f32; P] = std::array::from_fn(|p| c.init.map_or(0.0, |v| v[self.p0 + p]));
        let mut a = [[simd.splat_f32s(0.0); Q]; P];
        for (ap, &v) in a.iter_mut().zip(&init) {
            *ap = [simd.splat_f32s(v); Q];
        }
        for r in 0..c.planes_in {
            for ky in 0..k {
                let row = &c.inp[(r * c.ih + ky) * c.iw + self.src..][..Q * lanes + k - 1];
                let w_row = &self.packed[(r * kk + ky * k) * P..][..k * P];
                // One window of the row per kernel column: slices of a constant length, so the vector loads
                // need no bounds checks.
                for (window, w_kx) in row.windows(Q * lanes).zip(w_row.chunks_exact(P)) {
                    let xs = S::as_simd_f32s(window).0;
                    let xv: [S::f32s; Q] = std::array::from_fn(|q| xs[q]);
                    for (ap, &w) in a.iter_mut().zip(w_kx) {
                        let wv = simd.splat_f32s(w);
                        for (aq, &xq) in ap.iter_mut().zip(&xv) {
                            *aq = simd.mul_add_e_f32s(wv, xq, *aq);
                        }
                    }
                }
            }
        }
        for (p, ap) in a.iter().enumerate() {
            let dst = &mut out[p * plane + self.at..][..Q * lanes];
            let (dst, _) = S::as_mut_simd_f32s(dst);
            dst.copy_from_slice(ap);
        }
    }
}

/// Rows narrower than one vector: the same sums in scalar code.
fn scalar(c: &Correlation<'_>, p0: usize, out: &mut [f32]) {
    let (oh, ow, k) = (c.oh(), c.ow(), c.k);
    let kk = k * k;
    for (p, o) in out.chunks_mut(oh * ow).enumerate() {
        let w = &c.wt[(p0 + p) * c.planes_in * kk..][..c.planes_in * kk];
        let init = c.init.map_or(0.0, |v| v[p0 + p]);
        for y in 0..oh {
            for x in 0..ow {
                let mut s = init;
                for r in 0..c.planes_in {
                    for ky in 0..k {
                        let row = &c.inp[(r * c.ih + y + ky) * c.iw + x..][..k];
                        for (wv, xv) in w[r * kk + ky * k..][..k].iter().zip(row) {
                            s = wv.mul_add(*xv, s);
                        }
                    }
                }
                o[y * ow + x] = s;
            }
        }
    }
}
