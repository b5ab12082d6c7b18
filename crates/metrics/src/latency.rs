//! Quantiles of timings and the latency summary of a replay (what `cargo xtask bench-realtime` reports).

use serde::{Deserialize, Serialize};

/// The `q` quantile (`q` clamped to 0..=1) of ascending `sorted` values, interpolating linearly between the closest
/// ranks (Hyndman and Fan's type 7, NumPy's default); `None` for no values.
pub fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let pos = q.clamp(0.0, 1.0) * last as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64))
}

/// Per-frame latency of a replay: median, 95th percentile and maximum (NaN, written `null`, without frames).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Frames timed.
    pub frames: usize,
    /// Mean number of vehicles predicted per frame.
    pub vehicles_per_frame: f64,
    /// Median frame latency, ms.
    pub p50_ms: f64,
    /// 95th-percentile frame latency, ms.
    pub p95_ms: f64,
    /// Largest frame latency, ms.
    pub max_ms: f64,
}

impl LatencySummary {
    /// The summary of per-frame latencies (ms, any order) and the vehicles predicted in each frame.
    pub fn of(latencies_ms: &[f64], vehicles: &[usize]) -> LatencySummary {
        let mut s = latencies_ms.to_vec();
        s.sort_by(f64::total_cmp);
        let q = |q: f64| quantile(&s, q).unwrap_or(f64::NAN);
        LatencySummary {
            frames: s.len(),
            vehicles_per_frame: vehicles.iter().sum::<usize>() as f64 / vehicles.len().max(1) as f64,
            p50_ms: q(0.5),
            p95_ms: q(0.95),
            max_ms: q(1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_and_summary_by_hand() {
        let s = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&s, 0.5), Some(3.0));
        assert_eq!(quantile(&s, 0.95), Some(4.8));
        assert_eq!((quantile(&s, 1.0), quantile(&s, 7.0)), (Some(5.0), Some(5.0)));
        assert_eq!(quantile(&[], 0.5), None);
        let sum = LatencySummary::of(&[5.0, 1.0, 3.0, 2.0, 4.0], &[1, 2, 3, 0, 4]);
        let expected = LatencySummary {
            frames: 5,
            vehicles_per_frame: 2.0,
            p50_ms: 3.0,
            p95_ms: 4.8,
            max_ms: 5.0,
        };
        assert_eq!(sum, expected);
        assert!(LatencySummary::of(&[], &[]).p95_ms.is_nan());
    }
}
