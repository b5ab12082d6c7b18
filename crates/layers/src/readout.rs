//! Reading a feature map at points: the bilinear value of a `[B, C, H, W]` map at any number of image positions, as
//! one `[N, C]` tensor, with gradients flowing back to the map (so a model can score many candidates from one
//! encoder pass). candle has no `grid_sample`; the read is four `index_select`s of the map's rows weighted by the
//! bilinear weights, and `index_select` has a backward.
//!
//! Convention (the `align_corners = false` one, written once here): image pixel `i` spans `[i, i + 1)`, and a map
//! of stride `s` covering the image exactly has its cell `j` centred at image coordinate `(j + 0.5) · s`. So image
//! coordinate `u` is feature coordinate `u / s − 0.5`, clamped to the map (a point beyond the outer cell centres
//! reads the border cells).

use candle_core::{Result, Tensor};

/// A point to read: which image of the batch, and where in it (image pixels, `col` rightwards, `row` downwards in
/// the map's row order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReadPoint {
    /// The batch item.
    pub item: usize,
    /// Image column, pixels (fractional).
    pub col_px: f64,
    /// Image row, pixels (fractional).
    pub row_px: f64,
}

/// The four neighbour cells (flat indices into the `B·H·W` rows) and their bilinear weights of one point.
fn corners(p: &ReadPoint, stride: f64, (h, w): (usize, usize)) -> ([u32; 4], [f64; 4]) {
    let clamp = |v: f64, n: usize| v.clamp(0.0, (n - 1) as f64);
    let (x, y) = (clamp(p.col_px / stride - 0.5, w), clamp(p.row_px / stride - 0.5, h));
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let base = p.item * h * w;
    let at = |r: usize, c: usize| (base + r * w + c) as u32;
    (
        [at(y0, x0), at(y0, x1), at(y1, x0), at(y1, x1)],
        [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy],
    )
}

/// The bilinear values of `map` (`[B, C, H, W]`, stride `stride` image pixels per cell) at `points`, `[N, C]` in
/// the order of `points`. Errors on a map that is not 4-D or is empty, a non-positive or non-finite stride, a
/// point of an item beyond the batch, or a non-finite coordinate.
pub fn bilinear_read(map: &Tensor, points: &[ReadPoint], stride: f64) -> Result<Tensor> {
    let (b, c, h, w) = map.dims4()?;
    if h == 0 || w == 0 || c == 0 {
        candle_core::bail!("bilinear_read: empty map {:?}", map.dims());
    }
    if !(stride.is_finite() && stride > 0.0) {
        candle_core::bail!("bilinear_read: stride {stride} is not a positive number");
    }
    if let Some(p) = points
        .iter()
        .find(|p| p.item >= b || !p.col_px.is_finite() || !p.row_px.is_finite())
    {
        candle_core::bail!("bilinear_read: point {p:?} is not in a batch of {b} or not finite");
    }
    if points.is_empty() {
        return Tensor::zeros((0, c), map.dtype(), map.device());
    }
    let rows = map.permute((0, 2, 3, 1))?.reshape((b * h * w, c))?;
    let n = points.len();
    let mut idx: Vec<Vec<u32>> = (0..4).map(|_| Vec::with_capacity(n)).collect();
    let mut wts: Vec<Vec<f64>> = (0..4).map(|_| Vec::with_capacity(n)).collect();
    for p in points {
        let (i, wt) = corners(p, stride, (h, w));
        for k in 0..4 {
            idx[k].push(i[k]);
            wts[k].push(wt[k]);
        }
    }
    let mut sum: Option<Tensor> = None;
    for (index, weight) in idx.into_iter().zip(wts) {
        let index = Tensor::from_vec(index, n, map.device())?;
        let weight = Tensor::from_vec(weight, (n, 1), map.device())?.to_dtype(map.dtype())?;
        let term = rows.index_select(&index, 0)?.broadcast_mul(&weight)?;
        sum = Some(match sum {
            Some(acc) => (acc + term)?,
            None => term,
        });
    }
    sum.ok_or_else(|| candle_core::Error::Msg("bilinear_read: no corners".into()))
}
