//! Physical plausibility audit of a DLP scene: overlaps between vehicles and with obstacles, speed and
//! acceleration bounds, heading continuity and pavement. It reads only the scene and the lot, so it audits any DLP
//! scene (generated or real); the validation tests and `cargo xtask synth --audit` use it.

use std::collections::HashMap;

use dlp_data::types::Instance;
use dlp_data::{wrap_angle, Lot, Scene};
use glam::DVec2;
use serde::Serialize;

use crate::geom::Obb;

/// Bounds an audit checks against.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AuditLimits {
    /// Largest tolerated box penetration (noise included), m.
    pub overlap_m: f64,
    /// Highest speed, m/s.
    pub speed_mps: f64,
    /// Largest |acceleration| (lateral and tangential combined), m/s^2.
    pub acceleration_mps2: f64,
    /// Largest heading change between consecutive instances, rad.
    pub heading_step_rad: f64,
    /// Overlaps are checked on every `frame_stride`-th frame (1 = all).
    pub frame_stride: usize,
}

impl Default for AuditLimits {
    /// The bounds of the simulator's acceptance tests: 0.1 m, 6 m/s, 3.5 m/s^2, 0.2 rad per frame, every 5th frame.
    fn default() -> Self {
        AuditLimits {
            overlap_m: 0.1,
            speed_mps: 6.0,
            acceleration_mps2: 3.5,
            heading_step_rad: 0.2,
            frame_stride: 5,
        }
    }
}

/// One violation: what, when, where, and by how much.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Violation {
    /// Frame timestamp, s.
    pub time_s: f64,
    /// Position of the (first) vehicle involved, lot frame, m.
    pub at_m: [f64; 2],
    /// The measured value (penetration m, speed m/s, acceleration m/s^2 or heading step rad).
    pub value: f64,
    /// Agent tokens involved; for an obstacle the second entry is the obstacle token.
    pub tokens: Vec<String>,
}

/// A category of violations: how many and the worst one.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ViolationSet {
    /// Number of violations (overlaps: box pairs per checked frame; others: instances).
    pub count: usize,
    /// The violation with the largest value.
    pub worst: Option<Violation>,
}

impl ViolationSet {
    fn add(&mut self, v: Violation) {
        self.count += 1;
        if self.worst.as_ref().is_none_or(|w| v.value > w.value) {
            self.worst = Some(v);
        }
    }
}

/// What [`audit_scene`] found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct AuditReport {
    /// Frames whose overlaps were checked.
    pub frames_checked: usize,
    /// Checked frames with at least one overlap beyond the limit.
    pub frames_with_overlap: usize,
    /// Vehicle-vehicle overlaps.
    pub vehicle_overlaps: ViolationSet,
    /// Vehicle-obstacle overlaps.
    pub obstacle_overlaps: ViolationSet,
    /// Instances faster than the limit.
    pub speeding: ViolationSet,
    /// Instances with |acceleration| over the limit.
    pub hard_acceleration: ViolationSet,
    /// Heading jumps between consecutive instances of an agent.
    pub heading_jumps: ViolationSet,
    /// Vehicle instances (not pedestrians or bicycles) whose centre is neither paved nor inside a spot.
    pub off_pavement: ViolationSet,
    /// Realism, not a violation: the median of |speed from finite differences of the coordinates − the speed
    /// field| over consecutive instances of moving agents ([`fd_speed_error_median`]), m/s.
    pub median_fd_speed_error_mps: Option<f64>,
}

impl AuditReport {
    /// True when no category has a violation.
    pub fn is_clean(&self) -> bool {
        [
            &self.vehicle_overlaps,
            &self.obstacle_overlaps,
            &self.speeding,
            &self.hard_acceleration,
            &self.heading_jumps,
            &self.off_pavement,
        ]
        .iter()
        .all(|s| s.count == 0)
    }
}

fn time_of(scene: &Scene, i: &Instance) -> f64 {
    scene.frame(i.frame).map_or(f64::NAN, |f| f.timestamp_s)
}

fn at(p: DVec2) -> [f64; 2] {
    [p.x, p.y]
}

/// The median, over each pair of consecutive instances of an agent where both move (speed field above
/// `MOVING_THRESHOLD_MPS`), of |distance between their coordinates / time between their frames − the mean of
/// their speed fields|, m/s: how well the coordinates agree with the speeds, as a user differentiating the
/// positions sees it. `None` when no agent moves.
pub fn fd_speed_error_median(scene: &Scene) -> Option<f64> {
    let moving = crate::MOVING_THRESHOLD_MPS;
    let mut errors = Vec::new();
    for a in scene.agents() {
        let Ok(chain) = scene.agent_instances(a.token) else {
            continue;
        };
        for w in chain.windows(2) {
            let (p, q) = (w[0], w[1]);
            let dt = time_of(scene, q) - time_of(scene, p);
            if p.speed_mps > moving && q.speed_mps > moving && dt > 0.0 {
                let fd = p.coords_m.distance(q.coords_m) / dt;
                errors.push((fd - 0.5 * (p.speed_mps + q.speed_mps)).abs());
            }
        }
    }
    if errors.is_empty() {
        return None;
    }
    errors.sort_by(f64::total_cmp);
    Some(errors[errors.len() / 2])
}

/// Audits `scene` on `lot` against `limits`. Pedestrians and bicycles are skipped: they are not boxes that must
/// stay apart.
pub fn audit_scene(scene: &Scene, lot: &Lot, limits: &AuditLimits) -> AuditReport {
    let mut r = AuditReport {
        median_fd_speed_error_mps: fd_speed_error_median(scene),
        ..AuditReport::default()
    };
    let vehicles: HashMap<_, _> = scene
        .agents()
        .iter()
        .filter(|a| a.agent_type.is_vehicle())
        .map(|a| (a.token, a.size))
        .collect();
    for a in scene.agents().iter().filter(|a| vehicles.contains_key(&a.token)) {
        let Ok(chain) = scene.agent_instances(a.token) else {
            continue;
        };
        // Records instance `i` of this agent in `set`, with the measured `value`.
        let flag = |set: &mut ViolationSet, i: &Instance, value: f64| {
            set.add(Violation {
                time_s: time_of(scene, i),
                at_m: at(i.coords_m),
                value,
                tokens: vec![a.token.to_string()],
            })
        };
        for w in chain.windows(2) {
            let dh = wrap_angle(w[1].heading_rad - w[0].heading_rad).abs();
            if dh > limits.heading_step_rad {
                flag(&mut r.heading_jumps, w[1], dh);
            }
        }
        for &i in &chain {
            if i.speed_mps > limits.speed_mps {
                flag(&mut r.speeding, i, i.speed_mps);
            }
            let acc = i.acceleration.lateral_mps2.hypot(i.acceleration.tangential_mps2);
            if acc > limits.acceleration_mps2 {
                flag(&mut r.hard_acceleration, i, acc);
            }
            let p = i.coords_m;
            if !(crate::on_pavement(lot, p) || lot.spots().iter().any(|s| s.contains(p))) {
                flag(&mut r.off_pavement, i, 0.0);
            }
        }
    }
    let obstacles: Vec<(Obb, String)> = scene
        .obstacles()
        .iter()
        .map(|o| {
            (
                Obb::new(o.coords_m, o.heading_rad, o.size.length_m, o.size.width_m),
                o.token.to_string(),
            )
        })
        .collect();
    for f in scene.frames().step_by(limits.frame_stride.max(1)) {
        r.frames_checked += 1;
        let boxes: Vec<(Obb, String)> = f
            .instances
            .iter()
            .filter_map(|&t| scene.instance(t).ok())
            .filter_map(|i| {
                let sz = vehicles.get(&i.agent)?;
                Some((
                    Obb::new(i.coords_m, i.heading_rad, sz.length_m, sz.width_m),
                    i.agent.to_string(),
                ))
            })
            .collect();
        let before = r.vehicle_overlaps.count + r.obstacle_overlaps.count;
        // Records the overlap of `a` with `b` in `set` when it is deeper than the limit.
        let check = |set: &mut ViolationSet, (a, ta): &(Obb, String), (b, tb): &(Obb, String)| {
            let p = a.penetration_m(b);
            if p > limits.overlap_m {
                set.add(Violation {
                    time_s: f.timestamp_s,
                    at_m: at(a.center_m),
                    value: p,
                    tokens: vec![ta.clone(), tb.clone()],
                });
            }
        };
        for (k, a) in boxes.iter().enumerate() {
            for b in &boxes[k + 1..] {
                check(&mut r.vehicle_overlaps, a, b);
            }
            for o in &obstacles {
                check(&mut r.obstacle_overlaps, a, o);
            }
        }
        if r.vehicle_overlaps.count + r.obstacle_overlaps.count > before {
            r.frames_with_overlap += 1;
        }
    }
    r
}
