//! Planar geometry for the simulator: oriented boxes and arc-length parametrised polylines (lot frame, metres).

use glam::DVec2;

/// An oriented box: centre, unit heading, half length and half width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obb {
    /// Centre, m.
    pub center_m: DVec2,
    /// Unit vector along the length.
    pub axis: DVec2,
    /// Half length, m.
    pub half_length_m: f64,
    /// Half width, m.
    pub half_width_m: f64,
}

impl Obb {
    /// A box of `length_m × width_m` centred at `center_m`, heading `heading_rad`.
    pub fn new(center_m: DVec2, heading_rad: f64, length_m: f64, width_m: f64) -> Obb {
        Obb {
            center_m,
            axis: DVec2::from_angle(heading_rad),
            half_length_m: length_m / 2.0,
            half_width_m: width_m / 2.0,
        }
    }

    /// The same box grown by `along_m` at each end and `side_m` at each side.
    pub fn inflated(self, along_m: f64, side_m: f64) -> Obb {
        Obb {
            half_length_m: self.half_length_m + along_m,
            half_width_m: self.half_width_m + side_m,
            ..self
        }
    }

    /// The four corners.
    pub fn corners(&self) -> [DVec2; 4] {
        let l = self.axis * self.half_length_m;
        let w = self.axis.perp() * self.half_width_m;
        let c = self.center_m;
        [c + l + w, c - l + w, c - l - w, c + l - w]
    }

    /// The radius of the enclosing circle.
    pub fn radius_m(&self) -> f64 {
        self.half_length_m.hypot(self.half_width_m)
    }

    /// The smallest overlap depth over the four separating axes, m: positive when the boxes intersect (how far
    /// one must move to separate them), zero or negative when they are apart.
    pub fn penetration_m(&self, other: &Obb) -> f64 {
        let d = other.center_m - self.center_m;
        let reach = self.radius_m() + other.radius_m();
        if d.length_squared() >= reach * reach {
            return -1.0;
        }
        let mut best = f64::INFINITY;
        for ax in [self.axis, self.axis.perp(), other.axis, other.axis.perp()] {
            let ra = self.half_length_m * self.axis.dot(ax).abs() + self.half_width_m * self.axis.perp().dot(ax).abs();
            let rb =
                other.half_length_m * other.axis.dot(ax).abs() + other.half_width_m * other.axis.perp().dot(ax).abs();
            let o = ra + rb - d.dot(ax).abs();
            if o < best {
                best = o;
            }
            if best <= 0.0 {
                return best;
            }
        }
        best
    }

    /// True when the boxes intersect.
    pub fn overlaps(&self, other: &Obb) -> bool {
        self.penetration_m(other) > 0.0
    }
}

/// A polyline with cumulative arc length; positions beyond the ends extrapolate along the end segments.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Path {
    pts: Vec<DVec2>,
    cum: Vec<f64>,
}

impl Path {
    /// A path through `pts` (points closer than 1 mm to their predecessor are dropped); `None` with fewer than
    /// two distinct points.
    pub(crate) fn new(pts: impl IntoIterator<Item = DVec2>) -> Option<Path> {
        let mut out: Vec<DVec2> = Vec::new();
        for p in pts {
            if !p.is_finite() {
                return None;
            }
            if out.last().is_none_or(|q: &DVec2| q.distance(p) > 1e-3) {
                out.push(p);
            }
        }
        if out.len() < 2 {
            return None;
        }
        let mut cum = Vec::with_capacity(out.len());
        let mut acc = 0.0;
        cum.push(0.0);
        for w in out.windows(2) {
            acc += w[0].distance(w[1]);
            cum.push(acc);
        }
        Some(Path { pts: out, cum })
    }

    pub(crate) fn points(&self) -> &[DVec2] {
        &self.pts
    }

    pub(crate) fn length(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    fn segment_at(&self, s: f64) -> usize {
        let n = self.pts.len() - 1;
        match self.cum.binary_search_by(|c| c.total_cmp(&s)) {
            Ok(k) => k.min(n - 1),
            Err(k) => k.saturating_sub(1).min(n - 1),
        }
    }

    /// The index of the segment holding arc length `s` (segment `k` joins points `k` and `k + 1`).
    pub(crate) fn segment_index(&self, s: f64) -> usize {
        self.segment_at(s)
    }

    /// The point at arc length `s` (extrapolated beyond the ends).
    pub(crate) fn point(&self, s: f64) -> DVec2 {
        let k = self.segment_at(s);
        let (a, b) = (self.pts[k], self.pts[k + 1]);
        let len = self.cum[k + 1] - self.cum[k];
        a + (b - a) * ((s - self.cum[k]) / len)
    }

    /// The unit tangent at arc length `s`.
    pub(crate) fn tangent(&self, s: f64) -> DVec2 {
        let k = self.segment_at(s);
        (self.pts[k + 1] - self.pts[k]).normalize_or(DVec2::X)
    }

    /// The arc length of the point of the path nearest `p`, searched among the segments that overlap
    /// `[s_from − 2, s_from + window]`, never below `s_from − 2`.
    pub(crate) fn project(&self, p: DVec2, s_from: f64, window: f64) -> f64 {
        let lo = self.segment_at((s_from - 2.0).max(0.0));
        let hi = self.segment_at(s_from + window);
        let mut best = (f64::INFINITY, s_from);
        for k in lo..=hi {
            let (a, b) = (self.pts[k], self.pts[k + 1]);
            let ab = b - a;
            let len2 = ab.length_squared();
            let mut t = if len2 > 0.0 { (p - a).dot(ab) / len2 } else { 0.0 };
            if k > 0 || t > 0.0 {
                t = t.max(0.0);
            }
            if k + 1 < self.pts.len() - 1 || t < 1.0 {
                t = t.min(1.0);
            }
            let q = a + ab * t;
            let d = q.distance_squared(p);
            if d < best.0 {
                best = (d, self.cum[k] + t * (self.cum[k + 1] - self.cum[k]));
            }
        }
        best.1
    }

    /// The turn angle (absolute, rad) at each interior vertex within `[s0, s1]`, with its arc length.
    pub(crate) fn corners_between(&self, s0: f64, s1: f64) -> impl Iterator<Item = (f64, f64)> + '_ {
        (1..self.pts.len() - 1).filter_map(move |k| {
            let s = self.cum[k];
            if s < s0 || s > s1 {
                return None;
            }
            let a = (self.pts[k] - self.pts[k - 1]).normalize_or(DVec2::X);
            let b = (self.pts[k + 1] - self.pts[k]).normalize_or(DVec2::X);
            Some((s, a.perp_dot(b).atan2(a.dot(b)).abs()))
        })
    }
}

/// `pts` offset by `d` metres to the right of the direction of travel (mitred, mitre capped at 2·d).
pub(crate) fn offset_right(pts: &[DVec2], d: f64) -> Vec<DVec2> {
    let n = pts.len();
    if n < 2 {
        return pts.to_vec();
    }
    let dir = |i: usize| (pts[i + 1] - pts[i]).normalize_or(DVec2::X);
    (0..n)
        .map(|i| {
            let right = |v: DVec2| DVec2::new(v.y, -v.x);
            let r = if i == 0 {
                right(dir(0))
            } else if i == n - 1 {
                right(dir(n - 2))
            } else {
                let (a, b) = (right(dir(i - 1)), right(dir(i)));
                let m = (a + b).normalize_or(a);
                let c = m.dot(a).max(0.5);
                m / c
            };
            pts[i] + r * d
        })
        .collect()
}

/// Drops interior points that make the polyline double back (turn sharper than `max_turn_rad`), repeatedly.
pub(crate) fn remove_reversals(pts: &mut Vec<DVec2>, max_turn_rad: f64) {
    loop {
        let mut removed = false;
        let mut k = 1;
        while k + 1 < pts.len() {
            let a = (pts[k] - pts[k - 1]).normalize_or(DVec2::X);
            let b = (pts[k + 1] - pts[k]).normalize_or(DVec2::X);
            let turn = a.perp_dot(b).atan2(a.dot(b)).abs();
            if turn > max_turn_rad || pts[k].distance(pts[k - 1]) < 0.3 {
                pts.remove(k);
                removed = true;
            } else {
                k += 1;
            }
        }
        if !removed {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obb_overlap_cases() {
        let a = Obb::new(DVec2::ZERO, 0.0, 4.0, 2.0);
        let b = Obb::new(DVec2::new(3.9, 0.0), 0.0, 4.0, 2.0);
        assert!((a.penetration_m(&b) - 0.1).abs() < 1e-9);
        let c = Obb::new(DVec2::new(0.0, 2.2), 0.0, 4.0, 2.0);
        assert!(!a.overlaps(&c));
        let d = Obb::new(DVec2::new(2.5, 2.5), std::f64::consts::FRAC_PI_4, 4.0, 2.0);
        assert!(d.overlaps(&a) == a.overlaps(&d));
    }

    #[test]
    fn path_point_project_extrapolate() {
        let p = Path::new([DVec2::ZERO, DVec2::new(10.0, 0.0), DVec2::new(10.0, 10.0)]).expect("path");
        assert!((p.length() - 20.0).abs() < 1e-12);
        assert!(p.point(15.0).distance(DVec2::new(10.0, 5.0)) < 1e-12);
        assert!(p.point(22.0).distance(DVec2::new(10.0, 12.0)) < 1e-12);
        assert!((p.project(DVec2::new(4.0, 1.0), 0.0, 30.0) - 4.0).abs() < 1e-12);
        let off = offset_right(&[DVec2::ZERO, DVec2::new(10.0, 0.0)], 1.0);
        assert!(off[0].distance(DVec2::new(0.0, -1.0)) < 1e-12);
    }
}
