//! Streaming means with a normal-approximation 95% confidence interval.

use serde::{Deserialize, Serialize};

use crate::Z95;

/// A sample mean with its sample standard deviation and 95% confidence interval.
///
/// The interval is the normal approximation `mean ∓ z · s / √n`, with `z` = [`Z95`] (≈ 1.96) and `s` the sample
/// standard deviation (divisor `n − 1`). It is the interval of the paper's figures; for fewer than about 30
/// samples it is narrower than a Student-t interval. Undefined quantities are NaN: everything with `n = 0`, the
/// standard deviation and interval with `n = 1`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    /// Number of samples.
    pub n: u64,
    /// Sample mean.
    pub mean: f64,
    /// Sample standard deviation (divisor `n − 1`).
    pub std_dev: f64,
    /// Lower bound of the 95% interval, `mean − z·s/√n`.
    pub ci95_lo: f64,
    /// Upper bound of the 95% interval, `mean + z·s/√n`.
    pub ci95_hi: f64,
}

/// A numerically stable streaming mean and variance (Welford's update; Chan et al.'s formula to merge).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RunningMean {
    n: u64,
    mean: f64,
    /// Sum of squared deviations from the mean.
    m2: f64,
}

impl RunningMean {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sample. The caller guarantees it is finite (every public metric checks its inputs first).
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let delta = x - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (x - self.mean);
    }

    /// Adds the samples of `other`.
    pub fn merge(&mut self, other: &Self) {
        if other.n == 0 {
            return;
        }
        if self.n == 0 {
            *self = *other;
            return;
        }
        let n = self.n + other.n;
        let delta = other.mean - self.mean;
        let (na, nb) = (self.n as f64, other.n as f64);
        self.mean += delta * nb / n as f64;
        self.m2 += other.m2 + delta * delta * na * nb / n as f64;
        self.n = n;
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The mean, standard deviation and 95% interval (see [`MeanCi`]).
    pub fn summary(&self) -> MeanCi {
        let n = self.n;
        let mean = if n == 0 { f64::NAN } else { self.mean };
        let std_dev = if n < 2 {
            f64::NAN
        } else {
            (self.m2 / (n - 1) as f64).max(0.0).sqrt()
        };
        let half = Z95 * std_dev / (n as f64).sqrt();
        MeanCi {
            n,
            mean,
            std_dev,
            ci95_lo: mean - half,
            ci95_hi: mean + half,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_interval_by_hand() {
        // 1, 2, 3, 4: mean 2.5, s² = (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5/3, half = 1.959964 · sqrt(5/3) / 2.
        let mut m = RunningMean::new();
        for x in [1.0, 2.0, 3.0, 4.0] {
            m.push(x);
        }
        let s = m.summary();
        assert_eq!(s.n, 4);
        assert!((s.mean - 2.5).abs() < 1e-12);
        assert!((s.std_dev - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        let half = 1.959_964 * (5.0f64 / 3.0).sqrt() / 2.0;
        assert!((s.ci95_lo - (2.5 - half)).abs() < 1e-5, "{s:?}");
        assert!((s.ci95_hi - (2.5 + half)).abs() < 1e-5, "{s:?}");
    }

    #[test]
    fn merge_equals_one_stream() {
        let xs = [0.3, 7.0, -2.5, 1e3, 4.25, 0.0, 9.5];
        let mut all = RunningMean::new();
        xs.iter().for_each(|&x| all.push(x));
        let (mut a, mut b) = (RunningMean::new(), RunningMean::new());
        xs[..3].iter().for_each(|&x| a.push(x));
        xs[3..].iter().for_each(|&x| b.push(x));
        a.merge(&b);
        a.merge(&RunningMean::new());
        let (sa, sall) = (a.summary(), all.summary());
        assert_eq!(sa.n, sall.n);
        assert!((sa.mean - sall.mean).abs() < 1e-9);
        assert!((sa.std_dev - sall.std_dev).abs() < 1e-9);
    }

    #[test]
    fn undefined_parts_are_nan() {
        assert!(RunningMean::new().summary().mean.is_nan());
        let mut one = RunningMean::new();
        one.push(2.0);
        let s = one.summary();
        assert_eq!(s.mean, 2.0);
        assert!(s.std_dev.is_nan() && s.ci95_lo.is_nan() && s.ci95_hi.is_nan());
    }
}
