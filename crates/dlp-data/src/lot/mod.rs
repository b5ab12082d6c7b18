//! The parking lot
