//! The model: pinned variable names, every parameter trains, cached decoding equals the naive one, variants and
//! typed errors.

use std::f64::consts::PI;

use candle_core::{DType, Device, Tensor};
use trajectory::model::{l1_loss_wrapped, wrap_angles};
use trajectory::{Error, InputMask, ModelInput, OutputMode, TrajectoryConfig, TrajectoryModel, Variant};

fn input(cfg: &TrajectoryConfig, b: usize, seed: u64) -> ModelInput {
    let dev = Device::Cpu;
    let (t, s) = (cfg.history_steps, cfg.image_size_px());
    // Deterministic pseudo-random images and a straight-ish history ending at the origin.
    let n = b * t * 3 * s * s;
    let images: Vec<f32> = (0..n)
        .map(|i| (((i as u64 + 1) * 2654435761 + seed * 97) % 1000) as f32 / 1000.0)
        .collect();
    let history: Vec<f32> = (0..b)
        .flat_map(|k| {
            (0..t).flat_map(move |i| {
                let back = (t - 1 - i) as f32;
                [-(1.0 + k as f32 * 0.3) * back, 0.1 * back, 0.02 * back]
            })
        })
        .collect();
    let intent: Vec<f32> = (0..b).flat_map(|k| [8.0 - k as f32, 2.0 * k as f32 - 1.0]).collect();
    ModelInput {
        images: cfg
            .uses_images()
            .then(|| Tensor::from_vec(images, (b, t, 3, s, s), &dev).expect("images")),
        history: Tensor::from_vec(history, (b, t, 3), &dev).expect("history"),
        intent: Tensor::from_vec(intent, (b, 2), &dev).expect("intent"),
    }
}

fn future(cfg: &TrajectoryConfig, b: usize) -> Tensor {
    let n = cfg.future_steps;
    let v: Vec<f32> = (0..b)
        .flat_map(|k| (1..=n).flat_map(move |i| [i as f32 * (1.0 + k as f32 * 0.2), 0.05 * i as f32, 0.03 * i as f32]))
        .collect();
    Tensor::from_vec(v, (b, n, 3), &Device::Cpu).expect("future")
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .and_then(|d| d.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>())
        .expect("diff")
}

#[test]
fn variable_names_and_shapes_are_pinned() {
    let (varmap, _) = TrajectoryModel::fresh(&TrajectoryConfig::tiny()).expect("model");
    let data = varmap.data().lock().expect("lock");
    let mut got: Vec<String> = data
        .iter()
        .map(|(name, var)| format!("{name} {:?}", var.dims()))
        .collect();
    got.sort();
    let mut want: Vec<String> = Vec::new();
    for (i, (cin, cout, k)) in [(3, 8, 7), (8, 8, 5), (8, 3, 3)].into_iter().enumerate() {
        want.push(format!("cnn.blocks.{i}.conv.weight [{cout}, {cin}, {k}, {k}]"));
        want.push(format!("cnn.blocks.{i}.conv.bias [{cout}]"));
        for v in ["weight", "bias", "running_mean", "running_var"] {
            want.push(format!("cnn.blocks.{i}.bn.{v} [{cout}]"));
        }
    }
    // 32 px: 3 x 1 x 1 image features + 3 pose features.
    want.extend(["enc_in.weight [8, 6]", "enc_in.bias [8]"].map(String::from));
    let attn = |p: &str, want: &mut Vec<String>| {
        for m in ["q", "k", "v", "out"] {
            want.push(format!("{p}.{m}.weight [8, 8]"));
            want.push(format!("{p}.{m}.bias [8]"));
        }
    };
    let ff_norms = |p: &str, norms: usize, want: &mut Vec<String>| {
        want.extend([
            format!("{p}.ff1.weight [16, 8]"),
            format!("{p}.ff1.bias [16]"),
            format!("{p}.ff2.weight [8, 16]"),
            format!("{p}.ff2.bias [8]"),
        ]);
        for n in 1..=norms {
            want.push(format!("{p}.norm{n}.weight [8]"));
            want.push(format!("{p}.norm{n}.bias [8]"));
        }
    };
    attn("encoder.0.self_attn", &mut want);
    ff_norms("encoder.0", 2, &mut want);
    for a in ["self_attn", "cross_attn", "intent_attn"] {
        attn(&format!("decoder.0.{a}"), &mut want);
    }
    ff_norms("decoder.0", 4, &mut want);
    want.extend(
        [
            "encoder_norm.weight [8]",
            "encoder_norm.bias [8]",
            "decoder_norm.weight [8]",
            "decoder_norm.bias [8]",
            "intent.embed.weight [8, 2]",
            "intent.embed.bias [8]",
            "intent.null_token [1, 8]",
            "dec_in.weight [8, 3]",
            "dec_in.bias [8]",
            "head.weight [3, 8]",
            "head.bias [3]",
        ]
        .map(String::from),
    );
    want.sort();
    assert_eq!(got, want);

    // The no-image variant has no CNN and a 3-wide encoder input.
    let cfg = TrajectoryConfig::tiny().with_variant(Variant::NoImage);
    let (varmap, _) = TrajectoryModel::fresh(&cfg).expect("model");
    let data = varmap.data().lock().expect("lock");
    assert!(data.keys().all(|k| !k.starts_with("cnn.")));
    assert_eq!(data["enc_in.weight"].dims(), &[8, 3]);
}

#[test]
fn every_parameter_gets_a_nonzero_gradient() {
    for (variant, prefix) in [(Variant::Full, false), (Variant::NoImage, false), (Variant::Full, true)] {
        let cfg = TrajectoryConfig {
            decoder_history_prefix: prefix,
            encoder_layers: 2,
            decoder_layers: 2,
            ..TrajectoryConfig::tiny().with_variant(variant)
        };
        let (varmap, model) = TrajectoryModel::fresh(&cfg).expect("model");
        let x = input(&cfg, 3, 1);
        let fut = future(&cfg, 3);
        let pred = model.forward_t(&x, &fut, true).expect("forward");
        let loss = l1_loss_wrapped(&pred, &fut).expect("loss");
        let grads = loss.backward().expect("backward");
        let data = varmap.data().lock().expect("lock");
        let mut trained = 0;
        for (name, var) in data.iter() {
            if name.contains("running_") {
                continue; // batch-norm statistics: updated by the forward pass, not by gradients
            }
            let g = grads
                .get(var.as_tensor())
                .unwrap_or_else(|| panic!("{variant:?}: {name} has no gradient"));
            let norm = g.sqr().and_then(|t| t.sum_all()?.to_scalar::<f32>()).expect("norm");
            if name.ends_with(".k.bias") {
                // A key bias shifts all scores of a query equally; softmax ignores it (zero gradient up to rounding).
                assert!(norm < 1e-8, "{name}: {norm}");
            } else {
                assert!(norm > 0.0, "{variant:?}: {name} has a zero gradient");
                trained += 1;
            }
        }
        assert!(trained > 40, "{trained} trained variables");
    }
}

#[test]
fn cached_batched_decoding_equals_the_naive_rerun_of_everything() {
    for (output, layers, prefix) in [
        (OutputMode::Delta, 1, false),
        (OutputMode::Absolute, 2, false),
        (OutputMode::Delta, 2, true),
    ] {
        let cfg = TrajectoryConfig {
            output,
            decoder_history_prefix: prefix,
            encoder_layers: layers,
            decoder_layers: layers,
            d_model: 16,
            heads: 4,
            future_steps: 6,
            seed: 7,
            ..TrajectoryConfig::tiny()
        };
        let (_vm, model) = TrajectoryModel::fresh(&cfg).expect("model");
        let x = input(&cfg, 1, 3);
        let intents = Tensor::new(&[[8f32, 0.0], [4.0, 6.0], [3.0, -7.0]], &Device::Cpu).expect("intents");
        let cached = model.predict(&x, &intents).expect("cached");
        let naive = model.predict_naive(&x, &intents).expect("naive");
        assert_eq!(cached.dims(), &[3, 6, 3]);
        // Within 1e-5 relative to the largest coordinate (f32 rounding of positions of tens of metres).
        let scale = naive
            .abs()
            .and_then(|a| a.flatten_all()?.max(0)?.to_scalar::<f32>())
            .expect("scale")
            .max(1.0);
        let diff = max_abs_diff(&cached, &naive);
        assert!(
            diff <= 1e-5 * scale,
            "{output:?}: cached and naive differ by {diff} (scale {scale})"
        );
        // The modes differ (the intent matters), and a batch of samples gives the same as one agent with M intents.
        assert!(max_abs_diff(&cached.get(0).expect("0"), &cached.get(1).expect("1")) > 1e-4);
        let batch = ModelInput {
            images: x.images.as_ref().map(|i| Tensor::cat(&[i, i, i], 0).expect("cat")),
            history: Tensor::cat(&[&x.history, &x.history, &x.history], 0).expect("cat"),
            intent: intents.clone(),
        };
        let batched = model.predict_batch(&batch).expect("batch");
        assert!(max_abs_diff(&batched, &cached) <= 1e-5);
    }
}

#[test]
fn teacher_forcing_at_inference_matches_the_decoder_fed_its_own_outputs() {
    // Feeding the predicted poses back as the "ground truth" future reproduces the prediction: the training
    // graph and the autoregressive graph are the same function.
    for prefix in [false, true] {
        let cfg = TrajectoryConfig {
            decoder_history_prefix: prefix,
            ..TrajectoryConfig::tiny()
        };
        let (_vm, model) = TrajectoryModel::fresh(&cfg).expect("model");
        let x = input(&cfg, 1, 5);
        let pred = model.predict(&x, &x.intent).expect("predict");
        let forced = model.forward_t(&x, &pred, false).expect("forced");
        let forced = trajectory::model::wrap_headings(&forced).expect("wrap");
        assert!(max_abs_diff(&forced, &pred) <= 1e-5, "prefix {prefix}");
    }
    // The prefix changes the function.
    let on = TrajectoryConfig {
        decoder_history_prefix: true,
        ..TrajectoryConfig::tiny()
    };
    let (_a, with) = TrajectoryModel::fresh(&on).expect("model");
    let (_b, without) = TrajectoryModel::fresh(&TrajectoryConfig::tiny()).expect("model");
    let x = input(&on, 1, 5);
    let d = max_abs_diff(
        &with.predict(&x, &x.intent).expect("a"),
        &without.predict(&x, &x.intent).expect("b"),
    );
    assert!(d > 1e-5);
}

#[test]
fn variants_and_test_time_zeroing() {
    let dev = Device::Cpu;
    let cfg = TrajectoryConfig::tiny().with_variant(Variant::NoIntent);
    let (_vm, model) = TrajectoryModel::fresh(&cfg).expect("model");
    let x = input(&cfg, 1, 2);
    let intents = Tensor::new(&[[8f32, 0.0], [-3.0, 9.0]], &dev).expect("intents");
    let p = model.predict(&x, &intents).expect("predict");
    assert!(
        max_abs_diff(&p.get(0).expect("0"), &p.get(1).expect("1")) < 1e-7,
        "no-intent ignores the intent"
    );

    let cfg = TrajectoryConfig::tiny();
    let (_vm, model) = TrajectoryModel::fresh(&cfg).expect("model");
    let x = input(&cfg, 1, 2);
    let a = model.predict(&x, &x.intent).expect("a");
    let zero_img = InputMask {
        zero_images: true,
        zero_intent: false,
    }
    .apply(&x)
    .expect("mask");
    let b = model.predict(&zero_img, &zero_img.intent).expect("b");
    assert!(max_abs_diff(&a, &b) > 1e-5, "images matter to the full model");
    let zeroed = zero_img.images.as_ref().expect("images");
    assert_eq!(
        zeroed.abs().and_then(|t| t.sum_all()?.to_scalar::<f32>()).expect("sum"),
        0.0
    );
    let zero_int = InputMask {
        zero_images: false,
        zero_intent: true,
    }
    .apply(&x)
    .expect("mask");
    assert_eq!(zero_int.intent.to_vec2::<f32>().expect("v"), vec![vec![0.0, 0.0]]);
}

#[test]
fn seeded_initialisation_is_reproducible() {
    let weights = |seed| {
        let (vm, _) = TrajectoryModel::fresh(&TrajectoryConfig {
            seed,
            ..TrajectoryConfig::tiny()
        })
        .expect("m");
        let data = vm.data().lock().expect("lock");
        let mut names: Vec<_> = data.keys().cloned().collect();
        names.sort();
        names
            .iter()
            .flat_map(|n| data[n].flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("v"))
            .collect::<Vec<f32>>()
    };
    assert_eq!(weights(3), weights(3));
    assert_ne!(weights(3), weights(4));
}

#[test]
fn wrong_shapes_and_non_finite_inputs_are_typed_errors() {
    let dev = Device::Cpu;
    let cfg = TrajectoryConfig::tiny();
    let (_vm, model) = TrajectoryModel::fresh(&cfg).expect("model");
    let x = input(&cfg, 1, 1);
    let bad_hist = ModelInput {
        history: Tensor::zeros((1, 3, 3), DType::F32, &dev).expect("h"),
        ..x.clone()
    };
    assert!(matches!(
        model.encode(&bad_hist, false),
        Err(Error::Shape { what: "history", .. })
    ));
    let no_images = ModelInput {
        images: None,
        ..x.clone()
    };
    assert!(matches!(
        model.encode(&no_images, false),
        Err(Error::Shape { what: "images", .. })
    ));
    let bad_img = ModelInput {
        images: Some(Tensor::zeros((1, cfg.history_steps, 3, 30, 30), DType::F32, &dev).expect("i")),
        ..x.clone()
    };
    assert!(matches!(
        model.encode(&bad_img, false),
        Err(Error::Shape { what: "images", .. })
    ));
    let mut h = x.history.to_vec3::<f32>().expect("h");
    h[0][0][0] = f32::NAN;
    let nan = ModelInput {
        history: Tensor::new(h, &dev).expect("t"),
        ..x.clone()
    };
    assert!(matches!(
        model.predict(&nan, &x.intent),
        Err(Error::NonFinite { what: "history" })
    ));
    let inf_intent = Tensor::new(&[[f32::INFINITY, 0.0]], &dev).expect("i");
    assert!(matches!(
        model.predict(&x, &inf_intent),
        Err(Error::NonFinite { what: "intents" })
    ));
    let bad_intents = Tensor::zeros((2, 3), DType::F32, &dev).expect("i");
    assert!(matches!(
        model.predict(&x, &bad_intents),
        Err(Error::Shape { what: "intents", .. })
    ));
    let fut = Tensor::zeros((1, 2, 3), DType::F32, &dev).expect("f");
    assert!(matches!(
        model.forward_t(&x, &fut, true),
        Err(Error::Shape { what: "future", .. })
    ));
}

#[test]
fn loss_wraps_headings() {
    let dev = Device::Cpu;
    let a = Tensor::new(&[[[0f32, 0.0, (PI - 0.05) as f32]]], &dev).expect("a");
    let b = Tensor::new(&[[[0f32, 0.0, (-PI + 0.05) as f32]]], &dev).expect("b");
    // The headings are 0.1 rad apart across ±π: loss 0.1 / 3, not (2π − 0.1) / 3.
    let l = l1_loss_wrapped(&a, &b)
        .expect("loss")
        .to_scalar::<f32>()
        .expect("scalar");
    assert!((l - 0.1 / 3.0).abs() < 1e-5, "{l}");
    let w = wrap_angles(&Tensor::new(&[3.5f32, -3.5, 7.0, 0.2], &dev).expect("t"))
        .expect("wrap")
        .to_vec1::<f32>()
        .expect("vec");
    for (got, want) in w.iter().zip([3.5 - 2.0 * PI, -3.5 + 2.0 * PI, 7.0 - 2.0 * PI, 0.2]) {
        assert!((f64::from(*got) - want).abs() < 1e-5, "{got} vs {want}");
    }
    assert!(matches!(
        l1_loss_wrapped(&a, &Tensor::zeros((1, 2, 3), DType::F32, &dev).expect("z")),
        Err(Error::Shape { .. })
    ));
}

#[test]
fn weights_round_trip_and_bad_weights_are_typed_errors() {
    let cfg = TrajectoryConfig::tiny();
    let (vm, model) = TrajectoryModel::fresh(&TrajectoryConfig {
        seed: 11,
        ..cfg.clone()
    })
    .expect("m");
    let w = trajectory::model::weights(&vm).expect("weights");
    let (_vm2, copy) = TrajectoryModel::from_weights(&cfg, &w).expect("copy");
    let x = input(&cfg, 1, 4);
    let a = model.predict(&x, &x.intent).expect("a");
    let b = copy.predict(&x, &x.intent).expect("b");
    assert_eq!(max_abs_diff(&a, &b), 0.0);

    let mut missing = w.clone();
    missing.remove("head.weight");
    let err = TrajectoryModel::from_weights(&cfg, &missing).err().expect("missing");
    assert!(err.to_string().contains("head.weight"), "{err}");
    let mut wrong = w.clone();
    wrong.insert(
        "head.weight".into(),
        Tensor::zeros((3, 9), DType::F32, &Device::Cpu).expect("z"),
    );
    let err = TrajectoryModel::from_weights(&cfg, &wrong).err().expect("shape");
    assert!(
        err.to_string().contains("[3, 9]") && err.to_string().contains("[3, 8]"),
        "{err}"
    );
    let mut nan = w.clone();
    nan.insert(
        "head.bias".into(),
        Tensor::new(&[f32::NAN, 0.0, 0.0], &Device::Cpu).expect("n"),
    );
    assert!(matches!(
        TrajectoryModel::from_weights(&cfg, &nan),
        Err(Error::Checkpoint { .. })
    ));
    // A full model's file does not load into the no-image variant (the CNN tensors are extra).
    let err = TrajectoryModel::from_weights(&cfg.clone().with_variant(Variant::NoImage), &w)
        .err()
        .expect("variant");
    assert!(err.to_string().contains("cnn."), "{err}");
}
