//! Proportions (success rates) with their Wilson score 95% interval.

use serde::{Deserialize, Serialize};

use crate::error::{MetricsError, Result};
use crate::Z95;

/// A success rate `successes / trials` with its 95% **Wilson score interval**.
///
/// With `n` trials, `s` successes, `p = s / n` and `z` = [`Z95`] (≈ 1.96):
///
/// ```text
/// centre     = (s + z²/2) / (n + z²)
/// half-width = z / (n + z²) · sqrt(s·(n − s)/n + z²/4)
/// [lo, hi]   = centre ∓ half-width
/// ```
///
/// which is the usual `(p + z²/2n ± z·sqrt(p(1−p)/n + z²/4n²)) / (1 + z²/n)` multiplied through by `n`. Unlike the
/// normal (Wald) interval it stays inside [0, 1] and is not degenerate at 0 or `n` successes (the paper's top-3 of
/// 1.000 still gets a lower bound). With zero trials `value` is NaN and the interval is [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Proportion {
    /// Number of successes.
    pub successes: u64,
    /// Number of trials.
    pub trials: u64,
    /// `successes / trials` (NaN when there are no trials).
    pub value: f64,
    /// Lower bound of the 95% Wilson score interval.
    pub ci95_lo: f64,
    /// Upper bound of the 95% Wilson score interval.
    pub ci95_hi: f64,
}

impl Proportion {
    /// The proportion `successes / trials` with its Wilson interval; more successes than trials is an error.
    pub fn wilson(successes: u64, trials: u64) -> Result<Self> {
        if successes > trials {
            return Err(MetricsError::InvalidArgument {
                what: "successes",
                reason: format!("{successes} successes out of {trials} trials"),
            });
        }
        Ok(Self::wilson_unchecked(successes, trials))
    }

    /// The interval for counts known to satisfy `successes <= trials`.
    pub(crate) fn wilson_unchecked(successes: u64, trials: u64) -> Self {
        let s = successes as f64;
        let n = trials as f64;
        let z2 = Z95 * Z95;
        let spread = if trials == 0 { 0.0 } else { s * (n - s) / n };
        let centre = (s + z2 / 2.0) / (n + z2);
        let half = Z95 / (n + z2) * (spread + z2 / 4.0).sqrt();
        let value = if trials == 0 { f64::NAN } else { s / n };
        Proportion {
            successes,
            trials,
            value,
            ci95_lo: (centre - half).max(0.0),
            ci95_hi: (centre + half).min(1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn wilson_three_of_four_by_hand() {
        // By hand, z = 1.959964, z² = 3.841459: centre = (3 + 1.920729) / 7.841459 = 0.627527;
        // half = 1.959964 / 7.841459 · sqrt(3·1/4 + 0.960365) = 0.249949 · 1.307809 = 0.326885,
        // so [0.300642, 0.954412].
        let p = Proportion::wilson(3, 4).expect("valid counts");
        assert_eq!(p.value, 0.75);
        assert!(close(p.ci95_lo, 0.300642, 2e-6), "{p:?}");
        assert!(close(p.ci95_hi, 0.954412, 2e-6), "{p:?}");
    }

    #[test]
    fn wilson_all_and_none() {
        // s = n: hi = 1 and lo = n / (n + z²); s = 0: lo = 0 and hi = z² / (n + z²).
        let z2 = Z95 * Z95;
        let all = Proportion::wilson(10, 10).expect("valid");
        assert!(close(all.ci95_hi, 1.0, 1e-12));
        assert!(close(all.ci95_lo, 10.0 / (10.0 + z2), 1e-12), "{all:?}");
        let none = Proportion::wilson(0, 10).expect("valid");
        assert_eq!(none.ci95_lo, 0.0);
        assert!(close(none.ci95_hi, z2 / (10.0 + z2), 1e-12), "{none:?}");
    }

    #[test]
    fn wilson_zero_trials_and_bad_counts() {
        let p = Proportion::wilson(0, 0).expect("valid");
        assert!(p.value.is_nan());
        assert!(close(p.ci95_lo, 0.0, 1e-12) && close(p.ci95_hi, 1.0, 1e-12));
        assert!(matches!(
            Proportion::wilson(5, 4),
            Err(MetricsError::InvalidArgument { .. })
        ));
    }
}
