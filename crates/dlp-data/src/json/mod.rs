//! The DLP JSON files: typed streaming reader and a writer producing the official layout.
//!
//! Reading never builds a `serde_json::Value` tree: each keyed file is walked entry by entry and every record is
//! validated into its domain type as soon as it is parsed. Only when parsing fails is the document parsed a second
//! time, with path tracking, to name the record token and field in the error.

pub(crate) mod raw;
pub(crate) mod read;
pub(crate) mod write;
