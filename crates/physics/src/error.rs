//! The crate's one error type: every variant carries the offending index, field or value.

/// A `Result` whose error is this crate's [`PhysicsError`].
pub type Result<T, E = PhysicsError> = std::result::Result<T, E>;

/// Everything the filter, the propagation and the intent scores can reject. Nothing here panics on user data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PhysicsError {
    /// An input that needs at least one element has none.
    #[error("{what} is empty")]
    Empty {
        /// What was empty (`"history"`, `"candidates"`, `"groups"`...).
        what: &'static str,
    },
    /// A coordinate, heading, distance or state value is NaN or infinite.
    #[error("{what}[{index}] is not a finite number ({value})")]
    NotFinite {
        /// Which input.
        what: &'static str,
        /// Index of the offending element.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// A configuration field is out of its documented range.
    #[error("config field `{field}` = {value}: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The rule it breaks.
        reason: &'static str,
    },
    /// A time step, temperature or other scalar argument is not finite and positive.
    #[error("{what} must be finite and positive, got {value}")]
    NotPositive {
        /// The argument (`"dt_s"`, `"temperature_m"`).
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// The label of a fitting group does not address one of its candidates.
    #[error("group {group}: label {label} is out of range for {len} candidates")]
    LabelOutOfRange {
        /// Index of the group.
        group: usize,
        /// The label given.
        label: usize,
        /// Number of candidates in the group.
        len: usize,
    },
    /// The filter's innovation covariance became singular or non-finite (for example after a huge time step).
    #[error("numerical failure in the filter: {reason}")]
    Numerical {
        /// What failed.
        reason: &'static str,
    },
}

/// [`PhysicsError::NotPositive`] unless `value` (the argument `what`) is finite and positive.
pub(crate) fn check_positive(what: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PhysicsError::NotPositive { what, value })
    }
}
