//! Seeded randomness: one PCG stream per scene, plus stateless hashes for per-driver, per-spot noise.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// The scene's random stream.
pub(crate) struct SimRng(Pcg64);

impl SimRng {
    /// A stream seeded from the config seed and the scene index.
    pub(crate) fn new(seed: u64, scene_index: u64) -> Self {
        SimRng(Pcg64::seed_from_u64(mix(seed, scene_index, 0x5eed)))
    }

    /// Uniform in [0, 1).
    pub(crate) fn unit(&mut self) -> f64 {
        self.0.random::<f64>()
    }

    /// Uniform in [lo, hi] (lo when the range is empty).
    pub(crate) fn range(&mut self, lo: f64, hi: f64) -> f64 {
        if hi > lo {
            lo + (hi - lo) * self.unit()
        } else {
            lo
        }
    }

    /// True with probability `p`.
    pub(crate) fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// A standard normal sample (Box-Muller).
    pub(crate) fn normal(&mut self) -> f64 {
        let u1 = self.unit().max(1e-12);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// An exponential sample with the given mean.
    pub(crate) fn exponential(&mut self, mean: f64) -> f64 {
        -mean * (1.0 - self.unit()).max(1e-12).ln()
    }

    /// A uniform index below `n` (0 when `n == 0`).
    pub(crate) fn index(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            ((self.unit() * n as f64) as usize).min(n - 1)
        }
    }
}

/// Mixing of three words: a weighted sum through the SplitMix64 finaliser ([`seeded::finalize`]).
pub(crate) fn mix(a: u64, b: u64, c: u64) -> u64 {
    seeded::finalize(
        a.wrapping_mul(seeded::GOLDEN_GAMMA)
            .wrapping_add(b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
            .wrapping_add(c.wrapping_mul(0x1656_67B1_9E37_79F9)),
    )
}

/// A stateless standard-normal-like value (sum of uniforms) from three words.
pub(crate) fn hash_normal(a: u64, b: u64, c: u64) -> f64 {
    let mut s = 0.0;
    for k in 0..4u64 {
        s += (mix(a, b, c.wrapping_add(k * 7919)) >> 11) as f64 / (1u64 << 53) as f64;
    }
    (s - 2.0) * (3.0f64).sqrt()
}
