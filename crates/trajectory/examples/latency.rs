//! Latency of 3-mode prediction for one agent, split into encoding and cached decoding, for each preset (random
//! weights, random images): `cargo run --release -p trajectory --example latency [ITERS]`. Medians over ITERS
//! runs; rayon's pool (RAYON_NUM_THREADS) sets the threads of the CNN and encoder.

use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use trajectory::{ModelInput, TrajectoryConfig, TrajectoryModel};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> anyhow::Result<()> {
    let iters: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(20);
    let dev = Device::Cpu;
    let intents = Tensor::new(&[[10f32, 0.0], [6.0, 6.0], [6.0, -6.0]], &dev)?;
    for name in ["small", "paper"] {
        let cfg = TrajectoryConfig::preset(name).ok_or_else(|| anyhow::anyhow!("preset"))?;
        let (_vm, model) = TrajectoryModel::fresh(&cfg)?;
        let (t, s) = (cfg.history_steps, cfg.image_size_px());
        let input = ModelInput {
            images: Some(Tensor::rand(0f32, 1.0, (1, t, 3, s, s), &dev)?),
            history: Tensor::rand(-1f32, 1.0, (1, t, 3), &dev)?,
            intent: Tensor::zeros((1, 2), DType::F32, &dev)?,
        };
        model.predict(&input, &intents)?;
        let (mut total, mut enc) = (Vec::new(), Vec::new());
        for _ in 0..iters {
            let t0 = Instant::now();
            model.encode(&input, false)?;
            enc.push(t0.elapsed().as_secs_f64() * 1e3);
            let t0 = Instant::now();
            model.predict(&input, &intents)?;
            total.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        let (tm, em) = (median(total), median(enc));
        println!(
            "{name}: 3-mode prediction {tm:.1} ms (encode {em:.1} ms, cached decode {:.1} ms), threads {}",
            tm - em,
            rayon::current_num_threads()
        );
    }
    Ok(())
}
