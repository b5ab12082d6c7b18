//! The transformer layers train: every parameter receives a non-zero gradient (candle's fast layer-norm and
//! softmax paths would silently cut the graph), masks are causal, and the positional encoding is per time step.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use layers::transformer::{causal_mask, sinusoidal_encoding, DecoderLayer, EncoderLayer, LayerConfig, SelfAttnCache};

/// A fresh encoder and decoder layer (dropout 0) with their variables.
fn build(d_model: usize, heads: usize, d_ff: usize) -> (VarMap, EncoderLayer, DecoderLayer) {
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let c = LayerConfig {
        d_model,
        heads,
        d_ff,
        dropout: 0.0,
    };
    let clock = layers::dropout::DropoutClock::default();
    let enc = EncoderLayer::new(&c, &clock, vb.pp("enc")).expect("enc");
    let dec = DecoderLayer::new(&c, &clock, vb.pp("dec")).expect("dec");
    (varmap, enc, dec)
}

#[test]
fn every_parameter_gets_a_gradient() {
    let dev = Device::Cpu;
    let (varmap, enc, dec) = build(8, 2, 16);
    let x = Tensor::randn(0f32, 1.0, (3, 5, 8), &dev).expect("x");
    let tgt = Tensor::randn(0f32, 1.0, (3, 4, 8), &dev).expect("t");
    // Two intent tokens: with a single one, softmax over one key is constant 1 and the intent attention's query and
    // key projections get exactly zero gradient (see `single_intent_token_makes_query_and_key_inert`).
    let intent = Tensor::randn(0f32, 1.0, (3, 2, 8), &dev).expect("i");
    let mem = enc.forward_t(&x, true).expect("enc");
    let y = dec
        .forward_t(&tgt, &mem, &intent, &causal_mask(4, &dev).expect("mask"), true)
        .expect("dec");
    let loss = (y * Tensor::randn(0f32, 1.0, (3, 4, 8), &dev).expect("r"))
        .and_then(|t| t.sum_all())
        .expect("loss");
    let grads = loss.backward().expect("backward");
    let data = varmap.data().lock().expect("lock");
    assert!(data.len() >= 30, "{} variables", data.len());
    for (name, var) in data.iter() {
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("{name} has no gradient"));
        let norm = g.sqr().and_then(|t| t.sum_all()?.to_scalar::<f32>()).expect("norm");
        if name.ends_with(".k.bias") {
            // A key bias shifts every score of a query by the same amount, which softmax ignores: its gradient is
            // zero in any attention (PyTorch's in_proj_bias too), up to rounding.
            assert!(norm < 1e-10, "{name}: {norm}");
        } else {
            assert!(norm > 0.0, "{name} has a zero gradient");
        }
    }
}

#[test]
fn causal_mask_and_positional_encoding() {
    let dev = Device::Cpu;
    let m: Vec<Vec<f32>> = causal_mask(3, &dev).and_then(|t| t.to_vec2()).expect("mask");
    assert_eq!(m[0][0], 0.0);
    assert!(m[0][1].is_infinite() && m[0][2].is_infinite() && m[1][2].is_infinite());
    assert_eq!(m[2], vec![0.0, 0.0, 0.0]);
    let pe: Vec<Vec<f32>> = sinusoidal_encoding(10, 52, &dev).and_then(|t| t.to_vec2()).expect("pe");
    assert_eq!(pe[0][0], 0.0);
    assert_eq!(pe[0][1], 1.0);
    assert!((pe[3][0] - 3f32.sin()).abs() < 1e-6);
    assert_ne!(pe[1], pe[2], "rows differ by time step");
}

#[test]
fn single_intent_token_makes_query_and_key_inert() {
    let dev = Device::Cpu;
    let (varmap, _, dec) = build(8, 2, 16);
    let tgt = Tensor::randn(0f32, 1.0, (2, 3, 8), &dev).expect("t");
    let mem = Tensor::randn(0f32, 1.0, (2, 4, 8), &dev).expect("m");
    let intent = Tensor::randn(0f32, 1.0, (2, 1, 8), &dev).expect("i");
    let y = dec
        .forward_t(&tgt, &mem, &intent, &causal_mask(3, &dev).expect("mask"), true)
        .expect("dec");
    let grads = y.sum_all().and_then(|l| l.backward()).expect("backward");
    let data = varmap.data().lock().expect("lock");
    let norm = |name: &str| {
        grads.get(data[name].as_tensor()).map_or(0.0, |g| {
            g.sqr().and_then(|t| t.sum_all()?.to_scalar::<f32>()).expect("n")
        })
    };
    assert_eq!(norm("dec.intent_attn.q.weight"), 0.0);
    assert_eq!(norm("dec.intent_attn.k.weight"), 0.0);
    assert!(norm("dec.intent_attn.v.weight") > 0.0);
}

#[test]
fn inference_path_equals_the_training_path_without_dropout() {
    // Inference uses candle's fused layer norm and softmax (no backward); with dropout 0 both paths compute the
    // same function.
    let dev = Device::Cpu;
    let (_, enc, dec) = build(12, 3, 20);
    let x = Tensor::randn(0f32, 1.0, (2, 6, 12), &dev).expect("x");
    let tgt = Tensor::randn(0f32, 1.0, (2, 5, 12), &dev).expect("t");
    let intent = Tensor::randn(0f32, 1.0, (2, 1, 12), &dev).expect("i");
    let mask = causal_mask(5, &dev).expect("mask");
    let run = |train: bool| {
        let mem = enc.forward_t(&x, train).expect("enc");
        dec.forward_t(&tgt, &mem, &intent, &mask, train).expect("dec")
    };
    let diff = (run(true) - run(false))
        .and_then(|d| d.abs()?.max_all()?.to_scalar::<f32>())
        .expect("diff");
    assert!(diff < 1e-5, "max difference {diff}");
}

#[test]
fn precomputed_memory_and_single_key_shortcut_give_the_same_outputs() {
    let dev = Device::Cpu;
    let (_, _, dec) = build(12, 3, 20);
    let tgt = Tensor::randn(0f32, 1.0, (2, 4, 12), &dev).expect("t");
    let mem = Tensor::randn(0f32, 1.0, (2, 6, 12), &dev).expect("m");
    let intent = Tensor::randn(0f32, 1.0, (2, 1, 12), &dev).expect("i");
    let mask = causal_mask(4, &dev).expect("mask");
    // Inference (one intent key: shortcut) against training mode without dropout (general path).
    let cached = dec
        .precompute(&mem, &intent)
        .and_then(|m| dec.forward_cached(&tgt, &m, &mask, false))
        .expect("cached");
    let general = dec.forward_t(&tgt, &mem, &intent, &mask, true).expect("general");
    let diff = (cached - general)
        .and_then(|d| d.abs()?.max_all()?.to_scalar::<f32>())
        .expect("diff");
    assert!(diff < 1e-5, "max difference {diff}");
}

#[test]
fn step_by_step_decoding_with_a_self_attention_cache_equals_the_whole_sequence() {
    let dev = Device::Cpu;
    let (_, _, dec) = build(12, 3, 20);
    let tgt = Tensor::randn(0f32, 1.0, (2, 5, 12), &dev).expect("t");
    let mem = Tensor::randn(0f32, 1.0, (2, 6, 12), &dev).expect("m");
    let intent = Tensor::randn(0f32, 1.0, (2, 2, 12), &dev).expect("i");
    let m = dec.precompute(&mem, &intent).expect("pre");
    let whole = dec
        .forward_cached(&tgt, &m, &causal_mask(5, &dev).expect("mask"), false)
        .expect("whole");
    let mut cache = SelfAttnCache::new();
    assert!(cache.is_empty());
    let mut steps = Vec::new();
    for t in 0..5 {
        let x = tgt.narrow(1, t, 1).expect("x");
        steps.push(dec.forward_step(&x, &m, &mut cache).expect("step"));
        assert_eq!(cache.len(), t + 1);
    }
    let stepped = Tensor::cat(&steps, 1).expect("cat");
    let diff = (stepped - whole)
        .and_then(|d| d.abs()?.max_all()?.to_scalar::<f32>())
        .expect("diff");
    assert!(diff < 1e-5, "max difference {diff}");
    // More than one new position at a time is refused.
    assert!(dec.forward_step(&tgt, &m, &mut SelfAttnCache::new()).is_err());
}
