//! The crate's one error type: every variant carries the offending index, length or value.

/// A `Result` whose error is this crate's [`MetricsError`].
pub type Result<T, E = MetricsError> = std::result::Result<T, E>;

/// Everything a metric can reject. Metrics never panic on user data; they return one of these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    /// A group, trajectory or mode set has no elements.
    #[error("{what} is empty")]
    Empty {
        /// What was empty (for example `"scores"`).
        what: &'static str,
    },
    /// A value is NaN (or, where stated, infinite).
    #[error("{what}[{index}] is not a finite number ({value})")]
    NotFinite {
        /// Which input (for example `"scores"`, `"prediction"`).
        what: &'static str,
        /// Index of the offending element (for trajectories: the step).
        index: usize,
        /// The value found.
        value: f64,
    },
    /// The label index does not address a candidate.
    #[error("label {label} is out of range for {len} candidates")]
    LabelOutOfRange {
        /// The label given.
        label: usize,
        /// Number of candidates.
        len: usize,
    },
    /// Two inputs that must have the same length do not.
    #[error("{what}: expected length {expected}, got {got}")]
    LengthMismatch {
        /// Which input (for example `"prediction vs ground truth"`).
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length found.
        got: usize,
    },
    /// A probability lies outside [0, 1].
    #[error("probability[{index}] = {value} is outside [0, 1]")]
    InvalidProbability {
        /// Index of the mode.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// A count or parameter is invalid (for example more successes than trials, or k = 0).
    #[error("invalid {what}: {reason}")]
    InvalidArgument {
        /// The parameter.
        what: &'static str,
        /// Why it is invalid.
        reason: String,
    },
}
