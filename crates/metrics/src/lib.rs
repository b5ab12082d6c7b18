//! Evaluation metrics for ParkPredict+: top-k intent accuracy over grouped candidates, per-step trajectory errors
//! and the standard multimodal forecasting metrics, each with its 95% confidence interval and the convention it
//! follows stated in its doc.
//!
//! Everything is a plain function over slices or a streaming accumulator (`push` one sample or group at a time,
//! `merge` accumulators built on different threads); the crate knows nothing of candle, images or the filesystem.
//! Bad input (NaN, empty groups, mismatched lengths, labels out of range) is a typed [`MetricsError`], never a
//! panic.
//!
//! - Proportions (top-k accuracy, miss rates) use the Wilson score interval ([`Proportion`]); means (per-step
//!   errors, minADE...) use the normal interval `mean ∓ 1.96·s/√n` ([`MeanCi`]).
//! - [`topk`]: top-k accuracy over grouped candidates, ties broken pessimistically.
//! - [`per_step`]: the paper's `e_p(t)` and `e_a(t)`; headings wrapped to (−π, π], and unwrapped only as the
//!   paper's (flagged) convention.
//! - [`multimodal`]: minADE_k, minFDE_k, miss rate at 2 m and brier-minFDE_k, in the Argoverse 2 and the nuScenes
//!   conventions, each function naming its own.
//! - [`latency`]: quantiles of timings and the latency summary of a replay.
//!
//! ```
//! use metrics::TopKAccumulator;
//!
//! let mut acc = TopKAccumulator::new(3);
//! acc.push(&[0.7, 0.2, 0.1], 0)?; // label ranked first
//! acc.push(&[0.5, 0.5, 0.0], 1)?; // tie with the label: pessimistic, rank 1
//! let a = acc.accuracies();
//! assert_eq!((a[0].successes, a[0].trials), (1, 2));
//! assert_eq!(a[1].value, 1.0);
//! assert!(a[1].ci95_lo > 0.3 && a[1].ci95_hi == 1.0);
//!
//! let mut errors = metrics::TrajectoryErrors::new(2);
//! errors.push(&[[1.0, 0.0, 0.1], [2.0, 0.5, 0.2]], &[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])?;
//! let e = errors.summary();
//! assert!((e.position_error_m[1].mean - 0.5).abs() < 1e-12);
//! assert!((e.heading_error_rad[0].mean - 0.1).abs() < 1e-12);
//!
//! let modes = [vec![[1.0, 0.0], [2.0, 0.0]], vec![[1.0, 1.0], [2.0, 3.0]]];
//! let agent = metrics::multimodal::argoverse(&modes, &[0.7, 0.3], &[[1.0, 0.0], [2.0, 0.1]], 2)?;
//! assert_eq!(agent.best_mode, 0);
//! assert!(!agent.missed);
//! # Ok::<(), metrics::MetricsError>(())
//! ```

pub mod error;
pub mod latency;
pub mod mean;
pub mod multimodal;
pub mod per_step;
pub mod points;
pub mod proportion;
pub mod topk;

pub use error::{MetricsError, Result};
pub use latency::{quantile, LatencySummary};
pub use mean::{MeanCi, RunningMean};
pub use multimodal::{
    argoverse, displacement_errors, nuscenes, ArgoverseAgent, MultimodalAccumulator, MultimodalSummary, NuscenesAgent,
    MISS_THRESHOLD_M,
};
pub use per_step::{
    heading_error, HeadingConvention, HeadingErrorAccumulator, PositionErrorAccumulator, TrajectoryErrorSummary,
    TrajectoryErrors,
};
pub use points::{Point2, Pose2};
pub use proportion::Proportion;
pub use topk::{rank_of_label, TopKAccumulator};

/// The two-sided 95% standard-normal quantile z = Φ⁻¹(0.975) ≈ 1.96, used by every interval in this crate.
pub const Z95: f64 = 1.959_963_984_540_054;
