//! Criterion benchmarks of the rasterizer: `cargo bench -p raster`.

use criterion::criterion_main;

mod benchmarks;

criterion_main! {
    benchmarks::render::benches,
}
