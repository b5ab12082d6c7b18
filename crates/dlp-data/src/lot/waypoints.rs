//! Waypoint segments (`WAYPOINTS`) expanded into points, exactly as the toolkit's `Visualizer._gen_waypoints`.

use std::ops::Range;

use glam::DVec2;

use super::check::{Check, MAX_WAYPOINTS, MAX_WAYPOINTS_PER_SEGMENT};
use super::geom::linspace2;
use super::raw::{OrderedMap, RawSegment};
use crate::Result;

/// A named waypoint segment: `nums` evenly spaced points from `start_m` to `end_m`, both included.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// The YAML key (`R1L`, `C2`, `EXT`, ...).
    pub name: String,
    /// The first point, metres.
    pub start_m: DVec2,
    /// The last point, metres (equal to the first when `nums == 1`).
    pub end_m: DVec2,
    /// The number of points.
    pub nums: usize,
    /// The indices of the segment's points in [`super::Lot::waypoints`] (and nodes of the lane graph).
    pub indices: Range<usize>,
}

/// One expanded waypoint.
#[derive(Debug, Clone, PartialEq)]
pub struct Waypoint {
    /// Position in [`super::Lot::waypoints`], which is also the lane-graph node index.
    pub index: usize,
    /// The name of the segment holding the point.
    pub segment: String,
    /// The position in the lot frame, metres: `np.linspace(start, end, nums, endpoint=True)[k]`.
    pub position_m: DVec2,
}

/// Validates `WAYPOINTS` and expands every segment, in file order: at most [`MAX_WAYPOINTS_PER_SEGMENT`] points per
/// segment and [`MAX_WAYPOINTS`] in all, checked before a segment is expanded.
pub(crate) fn build(ck: Check<'_>, raw: &OrderedMap<RawSegment>) -> Result<(Vec<Segment>, Vec<Waypoint>)> {
    ck.unique("WAYPOINTS", raw.0.iter().map(|(k, _)| k.as_str()))?;
    let mut segments = Vec::with_capacity(raw.0.len());
    let mut waypoints = Vec::new();
    for (name, seg) in &raw.0 {
        let field = format!("WAYPOINTS.{name}");
        let bounds_field = format!("{field}.bounds");
        let pts = ck.points(&bounds_field, &seg.bounds)?;
        let [start_m, end_m] = <[DVec2; 2]>::try_from(pts).map_err(|v| {
            ck.invalid(
                &bounds_field,
                format!("expected [start, end], found {} points", v.len()),
            )
        })?;
        let nums_field = format!("{field}.nums");
        let nums = ck.count(
            &nums_field,
            seg.nums,
            MAX_WAYPOINTS_PER_SEGMENT,
            "MAX_WAYPOINTS_PER_SEGMENT",
        )?;
        ck.total(
            &nums_field,
            waypoints.len() + nums,
            "waypoints",
            MAX_WAYPOINTS,
            "MAX_WAYPOINTS",
        )?;
        let first = waypoints.len();
        waypoints.extend(
            linspace2(start_m, end_m, nums)
                .into_iter()
                .enumerate()
                .map(|(k, position_m)| Waypoint {
                    index: first + k,
                    segment: name.clone(),
                    position_m,
                }),
        );
        segments.push(Segment {
            name: name.clone(),
            start_m,
            end_m,
            nums,
            indices: first..waypoints.len(),
        });
    }
    Ok((segments, waypoints))
}
