//! Validation helpers: turn raw numbers into checked values, or an [`Error::InvalidMap`] naming the field path.

use std::path::Path;

use glam::DVec2;

use crate::{Error, Result};

/// Largest accepted `rows`, `cols` or `nums`, so that a typo cannot make the loader allocate without bound.
pub(crate) const MAX_COUNT: usize = 100_000;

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

    /// A point with finite coordinates.
    pub fn point(&self, field: &str, p: [f64; 2]) -> Result<DVec2> {
        let [x, y] = p;
        Ok(DVec2::new(
            self.finite(&format!("{field}[0]"), x)?,
            self.finite(&format!("{field}[1]"), y)?,
        ))
    }

    /// A list of points with finite coordinates.
    pub fn points(&self, field: &str, ps: &[[f64; 2]]) -> Result<Vec<DVec2>> {
        ps.iter()
            .enumerate()
            .map(|(i, p)| self.point(&format!("{field}[{i}]"), *p))
            .collect()
    }

    /// Exactly four finite corners.
    pub fn corners4(&self, field: &str, ps: &[[f64; 2]]) -> Result<[DVec2; 4]> {
        let pts = self.points(field, ps)?;
        <[DVec2; 4]>::try_from(pts)
            .map_err(|v| self.invalid(field, format!("expected 4 corners [TL, TR, BR, BL], found {}", v.len())))
    }

    /// A count in `1..=MAX_COUNT`.
    pub fn count(&self, field: &str, n: i64) -> Result<usize> {
        match usize::try_from(n) {
            Ok(n) if (1..=MAX_COUNT).contains(&n) => Ok(n),
            _ => Err(self.invalid(field, format!("{n} is not in 1..={MAX_COUNT}"))),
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
