//! `cargo xtask bench-models`: throughput of the paper architectures on candle, with candle's stock ops and with
//! this project's fast ops, printed as `RESULT candle ...` lines in the format of the PyTorch peer
//! (`shared/peers/torch_bench.py`), so both can be compared line by line on the same machine.

use std::time::Instant;

use anyhow::Context;
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{linear, AdamW, Linear, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use layers::decoder_step::{FastCache, FastDecoderLayer, FastMemory};
use layers::transformer::{
    causal_mask, sinusoidal_encoding, DecoderLayer, DecoderMemory, EncoderLayer, LayerConfig, LayerNorm,
};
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

/// The trajectory model at the peer's sizes: the conv stack per history image, concat with (x, y, psi), Linear to
/// D = 52, positional encoding, 16 encoder and 8 decoder layers (4 heads, FF 2048, dropout 0.14), intent
/// embedding Linear(2, D) as the intent-attention token, output Linear(D, 3).
struct TrajTf {
    cnn: ConvStack,
    enc_in: Linear,
    dec_in: Linear,
    intent_in: Linear,
    enc: Vec<EncoderLayer>,
    enc_norm: LayerNorm,
    dec: Vec<DecoderLayer>,
    dec_norm: LayerNorm,
    out: Linear,
    pe: Tensor,
}

const DM: usize = 52;

impl TrajTf {
    fn new(size: usize, backend: Backend, vb: VarBuilder<'_>) -> anyhow::Result<Self> {
        let cfg = ConvStackConfig {
            backend,
            ..ConvStackConfig::table_i()
        };
        let flat = cfg.flat_dim(size, size).context("image too small for the conv stack")?;
        let lc = LayerConfig {
            d_model: DM,
            heads: 4,
            d_ff: 2048,
            dropout: 0.14,
        };
        let clock = layers::dropout::DropoutClock::default();
        Ok(TrajTf {
            cnn: ConvStack::with_clock(&cfg, &clock, vb.pp("cnn"))?,
            enc_in: linear(flat + 3, DM, vb.pp("enc_in"))?,
            dec_in: linear(3, DM, vb.pp("dec_in"))?,
            intent_in: linear(2, DM, vb.pp("intent_in"))?,
            enc: (0..16)
                .map(|i| EncoderLayer::new(&lc, &clock, vb.pp(format!("enc.{i}"))))
                .collect::<candle_core::Result<_>>()?,
            enc_norm: LayerNorm::new(DM, vb.pp("enc_norm"))?,
            dec: (0..8)
                .map(|i| DecoderLayer::new(&lc, &clock, vb.pp(format!("dec.{i}"))))
                .collect::<candle_core::Result<_>>()?,
            dec_norm: LayerNorm::new(DM, vb.pp("dec_norm"))?,
            out: linear(DM, 3, vb.pp("out"))?,
            pe: sinusoidal_encoding(64, DM, vb.device())?,
        })
    }

    fn encode(
        &self,
        imgs: &Tensor,
        traj: &Tensor,
        intent: &Tensor,
        train: bool,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let (b, t, c, h, w) = imgs.dims5()?;
        let f = self
            .cnn
            .forward_t(&imgs.reshape((b * t, c, h, w))?, train)?
            .reshape((b, t, ()))?;
        let x = self
            .enc_in
            .forward(&Tensor::cat(&[&f, traj], 2)?)?
            .broadcast_add(&self.pe.narrow(0, 0, t)?)?;
        let mut x = x;
        for l in &self.enc {
            x = l.forward_t(&x, train)?;
        }
        Ok((
            self.enc_norm.forward_t(&x, train)?,
            self.intent_in.forward(intent)?.unsqueeze(1)?,
        ))
    }

    /// Per decoder layer, the keys and values of the encoder output and intent embedding (fixed over decoding).
    fn precompute(&self, mem: &Tensor, ie: &Tensor) -> candle_core::Result<Vec<DecoderMemory>> {
        self.dec.iter().map(|l| l.precompute(mem, ie)).collect()
    }

    fn decode_cached(&self, tgt: &Tensor, mems: &[DecoderMemory], train: bool) -> candle_core::Result<Tensor> {
        let t2 = tgt.dim(1)?;
        let mask = causal_mask(t2, tgt.device())?;
        let mut y = self.dec_in.forward(tgt)?.broadcast_add(&self.pe.narrow(0, 0, t2)?)?;
        for (l, m) in self.dec.iter().zip(mems) {
            y = l.forward_cached(&y, m, &mask, train)?;
        }
        self.out.forward(&self.dec_norm.forward_t(&y, train)?)
    }

    fn decode(&self, tgt: &Tensor, mem: &Tensor, ie: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        self.decode_cached(tgt, &self.precompute(mem, ie)?, train)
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
                    other => anyhow::bail!("unknown mode {other:?} (cnn-fwd, cnn-train, tf-fwd, tf-train, tf-infer)"),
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
        println!(
            "RESULT candle tf-infer size={size} batch={bs} threads={threads} backend={backend_name} latency_ms={:.1} encode_ms={:.1} ar_decode_ms={:.1} samples_per_s={:.1}",
            per * 1e3,
            de * 1e3,
            (per - de) * 1e3,
            bs as f64 / per
        );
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
        println!(
            "RESULT candle tf-infer-cached size={size} batch={bs} threads={threads} backend={backend_name} latency_ms={:.1} ar_decode_ms={:.1} samples_per_s={:.1} max_abs_diff_vs_rerun={diff:.2e}",
            per_cached * 1e3,
            (per_cached - de) * 1e3,
            bs as f64 / per_cached
        );
        return Ok(
            json!({"mode": mode, "backend": backend_name, "size": size, "batch": bs, "threads": threads,
            "latency_ms": per * 1e3, "encode_ms": de * 1e3, "samples_per_s": bs as f64 / per,
            "cached_latency_ms": per_cached * 1e3, "cached_max_abs_diff": diff}),
        );
    }
    let train = mode == "tf-train";
    let mut opt = candle_nn::SGD::new(varmap.all_vars(), 0.0025)?;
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
    println!(
        "RESULT candle {mode} size={size} batch={bs} enc=16 dec=8 threads={threads} backend={backend_name} enc_ms={:.1} dec_ms={:.1} bwd_ms={:.1} opt_ms={:.1} step_ms={:.1} samples_per_s={:.2}",
        te / n * 1e3,
        td / n * 1e3,
        tb / n * 1e3,
        to / n * 1e3,
        per * 1e3,
        bs as f64 / per
    );
    Ok(
        json!({"mode": mode, "backend": backend_name, "size": size, "batch": bs, "threads": threads,
        "enc_ms": te / n * 1e3, "dec_ms": td / n * 1e3, "bwd_ms": tb / n * 1e3, "step_ms": per * 1e3,
        "samples_per_s": bs as f64 / per}),
    )
}
