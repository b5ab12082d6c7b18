//! Fast CPU ops with forward and backward, as candle custom ops (f32, NCHW, multithreaded with rayon). Each public
//! function dispatches to candle's own ops on any other device or dtype, so a CUDA build runs the same model code.

use candle_core::{CpuStorage, Layout, Result, Shape, Tensor};

mod activation;
mod attention;
mod batch_norm;
mod conv2d;
mod conv_tail;
mod drop_mask;
mod feed_forward;
mod layer_norm;
mod linear;
mod max_pool;
mod post_conv;
mod sums;
mod upsample;

pub use activation::{activation_dropout, erf_f32, exp_f32, gelu_erf, Activation};
pub use attention::attention;
pub use batch_norm::{batch_norm, channel_stats};
pub use conv2d::{conv2d, conv2d_padded};
pub use conv_tail::conv_bn_dropout_leaky_pool;
pub use feed_forward::feed_forward;
pub use layer_norm::layer_norm;
pub use linear::linear;
pub use max_pool::max_pool2x2;
pub use post_conv::{bn_dropout_leaky_pool, dropout_multipliers, PostConvParams};
pub use upsample::upsample_nearest2x;

/// The f32 data of a contiguous CPU tensor (every op here makes its inputs contiguous first).
pub(crate) fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout, op: &str, what: &str) -> Result<&'a [f32]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&s.as_slice::<f32>()?[a..b]),
        None => candle_core::bail!("{op}: {what} must be contiguous"),
    }
}

/// `shape` with its last dimension replaced by `n` (the output shape of a layer over the last dimension).
pub(crate) fn with_last_dim(shape: &Shape, n: usize) -> Shape {
    let mut dims = shape.dims().to_vec();
    if let Some(last) = dims.last_mut() {
        *last = n;
    }
    Shape::from(dims)
}

/// Splits the packed output of a normalisation backward, `[grad_x (flattened) ++ grad_gamma ++ grad_beta]`, into
/// `grad_x` shaped like `x` and `grad_affine` `[2, C]`.
pub(crate) fn split_input_and_affine_grads(packed: &Tensor, x: &Tensor, channels: usize) -> Result<(Tensor, Tensor)> {
    let n = x.elem_count();
    Ok((
        packed.narrow(0, 0, n)?.reshape(x.shape())?,
        packed.narrow(0, n, 2 * channels)?.reshape((2, channels))?,
    ))
}

/// The data of a normalisation op's inputs: `x`, `stats = [mean; var]` and `affine = [gamma; beta]`, the last two
/// checked to hold `2 · channels` values.
pub(crate) fn norm_inputs<'a>(
    op: &str,
    (sx, lx): (&'a CpuStorage, &Layout),
    (ss, ls): (&'a CpuStorage, &Layout),
    (sa, la): (&'a CpuStorage, &Layout),
    channels: usize,
) -> Result<(&'a [f32], &'a [f32], &'a [f32])> {
    let (x, st, af) = (
        f32_slice(sx, lx, op, "input")?,
        f32_slice(ss, ls, op, "stats")?,
        f32_slice(sa, la, op, "affine")?,
    );
    if st.len() != 2 * channels || af.len() != 2 * channels {
        candle_core::bail!(
            "{op}: stats {:?} / affine {:?} do not match {channels} channels",
            ls.shape(),
            la.shape()
        );
    }
    Ok((x, st, af))
}
