//! The dense intent model (`intent::dense`): shapes, the group assembly, gradients to every parameter through the
//! listwise loss, candidate order, refusals, and the presets.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use intent::dense::{group_logits, DenseConfig, DenseModel, SpotPixel, SPOT_FEATURES, VEHICLE_FEATURES};
use intent::group_softmax_loss;

fn uniform(shape: &[usize], seed: u64) -> Tensor {
    let mut rng = seeded::SplitMix64::new(seed);
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.unit_f64() as f32).collect();
    Tensor::from_vec(v, shape, &Device::Cpu).expect("tensor")
}

fn model(seed: u64) -> (VarMap, DenseModel) {
    let cfg = DenseConfig::preset("dense-tiny").expect("preset");
    let vm = VarMap::new();
    let m = DenseModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).expect("model");
    training::init::init_uniform_fan_in(&vm, seed).expect("init");
    (vm, m)
}

/// Opens the picture gate, as training does (at 0 the picture does not change a logit).
fn open_gate(vm: &VarMap) {
    let gate = vm.data().lock().expect("lock")["picture.gate"].clone();
    gate.set(&Tensor::new(&[0.5f32, -0.3], &Device::Cpu).expect("t"))
        .expect("set");
}

fn px(item: usize, col_px: f64, row_px: f64) -> SpotPixel {
    SpotPixel { item, col_px, row_px }
}

/// Two pictures: the first with three spots, the second with one.
fn batch() -> (Tensor, Vec<SpotPixel>, Tensor, Tensor) {
    let images = uniform(&[2, 3, 48, 48], 3);
    let spots = vec![
        px(0, 10.5, 30.0),
        px(0, 40.0, 8.25),
        px(0, 24.0, 24.0),
        px(1, 5.0, 44.0),
    ];
    (
        images,
        spots,
        uniform(&[4, SPOT_FEATURES], 4),
        uniform(&[2, VEHICLE_FEATURES], 5),
    )
}

#[test]
fn logits_per_spot_and_per_picture_assemble_into_groups() {
    let (_, m) = model(1);
    let (images, spots, sf, vf) = batch();
    let out = m.forward_t(&images, &spots, &sf, &vf, false).expect("forward");
    assert_eq!((out.spots.dims(), out.bypass.dims()), (&[4][..], &[2][..]));
    let (all, spans) = group_logits(&out, &spots, &[1, 1]).expect("groups");
    assert_eq!(all.dims(), &[6]);
    let spans: Vec<(usize, usize, usize)> = spans.iter().map(|s| (s.start, s.len, s.label)).collect();
    assert_eq!(
        spans,
        [(0, 4, 1), (4, 2, 1)],
        "three spots then the bypass; one spot then the bypass"
    );
    let v: Vec<f32> = all.to_vec1().expect("v");
    let (s, b): (Vec<f32>, Vec<f32>) = (out.spots.to_vec1().expect("s"), out.bypass.to_vec1().expect("b"));
    assert_eq!(v, [s[0], s[1], s[2], b[0], s[3], b[1]]);
    // A picture without spots is a group of its bypass alone.
    let out = m
        .forward_t(&images, &spots[..3], &sf.narrow(0, 0, 3).expect("n"), &vf, false)
        .expect("forward");
    let (_, spans) = group_logits(&out, &spots[..3], &[0, 0]).expect("groups");
    assert_eq!((spans[1].start, spans[1].len), (4, 1));
    // Refusals: spots out of picture order, a label past the bypass, a picture beyond the batch.
    let swapped = [spots[3], spots[0], spots[1], spots[2]];
    assert!(group_logits(
        &m.forward_t(&images, &swapped, &sf, &vf, false).expect("f"),
        &swapped,
        &[0, 0]
    )
    .is_err());
    let out = m.forward_t(&images, &spots, &sf, &vf, false).expect("forward");
    assert!(group_logits(&out, &spots, &[4, 0]).is_err());
    assert!(m
        .forward_t(&images, &[px(2, 1.0, 1.0)], &sf.narrow(0, 0, 1).expect("n"), &vf, false)
        .is_err());
}

#[test]
fn every_parameter_trains_through_the_listwise_loss() {
    let (vm, m) = model(2);
    let (images, spots, sf, vf) = batch();
    // At initialisation the gate is closed: only the gate itself learns what the picture adds.
    let gate = vm.data().lock().expect("lock")["picture.gate"].clone();
    assert_eq!(gate.as_tensor().to_vec1::<f32>().expect("gate"), [0.0, 0.0]);
    let out = m.forward_t(&images, &spots, &sf, &vf, true).expect("forward");
    let (all, spans) = group_logits(&out, &spots, &[2, 0]).expect("groups");
    let grads = group_softmax_loss(&all, &spans)
        .expect("loss")
        .backward()
        .expect("backward");
    let g: Vec<f32> = grads
        .get(gate.as_tensor())
        .expect("gate gradient")
        .to_vec1()
        .expect("g");
    assert!(g.iter().all(|x| x.abs() > 0.0), "{g:?}");
    // Once it has opened, every parameter receives a gradient.
    open_gate(&vm);
    let out = m.forward_t(&images, &spots, &sf, &vf, true).expect("forward");
    let (all, spans) = group_logits(&out, &spots, &[2, 0]).expect("groups");
    let loss = group_softmax_loss(&all, &spans).expect("loss");
    let grads = loss.backward().expect("backward");
    let data = vm.data().lock().expect("lock");
    let mut names: Vec<&String> = data.keys().filter(|n| !n.contains("running_")).collect();
    names.sort();
    assert!(names.len() > 40, "{names:?}");
    for name in names {
        let g = grads
            .get(data[name].as_tensor())
            .unwrap_or_else(|| panic!("{name} has no gradient"));
        let max = g
            .abs()
            .and_then(|t| t.max_all())
            .and_then(|t| t.to_scalar::<f32>())
            .expect("max");
        assert!(max > 0.0, "{name} receives a zero gradient");
    }
}

#[test]
fn the_order_of_a_picture_s_spots_only_permutes_their_logits() {
    let (vm, m) = model(3);
    open_gate(&vm);
    let (images, spots, sf, vf) = batch();
    let a: Vec<f32> = m
        .forward_t(&images, &spots, &sf, &vf, false)
        .expect("a")
        .spots
        .to_vec1()
        .expect("a");
    let order = [2usize, 0, 1, 3];
    let spots_p: Vec<SpotPixel> = order.iter().map(|&i| spots[i]).collect();
    let idx = Tensor::from_vec(order.iter().map(|&i| i as u32).collect::<Vec<_>>(), 4, &Device::Cpu).expect("i");
    let sf_p = sf.index_select(&idx, 0).expect("sf");
    let b: Vec<f32> = m
        .forward_t(&images, &spots_p, &sf_p, &vf, false)
        .expect("b")
        .spots
        .to_vec1()
        .expect("b");
    for (k, &i) in order.iter().enumerate() {
        assert!((b[k] - a[i]).abs() < 1e-5, "spot {i}: {} vs {}", b[k], a[i]);
    }
    // Where a spot is read matters: the same scalars at another pixel score differently.
    let moved = [px(0, 30.0, 12.0), spots[1], spots[2], spots[3]];
    let c: Vec<f32> = m
        .forward_t(&images, &moved, &sf, &vf, false)
        .expect("c")
        .spots
        .to_vec1()
        .expect("c");
    assert!((c[0] - a[0]).abs() > 1e-6, "the readout position changes the logit");
}

#[test]
fn wrong_shapes_and_bad_configs_are_refused_naming_the_field() {
    let (_, m) = model(4);
    let (images, spots, sf, vf) = batch();
    let small = uniform(&[2, 3, 40, 40], 6);
    let err = m.forward_t(&small, &spots, &sf, &vf, false).expect_err("40 px");
    assert!(err.to_string().contains("images"), "{err}");
    let err = m
        .forward_t(&images, &spots, &uniform(&[4, SPOT_FEATURES - 1], 7), &vf, false)
        .expect_err("7 features");
    assert!(err.to_string().contains("spot_features"), "{err}");
    let err = m
        .forward_t(&images, &spots, &sf, &uniform(&[1, VEHICLE_FEATURES], 8), false)
        .expect_err("1 row");
    assert!(err.to_string().contains("vehicle_features"), "{err}");
    let dense = DenseConfig::preset("dense").expect("dense");
    assert_eq!(
        (dense.raster.size_px, dense.raster.resolution_m_per_px),
        (400, 0.1),
        "the paper's picture"
    );
    assert_eq!((dense.deepest_stride_px(), dense.readout_stride_px), (16, 4));
    let back: DenseConfig = serde_json::from_str(&serde_json::to_string(&dense).expect("json")).expect("parse");
    assert_eq!(back, dense);
    for (edit, field) in [
        (
            DenseConfig {
                readout_stride_px: 3,
                ..dense.clone()
            },
            "readout_stride_px",
        ),
        (
            DenseConfig {
                readout_stride_px: 32,
                ..dense.clone()
            },
            "readout_stride_px",
        ),
        (
            DenseConfig {
                channels: vec![8; 7],
                ..dense.clone()
            },
            "raster.size_px",
        ),
        (
            DenseConfig {
                channels: vec![],
                ..dense.clone()
            },
            "channels",
        ),
        (
            DenseConfig {
                hidden: 0,
                ..dense.clone()
            },
            "hidden",
        ),
        // A run of another feature set (an older build's) is refused before any forward.
        (
            DenseConfig {
                spot_features: SPOT_FEATURES - 2,
                ..dense.clone()
            },
            "spot_features",
        ),
        (
            DenseConfig {
                vehicle_features: VEHICLE_FEATURES + 1,
                ..dense.clone()
            },
            "vehicle_features",
        ),
    ] {
        let err = edit.validate().expect_err(field);
        assert!(err.to_string().contains(field), "{field}: {err}");
    }
    assert!(DenseConfig::preset("huge").is_err());
    for name in DenseConfig::PRESETS {
        let cfg = DenseConfig::preset(name).expect(name);
        assert_eq!(cfg.raster.size_px as usize % cfg.deepest_stride_px(), 0, "{name}");
    }
    assert_eq!(
        DenseConfig::preset("dense-200").expect("200").raster.sensing_limit_m(),
        20.0,
        "the same window"
    );
}

#[test]
fn without_the_picture_only_the_heads_exist_and_the_scalars_decide() {
    let cfg = DenseConfig::preset("dense-scalars").expect("preset");
    assert!(!cfg.picture);
    assert_eq!(
        cfg.raster,
        DenseConfig::preset("dense-200").expect("200").raster,
        "same window, same candidates"
    );
    let vm = VarMap::new();
    let m = DenseModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).expect("model");
    training::init::init_uniform_fan_in(&vm, 5).expect("init");
    let mut names: Vec<String> = vm.data().lock().expect("lock").keys().cloned().collect();
    names.sort();
    assert!(
        names.iter().all(|n| n.starts_with("spot.") || n.starts_with("bypass.")),
        "{names:?}"
    );
    let none = Tensor::zeros((2, 0), DType::F32, &Device::Cpu).expect("none");
    let (_, spots, sf, vf) = batch();
    let out = m.forward_t(&none, &spots, &sf, &vf, true).expect("forward");
    let (all, spans) = group_logits(&out, &spots, &[2, 0]).expect("groups");
    let grads = group_softmax_loss(&all, &spans)
        .expect("loss")
        .backward()
        .expect("backward");
    for name in &names {
        assert!(
            grads.get(vm.data().lock().expect("lock")[name].as_tensor()).is_some(),
            "{name}"
        );
    }
    // The spot's own scalars and its vehicle's change its logit.
    let a: Vec<f32> = out.spots.to_vec1().expect("a");
    let other = m
        .forward_t(&none, &spots, &sf.affine(0.5, 0.1).expect("sf"), &vf, false)
        .expect("f")
        .spots
        .to_vec1::<f32>()
        .expect("b");
    assert!(a.iter().zip(&other).all(|(x, y)| (x - y).abs() > 1e-7));
    let vf2 = vf.affine(-1.0, 0.3).expect("vf");
    let moved = m.forward_t(&none, &spots, &sf, &vf2, false).expect("f");
    assert!((moved.bypass.to_vec1::<f32>().expect("b")[0] - out.bypass.to_vec1::<f32>().expect("b")[0]).abs() > 1e-7);
    // A picture is refused by the model that sees none, and an absent one by a model that sees it.
    let images = uniform(&[2, 3, 200, 200], 1);
    assert!(m
        .forward_t(&images, &spots, &sf, &vf, false)
        .expect_err("picture")
        .to_string()
        .contains("images"));
    let (_, sighted) = model(6);
    assert!(sighted.forward_t(&none, &spots, &sf, &vf, false).is_err());
}

#[test]
fn a_picture_model_warm_started_from_a_scalar_run_scores_as_that_run_until_its_gate_opens() {
    let dir = tempfile::tempdir().expect("tempdir");
    let blind_cfg = DenseConfig {
        picture: false,
        ..DenseConfig::preset("dense-tiny").expect("preset")
    };
    let blind_vm = VarMap::new();
    let blind = DenseModel::new(&blind_cfg, VarBuilder::from_varmap(&blind_vm, DType::F32, &Device::Cpu)).expect("m");
    training::init::init_uniform_fan_in(&blind_vm, 11).expect("init");
    let weights = dir.path().join("scalars.safetensors");
    training::checkpoint::save_varmap(&blind_vm, &weights).expect("save");
    let (vm, m) = model(12);
    let taken = training::checkpoint::warm_start(&vm, &weights).expect("warm start");
    assert_eq!(taken.len(), 8, "the two scalar heads' weights and biases: {taken:?}");
    assert!(taken.iter().all(|n| n.starts_with("spot.") || n.starts_with("bypass.")));
    let (images, spots, sf, vf) = batch();
    let none = Tensor::zeros((2, 0), DType::F32, &Device::Cpu).expect("none");
    let a = m.forward_t(&images, &spots, &sf, &vf, false).expect("picture");
    let b = blind.forward_t(&none, &spots, &sf, &vf, false).expect("scalars");
    assert_eq!(
        a.spots.to_vec1::<f32>().expect("a"),
        b.spots.to_vec1::<f32>().expect("b")
    );
    assert_eq!(
        a.bypass.to_vec1::<f32>().expect("a"),
        b.bypass.to_vec1::<f32>().expect("b")
    );
    // A file of another shape under a shared name is refused, naming it; one sharing no name too.
    let other = DenseConfig {
        hidden: 7,
        ..blind_cfg.clone()
    };
    let other_vm = VarMap::new();
    DenseModel::new(&other, VarBuilder::from_varmap(&other_vm, DType::F32, &Device::Cpu)).expect("m");
    let wrong = dir.path().join("other.safetensors");
    training::checkpoint::save_varmap(&other_vm, &wrong).expect("save");
    let err = training::checkpoint::warm_start(&vm, &wrong).expect_err("shapes differ");
    assert!(err.to_string().contains("fc"), "{err}");
    let unrelated = VarMap::new();
    VarBuilder::from_varmap(&unrelated, DType::F32, &Device::Cpu)
        .get((2, 2), "elsewhere.weight")
        .expect("var");
    let far = dir.path().join("far.safetensors");
    training::checkpoint::save_varmap(&unrelated, &far).expect("save");
    assert!(training::checkpoint::warm_start(&vm, &far).is_err());
}
