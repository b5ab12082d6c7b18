//! The crate's one error type. Every variant names the file it came from (last field) and, where there is one, the
//! token or field at fault, so that a user can find the bad record in a multi-gigabyte file.

use std::path::PathBuf;

/// A `Result` whose error is this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong while reading, validating, caching or writing DLP data and lot maps.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The underlying I/O error.
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// The JSON is malformed, truncated or has a value of the wrong type. `at` is the record token and field path
    /// (for example `4f3c…a1.coords[1]`) where it could be located, else the parser's line and column.
    #[error("{path}: malformed JSON at {at}: {message}")]
    Json {
        /// Where in the document: record token and field path, or line/column.
        at: String,
        /// The parser's message.
        message: String,
        /// The file.
        path: PathBuf,
    },
    /// A field parsed but holds an invalid value (NaN, a negative size or speed, a token that is not 40 hex digits...).
    #[error("{path}: record {token}: field `{field}`: {reason}")]
    InvalidField {
        /// The record's token (or key).
        token: String,
        /// The field name.
        field: String,
        /// What is wrong with it.
        reason: String,
        /// The file.
        path: PathBuf,
    },
    /// Two records of one keyed file share a token (a key listed twice, such as a frame repeated in
    /// `_frames.json`).
    #[error("{path}: record {token}: field `{field}`: two records have this token")]
    DuplicateToken {
        /// The repeated token.
        token: String,
        /// The key's field name: `frame_token`, `agent_token`, `instance_token` or `obstacle_token`.
        field: &'static str,
        /// The file.
        path: PathBuf,
    },
    /// A key of a keyed file differs from the token stored in its record.
    #[error("{path}: key {key} holds a record whose token is {token}")]
    KeyMismatch {
        /// The JSON key.
        key: String,
        /// The token inside the record.
        token: String,
        /// The file.
        path: PathBuf,
    },
    /// A link points to a record that does not exist.
    #[error("{path}: record {token}: field `{field}` points to unknown {target_kind} {target}")]
    DanglingToken {
        /// The record holding the link.
        token: String,
        /// The link field.
        field: String,
        /// What kind of record it should point to (`frame`, `agent`, ...).
        target_kind: &'static str,
        /// The missing token.
        target: String,
        /// The file holding the record.
        path: PathBuf,
    },
    /// Frames are not a single chain with strictly increasing timestamps.
    #[error("{path}: frame {token}: {reason}")]
    FrameOrder {
        /// The frame where the order breaks.
        token: String,
        /// What is wrong.
        reason: String,
        /// The frames file.
        path: PathBuf,
    },
    /// The lot file is not valid YAML, or not of the `parking_map.yml` shape.
    #[error("{path}: {message}")]
    Yaml {
        /// The parser's message, with line and column.
        message: String,
        /// The lot file.
        path: PathBuf,
    },
    /// The lot file parsed but a field is invalid (an area with 0 rows, a waypoint segment with 0 points, ...).
    #[error("{path}: `{field}`: {reason}")]
    InvalidMap {
        /// The field path, e.g. `PARKING_AREAS.B.areas[0].shape`.
        field: String,
        /// What is wrong.
        reason: String,
        /// The lot file.
        path: PathBuf,
    },
    /// A token asked for through the API does not exist in the dataset.
    #[error("unknown {kind} token {token}")]
    UnknownToken {
        /// `frame`, `agent`, `instance`, `obstacle` or `scene`.
        kind: &'static str,
        /// The token.
        token: String,
    },
    /// No frame lies within the tolerance of the requested time.
    #[error("scene {scene}: no frame within {tol_s} s of t = {time_s} s")]
    NoFrameAtTime {
        /// The scene.
        scene: String,
        /// The requested time in seconds.
        time_s: f64,
        /// The tolerance in seconds.
        tol_s: f64,
    },
    /// A folder holds no scene (no `NAME_scene.json` file); see [`crate::paths::scene_names`].
    #[error("{dir}: no scenes (no `<NAME>_scene.json` files)")]
    NoScenes {
        /// The folder.
        dir: PathBuf,
    },
    /// A scene of a folder (it has `NAME_scene.json`) lacks some of its four other files.
    #[error("{dir}: scene {scene} lacks {}", missing.join(", "))]
    IncompleteScene {
        /// The scene's name (`NAME`).
        scene: String,
        /// The missing file names, e.g. `NAME_frames.json`, in the order agents, frames, instances, obstacles.
        missing: Vec<String>,
        /// The folder.
        dir: PathBuf,
    },
    /// A split manifest (`--split`) is malformed or names scenes it cannot split.
    #[error("split manifest {path}: {reason}")]
    Manifest {
        /// The manifest file (or `the built-in paper split`).
        path: PathBuf,
        /// What is wrong, naming the scene or field.
        reason: String,
    },
    /// A scene asked for by name is not in the folder (no file `NAME_scene.json` there, or `NAME` is not a plain
    /// file name).
    #[error("{dir}: no scene {name} (no {name}_scene.json)")]
    UnknownScene {
        /// The name asked for.
        name: String,
        /// The folder.
        dir: PathBuf,
    },
    /// Two scenes loaded together have the same scene token (copied files, or a scene named twice); neither
    /// replaces the other.
    #[error("scenes {first} and {second} have the same scene token {token}")]
    DuplicateScene {
        /// The shared scene token.
        token: String,
        /// The prefix of the scene that comes first in load order.
        first: PathBuf,
        /// The prefix of the later scene.
        second: PathBuf,
    },
}

impl Error {
    /// Builds an [`Error::Io`] for `path`.
    pub fn io(source: std::io::Error, path: impl Into<PathBuf>) -> Self {
        Error::Io {
            source,
            path: path.into(),
        }
    }
}
