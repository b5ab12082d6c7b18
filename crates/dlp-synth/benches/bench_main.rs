//! Criterion benchmarks of dlp-synth: `cargo bench -p dlp-synth`.
#![allow(missing_docs)]

use criterion::criterion_main;

mod benchmarks;

criterion_main!(benchmarks::simulate::benches);
