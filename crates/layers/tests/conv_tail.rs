//! The fused block op (`conv_bn_dropout_leaky_pool`) against the composition of the ops it fuses (conv2d, channel
//! statistics, the fused tail), which `grad_check.rs` checks against finite differences: the same values, the
//! same statistics and the same gradients, value for value.

use candle_core::{Device, Tensor, Var};
use layers::ops::{self, PostConvParams};

/// Run before every test: nothing here; `lanes16.rs` includes this file and forces the 16-lane kernels instead.
#[allow(dead_code)]
fn setup() {}

fn randn(shape: &[usize], seed: u64) -> Var {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n as u64)
        .map(|i| {
            let h = seeded::mix(seed, i);
            ((h >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect();
    Var::from_tensor(&Tensor::from_vec(v, shape, &Device::Cpu).expect("tensor")).expect("var")
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().expect("flatten").to_vec1::<f32>().expect("vec")
}

/// Output, statistics and gradients `[x, w, bias, gamma, beta]` of one way of running the block.
struct Run {
    y: Vec<f32>,
    stats: Vec<f32>,
    grads: Vec<Option<Vec<f32>>>,
}

fn run(fused: bool, track_x: bool, train: bool, shape: (usize, usize, usize, usize, usize)) -> Run {
    let (b, c, o, s, k) = shape;
    let x = randn(&[b, c, s, s], 1);
    let w = randn(&[o, c, k, k], 2);
    let (bias, gamma, beta) = (randn(&[o], 3), randn(&[o], 4), randn(&[o], 5));
    let running = Tensor::stack(
        &[
            values(randn(&[o], 6).as_tensor())
                .iter()
                .map(|v| v * 0.1)
                .collect::<Vec<_>>(),
            vec![1.3f32; o],
        ]
        .map(|v| Tensor::new(v, &Device::Cpu).expect("t")),
        0,
    )
    .expect("running");
    let xt = if track_x {
        x.as_tensor().clone()
    } else {
        x.as_tensor().detach()
    };
    let params = PostConvParams {
        eps: 1e-5,
        dropout: if train { 0.3 } else { 0.0 },
        slope: 0.01,
        train,
        seed: 11,
    };
    let affine = Tensor::stack(&[gamma.as_tensor(), beta.as_tensor()], 0).expect("affine");
    let (y, stats) = if fused {
        let p3 = Tensor::stack(&[bias.as_tensor(), gamma.as_tensor(), beta.as_tensor()], 0).expect("p3");
        ops::conv_bn_dropout_leaky_pool(&xt, w.as_tensor(), &p3, (!train).then_some(&running), &params).expect("fused")
    } else {
        let z = ops::conv2d(&xt, w.as_tensor(), bias.as_tensor()).expect("conv");
        let stats = if train {
            ops::channel_stats(&z).expect("stats")
        } else {
            running.clone()
        };
        (
            ops::bn_dropout_leaky_pool(&z, &stats, &affine, &params).expect("tail"),
            stats,
        )
    };
    let r = randn(y.dims(), 7);
    let loss = (&y * r.as_tensor()).expect("mul").sum_all().expect("sum");
    let g = loss.backward().expect("backward");
    let grads = [&x, &w, &bias, &gamma, &beta]
        .iter()
        .map(|v| g.get(v.as_tensor()).map(values))
        .collect();
    Run {
        y: values(&y),
        stats: values(&stats),
        grads,
    }
}

#[test]
fn the_fused_block_equals_the_composed_ops() {
    crate::setup();
    // (batch, channels in, channels out, size, kernel): vector-wide and narrow rows, odd sizes, 1 to 5 items.
    for shape in [(2, 3, 8, 21, 7), (5, 8, 3, 13, 3), (1, 2, 4, 30, 5)] {
        for (train, track_x) in [(true, true), (true, false), (false, true)] {
            let (want, got) = (run(false, track_x, train, shape), run(true, track_x, train, shape));
            let what = format!("{shape:?} train={train} input gradient={track_x}");
            assert_eq!(got.y, want.y, "output {what}");
            assert_eq!(got.stats, want.stats, "statistics {what}");
            for (i, (g, w)) in got.grads.iter().zip(&want.grads).enumerate() {
                assert_eq!(g, w, "gradient {i} {what}");
            }
            assert_eq!(got.grads[0].is_some(), track_x, "{what}");
        }
    }
}

#[test]
fn the_fused_block_refuses_inconsistent_inputs() {
    crate::setup();
    let x = randn(&[2, 3, 12, 12], 1);
    let w = randn(&[4, 3, 3, 3], 2);
    let train = PostConvParams {
        eps: 1e-5,
        dropout: 0.2,
        slope: 0.01,
        train: true,
        seed: 1,
    };
    let p3 = randn(&[3, 4], 3);
    let err = |r: candle_core::Result<(Tensor, Tensor)>| r.err().map(|e| e.to_string()).unwrap_or_default();
    let bad_p = randn(&[2, 4], 3);
    assert!(err(ops::conv_bn_dropout_leaky_pool(
        x.as_tensor(),
        w.as_tensor(),
        bad_p.as_tensor(),
        None,
        &train
    ))
    .contains("bias; gamma; beta"));
    let running = randn(&[2, 4], 4);
    assert!(err(ops::conv_bn_dropout_leaky_pool(
        x.as_tensor(),
        w.as_tensor(),
        p3.as_tensor(),
        Some(running.as_tensor()),
        &train
    ))
    .contains("running"));
    let eval = PostConvParams { train: false, ..train };
    assert!(err(ops::conv_bn_dropout_leaky_pool(
        x.as_tensor(),
        w.as_tensor(),
        p3.as_tensor(),
        None,
        &eval
    ))
    .contains("running"));
    let short = randn(&[2, 3], 5);
    assert!(err(ops::conv_bn_dropout_leaky_pool(
        x.as_tensor(),
        w.as_tensor(),
        p3.as_tensor(),
        Some(short.as_tensor()),
        &eval
    ))
    .contains("running statistics"));
    let small = randn(&[2, 3, 3, 3], 6);
    assert!(!err(ops::conv_bn_dropout_leaky_pool(
        small.as_tensor(),
        w.as_tensor(),
        p3.as_tensor(),
        None,
        &train
    ))
    .is_empty());
}
