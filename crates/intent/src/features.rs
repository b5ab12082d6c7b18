//! The scalar features of each candidate ([`crate::FeatureSet`]), raw and scaled.

use dlp_data::geometry::Pose;
use dlp_data::token::InstanceToken;
use dlp_data::{Lot, Scene};
use glam::DVec2;
use raster::SpotCandidate;

use crate::config::{FeatureSet, IntentConfig};
use crate::error::Result;

/// A route point closer than this to the vehicle does not define the route's first direction (m).
const FIRST_EDGE_MIN_M: f64 = 1.0;

/// What the features need to know about the vehicle at its frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleContext {
    /// The vehicle's pose (world).
    pub pose: Pose,
    /// Its unsigned speed, m/s.
    pub speed_mps: f64,
    /// Distance from it to the centre of the lot's entrance area, m.
    pub entrance_distance_m: f64,
    /// Time since its first instance in the scene, minutes.
    pub time_in_scene_min: f64,
}

impl VehicleContext {
    /// The context of `inst` in `scene` on `lot`.
    pub fn new(scene: &Scene, inst: InstanceToken, lot: &Lot) -> Result<VehicleContext> {
        let i = scene.instance(inst)?;
        let agent = scene.agent(i.agent)?;
        let first = scene.instance(agent.first_instance)?;
        let t_now = scene.frame(i.frame)?.timestamp_s;
        let t_first = scene.frame(first.frame)?.timestamp_s;
        let e = lot.entrance_area();
        let entrance = (e.min_m + e.max_m) / 2.0;
        Ok(VehicleContext {
            pose: Pose::new(i.coords_m, i.heading_rad),
            speed_mps: i.speed_mps,
            entrance_distance_m: i.coords_m.distance(entrance),
            time_in_scene_min: (t_now - t_first).max(0.0) / 60.0,
        })
    }
}

/// The raw (unscaled) features of a spot candidate.
pub fn spot_features_raw(set: FeatureSet, v: &VehicleContext, lot: &Lot, spot: &SpotCandidate) -> Vec<f64> {
    match set {
        FeatureSet::Paper => vec![spot.distance_m, spot.bearing_abs_rad],
        FeatureSet::Reference => {
            let (cos, length) = route_cos_and_length(v, lot, spot.position_m);
            vec![cos, length, v.speed_mps, v.entrance_distance_m, v.time_in_scene_min]
        }
    }
}

/// The raw features of the bypass candidate: zeros for the candidate-specific ones.
pub fn bypass_features_raw(set: FeatureSet, v: &VehicleContext) -> Vec<f64> {
    match set {
        FeatureSet::Paper => vec![0.0, 0.0],
        FeatureSet::Reference => vec![0.0, 0.0, v.speed_mps, v.entrance_distance_m, v.time_in_scene_min],
    }
}

/// Cosine between the heading and the route's first direction, and the route length (m), from the vehicle to
/// `goal_m` through the lane graph: route = vehicle → nearest waypoint → … → waypoint nearest the goal → goal, its
/// length including both snaps; its first direction points at the first route point (waypoints, then the goal)
/// at least 1 m from the vehicle. Without a route (empty or disconnected graph): the straight line.
pub(crate) fn route_cos_and_length(v: &VehicleContext, lot: &Lot, goal_m: DVec2) -> (f64, f64) {
    let p = v.pose.position_m;
    let heading = DVec2::new(v.pose.heading_rad.cos(), v.pose.heading_rad.sin());
    let (points, length) = match lot.lane_graph().route(p, goal_m) {
        Some(r) => {
            let mut pts = r.points_m.clone();
            pts.push(goal_m);
            (pts, r.snap_start_m + r.length_m + r.snap_end_m)
        }
        None => (vec![goal_m], p.distance(goal_m)),
    };
    let target = points
        .iter()
        .copied()
        .find(|q| q.distance(p) >= FIRST_EDGE_MIN_M)
        .unwrap_or(goal_m);
    let d = target - p;
    let cos = if d.length() > 0.0 {
        d.normalize().dot(heading)
    } else {
        1.0
    };
    (cos, length)
}

/// The scaled features of a group, `(M + 1) · F` values: the `M` spots in order, then the bypass candidate.
pub fn group_features(cfg: &IntentConfig, v: &VehicleContext, lot: &Lot, spots: &[SpotCandidate]) -> Vec<f32> {
    let mut out = Vec::with_capacity((spots.len() + 1) * cfg.features.len());
    let mut push = |raw: Vec<f64>| {
        out.extend(raw.iter().zip(&cfg.feature_scale).map(|(x, s)| (x * s) as f32));
    };
    for s in spots {
        push(spot_features_raw(cfg.features, v, lot, s));
    }
    push(bypass_features_raw(cfg.features, v));
    out
}
