//! Fig. 7-style prediction figures: a bird's-eye image with the ground-truth future in white, each predicted mode
//! as a coloured polyline ending at its intent (a star) with the mode's probability, and an animated GIF of a
//! sequence of such figures.
//!
//! Everything is given in world metres and mapped through the image's own `pixel_from_world`, so the same code
//! draws on a global frame or on an ego crop.

use glam::DVec2;
use plotters::prelude::*;
use raster::BevImage;

use crate::{png_bytes, ReportError, Result};

/// Colours of the predicted modes, most likely first (chosen to stand out from the semantic classes).
pub const MODE_COLOURS: [RGBColor; 5] = [
    RGBColor(255, 64, 160),  // pink
    RGBColor(0, 220, 255),   // cyan
    RGBColor(255, 150, 0),   // orange
    RGBColor(140, 255, 60),  // lime
    RGBColor(190, 120, 255), // lavender
];
/// The ground-truth future.
pub const TRUTH_COLOUR: RGBColor = RGBColor(255, 255, 255);
/// The observed history.
pub const HISTORY_COLOUR: RGBColor = RGBColor(30, 30, 30);

/// One predicted mode.
#[derive(Debug, Clone)]
pub struct ModeOverlay {
    /// Predicted positions, world metres, in time order.
    pub path_world_m: Vec<DVec2>,
    /// The intent this mode was decoded for (spot centre or lane point), world metres.
    pub intent_world_m: DVec2,
    /// The mode's probability.
    pub probability: f64,
}

/// Everything drawn on one figure.
#[derive(Debug, Clone, Default)]
pub struct PredictionFigure {
    /// Caption at the top left.
    pub title: String,
    /// Observed past positions, world metres (drawn dark, thin).
    pub history_world_m: Vec<DVec2>,
    /// Ground-truth future positions, world metres (white).
    pub truth_world_m: Vec<DVec2>,
    /// Predicted modes, most likely first.
    pub modes: Vec<ModeOverlay>,
}

fn star(center: (i32, i32), r: f64) -> Vec<(i32, i32)> {
    (0..10)
        .map(|i| {
            let a = -std::f64::consts::FRAC_PI_2 + i as f64 * std::f64::consts::PI / 5.0;
            let rr = if i % 2 == 0 { r } else { r * 0.45 };
            (
                center.0 + (rr * a.cos()).round() as i32,
                center.1 + (rr * a.sin()).round() as i32,
            )
        })
        .collect()
}

/// Draws `fig` over `image` (a display-oriented image, see `BevImage::to_display`) scaled by `scale` (nearest
/// neighbour), and returns the RGB picture.
pub fn draw_prediction(image: &BevImage, fig: &PredictionFigure, scale: u32) -> Result<image::RgbImage> {
    crate::chart::ensure_font()?;
    let scale = scale.max(1);
    let (w, h) = (image.width() * scale, image.height() * scale);
    let src = image.as_raw();
    let mut buf = vec![0u8; (w * h * 3) as usize];
    for r in 0..h {
        for c in 0..w {
            let s = (((r / scale) * image.width() + c / scale) * 3) as usize;
            let d = ((r * w + c) * 3) as usize;
            buf[d..d + 3].copy_from_slice(&src[s..s + 3]);
        }
    }
    let t = image.pixel_from_world();
    let px = |p: DVec2| -> (i32, i32) {
        let q = t.transform_point2(p) * f64::from(scale);
        (q.x.floor() as i32, q.y.floor() as i32)
    };
    let err = |e: &dyn std::fmt::Display| ReportError::Draw {
        what: "the prediction figure".into(),
        message: e.to_string(),
    };
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let stroke = (scale as f64 * 1.5).round().max(2.0) as u32;
        let hist: Vec<(i32, i32)> = fig.history_world_m.iter().map(|&p| px(p)).collect();
        if hist.len() >= 2 {
            root.draw(&PathElement::new(hist, HISTORY_COLOUR.stroke_width(stroke.max(2) - 1)))
                .map_err(|e| err(&e))?;
        }
        let truth: Vec<(i32, i32)> = fig.truth_world_m.iter().map(|&p| px(p)).collect();
        if truth.len() >= 2 {
            root.draw(&PathElement::new(truth.clone(), TRUTH_COLOUR.stroke_width(stroke)))
                .map_err(|e| err(&e))?;
        }
        for &p in &truth {
            root.draw(&Circle::new(p, stroke as i32 + 1, TRUTH_COLOUR.filled()))
                .map_err(|e| err(&e))?;
        }
        // Least likely first, so the most likely mode is drawn on top.
        for (i, m) in fig.modes.iter().enumerate().rev() {
            let c = MODE_COLOURS[i % MODE_COLOURS.len()];
            let path: Vec<(i32, i32)> = m.path_world_m.iter().map(|&p| px(p)).collect();
            if path.len() >= 2 {
                root.draw(&PathElement::new(path.clone(), c.stroke_width(stroke)))
                    .map_err(|e| err(&e))?;
            }
            for &p in &path {
                root.draw(&Circle::new(p, stroke as i32, c.filled()))
                    .map_err(|e| err(&e))?;
            }
            let s = px(m.intent_world_m);
            let r = 7.0 * scale as f64;
            root.draw(&Polygon::new(star(s, r), c.filled())).map_err(|e| err(&e))?;
            root.draw(&PathElement::new(
                {
                    let mut v = star(s, r);
                    v.push(v[0]);
                    v
                },
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(&e))?;
            let label = format!("{:.0}%", 100.0 * m.probability);
            let font = ("sans-serif", (9 * scale).max(14) as f64).into_font().color(&c);
            root.draw(&Text::new(label, (s.0 + r as i32 + 2, s.1 - r as i32), font))
                .map_err(|e| err(&e))?;
        }
        if !fig.title.is_empty() {
            let font = ("sans-serif", (8 * scale).max(14) as f64).into_font().color(&WHITE);
            root.draw(&Rectangle::new(
                [(0, 0), (w as i32, (10 * scale).max(18) as i32)],
                BLACK.mix(0.6).filled(),
            ))
            .map_err(|e| err(&e))?;
            root.draw(&Text::new(fig.title.clone(), (4, 2), font))
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    image::RgbImage::from_raw(w, h, buf).ok_or_else(|| ReportError::Empty {
        what: "the prediction figure".into(),
    })
}

/// `img` as PNG bytes.
pub fn figure_png(img: &image::RgbImage) -> Result<Vec<u8>> {
    png_bytes(img, "the prediction figure")
}

/// `frames` (equal sizes) as a looping GIF with `delay_ms` per frame.
pub fn gif_bytes(frames: &[image::RgbImage], delay_ms: u32) -> Result<Vec<u8>> {
    if frames.is_empty() {
        return Err(ReportError::Empty { what: "the GIF".into() });
    }
    let encode = |source| ReportError::Encode {
        what: "the GIF".into(),
        source,
    };
    let mut bytes = Vec::new();
    {
        let mut enc = image::codecs::gif::GifEncoder::new_with_speed(&mut bytes, 10);
        enc.set_repeat(image::codecs::gif::Repeat::Infinite).map_err(encode)?;
        for f in frames {
            let rgba = image::DynamicImage::ImageRgb8(f.clone()).to_rgba8();
            let frame = image::Frame::from_parts(rgba, 0, 0, image::Delay::from_numer_denom_ms(delay_ms, 1));
            enc.encode_frame(frame).map_err(encode)?;
        }
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DAffine2;

    /// A 100 x 100 grey image whose pixel coordinates are world metres x 2 (0.5 m / px), y down.
    fn canvas() -> BevImage {
        let t = DAffine2::from_cols_array(&[2.0, 0.0, 0.0, -2.0, 0.0, 100.0]);
        BevImage::filled(100, 100, [100, 100, 100], t)
    }

    #[test]
    fn draws_truth_modes_and_stars_where_the_world_points_are() -> Result<()> {
        let fig = PredictionFigure {
            title: "agent 1".into(),
            history_world_m: vec![DVec2::new(5.0, 25.0), DVec2::new(10.0, 25.0)],
            truth_world_m: vec![DVec2::new(10.0, 25.0), DVec2::new(40.0, 25.0)],
            modes: vec![
                ModeOverlay {
                    path_world_m: vec![DVec2::new(10.0, 25.0), DVec2::new(10.0, 45.0)],
                    intent_world_m: DVec2::new(10.0, 45.0),
                    probability: 0.7,
                },
                ModeOverlay {
                    path_world_m: vec![DVec2::new(10.0, 25.0), DVec2::new(40.0, 10.0)],
                    intent_world_m: DVec2::new(40.0, 10.0),
                    probability: 0.3,
                },
            ],
        };
        let img = draw_prediction(&canvas(), &fig, 2)?;
        assert_eq!(img.dimensions(), (200, 200));
        let at = |x: f64, y: f64| {
            let p = img.get_pixel((x * 4.0) as u32, ((50.0 - y) * 4.0) as u32).0;
            RGBColor(p[0], p[1], p[2])
        };
        // Midway along the truth (25, 25): white. Midway along mode 0 (10, 35): its colour.
        assert_eq!(at(25.0, 25.0), TRUTH_COLOUR);
        assert_eq!(at(10.0, 35.0), MODE_COLOURS[0]);
        // The star of mode 1 sits on its intent.
        assert_eq!(at(40.0, 10.0), MODE_COLOURS[1]);
        // Untouched background away from every element.
        assert_eq!(at(45.0, 45.0), RGBColor(100, 100, 100));
        let gif = gif_bytes(&[img.clone(), img], 200)?;
        assert_eq!(&gif[..6], b"GIF89a");
        assert!(gif_bytes(&[], 100).is_err());
        Ok(())
    }
}
