//! The rasterizer's output type and its conversion to flat `f32` tensors.

use glam::DAffine2;

use crate::color::Rgb;
use crate::error::{Error, Result};

/// An RGB image, 8 bits per channel, `height` rows of `width` pixels, row-major (`data[(row·width + col)·3 + c]`).
///
/// # Orientation
/// Like the toolkit's arrays, rows run **y-up**: row 0 is the smallest world y (global frame) or the ego's right
/// edge (crop: row index grows to the ego's left). Saved unflipped this looks upside down (a crop looks mirrored);
/// [`BevImage::to_display`] flips the rows for a north-up picture as the official notebook shows it.
///
/// # Pixel coordinates
/// Continuous pixel coordinates `(col, row)`: pixel `(c, r)` covers `[c, c+1) × [r, r+1)`, so a point's pixel
/// index is the floor of its coordinates. [`BevImage::pixel_from_world`] maps DLP world metres to these
/// coordinates and [`BevImage::pixel_from_ego`] maps the image's ego frame (metres, +x forward, +y left, origin at
/// the crop centre) to them. For a crop the ego sits at pixel coordinates `(size/2, size/2)` and faces +col
/// ("east"). For the global frame the ego frame is the world frame.
///
/// # Reusing buffers
/// [`BevImage::default`] is an empty image; the renderer's `*_into` methods (e.g. [`crate::Renderer::crop_into`])
/// overwrite an image in place, keeping its allocation, so a loop over many crops allocates nothing.
#[derive(Debug, PartialEq, Default)]
pub struct BevImage {
    width: u32,
    height: u32,
    data: Vec<u8>,
    pixel_from_world: DAffine2,
    pixel_from_ego: DAffine2,
}

impl Clone for BevImage {
    fn clone(&self) -> BevImage {
        BevImage {
            width: self.width,
            height: self.height,
            data: self.data.clone(),
            pixel_from_world: self.pixel_from_world,
            pixel_from_ego: self.pixel_from_ego,
        }
    }

    /// Copies `source` into `self`, reusing `self`'s buffer.
    fn clone_from(&mut self, source: &BevImage) {
        self.width = source.width;
        self.height = source.height;
        self.data.clone_from(&source.data);
        self.pixel_from_world = source.pixel_from_world;
        self.pixel_from_ego = source.pixel_from_ego;
    }
}

impl BevImage {
    /// A `width × height` image filled with `color`, with both transforms set to `pixel_from_world`.
    pub fn filled(width: u32, height: u32, color: Rgb, pixel_from_world: DAffine2) -> BevImage {
        let n = width as usize * height as usize;
        let mut data = vec![0u8; n * 3];
        if color != [0, 0, 0] {
            fill_span(&mut data, &Pen::new(color));
        }
        BevImage {
            width,
            height,
            data,
            pixel_from_world,
            pixel_from_ego: pixel_from_world,
        }
    }

    /// Makes this a `width × height` image filled with `color` with the given transforms, reusing the buffer.
    pub(crate) fn reset(
        &mut self,
        width: u32,
        height: u32,
        color: Rgb,
        pixel_from_world: DAffine2,
        pixel_from_ego: DAffine2,
    ) {
        let len = width as usize * height as usize * 3;
        if self.data.capacity() < len {
            // Fresh memory: let the allocator hand out zeroed pages instead of writing them.
            self.data = Vec::new();
            self.data = vec![0u8; len];
            if color != [0, 0, 0] {
                fill_span(&mut self.data, &Pen::new(color));
            }
        } else {
            self.data.resize(len, 0);
            fill_span(&mut self.data, &Pen::new(color));
        }
        self.width = width;
        self.height = height;
        self.pixel_from_world = pixel_from_world;
        self.pixel_from_ego = pixel_from_ego;
    }

    /// Wraps raw row-major RGB bytes; errors when `data.len() != width·height·3`.
    pub fn from_raw(width: u32, height: u32, data: Vec<u8>) -> Result<BevImage> {
        if data.len() as u64 != u64::from(width) * u64::from(height) * 3 {
            return Err(Error::BufferSize {
                len: data.len(),
                width,
                height,
            });
        }
        Ok(BevImage {
            width,
            height,
            data,
            pixel_from_world: DAffine2::IDENTITY,
            pixel_from_ego: DAffine2::IDENTITY,
        })
    }

    /// Sets the transforms (builder style).
    pub fn with_transforms(mut self, pixel_from_world: DAffine2, pixel_from_ego: DAffine2) -> BevImage {
        self.pixel_from_world = pixel_from_world;
        self.pixel_from_ego = pixel_from_ego;
        self
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The raw row-major RGB bytes.
    pub fn as_raw(&self) -> &[u8] {
        &self.data
    }

    /// The raw bytes, mutable.
    pub fn as_raw_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// World metres → pixel coordinates (see the type's doc).
    pub fn pixel_from_world(&self) -> DAffine2 {
        self.pixel_from_world
    }

    /// Ego metres (+x forward, +y left) → pixel coordinates; the world transform for the global frame.
    pub fn pixel_from_ego(&self) -> DAffine2 {
        self.pixel_from_ego
    }

    /// The colour at column `col`, row `row`, or `None` outside the image.
    pub fn get(&self, col: u32, row: u32) -> Option<Rgb> {
        if col >= self.width || row >= self.height {
            return None;
        }
        let i = (row as usize * self.width as usize + col as usize) * 3;
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }

    /// Sets one pixel; ignored outside the image.
    pub fn put(&mut self, col: u32, row: u32, color: Rgb) {
        if col < self.width && row < self.height {
            let i = (row as usize * self.width as usize + col as usize) * 3;
            self.data[i..i + 3].copy_from_slice(&color);
        }
    }

    /// Fills columns `x0..=x1` of row `y` (the caller has clipped them to the image).
    #[inline]
    pub(crate) fn hline(&mut self, y: i32, x0: i32, x1: i32, pen: &Pen) {
        let w = self.width as usize;
        let start = (y as usize * w + x0 as usize) * 3;
        let end = (y as usize * w + x1 as usize + 1) * 3;
        fill_span(&mut self.data[start..end], pen);
    }

    /// The number of pixels of exactly `color`.
    pub fn count(&self, color: Rgb) -> usize {
        self.data.chunks_exact(3).filter(|p| *p == color).count()
    }

    /// The image flipped top-bottom for display (north up for the global frame; the ego's left up for a crop). The
    /// transforms are flipped too, so they still describe the returned pixels.
    pub fn to_display(&self) -> BevImage {
        let row = self.width as usize * 3;
        let mut data = Vec::with_capacity(self.data.len());
        for r in (0..self.height as usize).rev() {
            data.extend_from_slice(&self.data[r * row..(r + 1) * row]);
        }
        let flip = DAffine2::from_cols_array(&[1.0, 0.0, 0.0, -1.0, 0.0, f64::from(self.height)]);
        BevImage {
            width: self.width,
            height: self.height,
            data,
            pixel_from_world: flip * self.pixel_from_world,
            pixel_from_ego: flip * self.pixel_from_ego,
        }
    }

    /// Encodes the pixels as an 8-bit RGB PNG, as stored (no flip).
    pub fn to_png(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        let enc = image::codecs::png::PngEncoder::new(&mut out);
        image::ImageEncoder::write_image(enc, &self.data, self.width, self.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| Error::Png {
                what: format!("encode {}x{}", self.width, self.height),
                message: e.to_string(),
            })?;
        Ok(out)
    }

    /// Decodes a PNG (any colour type, converted to RGB8) with identity transforms, as stored (no flip).
    pub fn from_png(bytes: &[u8]) -> Result<BevImage> {
        let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png).map_err(|e| Error::Png {
            what: "decode".into(),
            message: e.to_string(),
        })?;
        let rgb = img.to_rgb8();
        let (w, h) = rgb.dimensions();
        BevImage::from_raw(w, h, rgb.into_raw())
    }

    /// The image as a `[3, H, W]` channel-major `f32` tensor in `[0, 1]` (value / 255): element
    /// `[c, row, col]` is at `c·H·W + row·W + col`, rows in the stored (y-up) order.
    pub fn to_chw_f32(&self) -> Vec<f32> {
        let hw = self.width as usize * self.height as usize;
        let mut out = vec![0f32; 3 * hw];
        let (r, rest) = out.split_at_mut(hw);
        let (g, b) = rest.split_at_mut(hw);
        for (i, p) in self.data.chunks_exact(3).enumerate() {
            r[i] = f32::from(p[0]) / 255.0;
            g[i] = f32::from(p[1]) / 255.0;
            b[i] = f32::from(p[2]) / 255.0;
        }
        out
    }
}

/// A colour prepared for span fills: 16 pixels of it (48 bytes: whole pixels and whole 16-byte vectors).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pen {
    pattern: [u8; 48],
    gray: bool,
}

impl Pen {
    /// The pen of `color`.
    pub(crate) fn new(color: Rgb) -> Pen {
        let mut pattern = [0u8; 48];
        for px in pattern.chunks_exact_mut(3) {
            px.copy_from_slice(&color);
        }
        Pen {
            pattern,
            gray: color[0] == color[1] && color[1] == color[2],
        }
    }
}

/// Fills `buf` (whole pixels, starting at a pixel) with the pen's colour: a byte fill for grey colours, else
/// 48-byte pattern stores (the last one overlapping the previous, still pixel-aligned as 48 is a multiple of 3).
#[inline]
pub(crate) fn fill_span(buf: &mut [u8], pen: &Pen) {
    let n = buf.len();
    if pen.gray {
        buf.fill(pen.pattern[0]);
    } else if n >= 48 {
        let mut chunks = buf.chunks_exact_mut(48);
        for c in &mut chunks {
            c.copy_from_slice(&pen.pattern);
        }
        if !chunks.into_remainder().is_empty() {
            buf[n - 48..].copy_from_slice(&pen.pattern);
        }
    } else if n >= 24 {
        // Two overlapping fixed-size stores (both offsets are multiples of 3).
        buf[..24].copy_from_slice(&pen.pattern[..24]);
        buf[n - 24..].copy_from_slice(&pen.pattern[..24]);
    } else if n >= 12 {
        buf[..12].copy_from_slice(&pen.pattern[..12]);
        buf[n - 12..].copy_from_slice(&pen.pattern[..12]);
    } else if n >= 6 {
        buf[..6].copy_from_slice(&pen.pattern[..6]);
        buf[n - 6..].copy_from_slice(&pen.pattern[..6]);
    } else if n >= 3 {
        buf[..3].copy_from_slice(&pen.pattern[..3]);
    }
}

/// A flat `f32` tensor with its shape, in row-major (C) order: what [`stack`] and [`stack_sequences`] return.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// The elements.
    pub data: Vec<f32>,
    /// The dimensions, outermost first.
    pub shape: Vec<usize>,
}

impl Tensor {
    /// The same data as a candle tensor on `device` (`[B, 3, H, W]` or `[B, T, 3, H, W]`, f32 in [0, 1]).
    pub fn to_candle(&self, device: &candle_core::Device) -> candle_core::Result<candle_core::Tensor> {
        candle_core::Tensor::from_slice(&self.data, self.shape.as_slice(), device)
    }
}

impl BevImage {
    /// This image as a candle tensor `[3, H, W]`, f32 in [0, 1] (the layout of [`BevImage::to_chw_f32`]).
    pub fn to_candle(&self, device: &candle_core::Device) -> candle_core::Result<candle_core::Tensor> {
        candle_core::Tensor::from_vec(
            self.to_chw_f32(),
            (3, self.height as usize, self.width as usize),
            device,
        )
    }
}

fn check_same(images: &[&BevImage]) -> Result<(u32, u32)> {
    let first = images.first().ok_or_else(|| Error::EmptyStack {
        reason: "no images".into(),
    })?;
    let (w, h) = (first.width, first.height);
    for (index, im) in images.iter().enumerate() {
        if im.width != w || im.height != h {
            return Err(Error::ShapeMismatch {
                index,
                got_w: im.width,
                got_h: im.height,
                want_w: w,
                want_h: h,
            });
        }
    }
    Ok((w, h))
}

/// Stacks images into a `[B, 3, H, W]` tensor (each as [`BevImage::to_chw_f32`]). All must share a size.
pub fn stack(images: &[BevImage]) -> Result<Tensor> {
    let refs: Vec<&BevImage> = images.iter().collect();
    let (w, h) = check_same(&refs)?;
    let mut data = Vec::with_capacity(images.len() * 3 * w as usize * h as usize);
    for im in images {
        data.extend(im.to_chw_f32());
    }
    Ok(Tensor {
        data,
        shape: vec![images.len(), 3, h as usize, w as usize],
    })
}

/// Stacks `B` sequences of `T` images each into a `[B, T, 3, H, W]` tensor. Every sequence must have the same
/// length `T ≥ 1` and every image the same size.
pub fn stack_sequences(sequences: &[Vec<BevImage>]) -> Result<Tensor> {
    let t = sequences.first().map(Vec::len).ok_or_else(|| Error::EmptyStack {
        reason: "no sequences".into(),
    })?;
    if t == 0 {
        return Err(Error::EmptyStack {
            reason: "empty sequence".into(),
        });
    }
    if let Some((i, s)) = sequences.iter().enumerate().find(|(_, s)| s.len() != t) {
        return Err(Error::EmptyStack {
            reason: format!("sequence {i} has {} images, sequence 0 has {t}", s.len()),
        });
    }
    let refs: Vec<&BevImage> = sequences.iter().flatten().collect();
    let (w, h) = check_same(&refs)?;
    let mut data = Vec::with_capacity(refs.len() * 3 * w as usize * h as usize);
    for im in refs {
        data.extend(im.to_chw_f32());
    }
    Ok(Tensor {
        data,
        shape: vec![sequences.len(), t, 3, h as usize, w as usize],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chw_layout_and_stacking() {
        let mut im = BevImage::filled(3, 2, [0, 0, 0], DAffine2::IDENTITY);
        im.put(2, 1, [255, 51, 0]);
        let t = im.to_chw_f32();
        assert_eq!(t.len(), 18);
        assert_eq!(t[3 + 2], 1.0);
        assert!((t[6 + 3 + 2] - 0.2).abs() < 1e-6);
        assert_eq!(t[12 + 5], 0.0);
        let s = stack(&[im.clone(), im.clone()]).expect("same size");
        assert_eq!(s.shape, vec![2, 3, 2, 3]);
        assert_eq!(&s.data[18..], &t[..]);
        let q = stack_sequences(&[vec![im.clone(), im.clone()], vec![im.clone(), im.clone()]]).expect("ok");
        assert_eq!(q.shape, vec![2, 2, 3, 2, 3]);
        let other = BevImage::filled(2, 2, [0, 0, 0], DAffine2::IDENTITY);
        assert!(matches!(
            stack(&[im.clone(), other]),
            Err(Error::ShapeMismatch { index: 1, .. })
        ));
        assert!(stack(&[]).is_err());
        // The candle views hold the same numbers in the same shapes.
        let dev = candle_core::Device::Cpu;
        let c = im.to_candle(&dev).expect("tensor");
        assert_eq!(c.dims(), &[3, 2, 3]);
        assert_eq!(c.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("vec"), t);
        let cs = s.to_candle(&dev).expect("tensor");
        assert_eq!(cs.dims(), &[2, 3, 2, 3]);
        assert_eq!(q.to_candle(&dev).expect("tensor").dims(), &[2, 2, 3, 2, 3]);
        assert!(stack_sequences(&[vec![im.clone()], vec![]]).is_err());
    }

    #[test]
    fn display_flip_and_png_round_trip() {
        let mut im = BevImage::filled(4, 3, [1, 2, 3], DAffine2::from_scale(glam::DVec2::splat(10.0)));
        im.put(0, 0, [9, 9, 9]);
        let d = im.to_display();
        assert_eq!(d.get(0, 2), Some([9, 9, 9]));
        // World (0.01, 0.01) is in pixel (0, 0) stored, i.e. row 2 displayed.
        let p = d.pixel_from_world().transform_point2(glam::DVec2::splat(0.01));
        assert_eq!((p.x.floor(), p.y.floor()), (0.0, 2.0));
        let png = im.to_png().expect("encode");
        let back = BevImage::from_png(&png).expect("decode");
        assert_eq!(back.as_raw(), im.as_raw());
        assert!(BevImage::from_png(b"not a png").is_err());
        assert!(BevImage::from_raw(2, 2, vec![0; 5]).is_err());
    }

    #[test]
    fn span_fill_patterns() {
        for color in [[1, 2, 3], [7, 7, 7], [0, 0, 0]] {
            for n in (0..=40).chain([47, 48, 49, 400]) {
                let mut b = vec![9u8; 3 * n + 6];
                fill_span(&mut b[3..3 + 3 * n], &Pen::new(color));
                assert!(b[3..3 + 3 * n].chunks_exact(3).all(|p| p == color), "{color:?} {n}");
                assert_eq!(
                    (&b[..3], &b[3 + 3 * n..]),
                    (&[9u8; 3][..], &[9u8; 3][..]),
                    "{color:?} {n}"
                );
            }
        }
        let mut im = BevImage::filled(3, 2, [1, 2, 3], DAffine2::IDENTITY);
        im.reset(5, 4, [4, 5, 6], DAffine2::IDENTITY, DAffine2::IDENTITY);
        assert_eq!((im.width(), im.height(), im.count([4, 5, 6])), (5, 4, 20));
        im.reset(2, 2, [0, 0, 0], DAffine2::IDENTITY, DAffine2::IDENTITY);
        assert_eq!(im, BevImage::filled(2, 2, [0, 0, 0], DAffine2::IDENTITY));
        let mut fresh = BevImage::default();
        fresh.reset(3, 3, [8, 0, 8], DAffine2::IDENTITY, DAffine2::IDENTITY);
        assert_eq!(fresh, BevImage::filled(3, 3, [8, 0, 8], DAffine2::IDENTITY));
    }
}
