//! The crate's one error type.

/// A `Result` whose error is this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What can go wrong while predicting a frame.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The intent model failed on an agent.
    #[error("intent prediction for instance {instance}: {source}")]
    Intent {
        /// The instance.
        instance: String,
        /// The cause.
        source: Box<intent::Error>,
    },
    /// The trajectory model failed on an agent.
    #[error("trajectory prediction for instance {instance}: {source}")]
    Trajectory {
        /// The instance.
        instance: String,
        /// The cause.
        source: Box<trajectory::Error>,
    },
    /// A scene query failed (unknown frame, dangling token).
    #[error(transparent)]
    Data(#[from] dlp_data::Error),
    /// Finding an agent's intent candidates failed.
    #[error(transparent)]
    Raster(#[from] raster::Error),
    /// The EKF intent baseline failed.
    #[error(transparent)]
    Physics(#[from] physics::PhysicsError),
    /// A metric could not be computed (scoring a replay).
    #[error(transparent)]
    Metrics(#[from] metrics::MetricsError),
    /// A configuration field holds an unusable value.
    #[error("realtime config field `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
}
