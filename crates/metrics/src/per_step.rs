//! Per-step trajectory errors: the paper's `e_p(t)` and `e_a(t)`, streamed over samples.

use serde::{Deserialize, Serialize};

use crate::error::{MetricsError, Result};
use crate::mean::{MeanCi, RunningMean};
use crate::points::{check_finite, check_pair, distance, wrapped_difference, Point2, Pose2};

/// How a heading error is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum HeadingConvention {
    /// `|wrap(psi_pred − psi_true)|` with the difference wrapped to (−π, π]: the correct error, in [0, π].
    Wrapped,
    /// `|psi_pred − psi_true|` without wrapping. **The paper's (defective) convention**, kept only to compare with
    /// its figures: a prediction of π − ε against a truth of −π + ε counts as an error of almost 2π.
    Unwrapped,
}

/// Streaming mean position error `e_p(t)` per future step: the Euclidean distance between predicted and true
/// positions at step `t`, averaged over samples, with the 95% interval of [`MeanCi`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PositionErrorAccumulator {
    steps: Vec<RunningMean>,
}

impl PositionErrorAccumulator {
    /// An empty accumulator for trajectories of `horizon` steps.
    pub fn new(horizon: usize) -> Self {
        PositionErrorAccumulator {
            steps: vec![RunningMean::new(); horizon],
        }
    }

    /// Adds one sample: predicted and true positions (`[x, y]` or `[x, y, psi]`, m), both `horizon` long. Wrong
    /// lengths and non-finite values are errors and leave the accumulator unchanged.
    pub fn push<P: Point2, Q: Point2>(&mut self, pred: &[P], truth: &[Q]) -> Result<()> {
        check_horizon(self.steps.len(), truth.len())?;
        check_pair(pred, truth)?;
        for ((acc, p), q) in self.steps.iter_mut().zip(pred).zip(truth) {
            acc.push(distance(p, q));
        }
        Ok(())
    }

    /// `e_p(t)`, m, for t = 1..=horizon.
    pub fn summary(&self) -> Vec<MeanCi> {
        self.steps.iter().map(RunningMean::summary).collect()
    }

    /// Adds the samples of `other`; horizons must match.
    pub fn merge(&mut self, other: &Self) -> Result<()> {
        merge_steps(&mut self.steps, &other.steps)
    }

    /// The number of steps per trajectory.
    pub fn horizon(&self) -> usize {
        self.steps.len()
    }
}

/// Streaming mean absolute heading error `e_a(t)` per future step, in one [`HeadingConvention`], with the 95%
/// interval of [`MeanCi`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeadingErrorAccumulator {
    convention: HeadingConvention,
    steps: Vec<RunningMean>,
}

impl HeadingErrorAccumulator {
    /// An empty accumulator for trajectories of `horizon` steps.
    pub fn new(horizon: usize, convention: HeadingConvention) -> Self {
        HeadingErrorAccumulator {
            convention,
            steps: vec![RunningMean::new(); horizon],
        }
    }

    /// Adds one sample: predicted and true poses `[x, y, psi]` (rad), both `horizon` long.
    pub fn push<P: Pose2, Q: Pose2>(&mut self, pred: &[P], truth: &[Q]) -> Result<()> {
        check_poses(self.steps.len(), pred, truth)?;
        for ((acc, p), q) in self.steps.iter_mut().zip(pred).zip(truth) {
            acc.push(heading_error(p.heading_rad(), q.heading_rad(), self.convention));
        }
        Ok(())
    }

    /// `e_a(t)`, rad, for t = 1..=horizon.
    pub fn summary(&self) -> Vec<MeanCi> {
        self.steps.iter().map(RunningMean::summary).collect()
    }

    /// Adds the samples of `other`; horizons and conventions must match.
    pub fn merge(&mut self, other: &Self) -> Result<()> {
        if self.convention != other.convention {
            return Err(MetricsError::InvalidArgument {
                what: "heading convention",
                reason: format!("cannot merge {:?} into {:?}", other.convention, self.convention),
            });
        }
        merge_steps(&mut self.steps, &other.steps)
    }

    /// The convention this accumulator measures in.
    pub fn convention(&self) -> HeadingConvention {
        self.convention
    }
}

/// The absolute heading error between a predicted and a true heading, rad, in a convention.
pub fn heading_error(pred_rad: f64, truth_rad: f64, convention: HeadingConvention) -> f64 {
    match convention {
        HeadingConvention::Wrapped => wrapped_difference(pred_rad, truth_rad).abs(),
        HeadingConvention::Unwrapped => (pred_rad - truth_rad).abs(),
    }
}

/// The paper's per-step errors in one accumulator: `e_p(t)`, `e_a(t)` wrapped, and `e_a(t)` unwrapped (the paper's
/// convention, for comparison only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryErrors {
    position: PositionErrorAccumulator,
    heading: HeadingErrorAccumulator,
    heading_unwrapped: HeadingErrorAccumulator,
}

/// What [`TrajectoryErrors::summary`] returns: one [`MeanCi`] per future step for each error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryErrorSummary {
    /// `e_p(t)`, m.
    pub position_error_m: Vec<MeanCi>,
    /// `e_a(t)`, rad, wrapped to [0, π] (the correct measure).
    pub heading_error_rad: Vec<MeanCi>,
    /// `e_a(t)`, rad, unwrapped: the paper's convention, only for comparison with its figures.
    pub heading_error_unwrapped_rad: Vec<MeanCi>,
}

impl TrajectoryErrors {
    /// An empty accumulator for trajectories of `horizon` steps.
    pub fn new(horizon: usize) -> Self {
        TrajectoryErrors {
            position: PositionErrorAccumulator::new(horizon),
            heading: HeadingErrorAccumulator::new(horizon, HeadingConvention::Wrapped),
            heading_unwrapped: HeadingErrorAccumulator::new(horizon, HeadingConvention::Unwrapped),
        }
    }

    /// Adds one sample: predicted and true poses `[x, y, psi]`, both `horizon` long, in the same frame.
    pub fn push<P: Pose2, Q: Pose2>(&mut self, pred: &[P], truth: &[Q]) -> Result<()> {
        // Validate everything first so that a bad sample leaves all three accumulators unchanged.
        check_poses(self.position.horizon(), pred, truth)?;
        self.position.push(pred, truth)?;
        self.heading.push(pred, truth)?;
        self.heading_unwrapped.push(pred, truth)
    }

    /// Adds the samples of `other`; horizons must match.
    pub fn merge(&mut self, other: &Self) -> Result<()> {
        check_horizon(self.position.horizon(), other.position.horizon())?;
        self.position.merge(&other.position)?;
        self.heading.merge(&other.heading)?;
        self.heading_unwrapped.merge(&other.heading_unwrapped)
    }

    /// The three per-step errors.
    pub fn summary(&self) -> TrajectoryErrorSummary {
        TrajectoryErrorSummary {
            position_error_m: self.position.summary(),
            heading_error_rad: self.heading.summary(),
            heading_error_unwrapped_rad: self.heading_unwrapped.summary(),
        }
    }

    /// Number of samples pushed (and merged in).
    pub fn samples(&self) -> u64 {
        self.position.steps.first().map_or(0, RunningMean::count)
    }
}

fn check_horizon(expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(MetricsError::LengthMismatch {
            what: "trajectory vs accumulator horizon",
            expected,
            got,
        })
    }
}

fn check_poses<P: Pose2, Q: Pose2>(horizon: usize, pred: &[P], truth: &[Q]) -> Result<()> {
    check_horizon(horizon, truth.len())?;
    check_pair(pred, truth)?;
    check_finite("prediction heading", pred.iter().map(|p| [p.heading_rad()]))?;
    check_finite("ground truth heading", truth.iter().map(|p| [p.heading_rad()]))
}

fn merge_steps(mine: &mut [RunningMean], theirs: &[RunningMean]) -> Result<()> {
    check_horizon(mine.len(), theirs.len())?;
    for (a, b) in mine.iter_mut().zip(theirs) {
        a.merge(b);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::*;

    #[test]
    fn per_step_errors_by_hand() {
        let mut acc = TrajectoryErrors::new(2);
        // Sample 1: errors (3-4-5) 5 m and 0 m; headings off by 0.1 and by almost 2π (wrapped: 0.2).
        acc.push(
            &[[3.0, 4.0, 0.1], [1.0, 1.0, PI - 0.1]],
            &[[0.0, 0.0, 0.0], [1.0, 1.0, -PI + 0.1]],
        )
        .expect("valid");
        // Sample 2: errors 1 m and 2 m; headings exact.
        acc.push(&[[1.0, 0.0, 0.0], [0.0, 2.0, 0.5]], &[[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
            .expect("valid");
        let s = acc.summary();
        assert_eq!(acc.samples(), 2);
        assert!((s.position_error_m[0].mean - 3.0).abs() < 1e-12);
        assert!((s.position_error_m[1].mean - 1.0).abs() < 1e-12);
        // Step 1, errors 5 and 1: s = sqrt(8), half = 1.959964 · sqrt(8) / sqrt(2) = 3.919928.
        assert!((s.position_error_m[0].ci95_hi - (3.0 + 3.919928)).abs() < 1e-5);
        assert!((s.heading_error_rad[0].mean - 0.05).abs() < 1e-12);
        assert!((s.heading_error_rad[1].mean - 0.1).abs() < 1e-12);
        assert!((s.heading_error_unwrapped_rad[1].mean - (PI - 0.1)).abs() < 1e-12);
        assert!(s.heading_error_rad.iter().all(|m| m.mean <= PI));
    }

    #[test]
    fn bad_samples_are_rejected_without_side_effects() {
        let mut acc = TrajectoryErrors::new(2);
        let one = [[0.0, 0.0, 0.0]];
        let two = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        assert!(matches!(
            acc.push(&one, &one),
            Err(MetricsError::LengthMismatch {
                expected: 2,
                got: 1,
                ..
            })
        ));
        assert!(matches!(acc.push(&one, &two), Err(MetricsError::LengthMismatch { .. })));
        let nan = [[0.0, 0.0, 0.0], [1.0, 0.0, f64::NAN]];
        assert!(matches!(
            acc.push(&nan, &two),
            Err(MetricsError::NotFinite { index: 1, .. })
        ));
        assert_eq!(acc.samples(), 0);
        let mut other = TrajectoryErrors::new(3);
        assert!(other.merge(&acc).is_err());
    }

    #[test]
    fn merge_and_conventions() {
        let (mut a, mut b, mut all) = (
            TrajectoryErrors::new(1),
            TrajectoryErrors::new(1),
            TrajectoryErrors::new(1),
        );
        let samples = [([1.0, 0.0, 3.0], [0.0, 0.0, -3.0]), ([0.0, 2.0, 0.2], [0.0, 0.0, 0.0])];
        a.push(&[samples[0].0], &[samples[0].1]).expect("valid");
        b.push(&[samples[1].0], &[samples[1].1]).expect("valid");
        for (p, t) in samples {
            all.push(&[p], &[t]).expect("valid");
        }
        a.merge(&b).expect("same horizon");
        assert_eq!(a.summary(), all.summary());
        let mut wrapped = HeadingErrorAccumulator::new(1, HeadingConvention::Wrapped);
        let unwrapped = HeadingErrorAccumulator::new(1, HeadingConvention::Unwrapped);
        assert!(wrapped.merge(&unwrapped).is_err());
        assert!((heading_error(3.0, -3.0, HeadingConvention::Wrapped) - (2.0 * PI - 6.0)).abs() < 1e-12);
        assert_eq!(heading_error(3.0, -3.0, HeadingConvention::Unwrapped), 6.0);
    }
}
