//! `cargo xtask bench-models`: throughput of the paper architectures on candle, with candle's stock ops and with
//! this project's fast ops, printed as `RESULT candle ...` lines in the format of the PyTorch peer
//! (`shared/peers/torch_bench.py`), so both can be compared line by line on the same machine.

use std::time::Instant;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use layers::decoder_step::{FastCache, FastDecoderLayer, FastMemory};
use layers::Backend;
use serde_json::json;

mod ops;
mod peer_models;
use peer_models::{IntentCnn, TrajTf, DM};

/// Prints one figure as `RESULT candle <line> cpu="<model>"`: the peer's line format, with the CPU named (the
/// machines of one kind come with different CPUs).
fn result_line(line: &str) {
    println!(
        "RESULT candle {line} simd={} candle_threads={} cpu=\"{}\"",
        layers::simd::name(),
        layers::threads::candle_elementwise_threads(),
        training::machine::cpu_model()
    );
}

/// The peak resident memory since `training::memory::reset_peak_rss`, MB (NaN where it cannot be read).
fn peak_rss_mb() -> f64 {
    training::memory::peak_rss_bytes().map_or(f64::NAN, |b| b as f64 / 1e6)
}

/// Arguments of `bench-models`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Timed iterations per figure (after one warm-up); each op figure of `--ops` gets at least this many and
    /// at least 0.3 s of them, up to 400 runs.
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
    /// Which figures to run: cnn-fwd, cnn-train, tf-fwd, tf-train, tf-infer, ops (per-op forward and backward).
    #[arg(long, value_delimiter = ',', default_values_t = [String::from("cnn-fwd"), String::from("cnn-train")])]
    modes: Vec<String>,
    /// Per-op figures only (`--modes ops`): forward and backward of each op of both models at the peer's shapes.
    #[arg(long, conflicts_with = "modes")]
    ops: bool,
    /// Also print all figures as one JSON array on the last line.
    #[arg(long)]
    json: bool,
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
    let ops_only = [String::from("ops")];
    let modes = if args.ops { &ops_only[..] } else { &args.modes[..] };
    for mode in modes {
        if mode == "ops" {
            for &size in &args.sizes {
                ops::run_ops(size, args.batch, (args.iters, ops::MIN_TIMED_S), threads, &mut all)?;
            }
            continue;
        }
        for &size in &args.sizes {
            for backend_name in &args.backends {
                let backend = match backend_name.as_str() {
                    "fast" => Backend::Fast,
                    "stock" => Backend::Stock,
                    other => anyhow::bail!("unknown backend {other:?} (fast, stock)"),
                };
                let bs = args.batch;
                if mode.starts_with("tf-") {
                    all.push(run_tf(mode, size, bs, backend, backend_name, args.iters, threads)?);
                    continue;
                }
                let varmap = VarMap::new();
                let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
                let model = IntentCnn::new(size, backend, vb)?;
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
                        result_line(&format!(
                            "cnn-fwd size={size} batch={bs} threads={threads} backend={backend_name} ms_per_batch={:.2} img_per_s={:.1}",
                            per * 1e3,
                            bs as f64 / per
                        ));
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
                        training::memory::reset_peak_rss();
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
                        result_line(&format!(
                            "cnn-train size={size} batch={bs} threads={threads} backend={backend_name} fwd_ms={:.1} bwd_ms={:.1} opt_ms={:.1} step_ms={:.1} samples_per_s={:.2} peak_rss_mb={:.0}",
                            tf / n * 1e3,
                            tb / n * 1e3,
                            to / n * 1e3,
                            per * 1e3,
                            bs as f64 / per,
                            peak_rss_mb()
                        ));
                        json!({"mode": mode, "backend": backend_name, "size": size, "batch": bs, "threads": threads,
                            "fwd_ms": tf / n * 1e3, "bwd_ms": tb / n * 1e3, "opt_ms": to / n * 1e3, "step_ms": per * 1e3,
                            "samples_per_s": bs as f64 / per, "peak_rss_mb": peak_rss_mb()})
                    }
                    other => {
                        anyhow::bail!("unknown mode {other:?} (cnn-fwd, cnn-train, tf-fwd, tf-train, tf-infer, ops)")
                    }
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

/// One trajectory-model figure, as the peer's `tf-fwd`, `tf-train` (teacher forcing, L1, SGD) or `tf-infer`
/// (encode once, then 10 autoregressive decoder re-runs; `--batch 1` for the latency figure).
fn run_tf(
    mode: &str,
    size: usize,
    bs: usize,
    backend: Backend,
    backend_name: &str,
    iters: usize,
    threads: usize,
) -> anyhow::Result<serde_json::Value> {
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    let m = TrajTf::new(size, backend, VarBuilder::from_varmap(&varmap, DType::F32, &dev))?;
    let imgs = Tensor::rand(0f32, 1.0, (bs, 10, 3, size, size), &dev)?;
    let traj = Tensor::rand(0f32, 1.0, (bs, 10, 3), &dev)?;
    let intent = Tensor::rand(0f32, 1.0, (bs, 2), &dev)?;
    let fut = Tensor::rand(0f32, 1.0, (bs, 10, 3), &dev)?;
    let tgt_in = Tensor::cat(&[&traj.narrow(1, 9, 1)?, &fut.narrow(1, 0, 9)?], 1)?;
    if mode == "tf-infer" {
        let predict = || -> candle_core::Result<Tensor> {
            let (mem, ie) = m.encode(&imgs, &traj, &intent, false)?;
            // The decoder's tensors are tiny: run its steps on one thread (see `layers::threads`).
            layers::threads::single_threaded(|| {
                // Encoder-side keys and values are fixed over the 10 steps: project them once.
                let mems = m.precompute(&mem, &ie)?;
                let mut seq = traj.narrow(1, 9, 1)?;
                for _ in 0..10 {
                    let y = m.decode_cached(&seq, &mems, false)?;
                    let last = y.narrow(1, y.dim(1)? - 1, 1)?;
                    seq = Tensor::cat(&[&seq, &last], 1)?;
                }
                seq.narrow(1, 1, 10)
            })
        };
        sync(&predict()?)?;
        let t = Instant::now();
        for _ in 0..iters {
            sync(&predict()?)?;
        }
        let per = t.elapsed().as_secs_f64() / iters as f64;
        let t = Instant::now();
        for _ in 0..iters {
            sync(&m.encode(&imgs, &traj, &intent, false)?.0)?;
        }
        let de = t.elapsed().as_secs_f64() / iters as f64;
        result_line(&format!(
            "tf-infer size={size} batch={bs} threads={threads} backend={backend_name} latency_ms={:.1} encode_ms={:.1} ar_decode_ms={:.1} samples_per_s={:.1}",
            per * 1e3,
            de * 1e3,
            (per - de) * 1e3,
            bs as f64 / per
        ));
        // The same prediction with the decoder's self-attention keys and values cached across steps (one new
        // position per layer and step instead of the whole sequence) and each layer's step fused into one pass on
        // f32 slices (`layers::decoder_step`); the peer has no such path. The layers' weights are copied out once
        // per model, outside the timing (as a deployed predictor would).
        let fast: Vec<FastDecoderLayer> = m
            .dec
            .iter()
            .map(FastDecoderLayer::new)
            .collect::<candle_core::Result<_>>()?;
        let predict_cached = || -> candle_core::Result<Tensor> {
            let (mem, ie) = m.encode(&imgs, &traj, &intent, false)?;
            layers::threads::single_threaded(|| {
                let mems = m
                    .precompute(&mem, &ie)?
                    .iter()
                    .map(FastMemory::new)
                    .collect::<candle_core::Result<Vec<_>>>()?;
                let mut caches: Vec<FastCache> = mems.iter().map(|_| FastCache::new(bs)).collect();
                let mut tok = traj.narrow(1, 9, 1)?;
                let mut out = Vec::with_capacity(10);
                for step in 0..10 {
                    let y = m.dec_in.forward(&tok)?.broadcast_add(&m.pe.narrow(0, step, 1)?)?;
                    let mut rows = y.flatten_all()?.to_vec1::<f32>()?;
                    for ((l, mm), c) in fast.iter().zip(&mems).zip(caches.iter_mut()) {
                        l.step(&mut rows, mm, c)?;
                    }
                    let y = Tensor::from_vec(rows, (bs, 1, DM), &dev)?;
                    tok = m.out.forward(&m.dec_norm.forward_t(&y, false)?)?;
                    out.push(tok.clone());
                }
                Tensor::cat(&out, 1)
            })
        };
        let diff = (predict()? - predict_cached()?)?
            .abs()?
            .flatten_all()?
            .max(0)?
            .to_scalar::<f32>()?;
        let t = Instant::now();
        for _ in 0..iters {
            sync(&predict_cached()?)?;
        }
        let per_cached = t.elapsed().as_secs_f64() / iters as f64;
        result_line(&format!(
            "tf-infer-cached size={size} batch={bs} threads={threads} backend={backend_name} latency_ms={:.1} ar_decode_ms={:.1} samples_per_s={:.1} max_abs_diff_vs_rerun={diff:.2e}",
            per_cached * 1e3,
            (per_cached - de) * 1e3,
            bs as f64 / per_cached
        ));
        return Ok(
            json!({"mode": mode, "backend": backend_name, "size": size, "batch": bs, "threads": threads,
            "latency_ms": per * 1e3, "encode_ms": de * 1e3, "samples_per_s": bs as f64 / per,
            "cached_latency_ms": per_cached * 1e3, "cached_max_abs_diff": diff}),
        );
    }
    let train = mode == "tf-train";
    let mut opt = candle_nn::SGD::new(varmap.all_vars(), 0.0025)?;
    training::memory::reset_peak_rss();
    let (mut te, mut td, mut tb, mut to) = (0.0, 0.0, 0.0, 0.0);
    for it in 0..=iters {
        let t0 = Instant::now();
        let (mem, ie) = m.encode(&imgs, &traj, &intent, train)?;
        sync(&mem)?;
        let t1 = Instant::now();
        let loss = (m.decode(&tgt_in, &mem, &ie, train)? - &fut)?.abs()?.mean_all()?;
        sync(&loss)?;
        let t2 = Instant::now();
        let (t3, t4) = if train {
            let grads = loss.backward()?;
            let t3 = Instant::now();
            opt.step(&grads)?;
            (t3, Instant::now())
        } else {
            (t2, t2)
        };
        if it > 0 {
            te += (t1 - t0).as_secs_f64();
            td += (t2 - t1).as_secs_f64();
            tb += (t3 - t2).as_secs_f64();
            to += (t4 - t3).as_secs_f64();
        }
    }
    let n = iters as f64;
    let per = (te + td + tb + to) / n;
    result_line(&format!(
        "{mode} size={size} batch={bs} enc=16 dec=8 threads={threads} backend={backend_name} enc_ms={:.1} dec_ms={:.1} bwd_ms={:.1} opt_ms={:.1} step_ms={:.1} samples_per_s={:.2} peak_rss_mb={:.0}",
        te / n * 1e3,
        td / n * 1e3,
        tb / n * 1e3,
        to / n * 1e3,
        per * 1e3,
        bs as f64 / per,
        peak_rss_mb()
    ));
    Ok(
        json!({"mode": mode, "backend": backend_name, "size": size, "batch": bs, "threads": threads,
        "enc_ms": te / n * 1e3, "dec_ms": td / n * 1e3, "bwd_ms": tb / n * 1e3, "step_ms": per * 1e3,
        "samples_per_s": bs as f64 / per, "peak_rss_mb": peak_rss_mb()}),
    )
}
