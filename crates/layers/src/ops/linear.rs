//! A fully connected layer, `y = x Wᵀ + b` over the last dimension, f32 on the CPU, as one custom op whose
//! backward is two strided gemms and a column sum: `dx = g W`, `dW = gᵀ x`, `db = Σ g`, each read in place
//! (candle's own `Linear` backward goes through batched matmuls of transposed copies, measured 5× slower than
//! PyTorch's at the trajectory model's feed-forward shapes, `bench-models --ops`).

use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Module, Result, Shape, Tensor};

use crate::gemm::{matmul_split, View};

/// Rows and widths of one product: `x [m, k]`, `w [n, k]`, `y [m, n]`.
#[derive(Clone, Copy, Debug)]
pub(in crate::ops) struct Dims {
    /// Rows.
    pub m: usize,
    /// Inputs per row.
    pub k: usize,
    /// Outputs per row.
    pub n: usize,
}

impl Dims {
    fn new(x: &Shape, w: &Shape) -> Result<Dims> {
        let (n, k) = w.dims2()?;
        let k_x = *x.dims().last().unwrap_or(&0);
        if x.rank() == 0 || k_x != k {
            candle_core::bail!("linear: input {x:?} does not end in the weight's {k} inputs ({w:?})");
        }
        Ok(Dims {
            m: x.elem_count() / k.max(1),
            k,
            n,
        })
    }
}

/// Forward: `(x [.., k], w [n, k], b [n]) → [.., n]`.
struct LinearFwd;

impl CustomOp3 for LinearFwd {
    fn name(&self) -> &'static str {
        "pp-linear"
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
        let d = Dims::new(lx.shape(), lw.shape())?;
        let (x, w, b) = (
            super::f32_slice(sx, lx, "linear", "input")?,
            super::f32_slice(sw, lw, "linear", "weight")?,
            super::f32_slice(sb, lb, "linear", "bias")?,
        );
        if b.len() != d.n {
            candle_core::bail!("linear: bias has {} values for {} outputs", b.len(), d.n);
        }
        let y = forward(x, d.m, (w, View::row_major(0, d.n, d.k)), b);
        Ok((CpuStorage::F32(y), super::with_last_dim(lx.shape(), d.n)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let d = Dims::new(x.shape(), w.shape())?;
        if grad.elem_count() != d.m * d.n {
            candle_core::bail!("linear backward: gradient {:?} does not match {d:?}", grad.shape());
        }
        let gx = if x.track_op() {
            Some(grad.apply_op2_no_bwd(w, &LinearGradInput { d })?.reshape(x.shape())?)
        } else {
            None
        };
        let packed = x.apply_op2_no_bwd(&grad, &LinearGradParams { d })?;
        let gw = packed.narrow(0, 0, d.n * d.k)?.reshape((d.n, d.k))?;
        let gb = packed.narrow(0, d.n * d.k, d.n)?;
        Ok((gx, Some(gw), Some(gb)))
    }
}

/// `(grad [m, n], w [n, k]) → grad_x [m, k] = grad · w`.
struct LinearGradInput {
    d: Dims,
}

impl CustomOp2 for LinearGradInput {
    fn name(&self) -> &'static str {
        "pp-linear-grad-input"
    }

    fn cpu_fwd(&self, sg: &CpuStorage, lg: &Layout, sw: &CpuStorage, lw: &Layout) -> Result<(CpuStorage, Shape)> {
        let d = self.d;
        let (g, w) = (
            super::f32_slice(sg, lg, "linear", "gradient")?,
            super::f32_slice(sw, lw, "linear", "weight")?,
        );
        let gx = grad_input(g, d.m, (w, View::row_major(0, d.n, d.k)));
        Ok((CpuStorage::F32(gx), Shape::from((d.m, d.k))))
    }
}

/// `(x [m, k], grad [m, n]) → [grad_w (n·k) ++ grad_b (n)]`: `gradᵀ · x` and the column sums of `grad`.
struct LinearGradParams {
    d: Dims,
}

impl CustomOp2 for LinearGradParams {
    fn name(&self) -> &'static str {
        "pp-linear-grad-params"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sg: &CpuStorage, lg: &Layout) -> Result<(CpuStorage, Shape)> {
        let d = self.d;
        let (x, g) = (
            super::f32_slice(sx, lx, "linear", "input")?,
            super::f32_slice(sg, lg, "linear", "gradient")?,
        );
        let out = grad_params(x, g, d);
        Ok((CpuStorage::F32(out), Shape::from(d.n * d.k + d.n)))
    }
}

/// `y [m, n] = x [m, k] · Wᵀ + b`, each row starting from the bias; `W` is the `[n, k]` view `wv` of `w` (a
/// weight inside a larger matrix, e.g. beside its bias, reads in place).
pub(in crate::ops) fn forward(x: &[f32], m: usize, (w, wv): (&[f32], View), b: &[f32]) -> Vec<f32> {
    let (n, k) = (wv.rows, wv.cols);
    let mut y: Vec<f32> = Vec::with_capacity(m * n);
    for _ in 0..m {
        y.extend_from_slice(b);
    }
    matmul_split(
        (&mut y, View::row_major(0, m, n)),
        true,
        (x, View::row_major(0, m, k)),
        (w, wv.t()),
        rayon::current_num_threads(),
    );
    y
}

/// The input gradient `g [m, n] · W` (`[m, k]`), `W` the `[n, k]` view `wv` of `w`.
pub(in crate::ops) fn grad_input(g: &[f32], m: usize, (w, wv): (&[f32], View)) -> Vec<f32> {
    let (n, k) = (wv.rows, wv.cols);
    let mut gx = vec![0f32; m * k];
    matmul_split(
        (&mut gx, View::row_major(0, m, k)),
        false,
        (g, View::row_major(0, m, n)),
        (w, wv),
        rayon::current_num_threads(),
    );
    gx
}

/// `[grad_w (n·k) ++ grad_b (n)]` from the input `x [m, k]` and the output gradient `g [m, n]`: `gᵀ · x` and the
/// column sums of `g`, summed in row order (the same bits on any thread count).
pub(in crate::ops) fn grad_params(x: &[f32], g: &[f32], Dims { m, k, n }: Dims) -> Vec<f32> {
    let mut out = vec![0f32; n * k + n];
    matmul_split(
        (&mut out[..n * k], View::row_major(0, n, k)),
        false,
        (g, View::row_major(0, m, n).t()),
        (x, View::row_major(0, m, k)),
        rayon::current_num_threads(),
    );
    let gb = &mut out[n * k..];
    for row in g.chunks_exact(n) {
        gb.iter_mut().zip(row).for_each(|(s, v)| *s += v);
    }
    out
}

/// `layer`'s output for `x` (`[.., in] → [.., out]`): on the CPU in f32 with a bias, the custom op above; any other
/// device, dtype or a layer without bias uses candle's `Linear::forward`.
pub fn linear(layer: &candle_nn::Linear, x: &Tensor) -> Result<Tensor> {
    match layer.bias() {
        Some(b) if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 => {
            x.contiguous()?
                .apply_op3(&layer.weight().contiguous()?, &b.contiguous()?, LinearFwd)
        }
        _ => layer.forward(x),
    }
}
