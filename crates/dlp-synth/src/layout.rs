//! What the simulator derives from a [`Lot`]: which aisle each spot opens onto, the aisles as straight runs of
//! lane-graph nodes, the entrance gate, and lane-offset driving paths.

use dlp_data::Lot;
use glam::DVec2;

use crate::circulation::{AisleNodes, Circulation};
use crate::geom::{offset_right, remove_reversals, signed_turn, Path};
use crate::{Error, Result};

/// A spot that opens onto an aisle, in the frame of its mouth.
#[derive(Debug, Clone)]
pub(crate) struct SpotInfo {
    pub(crate) id: u32,
    pub(crate) center: DVec2,
    /// Midpoint of the edge that faces the aisle.
    pub(crate) mouth: DVec2,
    /// Unit normal from the spot towards the aisle.
    pub(crate) n: DVec2,
    /// `n` turned clockwise: (t, n) is right-handed.
    pub(crate) t: DVec2,
    pub(crate) depth: f64,
    pub(crate) width: f64,
    pub(crate) aisle: usize,
    /// Distance from the mouth to the aisle centre line along `n`, m.
    pub(crate) d_aisle: f64,
    /// Position of the mouth along the aisle (from its first node), m.
    pub(crate) along: f64,
}

/// A straight aisle (a waypoint segment with spots along it).
#[derive(Debug, Clone)]
pub(crate) struct Aisle {
    pub(crate) nodes: Vec<usize>,
    pub(crate) start: DVec2,
    pub(crate) dir: DVec2,
    pub(crate) length: f64,
    /// Spot ids, by `along`.
    pub(crate) spots: Vec<u32>,
    pub(crate) dead_start: bool,
    pub(crate) dead_end: bool,
}

impl Aisle {
    pub(crate) fn mid(&self) -> DVec2 {
        self.start + self.dir * (self.length / 2.0)
    }

    /// Along-aisle position and lateral offset (left positive) of `p`.
    pub(crate) fn coords(&self, p: DVec2) -> (f64, f64) {
        let d = p - self.start;
        (d.dot(self.dir), self.dir.perp_dot(d))
    }
}

/// The lot as the simulator sees it.
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    /// Indexed by spot id − 1; `None` for spots that open onto no aisle.
    pub(crate) spots: Vec<Option<SpotInfo>>,
    pub(crate) aisles: Vec<Aisle>,
    pub(crate) gate_node: usize,
    /// Unit vector pointing out of the lot at the gate.
    pub(crate) gate_out: DVec2,
    /// Which way each lane-graph edge may be driven.
    pub(crate) circ: Circulation,
}

impl Layout {
    pub(crate) fn new(lot: &Lot) -> Result<Layout> {
        let graph = lot.lane_graph();
        let mut aisles = Vec::new();
        for seg in lot.segments() {
            if seg.nums < 3 {
                continue;
            }
            let dir = (seg.end_m - seg.start_m).normalize_or_zero();
            if dir == DVec2::ZERO {
                continue;
            }
            let nodes: Vec<usize> = seg.indices.clone().collect();
            let (first, last) = (nodes[0], nodes[nodes.len() - 1]);
            aisles.push(Aisle {
                dead_start: graph.neighbors(first).len() <= 1,
                dead_end: graph.neighbors(last).len() <= 1,
                nodes,
                start: seg.start_m,
                dir,
                length: seg.start_m.distance(seg.end_m),
                spots: Vec::new(),
            });
        }
        let mut spots = Vec::with_capacity(lot.spots().len());
        for spot in lot.spots() {
            let [tl, tr, br, bl] = spot.corners_m;
            let along_axis = ((tl - bl) + (tr - br)) / 2.0;
            let across_axis = ((tr - tl) + (br - bl)) / 2.0;
            let (long, short) = if along_axis.length() >= across_axis.length() {
                (along_axis, across_axis)
            } else {
                (across_axis, along_axis)
            };
            let depth = long.length();
            let width = short.length();
            let axis = long.normalize_or(DVec2::Y);
            let center = spot.center();
            let mut best: Option<(f64, SpotInfo)> = None;
            for sign in [1.0, -1.0] {
                let n = axis * sign;
                let probe = center + n * (depth / 2.0 + 1.5);
                if !lot.is_drivable(probe) {
                    continue;
                }
                for (k, a) in aisles.iter().enumerate() {
                    if a.dir.dot(axis).abs() > 0.2 {
                        continue;
                    }
                    let (s, lat) = a.coords(probe);
                    if s < -3.0 || s > a.length + 3.0 {
                        continue;
                    }
                    let mouth = center + n * (depth / 2.0);
                    let d_aisle = (a.start - mouth).dot(n);
                    if !(1.0..=8.0).contains(&d_aisle) || lat.abs() > 8.0 {
                        continue;
                    }
                    if best.as_ref().is_none_or(|(d, _)| d_aisle < *d) {
                        best = Some((
                            d_aisle,
                            SpotInfo {
                                id: spot.id,
                                center,
                                mouth,
                                n,
                                t: DVec2::new(n.y, -n.x),
                                depth,
                                width,
                                aisle: k,
                                d_aisle,
                                along: a.coords(mouth).0,
                            },
                        ));
                    }
                }
            }
            spots.push(best.map(|(_, s)| s));
        }
        for info in spots.iter().flatten() {
            aisles[info.aisle].spots.push(info.id);
        }
        for a in &mut aisles {
            a.spots.sort_by(|x, y| {
                let ax = spots[*x as usize - 1].as_ref().map_or(0.0, |s| s.along);
                let ay = spots[*y as usize - 1].as_ref().map_or(0.0, |s| s.along);
                ax.total_cmp(&ay).then(x.cmp(y))
            });
        }
        aisles.retain(|a| !a.spots.is_empty());
        // Re-index spot -> aisle after dropping aisles without spots.
        {
            let mut map = Vec::new();
            for (k, a) in aisles.iter().enumerate() {
                for &id in &a.spots {
                    map.push((id, k));
                }
            }
            for (id, k) in map {
                if let Some(s) = spots[id as usize - 1].as_mut() {
                    s.aisle = k;
                }
            }
        }
        if aisles.is_empty() {
            return Err(Error::UnusableLot {
                reason: "no spot opens onto a straight aisle of the lane graph".into(),
            });
        }
        let ent = lot.entrance_area();
        let top = DVec2::new((ent.min_m.x + ent.max_m.x) / 2.0, ent.max_m.y);
        let gate_node = (0..graph.node_count())
            .filter(|&i| graph.position_m(i).is_some_and(|p| ent.contains_closed(p)))
            .min_by(|&a, &b| {
                let da = graph.position_m(a).map_or(f64::INFINITY, |p| p.distance(top));
                let db = graph.position_m(b).map_or(f64::INFINITY, |p| p.distance(top));
                da.total_cmp(&db).then(a.cmp(&b))
            })
            .ok_or_else(|| Error::UnusableLot {
                reason: "no lane-graph node inside the entrance area".into(),
            })?;
        let gate_pos = graph.position_m(gate_node).unwrap_or(top);
        let gate_out = graph
            .neighbors(gate_node)
            .first()
            .and_then(|e| graph.position_m(e.to))
            .map_or(DVec2::Y, |q| (gate_pos - q).normalize_or(DVec2::Y));
        let segments: Vec<Vec<usize>> = lot
            .segments()
            .iter()
            .filter(|seg| seg.nums >= 3)
            .map(|seg| seg.indices.clone().collect())
            .collect();
        let keep: Vec<AisleNodes> = aisles
            .iter()
            .map(|a| AisleNodes {
                nodes: a.nodes.clone(),
                dead_start: a.dead_start,
                dead_end: a.dead_end,
            })
            .collect();
        let circ = Circulation::new(lot, gate_node, &segments, &keep);
        Ok(Layout {
            spots,
            aisles,
            gate_node,
            gate_out,
            circ,
        })
    }

    /// True when aisle `a` may be driven along its direction (`forward`) or against it, end to end.
    pub(crate) fn aisle_drivable(&self, a: usize, forward: bool) -> bool {
        let nodes = &self.aisles[a].nodes;
        if forward {
            self.circ.allowed_path(nodes)
        } else {
            let rev: Vec<usize> = nodes.iter().rev().copied().collect();
            self.circ.allowed_path(&rev)
        }
    }

    pub(crate) fn spot(&self, id: u32) -> Option<&SpotInfo> {
        self.spots.get(id.checked_sub(1)? as usize)?.as_ref()
    }

    /// The aisle the pose is driving along, with the travel sign (+1 along the aisle direction) and along position.
    pub(crate) fn aisle_at(&self, p: DVec2, heading: DVec2) -> Option<(usize, f64, f64)> {
        self.aisles.iter().enumerate().find_map(|(k, a)| {
            let (s, lat) = a.coords(p);
            let c = heading.dot(a.dir);
            (s > -2.0 && s < a.length + 2.0 && lat.abs() < 3.5 && c.abs() > 0.9).then(|| (k, c.signum(), s))
        })
    }
}

/// Smallest radius of the arcs that round a cruising lane's corners, m (see `Body::lane_corner_radius_m`): above the turning radius of the longest moving
/// vehicle (medium vehicles up to 5.3 m long, wheelbase 0.6 of that, road-wheel angle up to 0.68 rad: 3.9 m), with
/// room for the steering-rate lag, so that pure pursuit tracks the arc instead of running wide of a sharp corner.
pub(crate) const LANE_CORNER_RADIUS_M: f64 = 4.5;

/// Left turns sharper than this (rad) take the corner closer to the centre line.
const LEFT_TURN_TIGHT_RAD: f64 = 1.0;
/// The share of the lane offset kept at the vertex of a sharp left turn.
const LEFT_TURN_OFFSET_SHARE: f64 = 0.5;

/// A cruising path: the centre-line points and the lane through them (offset to the right, corners rounded by
/// arcs of the vehicle's corner radius), with the centre-line segment each lane segment belongs to.
#[derive(Debug, Clone)]
pub(crate) struct LanePath {
    pub(crate) raw: Vec<DVec2>,
    pub(crate) path: Path,
    raw_segment: Vec<usize>,
}

impl LanePath {
    pub(crate) fn new(mut raw: Vec<DVec2>, offset_m: f64, corner_radius_m: f64) -> Option<LanePath> {
        remove_reversals(&mut raw, 2.2);
        let mut offs = offset_right(&raw, offset_m);
        // At a sharp left turn the lane's offset lies on the outside of the turn, where the vehicle's front
        // swings out beyond its rear axle's arc: cut that corner's offset so the swing stays off the spots.
        for k in 1..raw.len().saturating_sub(1) {
            let a = (raw[k] - raw[k - 1]).normalize_or_zero();
            let b = (raw[k + 1] - raw[k]).normalize_or_zero();
            if signed_turn(a, b) > LEFT_TURN_TIGHT_RAD {
                offs[k] = raw[k] + (offs[k] - raw[k]) * LEFT_TURN_OFFSET_SHARE;
            }
        }
        // `rounded` refuses offset points that collapse onto their predecessor (they would leave the centre line
        // and the lane unpaired).
        let (path, raw_segment) = Path::rounded(&offs, corner_radius_m)?;
        Some(LanePath { raw, path, raw_segment })
    }

    /// The centre-line points from the segment holding arc length `s` onwards (from the segment entering the
    /// corner when `s` is on a corner's arc, so that a lane rebuilt from them rounds that corner again).
    pub(crate) fn raw_from(&self, s: f64) -> Vec<DVec2> {
        let k = self.raw_segment[self.path.segment_index(s)];
        self.raw[k..].to_vec()
    }
}
