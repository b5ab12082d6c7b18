//! Seeded dropout for the transformer layers: the masks of a training step are a function of the epoch seed its
//! trainer sets ([`DropoutClock::reseed`]), the order of the dropout calls since, and the layer's name, so the same
//! seed gives the same masks on any machine, and a run resumed at an epoch draws what the uninterrupted run drew.
//! (candle's own `Dropout` draws from an unseeded generator.) The masks are those of the conv stack's fused
//! dropout ([`crate::ops::dropout_multipliers`]), applied with the activation before them in one op
//! ([`crate::ops::activation_dropout`]).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use candle_core::{Result, Tensor};

use crate::ops::{activation_dropout, Activation};

/// The seed and call counter that every [`SeededDropout`] of one model shares.
#[derive(Debug, Clone, Default)]
pub struct DropoutClock(Arc<(AtomicU64, AtomicU64)>);

impl DropoutClock {
    /// A clock at `seed`, no call made.
    pub fn new(seed: u64) -> DropoutClock {
        DropoutClock(Arc::new((AtomicU64::new(seed), AtomicU64::new(0))))
    }

    /// Restarts the clock at `seed` (a trainer calls it at the start of each epoch with a seed of the epoch).
    pub fn reseed(&self, seed: u64) {
        self.0 .0.store(seed, Ordering::SeqCst);
        self.0 .1.store(0, Ordering::SeqCst);
    }

    /// The current seed and the number of the next call (counting from the last reseed).
    pub(crate) fn tick(&self) -> (u64, u64) {
        let call = self.0 .1.fetch_add(1, Ordering::SeqCst);
        (self.0 .0.load(Ordering::SeqCst), call)
    }

    /// The seed of the next call's mask for the layer salted `salt`.
    fn next(&self, salt: u64) -> u64 {
        let (seed, call) = self.tick();
        seeded::mix(seeded::mix(seed, call), salt)
    }
}

/// Inverted dropout with masks from a [`DropoutClock`].
#[derive(Debug, Clone)]
pub struct SeededDropout {
    p: f32,
    salt: u64,
    clock: DropoutClock,
}

impl SeededDropout {
    /// Dropout with probability `p` for the layer `name` (its variable prefix: two layers of a model draw
    /// different masks in the same call).
    pub fn new(p: f32, clock: &DropoutClock, name: &str) -> SeededDropout {
        let salt = name
            .bytes()
            .fold(seeded::GOLDEN_GAMMA, |h, b| seeded::mix(h, u64::from(b)));
        SeededDropout {
            p,
            salt,
            clock: clock.clone(),
        }
    }

    /// `x` with each element zeroed with probability `p` and the rest scaled by `1 / (1 − p)` in training;
    /// `x` itself otherwise.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_act(x, Activation::Identity, train)
    }

    /// `act(x)` then this dropout, as one op ([`activation_dropout`]); in evaluation, `act(x)` alone. A call in
    /// training takes the clock's next mask, as [`SeededDropout::forward_t`] does.
    pub fn forward_act(&self, x: &Tensor, act: Activation, train: bool) -> Result<Tensor> {
        let (p, seed, train) = self.draw(train);
        activation_dropout(x, act, p, seed, train)
    }

    /// The `(p, seed, train)` of this call's mask, for an op that applies the dropout itself: in training with
    /// `p > 0` the clock's next seed (the clock ticks as in [`SeededDropout::forward_t`]), else no dropout.
    pub(crate) fn draw(&self, train: bool) -> (f32, u64, bool) {
        if !train || self.p <= 0.0 {
            (0.0, 0, false)
        } else {
            (self.p, self.clock.next(self.salt), true)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn mask(d: &SeededDropout) -> Vec<f32> {
        let x = Tensor::ones(4096, candle_core::DType::F32, &Device::Cpu).expect("ones");
        d.forward_t(&x, true).and_then(|t| t.to_vec1()).expect("forward")
    }

    #[test]
    fn masks_follow_the_seed_the_call_and_the_layer() {
        let clock = DropoutClock::new(7);
        let (a, b) = (
            SeededDropout::new(0.25, &clock, "enc.0"),
            SeededDropout::new(0.25, &clock, "enc.1"),
        );
        let (a1, b1, a2) = (mask(&a), mask(&b), mask(&a));
        assert!(a1 != b1 && a1 != a2, "layers and calls draw different masks");
        let dropped = a1.iter().filter(|&&v| v == 0.0).count() as f64 / a1.len() as f64;
        assert!((dropped - 0.25).abs() < 0.03, "{dropped}");
        assert!(a1.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.75).abs() < 1e-6));
        // Reseeding restarts the sequence: the same seed, the same masks in the same order.
        clock.reseed(7);
        assert_eq!((mask(&a), mask(&b), mask(&a)), (a1.clone(), b1, a2));
        clock.reseed(8);
        assert_ne!(mask(&a), a1);
        // Evaluation and p = 0 pass the input through.
        let x = Tensor::ones(8, candle_core::DType::F32, &Device::Cpu).expect("ones");
        assert_eq!(
            a.forward_t(&x, false).and_then(|t| t.to_vec1::<f32>()).expect("eval"),
            vec![1.0; 8]
        );
    }
}
