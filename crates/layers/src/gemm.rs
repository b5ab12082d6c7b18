//! The one place that calls the `gemm` crate (an `unsafe` API): a bounds-checked strided matrix product.

use gemm::Parallelism;

/// A strided view of an `rows × cols` matrix inside a slice: element (i, j) is `data[offset + i·rs + j·cs]`.
#[derive(Clone, Copy)]
pub(crate) struct View {
    pub offset: usize,
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl View {
    /// A contiguous row-major `rows × cols` matrix at `offset`.
    pub fn row_major(offset: usize, rows: usize, cols: usize) -> Self {
        View {
            offset,
            rows,
            cols,
            rs: cols,
            cs: 1,
        }
    }

    /// The transpose of this view (no data moves).
    pub fn t(self) -> Self {
        View {
            offset: self.offset,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }

    /// The first `h` rows and the rest, as two views.
    pub fn split_rows(self, h: usize) -> (Self, Self) {
        (
            View { rows: h, ..self },
            View {
                offset: self.offset + h * self.rs,
                rows: self.rows - h,
                ..self
            },
        )
    }

    /// The first `h` columns and the rest, as two views.
    pub fn split_cols(self, h: usize) -> (Self, Self) {
        let (a, b) = self.t().split_rows(h);
        (a.t(), b.t())
    }

    /// One past the largest index the view touches.
    fn end(&self) -> usize {
        if self.rows == 0 || self.cols == 0 {
            self.offset
        } else {
            self.offset + (self.rows - 1) * self.rs + (self.cols - 1) * self.cs + 1
        }
    }
}

/// `dst = a × b` (or `dst += a × b` when `accumulate`), with `threads` > 1 letting gemm split the work.
///
/// Panics if a view does not fit in its slice or the shapes disagree: callers derive every view from validated
/// tensor shapes, so a panic here is a bug in this crate, never a reaction to user data.
pub(crate) fn matmul(
    (dst, d): (&mut [f32], View),
    accumulate: bool,
    (a, av): (&[f32], View),
    (b, bv): (&[f32], View),
    threads: usize,
) {
    assert!(
        av.rows == d.rows && bv.cols == d.cols && av.cols == bv.rows,
        "matmul shapes"
    );
    assert!(
        d.end() <= dst.len() && av.end() <= a.len() && bv.end() <= b.len(),
        "matmul view out of bounds"
    );
    if d.rows == 0 || d.cols == 0 {
        return;
    }
    let parallelism = if threads > 1 {
        Parallelism::Rayon(threads)
    } else {
        Parallelism::None
    };
    let k = av.cols;
    let dst_ptr = dst[d.offset..].as_mut_ptr();
    let a_ptr = if k == 0 { a.as_ptr() } else { a[av.offset..].as_ptr() };
    let b_ptr = if k == 0 { b.as_ptr() } else { b[bv.offset..].as_ptr() };
    // SAFETY: every element gemm reads or writes lies inside the slices (checked above via `View::end`), `dst`
    // is borrowed mutably and cannot alias `a` or `b`, and the strides fit in isize because the slices do.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            d.rows,
            d.cols,
            k,
            dst_ptr,
            d.cs as isize,
            d.rs as isize,
            accumulate,
            a_ptr,
            av.cs as isize,
            av.rs as isize,
            b_ptr,
            bv.cs as isize,
            bv.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// Inner dimensions from which a product with a small output is split along `k`.
const SPLIT_K_MIN: usize = 512;
/// Outputs up to this many elements count as small (the trajectory model's `[80, 52]`).
const SMALL_OUTPUT: usize = 1 << 14;
/// Multiply-adds below which a product runs on one thread (splitting costs more than it saves).
const PARALLEL_MIN: usize = 1 << 20;

/// `dst (+)= a × b` for a row-major contiguous `dst` (`d.rs == d.cols`, `d.cs == 1`), split in two parts fixed by
/// the shape, each one single-threaded gemm call, the parts run side by side when `threads > 1`:
/// - a small output with a long inner dimension (`dx = g W` of a feed-forward, `[80, 2048] × [2048, 52]`) is split
///   along `k` into two partial products, then added (gemm's own threading splits only the output, and measured
///   slower on two threads than on one for these shapes);
/// - anything else large enough is split into two halves of output rows.
///
/// The split depends on the shape only, so the bits are the same on any thread count.
pub(crate) fn matmul_split(
    (dst, d): (&mut [f32], View),
    accumulate: bool,
    (a, av): (&[f32], View),
    (b, bv): (&[f32], View),
    threads: usize,
) {
    assert!(
        d.cs == 1 && d.rs == d.cols,
        "matmul_split: dst must be row-major contiguous"
    );
    let (m, n, k) = (d.rows, d.cols, av.cols);
    if m * n * k < PARALLEL_MIN {
        matmul((dst, d), accumulate, (a, av), (b, bv), 1);
    } else if m * n <= SMALL_OUTPUT && k >= SPLIT_K_MIN {
        let h = k / 2;
        let ((a1, a2), (b1, b2)) = (av.split_cols(h), bv.split_rows(h));
        let mut part = vec![0f32; m * n];
        let out = &mut dst[d.offset..d.offset + m * n];
        both(
            threads,
            || matmul((&mut *out, View::row_major(0, m, n)), accumulate, (a, a1), (b, b1), 1),
            || matmul((&mut part, View::row_major(0, m, n)), false, (a, a2), (b, b2), 1),
        );
        out.iter_mut().zip(&part).for_each(|(o, p)| *o += p);
    } else if m >= 2 {
        let h = m / 2;
        let (top, bottom) = dst[d.offset..d.offset + m * n].split_at_mut(h * n);
        let (a1, a2) = av.split_rows(h);
        both(
            threads,
            || matmul((&mut *top, View::row_major(0, h, n)), accumulate, (a, a1), (b, bv), 1),
            || {
                matmul(
                    (&mut *bottom, View::row_major(0, m - h, n)),
                    accumulate,
                    (a, a2),
                    (b, bv),
                    1,
                )
            },
        );
    } else {
        matmul((dst, d), accumulate, (a, av), (b, bv), threads);
    }
}

/// `f` and `g`, side by side when `threads > 1`.
fn both(threads: usize, f: impl FnOnce() + Send, g: impl FnOnce() + Send) {
    if threads > 1 {
        rayon::join(f, g);
    } else {
        f();
        g();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_product_matches_naive() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..n * k).map(|i| (i as f32 * 0.11).cos()).collect(); // stored as n × k, used transposed
        let mut d = vec![1.0f32; m * n];
        matmul(
            (&mut d, View::row_major(0, m, n)),
            true,
            (&a, View::row_major(0, m, k)),
            (&b, View::row_major(0, n, k).t()),
            1,
        );
        for i in 0..m {
            for j in 0..n {
                let want: f32 = 1.0 + (0..k).map(|p| a[i * k + p] * b[j * k + p]).sum::<f32>();
                assert!((d[i * n + j] - want).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn split_products_match_one_gemm_and_do_not_depend_on_the_thread_count() {
        // A small output with a long inner dimension (split along k), a tall output (split by rows), and one
        // below the parallel threshold; each accumulating onto ones.
        for (m, k, n) in [(40usize, 1100usize, 30usize), (300, 60, 70), (3, 5, 4)] {
            let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..n * k).map(|i| (i as f32 * 0.11).cos()).collect();
            let product = |split: bool, threads: usize| {
                let mut d = vec![1.0f32; m * n];
                let args = (
                    (&a[..], View::row_major(0, m, k)),
                    (&b[..], View::row_major(0, n, k).t()),
                );
                if split {
                    matmul_split((&mut d, View::row_major(0, m, n)), true, args.0, args.1, threads);
                } else {
                    matmul((&mut d, View::row_major(0, m, n)), true, args.0, args.1, 1);
                }
                d
            };
            let (one, split1, split2) = (product(false, 1), product(true, 1), product(true, 2));
            assert_eq!(split1, split2, "{m}x{k}x{n}: thread count changed the bits");
            let worst = one.iter().zip(&split1).fold(0f32, |w, (x, y)| w.max((x - y).abs()));
            assert!(worst < 1e-3, "{m}x{k}x{n}: {worst}");
        }
    }
}
