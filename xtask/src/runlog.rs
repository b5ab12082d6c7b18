//! What every training run writes next to its checkpoints: `config.json`, a per-epoch CSV log, curve PNGs, and a
//! progress bar on stderr.
//!
//! The CSV is rewritten whole (atomically) after each epoch, so an interrupted run leaves a complete log of the
//! epochs it finished and `--resume` reloads it with [`CsvLog::load`].

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use plotters::prelude::*;

use crate::fsio::write_atomic;

/// Writes `config` as pretty JSON to `run_dir/config.json`, atomically.
pub(crate) fn write_config(run_dir: &Path, config: &impl serde::Serialize) -> anyhow::Result<PathBuf> {
    let path = run_dir.join("config.json");
    let mut text = serde_json::to_string_pretty(config).context("serialising the run config")?;
    text.push('\n');
    write_atomic(&path, text.as_bytes())?;
    Ok(path)
}

/// A table of per-epoch numbers with a fixed header, kept in memory and rewritten to disk after each row.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CsvLog {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl CsvLog {
    /// An empty log that will live at `path` with these columns.
    pub(crate) fn new(path: &Path, header: &[&str]) -> Self {
        Self {
            path: path.to_path_buf(),
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Reads a log written by [`CsvLog::push`], checking that its header is `header`.
    pub(crate) fn load(path: &Path, header: &[&str]) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.lines();
        let found: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        if found != header {
            bail!("{}: header {:?}, expected {:?}", path.display(), found, header);
        }
        let mut log = Self::new(path, header);
        for (i, line) in lines.enumerate().filter(|(_, l)| !l.is_empty()) {
            let row = line
                .split(',')
                .map(|c| c.parse::<f64>())
                .collect::<Result<Vec<f64>, _>>()
                .with_context(|| format!("{}: line {} is not numbers: {line:?}", path.display(), i + 2))?;
            if row.len() != header.len() {
                bail!(
                    "{}: line {} has {} fields, expected {}",
                    path.display(),
                    i + 2,
                    row.len(),
                    header.len()
                );
            }
            log.rows.push(row);
        }
        Ok(log)
    }

    /// Appends a row and rewrites the file.
    pub(crate) fn push(&mut self, row: Vec<f64>) -> anyhow::Result<()> {
        if row.len() != self.header.len() {
            bail!(
                "{}: row of {} values for {} columns",
                self.path.display(),
                row.len(),
                self.header.len()
            );
        }
        self.rows.push(row);
        self.save()
    }

    /// Drops rows after the first `n` (a resumed run restarting from an earlier checkpoint) and rewrites the file.
    pub(crate) fn truncate(&mut self, n: usize) -> anyhow::Result<()> {
        self.rows.truncate(n);
        self.save()
    }

    fn save(&self) -> anyhow::Result<()> {
        let mut text = self.header.join(",");
        text.push('\n');
        for r in &self.rows {
            let cells: Vec<String> = r.iter().map(|v| format!("{v}")).collect();
            text.push_str(&cells.join(","));
            text.push('\n');
        }
        write_atomic(&self.path, text.as_bytes())
    }

    /// The rows so far.
    pub(crate) fn rows(&self) -> &[Vec<f64>] {
        &self.rows
    }

    /// One column as (first column, this column) points, e.g. (epoch, loss).
    pub(crate) fn series(&self, column: &str) -> anyhow::Result<Vec<(f64, f64)>> {
        let Some(c) = self.header.iter().position(|h| h == column) else {
            bail!("{}: no column {column:?}", self.path.display());
        };
        Ok(self.rows.iter().map(|r| (r[0], r[c])).collect())
    }
}

/// Registers the embedded font (Ubuntu Light, from `epaint_default_fonts`) with plotters, once.
pub(crate) fn ensure_font() -> anyhow::Result<()> {
    static FONT: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *FONT.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, epaint_default_fonts::UBUNTU_LIGHT).is_ok()
    });
    if !ok {
        bail!("the embedded plot font could not be registered");
    }
    Ok(())
}

/// Distinct line colours, in order.
pub(crate) const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Draws line series (label, points) into an 800x500 PNG at `path`, written atomically.
pub(crate) fn plot_curves(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
) -> anyhow::Result<()> {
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
        bail!("{}: nothing to plot", path.display());
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    chart_png(path, |root, draw| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 24))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(|e| draw(&e))?;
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
                .label(*label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        draw_legend(&mut chart, SeriesLabelPosition::MiddleRight, draw)
    })
}

/// Width and height of the project's chart PNGs, px.
pub(crate) const CHART_PX: (u32, u32) = (800, 500);

/// Maps a failed plotters call to an error naming the file being drawn.
pub(crate) type DrawError<'a> = &'a dyn Fn(&dyn std::fmt::Display) -> anyhow::Error;

/// Draws one chart with `body` on a white [`CHART_PX`] bitmap (the embedded font registered) and writes it as PNG
/// at `path`, atomically. `body` gets the drawing area and the mapper of plotters errors.
pub(crate) fn chart_png(
    path: &Path,
    body: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>, DrawError<'_>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    ensure_font()?;
    let (w, h) = CHART_PX;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let draw = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: drawing failed: {e}", path.display());
        root.fill(&WHITE).map_err(|e| draw(&e))?;
        body(&root, &draw)?;
        root.present().map_err(|e| draw(&e))?;
    }
    write_png(path, w, h, buf)
}

/// Draws the series legend of `chart` at `position`, boxed on translucent white.
pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    draw: DrawError<'_>,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| draw(&e))
}

/// Encodes an RGB buffer as PNG and writes it atomically.
pub(crate) fn write_png(path: &Path, w: u32, h: u32, rgb: Vec<u8>) -> anyhow::Result<()> {
    let img = image::RgbImage::from_raw(w, h, rgb).context("image buffer of the wrong size")?;
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .context("encoding PNG")?;
    write_atomic(path, &bytes)
}

/// A progress bar on stderr with position, rate and ETA (hidden when stderr is not a terminal).
pub(crate) fn progress_bar(len: u64, msg: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len);
    let style = indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} {per_sec} eta {eta}")
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> ");
    pb.set_style(style);
    pb.set_message(msg.to_string());
    pb
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("xtask-runlog-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn csv_round_trips_and_rejects_bad_files() -> anyhow::Result<()> {
        let d = dir("csv");
        let path = d.join("log.csv");
        let header = ["epoch", "train_loss", "val_top1"];
        let mut log = CsvLog::new(&path, &header);
        log.push(vec![1.0, 0.5, 0.25])?;
        log.push(vec![2.0, 0.375, 0.5])?;
        assert!(log.push(vec![3.0]).is_err());
        let back = CsvLog::load(&path, &header)?;
        assert_eq!(back, log);
        assert_eq!(back.series("val_top1")?, vec![(1.0, 0.25), (2.0, 0.5)]);
        assert!(CsvLog::load(&path, &["epoch", "loss"]).is_err());
        std::fs::write(&path, "epoch,train_loss,val_top1\n1,x,2\n")?;
        let err = CsvLog::load(&path, &header).expect_err("must fail").to_string();
        assert!(err.contains("line 2"), "{err}");
        let mut t = back.clone();
        t.truncate(1)?;
        assert_eq!(CsvLog::load(&path, &header)?.rows().len(), 1);
        std::fs::remove_dir_all(&d)?;
        Ok(())
    }

    #[test]
    fn curves_render_a_png_with_ink() -> anyhow::Result<()> {
        let d = dir("png");
        let path = d.join("curve.png");
        plot_curves(
            &path,
            "loss",
            "epoch",
            &[
                ("train", vec![(1.0, 1.0), (2.0, 0.5)]),
                ("val", vec![(1.0, 1.2), (2.0, 0.8)]),
            ],
        )?;
        let img = image::open(&path)?.to_rgb8();
        assert_eq!(img.dimensions(), CHART_PX);
        // Lines in the first two palette colours were drawn.
        for c in &PALETTE[..2] {
            assert!(img.pixels().any(|p| p.0 == [c.0, c.1, c.2]), "no pixel of {c:?}");
        }
        assert!(plot_curves(&d.join("empty.png"), "x", "epoch", &[("a", vec![])]).is_err());
        std::fs::remove_dir_all(&d)?;
        Ok(())
    }
}
