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
}
