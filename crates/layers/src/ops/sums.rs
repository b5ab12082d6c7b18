//! Reductions of f32 slices into f64 totals, in f32 lanes per chunk: the lanes are independent, so the compiler
//! turns them into vector adds, where one running f32 sum is a chain of dependent scalar adds (4 cycles each).
//! The chunk's lanes are summed in a fixed order and the chunks in slice order, so the bits depend on the slice
//! alone, never on the thread that sums it.

/// Values summed in f32 lanes before their sums join the f64 totals (bounds the f32 rounding).
const CHUNK: usize = 1024;
/// f32 partial sums per chunk: two AVX2 vectors of each sum, which the compiler keeps in registers.
const LANES: usize = 16;

/// `Σ v`.
pub(crate) fn sum(values: &[f32]) -> f64 {
    pair_sums(values, values, |v, _| (v, 0.0)).0
}

/// `(Σ d, Σ d²)` for `d = v − shift`.
pub(crate) fn shifted_sums(values: &[f32], shift: f32) -> (f64, f64) {
    pair_sums(values, values, |v, _| {
        let d = v - shift;
        (d, d * d)
    })
}

/// `(Σ f(a, b).0, Σ f(a, b).1)` over `a` and `b` side by side (the shorter one's length).
#[inline(always)]
pub(crate) fn pair_sums(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> (f32, f32)) -> (f64, f64) {
    // Equal lengths, so that both sides' chunks and lane groups line up.
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    a.chunks(CHUNK)
        .zip(b.chunks(CHUNK))
        .fold((0.0, 0.0), |(s1, s2), (ca, cb)| {
            let (mut l1, mut l2) = ([0f32; LANES], [0f32; LANES]);
            let (wa, wb) = (ca.chunks_exact(LANES), cb.chunks_exact(LANES));
            let (mut r1, mut r2) = (0f32, 0f32);
            for (&x, &y) in wa.remainder().iter().zip(wb.remainder()) {
                let (p, q) = f(x, y);
                r1 += p;
                r2 += q;
            }
            for (pa, pb) in wa.zip(wb) {
                for (((s, t), &x), &y) in l1.iter_mut().zip(l2.iter_mut()).zip(pa).zip(pb) {
                    let (p, q) = f(x, y);
                    *s += p;
                    *t += q;
                }
            }
            let total = |l: [f32; LANES], r: f32| f64::from(l.iter().sum::<f32>() + r);
            (s1 + total(l1, r1), s2 + total(l2, r2))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_match_f64_for_every_remainder() {
        // Lengths below a lane group, between, across chunk boundaries.
        for len in [0usize, 1, 15, 16, 17, 1023, 1024, 1025, 5000] {
            let v: Vec<f32> = (0..len).map(|i| ((i * 37 % 101) as f32 - 50.0) / 7.0).collect();
            let exact: f64 = v.iter().map(|&x| f64::from(x)).sum();
            assert!((sum(&v) - exact).abs() <= 1e-3, "len {len}: {} vs {exact}", sum(&v));
            let (d, d2) = shifted_sums(&v, 1.5);
            let want_d: f64 = v.iter().map(|&x| f64::from(x) - 1.5).sum();
            let want_d2: f64 = v.iter().map(|&x| (f64::from(x) - 1.5).powi(2)).sum();
            assert!(
                (d - want_d).abs() <= 1e-3 && (d2 - want_d2).abs() <= 1e-5 * want_d2.max(1.0),
                "len {len}"
            );
        }
    }

    #[test]
    fn sides_of_different_lengths_pair_over_the_shorter() {
        // The longer side's extra values are dropped, not paired out of step with the shorter side's lane groups
        // and remainder.
        let a: Vec<f32> = (0..20).map(|i| i as f32).collect();
        let b: Vec<f32> = (0..1100).map(|i| 1.0 + (i % 7) as f32).collect();
        let got = pair_sums(&a, &b, |x, y| (x * y, y));
        let want = pair_sums(&a, &b[..20], |x, y| (x * y, y));
        let exact: f64 = a.iter().zip(&b).map(|(&x, &y)| f64::from(x * y)).sum();
        assert_eq!(got, want);
        assert_eq!(got.0, exact);
    }
}
