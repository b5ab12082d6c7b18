//! Training samples: every vehicle in mode "incoming" on a frame grid whose future resolves its intent, with its
//! candidates and label, and the rendering of a sample's candidate images on the fly.

use dlp_data::mode::InstanceMode;
use dlp_data::token::InstanceToken;
use dlp_data::Scene;
use raster::{BevImage, Renderer, SpotCandidate};
use serde::{Deserialize, Serialize};

use crate::config::IntentConfig;
use crate::error::{Error, Result};
use crate::features::{group_features, VehicleContext};

/// How samples are drawn from scenes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleConfig {
    /// Frames between samples of one vehicle (10 = 0.4 s at 25 Hz); samples sit on frames whose index is a
    /// multiple of it.
    pub stride_frames: usize,
    /// A spot is the intent when its centre comes within this distance of the future track, metres.
    pub hit_radius_m: f64,
    /// The speed below which an instance counts as static for the modes, m/s.
    pub static_threshold_mps: f64,
}

impl Default for SampleConfig {
    /// Stride 10 frames, 1.25 m, 0.02 m/s (the toolkit's threshold).
    fn default() -> Self {
        SampleConfig {
            stride_frames: 10,
            hit_radius_m: 1.25,
            static_threshold_mps: dlp_data::STATIC_THRESHOLD_MPS,
        }
    }
}

impl SampleConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        if self.stride_frames == 0 {
            return bad("stride_frames", "0".into());
        }
        if !(self.hit_radius_m.is_finite() && self.hit_radius_m > 0.0) {
            return bad(
                "hit_radius_m",
                format!("{} is not a positive distance", self.hit_radius_m),
            );
        }
        if !(self.static_threshold_mps.is_finite() && self.static_threshold_mps >= 0.0) {
            return bad(
                "static_threshold_mps",
                format!("{} is not a non-negative speed", self.static_threshold_mps),
            );
        }
        Ok(())
    }
}

/// One (vehicle, frame) group: its candidates and which one it took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Index of the scene in the caller's scene list.
    pub scene: usize,
    /// The vehicle's instance at the sample frame.
    pub instance: InstanceToken,
    /// Index of the frame in its scene.
    pub frame_index: usize,
    /// The free-spot candidates (nearest first), the raster crate's.
    pub spots: Vec<SpotCandidate>,
    /// Positions of the lane intents (exits of the sensing window) in lane-weight order, world metres.
    pub lane_positions_m: Vec<glam::DVec2>,
    /// The label: an index into `spots`, or `spots.len()` for bypass.
    pub label: usize,
}

impl Sample {
    /// Number of candidates scored by the model: the spots and bypass.
    pub fn group_size(&self) -> usize {
        self.spots.len() + 1
    }

    /// Whether the label is the bypass candidate.
    pub fn is_bypass(&self) -> bool {
        self.label == self.spots.len()
    }
}

/// The label of a vehicle at `inst` with candidate `spots`, or `None` while its future does not resolve it.
///
/// Walking the future track from the current instance, the first position within `hit_radius_m` of a candidate's
/// centre labels the nearest such candidate. Without a hit the label is bypass if the future leaves the sensing
/// window (it drove past everything visible) or the track ends before the scene's last frame (the vehicle left);
/// otherwise (the track runs to the scene's end inside the window without reaching a candidate) it is unresolved.
pub fn label_of(
    scene: &Scene,
    inst: InstanceToken,
    spots: &[SpotCandidate],
    sensing_limit_m: f64,
    hit_radius_m: f64,
) -> Result<Option<usize>> {
    let cur = scene.instance(inst)?;
    let ego_from_world = dlp_data::Pose::new(cur.coords_m, cur.heading_rad).ego_from_world();
    let mut left_window = false;
    let mut node = Some(cur);
    let mut last = cur;
    while let Some(i) = node {
        let hit = spots
            .iter()
            .enumerate()
            .map(|(k, s)| (k, s.position_m.distance(i.coords_m)))
            .filter(|&(_, d)| d <= hit_radius_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, _)) = hit {
            return Ok(Some(k));
        }
        let e = ego_from_world.transform_point2(i.coords_m);
        left_window |= e.x.abs() >= sensing_limit_m || e.y.abs() >= sensing_limit_m;
        last = i;
        node = scene.next_instance(i);
    }
    let last_frame = scene.frame_index(last.frame)?;
    let ended_early = last_frame + 1 < scene.frame_count();
    Ok((left_window || ended_early).then_some(spots.len()))
}

/// Every sample of a scene: vehicles in mode "incoming" at frames on the grid, with at least one spot candidate
/// (a group of the bypass alone decides nothing) and a resolved label; in frame order, then the frame's instance
/// order.
pub fn scene_samples(
    scene_index: usize,
    scene: &Scene,
    renderer: &Renderer<'_>,
    cfg: &SampleConfig,
) -> Result<Vec<Sample>> {
    scene_samples_observed(scene_index, scene, renderer, cfg, &|| {})
}

/// [`scene_samples`], its frames searched in parallel (the groups come back in frame order, as from
/// [`scene_samples`]), calling `on_frame` after each sampled frame: a full-size scene holds 15,000 frames and
/// takes tens of seconds.
pub fn scene_samples_observed(
    scene_index: usize,
    scene: &Scene,
    renderer: &Renderer<'_>,
    cfg: &SampleConfig,
    on_frame: &(dyn Fn() + Sync),
) -> Result<Vec<Sample>> {
    use rayon::prelude::*;
    cfg.validate()?;
    let lot = renderer.lot();
    let mut incoming = std::collections::HashSet::new();
    for agent in scene.agents() {
        if !agent.agent_type.is_known_vehicle() {
            continue;
        }
        for (tok, mode) in scene.agent_modes(agent.token, lot, cfg.static_threshold_mps)? {
            if mode == InstanceMode::Incoming {
                incoming.insert(tok);
            }
        }
    }
    let frames: Vec<(usize, &dlp_data::types::Frame)> = scene.frames().enumerate().step_by(cfg.stride_frames).collect();
    let per_frame: Vec<Result<Vec<Sample>>> = frames
        .into_par_iter()
        .map(|(frame_index, frame)| {
            let groups = frame_samples(scene_index, scene, renderer, cfg, &incoming, frame_index, frame);
            on_frame();
            groups
        })
        .collect();
    Ok(per_frame.into_iter().collect::<Result<Vec<_>>>()?.concat())
}

/// The groups of one frame: its incoming vehicles with spot candidates and a label.
fn frame_samples(
    scene_index: usize,
    scene: &Scene,
    renderer: &Renderer<'_>,
    cfg: &SampleConfig,
    incoming: &std::collections::HashSet<InstanceToken>,
    frame_index: usize,
    frame: &dlp_data::types::Frame,
) -> Result<Vec<Sample>> {
    let limit = renderer.config().sensing_limit_m();
    let mut out = Vec::new();
    for &inst in &frame.instances {
        if !incoming.contains(&inst) {
            continue;
        }
        let cands = renderer.intent_candidates(scene, inst)?;
        if cands.spots.is_empty() {
            continue;
        }
        let Some(label) = label_of(scene, inst, &cands.spots, limit, cfg.hit_radius_m)? else {
            continue;
        };
        out.push(Sample {
            scene: scene_index,
            instance: inst,
            frame_index,
            lane_positions_m: cands.lanes.iter().map(|l| l.position_m).collect(),
            spots: cands.spots,
            label,
        });
    }
    Ok(out)
}

/// The pose history of the vehicle at `inst`, oldest first, ending at `inst`: up to `steps + 1` poses
/// `stride_frames` frames apart (fewer when its track starts later), as `[x, y, heading]` (world).
pub fn pose_history(scene: &Scene, inst: InstanceToken, steps: usize, stride_frames: usize) -> Result<Vec<[f64; 3]>> {
    let mut cur = Some(scene.instance(inst)?);
    let mut out = Vec::with_capacity(steps + 1);
    'outer: while let Some(i) = cur {
        out.push([i.coords_m.x, i.coords_m.y, i.heading_rad]);
        if out.len() > steps {
            break;
        }
        let mut p = i;
        for _ in 0..stride_frames {
            match scene.prev_instance(p) {
                Some(q) => p = q,
                None => break 'outer,
            }
        }
        cur = Some(p);
    }
    out.reverse();
    Ok(out)
}

/// The pictures and features of one group.
#[derive(Debug, Clone)]
pub struct GroupInputs {
    /// The base crop (the bypass candidate's image).
    pub base: BevImage,
    /// One image per spot candidate, that spot painted.
    pub painted: Vec<BevImage>,
    /// `(M + 1) · F` scaled features: spots in order, then bypass.
    pub features: Vec<f32>,
}

/// Renders a sample's group (`scene` must be the sample's scene; `renderer` uses `cfg.raster`).
pub fn group_inputs(
    scene: &Scene,
    renderer: &Renderer<'_>,
    cfg: &IntentConfig,
    sample: &Sample,
) -> Result<GroupInputs> {
    let base = renderer.crop(scene, sample.instance)?;
    let ids: Vec<u32> = sample.spots.iter().map(|s| s.spot_id).collect();
    let painted = renderer.candidate_images(&base, &ids)?;
    let v = VehicleContext::new(scene, sample.instance, renderer.lot())?;
    let features = group_features(cfg, &v, renderer.lot(), &sample.spots);
    Ok(GroupInputs {
        base,
        painted,
        features,
    })
}

/// One training item: candidate `k` of a sample (`k == spots.len()` = bypass) as `[3, S, S]` floats, its `F`
/// scaled features and its target (1 for the label, else 0).
pub fn candidate_item(
    scene: &Scene,
    renderer: &Renderer<'_>,
    cfg: &IntentConfig,
    sample: &Sample,
    k: usize,
) -> Result<(Vec<f32>, Vec<f32>, f32)> {
    if k > sample.spots.len() {
        return Err(Error::Shape {
            what: "candidate index",
            expected: format!("0..={}", sample.spots.len()),
            got: k.to_string(),
        });
    }
    let base = renderer.crop(scene, sample.instance)?;
    let image = match sample.spots.get(k) {
        Some(s) => renderer.paint_spot(&base, s.spot_id)?,
        None => base,
    };
    let v = VehicleContext::new(scene, sample.instance, renderer.lot())?;
    let f = cfg.features.len();
    let all = group_features(cfg, &v, renderer.lot(), &sample.spots);
    let features = all[k * f..(k + 1) * f].to_vec();
    let target = if k == sample.label { 1.0 } else { 0.0 };
    Ok((image.to_chw_f32(), features, target))
}
