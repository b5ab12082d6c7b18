//! An official-style base map (`base_map.png`): the drivable layer as an image instead of the lot's shapes.

use crate::color::Rgb;
use crate::error::{Error, Result};
use crate::image::BevImage;

fn too_large(what: &'static str, got: u64, limit: u64) -> Error {
    Error::TooLarge {
        what: format!("base map {what}"),
        got,
        limit,
    }
}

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

/// The largest base-map file read, in bytes (the official `base_map.png` is about 0.1 MB).
pub const MAX_BASE_MAP_BYTES: usize = 64 << 20;
/// The widest or tallest base map accepted, in pixels (the official file is 1400 × 800 at 0.1 m/px).
pub const MAX_BASE_MAP_SIDE_PX: u32 = 16_384;
/// The most pixels a base map may declare (2^25: the DLP lot at 0.025 m/px is 17.9 million). Decoding holds at
/// most 8 bytes per declared pixel (16-bit RGBA) plus the 3-byte RGB copy, so a base map costs at most 11 bytes of
/// memory per pixel, whatever its file claims.
pub const MAX_BASE_MAP_PIXELS: u64 = 1 << 25;

impl BaseMap {
    /// Decodes PNG bytes (any colour type; converted to RGB like `.convert('RGB')`). The file's size and the size
    /// its header declares are checked against [`MAX_BASE_MAP_BYTES`], [`MAX_BASE_MAP_SIDE_PX`] and
    /// [`MAX_BASE_MAP_PIXELS`] before anything is decoded ([`Error::TooLarge`]), so a hostile file (a tiny
    /// header declaring a huge image, a decompression bomb) costs no more memory than a legal one.
    pub fn from_png(bytes: &[u8]) -> Result<BaseMap> {
        if bytes.len() > MAX_BASE_MAP_BYTES {
            return Err(too_large(
                "file size (bytes)",
                bytes.len() as u64,
                MAX_BASE_MAP_BYTES as u64,
            ));
        }
        let decode_err = |e: image::ImageError| Error::Png {
            what: "decode base map".into(),
            message: e.to_string(),
        };
        let reader = || image::ImageReader::with_format(std::io::Cursor::new(bytes), image::ImageFormat::Png);
        let (w, h) = reader().into_dimensions().map_err(decode_err)?;
        for (what, side) in [("width (px)", w), ("height (px)", h)] {
            if side > MAX_BASE_MAP_SIDE_PX {
                return Err(too_large(what, u64::from(side), u64::from(MAX_BASE_MAP_SIDE_PX)));
            }
        }
        let pixels = u64::from(w) * u64::from(h);
        if pixels > MAX_BASE_MAP_PIXELS {
            return Err(too_large("pixels", pixels, MAX_BASE_MAP_PIXELS));
        }
        if pixels == 0 {
            return Err(Error::Png {
                what: "decode base map".into(),
                message: "empty image".into(),
            });
        }
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(MAX_BASE_MAP_SIDE_PX);
        limits.max_image_height = Some(MAX_BASE_MAP_SIDE_PX);
        limits.max_alloc = Some(MAX_BASE_MAP_PIXELS * 8);
        let mut reader = reader();
        reader.limits(limits);
        let rgb = reader.decode().map_err(decode_err)?.into_rgb8();
        let (w, h) = rgb.dimensions();
        Ok(BaseMap {
            image: BevImage::from_raw(w, h, rgb.into_raw())?,
        })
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
