//! Charts on a white [`CHART_PX`] bitmap with the embedded font (Ubuntu Light from `epaint_default_fonts`), as
//! PNG bytes.

use plotters::prelude::*;

use crate::{png_bytes, ReportError, Result};

/// Width and height of the project's chart PNGs, px.
pub const CHART_PX: (u32, u32) = (800, 500);

/// Distinct line colours, in order.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Maps a failed plotters call to an error naming the chart.
pub type DrawError<'a> = &'a dyn Fn(&dyn std::fmt::Display) -> ReportError;

/// Registers the embedded font with plotters, once.
pub(crate) fn ensure_font() -> Result<()> {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *FONT.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(ReportError::Font)
    }
}

/// Draws one chart named `what` with `body` on a white [`CHART_PX`] bitmap and encodes it as PNG. `body` gets
/// the drawing area and the mapper of plotters errors.
pub fn chart_png(
    what: &str,
    body: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>, DrawError<'_>) -> Result<()>,
) -> Result<Vec<u8>> {
    ensure_font()?;
    let (w, h) = CHART_PX;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let draw = |e: &dyn std::fmt::Display| ReportError::Draw {
            what: what.to_string(),
            message: e.to_string(),
        };
        root.fill(&WHITE).map_err(|e| draw(&e))?;
        body(&root, &draw)?;
        root.present().map_err(|e| draw(&e))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| ReportError::Empty { what: what.to_string() })?;
    png_bytes(&img, what)
}

/// The f64 × f64 chart every picture here draws on.
type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The project's chart frame on `root`: `title` at `caption_px`, 12 px margin, label areas of 40 (x) and 60 (y) px,
/// axes `x` × `y` (the mesh, which differs per chart, is configured by the caller).
fn axes<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    caption_px: u32,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    draw: DrawError<'_>,
) -> Result<Chart<'a, 'b>> {
    ChartBuilder::on(root)
        .caption(title, ("sans-serif", caption_px))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x, y)
        .map_err(|e| draw(&e))
}

/// Draws the series legend of `chart` at `position`, boxed on translucent white.
pub fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    draw: DrawError<'_>,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| draw(&e))
}

/// Line series `(label, points)` titled `title`, non-finite points skipped; an error if no point is finite.
pub fn line_chart<S: AsRef<str>>(title: &str, x_label: &str, series: &[(S, Vec<(f64, f64)>)]) -> Result<Vec<u8>> {
    let pts = series
        .iter()
        .flat_map(|(_, s)| s.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return Err(ReportError::Empty {
            what: title.to_string(),
        });
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    chart_png(title, |root, draw| {
        let mut chart = axes(root, title, 24, x0..x1, (y0 - pad)..(y1 + pad), draw)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| draw(&e))?;
        for (i, (label, s)) in series.iter().enumerate() {
            let c = PALETTE[i % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(
                    s.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()),
                    c.stroke_width(2),
                ))
                .map_err(|e| draw(&e))?
                .label(label.as_ref())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight, draw)
    })
}

/// One line with its band: a label and, per step, `(mean, band low, band high)`.
pub type BandSeries = (String, Vec<(f64, f64, f64)>);

/// Per-step means (x = `dt_s`, 2·`dt_s`, ...) with shaded bands (e.g. 95% intervals), one series per predictor;
/// a band with a non-finite edge is left out.
pub fn band_chart(title: &str, y_label: &str, dt_s: f64, series: &[BandSeries]) -> Result<Vec<u8>> {
    let ymax = series
        .iter()
        .flat_map(|(_, v)| v.iter().map(|m| m.2.max(m.0)))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        * 1.05;
    let n = series.iter().map(|(_, v)| v.len()).max().unwrap_or(1);
    chart_png(title, |root, draw| {
        let mut chart = axes(root, title, 22, 0.0..dt_s * (n as f64 + 0.2), 0.0..ymax.max(1e-6), draw)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(y_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| draw(&e))?;
        for (i, (label, v)) in series.iter().enumerate() {
            let c = PALETTE[i % PALETTE.len()];
            let x = |k: usize| dt_s * (k + 1) as f64;
            let mut band: Vec<(f64, f64)> = v.iter().enumerate().map(|(k, m)| (x(k), m.1)).collect();
            band.extend(v.iter().enumerate().rev().map(|(k, m)| (x(k), m.2)));
            if band.iter().all(|(_, y)| y.is_finite()) {
                chart
                    .draw_series(std::iter::once(Polygon::new(band, c.mix(0.2).filled())))
                    .map_err(|e| draw(&e))?;
            }
            chart
                .draw_series(LineSeries::new(
                    v.iter().enumerate().map(|(k, m)| (x(k), m.0)),
                    c.stroke_width(2),
                ))
                .map_err(|e| draw(&e))?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, draw)
    })
}

/// One bar group member: a model's name and, per k, `(value, interval low, interval high)`.
pub type BarSeries<'a> = (&'a str, Vec<(f64, f64, f64)>);

/// Grouped bars (x = 1..=n) with interval whiskers, titled `title`, y in [0, 1.05].
pub fn bar_chart(title: &str, x_label: &str, y_label: &str, models: &[BarSeries<'_>]) -> Result<Vec<u8>> {
    let n_x = models.iter().map(|(_, v)| v.len()).max().unwrap_or(0);
    if n_x == 0 {
        return Err(ReportError::Empty {
            what: title.to_string(),
        });
    }
    chart_png(title, |root, draw| {
        let mut chart = axes(root, title, 22, 0.5f64..(n_x as f64 + 0.5), 0f64..1.05f64, draw)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_labels(n_x)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| draw(&e))?;
        let width = 0.8 / models.len() as f64;
        for (m, (name, bars)) in models.iter().enumerate() {
            let c = PALETTE[m % PALETTE.len()];
            let x0 = |k: usize| k as f64 + 1.0 - 0.4 + width * m as f64;
            chart
                .draw_series(
                    bars.iter()
                        .enumerate()
                        .map(|(k, b)| Rectangle::new([(x0(k), 0.0), (x0(k) + width * 0.9, b.0.max(0.0))], c.filled())),
                )
                .map_err(|e| draw(&e))?
                .label(*name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], c.filled()));
            chart
                .draw_series(bars.iter().enumerate().map(|(k, b)| {
                    let xc = x0(k) + width * 0.45;
                    PathElement::new(vec![(xc, b.1), (xc, b.2)], BLACK.stroke_width(2))
                }))
                .map_err(|e| draw(&e))?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight, draw)
    })
}

/// The intent top-k chart (k = 1..5, like the paper's figure) of the model and the baseline, each
/// `(value, interval low, interval high)` per k.
pub fn topk_png(cnn: &[(f64, f64, f64)], ekf: &[(f64, f64, f64)]) -> Result<Vec<u8>> {
    bar_chart(
        "intent top-k accuracy (95% Wilson intervals)",
        "k",
        "top-k accuracy",
        &[("CNN", cnn.to_vec()), ("EKF", ekf.to_vec())],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(png: &[u8]) -> image::RgbImage {
        image::load_from_memory(png).expect("png").to_rgb8()
    }

    #[test]
    fn charts_are_chart_sized_pngs_and_empty_input_is_refused() {
        let line = line_chart("t", "x", &[("a", vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 0.5)])]).expect("line");
        assert_eq!(decode(&line).dimensions(), CHART_PX);
        assert!(matches!(
            line_chart("t", "x", &[("a", vec![(f64::NAN, 1.0)])]),
            Err(ReportError::Empty { .. })
        ));
        let bars = bar_chart("k", "k", "acc", &[("m", vec![(0.5, 0.4, 0.6), (0.9, 0.8, 1.0)])]).expect("bars");
        let img = decode(&bars);
        assert_eq!(img.dimensions(), CHART_PX);
        // Some pixel carries the first palette colour (the bars).
        let c = PALETTE[0];
        assert!(img.pixels().any(|p| p.0 == [c.0, c.1, c.2]));
        assert!(matches!(
            bar_chart("k", "k", "acc", &[]),
            Err(ReportError::Empty { .. })
        ));
        let step = |m: f64| (m, m - 0.05, m + 0.05);
        let series = vec![
            ("model".to_string(), vec![step(0.1), step(0.4), step(0.9)]),
            ("EKF".to_string(), vec![step(0.2), step(0.6), step(1.3)]),
        ];
        let img = decode(&band_chart("e_p(t)", "m", 0.4, &series).expect("band"));
        assert_eq!(img.dimensions(), CHART_PX);
        for c in &PALETTE[..2] {
            assert!(img.pixels().any(|p| p.0 == [c.0, c.1, c.2]), "no line of {c:?}");
        }
    }
}
