//! The drivable surface of the lot: the file's `DRIVABLE_AREA` shapes, or a corridor around the lane graph.

use glam::DVec2;

use super::check::{Check, MAX_DRIVABLE_VERTICES};
use super::geom::{polygon_contains, Aabb};
use super::lane_graph::LaneGraph;
use super::raw::{OrderedMap, RawShape};
use crate::Result;

/// When a lot file has no `DRIVABLE_AREA`, every lane-graph edge becomes a rectangle reaching this far (metres) to
/// each side of the edge and past each of its ends, and every node without edges a square of this half-size.
/// 3 m is about half the width of a DLP aisle (the grey bands of `base_map.png` are 6–7 m wide).
pub const FALLBACK_CORRIDOR_HALF_WIDTH_M: f64 = 3.0;

/// One drivable shape in the lot frame (metres).
#[derive(Debug, Clone, PartialEq)]
pub enum DrivableShape {
    /// An axis-aligned rectangle (`{'min': [x, y], 'max': [x, y]}`).
    Rect(Aabb),
    /// A simple polygon (`{'polygon': [[x, y], ...]}`), at least 3 vertices.
    Polygon(Vec<DVec2>),
}

impl DrivableShape {
    /// True when `p` (metres) is inside the shape or on its border.
    pub fn contains(&self, p: DVec2) -> bool {
        match self {
            DrivableShape::Rect(b) => b.contains_closed(p),
            DrivableShape::Polygon(v) => polygon_contains(v, p),
        }
    }

    /// The outline as a vertex list, metres (a rectangle counter-clockwise from its min corner), for filling.
    pub fn outline_m(&self) -> Vec<DVec2> {
        match self {
            DrivableShape::Rect(b) => b.corners().to_vec(),
            DrivableShape::Polygon(v) => v.clone(),
        }
    }
}

/// A drivable shape with its name (the `DRIVABLE_AREA` key, or `edge <a>-<b>` / `node <i>` for the fallback).
#[derive(Debug, Clone, PartialEq)]
pub struct NamedShape {
    /// The shape's name.
    pub name: String,
    /// The shape.
    pub shape: DrivableShape,
}

/// Where the drivable area came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DrivableSource {
    /// The file's `DRIVABLE_AREA`.
    MapFile,
    /// The file has none: a corridor around the lane graph (see [`FALLBACK_CORRIDOR_HALF_WIDTH_M`]).
    LaneGraphCorridor,
}

/// The union of the drivable shapes.
#[derive(Debug, Clone, PartialEq)]
pub struct DrivableArea {
    shapes: Vec<NamedShape>,
    source: DrivableSource,
}

impl DrivableArea {
    /// The shapes in file order (or edge order for the fallback).
    pub fn shapes(&self) -> &[NamedShape] {
        &self.shapes
    }

    /// Where the shapes came from.
    pub fn source(&self) -> DrivableSource {
        self.source
    }

    /// True when `p` (metres) is inside or on the border of any shape.
    pub fn contains(&self, p: DVec2) -> bool {
        self.shapes.iter().any(|s| s.shape.contains(p))
    }
}

/// Validates the file's `DRIVABLE_AREA` (at most [`MAX_DRIVABLE_VERTICES`] vertices in all).
pub(crate) fn from_raw(ck: Check<'_>, raw: &OrderedMap<RawShape>) -> Result<DrivableArea> {
    ck.unique("DRIVABLE_AREA", raw.0.iter().map(|(k, _)| k.as_str()))?;
    let mut shapes = Vec::with_capacity(raw.0.len());
    let mut vertices = 0usize;
    for (name, s) in &raw.0 {
        let field = format!("DRIVABLE_AREA.{name}");
        vertices = vertices.saturating_add(s.polygon.as_ref().map_or(4, Vec::len));
        ck.total(
            &field,
            vertices,
            "drivable vertices",
            MAX_DRIVABLE_VERTICES,
            "MAX_DRIVABLE_VERTICES",
        )?;
        let shape = match (s.min, s.max, &s.polygon) {
            (Some(min), Some(max), None) => {
                let min_m = ck.point(&format!("{field}.min"), min)?;
                let max_m = ck.point(&format!("{field}.max"), max)?;
                if !(min_m.x < max_m.x && min_m.y < max_m.y) {
                    return Err(ck.invalid(&field, "`min` must be below `max` on both axes"));
                }
                DrivableShape::Rect(Aabb { min_m, max_m })
            }
            (None, None, Some(poly)) => {
                let v = ck.points(&format!("{field}.polygon"), poly)?;
                if v.len() < 3 {
                    return Err(ck.invalid(format!("{field}.polygon"), format!("{} vertices, need 3", v.len())));
                }
                DrivableShape::Polygon(v)
            }
            _ => return Err(ck.invalid(&field, "expected either `min` and `max`, or `polygon`")),
        };
        shapes.push(NamedShape {
            name: name.clone(),
            shape,
        });
    }
    Ok(DrivableArea {
        shapes,
        source: DrivableSource::MapFile,
    })
}

/// The fallback: a rectangle around every lane-graph edge, and a square around every isolated node.
pub(crate) fn corridor(graph: &LaneGraph) -> DrivableArea {
    let h = FALLBACK_CORRIDOR_HALF_WIDTH_M;
    let mut shapes = Vec::new();
    for a in 0..graph.node_count() {
        let Some(pa) = graph.position_m(a) else {
            continue;
        };
        let edges = graph.neighbors(a);
        if edges.is_empty() {
            let b = Aabb {
                min_m: pa - DVec2::splat(h),
                max_m: pa + DVec2::splat(h),
            };
            shapes.push(NamedShape {
                name: format!("node {a}"),
                shape: DrivableShape::Rect(b),
            });
        }
        for e in edges.iter().filter(|e| e.to > a) {
            let Some(pb) = graph.position_m(e.to) else {
                continue;
            };
            let dir = (pb - pa).try_normalize().unwrap_or(DVec2::X);
            let (along, side) = (dir * h, dir.perp() * h);
            let (p0, p1) = (pa - along, pb + along);
            let outline = vec![p0 - side, p1 - side, p1 + side, p0 + side];
            shapes.push(NamedShape {
                name: format!("edge {a}-{}", e.to),
                shape: DrivableShape::Polygon(outline),
            });
        }
    }
    DrivableArea {
        shapes,
        source: DrivableSource::LaneGraphCorridor,
    }
}
