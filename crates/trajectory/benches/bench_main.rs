//! Criterion benchmarks of the trajectory crate: `cargo bench -p trajectory --bench bench_main`.

mod benchmarks;

criterion::criterion_main!(benchmarks::decode::benches);
