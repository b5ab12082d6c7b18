//! Validation helpers: turn raw numbers into checked values, or an [`Error::InvalidMap`] naming the field path;
//! and the size limits of a lot file, checked while it is loaded.
//!
//! The limits keep the loader's time and memory (and the rasterizer's pixel arithmetic) bounded on hostile or
//! corrupt files; each is far above what a real lot needs (the DLP lot: 7.7 kB, 364 spots, 40 segments of at
//! most 27 points, 333 waypoints, 52 lane links, coordinates within 0–140 m).

use std::path::Path;

use glam::DVec2;

use crate::{Error, Result, MAX_ABS_COORD_M};

/// Largest accepted lot file, bytes (1 MiB), checked before parsing: it bounds the parser's event list.
pub const MAX_LOT_FILE_BYTES: usize = 1 << 20;

/// Largest number of YAML values (scalars, sequences and mappings, counted after aliases are expanded) that the
/// loader reads from a lot file, so that anchors and aliases (`&a` / `*a`, which the parser expands by replaying
/// the anchored values) cannot turn a small file into unbounded work (a "billion laughs" file). A file within
/// [`MAX_LOT_FILE_BYTES`] and without aliases holds fewer values than this.
pub const MAX_LOT_YAML_VALUES: usize = 1_000_000;

/// Largest number of spots in a lot (the sum of `rows × cols` over all sub-areas); `rows` and `cols` are each at
/// most this too.
pub const MAX_SPOTS: usize = 100_000;

/// Largest `nums` of one waypoint segment.
pub const MAX_WAYPOINTS_PER_SEGMENT: usize = 1_000;

/// Largest number of waypoints in a lot (the sum of `nums`; so also the largest number of segments). Linking
/// segments costs at most about `MAX_WAYPOINTS²` point-pair distances.
pub const MAX_WAYPOINTS: usize = 10_000;

/// Largest number of `LANE_LINKS` entries.
pub const MAX_LANE_LINKS: usize = 10_000;

/// Largest number of `DRIVABLE_AREA` vertices in a lot (a rectangle counts 4).
pub const MAX_DRIVABLE_VERTICES: usize = 100_000;

/// The file being validated; every error it makes names that file.
#[derive(Clone, Copy)]
pub(crate) struct Check<'a> {
    pub path: &'a Path,
}

impl Check<'_> {
    /// An [`Error::InvalidMap`] for `field`.
    pub fn invalid(&self, field: impl Into<String>, reason: impl Into<String>) -> Error {
        Error::InvalidMap {
            field: field.into(),
            reason: reason.into(),
            path: self.path.to_path_buf(),
        }
    }

    /// A finite number.
    pub fn finite(&self, field: &str, v: f64) -> Result<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.invalid(field, format!("{v} is not a finite number")))
        }
    }

    /// A finite coordinate within ±[`MAX_ABS_COORD_M`].
    pub fn coord(&self, field: &str, v: f64) -> Result<f64> {
        let v = self.finite(field, v)?;
        if v.abs() > MAX_ABS_COORD_M {
            Err(self.invalid(
                field,
                format!("{v} m is beyond the limit MAX_ABS_COORD_M = ±{MAX_ABS_COORD_M} m"),
            ))
        } else {
            Ok(v)
        }
    }

    /// A point whose coordinates pass [`Check::coord`].
    pub fn point(&self, field: &str, p: [f64; 2]) -> Result<DVec2> {
        let [x, y] = p;
        Ok(DVec2::new(
            self.coord(&format!("{field}[0]"), x)?,
            self.coord(&format!("{field}[1]"), y)?,
        ))
    }

    /// A list of points whose coordinates pass [`Check::coord`].
    pub fn points(&self, field: &str, ps: &[[f64; 2]]) -> Result<Vec<DVec2>> {
        ps.iter()
            .enumerate()
            .map(|(i, p)| self.point(&format!("{field}[{i}]"), *p))
            .collect()
    }

    /// Exactly four corners whose coordinates pass [`Check::coord`].
    pub fn corners4(&self, field: &str, ps: &[[f64; 2]]) -> Result<[DVec2; 4]> {
        let pts = self.points(field, ps)?;
        <[DVec2; 4]>::try_from(pts)
            .map_err(|v| self.invalid(field, format!("expected 4 corners [TL, TR, BR, BL], found {}", v.len())))
    }

    /// A count in `1..=max`, where `max` is the limit called `limit`.
    pub fn count(&self, field: &str, n: i64, max: usize, limit: &str) -> Result<usize> {
        match usize::try_from(n) {
            Ok(n) if (1..=max).contains(&n) => Ok(n),
            _ => Err(self.invalid(field, format!("{n} is not in 1..={max} (limit {limit})"))),
        }
    }

    /// Fails when a running `total` of `what` exceeds `max`, the limit called `limit`.
    pub fn total(&self, field: &str, total: usize, what: &str, max: usize, limit: &str) -> Result<()> {
        if total > max {
            Err(self.invalid(
                field,
                format!("brings the lot to {total} {what}, more than the limit {limit} = {max}"),
            ))
        } else {
            Ok(())
        }
    }

    /// Fails when `names` holds a name twice (`what` is the mapping's field path).
    pub fn unique<'n>(&self, what: &str, names: impl IntoIterator<Item = &'n str>) -> Result<()> {
        let mut seen = std::collections::BTreeSet::new();
        for name in names {
            if !seen.insert(name) {
                return Err(self.invalid(format!("{what}.{name}"), "duplicate key"));
            }
        }
        Ok(())
    }
}
