//! Benchmark groups.

pub mod scoring;
