//! Benchmark topics.

pub mod decode;
