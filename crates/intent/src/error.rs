//! The intent crate's typed errors.

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration field holds an unusable value.
    #[error("intent config field `{field}`: {reason}")]
    InvalidConfig {
        /// The field name (as in the serde schema).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// An unknown preset name.
    #[error("unknown intent preset `{name}` (known: {known})")]
    UnknownPreset {
        /// The name given.
        name: String,
        /// The known names, comma-separated.
        known: String,
    },
    /// An input tensor or slice has the wrong shape.
    #[error("{what}: expected shape {expected}, got {got}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// The expected shape.
        expected: String,
        /// The shape given.
        got: String,
    },
    /// A scene or lot query failed.
    #[error(transparent)]
    Data(#[from] dlp_data::Error),
    /// Rendering failed.
    #[error(transparent)]
    Raster(#[from] raster::Error),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A run folder (config, checkpoint, log) could not be read or written.
    #[error(transparent)]
    Run(#[from] training::run_dir::RunDirError),
    /// A weight file could not be read.
    #[error(transparent)]
    Checkpoint(#[from] training::checkpoint::CheckpointError),
    /// The physics baseline failed.
    #[error(transparent)]
    Physics(#[from] physics::PhysicsError),
    /// A metric could not be computed.
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
    /// The physics baseline failed on one group.
    #[error("EKF baseline of instance {instance} (frame {frame_index}) of scene {scene}: {reason}")]
    Baseline {
        /// The instance token.
        instance: String,
        /// Its frame index.
        frame_index: usize,
        /// The scene file.
        scene: String,
        /// What failed.
        reason: String,
    },
    /// The data hold nothing to train or evaluate on.
    #[error("{what}")]
    NoData {
        /// What is missing, and where.
        what: String,
    },
    /// An error about a file's contents.
    #[error("{path}: {source}")]
    InFile {
        /// The file.
        path: String,
        /// The error.
        source: Box<Error>,
    },
    /// An instance is not a vehicle the model predicts for.
    #[error("instance {instance}: {reason}")]
    NotPredictable {
        /// The instance token (40 hex).
        instance: String,
        /// Why.
        reason: String,
    },
}

/// This crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
