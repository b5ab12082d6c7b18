//! Parking areas and the spots cut from them, exactly as the toolkit's `Visualizer._divide_rect`.

use std::ops::Range;

use glam::DVec2;

use super::check::{Check, MAX_SPOTS};
use super::geom::{linspace, polygon_contains, Aabb};
use super::raw::{OrderedMap, RawArea};
use crate::Result;

/// One rectangle of an area that is cut into a `rows × cols` grid of spots.
#[derive(Debug, Clone, PartialEq)]
pub struct SubArea {
    /// Number of spot rows (row 0 is along the TL–TR edge, the top for the DLP lot).
    pub rows: usize,
    /// Number of spot columns (column 0 is along the TL–BL edge, the left for the DLP lot).
    pub cols: usize,
    /// The corners that are cut, `[TL, TR, BR, BL]`, metres: the sub-area's `coords`, or the area's `bounds` when
    /// `coords` is null.
    pub corners_m: [DVec2; 4],
}

/// A named parking area (`PARKING_AREAS.<name>`).
#[derive(Debug, Clone, PartialEq)]
pub struct ParkingArea {
    /// The YAML key (`A`..`I` for DLP).
    pub name: String,
    /// The area's `bounds`, `[TL, TR, BR, BL]`, metres.
    pub bounds_m: [DVec2; 4],
    /// The axis-aligned bounding box of `bounds_m`, used by [`super::Lot::inside_parking_area`].
    pub bbox: Aabb,
    /// The sub-areas in file order.
    pub sub_areas: Vec<SubArea>,
    /// The ids of this area's spots (1-based, contiguous).
    pub spot_ids: Range<u32>,
}

/// One parking spot.
#[derive(Debug, Clone, PartialEq)]
pub struct Spot {
    /// 1-based id, running over areas in file order, then sub-areas, then rows (top first), then columns (left first).
    pub id: u32,
    /// The name of the area holding the spot.
    pub area: String,
    /// Corners `[TL, TR, BR, BL]` in the lot frame, metres, unshrunk (as the matplotlib `Visualizer` draws them).
    pub corners_m: [DVec2; 4],
}

impl Spot {
    /// The mean of the four corners, metres.
    pub fn center(&self) -> DVec2 {
        self.corners_m.iter().copied().sum::<DVec2>() / 4.0
    }

    /// The corners `[TL, TR, BR, BL]` shrunk by `margin_m` exactly as `SemanticVisualizer` does (default margin
    /// 0.3 m): TL.x, BL.x, BL.y, BR.y are increased and TR.x, BR.x, TL.y, TR.y decreased by `margin_m`. For
    /// axis-aligned spots this is an inset of `margin_m` on every side.
    pub fn inset(&self, margin_m: f64) -> [DVec2; 4] {
        let [tl, tr, br, bl] = self.corners_m;
        [
            DVec2::new(tl.x + margin_m, tl.y - margin_m),
            DVec2::new(tr.x - margin_m, tr.y - margin_m),
            DVec2::new(br.x - margin_m, br.y + margin_m),
            DVec2::new(bl.x + margin_m, bl.y + margin_m),
        ]
    }

    /// The angle of the spot's long axis in radians, counter-clockwise from +x, in `[0, π)`. The axis has no
    /// direction (it does not say from which side a car enters): for the DLP spots, which are taller than wide, it
    /// is π/2. The axis is the longer of the mean TL→TR / BL→BR edge and the mean BL→TL / BR→TR edge.
    pub fn heading_rad(&self) -> f64 {
        let [tl, tr, br, bl] = self.corners_m;
        let across = ((tr - tl) + (br - bl)) / 2.0;
        let along = ((tl - bl) + (tr - br)) / 2.0;
        let axis = if along.length_squared() >= across.length_squared() {
            along
        } else {
            across
        };
        let angle = axis.y.atan2(axis.x);
        let angle = if angle < 0.0 {
            angle + std::f64::consts::PI
        } else {
            angle
        };
        if angle >= std::f64::consts::PI {
            angle - std::f64::consts::PI
        } else {
            angle
        }
    }

    /// True when `p` (metres) lies inside the unshrunk spot or on its border.
    pub fn contains(&self, p: DVec2) -> bool {
        polygon_contains(&self.corners_m, p)
    }
}

/// Cuts `corners` (`[TL, TR, BR, BL]`) into `rows × cols` spots with ids `start + 1 ..`, as `_divide_rect`: linspace
/// along the left (TL→BL) and right (TR→BR) edges, then linspace between matching left and right points.
pub(crate) fn divide_rect(corners: [DVec2; 4], rows: usize, cols: usize, start: u32, area: &str) -> Vec<Spot> {
    let [c0, c1, c2, c3] = corners;
    let left_x = linspace(c0.x, c3.x, rows + 1);
    let left_y = linspace(c0.y, c3.y, rows + 1);
    let right_x = linspace(c1.x, c2.x, rows + 1);
    let right_y = linspace(c1.y, c2.y, rows + 1);
    let grid: Vec<Vec<DVec2>> = (0..=rows)
        .map(|i| {
            let xs = linspace(left_x[i], right_x[i], cols + 1);
            let ys = linspace(left_y[i], right_y[i], cols + 1);
            xs.into_iter().zip(ys).map(|(x, y)| DVec2::new(x, y)).collect()
        })
        .collect();
    let mut spots = Vec::with_capacity(rows * cols);
    let mut id = start;
    for r in 0..rows {
        for c in 0..cols {
            id += 1;
            spots.push(Spot {
                id,
                area: area.to_owned(),
                corners_m: [grid[r][c], grid[r][c + 1], grid[r + 1][c + 1], grid[r + 1][c]],
            });
        }
    }
    spots
}

/// Validates `PARKING_AREAS` and cuts every area into spots (at most [`MAX_SPOTS`], checked before any is cut).
pub(crate) fn build(ck: Check<'_>, raw: &OrderedMap<RawArea>) -> Result<(Vec<ParkingArea>, Vec<Spot>)> {
    ck.unique("PARKING_AREAS", raw.0.iter().map(|(k, _)| k.as_str()))?;
    let mut areas = Vec::with_capacity(raw.0.len());
    let mut spots = Vec::new();
    for (name, area) in &raw.0 {
        let field = format!("PARKING_AREAS.{name}");
        let bounds_m = ck.corners4(&format!("{field}.bounds"), &area.bounds)?;
        let bbox = Aabb::from_points(&bounds_m).ok_or_else(|| ck.invalid(&field, "no bounds"))?;
        if area.areas.is_empty() {
            return Err(ck.invalid(format!("{field}.areas"), "an area needs at least one sub-area"));
        }
        let first_id = spots.len() as u32 + 1;
        let mut sub_areas = Vec::with_capacity(area.areas.len());
        for (k, sub) in area.areas.iter().enumerate() {
            let sub_field = format!("{field}.areas[{k}]");
            let shape_field = format!("{sub_field}.shape");
            let [rows, cols] = <[i64; 2]>::try_from(sub.shape.as_slice()).map_err(|_| {
                ck.invalid(
                    &shape_field,
                    format!("expected [rows, cols], found {} numbers", sub.shape.len()),
                )
            })?;
            let rows = ck.count(&shape_field, rows, MAX_SPOTS, "MAX_SPOTS")?;
            let cols = ck.count(&shape_field, cols, MAX_SPOTS, "MAX_SPOTS")?;
            let corners_m = match &sub.coords {
                Some(c) => ck.corners4(&format!("{sub_field}.coords"), c)?,
                None => bounds_m,
            };
            let total = spots.len().saturating_add(rows.saturating_mul(cols));
            ck.total(&shape_field, total, "spots", MAX_SPOTS, "MAX_SPOTS")?;
            spots.extend(divide_rect(corners_m, rows, cols, spots.len() as u32, name));
            sub_areas.push(SubArea { rows, cols, corners_m });
        }
        let spot_ids = first_id..spots.len() as u32 + 1;
        areas.push(ParkingArea {
            name: name.clone(),
            bounds_m,
            bbox,
            sub_areas,
            spot_ids,
        });
    }
    Ok((areas, spots))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square() -> [DVec2; 4] {
        [
            DVec2::new(0.0, 2.0),
            DVec2::new(4.0, 2.0),
            DVec2::new(4.0, 0.0),
            DVec2::new(0.0, 0.0),
        ]
    }

    #[test]
    fn divide_rect_numbers_top_row_first() {
        let spots = divide_rect(unit_square(), 2, 2, 10, "Z");
        assert_eq!(spots.iter().map(|s| s.id).collect::<Vec<_>>(), vec![11, 12, 13, 14]);
        assert_eq!(
            spots[0].corners_m,
            [
                DVec2::new(0.0, 2.0),
                DVec2::new(2.0, 2.0),
                DVec2::new(2.0, 1.0),
                DVec2::new(0.0, 1.0)
            ]
        );
        assert_eq!(spots[3].corners_m[2], DVec2::new(4.0, 0.0));
        assert_eq!(spots[1].center(), DVec2::new(3.0, 1.5));
    }

    #[test]
    fn heading_is_long_axis() {
        let tall = divide_rect(unit_square(), 1, 4, 0, "Z");
        assert!((tall[0].heading_rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let wide = divide_rect(unit_square(), 2, 1, 0, "Z");
        assert_eq!(wide[0].heading_rad(), 0.0);
    }

    #[test]
    fn contains_is_closed() {
        let s = &divide_rect(unit_square(), 1, 1, 0, "Z")[0];
        assert!(s.contains(DVec2::new(1.0, 1.0)));
        assert!(s.contains(DVec2::new(0.0, 1.0)));
        assert!(!s.contains(DVec2::new(-0.1, 1.0)));
    }
}
