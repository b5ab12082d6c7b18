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
