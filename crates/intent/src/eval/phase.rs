//! Top-k by decision phase: where in a driver's decision each test group falls (before it chose the spot it
//! parks in, between that choice and its manoeuvre, during the manoeuvre), read from the simulator's sidecars
//! (`dlp_data::sidecar`). Real scenes have no sidecar, and then there is no phase table.

use dlp_data::sidecar::{Phase, PhaseLookup};
use dlp_data::Scene;
use serde::{Deserialize, Serialize};

use super::top1_top3;
use crate::dataset::Sample;
use crate::error::Result;

/// The test groups of one phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhaseRow {
    /// The phase.
    pub phase: Phase,
    /// Groups in it.
    pub groups: usize,
    /// `[top-1, top-3]` of the intent model (null when there are none).
    pub cnn: [Option<f64>; 2],
    /// `[top-1, top-3]` of the baseline.
    pub ekf: [Option<f64>; 2],
}

/// Top-1 and top-3 of both models by phase, one row per phase in time order; empty unless every scene has its
/// phases (`phases[i]` for `scenes[i]`, from the scene's sidecar).
pub fn by_phase(
    scenes: &[Scene],
    phases: &[Option<PhaseLookup>],
    samples: &[Sample],
    cnn: &[usize],
    ekf: &[usize],
) -> Result<Vec<PhaseRow>> {
    let Some(lookups) = phases.iter().map(Option::as_ref).collect::<Option<Vec<_>>>() else {
        return Ok(Vec::new());
    };
    if lookups.len() != scenes.len() {
        return Ok(Vec::new());
    }
    let mut of_sample = Vec::with_capacity(samples.len());
    for s in samples {
        let agent = scenes[s.scene].instance(s.instance)?.agent;
        of_sample.push(lookups[s.scene].phase(agent, s.frame_index));
    }
    Ok(Phase::ALL
        .iter()
        .map(|&phase| {
            let inside: Vec<usize> = (0..samples.len()).filter(|&i| of_sample[i] == phase).collect();
            PhaseRow {
                phase,
                groups: inside.len(),
                cnn: top1_top3(&inside, cnn),
                ekf: top1_top3(&inside, ekf),
            }
        })
        .collect())
}
