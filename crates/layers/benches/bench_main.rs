//! Criterion benchmarks of the fast ops against candle's stock ops: `cargo bench -p layers --bench bench_main`.
#![allow(missing_docs)]

use criterion::criterion_main;

mod benchmarks;

criterion_main!(benchmarks::ops::benches);
