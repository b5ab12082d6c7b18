//! The parking-lot map: spots, waypoints, lane graph, entrance and drivable area, read from a `parking_map.yml`-style
//! file.
//!
//! All positions are in the dataset's local frame: metres, x to the right (0..140 for DLP), y up (0..80), origin at
//! the bottom-left corner of `base_map.png`. Angles are radians counter-clockwise from +x.
//!
//! The DLP lot lives in exactly one file, `fixtures/maps/dlp.yml` (built in as [`Lot::dlp`]); no code retypes its
//! numbers. The same parser reads the official toolkit's `parking_map.yml`, which lacks our extra keys: then the
//! entrance is [`TOOLKIT_ENTRANCE_AREA`], the lane links are automatic ([`AUTO_LINK_RADIUS_M`]) and the drivable
//! area is a corridor around the lane graph ([`FALLBACK_CORRIDOR_HALF_WIDTH_M`]).
//!
//! ```
//! use dlp_data::lot::Lot;
//! use glam::DVec2;
//!
//! let lot = Lot::dlp();
//! assert_eq!(lot.spots().len(), 364);
//! let spot = lot.spot(100).expect("DLP has 364 spots");
//! let route = lot.lane_graph().route(DVec2::new(14.38, 76.21), spot.center()).expect("the graph is connected");
//! assert!(route.length_m > 0.0);
//! ```

mod budget;
mod check;
mod drivable;
mod geom;
mod lane_graph;
mod raw;
mod spots;
mod waypoints;

use std::io::Read;
use std::path::{Path, PathBuf};

use glam::DVec2;

pub use check::{
    MAX_DRIVABLE_VERTICES, MAX_LANE_LINKS, MAX_LOT_FILE_BYTES, MAX_LOT_YAML_VALUES, MAX_SPOTS, MAX_WAYPOINTS,
    MAX_WAYPOINTS_PER_SEGMENT,
};
pub use drivable::{DrivableArea, DrivableShape, DrivableSource, NamedShape, FALLBACK_CORRIDOR_HALF_WIDTH_M};
pub use geom::Aabb;
pub use lane_graph::{Edge, Frontier, LaneGraph, Links, Route, AUTO_LINK_RADIUS_M};
pub use spots::{ParkingArea, Spot, SubArea};
pub use waypoints::{Segment, Waypoint};

use crate::{Error, Result};
use check::Check;

/// The entrance box the official toolkit hard-codes in `dataset.py` (`ENTRANCE_AREA`, min (5, 70), max (25, 80),
/// metres); it is not in its `parking_map.yml`. Used only when a lot file has no `ENTRANCE_AREA` key.
pub const TOOLKIT_ENTRANCE_AREA: Aabb = Aabb {
    min_m: DVec2::new(5.0, 70.0),
    max_m: DVec2::new(25.0, 80.0),
};

/// The text of the project's DLP map file.
const DLP_YML: &str = include_str!("../../../../fixtures/maps/dlp.yml");

/// The DLP map file's path relative to the workspace root, used to name it in errors.
pub const DLP_MAP_PATH: &str = "fixtures/maps/dlp.yml";

/// A validated parking-lot map.
#[derive(Debug, Clone, PartialEq)]
pub struct Lot {
    map_size_m: DVec2,
    areas: Vec<ParkingArea>,
    spots: Vec<Spot>,
    segments: Vec<Segment>,
    waypoints: Vec<Waypoint>,
    entrance: Aabb,
    drivable: DrivableArea,
    lane_graph: LaneGraph,
}

impl Lot {
    /// The DLP lot, from the built-in copy of `fixtures/maps/dlp.yml`.
    #[allow(clippy::expect_used)]
    pub fn dlp() -> Lot {
        // The built-in file is a compile-time constant; a test guarantees that it parses.
        Lot::from_yaml_str(DLP_YML, Path::new(DLP_MAP_PATH)).expect("the built-in fixtures/maps/dlp.yml is valid")
    }

    /// Reads and validates the lot file at `path`. Errors name the file. At most [`MAX_LOT_FILE_BYTES`] (and one
    /// more, to tell a file that is too large) are read.
    pub fn load(path: impl AsRef<Path>) -> Result<Lot> {
        let path = path.as_ref();
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_LOT_FILE_BYTES as u64 + 1).read_to_end(&mut bytes))
            .map_err(|e| Error::io(e, path))?;
        if bytes.len() > MAX_LOT_FILE_BYTES {
            return Err(too_large(path));
        }
        let text = String::from_utf8(bytes)
            .map_err(|e| Error::io(std::io::Error::new(std::io::ErrorKind::InvalidData, e), path))?;
        Lot::from_yaml_str(&text, path)
    }

    /// Parses and validates lot-file text; `path` only names the file in errors. Syntax and type errors are
    /// [`Error::Yaml`] (with the parser's field path, line and column); so are a text over [`MAX_LOT_FILE_BYTES`]
    /// and one that holds more than [`MAX_LOT_YAML_VALUES`] values once its aliases are expanded, or values nested
    /// deeper than the parser's limit (128). Bad values (NaN or infinite numbers, coordinates beyond
    /// ±[`crate::MAX_ABS_COORD_M`], zero rows, columns or points, counts over [`MAX_SPOTS`],
    /// [`MAX_WAYPOINTS_PER_SEGMENT`], [`MAX_WAYPOINTS`], [`MAX_LANE_LINKS`] or [`MAX_DRIVABLE_VERTICES`], wrong
    /// corner counts, duplicate or unknown names) are [`Error::InvalidMap`] with the field path, e.g.
    /// `PARKING_AREAS.B.areas[0].shape`, and a reason naming the limit. Unknown extra keys are ignored.
    pub fn from_yaml_str(text: &str, path: &Path) -> Result<Lot> {
        if text.len() > MAX_LOT_FILE_BYTES {
            return Err(too_large(path));
        }
        let de = serde_yaml::Deserializer::from_str(text);
        let raw: raw::RawLot =
            budget::deserialize_bounded(de, MAX_LOT_YAML_VALUES, "MAX_LOT_YAML_VALUES").map_err(|e| Error::Yaml {
                message: e.to_string(),
                path: PathBuf::from(path),
            })?;
        let ck = Check { path };
        let map_size_m = DVec2::new(
            ck.coord("MAP_SIZE.x", raw.map_size.x)?,
            ck.coord("MAP_SIZE.y", raw.map_size.y)?,
        );
        if map_size_m.x <= 0.0 || map_size_m.y <= 0.0 {
            return Err(ck.invalid("MAP_SIZE", "the size must be positive"));
        }
        let (areas, spots) = spots::build(ck, &raw.parking_areas)?;
        let (segments, waypoints) = waypoints::build(ck, &raw.waypoints)?;
        let entrance = match &raw.entrance_area {
            Some(b) => {
                let min_m = ck.point("ENTRANCE_AREA.min", b.min)?;
                let max_m = ck.point("ENTRANCE_AREA.max", b.max)?;
                if !(min_m.x < max_m.x && min_m.y < max_m.y) {
                    return Err(ck.invalid("ENTRANCE_AREA", "`min` must be below `max` on both axes"));
                }
                Aabb { min_m, max_m }
            }
            None => TOOLKIT_ENTRANCE_AREA,
        };
        let lane_graph = lane_graph::build(ck, &segments, &waypoints, raw.lane_links.as_deref())?;
        let drivable = match &raw.drivable_area {
            Some(d) => drivable::from_raw(ck, d)?,
            None => drivable::corridor(&lane_graph),
        };
        Ok(Lot {
            map_size_m,
            areas,
            spots,
            segments,
            waypoints,
            entrance,
            drivable,
            lane_graph,
        })
    }

    /// `MAP_SIZE` as (x, y), metres (140 × 80 for DLP).
    pub fn map_size_m(&self) -> DVec2 {
        self.map_size_m
    }

    /// The parking areas in file order (which fixes spot numbering).
    pub fn parking_areas(&self) -> &[ParkingArea] {
        &self.areas
    }

    /// All spots, ordered by id (`spots()[k].id == k + 1`).
    pub fn spots(&self) -> &[Spot] {
        &self.spots
    }

    /// The spot with 1-based `id`, if any.
    pub fn spot(&self, id: u32) -> Option<&Spot> {
        let k = usize::try_from(id.checked_sub(1)?).ok()?;
        self.spots.get(k)
    }

    /// True when `p` (metres) is strictly inside the bounding box of any parking area's `bounds`, as the toolkit's
    /// `Dataset._inside_parking_area`.
    pub fn inside_parking_area(&self, p: DVec2) -> bool {
        self.areas.iter().any(|a| a.bbox.contains_strict(p))
    }

    /// The entrance box: the file's `ENTRANCE_AREA`, or [`TOOLKIT_ENTRANCE_AREA`] when it has none.
    pub fn entrance_area(&self) -> Aabb {
        self.entrance
    }

    /// True when `p` (metres) is strictly inside the entrance box on both axes (the toolkit's gate test, without
    /// its heading condition).
    pub fn inside_entrance(&self, p: DVec2) -> bool {
        self.entrance.contains_strict(p)
    }

    /// The waypoint segments in file order.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// The segment named `name`, if any.
    pub fn segment(&self, name: &str) -> Option<&Segment> {
        self.segments.iter().find(|s| s.name == name)
    }

    /// The waypoints of the segment named `name`, from its start to its end.
    pub fn segment_waypoints(&self, name: &str) -> Option<&[Waypoint]> {
        self.waypoints.get(self.segment(name)?.indices.clone())
    }

    /// All waypoints, segment after segment in file order (`waypoints()[k].index == k`).
    pub fn waypoints(&self) -> &[Waypoint] {
        &self.waypoints
    }

    /// The lane graph over the waypoints.
    pub fn lane_graph(&self) -> &LaneGraph {
        &self.lane_graph
    }

    /// The drivable area (shapes for a rasterizer, and where they came from).
    pub fn drivable_area(&self) -> &DrivableArea {
        &self.drivable
    }

    /// True when `p` (metres) is inside or on the border of a drivable shape.
    pub fn is_drivable(&self, p: DVec2) -> bool {
        self.drivable.contains(p)
    }
}

/// The [`Error::Yaml`] of a file over [`MAX_LOT_FILE_BYTES`].
fn too_large(path: &Path) -> Error {
    Error::Yaml {
        message: format!("the file is larger than the limit MAX_LOT_FILE_BYTES = {MAX_LOT_FILE_BYTES} bytes"),
        path: PathBuf::from(path),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_map_parses() {
        let lot = Lot::from_yaml_str(DLP_YML, Path::new(DLP_MAP_PATH));
        assert!(lot.is_ok(), "{:?}", lot.err());
    }
}
