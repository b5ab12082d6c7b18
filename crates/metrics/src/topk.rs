//! Top-k accuracy over grouped candidates (one group = one vehicle at one frame).

use serde::{Deserialize, Serialize};

use crate::error::{MetricsError, Result};
use crate::proportion::Proportion;

/// The 0-based rank of the label among `scores` (higher score = better): the number of *other* candidates whose
/// score is greater than **or equal to** the label's.
///
/// Ties are broken pessimistically: every candidate with a score equal to the label's ranks ahead of it, so a
/// model that outputs constant scores gets rank `n − 1`, never a lucky rank 0. Infinite scores are ordered as usual;
/// a NaN score anywhere, an empty slice or a label out of range is an error.
pub fn rank_of_label(scores: &[f64], label: usize) -> Result<usize> {
    if scores.is_empty() {
        return Err(MetricsError::Empty { what: "scores" });
    }
    if let Some(index) = scores.iter().position(|s| s.is_nan()) {
        return Err(MetricsError::NotFinite {
            what: "scores",
            index,
            value: scores[index],
        });
    }
    let Some(&own) = scores.get(label) else {
        return Err(MetricsError::LabelOutOfRange {
            label,
            len: scores.len(),
        });
    };
    Ok(scores
        .iter()
        .enumerate()
        .filter(|&(j, &s)| j != label && s >= own)
        .count())
}

/// Streaming top-k accuracy `A_k`, k = 1..=`max_k`, over groups of candidates.
///
/// A group is a hit at `k` when its label is among the top `min(k, n)` candidates by score (`n` = the group's
/// number of candidates), ties broken pessimistically as in [`rank_of_label`]. Since a rank is at most `n − 1`,
/// groups with fewer than `k` candidates are always hits at `k`, which is the reference implementation's rule.
/// The accumulator keeps the full histogram of label ranks, so [`merge`](Self::merge) is exact whatever the
/// other accumulator's `max_k`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopKAccumulator {
    max_k: usize,
    /// `rank_counts[r]` = number of groups whose label had rank `r`.
    rank_counts: Vec<u64>,
    groups: u64,
}

impl TopKAccumulator {
    /// An empty accumulator reporting k = 1..=`max_k`.
    pub fn new(max_k: usize) -> Self {
        TopKAccumulator {
            max_k,
            rank_counts: Vec::new(),
            groups: 0,
        }
    }

    /// Adds one group (vehicle, frame): the scores of all its candidates and the index of the true one. Hit at `k`
    /// if the label is among the top `min(k, n)` by score; ties are broken pessimistically (a candidate with a
    /// score equal to the label's ranks ahead of it). Returns the label's 0-based rank ([`rank_of_label`]). A NaN
    /// score, an empty group or a label out of range is an error and leaves the accumulator unchanged.
    pub fn push(&mut self, scores: &[f64], label: usize) -> Result<usize> {
        let rank = rank_of_label(scores, label)?;
        self.push_rank(rank);
        Ok(rank)
    }

    /// Adds one group by the 0-based rank of its label (as [`rank_of_label`] gives it): a hit at `k` if
    /// `rank < k`.
    pub fn push_rank(&mut self, rank: usize) {
        if self.rank_counts.len() <= rank {
            self.rank_counts.resize(rank + 1, 0);
        }
        self.rank_counts[rank] += 1;
        self.groups += 1;
    }

    /// `A_k` for k = 1..=`max_k`, each with its Wilson 95% interval (see [`Proportion`]); trials = groups pushed.
    pub fn accuracies(&self) -> Vec<Proportion> {
        let mut hits = 0u64;
        (0..self.max_k)
            .map(|rank| {
                hits += self.rank_counts.get(rank).copied().unwrap_or(0);
                Proportion::wilson_unchecked(hits, self.groups)
            })
            .collect()
    }

    /// Adds the groups of `other` (whose `max_k` may differ; this accumulator keeps its own).
    pub fn merge(&mut self, other: &Self) {
        if self.rank_counts.len() < other.rank_counts.len() {
            self.rank_counts.resize(other.rank_counts.len(), 0);
        }
        for (mine, theirs) in self.rank_counts.iter_mut().zip(&other.rank_counts) {
            *mine += theirs;
        }
        self.groups += other.groups;
    }

    /// Number of groups pushed (and merged in).
    pub fn groups(&self) -> u64 {
        self.groups
    }

    /// The largest k reported by [`accuracies`](Self::accuracies).
    pub fn max_k(&self) -> usize {
        self.max_k
    }

    /// Mean reciprocal rank `mean(1 / (rank + 1))` over the groups (NaN with no groups).
    pub fn mean_reciprocal_rank(&self) -> f64 {
        let sum: f64 = self
            .rank_counts
            .iter()
            .enumerate()
            .map(|(r, &c)| c as f64 / (r + 1) as f64)
            .sum();
        sum / self.groups as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_with_pessimistic_ties() {
        for (scores, label, rank) in [
            (vec![0.9, 0.5, 0.1], 0, 0),
            (vec![0.9, 0.5, 0.1], 2, 2),
            (vec![0.5, 0.5, 0.1], 0, 1),
            (vec![0.5, 0.5, 0.1], 1, 1),
            (vec![0.3, 0.3, 0.3], 0, 2),
            (vec![0.7], 0, 0),
            (vec![f64::NEG_INFINITY, 1.0], 0, 1),
        ] {
            assert_eq!(rank_of_label(&scores, label), Ok(rank), "{scores:?} {label}");
        }
    }

    #[test]
    fn bad_groups_are_typed_errors() {
        assert_eq!(rank_of_label(&[], 0), Err(MetricsError::Empty { what: "scores" }));
        assert!(matches!(
            rank_of_label(&[0.1, f64::NAN], 0),
            Err(MetricsError::NotFinite { index: 1, .. })
        ));
        assert_eq!(
            rank_of_label(&[0.1, 0.2], 2),
            Err(MetricsError::LabelOutOfRange { label: 2, len: 2 })
        );
        let mut acc = TopKAccumulator::new(3);
        assert!(acc.push(&[0.1, 0.2], 5).is_err());
        assert_eq!(acc.groups(), 0);
    }

    fn sample() -> TopKAccumulator {
        // Ranks 0, 1, 2, 1 (tie), and 0 in a one-candidate group.
        let mut acc = TopKAccumulator::new(3);
        assert_eq!(acc.push(&[0.8, 0.1, 0.1], 0), Ok(0));
        assert_eq!(acc.push(&[0.2, 0.7, 0.1], 0), Ok(1));
        assert_eq!(acc.push(&[0.5, 0.3, 0.2, 0.0], 2), Ok(2));
        assert_eq!(acc.push(&[0.4, 0.4, 0.2], 1), Ok(1));
        assert_eq!(acc.push(&[0.3], 0), Ok(0));
        acc
    }

    #[test]
    fn pushing_ranks_equals_pushing_scores() {
        let mut by_rank = TopKAccumulator::new(3);
        for r in [0, 1, 2, 1, 0] {
            by_rank.push_rank(r);
        }
        assert_eq!(by_rank, sample());
    }

    #[test]
    fn accuracies_by_hand() {
        let acc = sample();
        let a = acc.accuracies();
        assert_eq!(a.len(), 3);
        // Hits at k = 1: ranks {0, 0} -> 2/5; k = 2: {0, 1, 1, 0} -> 4/5; k = 3: all 5.
        let hits: Vec<(u64, u64)> = a.iter().map(|p| (p.successes, p.trials)).collect();
        assert_eq!(hits, vec![(2, 5), (4, 5), (5, 5)]);
        assert_eq!(a[0].value, 0.4);
        assert!(a[0].ci95_lo < 0.4 && a[0].ci95_hi > 0.4);
        // MRR = (1 + 1/2 + 1/3 + 1/2 + 1) / 5.
        assert!((acc.mean_reciprocal_rank() - (10.0 / 3.0) / 5.0).abs() < 1e-12);
    }

    #[test]
    fn group_smaller_than_k_is_a_hit() {
        // Label last of 2 candidates: miss at k = 1, hit at k = 2 and k = 3 (min(k, n) = 2).
        let mut acc = TopKAccumulator::new(3);
        acc.push(&[0.9, 0.1], 1).expect("valid");
        let s: Vec<u64> = acc.accuracies().iter().map(|p| p.successes).collect();
        assert_eq!(s, vec![0, 1, 1]);
    }

    #[test]
    fn merge_equals_pushing_everything() {
        let mut left = TopKAccumulator::new(3);
        left.push(&[0.8, 0.1, 0.1], 0).expect("valid");
        left.push(&[0.2, 0.7, 0.1], 0).expect("valid");
        // The other side has a smaller max_k but a rank-2 group, which must still count as a hit at k = 3.
        let mut right = TopKAccumulator::new(1);
        right.push(&[0.5, 0.3, 0.2, 0.0], 2).expect("valid");
        right.push(&[0.4, 0.4, 0.2], 1).expect("valid");
        right.push(&[0.3], 0).expect("valid");
        left.merge(&right);
        assert_eq!(left.accuracies(), sample().accuracies());
        assert_eq!(left.groups(), 5);
    }
}
