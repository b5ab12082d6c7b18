//! An activation and the dropout after it as one custom op, `y = act(x) · m` with `m` the seeded dropout
//! multipliers ([`super::dropout_multipliers`]): the forward reads `x` once and writes `y`, the backward
//! `dx = g · m · act'(x)` regenerates the mask from the seed instead of storing it.
//!
//! Replaces, per call, candle's activation, a mask tensor built element by element, its multiplication and the
//! three backward nodes they leave (the trajectory model's feed-forward runs it on `[B·T, 2048]`). GELU uses an
//! erf that vectorises (a rational fit, below), where candle calls libm's scalar `erff` forward and twice more in
//! its backward.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use pulp::{Simd, WithSimd};
use rayon::prelude::*;

use super::drop_mask::DropMask;

/// The activation before the dropout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    /// `x` itself (dropout alone).
    Identity,
    /// `max(x, 0)`.
    Relu,
    /// `x · Φ(x)` with the exact normal CDF, `0.5 x (1 + erf(x / √2))` (PyTorch's default GELU).
    GeluErf,
    /// `x` where `x > 0`, else `slope · x` (derivative `slope` at 0, as PyTorch's).
    LeakyRelu {
        /// The negative slope.
        slope: f32,
    },
}

/// ReLU's derivative, 0 at 0 (as PyTorch's).
#[inline]
fn relu_derivative(x: f32) -> f32 {
    if x > 0.0 {
        1.0
    } else {
        0.0
    }
}

/// `out = f(x) · m` over one chunk starting at element `start`, in mask blocks; `f` is a concrete function, so
/// each activation gets its own loop (the compiler vectorises it).
#[inline]
fn forward_block(f: impl Fn(f32) -> f32, mask: DropMask, start: usize, x: &[f32], out: &mut [f32]) {
    let mut m = [0f32; BLOCK];
    for (b, (o, x)) in out.chunks_mut(BLOCK).zip(x.chunks(BLOCK)).enumerate() {
        let m = &mut m[..o.len()];
        mask.fill((start + b * BLOCK) as u64, m);
        for ((o, &x), &m) in o.iter_mut().zip(x).zip(m.iter()) {
            *o = f(x) * m;
        }
    }
}

/// `out = g · m · f'(x)` over one chunk starting at element `start` (`df` the derivative).
#[inline]
fn backward_block(df: impl Fn(f32) -> f32, mask: DropMask, start: usize, (x, g): (&[f32], &[f32]), out: &mut [f32]) {
    let mut m = [0f32; BLOCK];
    for (b, ((o, x), g)) in out
        .chunks_mut(BLOCK)
        .zip(x.chunks(BLOCK))
        .zip(g.chunks(BLOCK))
        .enumerate()
    {
        let m = &mut m[..o.len()];
        mask.fill((start + b * BLOCK) as u64, m);
        for (((o, &x), &g), &m) in o.iter_mut().zip(x).zip(g).zip(m.iter()) {
            *o = g * m * df(x);
        }
    }
}

/// erf for f32: `x · P(x²) / Q(x²)` on `x` clamped to ±4 (beyond, erf is ±1 in f32), odd degree-13 over even
/// degree-8 monomials. Coefficients of the rational fit used by Eigen's and XLA's vectorised f32 erf. Max
/// absolute error 4.2e-7 on [−6, 6] (test below against an f64 series).
#[inline]
pub fn erf_f32(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let mut p = ERF_P[0];
    for &c in &ERF_P[1..] {
        p = p * x2 + c;
    }
    let mut q = ERF_Q[0];
    for &c in &ERF_Q[1..] {
        q = q * x2 + c;
    }
    x * p / q
}

/// [`erf_f32`]'s numerator in `x²`, highest degree first.
const ERF_P: [f32; 7] = [
    -2.726_142_3e-10,
    2.770_681_4e-8,
    -2.101_024e-6,
    -5.692_506_4e-5,
    -7.349_906_3e-4,
    -2.954_6e-3,
    -1.609_603_3e-2,
];
/// [`erf_f32`]'s denominator in `x²`, highest degree first.
const ERF_Q: [f32; 5] = [
    -1.456_607_2e-5,
    -2.133_740_6e-4,
    -1.682_827e-3,
    -7.373_329_3e-3,
    -1.426_474e-2,
];

/// `e^x` for f32 by range reduction `x = k ln 2 + r`, `|r| ≤ ln 2 / 2`, and a degree-7 Taylor polynomial of `e^r`
/// (relative error below 1e-7); `x` clamped to [−87.3, 88.3], where `2^k` stays a normal f32. Branch-free, so
/// loops of it vectorise.
#[inline]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2_E: f32 = std::f32::consts::LOG2_E;
    let x = x.clamp(-87.3, 88.3);
    let t = x * LOG2_E + EXP_ROUND;
    let k = t - EXP_ROUND;
    let r = x - k * EXP_LN2_HI - k * EXP_LN2_LO;
    let mut p = EXP_TAYLOR[0];
    for &c in &EXP_TAYLOR[1..] {
        p = p * r + c;
    }
    // `t`'s low mantissa bits hold k (two's complement): 2^k's exponent field is `k + 127` shifted into place,
    // with no float-to-int conversion (a saturating `as` cast kept the loop from vectorising).
    let scale = f32::from_bits(t.to_bits().wrapping_add(127) << 23);
    p * scale
}

/// ln 2 in two parts: the high part has few mantissa bits, so `k · EXP_LN2_HI` is exact for |k| < 2^9.
const EXP_LN2_HI: f32 = 0.693_145_75;
/// The low part of ln 2.
const EXP_LN2_LO: f32 = 1.428_606_8e-6;
/// 1.5 · 2^23: adding and subtracting it rounds to the nearest integer (ties to even) for |v| < 2^22.
const EXP_ROUND: f32 = 12_582_912.0;
/// `e^r`'s degree-7 Taylor polynomial, highest degree first.
const EXP_TAYLOR: [f32; 8] = [
    1.0 / 5040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
    1.0,
    1.0,
];

/// GELU with the exact normal CDF, `0.5 x (1 + erf(x / √2))`.
#[inline]
pub fn gelu_erf(x: f32) -> f32 {
    0.5 * x * (1.0 + erf_f32(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// `d/dx gelu(x) = Φ(x) + x φ(x)`.
#[inline]
fn gelu_erf_derivative(x: f32) -> f32 {
    // 1 / √(2π)
    const INV_SQRT_2PI: f32 = 0.398_942_3;
    let cdf = 0.5 * (1.0 + erf_f32(x * std::f32::consts::FRAC_1_SQRT_2));
    cdf + x * INV_SQRT_2PI * exp_f32(-0.5 * x * x)
}

/// GELU's backward block by block, `out = g · m · gelu'(x)`, with the derivative evaluated on SIMD vectors
/// ([`crate::simd`]: AVX-512 or AVX2 + FMA where the CPU has them): the same polynomials as
/// [`gelu_erf_derivative`], whose scalar loop the compiler could only vectorise four lanes wide (SSE2) and without
/// fused multiply-adds. Results agree with the scalar derivative to a few ulps, not bit for bit (the fused
/// products round once). It walks the mask blocks itself rather than through [`backward_block`]: that takes the
/// derivative as a closure, and a closure calling SIMD methods does not inherit pulp's target features.
struct GeluBackward<'a> {
    mask: DropMask,
    start: usize,
    x: &'a [f32],
    g: &'a [f32],
    out: &'a mut [f32],
}

impl WithSimd for GeluBackward<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let GeluBackward { mask, start, x, g, out } = self;
        let mut m = [0f32; BLOCK];
        for (b, ((o, x), g)) in out
            .chunks_mut(BLOCK)
            .zip(x.chunks(BLOCK))
            .zip(g.chunks(BLOCK))
            .enumerate()
        {
            let m = &mut m[..o.len()];
            mask.fill((start + b * BLOCK) as u64, m);
            let (ov, ot) = S::as_mut_simd_f32s(o);
            let (xv, xt) = S::as_simd_f32s(x);
            let (gv, gt) = S::as_simd_f32s(g);
            let (mv, mt) = S::as_simd_f32s(m);
            for (((o, &x), &g), &m) in ov.iter_mut().zip(xv).zip(gv).zip(mv) {
                *o = simd.mul_f32s(simd.mul_f32s(g, m), gelu_derivative_simd(simd, x));
            }
            for (((o, &x), &g), &m) in ot.iter_mut().zip(xt).zip(gt).zip(mt) {
                *o = g * m * gelu_erf_derivative(x);
            }
        }
    }
}

/// `p(x) = (((first · x + c0) · x + c1) …)` by Horner's rule with fused multiply-adds.
#[inline(always)]
fn horner<S: Simd>(simd: S, x: S::f32s, first: f32, rest: &[f32]) -> S::f32s {
    let mut p = simd.splat_f32s(first);
    for &c in rest {
        p = simd.mul_add_e_f32s(p, x, simd.splat_f32s(c));
    }
    p
}

/// [`gelu_erf_derivative`] on a vector: `Φ(x) + x φ(x)` with [`erf_f32`]'s rational fit and [`exp_f32`]'s range
/// reduction.
#[inline(always)]
fn gelu_derivative_simd<S: Simd>(simd: S, x: S::f32s) -> S::f32s {
    const INV_SQRT_2PI: f32 = 0.398_942_3;
    // erf(x / √2), the argument clamped to ±4 as in `erf_f32`.
    let u = simd.mul_f32s(x, simd.splat_f32s(std::f32::consts::FRAC_1_SQRT_2));
    let u = simd.min_f32s(simd.max_f32s(u, simd.splat_f32s(-4.0)), simd.splat_f32s(4.0));
    let u2 = simd.mul_f32s(u, u);
    let p = horner(simd, u2, ERF_P[0], &ERF_P[1..]);
    let q = horner(simd, u2, ERF_Q[0], &ERF_Q[1..]);
    let erf = simd.div_f32s(simd.mul_f32s(u, p), q);
    let half = simd.splat_f32s(0.5);
    let cdf = simd.mul_add_e_f32s(half, erf, half);
    // e^(−x²/2), as `exp_f32`: x = k ln 2 + r, 2^k from the exponent bits.
    let e = simd.mul_f32s(simd.mul_f32s(x, x), simd.splat_f32s(-0.5));
    let e = simd.max_f32s(e, simd.splat_f32s(-87.3));
    let t = simd.mul_add_e_f32s(e, simd.splat_f32s(std::f32::consts::LOG2_E), simd.splat_f32s(EXP_ROUND));
    let k = simd.sub_f32s(t, simd.splat_f32s(EXP_ROUND));
    let r = simd.mul_add_e_f32s(simd.neg_f32s(k), simd.splat_f32s(EXP_LN2_HI), e);
    let r = simd.mul_add_e_f32s(simd.neg_f32s(k), simd.splat_f32s(EXP_LN2_LO), r);
    let poly = horner(simd, r, EXP_TAYLOR[0], &EXP_TAYLOR[1..]);
    let bits = simd.add_u32s(simd.transmute_u32s_f32s(t), simd.splat_u32s(127));
    let scale = simd.transmute_f32s_u32s(simd.wrapping_dyn_shl_u32s(bits, simd.splat_u32s(23)));
    let pdf = simd.mul_f32s(simd.mul_f32s(poly, scale), simd.splat_f32s(INV_SQRT_2PI));
    simd.mul_add_e_f32s(x, pdf, cdf)
}

/// Elements per task: tensors below two of these run on the calling thread.
const CHUNK: usize = 16 * 1024;
/// Elements per mask block (stack buffer).
const BLOCK: usize = 256;

/// `f(start, chunk_in, chunk_out)` over `CHUNK`-sized pieces, in parallel when there are several. Each output
/// element depends on its own inputs only, so the bits do not depend on the split.
fn for_chunks(f: impl Fn(usize, &mut [f32]) + Sync, out: &mut [f32]) {
    if out.len() < 2 * CHUNK || rayon::current_num_threads() < 2 {
        f(0, out);
    } else {
        out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, o)| f(c * CHUNK, o));
    }
}

/// `y = act(x) · m` element for element (element `i` of `x` takes the mask's multiplier `i`), on slices.
pub(in crate::ops) fn forward(act: Activation, mask: DropMask, x: &[f32], y: &mut [f32]) {
    for_chunks(
        |start, out| {
            let x = &x[start..start + out.len()];
            match act {
                Activation::Identity => forward_block(|v| v, mask, start, x, out),
                Activation::Relu => forward_block(|v: f32| v.max(0.0), mask, start, x, out),
                Activation::GeluErf => forward_block(gelu_erf, mask, start, x, out),
                Activation::LeakyRelu { slope } => {
                    forward_block(|v: f32| if v > 0.0 { v } else { v * slope }, mask, start, x, out)
                }
            }
        },
        y,
    );
}

/// `dx = g · m · act'(x)` element for element, on slices of one length.
pub(in crate::ops) fn backward(act: Activation, mask: DropMask, x: &[f32], g: &[f32], dx: &mut [f32]) {
    for_chunks(
        |start, out| {
            let (x, g) = (&x[start..start + out.len()], &g[start..start + out.len()]);
            match act {
                Activation::Identity => backward_block(|_| 1.0, mask, start, (x, g), out),
                Activation::Relu => backward_block(relu_derivative, mask, start, (x, g), out),
                Activation::GeluErf => crate::simd::dispatch(GeluBackward { mask, start, x, g, out }),
                Activation::LeakyRelu { slope } => {
                    backward_block(|v: f32| if v > 0.0 { 1.0 } else { slope }, mask, start, (x, g), out)
                }
            }
        },
        dx,
    );
}

/// Forward: `x → act(x) · m`.
struct ActDropout {
    act: Activation,
    mask: DropMask,
}

impl CustomOp1 for ActDropout {
    fn name(&self) -> &'static str {
        "pp-activation-dropout"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = super::f32_slice(s, l, "activation_dropout", "input")?;
        let mut y = vec![0f32; x.len()];
        forward(self.act, self.mask, x, &mut y);
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let g = grad.contiguous()?;
        Ok(Some(arg.apply_op2_no_bwd(
            &g,
            &ActDropoutGrad {
                act: self.act,
                mask: self.mask,
            },
        )?))
    }
}

/// Backward: `(x, g) → g · m · act'(x)`.
struct ActDropoutGrad {
    act: Activation,
    mask: DropMask,
}

impl CustomOp2 for ActDropoutGrad {
    fn name(&self) -> &'static str {
        "pp-activation-dropout-grad"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sg: &CpuStorage, lg: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = super::f32_slice(sx, lx, "activation_dropout", "input")?;
        let g = super::f32_slice(sg, lg, "activation_dropout", "gradient")?;
        if g.len() != x.len() {
            candle_core::bail!(
                "activation_dropout backward: gradient {:?} does not match input {:?}",
                lg.shape(),
                lx.shape()
            );
        }
        let mut dx = vec![0f32; x.len()];
        backward(self.act, self.mask, x, g, &mut dx);
        Ok((CpuStorage::F32(dx), lx.shape().clone()))
    }
}

/// `act(x)` followed by dropout with probability `dropout` and mask seed `seed` (no dropout unless `train`).
/// The mask is [`super::dropout_multipliers`]'s for the same parameters, element for element.
///
/// On the CPU in f32, the custom op above; on any other device or dtype, candle's activation times the mask.
pub fn activation_dropout(x: &Tensor, act: Activation, dropout: f32, seed: u64, train: bool) -> Result<Tensor> {
    let mask = DropMask::of(dropout, seed, train);
    if act == Activation::Identity && mask.is_identity() {
        return Ok(x.clone());
    }
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        return x.contiguous()?.apply_op1(ActDropout { act, mask });
    }
    let h = match act {
        Activation::Identity => x.clone(),
        Activation::Relu => x.relu()?,
        Activation::GeluErf => x.gelu_erf()?,
        Activation::LeakyRelu { slope } => candle_nn::ops::leaky_relu(x, f64::from(slope))?,
    };
    if mask.is_identity() {
        return Ok(h);
    }
    let m = mask.tensor(x.shape())?.to_device(x.device())?.to_dtype(x.dtype())?;
    h * m
}

#[cfg(test)]
mod tests {
    use super::super::PostConvParams;
    use super::*;

    /// erf in f64 by its Maclaurin series (|x| ≤ 3) or continued fraction of erfc (beyond): a reference to 1e-12.
    fn erf_f64(x: f64) -> f64 {
        if x.abs() <= 3.0 {
            let (mut term, mut sum) = (x, x);
            for n in 1..200 {
                term *= -x * x / n as f64;
                sum += term / (2 * n + 1) as f64;
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            // erfc(x) = exp(−x²)/√π · 1/(x + 1/2/(x + 1/(x + 3/2/(x + ...)))) (Lentz-free backward evaluation).
            let a = x.abs();
            let mut f = a;
            for k in (1..60).rev() {
                f = a + (k as f64 / 2.0) / f;
            }
            let erfc = (-a * a).exp() / std::f64::consts::PI.sqrt() / f;
            (1.0 - erfc).copysign(x)
        }
    }

    #[test]
    fn erf_and_exp_are_accurate_to_float_rounding() {
        let mut worst_erf = 0f64;
        let mut worst_exp = 0f64;
        for i in -60_000..=60_000 {
            let x = i as f32 / 10_000.0;
            worst_erf = worst_erf.max((f64::from(erf_f32(x)) - erf_f64(f64::from(x))).abs());
            let e = f64::from(x * 14.0).exp();
            worst_exp = worst_exp.max((f64::from(exp_f32(x * 14.0)) - e).abs() / e);
        }
        assert!(worst_erf < 5e-7, "erf error {worst_erf:e}");
        assert!(worst_exp < 3e-7, "exp relative error {worst_exp:e}");
        assert_eq!(erf_f32(0.0), 0.0);
        assert_eq!(erf_f32(10.0), erf_f32(4.0));
        assert!(exp_f32(-200.0) < 1e-37 && exp_f32(-200.0) >= 0.0);
        assert!(exp_f32(200.0).is_finite());
    }

    #[test]
    fn gelu_derivative_matches_finite_differences() {
        for i in -800..=800 {
            let x = f64::from(i) / 100.0;
            let g = |x: f64| 0.5 * x * (1.0 + erf_f64(x / std::f64::consts::SQRT_2));
            let want = (g(x + 1e-5) - g(x - 1e-5)) / 2e-5;
            let got = f64::from(gelu_erf_derivative(x as f32));
            assert!((got - want).abs() < 2e-6, "x = {x}: {got} vs {want}");
            assert!((f64::from(gelu_erf(x as f32)) - g(x)).abs() < 2e-6 * (1.0 + x.abs()));
        }
    }

    #[test]
    fn the_mask_is_dropout_multipliers_element_for_element() -> Result<()> {
        let dev = candle_core::Device::Cpu;
        // Longer than two chunks (the parallel path), with a tail that is not a multiple of the block or of 4.
        let n = 2 * CHUNK + 4 * BLOCK + 3;
        let x = Tensor::ones(n, candle_core::DType::F32, &dev)?;
        let params = PostConvParams {
            eps: 0.0,
            dropout: 0.3,
            slope: 0.0,
            train: true,
            seed: 11,
        };
        let want: Vec<f32> = super::super::dropout_multipliers(x.shape(), &params)?.to_vec1()?;
        let got: Vec<f32> = activation_dropout(&x, Activation::Identity, 0.3, 11, true)?.to_vec1()?;
        assert_eq!(got, want);
        // Any start and length (the attention's rows of 10 start off the groups of four).
        let mask = params.mask();
        for (start, len) in [(0usize, 3usize), (1, 2), (3, 10), (5, 4), (6, 33), (4096, 256)] {
            let mut m = vec![0f32; len];
            mask.fill(start as u64, &mut m);
            assert_eq!(m[..], want[start..start + len], "start {start}, length {len}");
        }
        // Evaluation: the activation alone.
        let xs = Tensor::new(&[-1.5f32, 0.0, 2.0], &dev)?;
        let relu: Vec<f32> = activation_dropout(&xs, Activation::Relu, 0.3, 11, false)?.to_vec1()?;
        assert_eq!(relu, vec![0.0, 0.0, 2.0]);
        Ok(())
    }
}
