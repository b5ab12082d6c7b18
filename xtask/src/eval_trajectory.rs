//! `cargo xtask eval-trajectory --data DIR --runs RUN... [--json]`: the trajectory benchmark on the test scenes of
//! DIR (those no run trained or validated on).

use std::path::Path;

use anyhow::Context;

use crate::fsio::write_atomic;

/// One curve of a [`line_plot`]: values over x = 1, 2, ..., with an optional band.
pub(crate) struct Series {
    /// Line colour.
    pub(crate) rgb: [u8; 3],
    /// The values.
    pub(crate) values: Vec<f64>,
    /// Lower and upper edge of the band (drawn as a light fill), if any.
    pub(crate) band: Option<(Vec<f64>, Vec<f64>)>,
}

/// Writes a PNG line plot (white background, axes box, light grid at every x, 1-2-5 y grid) of `series` over a
/// shared x range, y from 0 to the largest value or band edge. No text: the series' meaning lives in the CSV next
/// to it and in the command's documentation.
pub(crate) fn line_plot(series: &[Series], path: &Path) -> anyhow::Result<()> {
    let (w, h) = (640u32, 400u32);
    let (l, r, t, b) = (40.0, 620.0, 20.0, 370.0);
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let n = series.iter().map(|s| s.values.len()).max().unwrap_or(0).max(2);
    let ymax = series
        .iter()
        .flat_map(|s| s.values.iter().chain(s.band.iter().flat_map(|(_, hi)| hi.iter())))
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let x_of = |i: usize| l + (r - l) * i as f64 / (n - 1) as f64;
    let y_of = |v: f64| b - (b - t) * (v / ymax).clamp(0.0, 1.0);
    let put = |img: &mut image::RgbImage, x: f64, y: f64, c: [u8; 3]| {
        if x >= 0.0 && y >= 0.0 && (x as u32) < w && (y as u32) < h {
            img.put_pixel(x as u32, y as u32, image::Rgb(c));
        }
    };
    // Grid: every x, y every 1-2-5 step.
    let step = {
        let raw = ymax / 5.0;
        let p = 10f64.powf(raw.log10().floor());
        [1.0, 2.0, 5.0, 10.0]
            .into_iter()
            .map(|m| m * p)
            .find(|s| *s >= raw)
            .unwrap_or(p * 10.0)
    };
    for i in 0..n {
        let x = x_of(i);
        for y in t as u32..=b as u32 {
            put(&mut img, x, f64::from(y), [225, 225, 225]);
        }
    }
    let mut v = 0.0;
    while v <= ymax {
        let y = y_of(v);
        for x in l as u32..=r as u32 {
            put(&mut img, f64::from(x), y, [225, 225, 225]);
        }
        v += step;
    }
    // Bands, then lines.
    for s in series {
        if let Some((lo, hi)) = &s.band {
            let light = s.rgb.map(|c| (u16::from(c) + 3 * 255) as f64 / 4.0).map(|c| c as u8);
            for i in 0..lo.len().min(hi.len()).saturating_sub(1) {
                let (x0, x1) = (x_of(i), x_of(i + 1));
                let mut x = x0;
                while x <= x1 {
                    let f = (x - x0) / (x1 - x0);
                    let ylo = y_of(lo[i] + f * (lo[i + 1] - lo[i]));
                    let yhi = y_of(hi[i] + f * (hi[i + 1] - hi[i]));
                    let mut y = yhi;
                    while y <= ylo {
                        put(&mut img, x, y, light);
                        y += 1.0;
                    }
                    x += 1.0;
                }
            }
        }
    }
    for s in series {
        for i in 0..s.values.len().saturating_sub(1) {
            let (x0, y0, x1, y1) = (x_of(i), y_of(s.values[i]), x_of(i + 1), y_of(s.values[i + 1]));
            let steps = ((x1 - x0).abs().max((y1 - y0).abs()) * 2.0).ceil().max(1.0) as usize;
            for k in 0..=steps {
                let f = k as f64 / steps as f64;
                let (x, y) = (x0 + f * (x1 - x0), y0 + f * (y1 - y0));
                for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
                    put(&mut img, x + dx - 0.5, y + dy - 0.5, s.rgb);
                }
            }
        }
        for (i, &v) in s.values.iter().enumerate() {
            for dx in -2..=2 {
                for dy in -2..=2 {
                    put(&mut img, x_of(i) + f64::from(dx), y_of(v) + f64::from(dy), s.rgb);
                }
            }
        }
    }
    for x in l as u32..=r as u32 {
        put(&mut img, f64::from(x), b, [0, 0, 0]);
        put(&mut img, f64::from(x), t, [0, 0, 0]);
    }
    for y in t as u32..=b as u32 {
        put(&mut img, l, f64::from(y), [0, 0, 0]);
        put(&mut img, r, f64::from(y), [0, 0, 0]);
    }
    let mut bytes = Vec::new();
    image::DynamicImage::ImageRgb8(img)
        .write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .context("encoding PNG")?;
    write_atomic(path, &bytes)
}

/// The training curves of a run's `log.csv` (train loss blue, validation loss orange) as a PNG.
pub(crate) fn plot_training_log(csv: &str, path: &Path) -> anyhow::Result<()> {
    let (mut train, mut val) = (Vec::new(), Vec::new());
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() >= 3 {
            train.push(f[1].parse::<f64>().context("log.csv train_loss")?);
            val.push(f[2].parse::<f64>().context("log.csv val_loss")?);
        }
    }
    line_plot(
        &[
            Series {
                rgb: [31, 119, 180],
                values: train,
                band: None,
            },
            Series {
                rgb: [255, 127, 14],
                values: val,
                band: None,
            },
        ],
        path,
    )
}
