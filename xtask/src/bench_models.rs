//! `cargo xtask bench-models`: throughput of the paper architectures on candle, with candle's stock ops and with
//! this project's fast ops, printed as `RESULT candle ...` lines in the format of the PyTorch peer
//! (`shared/peers/torch_bench.py`), so both can be compared line by line on the same machine.

use std::time::Instant;

use anyhow::Context;
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{linear, AdamW, Linear, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use layers::{Backend, ConvStack, ConvStackConfig};
use serde_json::json;

/// Arguments of `bench-models`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Timed iterations per figure (after one warm-up).
    #[arg(long, default_value_t = 3)]
    iters: usize,
    /// Batch size.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Image sizes of the intent CNN.
    #[arg(long, value_delimiter = ',', default_values_t = [400, 200])]
    sizes: Vec<usize>,
    /// Which implementations to run.
    #[arg(long, value_delimiter = ',', default_values_t = [String::from("fast"), String::from("stock")])]
    backends: Vec<String>,
    /// Which figures to run.
    #[arg(long, value_delimiter = ',', default_values_t = [String::from("cnn-fwd"), String::from("cnn-train")])]
    modes: Vec<String>,
    /// Also print all figures as one JSON array on the last line.
    #[arg(long)]
    json: bool,
}

/// The intent CNN of Table I with the paper's 2 scalar features, as the peer defines it (logits out).
struct IntentCnn {
    stack: ConvStack,
    fc1: Linear,
    fc2: Linear,
}

impl IntentCnn {
    fn new(size: usize, backend: Backend, vb: VarBuilder<'_>) -> anyhow::Result<Self> {
        let cfg = ConvStackConfig {
            backend,
            ..ConvStackConfig::table_i()
        };
        let flat = cfg.flat_dim(size, size).context("image too small for the conv stack")?;
        Ok(IntentCnn {
            stack: ConvStack::new(&cfg, vb.pp("stack"))?,
            fc1: linear(flat + 2, 100, vb.pp("fc1"))?,
            fc2: linear(100, 1, vb.pp("fc2"))?,
        })
    }

    fn forward_t(&self, img: &Tensor, feat: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let f = Tensor::cat(&[&self.stack.forward_t(img, train)?, feat], 1)?;
        self.fc2.forward(&self.fc1.forward(&f)?)
    }
}

/// Numerically stable BCE with logits: mean(relu(x) − x·y + log(1 + exp(−|x|))).
fn bce_with_logits(x: &Tensor, y: &Tensor) -> candle_core::Result<Tensor> {
    let soft = x.abs()?.neg()?.exp()?.affine(1.0, 1.0)?.log()?;
    (x.relu()? - (x * y)?)?.add(&soft)?.mean_all()
}

fn sync(t: &Tensor) -> anyhow::Result<f32> {
    Ok(t.to_dtype(DType::F32)?.sum_all()?.to_scalar::<f32>()?)
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let threads = rayon::current_num_threads();
    let dev = Device::Cpu;
    let mut all = Vec::new();
    for mode in &args.modes {
        for &size in &args.sizes {
            for backend_name in &args.backends {
                let backend = match backend_name.as_str() {
                    "fast" => Backend::Fast,
                    "stock" => Backend::Stock,
                    other => anyhow::bail!("unknown backend {other:?} (fast, stock)"),
                };
                let varmap = VarMap::new();
                let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
                let model = IntentCnn::new(size, backend, vb)?;
                let bs = args.batch;
                let img = Tensor::rand(0f32, 1.0, (bs, 3, size, size), &dev)?;
                let feat = Tensor::rand(0f32, 1.0, (bs, 2), &dev)?;
                let line = match mode.as_str() {
                    "cnn-fwd" => {
                        sync(&candle_nn::ops::sigmoid(&model.forward_t(&img, &feat, false)?)?)?;
                        let t = Instant::now();
                        for _ in 0..args.iters {
                            sync(&candle_nn::ops::sigmoid(&model.forward_t(&img, &feat, false)?)?)?;
                        }
                        let per = t.elapsed().as_secs_f64() / args.iters as f64;
                        let r = json!({"mode": mode, "backend": backend_name, "size": size, "batch": bs, "threads": threads,
                            "ms_per_batch": per * 1e3, "img_per_s": bs as f64 / per});
                        println!(
                            "RESULT candle cnn-fwd size={size} batch={bs} threads={threads} backend={backend_name} ms_per_batch={:.2} img_per_s={:.1}",
                            per * 1e3,
                            bs as f64 / per
                        );
                        r
                    }
                    "cnn-train" => {
                        let mut opt = AdamW::new(
                            varmap.all_vars(),
                            ParamsAdamW {
                                lr: 1e-3,
                                weight_decay: 0.0,
                                ..Default::default()
                            },
                        )?;
                        let y = Tensor::rand(0f32, 1.0, (bs, 1), &dev)?.ge(0.5)?.to_dtype(DType::F32)?;
                        let (mut tf, mut tb, mut to) = (0.0, 0.0, 0.0);
                        for it in 0..=args.iters {
                            let t0 = Instant::now();
                            let loss = bce_with_logits(&model.forward_t(&img, &feat, true)?, &y)?;
                            sync(&loss)?;
                            let t1 = Instant::now();
                            let grads = loss.backward()?;
                            let t2 = Instant::now();
                            opt.step(&grads)?;
                            let t3 = Instant::now();
                            if it > 0 {
                                tf += (t1 - t0).as_secs_f64();
                                tb += (t2 - t1).as_secs_f64();
                                to += (t3 - t2).as_secs_f64();
                            }
                        }
                        let n = args.iters as f64;
                        let per = (tf + tb + to) / n;
                        println!(
                            "RESULT candle cnn-train size={size} batch={bs} threads={threads} backend={backend_name} fwd_ms={:.1} bwd_ms={:.1} opt_ms={:.1} step_ms={:.1} samples_per_s={:.2}",
                            tf / n * 1e3,
                            tb / n * 1e3,
                            to / n * 1e3,
                            per * 1e3,
                            bs as f64 / per
                        );
                        json!({"mode": mode, "backend": backend_name, "size": size, "batch": bs, "threads": threads,
                            "fwd_ms": tf / n * 1e3, "bwd_ms": tb / n * 1e3, "opt_ms": to / n * 1e3, "step_ms": per * 1e3,
                            "samples_per_s": bs as f64 / per})
                    }
                    other => anyhow::bail!("unknown mode {other:?} (cnn-fwd, cnn-train)"),
                };
                all.push(line);
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string(&all)?);
    }
    Ok(())
}
