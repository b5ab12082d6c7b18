//! Multimodal forecasting metrics (minADE_k, minFDE_k, miss rate, brier-minFDE) in the Argoverse 2 and nuScenes
//! conventions, per agent and streamed over agents.
//!
//! Every function takes the modes as slices of positions (`[x, y]` or `[x, y, psi]`, headings ignored), one
//! probability per mode and the ground truth, all in the same frame and over the same steps. The `k` most probable
//! modes are evaluated (ties in probability go to the lower mode index; `k` larger than the number of modes means
//! all of them). Probabilities must lie in [0, 1]; they are used as given, not renormalised over the `k` modes
//! (the `av2` package's default, `normalize=False`).

use serde::{Deserialize, Serialize};

use crate::error::{MetricsError, Result};
use crate::mean::{MeanCi, RunningMean};
use crate::points::{check_pair, distance, Point2};
use crate::proportion::Proportion;

/// The miss threshold of both conventions, m.
pub const MISS_THRESHOLD_M: f64 = 2.0;

/// The displacement errors of one mode against the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DisplacementErrors {
    /// ADE: the mean over steps of the Euclidean error, m.
    pub ade_m: f64,
    /// FDE: the Euclidean error at the last step, m.
    pub fde_m: f64,
    /// The largest Euclidean error over the steps, m (nuScenes' miss criterion).
    pub max_m: f64,
}

/// ADE, FDE and the largest pointwise error of one predicted trajectory (convention-free). Lengths must match and
/// be non-zero; coordinates must be finite.
pub fn displacement_errors<P: Point2, Q: Point2>(pred: &[P], truth: &[Q]) -> Result<DisplacementErrors> {
    check_pair(pred, truth)?;
    let mut sum = 0.0;
    let mut max_m = 0.0f64;
    let mut last = 0.0;
    for (p, q) in pred.iter().zip(truth) {
        last = distance(p, q);
        sum += last;
        max_m = max_m.max(last);
    }
    Ok(DisplacementErrors {
        ade_m: sum / truth.len() as f64,
        fde_m: last,
        max_m,
    })
}

/// One agent's metrics in the **Argoverse 2** convention (`av2.datasets.motion_forecasting.eval.metrics`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArgoverseAgent {
    /// Index (into the given modes) of the mode with the lowest FDE among the `k` evaluated; ties go to the more
    /// probable mode.
    pub best_mode: usize,
    /// minADE_k: the ADE **of the best-FDE mode** (not the minimum ADE over modes).
    pub min_ade_m: f64,
    /// minFDE_k: the lowest FDE over the `k` modes, m.
    pub min_fde_m: f64,
    /// Missed: the best mode's FDE is **greater than** [`MISS_THRESHOLD_M`].
    pub missed: bool,
    /// brier-minFDE_k: `FDE + (1 − p)²` of the best-FDE mode, `p` its probability.
    pub brier_min_fde: f64,
}

/// One agent's metrics in the **nuScenes** convention.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NuscenesAgent {
    /// minADE_k: the true minimum of ADE over the `k` modes, m.
    pub min_ade_m: f64,
    /// minFDE_k: the true minimum of FDE over the `k` modes, m.
    pub min_fde_m: f64,
    /// Missed: **every** one of the `k` modes misses, a mode missing when its largest pointwise error is
    /// **at least** [`MISS_THRESHOLD_M`].
    pub missed: bool,
}

/// The indices of the `k` most probable modes, most probable first, ties to the lower index. Probabilities must be
/// finite and in [0, 1]; `k = 0` or no modes is an error.
pub fn top_k_modes(probabilities: &[f64], k: usize) -> Result<Vec<usize>> {
    if probabilities.is_empty() {
        return Err(MetricsError::Empty {
            what: "mode probabilities",
        });
    }
    if k == 0 {
        return Err(MetricsError::InvalidArgument {
            what: "k",
            reason: "k must be at least 1".into(),
        });
    }
    if let Some((index, &value)) = probabilities
        .iter()
        .enumerate()
        .find(|(_, p)| !(0.0..=1.0).contains(*p))
    {
        return Err(MetricsError::InvalidProbability { index, value });
    }
    let mut order: Vec<usize> = (0..probabilities.len()).collect();
    // Stable sort: equal probabilities keep index order. No NaN (checked above), so total_cmp equals partial order.
    order.sort_by(|&a, &b| probabilities[b].total_cmp(&probabilities[a]));
    order.truncate(k);
    Ok(order)
}

/// The displacement errors of the `k` most probable modes, in [`top_k_modes`] order, with their indices.
fn evaluated_modes<M, P, Q>(
    modes: &[M],
    probabilities: &[f64],
    truth: &[Q],
    k: usize,
) -> Result<Vec<(usize, DisplacementErrors)>>
where
    M: AsRef<[P]>,
    P: Point2,
    Q: Point2,
{
    if modes.len() != probabilities.len() {
        return Err(MetricsError::LengthMismatch {
            what: "mode probabilities vs modes",
            expected: modes.len(),
            got: probabilities.len(),
        });
    }
    top_k_modes(probabilities, k)?
        .into_iter()
        .map(|m| Ok((m, displacement_errors(modes[m].as_ref(), truth)?)))
        .collect()
}

/// One agent's minADE_k, minFDE_k, miss and brier-minFDE_k in the **Argoverse 2** convention: the best mode is the
/// one with the lowest FDE (ties to the more probable), minADE is *that mode's* ADE, a miss is FDE > 2 m, and
/// brier-minFDE = FDE + (1 − p)² of that mode. See the [module](self) for inputs.
pub fn argoverse<M, P, Q>(modes: &[M], probabilities: &[f64], truth: &[Q], k: usize) -> Result<ArgoverseAgent>
where
    M: AsRef<[P]>,
    P: Point2,
    Q: Point2,
{
    let evaluated = evaluated_modes(modes, probabilities, truth, k)?;
    let mut best: Option<(usize, DisplacementErrors)> = None;
    for (m, e) in evaluated {
        if best.is_none_or(|(_, b)| e.fde_m < b.fde_m) {
            best = Some((m, e));
        }
    }
    let Some((best_mode, e)) = best else {
        return Err(MetricsError::Empty { what: "modes" });
    };
    let p = probabilities[best_mode];
    Ok(ArgoverseAgent {
        best_mode,
        min_ade_m: e.ade_m,
        min_fde_m: e.fde_m,
        missed: e.fde_m > MISS_THRESHOLD_M,
        brier_min_fde: e.fde_m + (1.0 - p) * (1.0 - p),
    })
}

/// One agent's minADE_k, minFDE_k and miss in the **nuScenes** convention: true minima of ADE and FDE over the `k`
/// modes (possibly from different modes); a mode misses when its largest pointwise error is >= 2 m and the agent
/// misses only when all `k` modes miss. See the [module](self) for inputs.
pub fn nuscenes<M, P, Q>(modes: &[M], probabilities: &[f64], truth: &[Q], k: usize) -> Result<NuscenesAgent>
where
    M: AsRef<[P]>,
    P: Point2,
    Q: Point2,
{
    let evaluated = evaluated_modes(modes, probabilities, truth, k)?;
    let min_ade_m = evaluated.iter().map(|(_, e)| e.ade_m).fold(f64::INFINITY, f64::min);
    let min_fde_m = evaluated.iter().map(|(_, e)| e.fde_m).fold(f64::INFINITY, f64::min);
    let missed = evaluated.iter().all(|(_, e)| e.max_m >= MISS_THRESHOLD_M);
    Ok(NuscenesAgent {
        min_ade_m,
        min_fde_m,
        missed,
    })
}

/// Streaming multimodal metrics at a fixed `k` over agents, in both conventions at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultimodalAccumulator {
    k: usize,
    av2_min_ade: RunningMean,
    av2_min_fde: RunningMean,
    av2_brier_min_fde: RunningMean,
    av2_misses: u64,
    nus_min_ade: RunningMean,
    nus_min_fde: RunningMean,
    nus_misses: u64,
    agents: u64,
}

/// Means over agents in the Argoverse 2 convention (see [`argoverse`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArgoverseSummary {
    /// Mean minADE_k (ADE of the best-FDE mode), m.
    pub min_ade_m: MeanCi,
    /// Mean minFDE_k, m.
    pub min_fde_m: MeanCi,
    /// Miss rate at 2 m (FDE > 2 m), Wilson interval.
    pub miss_rate: Proportion,
    /// Mean brier-minFDE_k.
    pub brier_min_fde: MeanCi,
}

/// Means over agents in the nuScenes convention (see [`nuscenes`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NuscenesSummary {
    /// Mean minADE_k (true minimum), m.
    pub min_ade_m: MeanCi,
    /// Mean minFDE_k, m.
    pub min_fde_m: MeanCi,
    /// Miss rate at 2 m (all modes have a pointwise error >= 2 m), Wilson interval.
    pub miss_rate: Proportion,
}

/// What [`MultimodalAccumulator::summary`] returns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MultimodalSummary {
    /// The number of modes evaluated per agent.
    pub k: usize,
    /// Number of agents.
    pub agents: u64,
    /// Argoverse 2 convention.
    pub argoverse: ArgoverseSummary,
    /// nuScenes convention.
    pub nuscenes: NuscenesSummary,
}

impl MultimodalAccumulator {
    /// An empty accumulator evaluating the `k` most probable modes of each agent; `k = 0` is an error.
    pub fn new(k: usize) -> Result<Self> {
        if k == 0 {
            return Err(MetricsError::InvalidArgument {
                what: "k",
                reason: "k must be at least 1".into(),
            });
        }
        Ok(MultimodalAccumulator {
            k,
            av2_min_ade: RunningMean::new(),
            av2_min_fde: RunningMean::new(),
            av2_brier_min_fde: RunningMean::new(),
            av2_misses: 0,
            nus_min_ade: RunningMean::new(),
            nus_min_fde: RunningMean::new(),
            nus_misses: 0,
            agents: 0,
        })
    }

    /// Adds one agent (see the [module](self) for inputs); an error leaves the accumulator unchanged.
    pub fn push<M, P, Q>(&mut self, modes: &[M], probabilities: &[f64], truth: &[Q]) -> Result<()>
    where
        M: AsRef<[P]>,
        P: Point2,
        Q: Point2,
    {
        let a = argoverse(modes, probabilities, truth, self.k)?;
        let n = nuscenes(modes, probabilities, truth, self.k)?;
        self.av2_min_ade.push(a.min_ade_m);
        self.av2_min_fde.push(a.min_fde_m);
        self.av2_brier_min_fde.push(a.brier_min_fde);
        self.av2_misses += u64::from(a.missed);
        self.nus_min_ade.push(n.min_ade_m);
        self.nus_min_fde.push(n.min_fde_m);
        self.nus_misses += u64::from(n.missed);
        self.agents += 1;
        Ok(())
    }

    /// Adds the agents of `other`; `k` must match.
    pub fn merge(&mut self, other: &Self) -> Result<()> {
        if self.k != other.k {
            return Err(MetricsError::InvalidArgument {
                what: "k",
                reason: format!("cannot merge k = {} into k = {}", other.k, self.k),
            });
        }
        self.av2_min_ade.merge(&other.av2_min_ade);
        self.av2_min_fde.merge(&other.av2_min_fde);
        self.av2_brier_min_fde.merge(&other.av2_brier_min_fde);
        self.av2_misses += other.av2_misses;
        self.nus_min_ade.merge(&other.nus_min_ade);
        self.nus_min_fde.merge(&other.nus_min_fde);
        self.nus_misses += other.nus_misses;
        self.agents += other.agents;
        Ok(())
    }

    /// Means with 95% intervals ([`MeanCi`]) and miss rates with Wilson intervals ([`Proportion`]).
    pub fn summary(&self) -> MultimodalSummary {
        MultimodalSummary {
            k: self.k,
            agents: self.agents,
            argoverse: ArgoverseSummary {
                min_ade_m: self.av2_min_ade.summary(),
                min_fde_m: self.av2_min_fde.summary(),
                miss_rate: Proportion::wilson_unchecked(self.av2_misses, self.agents),
                brier_min_fde: self.av2_brier_min_fde.summary(),
            },
            nuscenes: NuscenesSummary {
                min_ade_m: self.nus_min_ade.summary(),
                min_fde_m: self.nus_min_fde.summary(),
                miss_rate: Proportion::wilson_unchecked(self.nus_misses, self.agents),
            },
        }
    }

    /// The number of modes evaluated per agent.
    pub fn k(&self) -> usize {
        self.k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ground truth along +x, 1 m per step, 3 steps.
    const TRUTH: [[f64; 2]; 3] = [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]];

    /// Three modes where the lowest ADE (A) and the lowest FDE (B) are different modes.
    fn modes_ade_fde_split() -> Vec<Vec<[f64; 2]>> {
        vec![
            // A: errors 0, 0, 1.5 -> ADE 0.5, FDE 1.5, max 1.5.
            vec![[1.0, 0.0], [2.0, 0.0], [3.0, 1.5]],
            // B: errors 1.2, 1.2, 1.2 -> ADE 1.2, FDE 1.2, max 1.2.
            vec![[1.0, 1.2], [2.0, 1.2], [3.0, 1.2]],
            // C: errors 5, 5, 5 -> ADE 5, FDE 5, max 5.
            vec![[1.0, 5.0], [2.0, 5.0], [3.0, 5.0]],
        ]
    }

    #[test]
    fn displacement_by_hand() {
        let e = displacement_errors(&[[1.0, 0.0], [2.0, 3.0], [3.0, 0.5]], &TRUTH).expect("valid");
        // Errors 0, 3, 0.5.
        assert!((e.ade_m - 3.5 / 3.0).abs() < 1e-12);
        assert_eq!(e.fde_m, 0.5);
        assert_eq!(e.max_m, 3.0);
    }

    #[test]
    fn conventions_differ_by_hand() {
        let modes = modes_ade_fde_split();
        let probs = [0.2, 0.5, 0.3];
        let a = argoverse(&modes, &probs, &TRUTH, 3).expect("valid");
        // Best FDE is B (1.2): AV2 minADE is B's ADE 1.2, although A has ADE 0.5.
        assert_eq!(a.best_mode, 1);
        assert!((a.min_ade_m - 1.2).abs() < 1e-12);
        assert!((a.min_fde_m - 1.2).abs() < 1e-12);
        assert!(!a.missed);
        assert!((a.brier_min_fde - (1.2 + 0.25)).abs() < 1e-12);
        let n = nuscenes(&modes, &probs, &TRUTH, 3).expect("valid");
        assert!((n.min_ade_m - 0.5).abs() < 1e-12);
        assert!((n.min_fde_m - 1.2).abs() < 1e-12);
        assert!(!n.missed);
        // k = 1 keeps only B (p = 0.5); k = 2 keeps B and C (0.3), ranking A (0.2) out.
        let n2 = nuscenes(&modes, &probs, &TRUTH, 2).expect("valid");
        assert!((n2.min_ade_m - 1.2).abs() < 1e-12);
        let only_c = [0.0, 0.0, 1.0];
        let a1 = argoverse(&modes, &only_c, &TRUTH, 1).expect("valid");
        assert_eq!(a1.best_mode, 2);
        assert!(a1.missed);
        assert_eq!(a1.brier_min_fde, 5.0);
        assert!(nuscenes(&modes, &only_c, &TRUTH, 1).expect("valid").missed);
    }

    #[test]
    fn miss_thresholds_are_strict_and_inclusive() {
        // One mode, exact except 2.0 m off at the last step: AV2 (FDE > 2) hits, nuScenes (max >= 2) misses.
        let modes = [vec![[1.0, 0.0], [2.0, 0.0], [3.0, 2.0]]];
        assert!(!argoverse(&modes, &[1.0], &TRUTH, 6).expect("valid").missed);
        assert!(nuscenes(&modes, &[1.0], &TRUTH, 6).expect("valid").missed);
        // A mode 3 m off mid-way but exact at the end: AV2 hit (FDE 0), nuScenes miss (max 3).
        let modes = [vec![[1.0, 0.0], [2.0, 3.0], [3.0, 0.0]]];
        assert!(!argoverse(&modes, &[1.0], &TRUTH, 6).expect("valid").missed);
        assert!(nuscenes(&modes, &[1.0], &TRUTH, 6).expect("valid").missed);
    }

    #[test]
    fn top_k_order_and_errors() {
        assert_eq!(top_k_modes(&[0.2, 0.5, 0.2, 0.1], 3), Ok(vec![1, 0, 2]));
        assert_eq!(top_k_modes(&[0.2, 0.5], 9), Ok(vec![1, 0]));
        assert!(matches!(
            top_k_modes(&[0.2], 0),
            Err(MetricsError::InvalidArgument { .. })
        ));
        assert!(matches!(
            top_k_modes(&[0.2, 1.5], 1),
            Err(MetricsError::InvalidProbability { index: 1, .. })
        ));
        assert!(matches!(
            top_k_modes(&[f64::NAN], 1),
            Err(MetricsError::InvalidProbability { index: 0, .. })
        ));
        let modes = modes_ade_fde_split();
        assert!(matches!(
            argoverse(&modes, &[0.5, 0.5], &TRUTH, 3),
            Err(MetricsError::LengthMismatch { .. })
        ));
        let short = [vec![[1.0, 0.0]]];
        assert!(matches!(
            nuscenes(&short, &[1.0], &TRUTH, 1),
            Err(MetricsError::LengthMismatch {
                expected: 3,
                got: 1,
                ..
            })
        ));
        let nan = [vec![[1.0, 0.0], [f64::NAN, 0.0], [3.0, 0.0]]];
        assert!(matches!(
            nuscenes(&nan, &[1.0], &TRUTH, 1),
            Err(MetricsError::NotFinite { index: 1, .. })
        ));
    }

    #[test]
    fn accumulator_by_hand_and_merge() {
        let modes = modes_ade_fde_split();
        let mut acc = MultimodalAccumulator::new(3).expect("k > 0");
        acc.push(&modes, &[0.2, 0.5, 0.3], &TRUTH).expect("valid");
        let mut other = MultimodalAccumulator::new(3).expect("k > 0");
        other.push(&modes, &[0.0, 0.0, 1.0], &TRUTH).expect("valid");
        // The second agent has k = 3 too, so all modes count: best FDE is still B (1.2), p = 0 -> brier 2.2.
        acc.merge(&other).expect("same k");
        let s = acc.summary();
        assert_eq!(s.agents, 2);
        assert!((s.argoverse.min_ade_m.mean - 1.2).abs() < 1e-12);
        assert!((s.argoverse.brier_min_fde.mean - (1.45 + 2.2) / 2.0).abs() < 1e-12);
        assert_eq!((s.argoverse.miss_rate.successes, s.argoverse.miss_rate.trials), (0, 2));
        assert!((s.nuscenes.min_ade_m.mean - 0.5).abs() < 1e-12);
        assert!(acc.push(&modes, &[0.2, 0.5], &TRUTH).is_err());
        assert_eq!(acc.summary().agents, 2);
        assert!(acc.merge(&MultimodalAccumulator::new(1).expect("k > 0")).is_err());
        assert!(MultimodalAccumulator::new(0).is_err());
    }
}
