//! placeholder: filled in below
pub mod error;
pub mod lot;
pub use error::{Error, Result};
pub use lot::Lot;
