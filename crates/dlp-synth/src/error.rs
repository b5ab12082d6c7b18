//! The crate's error type: bad configuration values, lots the simulator cannot use, and dlp-data errors.

/// A `Result` whose error is this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong while configuring or running the simulator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration field holds a value out of its range (NaN, negative, min above max, ...).
    #[error("config field `{field}` = {value}: {reason}")]
    InvalidConfig {
        /// The field name, e.g. `cruise_speed_mps.max`.
        field: &'static str,
        /// The offending value as text.
        value: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// The lot lacks something the simulator needs (spots facing an aisle, an entrance node, a route).
    #[error("lot unusable for simulation: {reason}")]
    UnusableLot {
        /// What is missing.
        reason: String,
    },
    /// Building, validating or writing the scene failed in dlp-data.
    #[error(transparent)]
    Data(#[from] dlp_data::Error),
}
