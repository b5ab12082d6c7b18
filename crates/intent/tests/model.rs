//! The model's variables (the weight-file format), gradients, loss and shapes.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use intent::{bce_with_logits, group_softmax_loss, GroupSpan, IntentConfig, IntentModel};

fn tiny() -> IntentConfig {
    let mut cfg = IntentConfig::preset("cpu").expect("cpu");
    cfg.raster.size_px = 48;
    cfg.raster.resolution_m_per_px = 40.0 / 48.0;
    cfg
}

/// A tensor of `shape` with values uniform in [0, 1) drawn from a SplitMix64 stream started at `seed`, so that
/// a test sees the same inputs on every machine and every run (candle's CPU generator cannot be seeded).
fn seeded_uniform(shape: &[usize], seed: u64) -> anyhow::Result<Tensor> {
    let mut rng = seeded::SplitMix64::new(seed);
    let n: usize = shape.iter().product();
    let values: Vec<f32> = (0..n).map(|_| rng.unit_f64() as f32).collect();
    Ok(Tensor::from_vec(values, shape, &Device::Cpu)?)
}

/// A batch of `n` candidate images that differ from each other in brightness as well as in noise (the
/// candidates of one group must not all switch the same ReLUs on, or a group-wise loss cancels their gradients
/// exactly), with `n` feature rows.
fn seeded_batch(n: usize, seed: u64) -> anyhow::Result<(Tensor, Tensor)> {
    let noise = seeded_uniform(&[n, 3, 48, 48], seed)?;
    let level: Vec<f32> = (0..n).map(|i| i as f32 / n as f32).collect();
    let level = Tensor::from_vec(level, (n, 1, 1, 1), &Device::Cpu)?;
    let x = (noise * 0.5)?.broadcast_add(&level)?;
    let f = seeded_uniform(&[n, 2], seed + 1)?;
    Ok((x, f))
}

#[test]
fn variable_names_and_shapes_are_pinned() {
    let cfg = IntentConfig::preset("paper").expect("paper");
    let vm = VarMap::new();
    IntentModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).expect("model");
    let data = vm.data().lock().expect("lock");
    let mut got: Vec<(String, Vec<usize>)> = data.iter().map(|(k, v)| (k.clone(), v.dims().to_vec())).collect();
    got.sort();
    let mut want: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, (o, c, k)) in [(8, 3, 7), (8, 8, 5), (3, 8, 3)].into_iter().enumerate() {
        let p = format!("conv.blocks.{i}");
        want.push((format!("{p}.bn.bias"), vec![o]));
        want.push((format!("{p}.bn.running_mean"), vec![o]));
        want.push((format!("{p}.bn.running_var"), vec![o]));
        want.push((format!("{p}.bn.weight"), vec![o]));
        want.push((format!("{p}.conv.bias"), vec![o]));
        want.push((format!("{p}.conv.weight"), vec![o, c, k, k]));
    }
    want.push(("fc1.bias".into(), vec![100]));
    want.push(("fc1.weight".into(), vec![100, 6629]));
    want.push(("fc2.bias".into(), vec![1]));
    want.push(("fc2.weight".into(), vec![1, 100]));
    want.sort();
    assert_eq!(got, want);
}

#[test]
fn every_parameter_gets_a_gradient() -> anyhow::Result<()> {
    let cfg = tiny();
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let model = IntentModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev))?;
    training::init::init_uniform_fan_in(&vm, 7)?;
    let (x, f) = seeded_batch(4, 11)?;
    let y = Tensor::new(&[1f32, 0.0, 0.0, 1.0], &dev)?;
    let loss = bce_with_logits(&model.forward_t(&x, &f, true)?, &y)?;
    assert_every_parameter_has_a_gradient(&vm, &loss.backward()?, &[])
}

/// Every trainable variable of `vm` (all but the batch-norm running statistics and `skip`) has a finite, non-zero
/// gradient in `grads`.
fn assert_every_parameter_has_a_gradient(
    vm: &VarMap,
    grads: &candle_core::backprop::GradStore,
    skip: &[&str],
) -> anyhow::Result<()> {
    let data = vm.data().lock().map_err(|_| anyhow::anyhow!("lock"))?;
    for (name, var) in data.iter() {
        if name.contains("running") || skip.contains(&name.as_str()) {
            continue;
        }
        let g = grads
            .get(var.as_tensor())
            .ok_or_else(|| anyhow::anyhow!("{name}: no gradient"))?;
        let norm = g.sqr()?.sum_all()?.to_scalar::<f32>()?;
        assert!(norm > 0.0 && norm.is_finite(), "{name}: gradient norm {norm}");
    }
    Ok(())
}

/// A group of `len` candidates from `start`, label `label`.
fn span(start: usize, len: usize, label: usize) -> GroupSpan {
    GroupSpan { start, len, label }
}

#[test]
fn bce_is_stable_and_matches_the_formula() -> anyhow::Result<()> {
    let dev = Device::Cpu;
    let x = Tensor::new(&[-40f32, -1.0, 0.0, 2.0, 40.0], &dev)?;
    let y = Tensor::new(&[0f32, 1.0, 1.0, 0.0, 1.0], &dev)?;
    let got = bce_with_logits(&x, &y)?.to_scalar::<f32>()?;
    let want: f64 = [(-40f64, 0f64), (-1.0, 1.0), (0.0, 1.0), (2.0, 0.0), (40.0, 1.0)]
        .iter()
        .map(|&(x, y)| {
            let p = 1.0 / (1.0 + (-x).exp());
            -(y * p.max(1e-300).ln() + (1.0 - y) * (1.0 - p).max(1e-300).ln())
        })
        .sum::<f64>()
        / 5.0;
    assert!((f64::from(got) - want).abs() < 1e-5, "{got} vs {want}");
    let bad = bce_with_logits(&x, &Tensor::new(&[0f32, 1.0], &dev)?);
    assert!(bad.is_err());
    Ok(())
}

#[test]
fn group_softmax_loss_matches_the_formula_and_its_gradient() -> anyhow::Result<()> {
    let dev = Device::Cpu;
    // Two groups: [0.5, -1, 2] taken 0, and [60, -60] taken 1 (exp overflows f32 without the max shift).
    let raw = [0.5f32, -1.0, 2.0, 60.0, -60.0];
    let x = candle_core::Var::new(&raw, &dev)?;
    let spans = [span(0, 3, 0), span(3, 2, 1)];
    let loss = group_softmax_loss(x.as_tensor(), &spans)?;
    let lse = |v: &[f64]| {
        let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        m + v.iter().map(|a| (a - m).exp()).sum::<f64>().ln()
    };
    let g1 = lse(&[0.5, -1.0, 2.0]) - 0.5;
    let g2 = lse(&[60.0, -60.0]) + 60.0;
    let got = f64::from(loss.to_scalar::<f32>()?);
    assert!((got - (g1 + g2) / 2.0).abs() < 1e-4, "{got} vs {}", (g1 + g2) / 2.0);
    // d loss / d x = (softmax(x_g) - onehot(label)) / groups.
    let grad = loss
        .backward()?
        .get(x.as_tensor())
        .expect("a gradient")
        .to_vec1::<f32>()?;
    let z = lse(&[0.5, -1.0, 2.0]);
    let want = [
        ((0.5 - z).exp() - 1.0) / 2.0,
        (-1.0 - z).exp() / 2.0,
        (2.0 - z).exp() / 2.0,
        1.0 / 2.0,
        -1.0 / 2.0,
    ];
    for (g, w) in grad.iter().zip(want) {
        assert!((f64::from(*g) - w).abs() < 1e-5, "{grad:?} vs {want:?}");
    }
    // Spans outside the batch, empty spans, labels outside their span, and no span at all are refused.
    for bad in [vec![span(4, 2, 0)], vec![span(0, 0, 0)], vec![span(0, 2, 2)], vec![]] {
        assert!(group_softmax_loss(x.as_tensor(), &bad).is_err(), "{bad:?}");
    }
    Ok(())
}

#[test]
fn every_parameter_gets_a_gradient_through_the_group_loss() -> anyhow::Result<()> {
    let cfg = tiny();
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let model = IntentModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev))?;
    training::init::init_uniform_fan_in(&vm, 7)?;
    let (x, f) = seeded_batch(5, 13)?;
    let spans = [span(0, 3, 2), span(3, 2, 0)];
    let grads = group_softmax_loss(&model.forward_t(&x, &f, true)?, &spans)?.backward()?;
    // A bias shared by every candidate of a group cancels out of a softmax: its gradient is zero.
    assert_every_parameter_has_a_gradient(&vm, &grads, &["fc2.bias"])
}

#[test]
fn wrong_input_shapes_are_typed_errors() -> anyhow::Result<()> {
    let cfg = tiny();
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let model = IntentModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &dev))?;
    let x = Tensor::zeros((2, 3, 40, 40), DType::F32, &dev)?;
    let f = Tensor::zeros((2, 2), DType::F32, &dev)?;
    let err = model
        .forward_t(&x, &f, false)
        .err()
        .ok_or_else(|| anyhow::anyhow!("accepted"))?;
    assert!(err.to_string().contains("images"), "{err}");
    let x = Tensor::zeros((2, 3, 48, 48), DType::F32, &dev)?;
    let f = Tensor::zeros((2, 5), DType::F32, &dev)?;
    let err = model
        .forward_t(&x, &f, false)
        .err()
        .ok_or_else(|| anyhow::anyhow!("accepted"))?;
    assert!(err.to_string().contains("features"), "{err}");
    Ok(())
}
