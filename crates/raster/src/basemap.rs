//! An official-style base map (`base_map.png`): the drivable layer as an image instead of the lot's shapes.

use crate::color::Rgb;
use crate::error::{Error, Result};
use crate::image::BevImage;

/// A base map image, stored as the file is (display-oriented: row 0 is the top, y = map height). The rasterizer
/// flips it like the toolkit (`transpose(FLIP_TOP_BOTTOM)`), so internal row `r` is file row `height − 1 − r`.
///
/// The toolkit resizes the file to the canvas with Pillow's default (smoothing) filter; here a file whose size
/// differs from the canvas is sampled nearest-neighbour instead (identical at 0.1 m/px, where the official file
/// already has the canvas size).
#[derive(Debug, Clone, PartialEq)]
pub struct BaseMap {
    image: BevImage,
}

impl BaseMap {
    /// Decodes PNG bytes (any colour type; converted to RGB like `.convert('RGB')`).
    pub fn from_png(bytes: &[u8]) -> Result<BaseMap> {
        let image = BevImage::from_png(bytes)?;
        if image.width() == 0 || image.height() == 0 {
            return Err(Error::Png {
                what: "decode base map".into(),
                message: "empty image".into(),
            });
        }
        Ok(BaseMap { image })
    }

    /// Wraps an image already in memory (file orientation).
    pub fn from_image(image: BevImage) -> BaseMap {
        BaseMap { image }
    }

    /// The file's width and height in pixels.
    pub fn dimensions(&self) -> (u32, u32) {
        (self.image.width(), self.image.height())
    }

    /// The colour at canvas column `col`, canvas row `row` (y-up) of a `canvas_w × canvas_h` canvas, or `None`
    /// outside the canvas.
    #[inline]
    pub fn sample(&self, col: i32, row: i32, canvas_w: i32, canvas_h: i32) -> Option<Rgb> {
        if col < 0 || row < 0 || col >= canvas_w || row >= canvas_h {
            return None;
        }
        let (w, h) = (self.image.width() as i64, self.image.height() as i64);
        let (fc, fr) = if w == i64::from(canvas_w) && h == i64::from(canvas_h) {
            (i64::from(col), i64::from(canvas_h - 1 - row))
        } else {
            let fc = (i64::from(col) * w) / i64::from(canvas_w);
            let fr_up = (i64::from(row) * h) / i64::from(canvas_h);
            (fc, h - 1 - fr_up)
        };
        self.image.get(fc as u32, fr as u32)
    }
}
