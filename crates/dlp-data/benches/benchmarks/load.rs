use criterion::{criterion_group, Criterion, Throughput};
use dlp_data::dataset::load_scene;
use dlp_data::{CachePolicy, LoadOptions, Scene, ScenePaths};

use super::large_scene_prefix;

fn json_bytes(prefix: &std::path::Path) -> u64 {
    ScenePaths::from_prefix(prefix)
        .all()
        .iter()
        .map(|p| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0))
        .sum()
}

fn load(c: &mut Criterion) {
    let prefix = large_scene_prefix();
    let bytes = json_bytes(&prefix);
    let instances = Scene::load_json(&prefix).expect("loads").instances().len();
    eprintln!(
        "large scene: {instances} instances, {:.1} MB of JSON",
        bytes as f64 / 1e6
    );
    let mut g = c.benchmark_group("scene_load");
    g.sample_size(10);
    g.throughput(Throughput::Bytes(bytes));
    g.bench_function("json", |b| b.iter(|| Scene::load_json(&prefix).expect("loads")));
    let options = LoadOptions {
        cache: CachePolicy::Beside,
        ..LoadOptions::default()
    };
    load_scene(&prefix, &options).expect("build cache");
    g.bench_function("cache", |b| b.iter(|| load_scene(&prefix, &options).expect("loads")));
    g.finish();
}

criterion_group!(benches, load);
