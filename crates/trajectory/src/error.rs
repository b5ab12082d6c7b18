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
    /// Rendering a history image failed.
    #[error(transparent)]
    Raster(#[from] raster::Error),
    /// A scene query failed.
    #[error(transparent)]
    Data(#[from] dlp_data::Error),
}

/// An [`Error::Shape`] for `what`.
pub(crate) fn shape_error(what: &'static str, expected: impl Into<String>, got: &[usize]) -> Error {
    Error::Shape {
        what,
        expected: expected.into(),
        got: got.to_vec(),
    }
}
