//! Criterion benchmarks of the intent crate.

use criterion::criterion_main;

mod benchmarks;

criterion_main!(benchmarks::scoring::benches);
