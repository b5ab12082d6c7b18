//! Small planar-geometry helpers shared by the lot modules: numpy-exact `linspace`, axis-aligned boxes and
//! point-in-polygon tests. All coordinates are in the lot frame (metres, x right, y up).

use glam::DVec2;

/// `numpy.linspace(start, stop, num, endpoint=True)` for scalars, reproduced operation for operation so that the values
/// are bit-identical to NumPy's: `i * step + start` with `step = (stop - start) / (num - 1)`, or
/// `(i / (num - 1)) * delta + start` when the step is zero, and the last value set to `stop`. `num == 1` gives `[start]`.
pub(crate) fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    linspace_with(start, stop, num, (stop - start) / div_of(num) == 0.0)
}

/// `numpy.linspace(start, stop, num, endpoint=True)` for 2-vectors: NumPy switches to the "step is zero" formula for
/// both components as soon as one component's step is zero (a vertical or horizontal segment).
pub(crate) fn linspace2(start: DVec2, stop: DVec2, num: usize) -> Vec<DVec2> {
    let div = div_of(num);
    let any_zero = (stop.x - start.x) / div == 0.0 || (stop.y - start.y) / div == 0.0;
    let xs = linspace_with(start.x, stop.x, num, any_zero);
    let ys = linspace_with(start.y, stop.y, num, any_zero);
    xs.into_iter().zip(ys).map(|(x, y)| DVec2::new(x, y)).collect()
}

fn div_of(num: usize) -> f64 {
    num.saturating_sub(1) as f64
}

fn linspace_with(start: f64, stop: f64, num: usize, step_is_zero: bool) -> Vec<f64> {
    let delta = stop - start;
    if num <= 1 {
        return (0..num).map(|i| i as f64 * delta + start).collect();
    }
    let div = div_of(num);
    let step = delta / div;
    let mut out: Vec<f64> = (0..num)
        .map(|i| {
            let i = i as f64;
            if step_is_zero {
                (i / div) * delta + start
            } else {
                i * step + start
            }
        })
        .collect();
    if let Some(last) = out.last_mut() {
        *last = stop;
    }
    out
}

/// An axis-aligned box in the lot frame (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// The corner with the smallest x and y, metres.
    pub min_m: DVec2,
    /// The corner with the largest x and y, metres.
    pub max_m: DVec2,
}

impl Aabb {
    /// The smallest box holding all `points` (metres); `None` for no points.
    pub fn from_points(points: &[DVec2]) -> Option<Aabb> {
        let first = *points.first()?;
        let (min_m, max_m) = points
            .iter()
            .fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        Some(Aabb { min_m, max_m })
    }

    /// True when `p` (metres) is strictly inside on both axes (`min < p < max`), as the toolkit's
    /// `all(coords > min) and all(coords < max)`.
    pub fn contains_strict(&self, p: DVec2) -> bool {
        p.x > self.min_m.x && p.y > self.min_m.y && p.x < self.max_m.x && p.y < self.max_m.y
    }

    /// True when `p` (metres) is inside or on the border (`min <= p <= max`).
    pub fn contains_closed(&self, p: DVec2) -> bool {
        p.x >= self.min_m.x && p.y >= self.min_m.y && p.x <= self.max_m.x && p.y <= self.max_m.y
    }

    /// The four corners counter-clockwise from `min_m`: (xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax).
    pub fn corners(&self) -> [DVec2; 4] {
        [
            self.min_m,
            DVec2::new(self.max_m.x, self.min_m.y),
            self.max_m,
            DVec2::new(self.min_m.x, self.max_m.y),
        ]
    }
}

/// True when `p` is inside the simple polygon `vertices` or on its border (even-odd rule plus an on-edge test).
pub(crate) fn polygon_contains(vertices: &[DVec2], p: DVec2) -> bool {
    let n = vertices.len();
    if n == 0 {
        return false;
    }
    let mut inside = false;
    for i in 0..n {
        let a = vertices[i];
        let b = vertices[(i + 1) % n];
        if on_segment(a, b, p) {
            return true;
        }
        if (a.y > p.y) != (b.y > p.y) {
            let x_cross = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if p.x < x_cross {
                inside = !inside;
            }
        }
    }
    inside
}

fn on_segment(a: DVec2, b: DVec2, p: DVec2) -> bool {
    let ab = b - a;
    let ap = p - a;
    let cross = ab.perp_dot(ap);
    let scale = ab.length() * ap.length();
    cross.abs() <= 1e-12 * scale.max(1.0)
        && p.x >= a.x.min(b.x)
        && p.x <= a.x.max(b.x)
        && p.y >= a.y.min(b.y)
        && p.y <= a.y.max(b.y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linspace_matches_numpy_edge_cases() {
        assert_eq!(linspace(1.0, 2.0, 1), vec![1.0]);
        assert_eq!(linspace(0.0, 1.0, 3), vec![0.0, 0.5, 1.0]);
        assert_eq!(linspace(2.0, 2.0, 3), vec![2.0, 2.0, 2.0]);
        // np.linspace(80.45, 9.09, 27)[1] == 77.70538461538462 (NumPy 2.4)
        assert_eq!(linspace(80.45, 9.09, 27)[1], 77.70538461538462);
        assert_eq!(linspace(80.45, 9.09, 27)[26], 9.09);
    }

    #[test]
    fn polygon_contains_square_and_border() {
        let sq = [
            DVec2::ZERO,
            DVec2::new(2.0, 0.0),
            DVec2::new(2.0, 2.0),
            DVec2::new(0.0, 2.0),
        ];
        assert!(polygon_contains(&sq, DVec2::new(1.0, 1.0)));
        assert!(polygon_contains(&sq, DVec2::new(2.0, 1.0)));
        assert!(polygon_contains(&sq, DVec2::new(0.0, 0.0)));
        assert!(!polygon_contains(&sq, DVec2::new(2.1, 1.0)));
        assert!(!polygon_contains(&[], DVec2::ZERO));
    }

    #[test]
    fn aabb_strict_and_closed() {
        let b = Aabb {
            min_m: DVec2::new(5.0, 70.0),
            max_m: DVec2::new(25.0, 80.0),
        };
        assert!(b.contains_strict(DVec2::new(10.0, 75.0)));
        assert!(!b.contains_strict(DVec2::new(5.0, 75.0)));
        assert!(b.contains_closed(DVec2::new(5.0, 75.0)));
        assert_eq!(Aabb::from_points(&b.corners()), Some(b));
        assert_eq!(Aabb::from_points(&[]), None);
    }
}
