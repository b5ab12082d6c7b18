use criterion::{criterion_group, Criterion, Throughput};
use dlp_data::Lot;
use dlp_synth::{generate_scene, SynthConfig};

/// Simulates a busy 10-minute scene and writes its five files.
fn simulate_and_write(c: &mut Criterion) {
    let lot = Lot::dlp();
    let cfg = SynthConfig::with_seed(1);
    let dir = tempfile::tempdir().expect("temp dir");
    let probe = generate_scene(&cfg, &lot, 1).expect("scene");
    eprintln!("bench scene: {:?}", probe.stats);
    let mut g = c.benchmark_group("synth");
    g.sample_size(10);
    g.throughput(Throughput::Elements(probe.stats.instances as u64));
    g.bench_function("busy_10min_simulate_and_write", |b| {
        b.iter(|| {
            let out = generate_scene(&cfg, &lot, 1).expect("scene");
            out.scene.save_json(dir.path().join(&out.stats.name)).expect("write");
        })
    });
    g.finish();
}

criterion_group!(benches, simulate_and_write);
