//! Evaluation metrics for ParkPredict+: top-k intent accuracy over grouped candidates, per-step trajectory errors
//! and the standard multimodal forecasting metrics, each with its 95% confidence interval and the convention it
//! follows stated in its doc.
//!
//! Everything is a plain function over slices or a streaming accumulator (`push` one sample or group at a time,
//! `merge` accumulators built on different threads); the crate knows nothing of candle, images or the filesystem.
//! Bad input (NaN, empty groups, mismatched lengths, labels out of range) is a typed [`MetricsError`], never a
//! panic.
//!
//! - Proportions (top-k accuracy, miss rates) use the Wilson score interval ([`Proportion`]).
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
//! # Ok::<(), metrics::MetricsError>(())
//! ```

pub mod error;
pub mod proportion;
pub mod topk;

pub use error::{MetricsError, Result};
pub use proportion::Proportion;
pub use topk::{rank_of_label, TopKAccumulator};

/// The two-sided 95% standard-normal quantile z = Φ⁻¹(0.975) ≈ 1.96, used by every interval in this crate.
pub const Z95: f64 = 1.959_963_984_540_054;
