//! Intent candidates of a vehicle at a frame: free spots inside the sensing window and lane exits.

use std::collections::BinaryHeap;

use dlp_data::geometry::{wrap_angle, Pose};
use dlp_data::lot::Frontier;
use dlp_data::token::InstanceToken;
use dlp_data::Scene;
use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::render::Renderer;

/// A free spot whose whole inset rectangle lies inside the sensing window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpotCandidate {
    /// The spot's 1-based id.
    pub spot_id: u32,
    /// The spot centre, world metres.
    pub position_m: DVec2,
    /// The spot centre in the vehicle's body frame (+x forward, +y left), metres.
    pub ego_position_m: DVec2,
    /// The spot's long axis, world radians in `[0, π)` (undirected; `Spot::heading_rad`).
    pub heading_rad: f64,
    /// Distance from the vehicle to the spot centre, metres (`‖η‖`).
    pub distance_m: f64,
    /// Absolute bearing of the spot centre from the vehicle's heading, radians in `[0, π]` (`|Δψ|`).
    pub bearing_abs_rad: f64,
}

/// A point where a lane-graph route from the vehicle leaves the sensing window: the last waypoint inside it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaneCandidate {
    /// The lane-graph node (waypoint index) of the last visible waypoint.
    pub node: usize,
    /// Its position, world metres.
    pub position_m: DVec2,
    /// Its position in the vehicle's body frame, metres.
    pub ego_position_m: DVec2,
    /// The steering needed: the absolute angle between the vehicle's heading and the direction of the edge that
    /// leaves the window, radians in `[0, π]`.
    pub steering_abs_rad: f64,
    /// The route length from the waypoint nearest the vehicle to this waypoint along the lane graph, metres.
    pub route_length_m: f64,
    /// The route's nodes, from the start node to `node`.
    pub route: Vec<usize>,
}

/// All intent candidates of one vehicle at one frame.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct IntentCandidates {
    /// Free spots, nearest first (ties by id).
    pub spots: Vec<SpotCandidate>,
    /// Lane exits, least steering first, then shorter route, then node index (the lane-weight order).
    pub lanes: Vec<LaneCandidate>,
}

/// True when `p` (world) lies strictly inside the window of half-side `limit_m` around `pose` (the toolkit's
/// `_is_visible`).
fn inside(pose: &Pose, limit_m: f64, p: DVec2) -> bool {
    let e = pose.ego_from_world().transform_point2(p);
    e.x.abs() < limit_m && e.y.abs() < limit_m
}

impl Renderer<'_> {
    /// The intent candidates of `inst` at its frame, with the renderer's sensing window (`L = size_px·res/2`),
    /// spot margin and free-spot test. Deterministic.
    pub fn intent_candidates(&self, scene: &Scene, inst: InstanceToken) -> Result<IntentCandidates> {
        let i = scene.instance(inst)?;
        let pose = Pose::new(i.coords_m, i.heading_rad);
        let limit = self.config().sensing_limit_m();
        let lot = self.lot();
        // Only the shapes near the window are collected: a candidate spot lies inside it.
        let prep = self.prepare_near(scene, i.frame, pose.position_m)?;
        let ego_from_world = pose.ego_from_world();

        let mut spots = Vec::new();
        let inside_all = |q: &[DVec2; 4]| q.iter().all(|&p| inside(&pose, limit, p));
        for index in self.free_spots_near(&prep, pose.position_m, inside_all) {
            let spot = &lot.spots()[index];
            let center = spot.center();
            let e = ego_from_world.transform_point2(center);
            spots.push(SpotCandidate {
                spot_id: spot.id,
                position_m: center,
                ego_position_m: e,
                heading_rad: spot.heading_rad(),
                distance_m: e.length(),
                bearing_abs_rad: e.y.atan2(e.x).abs(),
            });
        }
        spots.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m).then(a.spot_id.cmp(&b.spot_id)));

        let graph = lot.lane_graph();
        let mut lanes = Vec::new();
        if let Some(start) = graph.nearest_node(pose.position_m) {
            let visible: Vec<bool> = (0..graph.node_count())
                .map(|n| graph.position_m(n).is_some_and(|p| inside(&pose, limit, p)))
                .collect();
            if visible[start] {
                // Dijkstra over the visible nodes.
                let mut dist = vec![f64::INFINITY; graph.node_count()];
                let mut prev = vec![usize::MAX; graph.node_count()];
                let mut heap = BinaryHeap::new();
                dist[start] = 0.0;
                heap.push(Frontier { cost: 0.0, node: start });
                while let Some(Frontier { cost, node }) = heap.pop() {
                    if cost > dist[node] {
                        continue;
                    }
                    for e in graph.neighbors(node) {
                        if !visible[e.to] {
                            continue;
                        }
                        let c = cost + e.length_m;
                        if c < dist[e.to] {
                            dist[e.to] = c;
                            prev[e.to] = node;
                            heap.push(Frontier { cost: c, node: e.to });
                        }
                    }
                }
                for (u, &du) in dist.iter().enumerate() {
                    if !du.is_finite() {
                        continue;
                    }
                    let Some(pu) = graph.position_m(u) else { continue };
                    let mut best: Option<f64> = None;
                    for e in graph.neighbors(u).iter().filter(|e| !visible[e.to]) {
                        let Some(pv) = graph.position_m(e.to) else { continue };
                        let d = pv - pu;
                        let steer = wrap_angle(d.y.atan2(d.x) - pose.heading_rad).abs();
                        if best.is_none_or(|b| steer < b) {
                            best = Some(steer);
                        }
                    }
                    let Some(steering_abs_rad) = best else { continue };
                    let mut route = vec![u];
                    while let Some(&last) = route.last() {
                        let p = prev[last];
                        if p == usize::MAX {
                            break;
                        }
                        route.push(p);
                    }
                    route.reverse();
                    lanes.push(LaneCandidate {
                        node: u,
                        position_m: pu,
                        ego_position_m: ego_from_world.transform_point2(pu),
                        steering_abs_rad,
                        route_length_m: du,
                        route,
                    });
                }
            }
        }
        lanes.sort_by(|a, b| {
            a.steering_abs_rad
                .total_cmp(&b.steering_abs_rad)
                .then(a.route_length_m.total_cmp(&b.route_length_m))
                .then(a.node.cmp(&b.node))
        });
        Ok(IntentCandidates { spots, lanes })
    }
}
