//! Samples from DLP scenes: an agent's history and future on the 0.4 s grid in its body frame at t = 0, its
//! ground-truth intent, and its history images rendered on the fly in the fixed t = 0 window.
//!
//! **Ground-truth intent.** Walking the agent's track forward from t = 0 (every frame, no horizon): the first
//! parking spot whose centre lies inside the sensing window at t = 0 and comes within
//! [`SampleConfig::spot_radius_m`] of a track point is a spot intent (its centre); if the track leaves the sensing
//! window first, the point where it leaves is a lane intent (the analogue of the lane candidates at the sensing
//! boundary); if it does neither, the track's last point. Only the spot intent is painted into images.
//!
//! **History images.** Image `t` shows the scene at the history step's own frame, cropped in the window of the
//! t = 0 pose, with the agent drawn (red) at its pose of that step (`raster::Renderer::crop_at`).

use candle_core::{Device, Tensor};
use dlp_data::geometry::Pose;
use dlp_data::token::InstanceToken;
use dlp_data::{Lot, Scene};
use glam::DVec2;
use raster::{BevImage, Renderer};
use serde::{Deserialize, Serialize};

use crate::config::TrajectoryConfig;
use crate::error::{Error, Result};
use crate::model::ModelInput;

/// Which instances become samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleConfig {
    /// Frames between the t = 0 instants of consecutive samples of one agent (25 = one sample per second).
    pub every_frames: usize,
    /// Minimum straight-line displacement over the predicted horizon, metres (drops standing vehicles).
    pub min_displacement_m: f64,
    /// A spot is the intent when its centre comes this close to the future track, metres (the reference's 1.25).
    pub spot_radius_m: f64,
    /// Half-side of the sensing window in which spot intents are looked for and lane intents end, metres.
    pub sensing_limit_m: f64,
}

impl Default for SampleConfig {
    fn default() -> Self {
        SampleConfig {
            every_frames: 25,
            min_displacement_m: 1.0,
            spot_radius_m: 1.25,
            sensing_limit_m: 20.0,
        }
    }
}

impl SampleConfig {
    /// Checks every field: a positive stride, and non-negative finite distances (the radius and the sensing
    /// window positive).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        if self.every_frames == 0 {
            return bad("samples.every_frames", "must be at least 1".into());
        }
        if !(self.min_displacement_m.is_finite() && self.min_displacement_m >= 0.0) {
            return bad(
                "samples.min_displacement_m",
                format!("{} is not finite and non-negative", self.min_displacement_m),
            );
        }
        for (field, v) in [
            ("samples.spot_radius_m", self.spot_radius_m),
            ("samples.sensing_limit_m", self.sensing_limit_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} is not positive and finite"));
            }
        }
        Ok(())
    }
}

/// What the agent heads for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intent {
    /// The intent point, world metres.
    pub position_m: DVec2,
    /// The parking spot, for spot intents (`None` for lane intents).
    pub spot_id: Option<u32>,
}

/// One sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Index of the scene in the slice the samples were extracted from.
    pub scene: usize,
    /// The agent's instance at t = 0.
    pub instance: InstanceToken,
    /// The agent's world pose at t = 0 (the body frame of every other field).
    pub origin: Pose,
    /// The history instances, oldest first, ending with `instance`.
    pub history_instances: Vec<InstanceToken>,
    /// History poses `(x, y, ψ)` in the body frame, oldest first; the last is `(0, 0, 0)`.
    pub history: Vec<[f32; 3]>,
    /// Future poses `(x, y, ψ)` in the body frame at `dt, 2·dt, ...`, headings wrapped.
    pub future: Vec<[f32; 3]>,
    /// Signed speed at t = 0, m/s (for the physics baseline).
    pub speed_mps: f64,
    /// The ground-truth intent.
    pub intent: Intent,
}

impl Sample {
    /// The intent point in the body frame at t = 0.
    pub fn intent_body(&self) -> [f32; 2] {
        let p = self.origin.ego_from_world().transform_point2(self.intent.position_m);
        [p.x as f32, p.y as f32]
    }

    /// The future in world coordinates (positions m, headings rad).
    pub fn future_world(&self) -> Vec<Pose> {
        body_to_world(&self.origin, &self.future)
    }
}

/// Poses `(x, y, ψ)` in the body frame of `origin` to world poses.
pub fn body_to_world(origin: &Pose, poses: &[[f32; 3]]) -> Vec<Pose> {
    let t = origin.world_from_ego();
    poses
        .iter()
        .map(|p| {
            Pose::new(
                t.transform_point2(DVec2::new(f64::from(p[0]), f64::from(p[1]))),
                dlp_data::wrap_angle(origin.heading_rad + f64::from(p[2])),
            )
        })
        .collect()
}

/// The samples of `scene` (index `scene_index`) for the model's grid, in frame order then agent order.
pub fn extract_samples(
    scene: &Scene,
    scene_index: usize,
    lot: &Lot,
    cfg: &TrajectoryConfig,
    sc: &SampleConfig,
) -> Result<Vec<Sample>> {
    let past = cfg.history_steps - 1;
    let stride = cfg.stride_frames;
    let every = sc.every_frames.max(1);
    let mut out = Vec::new();
    let n_frames = scene.frames().len();
    let first = past * stride;
    let mut k = first;
    while k + cfg.future_steps * stride < n_frames {
        let Some(frame) = scene.frame_by_index(k) else { break };
        for &token in &frame.instances {
            let inst = scene.instance(token)?;
            if !scene.agent(inst.agent)?.agent_type.is_known_vehicle() {
                continue;
            }
            if let Some(s) = sample_at(scene, scene_index, lot, cfg, sc, token)? {
                out.push(s);
            }
        }
        k += every;
    }
    Ok(out)
}

/// The samples of every scene of `scenes` (their [`Sample::scene`] indexing that slice), capped at `cap` by a
/// seeded subset ([`seeded::subset`]: the same `seed` keeps the same samples, in extraction order).
pub fn extract_subset(
    scenes: &[Scene],
    lot: &Lot,
    cfg: &TrajectoryConfig,
    sc: &SampleConfig,
    cap: Option<usize>,
    seed: u64,
) -> Result<Vec<Sample>> {
    let mut all = Vec::new();
    for (i, s) in scenes.iter().enumerate() {
        all.extend(extract_samples(s, i, lot, cfg, sc)?);
    }
    Ok(seeded::subset(all, cap, seed))
}

/// The sample of instance `token` at t = 0, or `None` if its grid is incomplete or it barely moves.
pub fn sample_at(
    scene: &Scene,
    scene_index: usize,
    lot: &Lot,
    cfg: &TrajectoryConfig,
    sc: &SampleConfig,
    token: InstanceToken,
) -> Result<Option<Sample>> {
    let grid = scene.states_on_grid(token, cfg.history_steps - 1, cfg.future_steps, cfg.stride_frames)?;
    if !grid.is_complete() {
        return Ok(None);
    }
    let states: Vec<_> = grid.states.iter().flatten().collect();
    let origin = states[cfg.history_steps - 1].pose;
    let rel = |p: &Pose| {
        let r = p.relative_to(&origin);
        [r.position_m.x as f32, r.position_m.y as f32, r.heading_rad as f32]
    };
    let history: Vec<[f32; 3]> = states[..cfg.history_steps].iter().map(|s| rel(&s.pose)).collect();
    let future: Vec<[f32; 3]> = states[cfg.history_steps..].iter().map(|s| rel(&s.pose)).collect();
    let last = future.last().copied().unwrap_or([0.0; 3]);
    if f64::from(last[0].hypot(last[1])) < sc.min_displacement_m {
        return Ok(None);
    }
    let intent = ground_truth_intent(scene, lot, sc, token, &origin)?;
    Ok(Some(Sample {
        scene: scene_index,
        instance: token,
        origin,
        history_instances: states[..cfg.history_steps].iter().map(|s| s.instance).collect(),
        history,
        future,
        speed_mps: states[cfg.history_steps - 1].signed_speed_mps,
        intent,
    }))
}

/// The ground-truth intent of the agent of `token` (see the module documentation).
pub fn ground_truth_intent(
    scene: &Scene,
    lot: &Lot,
    sc: &SampleConfig,
    token: InstanceToken,
    origin: &Pose,
) -> Result<Intent> {
    let ego_from_world = origin.ego_from_world();
    let limit = sc.sensing_limit_m;
    let inside = |p: DVec2| {
        let e = ego_from_world.transform_point2(p);
        e.x.abs() < limit && e.y.abs() < limit
    };
    let spots: Vec<(u32, DVec2)> = lot
        .spots()
        .iter()
        .map(|s| (s.id, s.center()))
        .filter(|(_, c)| inside(*c))
        .collect();
    let r2 = sc.spot_radius_m * sc.spot_radius_m;
    let mut last = origin.position_m;
    for (_, inst) in scene.walk_future(token)? {
        let p = inst.coords_m;
        if let Some((id, c)) = spots.iter().find(|(_, c)| c.distance_squared(p) <= r2) {
            return Ok(Intent {
                position_m: *c,
                spot_id: Some(*id),
            });
        }
        if !inside(p) {
            return Ok(Intent {
                position_m: p,
                spot_id: None,
            });
        }
        last = p;
    }
    Ok(Intent {
        position_m: last,
        spot_id: None,
    })
}

/// Renders the history images of `sample` into `out` (one per history step, reusing its buffers), with `spot`
/// painted purple into each when given.
pub fn render_history(
    renderer: &Renderer<'_>,
    scene: &Scene,
    sample: &Sample,
    spot: Option<u32>,
    out: &mut Vec<BevImage>,
) -> Result<()> {
    render_crops(renderer, scene, &sample.history_instances, sample.origin, spot, out)
}

/// Renders the crops of `instances` in the frame of `origin` into `out` (one per instance, reusing its buffers),
/// with `spot` painted purple into each when given: the history images of a sample or of a live agent.
pub fn render_crops(
    renderer: &Renderer<'_>,
    scene: &Scene,
    instances: &[InstanceToken],
    origin: Pose,
    spot: Option<u32>,
    out: &mut Vec<BevImage>,
) -> Result<()> {
    out.resize_with(instances.len(), BevImage::default);
    let mut base = BevImage::default();
    for (img, &inst) in out.iter_mut().zip(instances) {
        match spot {
            Some(id) => {
                renderer.crop_at_into(scene, inst, origin, &mut base)?;
                renderer.paint_spot_into(&base, id, img)?;
            }
            None => renderer.crop_at_into(scene, inst, origin, img)?,
        }
    }
    Ok(())
}

/// A training or evaluation batch: the model input and the ground-truth future `[B, N, 3]`.
#[derive(Debug, Clone)]
pub struct Batch {
    /// The model input (images rendered when the model uses them; the ground-truth intent).
    pub input: ModelInput,
    /// The ground-truth future `[B, N, 3]`.
    pub future: Tensor,
}

impl Batch {
    /// The same batch on `device` (batches are built on the host by the loader's workers).
    pub fn to_device(&self, device: &Device) -> Result<Batch> {
        Ok(Batch {
            input: self.input.to_device(device)?,
            future: self.future.to_device(device)?,
        })
    }
}

/// Builds a batch of `samples` (their `scene` indices point into `scenes`). Images are rendered when the config
/// uses them, with the ground-truth spot painted when [`TrajectoryConfig::paint_intent_spot`] is set.
pub fn make_batch(
    cfg: &TrajectoryConfig,
    renderer: Option<&Renderer<'_>>,
    scenes: &[&Scene],
    samples: &[&Sample],
    device: &Device,
) -> Result<Batch> {
    let b = samples.len();
    if b == 0 {
        return Err(Error::Input {
            reason: "empty batch".into(),
        });
    }
    let (t, n) = (cfg.history_steps, cfg.future_steps);
    let mut hist: Vec<f32> = Vec::with_capacity(b * t * 3);
    let mut fut: Vec<f32> = Vec::with_capacity(b * n * 3);
    let mut intent: Vec<f32> = Vec::with_capacity(b * 2);
    for s in samples {
        if s.history.len() != t || s.future.len() != n {
            return Err(Error::Input {
                reason: format!(
                    "sample has {} history and {} future poses, the model {t} and {n}",
                    s.history.len(),
                    s.future.len()
                ),
            });
        }
        hist.extend(s.history.iter().flatten());
        fut.extend(s.future.iter().flatten());
        intent.extend(s.intent_body());
    }
    let images = if cfg.uses_images() {
        let renderer = renderer.ok_or_else(|| Error::Input {
            reason: "the model uses images but no renderer was given".into(),
        })?;
        let px = cfg.image_size_px();
        let mut data = Vec::with_capacity(b * t * 3 * px * px);
        let mut imgs = Vec::new();
        for s in samples {
            let scene = scenes.get(s.scene).ok_or_else(|| Error::Input {
                reason: format!("sample scene index {} out of range ({} scenes)", s.scene, scenes.len()),
            })?;
            let spot = if cfg.paint_intent_spot { s.intent.spot_id } else { None };
            render_history(renderer, scene, s, spot, &mut imgs)?;
            for im in &imgs {
                if (im.width() as usize, im.height() as usize) != (px, px) {
                    return Err(Error::Input {
                        reason: format!(
                            "renderer gives {}x{} images, the model takes {px}x{px}",
                            im.width(),
                            im.height()
                        ),
                    });
                }
                data.extend(im.to_chw_f32());
            }
        }
        Some(Tensor::from_vec(data, (b, t, 3, px, px), device)?)
    } else {
        None
    };
    Ok(Batch {
        input: ModelInput {
            images,
            history: Tensor::from_vec(hist, (b, t, 3), device)?,
            intent: Tensor::from_vec(intent, (b, 2), device)?,
        },
        future: Tensor::from_vec(fut, (b, n, 3), device)?,
    })
}

#[cfg(test)]
mod config_tests {
    use super::*;

    #[test]
    fn sample_config_fields_are_checked() {
        SampleConfig::default().validate().expect("default");
        let field = |c: SampleConfig| match c.validate() {
            Err(Error::InvalidConfig { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let d = SampleConfig::default;
        assert_eq!(field(SampleConfig { every_frames: 0, ..d() }), "samples.every_frames");
        assert_eq!(
            field(SampleConfig {
                min_displacement_m: -1.0,
                ..d()
            }),
            "samples.min_displacement_m"
        );
        assert_eq!(
            field(SampleConfig {
                spot_radius_m: f64::NAN,
                ..d()
            }),
            "samples.spot_radius_m"
        );
        assert_eq!(
            field(SampleConfig {
                sensing_limit_m: -5.0,
                ..d()
            }),
            "samples.sensing_limit_m"
        );
    }
}
