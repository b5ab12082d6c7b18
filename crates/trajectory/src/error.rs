//! The crate's one error type.

/// A `Result` whose error is this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the trajectory model, its data and its predictions. Variants carry the offending
/// field, shape or value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration field holds a value the model cannot use.
    #[error("trajectory config field `{field}`: {reason}")]
    InvalidConfig {
        /// The field name (as in the serde schema).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// An input tensor or array has the wrong shape.
    #[error("{what}: expected shape {expected}, got {got:?}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// The expected shape, in words (e.g. `[B, 10, 3]`).
        expected: String,
        /// The shape received.
        got: Vec<usize>,
    },
    /// An input or output holds NaN or an infinity.
    #[error("non-finite values in {what}")]
    NonFinite {
        /// Which tensor or value.
        what: &'static str,
    },
    /// A checkpoint or weight file does not fit the model (missing tensor, wrong shape, unreadable state).
    #[error("checkpoint: {reason}")]
    Checkpoint {
        /// What is wrong.
        reason: String,
    },
    /// The prediction has nothing to work on (no intents, an agent without enough history, ...).
    #[error("cannot predict: {reason}")]
    Input {
        /// Why.
        reason: String,
    },
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// Rendering a history image failed (boxed, as every large source error here: it keeps `Result`s small).
    #[error(transparent)]
    Raster(Box<raster::Error>),
    /// A scene query failed, or a scene folder could not be loaded.
    #[error(transparent)]
    Data(Box<dlp_data::Error>),
    /// A run folder (config, checkpoint, log) could not be read or written.
    #[error(transparent)]
    Run(Box<training::run_dir::RunDirError>),
    /// A weight file could not be read, or records another config.
    #[error(transparent)]
    Weights(Box<training::checkpoint::CheckpointError>),
    /// The physics baseline failed.
    #[error(transparent)]
    Physics(#[from] physics::PhysicsError),
    /// A metric could not be computed.
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
    /// A run config was written by a newer toolkit (its schema is unknown here).
    #[error("run config schema version {found} is newer than this build's {supported}: update the toolkit")]
    SchemaVersion {
        /// The version in the file.
        found: u32,
        /// The newest version this build reads.
        supported: u32,
    },
    /// The runs of an evaluation do not fit together (two of one variant, different grids).
    #[error("runs: {reason}")]
    Runs {
        /// What does not fit.
        reason: String,
    },
    /// The data hold nothing to train or evaluate on.
    #[error("{what}")]
    NoData {
        /// What is missing, and where.
        what: String,
    },
    /// An error about a file's contents.
    #[error("{}: {source}", path.display())]
    InFile {
        /// The file.
        path: std::path::PathBuf,
        /// The error.
        source: Box<Error>,
    },
}

impl From<raster::Error> for Error {
    fn from(e: raster::Error) -> Self {
        Error::Raster(Box::new(e))
    }
}

impl From<dlp_data::Error> for Error {
    fn from(e: dlp_data::Error) -> Self {
        Error::Data(Box::new(e))
    }
}

impl From<training::run_dir::RunDirError> for Error {
    fn from(e: training::run_dir::RunDirError) -> Self {
        Error::Run(Box::new(e))
    }
}

impl From<training::checkpoint::CheckpointError> for Error {
    fn from(e: training::checkpoint::CheckpointError) -> Self {
        Error::Weights(Box::new(e))
    }
}

/// An [`Error::Shape`] for `what`.
pub(crate) fn shape_error(what: &'static str, expected: impl Into<String>, got: &[usize]) -> Error {
    Error::Shape {
        what,
        expected: expected.into(),
        got: got.to_vec(),
    }
}
