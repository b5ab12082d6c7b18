//! The custom ops against candle's own ops (forward and gradients, f32) and against central finite differences
//! of the candle reference in f64, on odd sizes, batch 1, batches larger than the thread count and non-contiguous
//! inputs. Error measure: max |ours − reference| / max |reference| over the tensor (normwise relative error).

use candle_core::{DType, Device, Tensor, Var};
use layers::ops::{batch_norm, channel_stats, conv2d, conv2d_padded, linear, max_pool2x2, upsample_nearest2x};
use layers::readout::{bilinear_read, ReadPoint};

/// Run before every test: nothing here; `lanes16.rs` includes this file and forces the 16-lane kernels instead.
#[allow(dead_code)]
fn setup() {}

const TOL: f64 = 1e-4;

fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
    let a: Vec<f64> = a
        .to_dtype(DType::F64)
        .and_then(|t| t.flatten_all()?.to_vec1())
        .expect("a");
    let b: Vec<f64> = b
        .to_dtype(DType::F64)
        .and_then(|t| t.flatten_all()?.to_vec1())
        .expect("b");
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-12);
    a.iter().zip(&b).fold(0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

fn randn(shape: &[usize], seed: u64) -> Tensor {
    // Deterministic pseudo-random values (SplitMix64 → uniform → roughly normal by summing 4).
    let mut rng = seeded::SplitMix64::new(seeded::mix(seed, 1));
    let mut next = || rng.unit_f64();
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| ((next() + next() + next() + next()) - 2.0) as f32)
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu).expect("tensor")
}

/// Gradients of `sum(f(inputs) * r)` with respect to every input.
fn grads(inputs: &[Tensor], r: &Tensor, f: &dyn Fn(&[Tensor]) -> Tensor) -> Vec<Tensor> {
    let vars: Vec<Var> = inputs.iter().map(|t| Var::from_tensor(t).expect("var")).collect();
    let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let y = f(&ts);
    let loss = (y * r.to_dtype(ts[0].dtype()).expect("r"))
        .expect("mul")
        .sum_all()
        .expect("sum");
    let g = loss.backward().expect("backward");
    ts.iter().map(|t| g.get(t).expect("gradient present").clone()).collect()
}

/// Central finite differences of `sum(f(inputs) * r)` in f64 with respect to input `which`.
fn fd(inputs: &[Tensor], r: &Tensor, which: usize, f: &dyn Fn(&[Tensor]) -> Tensor) -> Tensor {
    let ins: Vec<Tensor> = inputs.iter().map(|t| t.to_dtype(DType::F64).expect("f64")).collect();
    let r = r.to_dtype(DType::F64).expect("r");
    let loss = |ins: &[Tensor]| -> f64 {
        (f(ins) * &r)
            .and_then(|t| t.sum_all()?.to_scalar::<f64>())
            .expect("loss")
    };
    let base: Vec<f64> = ins[which].flatten_all().and_then(|t| t.to_vec1()).expect("vec");
    let eps = 1e-4;
    let mut out = Vec::with_capacity(base.len());
    for i in 0..base.len() {
        let probe = |d: f64| {
            let mut v = base.clone();
            v[i] += d;
            let mut ins2 = ins.clone();
            ins2[which] = Tensor::from_vec(v, ins[which].shape(), &Device::Cpu).expect("t");
            loss(&ins2)
        };
        out.push((probe(eps) - probe(-eps)) / (2.0 * eps));
    }
    Tensor::from_vec(out, ins[which].shape(), &Device::Cpu).expect("t")
}

fn check(name: &str, got: &Tensor, want: &Tensor) {
    let e = rel_err(got, want);
    assert!(e <= TOL, "{name}: relative error {e:e} > {TOL:e}");
}

#[test]
fn conv2d_matches_candle_and_finite_differences() {
    crate::setup();
    for (seed, (b, c, h, w, o, k)) in [
        (1, 3, 9, 11, 4, 3),
        (3, 2, 8, 7, 5, 5),
        (2, 1, 7, 7, 1, 7),
        (4, 3, 12, 10, 8, 7),
        (1, 8, 6, 5, 3, 1),
        // Output rows of 23 and 19 columns: full SIMD vectors plus a scalar tail in the weight gradient.
        (2, 3, 10, 29, 8, 7),
        (3, 2, 7, 21, 7, 3),
        // Widened row blocks over 20 output rows of 57 columns: 8 + 8 + 4 rows in the weight gradient, 17 + 3 in
        // the forward; rows as wide, one at a time (blocks of 8 + 8 + 4); rows one at a time in the weight
        // gradient, 14 in a block of 8 and one of 6.
        (1, 2, 22, 59, 8, 3),
        (1, 2, 22, 203, 8, 3),
        (1, 2, 20, 32, 3, 7),
    ]
    .into_iter()
    .enumerate()
    {
        let x = randn(&[b, c, h, w], seed as u64 * 3 + 1);
        let wt = (randn(&[o, c, k, k], seed as u64 * 3 + 2) * 0.3).expect("w");
        let bias = randn(&[o], seed as u64 * 3 + 3);
        let ours = |t: &[Tensor]| conv2d(&t[0], &t[1], &t[2]).expect("ours");
        let stock = |t: &[Tensor]| {
            t[0].conv2d(&t[1], 0, 1, 1, 1)
                .and_then(|y| y.broadcast_add(&t[2].reshape((1, (), 1, 1))?))
                .expect("stock")
        };
        let inputs = [x, wt, bias];
        let y = ours(&inputs);
        check("conv2d forward", &y, &stock(&inputs));
        let r = randn(y.dims(), 99 + seed as u64);
        let g_ours = grads(&inputs, &r, &ours);
        let g_stock = grads(&inputs, &r, &stock);
        for (i, name) in ["input", "weight", "bias"].iter().enumerate() {
            check(
                &format!("conv2d grad {name} vs candle (case {seed})"),
                &g_ours[i],
                &g_stock[i],
            );
            if inputs[i].elem_count() <= 400 {
                check(
                    &format!("conv2d grad {name} vs finite differences (case {seed})"),
                    &g_ours[i],
                    &fd(&inputs, &r, i, &ours),
                );
            }
        }
    }
}

#[test]
fn padded_conv2d_matches_candle_and_finite_differences() {
    crate::setup();
    // (batch, channels, height, width, outputs, kernel, padding): rows narrower than a vector, wider with a tail,
    // a padding of K − 1 (the input gradient reads the output gradient unpadded), and a padding as wide as the
    // kernel (wider than K − 1: the input gradient is cropped from the padded input's). The input gradient's
    // correlation has one output plane per input channel: 4 and 3 channels on rows of 40 and 30 columns run its
    // 3 × 3 tiles of a constant side (4 planes × 2 vectors; 3 × 3 on AVX2); a 1 × 1 kernel with a padding crops.
    for (seed, (b, c, h, w, o, k, pad)) in [
        (2, 3, 6, 5, 4, 3, 1),
        (1, 2, 9, 21, 5, 3, 1),
        (2, 4, 7, 11, 3, 5, 2),
        (2, 2, 5, 9, 3, 3, 2),
        (1, 4, 6, 40, 4, 3, 2),
        (1, 3, 8, 30, 4, 3, 1),
        (1, 2, 5, 9, 3, 1, 1),
        (1, 1, 4, 4, 2, 3, 3),
    ]
    .into_iter()
    .enumerate()
    {
        let x = randn(&[b, c, h, w], seed as u64 * 5 + 1);
        let wt = (randn(&[o, c, k, k], seed as u64 * 5 + 2) * 0.3).expect("w");
        let bias = randn(&[o], seed as u64 * 5 + 3);
        let ours = |t: &[Tensor]| conv2d_padded(&t[0], &t[1], &t[2], pad).expect("ours");
        let stock = |t: &[Tensor]| {
            t[0].conv2d(&t[1], pad, 1, 1, 1)
                .and_then(|y| y.broadcast_add(&t[2].reshape((1, (), 1, 1))?))
                .expect("stock")
        };
        let inputs = [x, wt, bias];
        let y = ours(&inputs);
        check(&format!("padded conv2d forward (case {seed})"), &y, &stock(&inputs));
        let r = randn(y.dims(), 199 + seed as u64);
        let g_ours = grads(&inputs, &r, &ours);
        let g_stock = grads(&inputs, &r, &stock);
        for (i, name) in ["input", "weight", "bias"].iter().enumerate() {
            check(
                &format!("padded conv2d grad {name} vs candle (case {seed})"),
                &g_ours[i],
                &g_stock[i],
            );
            if inputs[i].elem_count() <= 400 {
                check(
                    &format!("padded conv2d grad {name} vs finite differences (case {seed})"),
                    &g_ours[i],
                    &fd(&inputs, &r, i, &ours),
                );
            }
        }
    }
}

#[test]
fn conv2d_rejects_shapes_that_do_not_fit() {
    crate::setup();
    let x = randn(&[1, 2, 4, 4], 1);
    let b = randn(&[3], 2);
    // Channels that differ, a kernel larger than the padded input, and a padding that overflows.
    for (w, pad) in [
        (randn(&[3, 1, 3, 3], 3), 0),
        (randn(&[3, 2, 7, 7], 4), 1),
        (randn(&[3, 2, 3, 3], 5), usize::MAX),
    ] {
        let err = conv2d_padded(&x, &w, &b, pad).expect_err("a conv that does not fit");
        assert!(err.to_string().contains("conv2d"), "{err}");
    }
}

#[test]
fn conv2d_non_contiguous_input() {
    crate::setup();
    let x = randn(&[2, 3, 11, 9], 5).transpose(2, 3).expect("t"); // [2, 3, 9, 11], strided
    assert!(!x.is_contiguous());
    let w = randn(&[4, 3, 3, 3], 6);
    let b = randn(&[4], 7);
    let y = conv2d(&x, &w, &b).expect("ours");
    let want = x
        .contiguous()
        .expect("c")
        .conv2d(&w, 0, 1, 1, 1)
        .expect("c")
        .broadcast_add(&b.reshape((1, 4, 1, 1)).expect("r"))
        .expect("b");
    check("conv2d non-contiguous", &y, &want);
}

#[test]
fn conv2d_skips_the_gradient_of_an_untracked_input() {
    crate::setup();
    let x = randn(&[2, 3, 8, 8], 8); // plain tensor: no gradient wanted
    let w = Var::from_tensor(&randn(&[4, 3, 3, 3], 9)).expect("var");
    let b = Var::from_tensor(&randn(&[4], 10)).expect("var");
    let g = conv2d(&x, w.as_tensor(), b.as_tensor())
        .and_then(|y| y.sum_all()?.backward())
        .expect("backward");
    assert!(g.get(&x).is_none());
    assert!(g.get(w.as_tensor()).is_some() && g.get(b.as_tensor()).is_some());
}

#[test]
fn max_pool_matches_candle_and_finite_differences() {
    crate::setup();
    for (seed, dims) in [[1, 1, 7, 9], [3, 2, 8, 6], [4, 3, 5, 5]].into_iter().enumerate() {
        let x = randn(&dims, 20 + seed as u64);
        let ours = |t: &[Tensor]| max_pool2x2(&t[0]).expect("ours");
        let stock = |t: &[Tensor]| t[0].max_pool2d(2).expect("stock");
        let y = ours(std::slice::from_ref(&x));
        check("max_pool forward", &y, &stock(std::slice::from_ref(&x)));
        let r = randn(y.dims(), 30 + seed as u64);
        check(
            &format!("max_pool grad vs finite differences {dims:?}"),
            &grads(std::slice::from_ref(&x), &r, &ours)[0],
            &fd(std::slice::from_ref(&x), &r, 0, &ours),
        );
        if dims[2] % 2 == 0 && dims[3] % 2 == 0 {
            // candle 0.11.1's own max_pool2d backward (upsample, compare, average-pool the mask) scales every
            // gradient by 1/(k·k): it is 4x too small for 2x2 windows, as the finite differences above show.
            // Its upsampling only covers even sizes.
            let candle_scaled = (grads(std::slice::from_ref(&x), &r, &stock)[0].clone() * 4.0).expect("scale");
            check(
                "max_pool grad vs 4 x candle's",
                &grads(&[x], &r, &ours)[0],
                &candle_scaled,
            );
        }
    }
}

#[test]
fn linear_matches_candle_and_finite_differences() {
    crate::setup();
    // 2-D and 3-D inputs; a size large enough for a multithreaded gemm too.
    for (seed, (x_dims, n_out)) in [(vec![5, 7], 3), (vec![2, 4, 6], 5), (vec![3, 40, 64], 96)]
        .into_iter()
        .enumerate()
    {
        let k = *x_dims.last().expect("dims");
        let (x, w, b) = (
            randn(&x_dims, 70 + seed as u64),
            (randn(&[n_out, k], 80 + seed as u64) * 0.3).expect("w"),
            randn(&[n_out], 90 + seed as u64),
        );
        let ours =
            |t: &[Tensor]| linear(&candle_nn::Linear::new(t[1].clone(), Some(t[2].clone())), &t[0]).expect("ours");
        let stock = |t: &[Tensor]| {
            use candle_core::Module;
            candle_nn::Linear::new(t[1].clone(), Some(t[2].clone()))
                .forward(&t[0])
                .expect("stock")
        };
        let inputs = [x, w, b];
        let y = ours(&inputs);
        check("linear forward", &y, &stock(&inputs));
        let r = randn(y.dims(), 100 + seed as u64);
        let got = grads(&inputs, &r, &ours);
        let want = grads(&inputs, &r, &stock);
        for (which, name) in ["x", "weight", "bias"].iter().enumerate() {
            check(
                &format!("linear grad {name} vs candle {x_dims:?}"),
                &got[which],
                &want[which],
            );
            if x_dims.iter().product::<usize>() < 100 {
                check(
                    &format!("linear grad {name} vs finite differences {x_dims:?}"),
                    &got[which],
                    &fd(&inputs, &r, which, &ours),
                );
            }
        }
    }
}

#[test]
fn upsampling_matches_candle_and_finite_differences() {
    crate::setup();
    for (seed, dims) in [[1, 1, 3, 5], [3, 2, 4, 4], [5, 3, 1, 2]].into_iter().enumerate() {
        let x = randn(&dims, 40 + seed as u64);
        let ours = |t: &[Tensor]| upsample_nearest2x(&t[0]).expect("ours");
        let stock = |t: &[Tensor]| {
            let (_, _, h, w) = t[0].dims4().expect("4-D");
            t[0].upsample_nearest2d(2 * h, 2 * w).expect("stock")
        };
        let y = ours(std::slice::from_ref(&x));
        assert_eq!(y.dims(), &[dims[0], dims[1], 2 * dims[2], 2 * dims[3]]);
        check("upsample forward", &y, &stock(std::slice::from_ref(&x)));
        let r = randn(y.dims(), 50 + seed as u64);
        check(
            &format!("upsample grad vs finite differences {dims:?}"),
            &grads(std::slice::from_ref(&x), &r, &ours)[0],
            &fd(std::slice::from_ref(&x), &r, 0, &ours),
        );
        check(
            "upsample grad vs candle's",
            &grads(std::slice::from_ref(&x), &r, &ours)[0],
            &grads(&[x], &r, &stock)[0],
        );
    }
}

#[test]
fn the_f32_bilinear_read_matches_the_f64_path_and_finite_differences() {
    crate::setup();
    let x = randn(&[3, 4, 5, 6], 60);
    let points: Vec<ReadPoint> = [
        (0, 3.3, 5.1),
        (2, 7.9, 0.2),
        (2, 7.9, 0.2),
        (1, 23.0, 19.0),
        (0, -4.0, 30.0),
    ]
    .iter()
    .map(|&(item, col_px, row_px)| ReadPoint { item, col_px, row_px })
    .collect();
    let read = |t: &[Tensor]| bilinear_read(&t[0], &points, 4.0).expect("read");
    let y = read(std::slice::from_ref(&x));
    assert_eq!(y.dims(), &[5, 4]);
    check(
        "bilinear read f32 vs f64",
        &y,
        &read(&[x.to_dtype(DType::F64).expect("f64")]),
    );
    let r = randn(y.dims(), 61);
    check(
        "bilinear read grad vs finite differences",
        &grads(std::slice::from_ref(&x), &r, &read)[0],
        &fd(std::slice::from_ref(&x), &r, 0, &read),
    );
    // A non-contiguous map reads the same.
    let t = x
        .transpose(2, 3)
        .expect("t")
        .contiguous()
        .expect("c")
        .transpose(2, 3)
        .expect("back");
    check("bilinear read of a strided map", &read(&[t]), &y);
}

#[test]
fn batch_norm_train_and_eval_match_finite_differences() {
    crate::setup();
    for (seed, dims) in [[2, 3, 5, 4], [1, 2, 3, 7], [5, 4, 2, 2]].into_iter().enumerate() {
        let x = randn(&dims, 40 + seed as u64).affine(2.0, 3.0).expect("x");
        let c = dims[1];
        let affine =
            Tensor::stack(&[randn(&[c], 50).affine(0.5, 1.0).expect("g"), randn(&[c], 51)], 0).expect("affine");
        for train in [true, false] {
            let running = Tensor::stack(
                &[
                    randn(&[c], 52),
                    randn(&[c], 53).abs().and_then(|t| t.affine(1.0, 0.5)).expect("v"),
                ],
                0,
            )
            .expect("s");
            let f = move |t: &[Tensor]| {
                let stats = if train {
                    channel_stats(&t[0]).expect("stats")
                } else {
                    running.to_dtype(t[0].dtype()).expect("dt")
                };
                batch_norm(&t[0], &stats, &t[1], 1e-5, train).expect("bn")
            };
            let inputs = [x.clone(), affine.clone()];
            let y = f(&inputs);
            let r = randn(y.dims(), 60 + seed as u64);
            // The f64 run takes the candle fallback path: an independent reference for the forward pass too.
            let y64 = f(&[
                x.to_dtype(DType::F64).expect("f64"),
                affine.to_dtype(DType::F64).expect("f64"),
            ]);
            check(&format!("batch_norm forward (train {train})"), &y, &y64);
            let g = grads(&inputs, &r, &f);
            check(
                &format!("batch_norm grad input (train {train})"),
                &g[0],
                &fd(&inputs, &r, 0, &f),
            );
            check(
                &format!("batch_norm grad affine (train {train})"),
                &g[1],
                &fd(&inputs, &r, 1, &f),
            );
        }
    }
}

#[test]
fn fused_post_conv_matches_the_composition_and_finite_differences() {
    crate::setup();
    use layers::ops::{bn_dropout_leaky_pool, dropout_multipliers, PostConvParams};
    for (seed, dims) in [[2, 3, 6, 8], [1, 2, 7, 5], [5, 2, 4, 4]].into_iter().enumerate() {
        let x = randn(&dims, 70 + seed as u64).affine(1.5, 0.5).expect("x");
        let c = dims[1];
        let affine = Tensor::stack(&[randn(&[c], 71).affine(0.5, 1.0).expect("g"), randn(&[c], 72)], 0).expect("a");
        let running = Tensor::stack(
            &[
                randn(&[c], 73),
                randn(&[c], 74).abs().and_then(|t| t.affine(1.0, 0.5)).expect("v"),
            ],
            0,
        )
        .expect("s");
        for (train, dropout) in [(true, 0.0), (true, 0.3), (false, 0.3)] {
            let params = PostConvParams {
                eps: 1e-5,
                dropout,
                slope: 0.01,
                train,
                seed: 1234 + seed as u64,
            };
            let stats_of = |t: &Tensor| {
                if train {
                    channel_stats(t).expect("stats")
                } else {
                    running.to_dtype(t.dtype()).expect("dt")
                }
            };
            let fused = |t: &[Tensor]| bn_dropout_leaky_pool(&t[0], &stats_of(&t[0]), &t[1], &params).expect("fused");
            let mask = dropout_multipliers(x.shape(), &params).expect("mask");
            let composed = |t: &[Tensor]| {
                let h = batch_norm(&t[0], &stats_of(&t[0]), &t[1], 1e-5, train).expect("bn");
                let h = if train { (h * &mask).expect("mask") } else { h };
                max_pool2x2(&candle_nn::ops::leaky_relu(&h, 0.01).expect("leaky")).expect("pool")
            };
            let inputs = [x.clone(), affine.clone()];
            let y = fused(&inputs);
            let what = format!("{dims:?} train {train} dropout {dropout}");
            check(&format!("post_conv forward {what}"), &y, &composed(&inputs));
            let r = randn(y.dims(), 80 + seed as u64);
            let g = grads(&inputs, &r, &fused);
            let gc = grads(&inputs, &r, &composed);
            check(&format!("post_conv grad input vs composition {what}"), &g[0], &gc[0]);
            check(&format!("post_conv grad affine vs composition {what}"), &g[1], &gc[1]);
            check(
                &format!("post_conv grad input vs finite differences {what}"),
                &g[0],
                &fd(&inputs, &r, 0, &fused),
            );
            check(
                &format!("post_conv grad affine vs finite differences {what}"),
                &g[1],
                &fd(&inputs, &r, 1, &fused),
            );
        }
    }
}

#[test]
fn dropout_mask_is_seeded_and_has_the_right_rate() {
    crate::setup();
    use layers::ops::{dropout_multipliers, PostConvParams};
    let shape = candle_core::Shape::from((4, 8, 50, 50));
    let p = PostConvParams {
        eps: 1e-5,
        dropout: 0.2,
        slope: 0.01,
        train: true,
        seed: 7,
    };
    let a: Vec<f32> = dropout_multipliers(&shape, &p)
        .and_then(|t| t.flatten_all()?.to_vec1())
        .expect("mask");
    let b: Vec<f32> = dropout_multipliers(&shape, &p)
        .and_then(|t| t.flatten_all()?.to_vec1())
        .expect("mask");
    let c: Vec<f32> = dropout_multipliers(&shape, &PostConvParams { seed: 8, ..p })
        .and_then(|t| t.flatten_all()?.to_vec1())
        .expect("m");
    assert_eq!(a, b);
    assert_ne!(a, c);
    let dropped = a.iter().filter(|&&v| v == 0.0).count() as f64 / a.len() as f64;
    assert!((dropped - 0.2).abs() < 0.01, "dropped {dropped}");
    assert!(a.iter().all(|&v| v == 0.0 || (v - 1.25).abs() < 1e-6));
}

#[test]
fn activation_dropout_matches_candle_and_finite_differences() {
    crate::setup();
    use layers::ops::{activation_dropout, dropout_multipliers, Activation, PostConvParams};
    // A tiny tensor, one with a tail off the groups of four, one above the parallel threshold.
    let cases = [(vec![3usize, 5], 0.0f32), (vec![2, 4, 37], 0.3), (vec![64, 1100], 0.14)];
    for act in [
        Activation::Identity,
        Activation::Relu,
        Activation::GeluErf,
        Activation::LeakyRelu { slope: 0.01 },
    ] {
        for (seed, (dims, p)) in cases.iter().enumerate() {
            let params = PostConvParams {
                eps: 0.0,
                dropout: *p,
                slope: 0.0,
                train: true,
                seed: 40 + seed as u64,
            };
            let ours = |t: &[Tensor]| activation_dropout(&t[0], act, params.dropout, params.seed, true).expect("ours");
            let stock = |t: &[Tensor]| {
                let h = match act {
                    Activation::Identity => t[0].clone(),
                    Activation::Relu => t[0].relu().expect("relu"),
                    Activation::GeluErf => t[0].gelu_erf().expect("gelu"),
                    Activation::LeakyRelu { slope } => {
                        candle_nn::ops::leaky_relu(&t[0], f64::from(slope)).expect("leaky")
                    }
                };
                let m = dropout_multipliers(t[0].shape(), &params)
                    .and_then(|m| m.to_dtype(t[0].dtype()))
                    .expect("mask");
                (h * m).expect("mul")
            };
            let inputs = [randn(dims, 110 + seed as u64)];
            let y = ours(&inputs);
            check(&format!("{act:?} forward {dims:?}"), &y, &stock(&inputs));
            let r = randn(y.dims(), 120 + seed as u64);
            let got = grads(&inputs, &r, &ours);
            check(
                &format!("{act:?} grad vs candle {dims:?}"),
                &got[0],
                &grads(&inputs, &r, &stock)[0],
            );
            if dims.iter().product::<usize>() < 400 {
                check(
                    &format!("{act:?} grad vs finite differences {dims:?}"),
                    &got[0],
                    &fd(&inputs, &r, 0, &stock),
                );
            }
        }
    }
}

/// Attention composed of candle ops (any dtype): queries `[B, Tq, H·dh]`, split-head keys and values.
fn composed_attention(
    t: &[Tensor],
    heads: usize,
    mask: Option<&Tensor>,
    params: &layers::ops::PostConvParams,
) -> Tensor {
    let (q, k, v) = (&t[0], &t[1], &t[2]);
    let (b, tq, d) = q.dims3().expect("q");
    let dh = d / heads;
    let run = || -> candle_core::Result<Tensor> {
        let qs = q.reshape((b, tq, heads, dh))?.transpose(1, 2)?.contiguous()?;
        let mut s = (qs.matmul(&k.t()?)? * (1.0 / (dh as f64).sqrt()))?;
        if let Some(m) = mask {
            s = s.broadcast_add(&m.to_dtype(q.dtype())?)?;
        }
        let p = candle_nn::ops::softmax(&s, candle_core::D::Minus1)?;
        let p = if params.dropout > 0.0 {
            (&p * layers::ops::dropout_multipliers(p.shape(), params)?.to_dtype(q.dtype())?)?
        } else {
            p
        };
        p.matmul(v)?.transpose(1, 2)?.reshape((b, tq, d))
    };
    run().expect("composed attention")
}

#[test]
fn attention_matches_the_composed_ops_and_finite_differences() {
    crate::setup();
    use layers::ops::{attention, PostConvParams};
    use layers::transformer::causal_mask;
    // (batch, heads, queries, keys, head width, causal mask, dropout): one key, a causal square, the trajectory
    // model's shape with dropout, and a batch large enough for the parallel path.
    let cases = [
        (1usize, 1usize, 1usize, 1usize, 3usize, false, 0.0f32),
        (2, 2, 4, 4, 3, true, 0.0),
        (2, 3, 5, 1, 2, false, 0.3),
        (3, 4, 10, 10, 13, true, 0.25),
        (12, 4, 16, 16, 16, false, 0.1),
    ];
    for (seed, &(b, h, tq, tk, dh, causal, p)) in cases.iter().enumerate() {
        let s = seed as u64;
        let inputs = [
            randn(&[b, tq, h * dh], 130 + s),
            randn(&[b, h, tk, dh], 140 + s),
            randn(&[b, h, tk, dh], 150 + s),
        ];
        let mask = causal.then(|| causal_mask(tq, &Device::Cpu).expect("mask"));
        let params = PostConvParams {
            eps: 0.0,
            dropout: p,
            slope: 0.0,
            train: true,
            seed: 160 + s,
        };
        let ours =
            |t: &[Tensor]| attention(&t[0], &t[1], &t[2], h, mask.as_ref(), (p, params.seed, true)).expect("ours");
        let stock = |t: &[Tensor]| composed_attention(t, h, mask.as_ref(), &params);
        let y = ours(&inputs);
        let case = format!("b {b} h {h} tq {tq} tk {tk} dh {dh} causal {causal} p {p}");
        check(&format!("attention forward, {case}"), &y, &stock(&inputs));
        // f64 inputs take the op's composed fallback (the path of other devices and dtypes).
        let inputs_f64: Vec<Tensor> = inputs.iter().map(|t| t.to_dtype(DType::F64).expect("f64")).collect();
        check(&format!("attention fallback forward, {case}"), &ours(&inputs_f64), &y);
        let r = randn(y.dims(), 170 + s);
        let got = grads(&inputs, &r, &ours);
        let want = grads(&inputs, &r, &stock);
        let fallback = grads(&inputs_f64, &r, &ours);
        for (which, name) in ["q", "k", "v"].iter().enumerate() {
            check(
                &format!("attention grad {name} vs candle, {case}"),
                &got[which],
                &want[which],
            );
            check(
                &format!("attention fallback grad {name}, {case}"),
                &fallback[which],
                &want[which],
            );
            if b * tq * h * dh < 400 {
                check(
                    &format!("attention grad {name} vs finite differences, {case}"),
                    &got[which],
                    &fd(&inputs, &r, which, &stock),
                );
            }
        }
    }
}

#[test]
fn layer_norm_matches_candle_and_finite_differences() {
    crate::setup();
    use layers::ops::layer_norm;
    // Rows of the trajectory model's width, a width of 1, and more rows than one parallel block.
    for (seed, dims) in [vec![3usize, 7], vec![2, 5, 1], vec![4, 10, 52], vec![600, 52]]
        .into_iter()
        .enumerate()
    {
        let d = *dims.last().expect("dims");
        let s = seed as u64;
        let inputs = [randn(&dims, 180 + s), randn(&[d], 190 + s), randn(&[d], 200 + s)];
        let ours = |t: &[Tensor]| layer_norm(&t[0], &t[1], &t[2], 1e-5).expect("ours");
        let stock = |t: &[Tensor]| candle_nn::ops::layer_norm_slow(&t[0], &t[1], &t[2], 1e-5).expect("stock");
        let y = ours(&inputs);
        check(&format!("layer norm forward {dims:?}"), &y, &stock(&inputs));
        let r = randn(y.dims(), 210 + s);
        let got = grads(&inputs, &r, &ours);
        let want = grads(&inputs, &r, &stock);
        for (which, name) in ["x", "weight", "bias"].iter().enumerate() {
            check(
                &format!("layer norm grad {name} vs candle {dims:?}"),
                &got[which],
                &want[which],
            );
            if dims.iter().product::<usize>() < 100 && d > 1 {
                check(
                    &format!("layer norm grad {name} vs finite differences {dims:?}"),
                    &got[which],
                    &fd(&inputs, &r, which, &stock),
                );
            }
        }
    }
}

#[test]
fn feed_forward_matches_the_composed_ops_and_finite_differences() {
    crate::setup();
    use layers::ops::{activation_dropout, feed_forward, Activation};
    // A tiny block (finite differences) and one above the gemm's and the activation's parallel thresholds.
    let cases = [
        ((vec![2usize, 3, 5], 7usize, 4usize), 0.3f32),
        ((vec![16, 10, 24], 300, 24), 0.14),
    ];
    for act in [Activation::Relu, Activation::GeluErf] {
        for (case, ((xd, d_ff, d_out), p)) in cases.iter().enumerate() {
            let d = *xd.last().expect("d");
            let seed = 70 + case as u64;
            let ours = |t: &[Tensor]| {
                feed_forward(&t[0], (&t[1], &t[2]), (&t[3], &t[4]), act, (*p, seed, true)).expect("ours")
            };
            let composed = |t: &[Tensor]| {
                let lin = |x: &Tensor, w: &Tensor, b: &Tensor| x.broadcast_matmul(&w.t()?)?.broadcast_add(b);
                let h = lin(&t[0], &t[1], &t[2]).expect("ff1");
                let a = activation_dropout(&h, act, *p, seed, true).expect("act");
                lin(&a, &t[3], &t[4]).expect("ff2")
            };
            let s = 200 + 10 * case as u64;
            let inputs = [
                randn(xd, s),
                (randn(&[*d_ff, d], s + 1) * 0.3).expect("w1"),
                randn(&[*d_ff], s + 2),
                (randn(&[*d_out, *d_ff], s + 3) * 0.3).expect("w2"),
                randn(&[*d_out], s + 4),
            ];
            let y = ours(&inputs);
            check(&format!("{act:?} forward {xd:?}"), &y, &composed(&inputs));
            let r = randn(y.dims(), s + 5);
            let got = grads(&inputs, &r, &ours);
            let want = grads(&inputs, &r, &composed);
            for (i, name) in ["x", "w1", "b1", "w2", "b2"].iter().enumerate() {
                check(&format!("{act:?} grad {name} vs composed {xd:?}"), &got[i], &want[i]);
                if case == 0 {
                    check(
                        &format!("{act:?} grad {name} vs finite differences {xd:?}"),
                        &got[i],
                        &fd(&inputs, &r, i, &composed),
                    );
                }
            }
        }
    }
}

#[test]
fn feed_forward_skips_an_untracked_input_and_rejects_weights_that_do_not_chain() {
    crate::setup();
    use layers::ops::{feed_forward, Activation};
    let x = randn(&[3, 5], 1);
    let w1 = Var::from_tensor(&randn(&[6, 5], 2)).expect("w1");
    let b1 = randn(&[6], 3);
    let w2 = randn(&[4, 6], 4);
    let b2 = randn(&[4], 5);
    let y = feed_forward(&x, (w1.as_tensor(), &b1), (&w2, &b2), Activation::Relu, (0.0, 0, false)).expect("y");
    let g = y.sum_all().and_then(|l| l.backward()).expect("backward");
    assert!(g.get(&x).is_none() && g.get(w1.as_tensor()).is_some());
    let bad = randn(&[4, 7], 6);
    let e = feed_forward(
        &x,
        (w1.as_tensor(), &b1),
        (&bad, &b2),
        Activation::Relu,
        (0.0, 0, false),
    );
    let msg = e.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(msg.contains("feed_forward") && msg.contains("do not chain"), "{msg}");
}
