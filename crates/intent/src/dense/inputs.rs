//! What the dense model sees of a group: the unpainted picture, each spot candidate's pixel in it, its scaled
//! scalar features, the vehicle's scaled scalars; and a batch of groups as tensors.

use candle_core::{Device, Tensor};
use dlp_data::Scene;
use raster::Renderer;

use super::config::DenseConfig;
use super::model::SpotPixel;
use crate::dataset::{pose_history, Sample};
use crate::error::{Error, Result};
use crate::features::{route_cos_and_length, VehicleContext};
use crate::train::{baseline_distances, BaselineSettings};

/// Scalar features per spot candidate: distance `‖η‖ / L`, bearing `|Δψ| / π`, the lane-graph route's first-edge
/// cosine with the heading and its length `/ 2L`, the EKF's distance from its propagated path to the spot `/ L`
/// (the physics prior as an input), the spot's ego-frame position `x / L`, `y / L`, `cos 2(θ_spot − ψ)` (the
/// spot's long axis against the heading; axes are undirected), how much closer the vehicle came to it over the
/// last [`APPROACH_STRIDES`] sample strides `/ L` (negative when approaching), its distance rank among the
/// group's spots as `1 / (1 + rank)` (the nearest 1), and its distance from the constant-speed, constant-turn-rate
/// predictions of the vehicle's position [`CTRV_HORIZONS_S`] ahead `/ L` (signed speed, so a reversing vehicle is
/// predicted backwards), and from the vehicle's past over [`HISTORY_STRIDES`] sample strides: the spot's position
/// in the body frame of the oldest pose `x / L`, `y / L` and the closest the past path came to it `/ L`. `L` is
/// the sensing limit.
pub const SPOT_FEATURES: usize = 15;

/// Scalar features of the vehicle: speed `/ 5 m/s`, tangential acceleration `/ 2 m/s²`, yaw rate `/ 0.5 rad/s`
/// (from the heading one sample stride earlier; 0 at a track's first sample), and the signed longitudinal speed
/// `/ 5 m/s` from the displacement over that stride (negative when reversing; 0 at a track's first sample), the path
/// length over the last [`HISTORY_STRIDES`] strides `/ 20 m` and the heading change over them `/ π`.
pub const VEHICLE_FEATURES: usize = 6;

/// The sample strides of the past the history features look at (4 s at the default 0.4 s stride; fewer at the
/// start of a track).
pub const HISTORY_STRIDES: usize = 10;

/// The sample strides over which a spot's approach is measured (2 s at the default 0.4 s stride).
pub const APPROACH_STRIDES: usize = 5;

/// The horizons of the constant-turn-rate predictions the spot features measure distances from, s.
pub const CTRV_HORIZONS_S: [f64; 2] = [1.0, 3.0];

/// The ego-frame position (x forward, y left) after `t_s` seconds at signed speed `v_mps` and yaw rate
/// `omega_rps`, both held constant.
fn ctrv_ego_position(v_mps: f64, omega_rps: f64, t_s: f64) -> glam::DVec2 {
    if omega_rps.abs() < 1e-6 {
        return glam::DVec2::new(v_mps * t_s, 0.0);
    }
    let r = v_mps / omega_rps;
    let a = omega_rps * t_s;
    glam::DVec2::new(r * a.sin(), r * (1.0 - a.cos()))
}

/// One group's inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseGroup {
    /// The unpainted crop as `[3, S, S]` floats in `[0, 1]`, rows in the picture's (y-up) order; empty for a
    /// model that sees no picture.
    pub image: Vec<f32>,
    /// Each spot candidate's centre in the crop, `(col, row)` pixel coordinates.
    pub pixels: Vec<[f64; 2]>,
    /// `SPOT_FEATURES` scaled values per spot, spot by spot.
    pub spot_features: Vec<f32>,
    /// The vehicle's scaled scalars.
    pub vehicle_features: [f32; VEHICLE_FEATURES],
    /// The label: an index into the spots, or their number for bypass.
    pub label: usize,
}

/// The inputs of `sample` (a group of `scene`) for a model of config `cfg`: its picture from `renderer` (kept
/// only when `cfg` sees it; the pixels come from the crop either way), the EKF distances from `baseline` (with
/// the samples' `stride_frames`).
pub fn dense_group(
    cfg: &DenseConfig,
    scene: &Scene,
    renderer: &Renderer<'_>,
    sample: &Sample,
    baseline: &BaselineSettings,
    stride_frames: usize,
) -> Result<DenseGroup> {
    let crop = renderer.crop(scene, sample.instance)?;
    let limit = renderer.config().sensing_limit_m();
    let v = VehicleContext::new(scene, sample.instance, renderer.lot())?;
    let ekf = baseline_distances(baseline, scene, sample, stride_frames)?;
    let to_px = crop.pixel_from_ego();
    let inst = scene.instance(sample.instance)?;
    let history = pose_history(scene, sample.instance, HISTORY_STRIDES, stride_frames)?;
    let stride_s = stride_frames as f64 * dlp_data::FRAME_PERIOD_S;
    let (yaw_rate, signed_speed) = match history.as_slice() {
        [.., old, now] => {
            let heading = glam::DVec2::new(now[2].cos(), now[2].sin());
            let moved = glam::DVec2::new(now[0] - old[0], now[1] - old[1]);
            (
                dlp_data::wrap_angle(now[2] - old[2]) / stride_s,
                moved.dot(heading) / stride_s,
            )
        }
        _ => (0.0, 0.0),
    };
    let at = |k: usize| glam::DVec2::new(history[k][0], history[k][1]);
    let approach_from = at(history.len().saturating_sub(APPROACH_STRIDES + 1));
    let past: Vec<glam::DVec2> = (0..history.len()).map(at).collect();
    let oldest_heading = history[0][2];
    let from_oldest = glam::DAffine2::from_angle_translation(oldest_heading, at(0)).inverse();
    let path_m: f64 = past.windows(2).map(|w| w[0].distance(w[1])).sum();
    let turned = dlp_data::wrap_angle(history[history.len() - 1][2] - oldest_heading);
    let predicted = CTRV_HORIZONS_S.map(|t| ctrv_ego_position(signed_speed, yaw_rate, t));
    let mut by_distance: Vec<usize> = (0..sample.spots.len()).collect();
    by_distance.sort_by(|&a, &b| sample.spots[a].distance_m.total_cmp(&sample.spots[b].distance_m));
    let mut rank = vec![0usize; sample.spots.len()];
    for (r, &i) in by_distance.iter().enumerate() {
        rank[i] = r;
    }
    let mut pixels = Vec::with_capacity(sample.spots.len());
    let mut spot_features = Vec::with_capacity(sample.spots.len() * SPOT_FEATURES);
    for ((spot, ekf_m), rank) in sample.spots.iter().zip(&ekf).zip(&rank) {
        let p = to_px.transform_point2(spot.ego_position_m);
        pixels.push([p.x, p.y]);
        let (route_cos, route_m) = route_cos_and_length(&v, renderer.lot(), spot.position_m);
        let axis = 2.0 * (spot.heading_rad - v.pose.heading_rad);
        let then = from_oldest.transform_point2(spot.position_m);
        let closest_m = past
            .iter()
            .map(|p| p.distance(spot.position_m))
            .fold(f64::INFINITY, f64::min);
        spot_features.extend(
            [
                spot.distance_m / limit,
                spot.bearing_abs_rad / std::f64::consts::PI,
                route_cos,
                route_m / (2.0 * limit),
                ekf_m / limit,
                spot.ego_position_m.x / limit,
                spot.ego_position_m.y / limit,
                axis.cos(),
                (spot.distance_m - approach_from.distance(spot.position_m)) / limit,
                1.0 / (1.0 + *rank as f64),
                predicted[0].distance(spot.ego_position_m) / limit,
                predicted[1].distance(spot.ego_position_m) / limit,
                then.x / limit,
                then.y / limit,
                closest_m / limit,
            ]
            .map(|x| x as f32),
        );
    }
    let vehicle_features = [
        inst.speed_mps / 5.0,
        inst.acceleration.tangential_mps2 / 2.0,
        yaw_rate / 0.5,
        signed_speed / 5.0,
        path_m / 20.0,
        turned / std::f64::consts::PI,
    ]
    .map(|x| x as f32);
    if let Some(bad) = spot_features.iter().chain(&vehicle_features).find(|x| !x.is_finite()) {
        return Err(Error::Shape {
            what: "dense features",
            expected: "finite values".into(),
            got: format!("{bad} for instance {}", sample.instance),
        });
    }
    Ok(DenseGroup {
        image: if cfg.picture { crop.to_chw_f32() } else { Vec::new() },
        pixels,
        spot_features,
        vehicle_features,
        label: sample.label,
    })
}

/// A batch of groups as the model's inputs.
#[derive(Debug, Clone)]
pub struct DenseBatch {
    /// `[B, 3, S, S]`, or `[B, 0]` for a model that sees no picture.
    pub images: Tensor,
    /// Every spot, picture by picture.
    pub spots: Vec<SpotPixel>,
    /// `[N, SPOT_FEATURES]`.
    pub spot_features: Tensor,
    /// `[B, VEHICLE_FEATURES]`.
    pub vehicle_features: Tensor,
    /// Each group's label (spots first, bypass = its spot count).
    pub labels: Vec<usize>,
}

impl DenseBatch {
    /// Stacks `groups` of a model of config `cfg` (each picture `raster.size_px` square, or none) on `device`.
    pub fn new(groups: &[DenseGroup], cfg: &DenseConfig, device: &Device) -> Result<DenseBatch> {
        let b = groups.len();
        let size_px = cfg.raster.size_px as usize;
        let plane = if cfg.picture { 3 * size_px * size_px } else { 0 };
        if b == 0 {
            return Err(Error::NoData {
                what: "an empty batch of dense groups".into(),
            });
        }
        if let Some(g) = groups
            .iter()
            .find(|g| g.image.len() != plane || g.spot_features.len() != g.pixels.len() * SPOT_FEATURES)
        {
            return Err(Error::Shape {
                what: "dense group",
                expected: format!("{plane} image values and {SPOT_FEATURES} features per spot"),
                got: format!(
                    "{} values, {} features for {} spots",
                    g.image.len(),
                    g.spot_features.len(),
                    g.pixels.len()
                ),
            });
        }
        let mut images = Vec::with_capacity(b * plane);
        let mut spots = Vec::new();
        let mut spot_features = Vec::new();
        let mut vehicle = Vec::with_capacity(b * VEHICLE_FEATURES);
        for (item, g) in groups.iter().enumerate() {
            images.extend_from_slice(&g.image);
            spots.extend(g.pixels.iter().map(|p| SpotPixel {
                item,
                col_px: p[0],
                row_px: p[1],
            }));
            spot_features.extend_from_slice(&g.spot_features);
            vehicle.extend_from_slice(&g.vehicle_features);
        }
        let n = spots.len();
        let images = if cfg.picture {
            Tensor::from_vec(images, (b, 3, size_px, size_px), device)?
        } else {
            Tensor::zeros((b, 0), candle_core::DType::F32, device)?
        };
        Ok(DenseBatch {
            images,
            spots,
            spot_features: Tensor::from_vec(spot_features, (n, SPOT_FEATURES), device)?,
            vehicle_features: Tensor::from_vec(vehicle, (b, VEHICLE_FEATURES), device)?,
            labels: groups.iter().map(|g| g.label).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::ctrv_ego_position;

    #[test]
    fn constant_turn_rate_predictions_follow_the_arc_forwards_and_backwards() {
        let straight = ctrv_ego_position(2.0, 0.0, 1.5);
        assert!((straight.x - 3.0).abs() < 1e-12 && straight.y == 0.0);
        // A quarter circle of radius 2/π to the left in 1 s.
        let q = ctrv_ego_position(1.0, std::f64::consts::FRAC_PI_2, 1.0);
        let r = 2.0 / std::f64::consts::PI;
        assert!((q.x - r).abs() < 1e-12 && (q.y - r).abs() < 1e-12, "{q}");
        // Reversing with a positive yaw rate (the nose swings left): the vehicle ends behind and to its right.
        let back = ctrv_ego_position(-1.0, 0.3, 2.0);
        assert!(back.x < 0.0 && back.y < 0.0, "{back}");
        // Tiny yaw rates agree with the straight line.
        let nearly = ctrv_ego_position(2.0, 1e-8, 1.5);
        assert!((nearly - straight).length() < 1e-6);
    }
}
