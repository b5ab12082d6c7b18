//! The physics baseline's intent scores: how close the propagated path passes to each candidate, turned into
//! probabilities by a softmax with a fitted temperature.
//!
//! For a candidate at `c` (a spot centre or a lane point) and a path `p₀, p₁, …, p_n` (the filtered current
//! position followed by the propagated poses), the distance is the minimum Euclidean distance from `c` to the
//! polyline through the path points (segments included, not just the vertices). The probabilities are
//! `softmax(−d / T)` over a group's candidates: a candidate the path runs through gets the most mass, and the
//! temperature `T` (m) says how fast the mass falls off with distance.

use serde::{Deserialize, Serialize};

use crate::ekf::{Ekf, PoseLike};
use crate::error::{PhysicsError, Result};

/// The search interval of [`fit_temperature`], m: `T` is fitted in `[MIN_TEMPERATURE_M, MAX_TEMPERATURE_M]`.
pub const MIN_TEMPERATURE_M: f64 = 1e-3;
/// Upper end of the temperature search interval, m.
pub const MAX_TEMPERATURE_M: f64 = 1e3;

/// Minimum distance from `candidate` to the polyline through the positions of `path` (a single point: the
/// distance to it). An empty path or non-finite coordinates are errors.
pub fn distance_to_path<P: PoseLike>(path: &[P], candidate: [f64; 2]) -> Result<f64> {
    if path.is_empty() {
        return Err(PhysicsError::Empty { what: "path" });
    }
    check_finite("candidate", 0, &candidate)?;
    let points: Vec<[f64; 2]> = path
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let [x, y, _] = p.xy_psi();
            check_finite("path", i, &[x, y]).map(|()| [x, y])
        })
        .collect::<Result<_>>()?;
    let mut best = point_segment_distance(candidate, points[0], points[0]);
    for w in points.windows(2) {
        best = best.min(point_segment_distance(candidate, w[0], w[1]));
    }
    Ok(best)
}

/// [`distance_to_path`] for each candidate.
pub fn candidate_distances<P: PoseLike>(path: &[P], candidates: &[[f64; 2]]) -> Result<Vec<f64>> {
    candidates.iter().map(|&c| distance_to_path(path, c)).collect()
}

/// `softmax(−d / T)` over one group's distances (computed stably, by subtracting the smallest distance first).
/// Empty or non-finite distances and a temperature that is not finite and positive are errors.
pub fn softmax_probabilities(distances: &[f64], temperature_m: f64) -> Result<Vec<f64>> {
    crate::error::check_positive("temperature_m", temperature_m)?;
    check_distances(distances)?;
    let d_min = distances.iter().copied().fold(f64::INFINITY, f64::min);
    let weights: Vec<f64> = distances.iter().map(|d| (-(d - d_min) / temperature_m).exp()).collect();
    let total: f64 = weights.iter().sum();
    Ok(weights.into_iter().map(|w| w / total).collect())
}

/// The log-likelihood `Σ_groups log softmax(−d / T)[label]` of labelled groups (distances of all candidates, index
/// of the true one).
pub fn log_likelihood(groups: &[(Vec<f64>, usize)], temperature_m: f64) -> Result<f64> {
    crate::error::check_positive("temperature_m", temperature_m)?;
    check_groups(groups)?;
    Ok(log_likelihood_unchecked(groups, temperature_m))
}

/// The temperature `T` (m) maximising [`log_likelihood`] over labelled groups, deterministically.
///
/// The search runs on `u = ln T` over `[ln MIN_TEMPERATURE_M, ln MAX_TEMPERATURE_M]`: a grid of 121 points (steps
/// of 0.115 in `u`, a factor 1.12 in `T`), then a golden-section search (80 iterations) on the grid cell either
/// side of the best grid point. The log-likelihood is concave in `1/T` (a linear term minus a log-sum-exp), hence
/// unimodal in `u`, so the refinement finds the maximum to within floating-point precision whenever it lies inside
/// the interval. When the data favour a temperature outside it (for example every label is the strictly nearest
/// candidate, which pushes `T` to 0), the result is the nearest end. Groups with one candidate carry no
/// information; if all are such, the result is `MIN_TEMPERATURE_M` (the first grid point of a flat likelihood).
pub fn fit_temperature(groups: &[(Vec<f64>, usize)]) -> Result<f64> {
    check_groups(groups)?;
    const GRID: usize = 121;
    let (lo, hi) = (MIN_TEMPERATURE_M.ln(), MAX_TEMPERATURE_M.ln());
    let step = (hi - lo) / (GRID - 1) as f64;
    let ll = |u: f64| log_likelihood_unchecked(groups, u.exp());
    let mut best = (0usize, f64::NEG_INFINITY);
    for i in 0..GRID {
        let v = ll(lo + step * i as f64);
        if v > best.1 {
            best = (i, v);
        }
    }
    let centre = lo + step * best.0 as f64;
    let (mut a, mut b) = ((centre - step).max(lo), (centre + step).min(hi));
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let mut c = b - ratio * (b - a);
    let mut d = a + ratio * (b - a);
    let (mut fc, mut fd) = (ll(c), ll(d));
    for _ in 0..80 {
        if fc >= fd {
            b = d;
            d = c;
            fd = fc;
            c = b - ratio * (b - a);
            fc = ll(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + ratio * (b - a);
            fd = ll(d);
        }
    }
    let refined = 0.5 * (a + b);
    // Keep the grid point if the refinement did not improve on it (flat likelihoods).
    let u = if ll(refined) > best.1 { refined } else { centre };
    // The ends exactly, not exp(ln(end)) with its rounding.
    Ok(if u <= lo {
        MIN_TEMPERATURE_M
    } else if u >= hi {
        MAX_TEMPERATURE_M
    } else {
        u.exp()
    })
}

/// The physics intent baseline: filter the history, propagate `horizon_steps`, and score candidates by their
/// distance to the path `[filtered current position, propagated positions…]` with `softmax(−d / T)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntentBaseline {
    /// The filter.
    pub ekf: Ekf,
    /// Number of propagated steps (the paper's horizon: 10).
    pub horizon_steps: usize,
    /// Time between history poses and between propagated steps, s (the paper's: 0.4).
    pub dt_s: f64,
    /// Softmax temperature, m (fit it with [`fit_temperature`] on the training scenes).
    pub temperature_m: f64,
}

/// One candidate's score from [`IntentBaseline::score`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CandidateScore {
    /// Distance from the candidate to the path, m.
    pub distance_m: f64,
    /// Its probability within the group.
    pub probability: f64,
}

impl IntentBaseline {
    /// The path the candidates are measured against: the filtered current pose, then the propagated poses.
    pub fn path<P: PoseLike>(&self, history: &[P]) -> Result<Vec<[f64; 3]>> {
        let state = self.ekf.filter(history, self.dt_s)?;
        let mut path = vec![state.pose()];
        path.extend(self.ekf.propagate(&state, self.horizon_steps, self.dt_s)?);
        Ok(path)
    }

    /// Each candidate's distance to the [`path`](Self::path) (the input of [`fit_temperature`]).
    pub fn distances<P: PoseLike>(&self, history: &[P], candidates: &[[f64; 2]]) -> Result<Vec<f64>> {
        if candidates.is_empty() {
            return Err(PhysicsError::Empty { what: "candidates" });
        }
        candidate_distances(&self.path(history)?, candidates)
    }

    /// Each candidate's distance and probability, in the order given (candidates in the history's frame).
    pub fn score<P: PoseLike>(&self, history: &[P], candidates: &[[f64; 2]]) -> Result<Vec<CandidateScore>> {
        let distances = self.distances(history, candidates)?;
        let probabilities = softmax_probabilities(&distances, self.temperature_m)?;
        Ok(distances
            .into_iter()
            .zip(probabilities)
            .map(|(distance_m, probability)| CandidateScore {
                distance_m,
                probability,
            })
            .collect())
    }
}

fn log_likelihood_unchecked(groups: &[(Vec<f64>, usize)], temperature_m: f64) -> f64 {
    groups
        .iter()
        .map(|(d, label)| {
            let d_min = d.iter().copied().fold(f64::INFINITY, f64::min);
            let lse: f64 = d.iter().map(|x| (-(x - d_min) / temperature_m).exp()).sum::<f64>().ln();
            -(d[*label] - d_min) / temperature_m - lse
        })
        .sum()
}

fn point_segment_distance(c: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
    let (acx, acy) = (c[0] - a[0], c[1] - a[1]);
    let len2 = abx * abx + aby * aby;
    let t = if len2 > 0.0 {
        ((acx * abx + acy * aby) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (acx - t * abx).hypot(acy - t * aby)
}

fn check_finite(what: &'static str, index: usize, v: &[f64]) -> Result<()> {
    match v.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(PhysicsError::NotFinite { what, index, value }),
        None => Ok(()),
    }
}

fn check_distances(distances: &[f64]) -> Result<()> {
    if distances.is_empty() {
        return Err(PhysicsError::Empty { what: "distances" });
    }
    match distances.iter().position(|d| !d.is_finite()) {
        Some(index) => Err(PhysicsError::NotFinite {
            what: "distances",
            index,
            value: distances[index],
        }),
        None => Ok(()),
    }
}

fn check_groups(groups: &[(Vec<f64>, usize)]) -> Result<()> {
    if groups.is_empty() {
        return Err(PhysicsError::Empty { what: "groups" });
    }
    for (group, (d, label)) in groups.iter().enumerate() {
        if d.is_empty() {
            return Err(PhysicsError::Empty {
                what: "group distances",
            });
        }
        // A non-finite distance is reported with the index of its group.
        if let Some(&value) = d.iter().find(|x| !x.is_finite()) {
            return Err(PhysicsError::NotFinite {
                what: "groups",
                index: group,
                value,
            });
        }
        if *label >= d.len() {
            return Err(PhysicsError::LabelOutOfRange {
                group,
                label: *label,
                len: d.len(),
            });
        }
    }
    Ok(())
}
