//! `bench-models --modes ops`: forward and backward time of each op of both models at the peer's shapes, so a
//! whole-model gap can be traced to the ops that make it (the peer's `conv-prof` mode times the same convolution
//! layers). Each backward is that of `sum(op(x) · g)` for a fixed random `g`, seeded straight into the op's output
//! as the peer's `y.backward(g)` ([`SeedGradient`]), with
//! respect to every input the training step differentiates (a layer's input, except the first layer's image, and
//! its parameters).

use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use layers::conv_block::{BnLeaky, ConvBnLeaky};
use layers::ops::{self, PostConvParams};
use layers::readout::{bilinear_read, ReadPoint};
use layers::transformer::{EncoderLayer, LayerConfig, LayerNorm, MultiHeadAttention};
use serde_json::json;

use super::{result_line, sync};

/// The median of timings `t` (seconds).
fn median(mut t: Vec<f64>) -> f64 {
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// Timed runs of an op figure in `bench-models --ops`: at least `--iters`, and more until they add up to this
/// many seconds (at most [`MAX_RUNS`]), so the figure of an op of a few milliseconds is the median of many runs,
/// not of three draws from the machine's noise (conv3's backward at 100 px, batch 320, took 2.0 ms in most runs
/// and 2.6–3.6 ms as the median of three in some). The peer's `xtask/peers/torch_ops.py` uses the same rule.
pub(super) const MIN_TIMED_S: f64 = 0.3;

/// The most timed runs of one op figure.
const MAX_RUNS: usize = 400;

/// Whether a figure with `runs` timed runs of `total_s` seconds in all needs another: fewer than `iters`, or
/// fewer than `min_s` seconds and [`MAX_RUNS`] runs.
fn wants_more(runs: usize, total_s: f64, iters: usize, min_s: f64) -> bool {
    runs < iters.max(1) || (total_s < min_s && runs < MAX_RUNS)
}

/// The median of the runs of `run` after one warm-up ([`wants_more`] decides how many) and their count; each run
/// returns the seconds it timed.
fn median_s(iters: usize, min_s: f64, mut run: impl FnMut() -> anyhow::Result<f64>) -> anyhow::Result<(f64, usize)> {
    run()?;
    let mut t = Vec::with_capacity(iters.max(1));
    while wants_more(t.len(), t.iter().sum(), iters, min_s) {
        t.push(run()?);
    }
    let n = t.len();
    Ok((median(t), n))
}

/// `y ↦ Σ y · g` whose backward hands `g` (times the incoming scalar) straight to `y`: the backward of
/// `sum(op · g)` without candle's product and sum nodes in front of the op's own, as the peer's `y.backward(g)`.
struct SeedGradient(Tensor);

impl candle_core::CustomOp1 for SeedGradient {
    fn name(&self) -> &'static str {
        "bench-seed-gradient"
    }

    fn cpu_fwd(
        &self,
        s: &candle_core::CpuStorage,
        l: &candle_core::Layout,
    ) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let (a, b) = l
            .contiguous_offsets()
            .ok_or_else(|| candle_core::Error::Msg("seed gradient: output not contiguous".into()))?;
        let y = &s.as_slice::<f32>()?[a..b];
        let g = self.0.flatten_all()?.to_vec1::<f32>()?;
        let dot: f32 = y.iter().zip(&g).map(|(y, g)| y * g).sum();
        Ok((candle_core::CpuStorage::F32(vec![dot]), candle_core::Shape::from(())))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        // `backward()` starts from a scalar 1: then `g` goes to the op as it is, like the peer's `y.backward(g)`,
        // without an elementwise product over the op's whole output in front of the op's own backward.
        if grad.to_scalar::<f32>()? == 1.0 {
            return Ok(Some(self.0.clone()));
        }
        Ok(Some(self.0.broadcast_mul(grad)?))
    }
}

/// One op's figure: forward and backward medians of `op` on the leaves `inputs` (backward of `sum(op · g)`), and
/// with `flops = (forward, backward)` their rates.
struct OpTimer<'a> {
    iters: usize,
    /// Seconds of timed runs a figure gets at least ([`MIN_TIMED_S`]; 0 in tests).
    min_s: f64,
    size: usize,
    batch: usize,
    threads: usize,
    out: &'a mut Vec<serde_json::Value>,
}

impl OpTimer<'_> {
    fn time(
        &mut self,
        model: &str,
        op: &str,
        flops: Option<(f64, f64)>,
        leaves: &[&Var],
        op_fn: &dyn Fn() -> candle_core::Result<Tensor>,
    ) -> anyhow::Result<()> {
        let y = op_fn()?;
        let g = Tensor::rand(-1f32, 1.0, y.shape(), y.device())?;
        let (fwd, fwd_runs) = median_s(self.iters, self.min_s, || {
            let t0 = Instant::now();
            sync(&op_fn()?)?;
            Ok(t0.elapsed().as_secs_f64())
        })?;
        // The forward of each backward run is not timed: only `backward()`.
        let (bwd, bwd_runs) = median_s(self.iters, self.min_s, || {
            let loss = op_fn()?.apply_op1(SeedGradient(g.clone()))?;
            let t0 = Instant::now();
            let grads = loss.backward()?;
            let dt = t0.elapsed().as_secs_f64();
            // A path that silently cuts the gradient would time as nearly free: refuse it.
            if let Some(i) = leaves.iter().position(|v| grads.get(v.as_tensor()).is_none()) {
                anyhow::bail!("{model} {op}: the backward reaches no gradient of input {i}");
            }
            Ok(dt)
        })?;
        let flops_fwd = flops.map(|f| f.0);
        let (size, batch, threads) = (self.size, self.batch, self.threads);
        let mut line = format!(
            "ops model={model} op={op} size={size} batch={batch} threads={threads} fwd_ms={:.2} bwd_ms={:.2} \
             fwd_runs={fwd_runs} bwd_runs={bwd_runs}",
            fwd * 1e3,
            bwd * 1e3
        );
        if let Some((f, b)) = flops {
            line.push_str(&format!(
                " fwd_gflops={:.1} bwd_gflops={:.1}",
                f / fwd / 1e9,
                b / bwd / 1e9
            ));
        }
        result_line(&line);
        self.out.push(
            json!({"mode": "ops", "model": model, "op": op, "size": size, "batch": batch,
            "threads": threads, "fwd_ms": fwd * 1e3, "bwd_ms": bwd * 1e3, "fwd_runs": fwd_runs,
            "bwd_runs": bwd_runs, "fwd_flops": flops_fwd}),
        );
        Ok(())
    }
}

/// Forward FLOPs `f` of an op whose backward computes two gradients of the forward's cost (input and weights).
fn both(f: f64) -> Option<(f64, f64)> {
    Some((f, 2.0 * f))
}

/// A leaf of `shape` with uniform values in `[0, 1)`.
fn leaf(shape: &[usize], dev: &Device) -> anyhow::Result<Var> {
    Ok(Var::from_tensor(&Tensor::rand(0f32, 1.0, shape, dev)?)?)
}

/// Every op figure at image size `size` and batch `batch`, each of at least `iters` timed runs and `min_s`
/// seconds of them.
pub(super) fn run_ops(
    size: usize,
    batch: usize,
    (iters, min_s): (usize, f64),
    threads: usize,
    out: &mut Vec<serde_json::Value>,
) -> anyhow::Result<()> {
    let dev = Device::Cpu;
    let mut t = OpTimer {
        iters,
        min_s,
        size,
        batch,
        threads,
        out,
    };
    // Table I's blocks at the peer's `conv-prof` shapes: conv (valid, stride 1), then the fused batch norm,
    // dropout, LeakyReLU and 2×2 max pool; a block's output is the next one's input.
    let mut s = size;
    for (i, &(ci, co, k)) in [(3usize, 8usize, 7usize), (8, 8, 5), (8, 3, 3)].iter().enumerate() {
        if s < k + 1 {
            break;
        }
        let x = leaf(&[batch, ci, s, s], &dev)?;
        let x_t = if i == 0 {
            x.as_tensor().detach()
        } else {
            x.as_tensor().clone()
        };
        let w = leaf(&[co, ci, k, k], &dev)?;
        let bias = leaf(&[co], &dev)?;
        let so = s - k + 1;
        let conv_leaves: Vec<&Var> = if i == 0 { vec![&w, &bias] } else { vec![&x, &w, &bias] };
        let flops = 2.0 * (batch * co * so * so * ci * k * k) as f64;
        let layer = i + 1;
        // The first layer's backward is its weight gradient alone (the image needs none): as many FLOPs as its
        // forward; the others add the input gradient.
        let bwd_flops = if i == 0 { flops } else { 2.0 * flops };
        t.time(
            "intent",
            &format!("conv{layer}"),
            Some((flops, bwd_flops)),
            &conv_leaves,
            &|| ops::conv2d(&x_t, w.as_tensor(), bias.as_tensor()),
        )?;
        t.time(
            "intent",
            &format!("conv{layer}-stock"),
            Some((flops, bwd_flops)),
            &conv_leaves,
            &|| {
                x_t.conv2d(w.as_tensor(), 0, 1, 1, 1)?
                    .broadcast_add(&bias.as_tensor().reshape((1, co, 1, 1))?)
            },
        )?;
        let z = leaf(&[batch, co, so, so], &dev)?;
        let affine = leaf(&[2, co], &dev)?;
        let params = PostConvParams {
            eps: 1e-5,
            dropout: 0.2,
            slope: 0.01,
            train: true,
            seed: 7,
        };
        t.time(
            "intent",
            &format!("bn-dropout-leaky-pool{layer}"),
            None,
            &[&z, &affine],
            &|| {
                let stats = ops::channel_stats(z.as_tensor())?;
                ops::bn_dropout_leaky_pool(z.as_tensor(), &stats, affine.as_tensor(), &params)
            },
        )?;
        // The whole block as the model runs it (one fused op); its rates count the convolution's FLOPs only.
        let bias_affine = leaf(&[3, co], &dev)?;
        let block_leaves: Vec<&Var> = if i == 0 {
            vec![&w, &bias_affine]
        } else {
            vec![&x, &w, &bias_affine]
        };
        t.time(
            "intent",
            &format!("block{layer}"),
            Some((flops, bwd_flops)),
            &block_leaves,
            &|| Ok(ops::conv_bn_dropout_leaky_pool(&x_t, w.as_tensor(), bias_affine.as_tensor(), None, &params)?.0),
        )?;
        s = so / 2;
    }
    // The head: Linear(flat + 2 → 100) at this size.
    let flat = 3 * s * s + 2;
    let vm = VarMap::new();
    let fc = candle_nn::linear(flat, 100, VarBuilder::from_varmap(&vm, DType::F32, &dev).pp("fc"))?;
    let f = leaf(&[batch, flat], &dev)?;
    t.time(
        "intent",
        "linear-head",
        both(2.0 * (batch * flat * 100) as f64),
        &[&f],
        &|| ops::linear(&fc, f.as_tensor()),
    )?;

    // The dense model's new ops at its `dense-200` shapes (a 3×3 same-padded conv block at full resolution, the
    // 2×2 max pool, nearest ×2 upsampling, the bilinear readout of 10 spots per picture).
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
    let act = BnLeaky {
        eps: 1e-5,
        momentum: 0.1,
        slope: 0.01,
    };
    let block = ConvBnLeaky::new(16, 16, 3, act, vb.pp("block"))?;
    let h = leaf(&[batch, 16, size, size], &dev)?;
    let flops = 2.0 * (batch * 16 * size * size * 16 * 9) as f64;
    t.time("dense", "conv3x3-bn-leaky", both(flops), &[&h], &|| {
        block.forward_t(h.as_tensor(), true)
    })?;
    t.time("dense", "max-pool2x2", None, &[&h], &|| ops::max_pool2x2(h.as_tensor()))?;
    let half = leaf(&[batch, 16, size / 2, size / 2], &dev)?;
    t.time("dense", "upsample-nearest2x", None, &[&half], &|| {
        ops::upsample_nearest2x(half.as_tensor())
    })?;
    let map = leaf(&[batch, 32, size / 4, size / 4], &dev)?;
    let points: Vec<ReadPoint> = (0..batch * 10)
        .map(|n| ReadPoint {
            item: n / 10,
            col_px: (n * 37 % size) as f64 + 0.3,
            row_px: (n * 53 % size) as f64 + 0.6,
        })
        .collect();
    t.time("dense", "bilinear-read", None, &[&map], &|| {
        bilinear_read(map.as_tensor(), &points, 4.0)
    })?;

    // The trajectory model's ops at the peer's shapes: 10 history steps, d = 52, 4 heads, FF 2048.
    let (steps, d, ff) = (10usize, 52usize, 2048usize);
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
    let lc = LayerConfig {
        d_model: d,
        heads: 4,
        d_ff: ff,
        dropout: 0.14,
    };
    let clock = layers::dropout::DropoutClock::default();
    let enc = EncoderLayer::new(&lc, &clock, vb.pp("enc"))?;
    let attn = MultiHeadAttention::new(d, 4, 0.14, &clock, vb.pp("attn"))?;
    let norm = LayerNorm::new(d, vb.pp("norm"))?;
    let ff1 = candle_nn::linear(d, ff, vb.pp("ff1"))?;
    let x = leaf(&[batch, steps, d], &dev)?;
    let rows = (batch * steps) as f64;
    let layer_flops = rows * (2.0 * 4.0 * (d * d) as f64 + 2.0 * 2.0 * (d * ff) as f64)
        + 2.0 * 2.0 * (batch * steps * steps * d) as f64;
    t.time("trajectory", "encoder-layer", both(layer_flops), &[&x], &|| {
        enc.forward_t(x.as_tensor(), true)
    })?;
    let attn_flops = rows * 2.0 * 4.0 * (d * d) as f64 + 2.0 * 2.0 * (batch * steps * steps * d) as f64;
    t.time("trajectory", "self-attention", both(attn_flops), &[&x], &|| {
        attn.forward_t(x.as_tensor(), x.as_tensor(), None, true)
    })?;
    t.time(
        "trajectory",
        "linear-ff1",
        both(2.0 * rows * (d * ff) as f64),
        &[&x],
        &|| ops::linear(&ff1, x.as_tensor()),
    )?;
    // The encoder's feed-forward block (Linear, ReLU + dropout, Linear) as the layers run it: one fused op.
    let ff2 = candle_nn::linear(ff, d, vb.pp("ff2"))?;
    let (w1, w2) = (ff1.weight(), ff2.weight());
    let (Some(b1), Some(b2)) = (ff1.bias(), ff2.bias()) else {
        anyhow::bail!("feed-forward: candle_nn::linear built a layer without a bias");
    };
    t.time(
        "trajectory",
        "feed-forward",
        both(2.0 * 2.0 * rows * (d * ff) as f64),
        &[&x],
        &|| {
            ops::feed_forward(
                x.as_tensor(),
                (w1, b1),
                (w2, b2),
                ops::Activation::Relu,
                (0.14, 7, true),
            )
        },
    )?;
    t.time("trajectory", "layer-norm", None, &[&x], &|| {
        norm.forward_t(x.as_tensor(), true)
    })?;
    let scores = leaf(&[batch, 4, steps, steps], &dev)?;
    // candle's differentiable softmax (its fused last-dim kernel has no backward), for reference: the layers'
    // attention no longer calls it (see attention-core).
    t.time("trajectory", "softmax", None, &[&scores], &|| {
        candle_nn::ops::softmax(scores.as_tensor(), candle_core::D::Minus1)
    })?;
    // The attention core op (scores, softmax, dropout on the weights, context) and the decoder's feed-forward
    // activation with its dropout, as the layers run them in training.
    let q = leaf(&[batch, steps, d], &dev)?;
    let kv = leaf(&[batch, 4, steps, d / 4], &dev)?;
    t.time("trajectory", "attention-core", None, &[&q, &kv], &|| {
        ops::attention(q.as_tensor(), kv.as_tensor(), kv.as_tensor(), 4, None, (0.14, 5, true))
    })?;
    let hidden = leaf(&[batch * steps, ff], &dev)?;
    t.time("trajectory", "gelu-dropout", None, &[&hidden], &|| {
        ops::activation_dropout(hidden.as_tensor(), ops::Activation::GeluErf, 0.14, 6, true)
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{wants_more, MAX_RUNS};

    #[test]
    fn a_figure_runs_at_least_iters_times_and_until_its_time_is_spent() {
        // Three runs asked, 0.3 s wanted: a slow op stops at three, a fast one goes on, up to MAX_RUNS.
        assert!(wants_more(2, 5.0, 3, 0.3));
        assert!(!wants_more(3, 5.0, 3, 0.3));
        assert!(wants_more(3, 0.01, 3, 0.3));
        assert!(wants_more(150, 0.29, 3, 0.3));
        assert!(!wants_more(150, 0.31, 3, 0.3));
        assert!(!wants_more(MAX_RUNS, 0.01, 3, 0.3));
        // Without a time wanted (tests), exactly iters runs; at least one.
        assert!(!wants_more(1, 0.0, 1, 0.0));
        assert!(wants_more(0, 0.0, 0, 0.0));
    }

    #[test]
    fn every_op_times_a_forward_and_a_backward_that_reaches_its_inputs() {
        let mut out = Vec::new();
        super::run_ops(32, 2, (1, 0.0), 1, &mut out).expect("ops");
        let ops: Vec<&str> = out.iter().map(|v| v["op"].as_str().expect("op")).collect();
        for want in [
            "conv1",
            "conv2",
            "bn-dropout-leaky-pool1",
            "linear-head",
            "conv3x3-bn-leaky",
            "bilinear-read",
            "encoder-layer",
            "self-attention",
            "layer-norm",
            "softmax",
            "attention-core",
            "gelu-dropout",
            "feed-forward",
        ] {
            assert!(ops.contains(&want), "{want} missing from {ops:?}");
        }
        for v in &out {
            for key in ["fwd_ms", "bwd_ms"] {
                let ms = v[key].as_f64().expect("ms");
                assert!(ms.is_finite() && ms >= 0.0, "{v}");
            }
        }
    }
}
