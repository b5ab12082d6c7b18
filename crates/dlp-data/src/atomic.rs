//! Atomic file writes of scene files and caches, through the workspace's one atomic write ([`fsio`]: temporary
//! file, `fsync`, rename, folder `fsync`), with the error as this crate's [`Error::Io`] naming the path.

use std::io::Write;
use std::path::Path;

use crate::{Error, Result};

/// Writes `path` atomically with the bytes `write` produces.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
    fsio::write_atomic_with(path, write).map_err(|(path, e)| Error::io(e, path))
}
