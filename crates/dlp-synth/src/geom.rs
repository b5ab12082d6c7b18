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
    /// The corners: arc length where each starts and ends, and its whole turn angle (rad, absolute). A sharp
    /// vertex starts and ends at its own arc length; a rounded corner spans its arc.
    corners: Vec<(f64, f64, f64)>,
}

/// The absolute turn angle between unit directions `a` and `b`, rad.
pub(crate) fn turn_angle(a: DVec2, b: DVec2) -> f64 {
    signed_turn(a, b).abs()
}

/// Arc samples are at most this far apart, m.
const ARC_STEP_M: f64 = 0.3;
/// Vertices turning less than this keep their sharp corner, rad.
const ROUND_MIN_TURN_RAD: f64 = 0.02;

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
        let cum = cumulative(&out);
        let corners = (1..out.len() - 1)
            .map(|k| {
                let a = (out[k] - out[k - 1]).normalize_or(DVec2::X);
                let b = (out[k + 1] - out[k]).normalize_or(DVec2::X);
                (cum[k], cum[k], turn_angle(a, b))
            })
            .collect();
        Some(Path { pts: out, cum, corners })
    }

    /// The polyline through `pts` (distinct points, at least two) with each corner replaced by a circular arc of
    /// radius `radius_m` tangent to both legs, so that a vehicle whose turning radius is below `radius_m` can track
    /// it without running wide. Where the legs are too short for the arc's tangent lengths, the arc's radius shrinks
    /// until they fit (neighbouring arcs share a leg in proportion to what they need). The arcs are sampled every
    /// [`ARC_STEP_M`] at most. Returns the path and, for each of its segments, the index of the segment of `pts`
    /// it belongs to; an arc belongs to the segment that enters its corner.
    pub(crate) fn rounded(pts: &[DVec2], radius_m: f64) -> Option<(Path, Vec<usize>)> {
        if pts.len() < 2 || pts.iter().any(|p| !p.is_finite()) || pts.windows(2).any(|w| w[0].distance(w[1]) <= 1e-3) {
            return None;
        }
        let (pts, input_seg) = merge_short_legs(pts, radius_m);
        let (pts, input_seg) = drop_kinks(&pts, &input_seg);
        let pts = pts.as_slice();
        let n = pts.len();
        let len: Vec<f64> = pts.windows(2).map(|w| w[0].distance(w[1])).collect();
        let dir: Vec<DVec2> = pts.windows(2).map(|w| (w[1] - w[0]) / w[0].distance(w[1])).collect();
        let angle: Vec<f64> = (0..n)
            .map(|k| {
                if k == 0 || k == n - 1 {
                    0.0
                } else {
                    turn_angle(dir[k - 1], dir[k])
                }
            })
            .collect();
        let wanted: Vec<f64> = angle
            .iter()
            .map(|&t| {
                if t > ROUND_MIN_TURN_RAD {
                    radius_m * (t / 2.0).tan()
                } else {
                    0.0
                }
            })
            .collect();
        // Per segment: the share of both ends' tangent lengths that fits on it.
        let fit: Vec<f64> = (0..n - 1)
            .map(|k| {
                let need = wanted[k] + wanted[k + 1];
                if need > len[k] {
                    len[k] / need
                } else {
                    1.0
                }
            })
            .collect();
        let mut out = vec![pts[0]];
        let mut seg_of = Vec::new();
        let mut corners = Vec::new();
        let mut cur = 0usize;
        let mut acc = 0.0;
        // Appends `p` (unless it repeats the last point) as the end of a segment of input segment `seg`.
        fn push(out: &mut Vec<DVec2>, seg_of: &mut Vec<usize>, p: DVec2, seg: usize, acc: &mut f64) {
            let last = *out.last().unwrap_or(&p);
            if last.distance(p) > 1e-3 {
                *acc += last.distance(p);
                out.push(p);
                seg_of.push(seg);
            }
        }
        for k in 1..n - 1 {
            let t = wanted[k] * fit[k - 1].min(fit[k]);
            if t <= 1e-3 {
                push(&mut out, &mut seg_of, pts[k], input_seg[cur], &mut acc);
                corners.push((acc, acc, angle[k]));
                cur = k;
                continue;
            }
            let (a, b) = (dir[k - 1], dir[k]);
            let start = pts[k] - a * t;
            push(&mut out, &mut seg_of, start, input_seg[cur], &mut acc);
            let s_start = acc;
            let r = t / (angle[k] / 2.0).tan();
            let left = a.perp_dot(b) > 0.0;
            let normal = if left { a.perp() } else { -a.perp() };
            let centre = start + normal * r;
            let from = start - centre;
            let sweep = if left { angle[k] } else { -angle[k] };
            let steps = ((angle[k] * r / ARC_STEP_M).ceil() as usize).max(2);
            for j in 1..=steps {
                let p = centre + DVec2::from_angle(sweep * j as f64 / steps as f64).rotate(from);
                push(&mut out, &mut seg_of, p, input_seg[cur], &mut acc);
            }
            corners.push((s_start, acc, angle[k]));
            cur = k;
        }
        push(&mut out, &mut seg_of, pts[n - 1], input_seg[cur], &mut acc);
        if out.len() < 2 {
            return None;
        }
        let cum = cumulative(&out);
        Some((Path { pts: out, cum, corners }, seg_of))
    }

    /// The path's points (the unit tests inspect arcs through them).
    #[cfg(test)]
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

    /// The corners that reach into `[s0, s1]`: the arc length where each starts, with its whole turn angle
    /// (absolute, rad). A sharp vertex is a corner of its own; a rounded corner is one corner over its arc.
    pub(crate) fn corners_between(&self, s0: f64, s1: f64) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.corners
            .iter()
            .filter(move |c| c.1 >= s0 && c.0 <= s1)
            .map(|c| (c.0, c.2))
    }
}

/// The signed turn angle from unit direction `a` to `b` (positive to the left), rad.
pub(crate) fn signed_turn(a: DVec2, b: DVec2) -> f64 {
    a.perp_dot(b).atan2(a.dot(b))
}

/// Merges the two ends of each leg that is too short for the arcs its corners want (both corners turning the
/// same way, together by less than 2.4 rad) into the one vertex where the neighbouring legs meet, so that a
/// corner drawn as a cluster of short zig-zags is rounded as one corner with its full radius. Returns the points
/// and, for each of their segments, the index of the segment of `pts` it continues.
fn merge_short_legs(pts: &[DVec2], radius_m: f64) -> (Vec<DVec2>, Vec<usize>) {
    let mut p = pts.to_vec();
    let mut seg: Vec<usize> = (0..pts.len().saturating_sub(1)).collect();
    let unit = |a: DVec2, b: DVec2| (b - a).normalize_or(DVec2::X);
    'again: loop {
        for k in 1..p.len().saturating_sub(2) {
            let (a, m, b) = (unit(p[k - 1], p[k]), unit(p[k], p[k + 1]), unit(p[k + 1], p[k + 2]));
            let (t1, t2) = (signed_turn(a, m), signed_turn(m, b));
            if t1 * t2 <= 0.0 || (t1 + t2).abs() >= 2.4 {
                continue;
            }
            let want = radius_m * ((t1.abs() / 2.0).tan() + (t2.abs() / 2.0).tan());
            if p[k].distance(p[k + 1]) >= want {
                continue;
            }
            let denom = a.perp_dot(b);
            if denom.abs() < 1e-9 {
                continue;
            }
            // p[k-1] + a·s = p[k+2] − b·u.
            let x = p[k - 1] + a * ((p[k + 2] - p[k - 1]).perp_dot(b) / denom);
            let ahead_of_first = (x - p[k]).dot(a) >= -1e-9 && (x - p[k - 1]).dot(a) > 1e-3;
            let short_of_last = (p[k + 1] - x).dot(b) >= -1e-9 && (p[k + 2] - x).dot(b) > 1e-3;
            if !(ahead_of_first && short_of_last) || x.distance(p[k]) > 2.0 * want {
                continue;
            }
            p[k] = x;
            p.remove(k + 1);
            seg.remove(k);
            continue 'again;
        }
        return (p, seg);
    }
}

/// Vertices bending less than this are kinks [`drop_kinks`] may remove, rad.
const KINK_MAX_TURN_RAD: f64 = 0.5;
/// ... when they lie this close to the chord between their neighbours, m.
const KINK_MAX_OFFSET_M: f64 = 0.35;

/// Removes the slight bends (between [`ROUND_MIN_TURN_RAD`] and [`KINK_MAX_TURN_RAD`], within
/// [`KINK_MAX_OFFSET_M`] of the chord between their neighbours) that would otherwise cut a leg short and shrink the
/// arc of the corner next to them; straight runs keep their points. `seg` maps each segment of `pts` to an input
/// segment; a merged segment keeps the first one's.
fn drop_kinks(pts: &[DVec2], seg: &[usize]) -> (Vec<DVec2>, Vec<usize>) {
    let mut p = pts.to_vec();
    let mut seg = seg.to_vec();
    let mut k = 1;
    while k + 1 < p.len() {
        let a = (p[k] - p[k - 1]).normalize_or(DVec2::X);
        let b = (p[k + 1] - p[k]).normalize_or(DVec2::X);
        let turn = turn_angle(a, b);
        let chord = p[k + 1] - p[k - 1];
        let offset = chord.normalize_or(DVec2::X).perp_dot(p[k] - p[k - 1]).abs();
        if turn > ROUND_MIN_TURN_RAD && turn < KINK_MAX_TURN_RAD && offset < KINK_MAX_OFFSET_M {
            p.remove(k);
            seg.remove(k);
            k = k.saturating_sub(1).max(1);
        } else {
            k += 1;
        }
    }
    (p, seg)
}

/// Cumulative arc length at each point of a polyline.
fn cumulative(pts: &[DVec2]) -> Vec<f64> {
    let mut cum = Vec::with_capacity(pts.len());
    let mut acc = 0.0;
    cum.push(0.0);
    for w in pts.windows(2) {
        acc += w[0].distance(w[1]);
        cum.push(acc);
    }
    cum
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
            let turn = turn_angle(a, b);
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

    #[test]
    fn rounded_corners_are_tangent_arcs_that_shrink_to_fit() {
        use std::f64::consts::FRAC_PI_2;
        // A left turn with long legs: a 4 m arc from (6, 0) to (10, 4) around (6, 4), one corner of 90 degrees.
        let pts = [DVec2::ZERO, DVec2::new(10.0, 0.0), DVec2::new(10.0, 10.0)];
        let (p, seg) = Path::rounded(&pts, 4.0).expect("path");
        let corners: Vec<_> = p.corners_between(0.0, 100.0).collect();
        assert_eq!(corners.len(), 1);
        assert!((corners[0].0 - 6.0).abs() < 1e-9 && (corners[0].1 - FRAC_PI_2).abs() < 1e-9);
        let centre = DVec2::new(6.0, 4.0);
        for q in p.points().iter().filter(|q| q.x > 6.0 + 1e-9 && q.y < 4.0 - 1e-9) {
            assert!((q.distance(centre) - 4.0).abs() < 1e-9, "{q:?} off the arc");
        }
        assert!((p.length() - (6.0 + 2.0 * std::f64::consts::PI + 6.0)).abs() < 0.01);
        assert_eq!(seg.len(), p.points().len() - 1);
        assert_eq!(seg.first(), Some(&0));
        assert_eq!(seg.last(), Some(&1));
        // The arc belongs to the segment entering its corner.
        let k = p.segment_index(6.0 + FRAC_PI_2 * 4.0 * 0.9);
        assert_eq!(seg[k], 0);
        // Legs of 2 m leave room for a 2 m arc only; a right turn curves the other way.
        let short = [DVec2::ZERO, DVec2::new(2.0, 0.0), DVec2::new(2.0, -2.0)];
        let (q, _) = Path::rounded(&short, 4.0).expect("path");
        let c = DVec2::new(0.0, -2.0);
        assert!(q.points().iter().all(|x| (x.distance(c) - 2.0).abs() < 1e-9));
        // No shortcut turns sharper than the steps of the arc.
        for w in q.points().windows(3) {
            let a = (w[1] - w[0]).normalize();
            let b = (w[2] - w[1]).normalize();
            assert!(turn_angle(a, b) < 0.2);
        }
        // A corner drawn as two 45-degree bends 1 m apart is rounded as one 90-degree corner at the legs' meeting
        // point (10, 0) with the full radius; the arc belongs to the first input segment.
        let cluster = [
            DVec2::ZERO,
            DVec2::new(9.5, 0.0),
            DVec2::new(10.0, 0.5),
            DVec2::new(10.0, 10.0),
        ];
        let (m, mseg) = Path::rounded(&cluster, 4.0).expect("path");
        let mc: Vec<_> = m.corners_between(0.0, 100.0).collect();
        assert_eq!(mc.len(), 1);
        assert!(
            (mc[0].0 - 6.0).abs() < 1e-9 && (mc[0].1 - FRAC_PI_2).abs() < 1e-9,
            "{mc:?}"
        );
        assert_eq!(mseg.first(), Some(&0));
        assert_eq!(mseg.last(), Some(&2));
        assert!(!mseg.contains(&1));
        // Straight lines stay as they are; repeated points are refused.
        let (s, _) = Path::rounded(&[DVec2::ZERO, DVec2::X, DVec2::new(2.0, 0.0)], 4.0).expect("path");
        assert_eq!(s.points().len(), 3);
        assert!(Path::rounded(&[DVec2::ZERO, DVec2::ZERO], 4.0).is_none());
    }
}
