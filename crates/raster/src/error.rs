//! The crate's one error type.

/// A `Result` whose error is this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong while rasterizing. Variants carry the offending field, token or value.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration field holds a value the rasterizer cannot use.
    #[error("raster config field `{field}`: {reason}")]
    InvalidConfig {
        /// The field name (as in the serde schema).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A scene query failed (unknown frame, instance or agent token).
    #[error(transparent)]
    Data(#[from] dlp_data::Error),
    /// The instance does not belong to the frame being drawn.
    #[error("instance {instance} is not in frame {frame}")]
    InstanceNotInFrame {
        /// The instance token.
        instance: String,
        /// The frame token.
        frame: String,
    },
    /// A spot id that the lot does not have.
    #[error("no parking spot with id {id}")]
    UnknownSpot {
        /// The id asked for.
        id: u32,
    },
    /// A pose or coordinate is NaN or infinite.
    #[error("non-finite {what}: {value}")]
    NonFinite {
        /// What the value is.
        what: &'static str,
        /// The value, formatted.
        value: String,
    },
    /// Images that must share a size do not.
    #[error("image {index} is {got_w}x{got_h}, expected {want_w}x{want_h}")]
    ShapeMismatch {
        /// The index of the offending image (flattened over sequences).
        index: usize,
        /// Its width.
        got_w: u32,
        /// Its height.
        got_h: u32,
        /// The width of the first image.
        want_w: u32,
        /// The height of the first image.
        want_h: u32,
    },
    /// Stacking needs at least one image (or one sequence of equal length).
    #[error("cannot stack: {reason}")]
    EmptyStack {
        /// Why.
        reason: String,
    },
    /// A PNG could not be decoded or encoded.
    #[error("PNG {what}: {message}")]
    Png {
        /// "decode" or "encode" and what was being handled.
        what: String,
        /// The codec's message.
        message: String,
    },
    /// Raw pixel data whose length does not match the stated size.
    #[error("pixel buffer of {len} bytes does not hold {width}x{height} RGB pixels")]
    BufferSize {
        /// The buffer length.
        len: usize,
        /// The stated width.
        width: u32,
        /// The stated height.
        height: u32,
    },
    /// An input exceeds a stated limit (named by `what`; the limits are public constants beside the reader).
    #[error("{what} is {got}, over the limit of {limit}")]
    TooLarge {
        /// The quantity, with its unit.
        what: String,
        /// Its value.
        got: u64,
        /// The limit.
        limit: u64,
    },
}
