//! Three-mode prediction for one agent: the cached, shared-encoder decoding against the naive re-run of the whole
//! model at every step, on the shipped (`small`) and the `paper` presets with random weights and random images.

use candle_core::{DType, Device, Tensor};
use criterion::{criterion_group, Criterion, Throughput};
use trajectory::{ModelInput, TrajectoryConfig, TrajectoryModel};

fn input(cfg: &TrajectoryConfig) -> ModelInput {
    let dev = Device::Cpu;
    let (t, s) = (cfg.history_steps, cfg.image_size_px());
    let history: Vec<f32> = (0..t)
        .flat_map(|i| {
            let back = (t - 1 - i) as f32;
            [-1.2 * back, 0.05 * back, 0.01 * back]
        })
        .collect();
    ModelInput {
        images: Some(Tensor::rand(0f32, 1.0, (1, t, 3, s, s), &dev).expect("images")),
        history: Tensor::from_vec(history, (1, t, 3), &dev).expect("history"),
        intent: Tensor::zeros((1, 2), DType::F32, &dev).expect("intent"),
    }
}

fn bench_decode(c: &mut Criterion) {
    let intents = Tensor::new(&[[10f32, 0.0], [6.0, 6.0], [6.0, -6.0]], &Device::Cpu).expect("intents");
    for name in ["small", "paper"] {
        let cfg = TrajectoryConfig::preset(name).expect("preset");
        let (_vm, model) = TrajectoryModel::fresh(&cfg).expect("model");
        let x = input(&cfg);
        let mut g = c.benchmark_group(format!("predict_3_modes/{name}"));
        g.sample_size(10);
        g.throughput(Throughput::Elements(3));
        g.bench_function("cached", |b| b.iter(|| model.predict(&x, &intents).expect("cached")));
        g.bench_function("naive", |b| {
            b.iter(|| model.predict_naive(&x, &intents).expect("naive"))
        });
        g.finish();
    }
}

criterion_group!(benches, bench_decode);
