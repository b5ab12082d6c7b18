//! The pipelines' pictures, as encoded bytes (the caller writes them, atomically): [`chart`] draws line charts
//! (training curves, per-step errors) and bar charts (top-k with intervals) on the embedded font; [`figure`]
//! draws Fig. 7-style prediction figures on bird's-eye images and encodes PNGs and looping GIFs; [`markdown`]
//! regenerates a document while keeping its hand-written tail.
//!
//! Knows nothing of models or files: it takes numbers and images and returns bytes.
//!
//! ```
//! let png = report::chart::line_chart("loss", "epoch", &[("train", vec![(1.0, 0.9), (2.0, 0.5)])])?;
//! assert_eq!(&png[1..4], b"PNG");
//! # Ok::<(), report::ReportError>(())
//! ```

pub mod chart;
pub mod figure;
pub mod markdown;

/// Why a picture could not be drawn or encoded.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// plotters failed while drawing.
    #[error("drawing {what}: {message}")]
    Draw {
        /// The picture.
        what: String,
        /// plotters' message.
        message: String,
    },
    /// Nothing to draw (no finite point, no frame).
    #[error("{what}: nothing to draw")]
    Empty {
        /// The picture.
        what: String,
    },
    /// PNG or GIF encoding failed.
    #[error("encoding {what}: {source}")]
    Encode {
        /// The picture.
        what: String,
        /// The encoder's error.
        source: image::ImageError,
    },
    /// The embedded font could not be registered.
    #[error("the embedded plot font could not be registered")]
    Font,
}

/// This crate's result type.
pub type Result<T, E = ReportError> = std::result::Result<T, E>;

/// Encodes an RGB image as PNG bytes.
pub fn png_bytes(img: &image::RgbImage, what: &str) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|source| ReportError::Encode {
            what: what.to_string(),
            source,
        })?;
    Ok(bytes)
}
