//! Top-k by decision phase: where in a driver's decision each test group falls (before it chose the spot it
//! parks in, between that choice and its manoeuvre, during the manoeuvre), read from the simulator's sidecars
//! (`dlp_data::sidecar`). Real scenes have no sidecar, and then there is no phase table. The manoeuvring groups are
//! split once more, by whether the vehicle has yet moved backwards since its manoeuvre began ([`has_reversed`]):
//! a reverse-in manoeuvre first drives past its spot, so before that its motion says little about which spot.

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

/// The manoeuvring groups of one part: before or after the vehicle's first backward motion in the manoeuvre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReversalRow {
    /// `before_reversing` (nose-in manoeuvres stay here throughout) or `after_reversing`.
    pub part: String,
    /// Groups in it.
    pub groups: usize,
    /// `[top-1, top-3]` of the intent model (null when there are none).
    pub cnn: [Option<f64>; 2],
    /// `[top-1, top-3]` of the baseline.
    pub ekf: [Option<f64>; 2],
}

/// Frames over which a backward motion is measured (0.4 s at 25 Hz).
pub const REVERSAL_WINDOW_FRAMES: usize = 10;

/// Signed speed along the heading below which a vehicle moves backwards, m/s (well beyond the annotation noise's
/// finite-difference error, about 0.1 m/s on generated scenes).
pub const REVERSAL_SPEED_MPS: f64 = -0.3;

/// Whether a track (positions m and headings rad, one per frame in time order) ever moves backwards: a window of
/// [`REVERSAL_WINDOW_FRAMES`] frames whose displacement along the window's first heading is below
/// [`REVERSAL_SPEED_MPS`].
pub fn has_reversed(poses: &[(glam::DVec2, f64)]) -> bool {
    let dt_s = REVERSAL_WINDOW_FRAMES as f64 * dlp_data::FRAME_PERIOD_S;
    poses.windows(REVERSAL_WINDOW_FRAMES + 1).any(|w| {
        let ((p0, h0), (p1, _)) = (w[0], w[REVERSAL_WINDOW_FRAMES]);
        (p1 - p0).dot(glam::DVec2::from_angle(h0)) / dt_s < REVERSAL_SPEED_MPS
    })
}

/// The track of `sample`'s vehicle from frame `from_frame` (or its first frame, if later) to the sample's frame.
fn track_since(scene: &Scene, sample: &Sample, from_frame: usize) -> Result<Vec<(glam::DVec2, f64)>> {
    let mut poses = Vec::new();
    let mut cur = Some(scene.instance(sample.instance)?);
    let steps = sample.frame_index.saturating_sub(from_frame);
    while let Some(i) = cur {
        poses.push((i.coords_m, i.heading_rad));
        if poses.len() > steps {
            break;
        }
        cur = scene.prev_instance(i);
    }
    poses.reverse();
    Ok(poses)
}

/// The phases of every scene, or `None` when a scene has none (a real scene: no phase tables).
fn every_lookup<'a>(scenes: &[Scene], phases: &'a [Option<PhaseLookup>]) -> Option<Vec<&'a PhaseLookup>> {
    let lookups = phases.iter().map(Option::as_ref).collect::<Option<Vec<_>>>()?;
    (lookups.len() == scenes.len()).then_some(lookups)
}

/// Top-1 and top-3 of both models over the manoeuvring groups, before and after the vehicle's first backward
/// motion since its manoeuvre began; empty when [`by_phase`] is.
pub fn manoeuvring_by_reversal(
    scenes: &[Scene],
    phases: &[Option<PhaseLookup>],
    samples: &[Sample],
    cnn: &[usize],
    ekf: &[usize],
) -> Result<Vec<ReversalRow>> {
    let Some(lookups) = every_lookup(scenes, phases) else {
        return Ok(Vec::new());
    };
    let (mut before, mut after) = (Vec::new(), Vec::new());
    for (i, s) in samples.iter().enumerate() {
        let scene = &scenes[s.scene];
        let agent = scene.instance(s.instance)?.agent;
        let Some(parking) = lookups[s.scene].parking(agent) else {
            continue;
        };
        if s.frame_index < parking.maneuver_frame {
            continue;
        }
        if has_reversed(&track_since(scene, s, parking.maneuver_frame)?) {
            after.push(i);
        } else {
            before.push(i);
        }
    }
    Ok([("before_reversing", before), ("after_reversing", after)]
        .into_iter()
        .map(|(part, inside)| ReversalRow {
            part: part.into(),
            groups: inside.len(),
            cnn: top1_top3(&inside, cnn),
            ekf: top1_top3(&inside, ekf),
        })
        .collect())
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
    let Some(lookups) = every_lookup(scenes, phases) else {
        return Ok(Vec::new());
    };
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

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    #[test]
    fn a_track_reverses_only_when_it_moves_backwards_faster_than_the_threshold() {
        // Forward at 1.3 m/s along +x (heading 0) for 2 s, then a stop, then backwards at 0.5 m/s.
        let dt = dlp_data::FRAME_PERIOD_S;
        let mut poses: Vec<(DVec2, f64)> = (0..50).map(|k| (DVec2::new(1.3 * dt * k as f64, 0.0), 0.0)).collect();
        let end = poses[49].0;
        poses.extend((0..20).map(|_| (end, 0.0)));
        assert!(!has_reversed(&poses), "forward then standing");
        // Jitter of 2 cm per frame is no reversal.
        let jitter: Vec<(DVec2, f64)> = (0..40).map(|k| (DVec2::new(0.02 * (k % 2) as f64, 0.0), 0.0)).collect();
        assert!(!has_reversed(&jitter));
        poses.extend((1..=15).map(|k| (end - DVec2::new(0.5 * dt * k as f64, 0.0), 0.0)));
        assert!(has_reversed(&poses), "backwards at 0.5 m/s");
        // Heading pi: moving along -x is forward.
        let turned: Vec<(DVec2, f64)> = (0..30)
            .map(|k| (DVec2::new(-dt * k as f64, 0.0), std::f64::consts::PI))
            .collect();
        assert!(!has_reversed(&turned));
    }
}
