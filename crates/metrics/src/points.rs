//! The plain point and pose types the trajectory metrics accept.

use crate::error::{MetricsError, Result};

/// A planar position: `[x, y]`, `[x, y, psi]`, `(x, y)` or `(x, y, psi)`, in metres (headings, where present, are
/// ignored).
pub trait Point2 {
    /// The `[x, y]` position, m.
    fn xy(&self) -> [f64; 2];
}

/// A planar pose `[x, y, psi]` or `(x, y, psi)`: metres and radians.
pub trait Pose2: Point2 {
    /// The heading, rad.
    fn heading_rad(&self) -> f64;
}

impl Point2 for [f64; 2] {
    fn xy(&self) -> [f64; 2] {
        *self
    }
}

impl Point2 for [f64; 3] {
    fn xy(&self) -> [f64; 2] {
        [self[0], self[1]]
    }
}

impl Point2 for (f64, f64) {
    fn xy(&self) -> [f64; 2] {
        [self.0, self.1]
    }
}

impl Point2 for (f64, f64, f64) {
    fn xy(&self) -> [f64; 2] {
        [self.0, self.1]
    }
}

impl Pose2 for [f64; 3] {
    fn heading_rad(&self) -> f64 {
        self[2]
    }
}

impl Pose2 for (f64, f64, f64) {
    fn heading_rad(&self) -> f64 {
        self.2
    }
}

/// Euclidean distance between two positions, m.
pub(crate) fn distance<P: Point2, Q: Point2>(a: &P, b: &Q) -> f64 {
    let ([ax, ay], [bx, by]) = (a.xy(), b.xy());
    (ax - bx).hypot(ay - by)
}

/// Checks that `pred` and `truth` have the same, non-zero length and finite positions.
pub(crate) fn check_pair<P: Point2, Q: Point2>(pred: &[P], truth: &[Q]) -> Result<()> {
    if truth.is_empty() {
        return Err(MetricsError::Empty { what: "ground truth" });
    }
    if pred.len() != truth.len() {
        return Err(MetricsError::LengthMismatch {
            what: "prediction vs ground truth",
            expected: truth.len(),
            got: pred.len(),
        });
    }
    check_finite("prediction", pred.iter().map(Point2::xy))?;
    check_finite("ground truth", truth.iter().map(Point2::xy))
}

/// The first non-finite coordinate of a sequence of fixed-size points, as an error naming its index.
pub(crate) fn check_finite<const N: usize>(what: &'static str, points: impl Iterator<Item = [f64; N]>) -> Result<()> {
    for (index, p) in points.enumerate() {
        if let Some(&value) = p.iter().find(|v| !v.is_finite()) {
            return Err(MetricsError::NotFinite { what, index, value });
        }
    }
    Ok(())
}

/// `a − b` wrapped to (−π, π]; the same rule as `dlp_data::wrap_angle` (a test pins the two together), kept here
/// so that this crate depends on nothing heavy.
pub(crate) fn wrapped_difference(a: f64, b: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut d = (a - b + PI).rem_euclid(TAU) - PI;
    if d <= -PI {
        d += TAU;
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_matches_dlp_data() {
        for i in -2000..2000 {
            let a = f64::from(i) * 0.0173;
            assert_eq!(wrapped_difference(a, 0.25), dlp_data::wrap_angle(a - 0.25), "{a}");
        }
        assert_eq!(wrapped_difference(-std::f64::consts::PI, 0.0), std::f64::consts::PI);
    }

    #[test]
    fn point_kinds_agree() {
        assert_eq!([1.0, 2.0].xy(), (1.0, 2.0, 9.0).xy());
        assert_eq!([1.0, 2.0, 3.0].heading_rad(), 3.0);
        assert_eq!(distance(&[0.0, 0.0], &(3.0, 4.0)), 5.0);
    }
}
