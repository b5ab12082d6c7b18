//! The five files of a scene, named from a prefix such as `data/DJI_0012`, and the scenes of a folder
//! ([`scene_names`]).

use std::collections::BTreeSet;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// Suffix of the file that makes `{NAME}` a scene of its folder.
const SCENE_SUFFIX: &str = "_scene.json";
/// Suffixes of the four other files every scene has, in the order [`Error::IncompleteScene`] lists them.
const SIBLING_SUFFIXES: [&str; 4] = ["_agents.json", "_frames.json", "_instances.json", "_obstacles.json"];

/// The suffixes of a scene's five DLP files, `_scene.json` first.
pub const SUFFIXES: [&str; 5] = [
    SCENE_SUFFIX,
    "_frames.json",
    "_agents.json",
    "_instances.json",
    "_obstacles.json",
];

/// A SHA-1 (40 hex digits) of the scenes of `dir`: each scene's name and the bytes of its five files, scenes in
/// [`scene_names`] order. Two folders have the same fingerprint when they hold the same scenes under the same
/// names, whatever the files' times; other files in the folder do not count. It reads every byte (a folder of
/// the real DLP data, about 8 GB, takes a while).
///
/// # Errors
///
/// Those of [`scene_names`], and [`Error::Io`] naming a file that cannot be read.
pub fn folder_fingerprint(dir: &Path) -> Result<String> {
    use sha1::{Digest, Sha1};
    use std::io::Read;
    let mut hash = Sha1::new();
    let mut buf = vec![0u8; 1 << 16];
    for name in scene_names(dir)? {
        for suffix in SUFFIXES {
            let path = dir.join(format!("{name}{suffix}"));
            let mut file = std::fs::File::open(&path).map_err(|e| Error::io(e, &path))?;
            let len = file.metadata().map_err(|e| Error::io(e, &path))?.len();
            hash.update(format!("{name}{suffix}:{len}:").as_bytes());
            loop {
                let n = file.read(&mut buf).map_err(|e| Error::io(e, &path))?;
                if n == 0 {
                    break;
                }
                hash.update(&buf[..n]);
            }
        }
    }
    Ok(hash.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// What identifies scene `name` of `dir` across folders, 40 hex digits: a SHA-1 of its `_scene.json`,
/// `_agents.json` and `_obstacles.json` bytes and of the lengths of its `_frames.json` and `_instances.json`
/// (reading the large two whole would cost seconds a scene on the real data). Generated scenes of two seeds share
/// names and scene tokens but not identities; a copy of a scene under another name keeps its identity.
///
/// # Errors
///
/// [`Error::Io`] naming a file that cannot be read.
pub fn scene_identity(dir: &Path, name: &str) -> Result<String> {
    use sha1::{Digest, Sha1};
    let mut hash = Sha1::new();
    for suffix in SUFFIXES {
        let path = dir.join(format!("{name}{suffix}"));
        if matches!(suffix, "_frames.json" | "_instances.json") {
            let len = std::fs::metadata(&path).map_err(|e| Error::io(e, &path))?.len();
            hash.update(format!("{suffix}:{len};").as_bytes());
        } else {
            let bytes = std::fs::read(&path).map_err(|e| Error::io(e, &path))?;
            hash.update(format!("{suffix}:{};", bytes.len()).as_bytes());
            hash.update(&bytes);
        }
    }
    Ok(hash.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// Paths of one scene's five DLP files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScenePaths {
    /// `{prefix}_scene.json`.
    pub scene: PathBuf,
    /// `{prefix}_frames.json`.
    pub frames: PathBuf,
    /// `{prefix}_agents.json`.
    pub agents: PathBuf,
    /// `{prefix}_instances.json`.
    pub instances: PathBuf,
    /// `{prefix}_obstacles.json`.
    pub obstacles: PathBuf,
}

impl ScenePaths {
    /// The files of `prefix` (e.g. `data/DJI_0012` → `data/DJI_0012_scene.json`, ...), as `Dataset.load` reads them.
    pub fn from_prefix(prefix: impl AsRef<Path>) -> Self {
        let p = prefix.as_ref().as_os_str();
        let with = |suffix: &str| {
            let mut s = p.to_os_string();
            s.push(suffix);
            PathBuf::from(s)
        };
        ScenePaths {
            scene: with(SCENE_SUFFIX),
            frames: with("_frames.json"),
            agents: with("_agents.json"),
            instances: with("_instances.json"),
            obstacles: with("_obstacles.json"),
        }
    }

    /// The five paths, in the order scene, frames, agents, instances, obstacles.
    pub fn all(&self) -> [&Path; 5] {
        [
            &self.scene,
            &self.frames,
            &self.agents,
            &self.instances,
            &self.obstacles,
        ]
    }

    /// The scene's name: the file name of its prefix (`data/DJI_0012_scene.json` → `DJI_0012`), read from
    /// [`ScenePaths::scene`] without its `_scene.json` suffix (the whole file name if it lacks the suffix, `""` if it
    /// has none); non-UTF-8 bytes are replaced by U+FFFD.
    pub(crate) fn scene_name(&self) -> String {
        let Some(file) = self.scene.file_name() else {
            return String::new();
        };
        let file = file.to_string_lossy();
        file.strip_suffix(SCENE_SUFFIX).unwrap_or(&file).to_owned()
    }
}

/// The scenes of `dir`: every `NAME` with an entry `NAME_scene.json` directly in `dir` (not in sub-folders), sorted
/// by name (byte order), so `dir.join(name)` is the prefix to load. This is the crate's one listing rule;
/// [`crate::Dataset::load_dir`] loads what it returns.
///
/// # Errors
///
/// - [`Error::Io`] naming `dir` if it cannot be listed, or naming the file if a `…_scene.json` name is not UTF-8
///   (such a scene could not be named as a `String`; it is reported rather than skipped).
/// - [`Error::NoScenes`] if `dir` holds no `…_scene.json` file.
/// - [`Error::IncompleteScene`] for the first scene (by name) that lacks any of its four other files
///   (`_agents.json`, `_frames.json`, `_instances.json`, `_obstacles.json`), listing all it lacks.
pub fn scene_names(dir: &Path) -> Result<Vec<String>> {
    let mut files = BTreeSet::<OsString>::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(e, dir))? {
        files.insert(entry.map_err(|e| Error::io(e, dir))?.file_name());
    }
    let mut names = Vec::new();
    for file in &files {
        if !file.as_encoded_bytes().ends_with(SCENE_SUFFIX.as_bytes()) {
            continue;
        }
        let Some(name) = file.to_str().and_then(|f| f.strip_suffix(SCENE_SUFFIX)) else {
            let invalid = std::io::Error::new(std::io::ErrorKind::InvalidData, "scene file name is not UTF-8");
            return Err(Error::io(invalid, dir.join(file)));
        };
        names.push(name.to_owned());
    }
    if names.is_empty() {
        return Err(Error::NoScenes { dir: dir.to_path_buf() });
    }
    // `files` iterates in byte order of the whole file name; sort by the names themselves (`A_scene.json` follows
    // `A_B_scene.json` in file order, but `A` precedes `A_B`).
    names.sort_unstable();
    for name in &names {
        check_siblings(dir, name, |file| files.contains(std::ffi::OsStr::new(file)))?;
    }
    Ok(names)
}

/// [`Error::IncompleteScene`] unless the four sibling files of scene `name` exist (`exists` is asked with the file
/// names, e.g. `DJI_0012_frames.json`).
pub(crate) fn check_siblings(dir: &Path, name: &str, exists: impl Fn(&str) -> bool) -> Result<()> {
    let missing: Vec<String> = SIBLING_SUFFIXES
        .iter()
        .map(|suffix| format!("{name}{suffix}"))
        .filter(|file| !exists(file))
        .collect();
    if missing.is_empty() {
        Ok(())
    } else {
        Err(Error::IncompleteScene {
            scene: name.to_owned(),
            missing,
            dir: dir.to_path_buf(),
        })
    }
}

/// Whether scene `name` is in `dir`: a plain file name (no separator, not `.`/`..`) whose `NAME_scene.json` is an
/// entry there. [`Error::UnknownScene`] if not; [`Error::IncompleteScene`] if it lacks one of its other files.
pub(crate) fn check_named(dir: &Path, name: &str) -> Result<()> {
    let plain = Path::new(name).file_name() == Some(std::ffi::OsStr::new(name));
    // Any directory entry counts, as in the listing of `scene_names`.
    let present = |file: &str| std::fs::symlink_metadata(dir.join(file)).is_ok();
    if !plain || !present(&format!("{name}{SCENE_SUFFIX}")) {
        return Err(Error::UnknownScene {
            name: name.to_owned(),
            dir: dir.to_path_buf(),
        });
    }
    check_siblings(dir, name, present)
}
