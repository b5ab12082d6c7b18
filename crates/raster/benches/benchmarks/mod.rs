//! Benchmark topics.

pub mod render;
