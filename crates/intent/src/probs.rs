//! From scores to an intent distribution: normalised sigmoid scores over spots and bypass, the bypass mass split
//! over lane intents.
//!
//! With logits `x_0 … x_{M−1}` of the spot candidates and `x_M` of the bypass candidate, scores are
//! `s_i = σ(x_i)` and probabilities `p_i = s_i / Σ_{j=0..M} s_j` (the paper's normalisation, for BCE-trained
//! models), or `p = softmax(x)` for models trained with the listwise group loss ([`Normalisation`]). The bypass
//! mass `p_M` is split over the `n` lane intents, ordered by increasing steering `|Δψ|` then increasing route
//! length (the order [`raster::IntentCandidates::lanes`] holds), with the arithmetic sequence
//! `w_j = 2·(n − j) / (n·(n + 1))`, `j = 0 … n − 1` (weights `n, n − 1, …, 1` normalised to sum to one; n = 3:
//! 1/2, 1/3, 1/6): more steering, then a longer route, gives a lower weight. Without lane intents the bypass mass
//! stays on the bypass candidate.

use crate::config::Normalisation;
use crate::model::sigmoid;

/// The arithmetic-sequence lane weights `w_j = 2·(n − j) / (n·(n + 1))` for `n` lanes in weight order.
pub fn lane_weights(n: usize) -> Vec<f64> {
    let total = (n * (n + 1)) as f64 / 2.0;
    (0..n).map(|j| (n - j) as f64 / total).collect()
}

/// Normalised sigmoid scores `p_i = σ(x_i) / Σ_j σ(x_j)` of a group's logits (spots, then bypass). Empty in,
/// empty out.
pub fn normalised_scores(logits: &[f64]) -> Vec<f64> {
    let s: Vec<f64> = logits.iter().map(|&x| sigmoid(x)).collect();
    let total: f64 = s.iter().sum();
    if total > 0.0 {
        s.iter().map(|v| v / total).collect()
    } else {
        // Every score underflowed: fall back to a softmax-like ranking of the logits.
        softmax_scores(logits)
    }
}

/// The softmax `p_i = exp(x_i − m) / Σ_j exp(x_j − m)` of a group's logits (`m` their maximum). Empty in, empty
/// out.
pub fn softmax_scores(logits: &[f64]) -> Vec<f64> {
    let m = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = logits.iter().map(|&x| (x - m).exp()).collect();
    let t: f64 = e.iter().sum();
    e.iter().map(|v| v / t).collect()
}

/// A group's probabilities under `norm`.
pub fn probabilities(logits: &[f64], norm: Normalisation) -> Vec<f64> {
    match norm {
        Normalisation::Sigmoid => normalised_scores(logits),
        Normalisation::Softmax => softmax_scores(logits),
    }
}

/// An intent distribution of one vehicle at one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct IntentDistribution {
    /// Probability of each spot candidate, in candidate order.
    pub spots: Vec<f64>,
    /// Probability of passing every spot (`p_M`).
    pub bypass: f64,
    /// The bypass mass split over the lane intents, in lane-weight order (empty without lanes).
    pub lanes: Vec<f64>,
}

impl IntentDistribution {
    /// The distribution from spot logits, the bypass logit and the number of lane intents, normalised by `norm`.
    pub fn from_logits(
        spot_logits: &[f64],
        bypass_logit: f64,
        n_lanes: usize,
        norm: Normalisation,
    ) -> IntentDistribution {
        let mut all = spot_logits.to_vec();
        all.push(bypass_logit);
        let mut p = probabilities(&all, norm);
        let bypass = p.pop().unwrap_or(0.0);
        let lanes = lane_weights(n_lanes).iter().map(|w| w * bypass).collect();
        IntentDistribution {
            spots: p,
            bypass,
            lanes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn lane_weights_are_an_arithmetic_sequence() {
        let w = lane_weights(3);
        assert!(
            close(w[0], 0.5) && close(w[1], 1.0 / 3.0) && close(w[2], 1.0 / 6.0),
            "{w:?}"
        );
        assert!(lane_weights(0).is_empty());
        assert!(close(lane_weights(1)[0], 1.0));
        for n in 1..8 {
            let w = lane_weights(n);
            assert!(close(w.iter().sum::<f64>(), 1.0));
            for k in 1..n {
                assert!(close(w[k - 1] - w[k], w[0] - w.get(1).copied().unwrap_or(0.0)));
                assert!(w[k] < w[k - 1]);
            }
        }
    }

    #[test]
    fn probabilities_normalise_scores_and_split_bypass() {
        // sigmoid(0) = 0.5, sigmoid(ln 3) = 0.75.
        let d = IntentDistribution::from_logits(&[0.0, 3f64.ln()], 0.0, 2, Normalisation::Sigmoid);
        let total = 0.5 + 0.75 + 0.5;
        assert!(close(d.spots[0], 0.5 / total) && close(d.spots[1], 0.75 / total));
        assert!(close(d.bypass, 0.5 / total));
        assert!(close(d.lanes[0], d.bypass * 2.0 / 3.0) && close(d.lanes[1], d.bypass / 3.0));
        let sum = d.spots.iter().sum::<f64>() + d.lanes.iter().sum::<f64>();
        assert!(close(sum, 1.0));
        let d = IntentDistribution::from_logits(&[], 1.0, 0, Normalisation::Sigmoid);
        assert!(close(d.bypass, 1.0) && d.lanes.is_empty());
    }

    #[test]
    fn softmax_normalisation_is_the_softmax() {
        // exp(0) : exp(ln 3) : exp(0) = 1 : 3 : 1.
        let d = IntentDistribution::from_logits(&[0.0, 3f64.ln()], 0.0, 0, Normalisation::Softmax);
        assert!(
            close(d.spots[0], 0.2) && close(d.spots[1], 0.6) && close(d.bypass, 0.2),
            "{d:?}"
        );
        // It differs from the sigmoid normalisation, and it shifts with the logits' differences only.
        let s = probabilities(&[0.0, 3f64.ln(), 0.0], Normalisation::Sigmoid);
        assert!(!close(s[1], 0.6));
        let shifted = probabilities(&[800.0, 800.0 + 3f64.ln(), 800.0], Normalisation::Softmax);
        assert!(close(shifted[1], 0.6), "{shifted:?}");
    }

    #[test]
    fn underflowing_scores_still_rank() {
        let p = normalised_scores(&[-2000.0, -1990.0]);
        assert!(p[1] > p[0] && close(p[0] + p[1], 1.0), "{p:?}");
    }
}
