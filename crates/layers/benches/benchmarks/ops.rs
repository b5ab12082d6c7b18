use candle_core::{DType, Device, Tensor, Var};
use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};
use layers::ops::{bn_dropout_leaky_pool, channel_stats, conv2d, max_pool2x2, PostConvParams};

/// The first block of Table I at 200×200, batch 8: conv 3→8 7×7 then the fused tail.
fn block1(c: &mut Criterion) {
    let dev = Device::Cpu;
    let x = Tensor::rand(0f32, 1.0, (8, 3, 200, 200), &dev).expect("x");
    let w = Var::from_tensor(&(Tensor::randn(0f32, 0.1, (8, 3, 7, 7), &dev).expect("w"))).expect("var");
    let b = Var::from_tensor(&Tensor::zeros(8, DType::F32, &dev).expect("b")).expect("var");
    let affine = Var::from_tensor(
        &Tensor::stack(
            &[
                Tensor::ones(8, DType::F32, &dev).expect("g"),
                Tensor::zeros(8, DType::F32, &dev).expect("b"),
            ],
            0,
        )
        .expect("a"),
    )
    .expect("var");
    let mut g = c.benchmark_group("block1_200px_b8");
    g.sample_size(10);
    g.throughput(Throughput::Elements(8));
    g.bench_function(BenchmarkId::new("conv2d_fwd", "fast"), |bn| {
        bn.iter(|| conv2d(&x, w.as_tensor(), b.as_tensor()).expect("conv"))
    });
    g.bench_function(BenchmarkId::new("conv2d_fwd", "stock"), |bn| {
        bn.iter(|| {
            x.conv2d(w.as_tensor(), 0, 1, 1, 1)
                .and_then(|y| y.broadcast_add(&b.as_tensor().reshape((1, 8, 1, 1))?))
                .expect("conv")
        })
    });
    g.bench_function(BenchmarkId::new("conv2d_fwd_bwd", "fast"), |bn| {
        bn.iter(|| {
            conv2d(&x, w.as_tensor(), b.as_tensor())
                .and_then(|y| y.sum_all()?.backward())
                .expect("bwd")
        })
    });
    g.bench_function(BenchmarkId::new("conv2d_fwd_bwd", "stock"), |bn| {
        bn.iter(|| {
            x.conv2d(w.as_tensor(), 0, 1, 1, 1)
                .and_then(|y| {
                    y.broadcast_add(&b.as_tensor().reshape((1, 8, 1, 1))?)?
                        .sum_all()?
                        .backward()
                })
                .expect("bwd")
        })
    });
    let z = conv2d(&x, w.as_tensor(), b.as_tensor()).expect("z").detach();
    let zv = Var::from_tensor(&z).expect("var");
    let params = PostConvParams {
        eps: 1e-5,
        dropout: 0.2,
        slope: 0.01,
        train: true,
        seed: 1,
    };
    g.bench_function(BenchmarkId::new("bn_drop_leaky_pool_fwd_bwd", "fast"), |bn| {
        bn.iter(|| {
            let stats = channel_stats(zv.as_tensor()).expect("stats");
            bn_dropout_leaky_pool(zv.as_tensor(), &stats, affine.as_tensor(), &params)
                .and_then(|y| y.sum_all()?.backward())
                .expect("bwd")
        })
    });
    let bn = candle_nn::BatchNorm::new(
        8,
        Tensor::zeros(8, DType::F32, &dev).expect("m"),
        Tensor::ones(8, DType::F32, &dev).expect("v"),
        affine.as_tensor().get(0).expect("g"),
        affine.as_tensor().get(1).expect("b"),
        1e-5,
    )
    .expect("bn");
    let drop = candle_nn::Dropout::new(0.2);
    g.bench_function(BenchmarkId::new("bn_drop_leaky_pool_fwd_bwd", "stock"), |bencher| {
        bencher.iter(|| {
            use candle_core::ModuleT;
            let h = bn.forward_t(zv.as_tensor(), true).expect("bn");
            let h = drop.forward_t(&h, true).expect("drop");
            candle_nn::ops::leaky_relu(&h, 0.01)
                .and_then(|h| h.max_pool2d(2)?.sum_all()?.backward())
                .expect("bwd")
        })
    });
    g.bench_function(BenchmarkId::new("max_pool_fwd_bwd", "fast"), |bn| {
        bn.iter(|| {
            max_pool2x2(zv.as_tensor())
                .and_then(|y| y.sum_all()?.backward())
                .expect("bwd")
        })
    });
    g.finish();
}

/// conv2 and conv3 of Table I on the trajectory model's 100 px history images, batch 64 (its batches of 32 carry
/// 320): rows of 43 and 19 columns, which the conv kernels widen to the input's pitch.
fn narrow_rows(c: &mut Criterion) {
    let dev = Device::Cpu;
    let mut g = c.benchmark_group("conv_narrow_rows_100px_b64");
    g.sample_size(10);
    g.throughput(Throughput::Elements(64));
    for (name, ci, co, k, side) in [("conv2", 8usize, 8usize, 5usize, 47usize), ("conv3", 8, 3, 3, 21)] {
        let x = Var::from_tensor(&Tensor::rand(0f32, 1.0, (64, ci, side, side), &dev).expect("x")).expect("var");
        let w = Var::from_tensor(&(Tensor::randn(0f32, 0.1, (co, ci, k, k), &dev).expect("w"))).expect("var");
        let b = Var::from_tensor(&Tensor::zeros(co, DType::F32, &dev).expect("b")).expect("var");
        g.bench_function(BenchmarkId::new("fwd", name), |bn| {
            bn.iter(|| conv2d(x.as_tensor(), w.as_tensor(), b.as_tensor()).expect("conv"))
        });
        g.bench_function(BenchmarkId::new("fwd_bwd", name), |bn| {
            bn.iter(|| {
                conv2d(x.as_tensor(), w.as_tensor(), b.as_tensor())
                    .and_then(|y| y.sum_all()?.backward())
                    .expect("bwd")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, block1, narrow_rows);
