//! Scoring all candidates of a group with shared computation.
//!
//! The candidate images of a vehicle differ from its base crop only inside the painted spot. In eval mode (batch
//! norm on running statistics, no dropout) every layer of the conv stack is local: a pooled output pixel of a
//! block with kernel `k` reads input rows `2i ..= 2i + k` (and the same columns). So the base image's feature maps
//! are computed once, and for each candidate only the rectangle of each block's output that can differ is
//! recomputed: if input rows `a ..= b` changed, output rows `⌈(a − k)/2⌉ ..= ⌊b/2⌋` (clipped to the map) change,
//! and they need input rows `2·i₀ ..= 2·i₁ + k`, taken from the base map with the previous block's recomputed
//! patch pasted in. The head then runs on all candidates at once. The logits equal scoring every image from
//! scratch ([`IntentModel::score_group_full`]) up to float rounding (a test checks ≤ 1e-5); `benches/` measures
//! the speed-up: for M = 10 candidates at the `paper` preset (400 × 400), 88 ms against 653 ms from scratch,
//! 7.4× (criterion medians on 2 shared CPU cores, `cargo bench -p intent --bench bench_main --profile dev`).

use candle_core::{Device, Tensor};
use layers::ops::{self, PostConvParams};
use raster::BevImage;

use crate::error::{Error, Result};
use crate::model::IntentModel;

/// An inclusive pixel rectangle `rows r0 ..= r1`, `cols c0 ..= c1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
    r0: usize,
    r1: usize,
    c0: usize,
    c1: usize,
}

impl Rect {
    fn rows(&self) -> usize {
        self.r1 - self.r0 + 1
    }
    fn cols(&self) -> usize {
        self.c1 - self.c0 + 1
    }
}

/// A feature map `[C, H, W]` as plain data.
struct Map {
    c: usize,
    h: usize,
    w: usize,
    data: Vec<f32>,
}

/// A recomputed part of a map: the values of `rect` of every channel, `[C, rows, cols]`.
struct Patch {
    rect: Rect,
    data: Vec<f32>,
}

/// The rectangle of pixels where `a` and `b` differ, `None` if they are equal.
fn diff_rect(a: &BevImage, b: &BevImage) -> Option<Rect> {
    let w = a.width() as usize;
    let mut rect: Option<Rect> = None;
    for (row, (ra, rb)) in a
        .as_raw()
        .chunks_exact(3 * w)
        .zip(b.as_raw().chunks_exact(3 * w))
        .enumerate()
    {
        if ra == rb {
            continue;
        }
        let first = ra.iter().zip(rb).position(|(x, y)| x != y).unwrap_or(0) / 3;
        let last = ra.iter().zip(rb).rposition(|(x, y)| x != y).unwrap_or(0) / 3;
        rect = Some(match rect {
            None => Rect {
                r0: row,
                r1: row,
                c0: first,
                c1: last,
            },
            Some(r) => Rect {
                r0: r.r0,
                r1: row,
                c0: r.c0.min(first),
                c1: r.c1.max(last),
            },
        });
    }
    rect
}

/// The output range of a block (kernel `k`, pooled size `n_out`) that changes when input range `a ..= b` changed.
fn out_range(a: usize, b: usize, k: usize, n_out: usize) -> Option<(usize, usize)> {
    let lo = (a.saturating_sub(k)).div_ceil(2);
    let hi = (b / 2).min(n_out.checked_sub(1)?);
    (lo <= hi).then_some((lo, hi))
}

impl IntentModel {
    fn eval_params(&self) -> Result<Vec<(Tensor, Tensor)>> {
        self.blocks
            .iter()
            .map(|b| {
                Ok((
                    Tensor::stack(&[&b.running_mean, &b.running_var], 0)?,
                    Tensor::stack(&[&b.bn_weight, &b.bn_bias], 0)?,
                ))
            })
            .collect()
    }

    /// One eval-mode block on `x: [N, C, h, w]`.
    fn block_eval(&self, i: usize, x: &Tensor, stats: &Tensor, affine: &Tensor) -> Result<Tensor> {
        let b = &self.blocks[i];
        let z = ops::conv2d(x, &b.weight, &b.bias)?;
        let cfg = &self.config().conv;
        let params = PostConvParams {
            eps: cfg.bn_eps,
            dropout: cfg.dropout,
            slope: cfg.leaky_slope as f32,
            train: false,
            seed: 0,
        };
        Ok(ops::bn_dropout_leaky_pool(&z, stats, affine, &params)?)
    }

    fn check_group(&self, base: &BevImage, painted: &[BevImage], features: &[f32]) -> Result<()> {
        let s = self.config().image_size_px() as u32;
        for (k, im) in std::iter::once(base).chain(painted).enumerate() {
            if (im.width(), im.height()) != (s, s) {
                return Err(Error::Shape {
                    what: if k == 0 { "base image" } else { "candidate image" },
                    expected: format!("{s} x {s}"),
                    got: format!("{} x {}", im.width(), im.height()),
                });
            }
        }
        let want = (painted.len() + 1) * self.config().features.len();
        if features.len() != want {
            return Err(Error::Shape {
                what: "group features",
                expected: format!("{want} values ((M + 1) x F)"),
                got: format!("{}", features.len()),
            });
        }
        Ok(())
    }

    /// Eval-mode logits of a group scored image by image from scratch: `painted` (the `M` candidate images),
    /// then `base` (the bypass candidate), with `features` (`(M + 1) · F` scaled values, same order).
    pub fn score_group_full(&self, base: &BevImage, painted: &[BevImage], features: &[f32]) -> Result<Vec<f32>> {
        self.check_group(base, painted, features)?;
        let mut all: Vec<BevImage> = painted.to_vec();
        all.push(base.clone());
        let dev = self.device().clone();
        let images = raster::stack(&all)?.to_candle(&dev)?;
        let f = Tensor::from_slice(features, (all.len(), self.config().features.len()), &dev)?;
        Ok(self.forward_t(&images, &f, false)?.to_vec1::<f32>()?)
    }

    /// [`IntentModel::score_group_full`] with shared computation (see the module doc): the same logits, computed
    /// from the base image's feature maps and, per candidate, only the rectangles its painted spot can change.
    /// On a device other than the CPU it scores the group from scratch in one batch instead: there the many small
    /// patch computations would cost more in launches and copies than they save.
    pub fn score_group_shared(&self, base: &BevImage, painted: &[BevImage], features: &[f32]) -> Result<Vec<f32>> {
        if !self.device().is_cpu() {
            return self.score_group_full(base, painted, features);
        }
        self.check_group(base, painted, features)?;
        let dev = Device::Cpu;
        let params = self.eval_params()?;
        let s = self.config().image_size_px();
        // Base maps: maps[l] is the input of block l (maps[0] the image), maps[n] the last output.
        let mut maps = vec![Map {
            c: 3,
            h: s,
            w: s,
            data: base.to_chw_f32(),
        }];
        let mut x = Tensor::from_slice(&maps[0].data, (1, 3, s, s), &dev)?;
        for (i, (st, af)) in params.iter().enumerate() {
            x = self.block_eval(i, &x, st, af)?;
            let (_, c, h, w) = x.dims4()?;
            maps.push(Map {
                c,
                h,
                w,
                data: x.flatten_all()?.to_vec1::<f32>()?,
            });
        }
        let Some(last) = maps.last() else {
            return Err(Error::InvalidConfig {
                field: "conv.blocks",
                reason: "no blocks".into(),
            });
        };
        let flat_len = last.data.len();
        let mut flats = Vec::with_capacity((painted.len() + 1) * flat_len);
        for im in painted {
            let mut patch: Option<Patch> = None;
            let mut changed = diff_rect(base, im);
            for (l, (st, af)) in params.iter().enumerate() {
                let Some(r) = changed else { break };
                let k = self.config().conv.blocks[l].kernel;
                let (inp, out) = (&maps[l], &maps[l + 1]);
                let (Some((i0, i1)), Some((j0, j1))) =
                    (out_range(r.r0, r.r1, k, out.h), out_range(r.c0, r.c1, k, out.w))
                else {
                    changed = None;
                    patch = None;
                    break;
                };
                let need = Rect {
                    r0: 2 * i0,
                    r1: 2 * i1 + k,
                    c0: 2 * j0,
                    c1: 2 * j1 + k,
                };
                let region = if l == 0 {
                    image_region(im, &need)
                } else {
                    map_region(inp, &need, patch.as_ref())
                };
                let xr = Tensor::from_vec(region, (1, inp.c, need.rows(), need.cols()), &dev)?;
                let y = self.block_eval(l, &xr, st, af)?;
                let rect = Rect {
                    r0: i0,
                    r1: i1,
                    c0: j0,
                    c1: j1,
                };
                patch = Some(Patch {
                    rect,
                    data: y.flatten_all()?.to_vec1::<f32>()?,
                });
                changed = Some(rect);
            }
            let start = flats.len();
            flats.extend_from_slice(&last.data);
            if let (Some(p), Some(_)) = (&patch, changed) {
                paste(&mut flats[start..], last, p);
            }
        }
        flats.extend_from_slice(&last.data);
        let n = painted.len() + 1;
        let flat = Tensor::from_vec(flats, (n, flat_len), &dev)?;
        let f = Tensor::from_slice(features, (n, self.config().features.len()), &dev)?;
        Ok(self.head(&flat, &f)?.to_vec1::<f32>()?)
    }
}

/// `[3, rows, cols]` floats of `rect` of an image (value / 255, the layout of [`BevImage::to_chw_f32`]).
fn image_region(im: &BevImage, rect: &Rect) -> Vec<f32> {
    let (w, raw) = (im.width() as usize, im.as_raw());
    let (rows, cols) = (rect.rows(), rect.cols());
    let mut out = vec![0f32; 3 * rows * cols];
    for (dr, row) in (rect.r0..=rect.r1).enumerate() {
        let px = &raw[3 * (row * w + rect.c0)..3 * (row * w + rect.c1 + 1)];
        for (dc, p) in px.chunks_exact(3).enumerate() {
            for ch in 0..3 {
                out[(ch * rows + dr) * cols + dc] = f32::from(p[ch]) / 255.0;
            }
        }
    }
    out
}

/// `[C, rows, cols]` of `rect` of a base map, with `patch` (a recomputed part of the same map) pasted over it.
fn map_region(map: &Map, rect: &Rect, patch: Option<&Patch>) -> Vec<f32> {
    let (rows, cols) = (rect.rows(), rect.cols());
    let mut out = vec![0f32; map.c * rows * cols];
    for ch in 0..map.c {
        for (dr, row) in (rect.r0..=rect.r1).enumerate() {
            let src = &map.data[(ch * map.h + row) * map.w + rect.c0..][..cols];
            out[(ch * rows + dr) * cols..][..cols].copy_from_slice(src);
        }
    }
    if let Some(p) = patch {
        let pr = &p.rect;
        let (r0, r1) = (pr.r0.max(rect.r0), pr.r1.min(rect.r1));
        let (c0, c1) = (pr.c0.max(rect.c0), pr.c1.min(rect.c1));
        if r0 <= r1 && c0 <= c1 {
            let n = c1 - c0 + 1;
            for ch in 0..map.c {
                for row in r0..=r1 {
                    let src = &p.data[(ch * pr.rows() + row - pr.r0) * pr.cols() + c0 - pr.c0..][..n];
                    out[(ch * rows + row - rect.r0) * cols + c0 - rect.c0..][..n].copy_from_slice(src);
                }
            }
        }
    }
    out
}

/// Pastes `patch` into `dst`, a copy of `map`'s data.
fn paste(dst: &mut [f32], map: &Map, p: &Patch) {
    let r = &p.rect;
    let n = r.cols();
    for ch in 0..map.c {
        for row in r.r0..=r.r1 {
            let src = &p.data[(ch * r.rows() + row - r.r0) * n..][..n];
            dst[(ch * map.h + row) * map.w + r.c0..][..n].copy_from_slice(src);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_range_covers_every_dependent_pixel() {
        // Brute force: output i depends on inputs 2i ..= 2i + k.
        for k in [1usize, 3, 5, 7] {
            let n_in = 40;
            let n_out = (n_in - k).div_ceil(2);
            for a in 0..n_in {
                for b in a..n_in.min(a + 9) {
                    let want: Vec<usize> = (0..n_out).filter(|&i| 2 * i <= b && 2 * i + k >= a).collect();
                    let got = out_range(a, b, k, n_out);
                    match (want.first(), want.last()) {
                        (Some(&lo), Some(&hi)) => assert_eq!(got, Some((lo, hi)), "k {k} a {a} b {b}"),
                        _ => assert_eq!(got, None, "k {k} a {a} b {b}"),
                    }
                }
            }
        }
    }
}
