use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};
use dlp_data::{Scene, FRAME_TIME_TOL_S, STATIC_THRESHOLD_MPS};

fn queries(c: &mut Criterion) {
    let scene = dlp_data::synthetic::random_walk_scene("SYN_Q", 3000, 60, 10, 2).expect("valid");
    let mut g = c.benchmark_group("queries");
    g.throughput(Throughput::Elements(1));
    for t in [1.0, 60.0, 119.0] {
        g.bench_with_input(BenchmarkId::new("frame_at_time", t), &t, |b, &t| {
            b.iter(|| scene.frame_at_time(t, FRAME_TIME_TOL_S).expect("frame"))
        });
    }
    let inst = scene.instances()[scene.instances().len() / 2].token;
    g.bench_function("future_traj", |b| {
        b.iter(|| scene.future_traj(inst, STATIC_THRESHOLD_MPS).expect("traj"))
    });
    g.bench_function("states_on_grid_10x10", |b| {
        b.iter(|| scene.states_on_grid(inst, 10, 10, 10).expect("grid"))
    });
    g.finish();
    let _ = Scene::pose_of;
}

criterion_group!(benches, queries);
