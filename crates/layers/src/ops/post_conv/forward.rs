//! The fused tail's forward on one plane, on SIMD vectors (the instruction set of [`crate::simd`]: AVX-512 or
//! AVX2 + FMA where the CPU has them, else scalar code with the same bits).
//!
//! Per pooled row, three passes over the two input rows (a plane of at most [`FLAT_MAX_FLOATS`] values runs each
//! pass once over the whole plane instead, the same operations on every value):
//! 1. batch norm and dropout, `t = x·scale + shift` (a product, then a sum: no fused multiply-add, so the bits
//!    equal the scalar path's), zero where dropped, else times the kept scale; and its LeakyReLU `a`;
//! 2. at every column `c`, the maximum of the window that starts there: first along each row (column `c + 1`
//!    wins only if strictly greater), then down (row 1 wins only if strictly greater), with the winner's `t`,
//!    multiplier and code carried along by selects. This order picks the first maximum in row-major order, as a
//!    scan of the four with a strict `>` does. Odd columns start no window; their lanes are computed and unused;
//! 3. the even columns' maxima and codes into the pooled row.
//!
//! A scalar, branchy scan of the four candidates per window (the design before) ran at the speed of its
//! mispredicted branches: 45 ms for the first block at 200 px, more than the convolution's forward.

use pulp::{Simd, WithSimd};

use super::super::drop_mask::DropMask;

/// The scratch rows of one plane's forward (for both input rows: multipliers, dropped-out batch-norm outputs,
/// their LeakyReLU; per window start: the maximum and the code as a float).
pub(super) struct Scratch {
    /// The multipliers of a block of whole input rows, [`MASK_BLOCK_FLOATS`] or more, filled by one call.
    block: Vec<f32>,
    m: [Vec<f32>; 2],
    t: [Vec<f32>; 2],
    a: [Vec<f32>; 2],
    best: Vec<f32>,
    code: Vec<f32>,
    /// A small plane's multipliers, batch-norm outputs, LeakyReLU, window maxima and codes, whole
    /// ([`FLAT_MAX_FLOATS`]).
    flat: [Vec<f32>; 5],
}

impl Scratch {
    /// Scratch for rows of `2 · wo` columns.
    pub(super) fn new(wo: usize) -> Scratch {
        let row = || vec![0f32; 2 * wo];
        Scratch {
            block: Vec::new(),
            m: [vec![1f32; 2 * wo], vec![1f32; 2 * wo]],
            t: [row(), row()],
            a: [row(), row()],
            best: row(),
            code: row(),
            flat: Default::default(),
        }
    }
}

/// Planes of at most this many values (16 KiB) run each pass once over the whole plane, as one run of vectors at
/// the plane's pitch, instead of pooled row by pooled row: the trajectory model's third block has 960 planes of
/// 19 × 19 per batch, where rows of 18 used columns made two vectors and a scalar tail per pass and row, and the
/// tail's forward took 0.65 ms against the convolution's 0.59. A larger plane keeps the row-pair passes, whose
/// rows stay in L1.
const FLAT_MAX_FLOATS: usize = 4096;

/// Multipliers filled per call of [`DropMask::fill`], at least (whole pairs of input rows, the block's first row
/// even): the fill's hashes run as vector code only on runs of 128 values or more (the compiler's choice), and the
/// first block at 100 px has rows of 94. Filled row by row, the mask was two thirds of that tail's forward (60–65
/// against 20–24 ms without dropout, batch 320, AMD EPYC family 25 model 1).
const MASK_BLOCK_FLOATS: usize = 2048;

/// One plane: `x` (`h × w`, row-major) to the pooled `y` and the winners' `codes` (`ho × wo`, `ho = h / 2`,
/// `wo = w / 2`), elements numbered from `base` for the dropout mask.
pub(super) struct PlaneForward<'a> {
    pub(super) x: &'a [f32],
    pub(super) w: usize,
    pub(super) wo: usize,
    pub(super) scale: f32,
    pub(super) shift: f32,
    pub(super) slope: f32,
    pub(super) mask: DropMask,
    pub(super) base: u64,
    pub(super) y: &'a mut [f32],
    pub(super) codes: &'a mut [u8],
    pub(super) scratch: &'a mut Scratch,
}

/// Batch norm and dropout of one value (multiplier `m`: 0 if dropped).
#[inline(always)]
fn bn_drop(x: f32, m: f32, scale: f32, shift: f32) -> f32 {
    let t = x * scale + shift;
    if m == 0.0 {
        0.0
    } else {
        t * m
    }
}

#[inline(always)]
fn leaky(t: f32, slope: f32) -> f32 {
    if t >= 0.0 {
        t
    } else {
        t * slope
    }
}

/// Pass 2 on scalars at window start `c` of the two rows `a`, `t`, `m` (LeakyReLU, batch norm, multipliers):
/// `(maximum, code)`, as the vector lanes compute it.
#[inline(always)]
fn window(a: [&[f32]; 2], t: [&[f32]; 2], m: [&[f32]; 2], c: usize) -> (f32, f32) {
    let row = |r: usize| {
        let right = a[r][c + 1] > a[r][c];
        let k = c + usize::from(right);
        (a[r][k], t[r][k], m[r][k], if right { 1.0 } else { 0.0 })
    };
    let (r0, r1) = (row(0), row(1));
    let down = r1.0 > r0.0;
    let (a, t, m, right) = if down { r1 } else { r0 };
    let code =
        right + if down { 2.0 } else { 0.0 } + if t < 0.0 { 4.0 } else { 0.0 } + if m == 0.0 { 8.0 } else { 0.0 };
    (a, code)
}

/// The vector constants of the passes: the batch norm's scale and shift, the LeakyReLU slope, and 0, 1, 2, 4, 8.
#[derive(Clone, Copy)]
struct Splats<S: Simd> {
    sc: S::f32s,
    sh: S::f32s,
    sl: S::f32s,
    zero: S::f32s,
    one: S::f32s,
    two: S::f32s,
    four: S::f32s,
    eight: S::f32s,
}

impl<S: Simd> Splats<S> {
    #[inline(always)]
    fn new(simd: S, scale: f32, shift: f32, slope: f32) -> Self {
        let [sc, sh, sl, zero, one, two, four, eight] =
            [scale, shift, slope, 0.0, 1.0, 2.0, 4.0, 8.0].map(|v| simd.splat_f32s(v));
        Splats {
            sc,
            sh,
            sl,
            zero,
            one,
            two,
            four,
            eight,
        }
    }
}

/// Pass 1 over a run: `t = bn_drop(x, m)` and `a = leaky(t)`, whole vectors, then the rest in scalar code.
#[inline(always)]
fn bn_leaky<S: Simd>(
    simd: S,
    k: Splats<S>,
    (scale, shift, slope): (f32, f32, f32),
    (x, m): (&[f32], &[f32]),
    (t, a): (&mut [f32], &mut [f32]),
) {
    let (xv, xt) = S::as_simd_f32s(x);
    let (mv, mt) = S::as_simd_f32s(m);
    let (tv, tt) = S::as_mut_simd_f32s(t);
    let (av, at) = S::as_mut_simd_f32s(a);
    for (((t, a), &xx), &m) in tv.iter_mut().zip(av.iter_mut()).zip(xv).zip(mv) {
        let u = simd.mul_f32s(simd.add_f32s(simd.mul_f32s(xx, k.sc), k.sh), m);
        let u = simd.select_f32s(simd.equal_f32s(m, k.zero), k.zero, u);
        *t = u;
        *a = simd.select_f32s(simd.greater_than_or_equal_f32s(u, k.zero), u, simd.mul_f32s(u, k.sl));
    }
    for (((t, a), &xx), &m) in tt.iter_mut().zip(at.iter_mut()).zip(xt).zip(mt) {
        *t = bn_drop(xx, m, scale, shift);
        *a = leaky(*t, slope);
    }
}

/// Pass 2 on one vector of window starts, from the LeakyReLU outputs `a`, batch-norm outputs `t` and multipliers
/// `m` at the starts, one column on, the row below and one column on there: `(maximum, code)`.
#[inline(always)]
fn window_vec<S: Simd>(simd: S, k: Splats<S>, a: [S::f32s; 4], t: [S::f32s; 4], m: [S::f32s; 4]) -> (S::f32s, S::f32s) {
    let r0 = simd.greater_than_f32s(a[1], a[0]);
    let (ha0, ht0, hm0) = (
        simd.select_f32s(r0, a[1], a[0]),
        simd.select_f32s(r0, t[1], t[0]),
        simd.select_f32s(r0, m[1], m[0]),
    );
    let r1 = simd.greater_than_f32s(a[3], a[2]);
    let (ha1, ht1, hm1) = (
        simd.select_f32s(r1, a[3], a[2]),
        simd.select_f32s(r1, t[3], t[2]),
        simd.select_f32s(r1, m[3], m[2]),
    );
    let down = simd.greater_than_f32s(ha1, ha0);
    let best = simd.select_f32s(down, ha1, ha0);
    let tw = simd.select_f32s(down, ht1, ht0);
    let mw = simd.select_f32s(down, hm1, hm0);
    let right = simd.select_f32s(
        down,
        simd.select_f32s(r1, k.one, k.zero),
        simd.select_f32s(r0, k.one, k.zero),
    );
    let c = simd.add_f32s(right, simd.select_f32s(down, k.two, k.zero));
    let c = simd.add_f32s(c, simd.select_f32s(simd.less_than_f32s(tw, k.zero), k.four, k.zero));
    (
        best,
        simd.add_f32s(c, simd.select_f32s(simd.equal_f32s(mw, k.zero), k.eight, k.zero)),
    )
}

impl WithSimd for PlaneForward<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        if self.wo == 0 {
            return;
        }
        if 2 * (self.y.len() / self.wo) * self.w <= FLAT_MAX_FLOATS {
            return flat(simd, self);
        }
        let PlaneForward {
            x,
            w,
            wo,
            scale,
            shift,
            slope,
            mask,
            base,
            y,
            codes,
            scratch: s,
        } = self;
        let n = 2 * wo;
        let k = Splats::new(simd, scale, shift, slope);
        let pairs_per_block = MASK_BLOCK_FLOATS.div_ceil(2 * w);
        let rows_used = 2 * (y.len() / wo);
        for (i, (yr, cr)) in y.chunks_exact_mut(wo).zip(codes.chunks_exact_mut(wo)).enumerate() {
            if !mask.is_identity() && i % pairs_per_block == 0 {
                let rows = (2 * pairs_per_block).min(rows_used - 2 * i);
                s.block.resize(rows * w, 0.0);
                mask.fill(base + (2 * i * w) as u64, &mut s.block);
            }
            // Pass 1.
            for r in 0..2 {
                let row = 2 * i + r;
                if !mask.is_identity() {
                    let at = (row - 2 * (i - i % pairs_per_block)) * w;
                    s.m[r].copy_from_slice(&s.block[at..at + n]);
                }
                bn_leaky(
                    simd,
                    k,
                    (scale, shift, slope),
                    (&x[row * w..row * w + n], &s.m[r]),
                    (&mut s.t[r], &mut s.a[r]),
                );
            }
            // Pass 2 over window starts 0 .. n − 1 (column c + 1 exists for each).
            let l = n - 1;
            let (vecs, tail) = {
                let (head, tail) = S::as_simd_f32s(&s.a[0][..l]);
                (head.len(), tail.len())
            };
            {
                fn cur<S: Simd>(v: &[f32], l: usize) -> &[S::f32s] {
                    S::as_simd_f32s(&v[..l]).0
                }
                fn nxt<S: Simd>(v: &[f32], l: usize) -> &[S::f32s] {
                    S::as_simd_f32s(&v[1..=l]).0
                }
                let (a0, a0n, a1, a1n) = (
                    cur::<S>(&s.a[0], l),
                    nxt::<S>(&s.a[0], l),
                    cur::<S>(&s.a[1], l),
                    nxt::<S>(&s.a[1], l),
                );
                let (t0, t0n, t1, t1n) = (
                    cur::<S>(&s.t[0], l),
                    nxt::<S>(&s.t[0], l),
                    cur::<S>(&s.t[1], l),
                    nxt::<S>(&s.t[1], l),
                );
                let (m0, m0n, m1, m1n) = (
                    cur::<S>(&s.m[0], l),
                    nxt::<S>(&s.m[0], l),
                    cur::<S>(&s.m[1], l),
                    nxt::<S>(&s.m[1], l),
                );
                let best = S::as_mut_simd_f32s(&mut s.best[..l]).0;
                let code = S::as_mut_simd_f32s(&mut s.code[..l]).0;
                for j in 0..vecs {
                    (best[j], code[j]) = window_vec(
                        simd,
                        k,
                        [a0[j], a0n[j], a1[j], a1n[j]],
                        [t0[j], t0n[j], t1[j], t1n[j]],
                        [m0[j], m0n[j], m1[j], m1n[j]],
                    );
                }
            }
            for c in l - tail..l {
                (s.best[c], s.code[c]) = window([&s.a[0], &s.a[1]], [&s.t[0], &s.t[1]], [&s.m[0], &s.m[1]], c);
            }
            // Pass 3.
            for (j, (yo, co)) in yr.iter_mut().zip(cr.iter_mut()).enumerate() {
                *yo = s.best[2 * j];
                *co = s.code[2 * j] as u8;
            }
        }
    }
}

/// [`PlaneForward`] of a plane of at most [`FLAT_MAX_FLOATS`] used values: each pass once over the whole plane at
/// its pitch `w`. Pass 2 computes a window at every position of the even rows' span (the odd rows' and the last
/// columns' windows are computed and unused), with the same comparisons and selects as the row-pair passes, so
/// every output and code has the same bits.
#[inline(always)]
fn flat<S: Simd>(simd: S, p: PlaneForward<'_>) {
    let (w, wo) = (p.w, p.wo);
    let ho = p.y.len() / wo;
    if ho == 0 {
        return;
    }
    let len = 2 * ho * w;
    let span = (2 * ho - 2) * w + 2 * wo - 1;
    let [m, t, a, best, code] = &mut p.scratch.flat;
    for v in [&mut *m, &mut *t, &mut *a] {
        v.resize(len, 0.0);
    }
    for v in [&mut *best, &mut *code] {
        v.resize(span, 0.0);
    }
    p.mask.fill(p.base, m);
    let k = Splats::new(simd, p.scale, p.shift, p.slope);
    // Pass 1 over the used rows.
    bn_leaky(simd, k, (p.scale, p.shift, p.slope), (&p.x[..len], m), (t, a));
    // Pass 2 at every start `i` of the span from the first even row to the last one's last window: row `i`,
    // `i + 1` and the row below, `i + w`, `i + w + 1`; a vector of starts at a time, then the rest.
    let lanes = S::F32_LANES;
    let vecs = span / lanes;
    {
        let bv = S::as_mut_simd_f32s(best).0;
        let cv = S::as_mut_simd_f32s(code).0;
        for (j, (bj, cj)) in bv.iter_mut().zip(cv.iter_mut()).enumerate() {
            let i = j * lanes;
            (*bj, *cj) = window_vec(
                simd,
                k,
                around::<S>(a, i, w),
                around::<S>(t, i, w),
                around::<S>(m, i, w),
            );
        }
    }
    for i in vecs * lanes..span {
        (best[i], code[i]) = window([a, &a[w..]], [t, &t[w..]], [m, &m[w..]], i);
    }
    // Pass 3: the windows that start an output, at even rows and even columns.
    for (r, (yr, cr)) in p.y.chunks_exact_mut(wo).zip(p.codes.chunks_exact_mut(wo)).enumerate() {
        let row = 2 * r * w;
        for (j, (yo, co)) in yr.iter_mut().zip(cr.iter_mut()).enumerate() {
            *yo = best[row + 2 * j];
            *co = code[row + 2 * j] as u8;
        }
    }
}

/// The vectors at `v[i..]`, one column on, the row `w` below and one column on there.
#[inline(always)]
fn around<S: Simd>(v: &[f32], i: usize, w: usize) -> [S::f32s; 4] {
    [
        load::<S>(v, i),
        load::<S>(v, i + 1),
        load::<S>(v, i + w),
        load::<S>(v, i + w + 1),
    ]
}

/// The vector at `v[i..]`.
#[inline(always)]
fn load<S: Simd>(v: &[f32], i: usize) -> S::f32s {
    S::as_simd_f32s(&v[i..i + S::F32_LANES]).0[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scan this kernel replaced: per window the four candidates in row-major order, the first strict
    /// maximum from −∞ winning. `(scale, shift, slope)` as the kernel's fields.
    fn reference(x: &[f32], (w, ho, wo): (usize, usize, usize), mask: DropMask, base: u64) -> (Vec<f32>, Vec<u8>) {
        let (scale, shift, slope) = COEFS;
        let (mut y, mut codes) = (Vec::new(), Vec::new());
        let mut m = vec![1f32; x.len()];
        mask.fill(base, &mut m);
        for i in 0..ho {
            for j in 0..wo {
                let (mut best, mut code) = (f32::NEG_INFINITY, 0u8);
                for k in 0..4u8 {
                    let at = (2 * i + usize::from(k >> 1)) * w + 2 * j + usize::from(k & 1);
                    let t = bn_drop(x[at], m[at], scale, shift);
                    let a = leaky(t, slope);
                    if a > best {
                        best = a;
                        code = k | (u8::from(t < 0.0) << 2) | (u8::from(m[at] == 0.0) << 3);
                    }
                }
                y.push(best);
                codes.push(code);
            }
        }
        (y, codes)
    }

    /// `(scale, shift, slope)` of the test.
    const COEFS: (f32, f32, f32) = (1.5, -0.25, 0.01);

    #[test]
    fn pooled_rows_match_a_scan_of_the_four_candidates_on_vectors_and_scalars() {
        // Values from a small set, so ties and zeros are common; odd and even sizes, rows shorter and longer
        // than a vector; planes of at most `FLAT_MAX_FLOATS` used values (one run per pass: up to 11 × 301) and
        // larger ones (row pairs): rows narrower than a vector or a few vectors wide, odd and even heights
        // (2100 × 3, 1001 × 5, 300 × 17), a mask filled in blocks of 3 pairs of rows then 2 (11 × 421) and of one
        // pair each (10 × 1030).
        let mut state = 12345u64;
        let flat = [(2, 2), (3, 5), (4, 17), (6, 33), (5, 64), (2, 3), (11, 301)];
        let row_pairs = [(2100, 3), (1001, 5), (300, 17), (11, 421), (10, 1030)];
        for (h, w) in flat.into_iter().chain(row_pairs) {
            assert_eq!(
                2 * (h / 2) * w <= FLAT_MAX_FLOATS,
                flat.contains(&(h, w)),
                "{h}x{w}: the path the comment says"
            );
            let x: Vec<f32> = (0..h * w)
                .map(|_| {
                    state = seeded::mix(state, 1);
                    [-1.0, -0.5, 0.0, 0.5, 1.0][(state % 5) as usize]
                })
                .collect();
            let (ho, wo) = (h / 2, w / 2);
            for dropout in [0.0, 0.4] {
                let mask = DropMask::of(dropout, 9, true);
                // 0: the CPU's best, 1: scalar, 2: AVX-512's 16 lanes emulated.
                let run = |variant: usize| {
                    let (mut y, mut codes) = (vec![0f32; ho * wo], vec![0u8; ho * wo]);
                    let mut scratch = Scratch::new(wo);
                    let (scale, shift, slope) = COEFS;
                    let k = PlaneForward {
                        x: &x,
                        w,
                        wo,
                        scale,
                        shift,
                        slope,
                        mask,
                        base: 3,
                        y: &mut y,
                        codes: &mut codes,
                        scratch: &mut scratch,
                    };
                    match variant {
                        0 => pulp::Arch::new().dispatch(k),
                        1 => k.with_simd(pulp::Scalar::new()),
                        _ => k.with_simd(pulp::Scalar512b),
                    }
                    (y, codes)
                };
                let want = reference(&x, (w, ho, wo), mask, 3);
                for variant in [0, 1, 2] {
                    let (y, codes) = run(variant);
                    let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&y), bits(&want.0), "{h}x{w} p={dropout} variant {variant}");
                    assert_eq!(codes, want.1, "{h}x{w} p={dropout} variant {variant}");
                }
            }
        }
    }
}
