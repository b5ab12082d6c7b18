//! Criterion benchmarks of dlp-data: `cargo bench -p dlp-data`.
#![allow(missing_docs)]

use criterion::criterion_main;

mod benchmarks;

criterion_main!(benchmarks::load::benches, benchmarks::query::benches);
