//! Pillow-exact polygon fill (`ImageDraw.polygon(xy, fill=...)` without outline), written from the description of
//! Pillow's scanline algorithm in `docs/dlp-format.md` §4.8.
//!
//! The fill is inclusive of the edges: a 2.0 m wide box whose integer corners are columns 791 and 811 fills the 21
//! columns 791..=811. Edge x positions are computed in `f32` exactly as Pillow does, so the pixels match Pillow 13
//! except where the float-operation order of the caller's vertex computation differs.

/// One polygon edge between integer vertices.
#[derive(Debug, Clone, Copy, Default)]
struct Edge {
    x0: i32,
    y0: i32,
    xmin: i32,
    xmax: i32,
    ymin: i32,
    ymax: i32,
    dx: f32,
}

impl Edge {
    fn new(x0: i32, y0: i32, x1: i32, y1: i32) -> Edge {
        let dx = if y0 == y1 {
            0.0
        } else {
            (x1 as f32 - x0 as f32) / (y1 as f32 - y0 as f32)
        };
        Edge {
            x0,
            y0,
            xmin: x0.min(x1),
            xmax: x0.max(x1),
            ymin: y0.min(y1),
            ymax: y0.max(y1),
            dx,
        }
    }

    /// The edge's x at row `y`, in `f32` as Pillow computes it: `(y − y0)·dx + x0`.
    #[inline]
    fn x_at(&self, y: i32) -> f32 {
        (y.wrapping_sub(self.y0)) as f32 * self.dx + self.x0 as f32
    }
}

/// `floor(t)` for |t| < 2^30 without a libm call (baseline x86-64 has no SSE4.1 rounding instruction).
#[inline]
fn floor_i(t: f32) -> i32 {
    let i = t as i32;
    if (i as f32) > t {
        i - 1
    } else {
        i
    }
}

/// `ceil(t)` for |t| < 2^30 without a libm call.
#[inline]
fn ceil_i(t: f32) -> i32 {
    let i = t as i32;
    if (i as f32) < t {
        i + 1
    } else {
        i
    }
}

/// Pillow's `ROUND_UP`: halves away from zero (`floor(f + 0.5)`, mirrored for negatives, in `f32`).
#[inline]
fn round_up(f: f32) -> i32 {
    if f >= 0.0 {
        floor_i(f + 0.5)
    } else {
        -floor_i(f.abs() + 0.5)
    }
}

/// Pillow's `ROUND_DOWN`: halves toward zero (`ceil(f − 0.5)`, mirrored for negatives, in `f32`).
#[inline]
fn round_down(f: f32) -> i32 {
    if f >= 0.0 {
        ceil_i(f - 0.5)
    } else {
        -ceil_i(f.abs() - 0.5)
    }
}

/// Vertices are clamped to this magnitude so that edge arithmetic cannot overflow `i32` on absurd user data; such
/// vertices lie far outside any canvas.
const COORD_LIMIT: i32 = 1 << 28;

/// Fills the polygon with integer `points` (pixel columns and rows) on a `width × height` canvas, calling
/// `hline(y, x0, x1)` for every run of pixels `x0..=x1` of row `y` to set. Runs are clipped to the canvas; a run may
/// overlap an earlier one (Pillow draws them all). No closing vertex is needed.
pub fn fill_polygon(points: &[[i32; 2]], width: i32, height: i32, hline: impl FnMut(i32, i32, i32)) {
    fill_polygon_rows(points, width, height, 0, height, hline);
}

/// [`fill_polygon`] restricted to rows `row_lo..row_hi`: the same runs as the full fill on those rows (the
/// algorithm still clamps to the whole `width × height` canvas, as Pillow would), the others skipped.
pub fn fill_polygon_rows(
    points: &[[i32; 2]],
    width: i32,
    height: i32,
    row_lo: i32,
    row_hi: i32,
    hline: impl FnMut(i32, i32, i32),
) {
    fill_rows(points, width, height, row_lo, row_hi, true, hline);
}

/// The scanline fill. With `fast_rows`, the rows strictly between two consecutive vertex rows (where no edge
/// starts or ends, so Pillow's vertex rules cannot apply) take a shortcut: the active edges are found once per
/// such band and, for the usual two, each row is one run between their x (the same values Pillow computes, in the
/// same `f32` arithmetic). Without it every row runs Pillow's general loop (kept for the equality test).
fn fill_rows(
    points: &[[i32; 2]],
    width: i32,
    height: i32,
    row_lo: i32,
    row_hi: i32,
    fast_rows: bool,
    mut hline: impl FnMut(i32, i32, i32),
) {
    let count = points.len();
    if count == 0 || width <= 0 || height <= 0 {
        return;
    }
    let mut clipped_hline = |y: i32, x0: i32, x1: i32| {
        if y < 0 || y >= height || y < row_lo || y >= row_hi {
            return;
        }
        let x0 = x0.max(0);
        if x0 >= width || x1 < 0 {
            return;
        }
        let x1 = x1.min(width - 1);
        if x0 <= x1 {
            hline(y, x0, x1);
        }
    };
    let p = |i: usize| -> (i32, i32) {
        let [x, y] = points[i];
        (x.clamp(-COORD_LIMIT, COORD_LIMIT), y.clamp(-COORD_LIMIT, COORD_LIMIT))
    };

    let mut edge_buf = [Edge::default(); 8];
    let mut edge_heap = Vec::new();
    let edges: &mut [Edge] = if count <= edge_buf.len() {
        &mut edge_buf[..count]
    } else {
        edge_heap.resize(count, Edge::default());
        &mut edge_heap
    };
    let mut n = 0usize;
    for i in 0..count - 1 {
        let (x0, y0) = p(i);
        let (x1, y1) = p(i + 1);
        if y0 == y1 && i != 0 && n > 0 {
            let (xp, yp) = p(i - 1);
            if y0 == yp {
                // A horizontal edge continuing the previous horizontal edge in the same x direction is merged into it.
                if x1 > x0 && x0 > xp {
                    edges[n - 1].xmax = x1;
                    continue;
                } else if x1 < x0 && x0 < xp {
                    edges[n - 1].xmin = x1;
                    continue;
                }
            }
        }
        edges[n] = Edge::new(x0, y0, x1, y1);
        n += 1;
    }
    let (xl, yl) = p(count - 1);
    let (xf, yf) = p(0);
    if xl != xf || yl != yf {
        edges[n] = Edge::new(xl, yl, xf, yf);
        n += 1;
    }
    let edges = &edges[..n];

    // Horizontal edges become direct runs; the others go to the edge table (edge order kept).
    let mut table_buf = [0usize; 8];
    let mut table_heap = Vec::new();
    let table: &mut [usize] = if n <= table_buf.len() {
        &mut table_buf[..n]
    } else {
        table_heap.resize(n, 0);
        &mut table_heap
    };
    let mut edge_count = 0usize;
    let mut ymin = height - 1;
    let mut ymax = 0;
    for (i, e) in edges.iter().enumerate() {
        ymin = ymin.min(e.ymin);
        ymax = ymax.max(e.ymax);
        if e.ymin == e.ymax {
            clipped_hline(e.ymin, e.xmin, e.xmax);
            continue;
        }
        table[edge_count] = i;
        edge_count += 1;
    }
    let table = &table[..edge_count];
    let ymin = ymin.max(0);
    let ymax = ymax.min(height);

    let mut xx_buf = [0f32; 16];
    let mut xx_heap = Vec::new();
    let xx: &mut [f32] = if 2 * edge_count <= xx_buf.len() {
        &mut xx_buf[..]
    } else {
        xx_heap.resize(2 * edge_count, 0.0);
        &mut xx_heap
    };
    let y_start = ymin.max(row_lo);
    let y_end = ymax.min(row_hi.saturating_sub(1));
    let mut y = y_start;
    while y <= y_end {
        if fast_rows {
            // The next row at or after y where an edge starts or ends.
            let next_vertex_row = table
                .iter()
                .flat_map(|&ei| [edges[ei].ymin, edges[ei].ymax])
                .filter(|&v| v >= y)
                .min()
                .unwrap_or(i32::MAX);
            if next_vertex_row > y {
                let band_end = y_end.min(next_vertex_row.saturating_sub(1));
                let mut active = [0usize; 2];
                let mut n_active = 0usize;
                for &ei in table {
                    let e = &edges[ei];
                    if e.ymin < y && e.ymax > y {
                        if n_active < 2 {
                            active[n_active] = ei;
                        }
                        n_active += 1;
                    }
                }
                if n_active == 2 {
                    let (a, b) = (&edges[active[0]], &edges[active[1]]);
                    for yy in y..=band_end {
                        let (xa, xb) = (a.x_at(yy), b.x_at(yy));
                        let (lo, hi) = if xb < xa { (xb, xa) } else { (xa, xb) };
                        clipped_hline(yy, round_up(lo), round_down(hi));
                    }
                    y = band_end + 1;
                    continue;
                }
                if n_active == 0 {
                    y = band_end + 1;
                    continue;
                }
                // More crossings (a non-convex or self-intersecting polygon): the general loop below, row by row.
            }
        }
        let mut j = 0usize;
        for (i, &ei) in table.iter().enumerate() {
            let cur = &edges[ei];
            if y < cur.ymin || y > cur.ymax {
                continue;
            }
            xx[j] = cur.x_at(y);
            j += 1;
            if y == cur.ymax && y < ymax {
                // Pushed twice so that the polygon stays consistent at a vertex shared by two edges.
                xx[j] = xx[j - 1];
                j += 1;
            } else if (y == cur.ymin || y == cur.ymax) && cur.dx != 0.0 {
                connect_corner(edges, table, i, y, &mut xx[j - 1]);
            }
        }
        sort_small(&mut xx[..j]);
        let mut k = 1;
        while k < j {
            clipped_hline(y, round_up(xx[k - 1]), round_down(xx[k]));
            k += 2;
        }
        y += 1;
    }
}

/// Pillow's "connect discontiguous corners" tweak: where the current edge meets an earlier sloped edge at this row
/// (their x round to the same integer) and both continue to the adjacent row, a vertex x that sticks out more than
/// one pixel beyond both edges on that row is pulled back to one pixel beyond the rounded outer one.
fn connect_corner(edges: &[Edge], table: &[usize], i: usize, y: i32, x: &mut f32) {
    let cur = &edges[table[i]];
    for &ok in &table[..i] {
        let other = &edges[ok];
        if (y != other.ymin && y != other.ymax) || other.dx == 0.0 {
            continue;
        }
        if x.round() != other.x_at(y).round() {
            continue;
        }
        let offset = if y == cur.ymax { -1 } else { 1 };
        let adjacent = cur.x_at(y + offset);
        if y + offset >= other.ymin && y + offset <= other.ymax {
            let adjacent_other = other.x_at(y + offset);
            if *x > adjacent + 1.0 && *x > adjacent_other + 1.0 {
                *x = adjacent.max(adjacent_other).round() + 1.0;
            } else if *x < adjacent - 1.0 && *x < adjacent_other - 1.0 {
                *x = adjacent.min(adjacent_other).round() - 1.0;
            }
            break;
        }
    }
}

/// Insertion sort for the handful of crossings of one row.
fn sort_small(v: &mut [f32]) {
    for i in 1..v.len() {
        let t = v[i];
        let mut k = i;
        while k > 0 && v[k - 1] > t {
            v[k] = v[k - 1];
            k -= 1;
        }
        v[k] = t;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn runs(points: &[[i32; 2]], w: i32, h: i32) -> Vec<(i32, i32, i32)> {
        let mut out = Vec::new();
        fill_polygon(points, w, h, |y, a, b| out.push((y, a, b)));
        out
    }

    fn mask(points: &[[i32; 2]], w: i32, h: i32) -> Vec<bool> {
        let mut m = vec![false; (w * h) as usize];
        fill_polygon(points, w, h, |y, a, b| {
            for x in a..=b {
                m[(y * w + x) as usize] = true;
            }
        });
        m
    }

    #[test]
    fn axis_aligned_box_is_inclusive() {
        // A 2.0 m box at 0.1 m/px spanning px 791..811 fills 21 columns (and rows 10..=30: 21 rows).
        let m = mask(&[[791, 10], [811, 10], [811, 30], [791, 30]], 1400, 40);
        let cols: Vec<i32> = (0..1400).filter(|&x| m[(20 * 1400 + x) as usize]).collect();
        assert_eq!(cols.len(), 21);
        assert_eq!((cols[0], cols[20]), (791, 811));
        assert_eq!(m.iter().filter(|&&b| b).count(), 21 * 21);
    }

    #[test]
    fn clipping_and_degenerate_shapes() {
        // Entirely off canvas: nothing.
        assert!(runs(&[[-50, -50], [-10, -50], [-10, -10], [-50, -10]], 20, 20).is_empty());
        // Partly off canvas: clipped to the canvas.
        let m = mask(&[[-5, -5], [4, -5], [4, 4], [-5, 4]], 10, 10);
        assert_eq!(m.iter().filter(|&&b| b).count(), 25);
        // A single point fills one pixel; a horizontal segment fills its run.
        assert_eq!(
            mask(&[[3, 3], [3, 3], [3, 3], [3, 3]], 10, 10)
                .iter()
                .filter(|&&b| b)
                .count(),
            1
        );
        let m = mask(&[[2, 5], [7, 5]], 10, 10);
        assert_eq!(m.iter().filter(|&&b| b).count(), 6);
        assert!(runs(&[], 10, 10).is_empty());
        // Absurd coordinates do not overflow.
        let m = mask(&[[i32::MIN, 0], [i32::MAX, 0], [i32::MAX, 5], [i32::MIN, 5]], 10, 10);
        assert_eq!(m.iter().filter(|&&b| b).count(), 60);
    }

    #[test]
    fn triangle_rows() {
        let r = runs(&[[0, 0], [8, 0], [0, 8]], 20, 20);
        // Row y covers x in [0, 8 - y] (the hypotenuse is inclusive).
        for y in 0..=8 {
            let xs: Vec<_> = r.iter().filter(|t| t.0 == y).map(|t| (t.1, t.2)).collect();
            assert!(xs.iter().any(|&(a, b)| a == 0 && b == 8 - y), "row {y}: {xs:?}");
        }
    }

    #[test]
    fn rows_window_equals_full_fill() {
        let quad = [[3, -4], [17, 6], [9, 19], [-2, 8]];
        let full = runs(&quad, 15, 15);
        let mut part = Vec::new();
        fill_polygon_rows(&quad, 15, 15, 4, 9, |y, a, b| part.push((y, a, b)));
        let want: Vec<_> = full.into_iter().filter(|t| (4..9).contains(&t.0)).collect();
        assert_eq!(part, want);
    }

    #[test]
    fn band_shortcut_equals_the_general_loop() {
        // Random triangles, quads, pentagons and hexagons (some self-intersecting, many partly off the canvas).
        let mut state = 0x1234_5678_9abc_def0u64;
        let mut next = move |m: i32| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % (2 * m as u64 + 1)) as i32 - m
        };
        for case in 0..4000 {
            let n = 3 + (case % 4);
            let pts: Vec<[i32; 2]> = (0..n).map(|_| [next(40) + 20, next(40) + 20]).collect();
            for (lo, hi) in [(0, 40), (7, 23)] {
                let (mut fast, mut slow) = (Vec::new(), Vec::new());
                fill_rows(&pts, 48, 40, lo, hi, true, |y, a, b| fast.push((y, a, b)));
                fill_rows(&pts, 48, 40, lo, hi, false, |y, a, b| slow.push((y, a, b)));
                assert_eq!(fast, slow, "{pts:?} rows {lo}..{hi}");
            }
        }
    }

    #[test]
    fn rounding_helpers() {
        assert_eq!((round_up(2.5), round_down(2.5)), (3, 2));
        assert_eq!((round_up(-2.5), round_down(-2.5)), (-3, -2));
        assert_eq!((round_up(2.4), round_down(2.6)), (2, 3));
        assert_eq!((round_up(-0.4), round_down(-0.4), round_down(0.4)), (0, 0, 0));
        for k in -4000..4000 {
            let f = k as f32 * 0.013;
            assert_eq!(floor_i(f), f.floor() as i32);
            assert_eq!(ceil_i(f), f.ceil() as i32);
        }
    }
}
