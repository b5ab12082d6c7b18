//! The same inputs give the same gradient bits on any number of threads: the conv weight gradient's reduction over
//! the batch runs in a fixed order (rayon's work stealing and the core count change only the schedule).

use candle_core::{Device, Tensor, Var};
use layers::ops::conv2d;

fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = seeded::SplitMix64::new(seed);
    (0..n).map(|_| (rng.unit_f64() * 2.0 - 1.0) as f32).collect()
}

/// `(grad x, grad w, grad bias)` of `Σ conv2d(x, w, b) · r` as raw bits, on a rayon pool of `threads` threads.
fn conv_grads(threads: usize, batch: usize) -> Vec<Vec<u32>> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let dev = Device::Cpu;
        let (c, o, h, k) = (5, 7, 13, 3);
        let x = Var::from_vec(values(batch * c * h * h, 1), (batch, c, h, h), &dev).expect("x");
        let w = Var::from_vec(values(o * c * k * k, 2), (o, c, k, k), &dev).expect("w");
        let b = Var::from_vec(values(o, 3), o, &dev).expect("b");
        let ho = h - k + 1;
        let r = Tensor::from_vec(values(batch * o * ho * ho, 4), (batch, o, ho, ho), &dev).expect("r");
        let y = conv2d(x.as_tensor(), w.as_tensor(), b.as_tensor()).expect("conv");
        let grads = (y * r)
            .expect("mul")
            .sum_all()
            .expect("sum")
            .backward()
            .expect("backward");
        [&x, &w, &b]
            .iter()
            .map(|v| {
                let g = grads.get(v.as_tensor()).expect("a gradient");
                g.flatten_all()
                    .and_then(|t| t.to_vec1::<f32>())
                    .expect("values")
                    .iter()
                    .map(|f| f.to_bits())
                    .collect()
            })
            .collect()
    })
}

#[test]
fn conv_gradients_are_bit_identical_on_one_two_and_three_threads() {
    // Batches below and above the thread counts, and one that leaves a partial group.
    for batch in [1, 3, 9, 16] {
        let one = conv_grads(1, batch);
        for threads in [2, 3] {
            assert!(
                conv_grads(threads, batch) == one,
                "batch {batch}: {threads} threads differ from 1"
            );
        }
    }
}
