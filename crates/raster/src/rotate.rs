//! Emulation of Pillow's `Image.rotate(angle)` with NEAREST resampling, `expand=False`, black fill, about the image
//! centre, for square images (`docs/dlp-format.md` §4.7). Used by the toolkit-compatible crop.
//!
//! The mapping is computed once per angle ([`RotateMap`]) and then gives, for every output pixel, the source pixel
//! it copies (or `None` for the black fill), so that the compatible crop never materialises the rotated image.

/// The output → source pixel map of one rotation of a `size × size` image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotateMap {
    size: i32,
    kind: Kind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Identity,
    Rot180,
    /// `Image.ROTATE_90` (counter-clockwise on screen).
    Rot90,
    /// `Image.ROTATE_270`.
    Rot270,
    /// The 16.16 fixed-point affine walk of Pillow's `affine_fixed`.
    Fixed {
        xo: i64,
        yo: i64,
        a: i64,
        b: i64,
        d: i64,
        e: i64,
    },
}

/// Python's `round(v, 15)` for the matrix coefficients (|v| ≤ 1): the nearest multiple of 1e-15, as the float
/// nearest to it (the division by the exact 1e15 is correctly rounded).
fn round15(v: f64) -> f64 {
    (v * 1e15).round() / 1e15
}

/// Pillow's `FIX(v)`: `floor(v·65536 + 0.5)` as an integer.
fn fix(v: f64) -> i64 {
    (v * 65536.0 + 0.5).floor() as i64
}

impl RotateMap {
    /// The map of `Image.rotate(angle_deg)` on a `size × size` image (angle in degrees, counter-clockwise on screen,
    /// i.e. clockwise in the y-up array the toolkit rotates). Non-finite angles give the identity.
    pub fn new(size: u32, angle_deg: f64) -> RotateMap {
        let size = i32::try_from(size).unwrap_or(i32::MAX);
        if !angle_deg.is_finite() {
            return RotateMap {
                size,
                kind: Kind::Identity,
            };
        }
        let angle = angle_deg.rem_euclid(360.0);
        let kind = if angle == 0.0 {
            Kind::Identity
        } else if angle == 180.0 {
            Kind::Rot180
        } else if angle == 90.0 {
            Kind::Rot90
        } else if angle == 270.0 {
            Kind::Rot270
        } else {
            let a_rad = -angle.to_radians();
            let (s, c) = a_rad.sin_cos();
            let ma = round15(c);
            let mb = round15(s);
            let md = round15(-s);
            let me = round15(c);
            let o = f64::from(size) / 2.0;
            // transform(-o, -o) with the matrix, then + o (Image.rotate's centre handling).
            let mc = ma * -o + mb * -o + 0.0 + o;
            let mf = md * -o + me * -o + 0.0 + o;
            Kind::Fixed {
                xo: fix(mc + mb * 0.5 + ma * 0.5),
                yo: fix(mf + me * 0.5 + md * 0.5),
                a: fix(ma),
                b: fix(mb),
                d: fix(md),
                e: fix(me),
            }
        };
        RotateMap { size, kind }
    }

    /// The source pixel `(column, row)` that output pixel `(x, y)` copies, or `None` where Pillow fills black.
    #[inline]
    pub fn source(&self, x: i32, y: i32) -> Option<(i32, i32)> {
        let n = self.size;
        let (sx, sy) = match self.kind {
            Kind::Identity => (x, y),
            Kind::Rot180 => (n - 1 - x, n - 1 - y),
            Kind::Rot90 => (n - 1 - y, x),
            Kind::Rot270 => (y, n - 1 - x),
            Kind::Fixed { xo, yo, a, b, d, e } => {
                let xx = xo + i64::from(y) * b + i64::from(x) * a;
                let yy = yo + i64::from(y) * e + i64::from(x) * d;
                ((xx >> 16) as i32, (yy >> 16) as i32)
            }
        };
        (sx >= 0 && sx < n && sy >= 0 && sy < n).then_some((sx, sy))
    }
}

/// Rotates a square RGB buffer (`size × size`, row-major) as Pillow's `rotate(angle_deg)` would.
pub fn rotate_square_rgb(src: &[u8], size: u32, angle_deg: f64) -> Vec<u8> {
    let map = RotateMap::new(size, angle_deg);
    let n = size as usize;
    let mut out = vec![0u8; n * n * 3];
    if src.len() < n * n * 3 {
        return out;
    }
    for y in 0..n {
        for x in 0..n {
            if let Some((sx, sy)) = map.source(x as i32, y as i32) {
                let s = (sy as usize * n + sx as usize) * 3;
                let d = (y * n + x) * 3;
                out[d..d + 3].copy_from_slice(&src[s..s + 3]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(n: u32) -> Vec<u8> {
        (0..n * n).flat_map(|i| [(i % n) as u8, (i / n) as u8, 7]).collect()
    }

    fn at(buf: &[u8], n: u32, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * n + x) * 3) as usize;
        [buf[i], buf[i + 1], buf[i + 2]]
    }

    #[test]
    fn right_angles_are_exact() {
        let n = 6;
        let src = img(n);
        assert_eq!(rotate_square_rgb(&src, n, 0.0), src);
        assert_eq!(rotate_square_rgb(&src, n, 360.0), src);
        let r180 = rotate_square_rgb(&src, n, 180.0);
        assert_eq!(at(&r180, n, 0, 0), at(&src, n, 5, 5));
        // 90° counter-clockwise on screen: the top-right source pixel lands top-left.
        let r90 = rotate_square_rgb(&src, n, 90.0);
        assert_eq!(at(&r90, n, 0, 0), at(&src, n, 5, 0));
        assert_eq!(rotate_square_rgb(&src, n, -270.0), r90);
        let r270 = rotate_square_rgb(&src, n, 270.0);
        assert_eq!(at(&r270, n, 0, 0), at(&src, n, 0, 5));
        assert_eq!(rotate_square_rgb(&r90, n, 270.0), src);
    }

    #[test]
    fn arbitrary_angles_keep_the_centre_and_fill_black() {
        let n = 566;
        for angle in [1.0, 33.3, 45.0, 89.999, 135.0, 200.5, -17.25, 359.9] {
            let map = RotateMap::new(n, angle);
            // The centre pixel maps to itself (±1 px for the half-pixel convention).
            let (sx, sy) = map.source(283, 283).expect("centre is inside");
            assert!((sx - 283).abs() <= 1 && (sy - 283).abs() <= 1, "{angle}: {sx},{sy}");
            // At 45°-ish angles the corners sample outside the source: black.
            if (angle - 45.0f64).abs() < 1.0 {
                assert_eq!(map.source(0, 0), None);
            }
        }
        // Nearly 0°: the fixed-point map is the identity near the centre.
        let map = RotateMap::new(n, 1e-9);
        assert_eq!(map.source(100, 200), Some((100, 200)));
        // Non-finite angle: identity rather than a panic.
        assert_eq!(RotateMap::new(n, f64::NAN).source(3, 4), Some((3, 4)));
    }

    #[test]
    fn small_rotation_direction() {
        // Pillow rotates counter-clockwise on screen (y down): a pixel right of the centre moves up (smaller row).
        let n = 101;
        let map = RotateMap::new(n, 10.0);
        // Output pixel above-right of the centre samples a source pixel on the centre row, to the right.
        let r = 40.0f64;
        let (ox, oy) = (50.0 + r * 10f64.to_radians().cos(), 50.0 - r * 10f64.to_radians().sin());
        let (sx, sy) = map.source(ox as i32, oy as i32).expect("inside");
        assert!((sx - 90).abs() <= 1 && (sy - 50).abs() <= 1, "{sx},{sy}");
    }
}
