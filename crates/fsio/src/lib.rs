//! The workspace's one atomic file write, used by every crate that writes a file (DLP scenes and caches in
//! `dlp-data`, checkpoints, run configs and logs in `training`, every output of `xtask`): a temporary file beside
//! the target is written through a buffer and `fsync`ed, renamed over the target, then the folder is `fsync`ed so
//! that the rename itself survives a crash. On any error the temporary file is removed, so an interrupted or failed
//! write (a kill, a full disk) leaves the previous file or the new one, never a truncated file or a stray `.tmp`.
//!
//! ```
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("out/result.json");
//! fsio::write_atomic(&path, b"{}").map_err(|(_, e)| e)?;
//! fsio::write_atomic_with(&path, |w| w.write_all(b"[]")).map_err(|(_, e)| e)?;
//! assert_eq!(std::fs::read(&path)?, b"[]");
//! # Ok::<(), std::io::Error>(())
//! ```

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// What failed, and the path it concerns (the target, or its folder).
pub type Error = (PathBuf, std::io::Error);

/// Writes `bytes` to `path` atomically (see the crate docs), creating the parent folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Error> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes `path` atomically with what `write` writes (through a 1 MiB buffer), creating the parent folder; an
/// error of `write` itself fails the write like any other.
pub fn write_atomic_with(path: &Path, write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<(), Error> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    if let Some(dir) = dir {
        fs::create_dir_all(dir).map_err(|e| (dir.to_path_buf(), e))?;
    }
    let tmp = temp_path(path);
    let result = (|| {
        let mut w = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = fs::remove_file(&tmp);
        return Err((path.to_path_buf(), e));
    }
    if let Some(dir) = dir {
        sync_dir(dir).map_err(|e| (dir.to_path_buf(), e))?;
    }
    Ok(())
}

/// `fsync` of a folder (makes a rename inside it durable). A no-op where folders cannot be opened as files.
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        File::open(dir)?.sync_all()
    }
    #[cfg(not(unix))]
    {
        let _ = dir;
        Ok(())
    }
}

/// `<name>.tmp<pid>` beside `path`.
fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<std::ffi::OsString> {
        let mut v: Vec<_> = fs::read_dir(dir)
            .expect("list")
            .map(|e| e.expect("entry").file_name())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn writes_replaces_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("sub/out.json");
        write_atomic(&path, b"one").expect("write");
        write_atomic(&path, b"two").expect("rewrite");
        assert_eq!(fs::read(&path).expect("read"), b"two");
        assert_eq!(
            names(&dir.path().join("sub")),
            vec![std::ffi::OsString::from("out.json")]
        );
    }

    #[test]
    fn a_failed_write_names_the_path_and_removes_its_temporary_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        // The target is an existing folder: the rename fails after the temporary file was written.
        let target = dir.path().join("taken");
        fs::create_dir(&target).expect("mkdir");
        fs::write(target.join("x"), b"x").expect("fill");
        let (p, _) = write_atomic(&target, b"data").expect_err("rename onto a non-empty folder");
        assert_eq!(p, target);
        assert_eq!(names(dir.path()), vec![std::ffi::OsString::from("taken")]);
    }

    #[test]
    fn a_failing_writer_keeps_the_old_file_and_removes_the_temporary_one() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("scene.json");
        write_atomic(&path, b"old").expect("write");
        let err = write_atomic_with(&path, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        })
        .expect_err("the writer failed");
        assert_eq!((err.0, err.1.to_string()), (path.clone(), "disk full".to_string()));
        assert_eq!(fs::read(&path).expect("read"), b"old");
        assert_eq!(names(dir.path()), vec![std::ffi::OsString::from("scene.json")]);
    }
}
