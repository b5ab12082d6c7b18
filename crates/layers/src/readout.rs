//! Reading a feature map at points: the bilinear value of a `[B, C, H, W]` map at any number of image positions, as
//! one `[N, C]` tensor, with gradients flowing back to the map (so a model can score many candidates from one
//! encoder pass). candle has no `grid_sample`. On the CPU in f32 the read is a custom op that gathers the four
//! neighbour cells of each point straight from the NCHW map and, backwards, scatters the weighted gradient into
//! them; elsewhere it is four `index_select`s of the map's rows (`[B·H·W, C]`, a permuted copy of the whole map)
//! weighted by the bilinear weights, and `index_select` has a backward.
//!
//! Convention (the `align_corners = false` one, written once here): image pixel `i` spans `[i, i + 1)`, and a map
//! of stride `s` covering the image exactly has its cell `j` centred at image coordinate `(j + 0.5) · s`. So image
//! coordinate `u` is feature coordinate `u / s − 0.5`, clamped to the map (a point beyond the outer cell centres
//! reads the border cells).

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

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
    if map.device().is_cpu() && map.dtype() == candle_core::DType::F32 {
        let op = BilinearRead {
            corners: points.iter().map(|p| corners(p, stride, (h, w))).collect(),
            dims: (b, c, h, w),
        };
        return map.contiguous()?.apply_op1(op);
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

/// The f32 CPU read: each point's four neighbour cells (flat indices into the `B·H·W` cells, as [`corners`]
/// gives them) and weights, gathered from the NCHW map; backwards, the weighted gradient is scattered into them.
struct BilinearRead {
    corners: Vec<([u32; 4], [f64; 4])>,
    dims: (usize, usize, usize, usize),
}

impl BilinearRead {
    /// The NCHW offset of channel 0 of cell `cell` (a flat `B·H·W` index).
    fn base(&self, cell: u32) -> usize {
        let (_, c, h, w) = self.dims;
        let (item, within) = (cell as usize / (h * w), cell as usize % (h * w));
        item * c * h * w + within
    }

    fn check(&self, l: &Layout) -> Result<()> {
        let (b, c, h, w) = self.dims;
        if l.shape().dims() != [b, c, h, w] {
            candle_core::bail!(
                "bilinear_read: map {:?} is not the {:?} the points were placed on",
                l.shape(),
                self.dims
            );
        }
        Ok(())
    }
}

impl CustomOp1 for BilinearRead {
    fn name(&self) -> &'static str {
        "pp-bilinear-read"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        self.check(l)?;
        let (_, c, h, w) = self.dims;
        let plane = h * w;
        let map = crate::ops::f32_slice(s, l, "bilinear_read", "map")?;
        let mut out = vec![0f32; self.corners.len() * c];
        for ((cells, weights), row) in self.corners.iter().zip(out.chunks_exact_mut(c)) {
            for (&cell, &wt) in cells.iter().zip(weights) {
                let (base, wt) = (self.base(cell), wt as f32);
                for (ch, o) in row.iter_mut().enumerate() {
                    *o += wt * map[base + ch * plane];
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((self.corners.len(), c))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let scatter = BilinearScatter { read: self };
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&scatter)?))
    }
}

/// `grad_out [N, C] → grad_map [B, C, H, W]`.
struct BilinearScatter<'a> {
    read: &'a BilinearRead,
}

impl CustomOp1 for BilinearScatter<'_> {
    fn name(&self) -> &'static str {
        "pp-bilinear-read-bwd"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (b, c, h, w) = self.read.dims;
        let n = self.read.corners.len();
        if l.shape().dims() != [n, c] {
            candle_core::bail!("bilinear_read backward: gradient {:?} is not [{n}, {c}]", l.shape());
        }
        let g = crate::ops::f32_slice(s, l, "bilinear_read", "gradient")?;
        let plane = h * w;
        let mut gm = vec![0f32; b * c * plane];
        for ((cells, weights), row) in self.read.corners.iter().zip(g.chunks_exact(c)) {
            for (&cell, &wt) in cells.iter().zip(weights) {
                let (base, wt) = (self.read.base(cell), wt as f32);
                for (ch, &gv) in row.iter().enumerate() {
                    gm[base + ch * plane] += wt * gv;
                }
            }
        }
        Ok((CpuStorage::F32(gm), Shape::from((b, c, h, w))))
    }
}
