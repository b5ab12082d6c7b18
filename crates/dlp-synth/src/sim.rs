//! The traffic simulation: static obstacles, Poisson arrivals, cruising with progressive stochastic spot choice,
//! car following and reservations, parking and unparking maneuvers, leaving through the gate.

use dlp_data::types::AgentType;
use dlp_data::Lot;
use glam::DVec2;

use crate::config::SynthConfig;
use crate::geom::{turn_angle, Obb, Path};
use crate::layout::{LanePath, Layout, SpotInfo, LANE_CORNER_RADIUS_M};
use crate::maneuver::{parked_pose, plan_park, plan_turnaround, plan_unpark, Checker, ParkStyle, Piece};
use crate::rng::{hash_normal, SimRng};
use crate::vehicle::{pursuit_steer, Body, Kin};

/// Seconds per frame (25 fps).
pub(crate) const DT_S: f64 = 0.04;
/// Normal braking used for following and stopping, m/s².
const COMFORT_DECEL: f64 = 1.8;
/// How far before a dead end's last node the lane stops, m.
const DEAD_END_PULLBACK_M: f64 = 3.5;
/// Largest lateral acceleration the speed choice allows, m/s².
const MAX_LATERAL_MPS2: f64 = 2.0;
/// Largest total acceleration (tangential and lateral together) the controller commands, m/s².
const MAX_TOTAL_ACCEL_MPS2: f64 = 2.7;
/// A cruising vehicle is down to a corner's speed this far before the corner (pure pursuit starts turning a
/// look-ahead early and the steering needs a while to wind up), and keeps it this far past it, m.
const CORNER_LEAD_M: f64 = 4.0;
/// How often (frames) drivers look for spots.
const SEARCH_EVERY: usize = 5;
/// A cruising vehicle chooses its next aisle when its lane has this much left, m (enough to see the junctions
/// it will cross next).
const ROUTE_EXTEND_M: f64 = 30.0;
/// Longest chord string pulling may lay across removed route points, m (corner connectors span less).
const PULL_CHORD_MAX_M: f64 = 9.0;
/// Route points this close to the entrance area are kept when a route is string-pulled, m.
const GATE_KEEP_M: f64 = 4.0;
/// How long a driver waits short of its claimed spot for the maneuver region to clear before giving it up, s.
const SPOT_WAIT_MAX_S: f64 = 10.0;
/// A leaving vehicle is gone when its centre comes this close to the end of the paved gate road, m.
const GATE_LEAVE_MARGIN_M: f64 = 0.3;
/// How much of a way out must lie on the drivable area (from 1 m on), m.
const EXIT_START_CHECK_M: f64 = 8.0;
/// Largest angle between a leaving vehicle's heading and the start of its way out, rad.
const EXIT_START_MAX_TURN_RAD: f64 = 0.6;
/// Radius of a junction area around each lane-graph node of degree three or more (or sharp bend), m.
const JUNCTION_RADIUS_M: f64 = 4.0;
/// A queued vehicle that has stood this long at a junction is overtaken by no later arrival, s.
const JUNCTION_STARVE_S: f64 = 15.0;
/// How far ahead along its lane a cruising vehicle looks for the next junction, m.
const JUNCTION_LOOKAHEAD_M: f64 = 16.0;
/// A cruising vehicle joins a junction's queue when its box is this close (along its lane) to the area, m.
const JUNCTION_APPROACH_M: f64 = 10.0;
/// A holder that has not entered its junction after this long, standing still, gives the grant up, s.
const JUNCTION_GRANT_TIMEOUT_S: f64 = 8.0;

/// A junction area (lane-graph nodes of degree three or more, merged when their discs nearly touch): a mutex that
/// cruising vehicles reserve before entering, granted in arrival order.
#[derive(Debug, Clone)]
struct Junction {
    nodes: Vec<DVec2>,
    /// The vehicle (index) holding the area, and when it was granted.
    holders: Vec<(usize, f64)>,
    /// Vehicles (indices) waiting, in arrival order.
    queue: Vec<usize>,
}

impl Junction {
    fn touches(&self, b: &Obb) -> bool {
        self.nodes
            .iter()
            .any(|&c| obb_distance(b, c) <= JUNCTION_RADIUS_M + 1.0)
    }

    /// Distance from the box to the nearest node of the area, m.
    fn distance(&self, b: &Obb) -> f64 {
        self.nodes
            .iter()
            .map(|&c| obb_distance(b, c))
            .fold(f64::INFINITY, f64::min)
    }

    /// True when `b` reaches well into the area (more than a creep past its edge).
    fn holds(&self, b: &Obb) -> bool {
        self.nodes
            .iter()
            .any(|&c| obb_distance(b, c) <= JUNCTION_RADIUS_M - 0.5)
    }
}

/// Distance from `p` to the box `b` (zero inside), m.
fn obb_distance(b: &Obb, p: DVec2) -> f64 {
    let d = p - b.center_m;
    let x = (d.dot(b.axis).abs() - b.half_length_m).max(0.0);
    let y = (d.dot(b.axis.perp()).abs() - b.half_width_m).max(0.0);
    x.hypot(y)
}

/// The junction areas of the lane graph.
fn junction_areas(lot: &Lot) -> Vec<Junction> {
    let g = lot.lane_graph();
    // Nodes of degree three or more, and sharp bends (where the two lanes of a bend cut into each other).
    let sharp = |n: usize| {
        let nb = g.neighbors(n);
        let (Some(p), [a, b]) = (g.position_m(n), nb) else {
            return false;
        };
        let (Some(pa), Some(pb)) = (g.position_m(a.to), g.position_m(b.to)) else {
            return false;
        };
        (pa - p).normalize_or_zero().dot((pb - p).normalize_or_zero()) > -0.5
    };
    let centers: Vec<DVec2> = (0..g.node_count())
        .filter(|&n| g.neighbors(n).len() >= 3 || sharp(n))
        .filter_map(|n| g.position_m(n))
        .collect();
    let mut group: Vec<usize> = (0..centers.len()).collect();
    fn root(group: &mut [usize], mut k: usize) -> usize {
        while group[k] != k {
            group[k] = group[group[k]];
            k = group[k];
        }
        k
    }
    for a in 0..centers.len() {
        for b in a + 1..centers.len() {
            if centers[a].distance(centers[b]) < 2.0 * JUNCTION_RADIUS_M + 1.0 {
                let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                group[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut out: Vec<(usize, Junction)> = Vec::new();
    for (k, &c) in centers.iter().enumerate() {
        let r = root(&mut group, k);
        match out.iter_mut().find(|(g, _)| *g == r) {
            Some((_, j)) => j.nodes.push(c),
            None => out.push((
                r,
                Junction {
                    nodes: vec![c],
                    holders: Vec::new(),
                    queue: Vec::new(),
                },
            )),
        }
    }
    out.into_iter().map(|(_, j)| j).collect()
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum SpotState {
    Free,
    Static,
    Occupied,
    Reserved,
    /// Held for the vehicle with this id, which drives into a dead-end aisle: it is sure to find a spot there and
    /// never has to turn round in a spur that others keep driving into.
    Claimed(u64),
}

/// A static vehicle (a DLP obstacle).
#[derive(Debug, Clone)]
pub(crate) struct StaticVehicle {
    pub(crate) id: u64,
    pub(crate) body: Body,
    pub(crate) obb: Obb,
    pub(crate) heading: f64,
}

/// One recorded frame of a vehicle (noise-free).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample {
    pub(crate) center: DVec2,
    pub(crate) heading: f64,
    pub(crate) speed: f64,
    pub(crate) accel_lat: f64,
    pub(crate) accel_tan: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Goal {
    Park,
    Exit,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Purpose {
    /// Parking into a spot in a style.
    Park(u32, ParkStyle),
    /// Leaving a spot.
    Unpark,
    /// Turning round at the end of a dead-end aisle (the aisle's index).
    Turn(usize),
    /// Backing off to break a deadlock, then cruising on.
    BackOff,
}

#[derive(Debug, Clone)]
enum Mode {
    Cruise,
    Maneuver {
        pieces: Vec<Piece>,
        idx: usize,
        s: f64,
        pause: f64,
        /// What the maneuver is for.
        purpose: Purpose,
    },
    Parked {
        leave_at: Option<f64>,
        next_try: f64,
    },
    Gone,
}

/// What happened to a vehicle, for statistics and tests.
#[derive(Debug, Clone, Default)]
pub(crate) struct Outcome {
    pub(crate) spot: Option<u32>,
    pub(crate) style: Option<ParkStyle>,
    pub(crate) parked: bool,
    pub(crate) passed_free: bool,
    pub(crate) left: bool,
    /// Standing in its spot (parked, not yet unparking).
    pub(crate) in_spot: bool,
    pub(crate) mind_changes: u32,
    /// The longest time the vehicle stood still while driving or maneuvering (not counting planned pauses), s.
    pub(crate) longest_wait_s: f64,
    /// Where that wait happened (box centre).
    pub(crate) longest_wait_at: DVec2,
}

/// A simulated vehicle with its driver.
#[derive(Debug, Clone)]
pub(crate) struct Vehicle {
    pub(crate) id: u64,
    pub(crate) body: Body,
    kin: Kin,
    mode: Mode,
    goal: Goal,
    lane: Option<LanePath>,
    lane_s: f64,
    lane_last_node: usize,
    route_aisle: Option<usize>,
    route_dead: bool,
    cruise_v: f64,
    prefer: ParkStyle,
    pickiness: f64,
    dest: DVec2,
    aisle_pref: Vec<f64>,
    visits: Vec<u32>,
    search_t0: f64,
    target: Option<u32>,
    rejected: Vec<u32>,
    /// The spot claimed in the dead-end aisle the route ends in (see [`SpotState::Claimed`]).
    claim: Option<u32>,
    /// Standing short of the claimed spot until its maneuver region clears.
    spot_wait: bool,
    /// How long it has stood so, s.
    spot_wait_s: f64,
    will_leave: bool,
    dwell_s: f64,
    pub(crate) outcome: Outcome,
    reservation: Vec<(usize, f64, Obb)>,
    /// The current run of standing still while active, s.
    wait_s: f64,
    /// Earliest time of the next turnaround attempt at a dead end, s.
    next_turn_try: f64,
    /// Cruising vehicles stand still until this time (after backing off from a deadlock), s.
    hold_until: f64,
    /// The junctions along the cruising lane, in order, with the distance (rear axle, along the lane) at which the
    /// box first touches each (zero when it is already well inside).
    junction_ahead: Vec<(usize, f64)>,
    pub(crate) first_frame: usize,
    pub(crate) track: Vec<Sample>,
}

impl Vehicle {
    fn active(&self) -> bool {
        matches!(self.mode, Mode::Cruise | Mode::Maneuver { .. })
    }

    fn obb(&self) -> Obb {
        self.body.obb(self.kin.rear_axle, self.kin.heading)
    }

    fn center(&self) -> DVec2 {
        self.obb().center_m
    }

    /// The path being followed, arc length, gear.
    fn current_path(&self) -> Option<(&Path, f64, bool)> {
        match &self.mode {
            Mode::Cruise => self.lane.as_ref().map(|l| (&l.path, self.lane_s, false)),
            Mode::Maneuver { pieces, idx, s, .. } => pieces.get(*idx).map(|p| (&p.path, *s, p.reverse)),
            _ => None,
        }
    }

    /// Reservation boxes not yet passed.
    fn live_reservation(&self) -> impl Iterator<Item = &Obb> + '_ {
        let (pi, ps) = match &self.mode {
            Mode::Maneuver { idx, s, .. } => (*idx, *s),
            _ => (usize::MAX, 0.0),
        };
        self.reservation
            .iter()
            .filter(move |(k, s, _)| *k > pi || (*k == pi && *s >= ps - 1.0))
            .map(|(_, _, o)| o)
    }
}

/// The result of a run.
pub(crate) struct SimOutput {
    pub(crate) frames: usize,
    pub(crate) statics: Vec<StaticVehicle>,
    pub(crate) vehicles: Vec<Vehicle>,
}

struct World<'a> {
    cfg: &'a SynthConfig,
    lot: &'a Lot,
    layout: Layout,
    rng: SimRng,
    scene_seed: u64,
    t: f64,
    spots: Vec<SpotState>,
    statics: Vec<StaticVehicle>,
    vehicles: Vec<Vehicle>,
    next_id: u64,
    next_arrival: f64,
    pending: u32,
    dests: Vec<DVec2>,
    junctions: Vec<Junction>,
}

enum Control {
    None,
    Drive { accel: f64, steer: f64, reverse: bool },
}

/// Runs one scene.
pub(crate) fn simulate(cfg: &SynthConfig, lot: &Lot, layout: Layout, scene_index: u64) -> SimOutput {
    let frames = ((cfg.duration_s / DT_S).round() as usize).max(1);
    let map = lot.map_size_m();
    let mut w = World {
        cfg,
        lot,
        layout,
        rng: SimRng::new(cfg.seed, scene_index),
        scene_seed: crate::rng::mix(cfg.seed, scene_index, 77),
        t: 0.0,
        spots: vec![SpotState::Free; lot.spots().len()],
        statics: Vec::new(),
        vehicles: Vec::new(),
        next_id: 1,
        next_arrival: 0.0,
        pending: 0,
        dests: vec![
            DVec2::new(map.x * 0.15, map.y),
            DVec2::new(map.x * 0.55, map.y),
            DVec2::new(map.x, map.y * 0.6),
            DVec2::new(map.x * 0.5, 0.0),
        ],
        junctions: junction_areas(lot),
    };
    w.populate();
    w.next_arrival = w.rng.exponential(60.0 / cfg.arrivals_per_min.max(1e-9));
    for k in 0..frames {
        w.t = k as f64 * DT_S;
        w.arrivals(k);
        w.record(k);
        w.decide(k);
        w.advance();
    }
    SimOutput {
        frames,
        statics: w.statics,
        vehicles: w.vehicles,
    }
}

impl<'a> World<'a> {
    fn kind(&mut self) -> AgentType {
        if self.rng.chance(self.cfg.medium_vehicle_share) {
            AgentType::MediumVehicle
        } else {
            AgentType::Car
        }
    }

    fn new_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    /// Static vehicles, buses and the parked vehicles that will leave.
    fn populate(&mut self) {
        let share = self.rng.range(self.cfg.obstacle_share.min, self.cfg.obstacle_share.max);
        let buses = if self.cfg.max_buses > 0 {
            self.rng.index(self.cfg.max_buses as usize + 1)
        } else {
            0
        };
        // Buses cover 2×2 blocks of two-row areas.
        let mut blocks = Vec::new();
        for area in self.lot.parking_areas() {
            for sub in &area.sub_areas {
                if sub.rows == 2 && sub.cols >= 2 {
                    let base = area.spot_ids.start;
                    for c in 0..sub.cols - 1 {
                        let c = c as u32;
                        let cols = sub.cols as u32;
                        blocks.push([base + c, base + c + 1, base + cols + c, base + cols + c + 1]);
                    }
                }
            }
        }
        for _ in 0..buses {
            if blocks.is_empty() {
                break;
            }
            let b = blocks[self.rng.index(blocks.len())];
            if b.iter()
                .any(|&id| self.spots.get(id as usize - 1) != Some(&SpotState::Free))
            {
                continue;
            }
            let spots: Vec<_> = b.iter().filter_map(|&id| self.lot.spot(id)).collect();
            if spots.len() != 4 {
                continue;
            }
            let center = spots.iter().map(|s| s.center()).sum::<DVec2>() / 4.0;
            let axis = spots[0].heading_rad()
                + if self.rng.chance(0.5) {
                    std::f64::consts::PI
                } else {
                    0.0
                };
            let body = Body::sample(AgentType::Bus, &mut self.rng);
            let heading = dlp_data::wrap_angle(axis + 0.01 * self.rng.normal());
            let id = self.new_id();
            let obb = Obb::new(center, heading, body.length, body.width);
            for &s in &b {
                self.spots[s as usize - 1] = SpotState::Static;
            }
            self.statics.push(StaticVehicle { id, body, obb, heading });
        }
        for k in 0..self.spots.len() {
            if self.spots[k] != SpotState::Free {
                continue;
            }
            let id = k as u32 + 1;
            let info = self.layout.spot(id).cloned();
            if self.rng.chance(share) || info.is_none() {
                let kind = self.kind();
                let body = Body::sample(kind, &mut self.rng);
                let Some(spot) = self.lot.spot(id) else { continue };
                let (axis, across) = match &info {
                    Some(i) => (i.n, i.t),
                    None => (
                        DVec2::from_angle(spot.heading_rad()),
                        DVec2::from_angle(spot.heading_rad()).perp(),
                    ),
                };
                let depth = info.as_ref().map_or(5.0, |i| i.depth);
                let width = info.as_ref().map_or(2.5, |i| i.width);
                let slack_l = ((depth - body.length) / 2.0 - 0.05).clamp(0.0, 0.3);
                let slack_w = ((width - body.width) / 2.0 - 0.12).clamp(0.0, 0.15);
                let center = spot.center()
                    + axis * self.rng.range(-slack_l, slack_l)
                    + across * self.rng.range(-slack_w, slack_w);
                let flip = if self.rng.chance(0.6) { -1.0 } else { 1.0 };
                let h = axis * flip;
                let heading = dlp_data::wrap_angle(h.y.atan2(h.x) + 0.012 * self.rng.normal());
                let sid = self.new_id();
                self.spots[k] = SpotState::Static;
                self.statics.push(StaticVehicle {
                    id: sid,
                    obb: Obb::new(center, heading, body.length, body.width),
                    body,
                    heading,
                });
            } else if self.rng.chance(self.cfg.initial_leaver_share) {
                let Some(info) = info else { continue };
                let kind = self.kind();
                let body = Body::sample(kind, &mut self.rng);
                let style = if self.rng.chance(0.4) {
                    ParkStyle::ReverseIn
                } else {
                    ParkStyle::NoseIn
                };
                let (ra, heading) = parked_pose(&info, &body, style);
                let leave_at = self.rng.range(3.0, (self.cfg.duration_s * 0.8).max(3.0));
                let mut v = self.new_vehicle(body, ra, heading, Goal::Exit);
                v.mode = Mode::Parked {
                    leave_at: Some(leave_at),
                    next_try: leave_at,
                };
                v.outcome.spot = Some(id);
                v.outcome.style = Some(style);
                v.first_frame = 0;
                self.spots[k] = SpotState::Occupied;
                self.vehicles.push(v);
            }
        }
    }

    fn new_vehicle(&mut self, body: Body, rear_axle: DVec2, heading: f64, goal: Goal) -> Vehicle {
        let id = self.new_id();
        let cfg = self.cfg;
        let naisles = self.layout.aisles.len();
        let aisle_pref = (0..naisles).map(|_| 0.5 * self.rng.normal()).collect();
        let dest = self.dests[self.rng.index(self.dests.len())];
        Vehicle {
            id,
            body,
            kin: Kin {
                rear_axle,
                heading,
                speed: 0.0,
                reverse: false,
                steer: 0.0,
            },
            mode: Mode::Cruise,
            goal,
            lane: None,
            lane_s: 0.0,
            lane_last_node: self.layout.gate_node,
            route_aisle: None,
            route_dead: false,
            cruise_v: self.rng.range(cfg.cruise_speed_mps.min, cfg.cruise_speed_mps.max),
            prefer: if self.rng.chance(cfg.reverse_in_share) {
                ParkStyle::ReverseIn
            } else {
                ParkStyle::NoseIn
            },
            pickiness: self.rng.range(cfg.pickiness.min, cfg.pickiness.max),
            dest,
            aisle_pref,
            visits: vec![0; naisles],
            search_t0: self.t,
            target: None,
            rejected: Vec::new(),
            claim: None,
            spot_wait: false,
            spot_wait_s: 0.0,
            will_leave: self.rng.chance(cfg.leave_share),
            dwell_s: self.rng.range(cfg.dwell_s.min, cfg.dwell_s.max),
            outcome: Outcome::default(),
            reservation: Vec::new(),
            wait_s: 0.0,
            next_turn_try: 0.0,
            hold_until: 0.0,
            junction_ahead: Vec::new(),
            first_frame: 0,
            track: Vec::new(),
        }
    }

    fn node_pos(&self, n: usize) -> DVec2 {
        self.lot.lane_graph().position_m(n).unwrap_or(DVec2::ZERO)
    }

    fn free_in_aisle(&self, a: usize) -> usize {
        self.layout.aisles[a]
            .spots
            .iter()
            .filter(|&&id| self.spots[id as usize - 1] == SpotState::Free)
            .count()
    }

    /// A route from `from_node` through aisle `a`, as centre-line points after `prefix`, driving the circulation's
    /// directions (no U-turn where the route meets the aisle).
    fn route_through_aisle(
        &self,
        vi: usize,
        prefix: Vec<DVec2>,
        from_node: usize,
        a: usize,
    ) -> Option<(LanePath, usize, bool)> {
        let aisle = &self.layout.aisles[a];
        let circ = &self.layout.circ;
        let first = aisle.nodes[0];
        let last = *aisle.nodes.last()?;
        let arrive = match prefix.as_slice() {
            [.., p, q] => Some((*q - *p).normalize_or_zero()),
            _ => None,
        };
        let arrive = arrive.or_else(|| (from_node == self.layout.gate_node).then_some(-self.layout.gate_out));
        let mut options = Vec::new();
        for (entry, from_end, dead_entry) in [(first, false, aisle.dead_start), (last, true, aisle.dead_end)] {
            if dead_entry || !self.layout.aisle_drivable(a, !from_end) {
                continue;
            }
            let second = if from_end {
                aisle.nodes[aisle.nodes.len() - 2]
            } else {
                aisle.nodes[1]
            };
            let into = (self.node_pos(second) - self.node_pos(entry)).normalize_or_zero();
            let Some((nodes, len)) = circ.route_into(from_node, entry, arrive, Some(into)) else {
                continue;
            };
            options.push((nodes, len, from_end));
        }
        let (route_nodes, _, from_end) = options.into_iter().min_by(|a, b| a.1.total_cmp(&b.1))?;
        let mut nodes = route_nodes;
        let through: Vec<usize> = if from_end {
            aisle.nodes.iter().rev().copied().collect()
        } else {
            aisle.nodes.clone()
        };
        nodes.extend(through.iter().skip(1));
        let dead = if from_end { aisle.dead_start } else { aisle.dead_end };
        let end_node = *nodes.last()?;
        let mut raw = prefix;
        let skip = usize::from(raw.last().is_some_and(|p| p.distance(self.node_pos(nodes[0])) < 1e-6));
        raw.extend(nodes.iter().skip(skip).map(|&n| self.node_pos(n)));
        if dead {
            // Stop short of the dead end so that the body stays on the drivable area and has room to turn round.
            let n = raw.len();
            if n >= 2 {
                let back = (raw[n - 2] - raw[n - 1]).normalize_or_zero();
                raw[n - 1] += back * DEAD_END_PULLBACK_M;
            }
        }
        self.pull_string(&mut raw);
        let radius = self.vehicles[vi].body.lane_corner_radius_m();
        let lane = LanePath::new(raw, self.cfg.lane_offset_m, radius)?;
        Some((lane, end_node, dead))
    }

    /// Drops the bends of a centre-line route that the lane can cut straight: an interior point goes when the chord
    /// between its neighbours keeps the whole lane (its offset, with a vehicle's half width and a margin on each
    /// side) on the drivable area. This irons out the zig-zags of corner connectors whose waypoints sit on the far
    /// side of a junction, which would otherwise swing the offset lane off the pavement.
    fn pull_string(&self, raw: &mut Vec<DVec2>) {
        self.pull_string_from(raw, 1);
    }

    /// [`Self::pull_string`] keeping the points before index `first` as they are.
    fn pull_string_from(&self, raw: &mut Vec<DVec2>, first: usize) {
        let off = self.cfg.lane_offset_m;
        let clear = |a: DVec2, b: DVec2| {
            let d = b - a;
            let len = d.length();
            if len < 1e-6 {
                return true;
            }
            let right = DVec2::new(d.y, -d.x) / len;
            let n = (len / 0.5).ceil() as usize;
            (0..=n).all(|k| {
                let p = a + d * (k as f64 / n as f64);
                [off - 1.4, off, off + 1.4]
                    .iter()
                    .all(|&w| self.lot.is_drivable(p + right * w))
            })
        };
        let first = first.max(1);
        let mut k = first;
        while k + 1 < raw.len() {
            let a = (raw[k] - raw[k - 1]).normalize_or_zero();
            let b = (raw[k + 1] - raw[k]).normalize_or_zero();
            let bend = turn_angle(a, b);
            // The gate road and the bends into it stay as they are: arrivals and leavers pass there side by side.
            let ent = self.lot.entrance_area();
            let near_gate = raw[k].x > ent.min_m.x - GATE_KEEP_M
                && raw[k].x < ent.max_m.x + GATE_KEEP_M
                && raw[k].y > ent.min_m.y - GATE_KEEP_M
                && raw[k].y < ent.max_m.y + GATE_KEEP_M;
            // Short chords only: a corner keeps its place (and the room outside it that a turn needs).
            let short = raw[k - 1].distance(raw[k + 1]) <= PULL_CHORD_MAX_M;
            if bend > 0.05 && !near_gate && short && clear(raw[k - 1], raw[k + 1]) {
                raw.remove(k);
                k = k.saturating_sub(1).max(first);
            } else {
                k += 1;
            }
        }
    }

    fn choose_aisle(&mut self, vi: usize) -> Option<usize> {
        let v = &self.vehicles[vi];
        let mut weights = Vec::with_capacity(self.layout.aisles.len());
        for (k, a) in self.layout.aisles.iter().enumerate() {
            let mut w = (v.aisle_pref[k] - a.mid().distance(v.dest) / 30.0 - 0.8 * f64::from(v.visits[k])).exp();
            if Some(k) == v.route_aisle {
                w = 0.0;
            }
            if (a.dead_start || a.dead_end) && self.free_in_aisle(k) < 2 {
                w = 0.0;
            }
            weights.push(w);
        }
        let total: f64 = weights.iter().sum();
        if total <= 0.0 {
            return None;
        }
        let mut x = self.rng.unit() * total;
        for (k, w) in weights.iter().enumerate() {
            if x < *w {
                return Some(k);
            }
            x -= w;
        }
        weights.iter().rposition(|w| *w > 0.0)
    }

    fn arrivals(&mut self, k: usize) {
        while self.next_arrival <= self.t {
            self.pending += 1;
            self.next_arrival += self.rng.exponential(60.0 / self.cfg.arrivals_per_min.max(1e-9));
        }
        if self.pending == 0 {
            return;
        }
        let moving = self.vehicles.iter().filter(|v| v.active()).count();
        if moving >= self.cfg.max_moving as usize {
            return;
        }
        let gate = self.node_pos(self.layout.gate_node);
        let spawn_raw = gate + self.layout.gate_out * 2.6;
        if self
            .vehicles
            .iter()
            .any(|v| v.active() && v.center().distance(spawn_raw) < 10.0)
        {
            return;
        }
        // Leavers about to drive out through the gate go first (their turn onto the gate road sweeps the lane
        // where an arrival would stand).
        let gate_pos = self.node_pos(self.layout.gate_node);
        if self
            .vehicles
            .iter()
            .any(|v| v.active() && v.goal == Goal::Exit && v.center().distance(gate_pos) < 16.0)
        {
            return;
        }
        // A spawn well inside a junction area takes the area, so it waits until the area is free and nobody
        // queues. A spawn at the edge of an area (a gate road ending in a junction) enters standing and queues
        // for the area like any other arrival: the traffic circulating past the gate does not lock it.
        let spawn_box = Obb::new(
            spawn_raw - self.layout.gate_out * 1.4,
            (-self.layout.gate_out).to_angle(),
            5.4,
            2.1,
        );
        let busy = |w: &World<'_>, j: usize| {
            !w.junctions[j].holders.is_empty()
                || !w.junctions[j].queue.is_empty()
                || w.vehicles
                    .iter()
                    .any(|o| o.active() && w.junctions[j].touches(&o.obb()))
        };
        let spawn_junction = (0..self.junctions.len()).find(|&j| self.junctions[j].holds(&spawn_box));
        if spawn_junction.is_some_and(|j| busy(self, j)) {
            return;
        }
        let edge: Vec<usize> = (0..self.junctions.len())
            .filter(|&j| self.junctions[j].touches(&spawn_box))
            .collect();
        // Nor while a leaver holds or waits for that area: it is on its way up the gate road.
        let leaver_at = |j: usize| {
            let jn = &self.junctions[j];
            jn.holders
                .iter()
                .map(|h| h.0)
                .chain(jn.queue.iter().copied())
                .any(|h| self.vehicles[h].goal == Goal::Exit)
        };
        if edge.iter().any(|&j| leaver_at(j)) {
            return;
        }
        let start_standing = edge.iter().any(|&j| busy(self, j));
        let kind = self.kind();
        let body = Body::sample(kind, &mut self.rng);
        let mut v = self.new_vehicle(body, spawn_raw, 0.0, Goal::Park);
        self.vehicles.push(v.clone());
        let vi = self.vehicles.len() - 1;
        let Some(a) = self.choose_aisle(vi) else {
            self.vehicles.pop();
            return;
        };
        let Some((lane, end_node, dead)) = self.route_through_aisle(vi, vec![spawn_raw], self.layout.gate_node, a)
        else {
            self.vehicles.pop();
            return;
        };
        // Into a dead-end aisle only with a spot claimed there.
        let claim = if dead { self.spur_claim_candidate(vi, a) } else { None };
        if dead && claim.is_none() {
            self.vehicles.pop();
            return;
        }
        v = self.vehicles.pop().unwrap_or(v);
        let p0 = lane.path.point(0.0);
        let t0 = lane.path.tangent(0.0);
        v.kin.rear_axle = p0;
        v.kin.heading = t0.y.atan2(t0.x);
        v.kin.speed = if start_standing { 0.0 } else { v.cruise_v.min(2.5) };
        v.lane = Some(lane);
        v.lane_s = 0.0;
        v.lane_last_node = end_node;
        v.route_aisle = Some(a);
        v.route_dead = dead;
        v.visits[a] += 1;
        v.first_frame = k;
        v.search_t0 = self.t;
        self.pending -= 1;
        if let Some(id) = claim {
            self.spots[id as usize - 1] = SpotState::Claimed(v.id);
            v.claim = Some(id);
        }
        self.vehicles.push(v);
        if let Some(j) = spawn_junction {
            self.junctions[j].holders.push((self.vehicles.len() - 1, self.t));
        }
    }

    fn record(&mut self, _k: usize) {
        for v in &mut self.vehicles {
            if matches!(v.mode, Mode::Gone) {
                continue;
            }
            let dir = DVec2::from_angle(v.kin.heading);
            let omega = v.kin.yaw_rate(v.body.wheelbase);
            let vel = dir * v.kin.signed_speed() + dir.perp() * (omega * v.body.rear_to_center);
            let speed = vel.length();
            let prev = v.track.last().map_or(speed, |s| s.speed);
            v.track.push(Sample {
                center: v.center(),
                heading: v.kin.heading,
                speed,
                accel_lat: speed * omega,
                accel_tan: if v.track.is_empty() { 0.0 } else { (speed - prev) / DT_S },
            });
        }
    }

    fn statics_for(&self, exclude: usize) -> Vec<Obb> {
        let mut out: Vec<Obb> = self.statics.iter().map(|s| s.obb).collect();
        out.extend(
            self.vehicles
                .iter()
                .enumerate()
                .filter(|(j, v)| *j != exclude && matches!(v.mode, Mode::Parked { .. }))
                .map(|(_, v)| v.obb()),
        );
        out
    }

    /// True when no other vehicle, its stopping envelope or its reservation touches `region`.
    fn region_free(&self, vi: usize, region: &[Obb], followers_yield: bool) -> bool {
        if region.is_empty() {
            return true;
        }
        let c = region.iter().map(|o| o.center_m).sum::<DVec2>() / region.len() as f64;
        let reach = region
            .iter()
            .map(|o| o.center_m.distance(c) + o.radius_m())
            .fold(0.0, f64::max);
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == vi || !o.active() {
                continue;
            }
            let ob = o.obb();
            if ob.center_m.distance(c) > reach + 40.0 {
                continue;
            }
            if region.iter().any(|r| r.overlaps(&ob)) {
                return false;
            }
            // With `followers_yield` (a maneuver that only moves forward of `vi`'s box, like parking), a cruising
            // vehicle following `vi` in its lane stops for `vi` and its reservation (car following): its stopping
            // envelope does not hold the maneuver up.
            let me = &self.vehicles[vi];
            let follower = followers_yield
                && matches!(o.mode, Mode::Cruise)
                && me.active()
                && ob.axis.dot(me.obb().axis) > 0.9
                && (ob.center_m - me.center()).dot(me.obb().axis) < -1.0;
            if follower {
                continue;
            }
            if let Some((path, s, rev)) = o.current_path() {
                let horizon = o.kin.speed * o.kin.speed / (2.0 * COMFORT_DECEL) + 2.0;
                let mut d = 0.5;
                while d <= horizon {
                    let b = self.sample_box(o, path, s + d, rev);
                    if region.iter().any(|r| r.overlaps(&b)) {
                        return false;
                    }
                    d += 0.7;
                }
            }
            for rb in o.live_reservation() {
                if region.iter().any(|r| r.overlaps(rb)) {
                    return false;
                }
            }
        }
        true
    }

    fn sample_box(&self, v: &Vehicle, path: &Path, s: f64, reverse: bool) -> Obb {
        let p = path.point(s);
        let mut h = path.tangent(s);
        if reverse {
            h = -h;
        }
        v.body.obb(p, h.y.atan2(h.x))
    }

    fn region_of(&self, v: &Vehicle, pieces: &[Piece], skip_first_m: f64) -> Vec<(usize, f64, Obb)> {
        let mut out = Vec::new();
        for (k, p) in pieces.iter().enumerate() {
            let len = p.path.length();
            let mut s = if k == 0 { skip_first_m.min(len) } else { 0.0 };
            loop {
                out.push((k, s, self.sample_box(v, &p.path, s, p.reverse).inflated(0.3, 0.25)));
                if s >= len {
                    break;
                }
                s = (s + 0.5).min(len);
            }
        }
        out
    }

    fn utility(&self, v: &Vehicle, info: &SpotInfo) -> f64 {
        1.5 - info.center.distance(v.dest) / 30.0
            + v.aisle_pref[info.aisle]
            + self.cfg.utility_noise * hash_normal(self.scene_seed, v.id, u64::from(info.id))
    }

    /// The vehicle (or the owner of the reservation) first in the way along `vi`'s path within `reach` metres.
    fn blocker(&self, vi: usize, reach: f64) -> Option<usize> {
        let me = &self.vehicles[vi];
        let (path, s, reverse) = me.current_path()?;
        let my_c = me.center();
        let cruise = matches!(me.mode, Mode::Cruise);
        let near: Vec<(usize, Obb)> = self
            .vehicles
            .iter()
            .enumerate()
            .filter(|(j, o)| {
                *j != vi && o.active() && o.center().distance(my_c) < reach + 12.0 && !self.trails(o, me, reverse)
            })
            .flat_map(|(j, o)| {
                let mut boxes = vec![(j, o.obb())];
                if cruise && matches!(o.mode, Mode::Maneuver { .. }) {
                    boxes.extend(o.live_reservation().map(|b| (j, *b)));
                }
                boxes
            })
            .collect();
        let mut d = 0.5;
        while d <= reach {
            let b = self.sample_box(me, path, s + d, reverse).inflated(0.35, 0.05);
            if let Some((j, _)) = near.iter().find(|(_, o)| o.overlaps(&b)) {
                return Some(*j);
            }
            d += 0.5;
        }
        None
    }

    /// The vehicle `vi` waits for at the junction ahead it has not been granted: a holder of an area it needs, or
    /// one standing in an area or on the place just past them.
    fn junction_blocker(&self, vi: usize) -> Option<usize> {
        let v = &self.vehicles[vi];
        let &(j, d) = v
            .junction_ahead
            .iter()
            .find(|(k, _)| !self.junctions[*k].holders.iter().any(|h| h.0 == vi))?;
        if d > 3.0 {
            return None;
        }
        let (chain, _, swept) = self.junction_chain(vi, j);
        for &k in &chain {
            if let Some(h) = self.junctions[k].holders.iter().map(|h| h.0).find(|&h| h != vi) {
                return Some(h);
            }
            if let Some(o) = (0..self.vehicles.len())
                .find(|&o| o != vi && self.vehicles[o].active() && self.junctions[k].touches(&self.vehicles[o].obb()))
            {
                return Some(o);
            }
        }
        let probe = swept.last()?.inflated(1.0, 0.1);
        (0..self.vehicles.len())
            .find(|&o| o != vi && self.vehicles[o].active() && self.vehicles[o].obb().overlaps(&probe))
    }

    /// Finds cycles of vehicles waiting on each other and makes the latest arrival among the cruising members back
    /// off a few metres (and hold), so that no two vehicles wait on each other forever.
    fn break_deadlocks(&mut self) {
        let n = self.vehicles.len();
        let mut next = vec![None; n];
        for (vi, slot) in next.iter_mut().enumerate() {
            let v = &self.vehicles[vi];
            if v.active() && v.wait_s > 4.0 {
                *slot = self.blocker(vi, 8.0).or_else(|| self.junction_blocker(vi));
            }
        }
        let mut handled = vec![false; n];
        for start in 0..n {
            if handled[start] || next[start].is_none() {
                continue;
            }
            // Follow the chain; a cycle exists when it returns to a member.
            let mut chain = vec![start];
            let mut cur = start;
            let mut cycle = None;
            while let Some(j) = next[cur] {
                if let Some(pos) = chain.iter().position(|&c| c == j) {
                    cycle = Some(chain[pos..].to_vec());
                    break;
                }
                if chain.len() > 8 || self.vehicles[j].wait_s <= 4.0 {
                    break;
                }
                chain.push(j);
                cur = j;
            }
            for &c in &chain {
                handled[c] = true;
            }
            let cycle = match cycle {
                Some(c) => c,
                // Fallback when the chain is not seen to close: a long wait behind a vehicle that also waits,
                // and the later arrival gives way.
                None => match next[start] {
                    Some(j)
                        if self.vehicles[start].wait_s > 12.0
                            && self.vehicles[j].wait_s > 4.0
                            && self.vehicles[start].id > self.vehicles[j].id =>
                    {
                        vec![start]
                    }
                    _ => continue,
                },
            };
            let mut members: Vec<usize> = cycle
                .into_iter()
                .filter(|&c| matches!(self.vehicles[c].mode, Mode::Cruise) && self.t >= self.vehicles[c].hold_until)
                .collect();
            members.sort_by_key(|&c| std::cmp::Reverse(self.vehicles[c].id));
            for c in members {
                if self.back_off(c) {
                    break;
                }
            }
        }
    }

    /// Reverses `vi` straight back up to 3 m when that is clear; true when it started.
    fn back_off(&mut self, vi: usize) -> bool {
        let v = &self.vehicles[vi];
        let back = -DVec2::from_angle(v.kin.heading);
        let p0 = v.kin.rear_axle;
        let statics = self.statics_for(vi);
        for len in [3.0, 2.0, 1.2] {
            let Some(path) = Path::new([p0, p0 + back * len]) else {
                continue;
            };
            let pieces = vec![Piece { path, reverse: true }];
            let region = self.region_of(v, &pieces, 0.0);
            let boxes: Vec<Obb> = region.iter().map(|r| r.2).collect();
            let on_ground = boxes.iter().all(|b| {
                self.lot.is_drivable(b.center_m)
                    && b.corners().iter().all(|&c| crate::on_pavement(self.lot, c))
                    && !statics.iter().any(|o| o.overlaps(b))
            });
            if !on_ground || !self.region_free(vi, &boxes, false) {
                continue;
            }
            let v = &mut self.vehicles[vi];
            v.reservation = region;
            v.wait_s = 0.0;
            v.mode = Mode::Maneuver {
                pieces,
                idx: 0,
                s: 0.0,
                pause: 0.2,
                purpose: Purpose::BackOff,
            };
            return true;
        }
        false
    }

    fn decide(&mut self, k: usize) {
        if k % 25 == 0 {
            self.break_deadlocks();
        }
        self.update_junctions();
        for vi in 0..self.vehicles.len() {
            let v = &self.vehicles[vi];
            match v.mode {
                Mode::Cruise if v.goal == Goal::Park => {
                    if (k + v.id as usize) % SEARCH_EVERY == 0 {
                        self.search(vi);
                    }
                    self.extend_route(vi);
                    self.maybe_turn(vi);
                }
                Mode::Parked {
                    leave_at: Some(at),
                    next_try,
                } if self.t >= at && self.t >= next_try => {
                    self.try_unpark(vi);
                }
                _ => {}
            }
        }
    }

    /// The junctions along `vi`'s cruising lane within the look-ahead, in order, each with the distance (rear axle,
    /// along the lane) at which the box first touches it; zero for one the vehicle is already well inside. An area
    /// the box touches while driving away from it is being left and is not listed.
    fn junctions_ahead(&self, vi: usize) -> Vec<(usize, f64)> {
        let v = &self.vehicles[vi];
        let mut out = Vec::new();
        let (Mode::Cruise, Some(l)) = (&v.mode, v.lane.as_ref()) else {
            return out;
        };
        let len = l.path.length();
        let near: Vec<usize> = (0..self.junctions.len())
            .filter(|&j| {
                self.junctions[j]
                    .nodes
                    .iter()
                    .any(|c| c.distance(v.kin.rear_axle) < JUNCTION_LOOKAHEAD_M + JUNCTION_RADIUS_M + 8.0)
            })
            .collect();
        if near.is_empty() {
            return out;
        }
        let now = v.obb();
        let later = self.sample_box(v, &l.path, v.lane_s + 1.5, false);
        let leaving: Vec<usize> = near
            .iter()
            .copied()
            .filter(|&j| {
                let jn = &self.junctions[j];
                jn.touches(&now) && !jn.holds(&now) && jn.distance(&later) > jn.distance(&now)
            })
            .collect();
        let mut d = 0.0;
        while d <= JUNCTION_LOOKAHEAD_M && v.lane_s + d <= len + 0.5 {
            let b = self.sample_box(v, &l.path, v.lane_s + d, false);
            for &j in &near {
                if !leaving.contains(&j) && !out.iter().any(|(k, _)| *k == j) && self.junctions[j].touches(&b) {
                    let inside = self.junctions[j].holds(&now);
                    out.push((j, if inside { 0.0 } else { d.max(0.25) }));
                }
            }
            d += 0.5;
        }
        out
    }

    /// The junctions `vi` must hold together to pass junction `j` without stopping in between (the next area
    /// starts before there is room to stand between them), and whether the place just past them is free.
    fn junction_chain(&self, vi: usize, j: usize) -> (Vec<usize>, bool, Vec<Obb>) {
        let v = &self.vehicles[vi];
        let mut chain = vec![j];
        let mut swept = vec![v.obb()];
        let Some(l) = &v.lane else { return (chain, true, swept) };
        let len = l.path.length();
        let mut seen = false;
        let mut gap = 0.0;
        let mut d = 0.0;
        while d <= 3.0 * JUNCTION_LOOKAHEAD_M {
            if v.lane_s + d > len {
                // The lane ends inside the chain: clear only when it ends there for good.
                return (chain, v.route_dead || !seen || gap > 0.0 || v.goal == Goal::Exit, swept);
            }
            let b = self.sample_box(v, &l.path, v.lane_s + d, false);
            swept.push(b);
            let hit = (0..self.junctions.len()).find(|&k| self.junctions[k].touches(&b) && (seen || k == j));
            match hit {
                Some(k) => {
                    seen = true;
                    gap = 0.0;
                    // (Areas it already holds are its own.)
                    if !chain.contains(&k) && !self.junctions[k].holders.iter().any(|h| h.0 == vi) {
                        chain.push(k);
                    }
                }
                None if seen => {
                    gap += 0.5;
                    if gap >= 1.5 {
                        let probe = b.inflated(1.0, 0.1);
                        let clear = !self
                            .vehicles
                            .iter()
                            .enumerate()
                            .any(|(k, o)| k != vi && o.active() && o.obb().overlaps(&probe));
                        return (chain, clear, swept);
                    }
                }
                None => {}
            }
            d += 0.5;
        }
        (chain, true, swept)
    }

    /// True when a vehicle whose way through is `q_swept` may cross junction areas together with their holder `h`:
    /// the ways do not touch, or it follows `h` (`h` stands on its way, heading the same way, and both leave at the
    /// same place).
    fn junction_compatible(&self, h: usize, q_swept: &[Obb]) -> bool {
        let hv = &self.vehicles[h];
        if !hv.active() {
            return true;
        }
        let Some(&hj) = hv.junction_ahead.first().map(|(k, _)| k) else {
            // Leaving: only its own box matters.
            let hb = hv.obb().inflated(0.3, 0.2);
            return !q_swept.iter().any(|b| b.overlaps(&hb));
        };
        let (_, _, h_swept) = self.junction_chain(h, hj);
        let touch = q_swept
            .iter()
            .any(|b| h_swept.iter().any(|o| o.inflated(0.3, 0.2).overlaps(b)));
        if !touch {
            return true;
        }
        let hb = hv.obb();
        let on_way = q_swept.iter().any(|b| b.overlaps(&hb) && b.axis.dot(hb.axis) > 0.95);
        let same_exit = match (q_swept.last(), h_swept.last()) {
            (Some(a), Some(b)) => a.center_m.distance(b.center_m) < 2.0 && a.axis.dot(b.axis) > 0.95,
            _ => false,
        };
        on_way && same_exit
    }

    /// True when an active vehicle other than `except` touches junction `j`.
    fn junction_occupied(&self, j: usize, except: &[usize]) -> bool {
        self.vehicles
            .iter()
            .enumerate()
            .any(|(k, o)| !except.contains(&k) && o.active() && self.junctions[j].touches(&o.obb()))
    }

    /// Junction right of way: releases areas their holders have left, queues approaching vehicles in arrival order
    /// and grants each free area to the first queued vehicle whose way out is clear (together with the areas it
    /// must cross right after, all or none, so that nobody waits holding one area for another).
    fn update_junctions(&mut self) {
        let t = self.t;
        for vi in 0..self.vehicles.len() {
            let ahead = self.junctions_ahead(vi);
            self.vehicles[vi].junction_ahead = ahead;
        }
        let wants = |v: &Vehicle, j: usize| v.junction_ahead.iter().any(|(k, _)| *k == j);
        let holds: Vec<Vec<usize>> = self
            .junctions
            .iter()
            .map(|jn| jn.holders.iter().map(|h| h.0).collect())
            .collect();
        // The first junction ahead a vehicle does not hold, with its distance.
        let next_unheld =
            |vi: usize, v: &Vehicle| v.junction_ahead.iter().copied().find(|(k, _)| !holds[*k].contains(&vi));
        let first_is = |vi: usize, v: &Vehicle, j: usize| next_unheld(vi, v).is_some_and(|(k, _)| k == j);
        for j in 0..self.junctions.len() {
            let mut kept = Vec::new();
            for &(h, since) in &self.junctions[j].holders {
                let v = &self.vehicles[h];
                let touching = v.active() && self.junctions[j].touches(&v.obb());
                let still_wanted = wants(v, j);
                // A holder standing outside all the areas it holds, long after the grant, gives them up.
                let inside_held = v.active()
                    && (0..self.junctions.len()).any(|k| holds[k].contains(&h) && self.junctions[k].touches(&v.obb()));
                let stale = !inside_held && t - since > JUNCTION_GRANT_TIMEOUT_S && v.wait_s > 3.0;
                if touching || (still_wanted && !stale) {
                    kept.push((h, since));
                }
            }
            self.junctions[j].holders = kept;
            let holding: Vec<usize> = self.junctions[j].holders.iter().map(|h| h.0).collect();
            let vehicles = &self.vehicles;
            self.junctions[j]
                .queue
                .retain(|&q| !holding.contains(&q) && first_is(q, &vehicles[q], j));
            for vi in 0..self.vehicles.len() {
                let v = &self.vehicles[vi];
                if first_is(vi, v, j)
                    && next_unheld(vi, v).is_some_and(|(_, d)| d < JUNCTION_APPROACH_M)
                    && !holding.contains(&vi)
                    && !self.junctions[j].queue.contains(&vi)
                {
                    self.junctions[j].queue.push(vi);
                }
            }
        }
        for j in 0..self.junctions.len() {
            if self.junctions[j].queue.is_empty() {
                continue;
            }
            let queue = self.junctions[j].queue.clone();
            let insiders: Vec<usize> = queue
                .iter()
                .copied()
                .filter(|&q| self.vehicles[q].junction_ahead.iter().any(|&(k, d)| k == j && d == 0.0))
                .collect();
            // An area is free for `q` when nobody else is in it but its holders, all of whom `q` may cross with.
            let free = |w: &World<'_>, k: usize, q: usize, swept: &[Obb]| {
                let hs: Vec<usize> = w.junctions[k].holders.iter().map(|h| h.0).collect();
                let mut except = hs.clone();
                except.push(q);
                // Vehicles queued at the edge of the area, not yet in it, do not hold it up unless they stand on
                // the way through.
                except.extend(w.junctions[k].queue.iter().copied().filter(|&x| {
                    let xb = w.vehicles[x].obb().inflated(1.0, 0.8);
                    w.vehicles[x].junction_ahead.iter().any(|&(kk, d)| kk == k && d > 0.0)
                        && !swept.iter().any(|b| b.overlaps(&xb))
                }));
                if k == j {
                    except.extend(insiders.iter().copied());
                }
                !w.junction_occupied(k, &except) && hs.iter().all(|&h| h == q || w.junction_compatible(h, swept))
            };
            let mut grant = None;
            if let Some(&q) = insiders.first() {
                let (chain, _, swept) = self.junction_chain(q, j);
                grant = Some((
                    q,
                    chain
                        .into_iter()
                        .filter(|&k| k == j || free(self, k, q, &swept))
                        .collect(),
                ));
            } else {
                // In arrival order, those already holding an area first (they must get out): the first whose way
                // out is clear.
                let holding_any = |q: usize| self.junctions.iter().any(|jn| jn.holders.iter().any(|h| h.0 == q));
                let order: Vec<usize> = queue
                    .iter()
                    .copied()
                    .filter(|&q| holding_any(q))
                    .chain(queue.iter().copied().filter(|&q| !holding_any(q)))
                    .collect();
                for q in order {
                    let (chain, clear, swept) = self.junction_chain(q, j);
                    if clear && chain.iter().all(|&k| free(self, k, q, &swept)) {
                        grant = Some((q, chain));
                        break;
                    }
                    // Nobody overtakes a vehicle that has waited long at the area: it drains for it.
                    if self.vehicles[q].wait_s > JUNCTION_STARVE_S {
                        break;
                    }
                }
            }
            if let Some((q, chain)) = grant {
                let chain: Vec<usize> = chain;
                for k in chain {
                    if !self.junctions[k].holders.iter().any(|h| h.0 == q) {
                        self.junctions[k].holders.push((q, t));
                    }
                    self.junctions[k].queue.retain(|&x| x != q);
                }
            }
        }
    }

    fn extend_route(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        if !matches!(v.mode, Mode::Cruise) || v.route_dead {
            return;
        }
        let Some(lane) = &v.lane else { return };
        if lane.path.length() - v.lane_s > ROUTE_EXTEND_M {
            return;
        }
        let prefix = lane.raw_from(v.lane_s);
        let from = v.lane_last_node;
        let Some(a) = self.choose_aisle(vi) else { return };
        let Some((new_lane, end_node, dead)) = self.route_through_aisle(vi, prefix, from, a) else {
            return;
        };
        // Into a dead-end aisle only with a spot claimed there.
        if dead && self.spur_claim_candidate(vi, a).is_none() {
            return;
        }
        let v = &mut self.vehicles[vi];
        v.lane_s = new_lane.path.project(v.kin.rear_axle, 0.0, 15.0);
        v.lane = Some(new_lane);
        v.lane_last_node = end_node;
        v.route_aisle = Some(a);
        v.route_dead = dead;
        v.visits[a] += 1;
        if dead {
            self.claim_spur_spot(vi, a);
        }
    }

    /// Claims the free spot of dead-end aisle `a` with the best utility for `vi` (none when all are taken).
    fn claim_spur_spot(&mut self, vi: usize, a: usize) {
        self.release_claim(vi);
        if let Some(id) = self.spur_claim_candidate(vi, a) {
            self.spots[id as usize - 1] = SpotState::Claimed(self.vehicles[vi].id);
            self.vehicles[vi].claim = Some(id);
        }
    }

    /// The spot `vi` would claim in dead-end aisle `a`: the free one (not claimed, not rejected) with the best
    /// utility among those far enough ahead to be seen and reached in time.
    fn spur_claim_candidate(&self, vi: usize, a: usize) -> Option<u32> {
        let v = &self.vehicles[vi];
        // Only spots still ahead when the vehicle is already driving along the aisle.
        let here = self
            .layout
            .aisle_at(v.center(), DVec2::from_angle(v.kin.heading))
            .filter(|(k, _, _)| *k == a);
        // Not yet in it: measured from its open end (a spot right at the entry is passed before it is seen).
        let aisle = &self.layout.aisles[a];
        let (sign, from) = match here {
            Some((_, sign, along)) => (sign, along),
            None if aisle.dead_start => (-1.0, aisle.length),
            None => (1.0, 0.0),
        };
        let ahead = |id: u32| {
            self.layout
                .spot(id)
                .is_some_and(|info| (info.along - from) * sign >= 12.0)
        };
        let best = self.layout.aisles[a]
            .spots
            .iter()
            .filter(|&&id| self.spots[id as usize - 1] == SpotState::Free && !v.rejected.contains(&id) && ahead(id))
            .filter_map(|&id| self.layout.spot(id).map(|info| (self.utility(v, info), id)))
            .max_by(|x, y| x.0.total_cmp(&y.0).then(y.1.cmp(&x.1)));
        best.map(|(_, id)| id)
    }

    /// Gives `vi`'s claimed spot back.
    fn release_claim(&mut self, vi: usize) {
        let v = &mut self.vehicles[vi];
        if let Some(id) = v.claim.take() {
            if self.spots[id as usize - 1] == SpotState::Claimed(v.id) {
                self.spots[id as usize - 1] = SpotState::Free;
            }
        }
    }

    /// True when spot `id` is free, or claimed by the vehicle with id `vid`.
    fn free_for(&self, id: u32, vid: u64) -> bool {
        match self.spots[id as usize - 1] {
            SpotState::Free => true,
            SpotState::Claimed(c) => c == vid,
            _ => false,
        }
    }

    fn search(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        let dir = DVec2::from_angle(v.kin.heading);
        let Some((a, sign, along)) = self.layout.aisle_at(v.center(), dir) else {
            return;
        };
        let remaining = v.lane.as_ref().map_or(0.0, |l| l.path.length() - v.lane_s);
        let forced = v.route_dead && v.goal == Goal::Park;
        let _ = remaining;
        let tau = v.pickiness - self.cfg.impatience_per_min * (self.t - v.search_t0) / 60.0;
        let mut target = v.target;
        let mut mind_change = false;
        if let Some(tg) = target {
            if !self.free_for(tg, v.id) {
                target = None;
                mind_change = true;
            }
        }
        let mut passed = false;
        let mut best: Option<(f64, u32)> = None;
        for &id in &self.layout.aisles[a].spots {
            let Some(info) = self.layout.spot(id) else { continue };
            let rel = (info.along - along) * sign;
            if !(-3.0..=self.cfg.sensing_range_m).contains(&rel) {
                continue;
            }
            let free = self.free_for(id, v.id);
            if !free {
                continue;
            }
            if rel.abs() < 1.3 && Some(id) != target {
                passed = true;
            }
            if target.is_none() && rel >= 9.0 && !v.rejected.contains(&id) {
                let u = self.utility(v, info);
                if (u >= tau || forced) && best.is_none_or(|(bu, _)| u > bu) {
                    best = Some((u, id));
                }
            }
        }
        if target.is_none() {
            target = best.map(|(_, id)| id);
        }
        {
            let v = &mut self.vehicles[vi];
            v.outcome.passed_free |= passed;
            if mind_change {
                v.outcome.mind_changes += 1;
            }
            v.target = target;
        }
        let Some(tg) = target else { return };
        let Some(info) = self.layout.spot(tg).cloned() else {
            return;
        };
        let rel = (info.along - along) * sign;
        if rel > 17.0 {
            return;
        }
        self.try_commit(vi, &info, dir, rel);
    }

    fn try_commit(&mut self, vi: usize, info: &SpotInfo, dir: DVec2, rel: f64) {
        let statics = self.statics_for(vi);
        let Some(spot) = self.lot.spot(info.id) else { return };
        let checker = Checker {
            lot: self.lot,
            statics: &statics,
        };
        let v = &self.vehicles[vi];
        let plan = plan_park(
            &checker,
            &v.body,
            info,
            spot,
            v.kin.rear_axle,
            dir,
            self.cfg.lane_offset_m,
            v.prefer,
        );
        let Some((pieces, style)) = plan else {
            self.reject(vi, info.id);
            return;
        };
        let lead = (rel - 12.0).max(0.0);
        let region = self.region_of(v, &pieces, lead);
        let boxes: Vec<Obb> = region.iter().map(|r| r.2).collect();
        if !self.region_free(vi, &boxes, true) {
            // A claimed spot is worth waiting for (short of it, see `control`), for a while.
            let v = &mut self.vehicles[vi];
            if v.claim == Some(info.id) && rel >= 8.5 && v.spot_wait_s < SPOT_WAIT_MAX_S {
                v.spot_wait = true;
                return;
            }
            if rel < 9.0 {
                self.reject(vi, info.id);
            }
            return;
        }
        self.vehicles[vi].spot_wait = false;
        if self.vehicles[vi].claim == Some(info.id) {
            self.vehicles[vi].claim = None;
        } else {
            self.release_claim(vi);
        }
        self.spots[info.id as usize - 1] = SpotState::Reserved;
        let v = &mut self.vehicles[vi];
        v.reservation = region;
        v.mode = Mode::Maneuver {
            pieces,
            idx: 0,
            s: 0.0,
            pause: 0.0,
            purpose: Purpose::Park(info.id, style),
        };
    }

    /// `vi` gives up on spot `id` (it cannot plan or clear the maneuver in time).
    fn reject(&mut self, vi: usize, id: u32) {
        let lost_claim = self.vehicles[vi].claim == Some(id);
        let v = &mut self.vehicles[vi];
        v.spot_wait = false;
        v.spot_wait_s = 0.0;
        v.rejected.push(id);
        v.target = None;
        if lost_claim {
            // Claim another spot further along the dead-end aisle, so that it still need not turn round.
            if let Some(a) = self.vehicles[vi].route_aisle {
                self.claim_spur_spot(vi, a);
            } else {
                self.release_claim(vi);
            }
        }
    }

    fn try_unpark(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        let (Some(id), Some(style)) = (v.outcome.spot, v.outcome.style) else {
            return;
        };
        // Near the gate, wait while an arrival is still on the gate road (the way out sweeps its lane).
        let gate_pos = self.node_pos(self.layout.gate_node);
        if v.center().distance(gate_pos) < 16.0
            && self
                .vehicles
                .iter()
                .any(|o| o.active() && o.goal == Goal::Park && self.lot.inside_entrance(o.center()))
        {
            let t = self.t;
            if let Mode::Parked { next_try, .. } = &mut self.vehicles[vi].mode {
                *next_try = t + 1.0;
            }
            return;
        }
        let Some(info) = self.layout.spot(id).cloned() else {
            return;
        };
        let Some(spot) = self.lot.spot(id) else { return };
        let aisle = &self.layout.aisles[info.aisle];
        let gate = self.layout.gate_node;
        let first = aisle.nodes[0];
        let last = aisle.nodes[aisle.nodes.len() - 1];
        // Leaving towards an aisle end: only the way the circulation allows, and only where the gate is reachable.
        let cost = |node: usize, dead: bool, forward: bool| {
            if dead || !self.layout.aisle_drivable(info.aisle, forward) {
                f64::INFINITY
            } else {
                let dir = if forward { aisle.dir } else { -aisle.dir };
                self.layout
                    .circ
                    .route(node, gate, Some(dir))
                    .map_or(f64::INFINITY, |r| r.1)
                    + self.node_pos(node).distance(info.mouth)
            }
        };
        let to_start = cost(first, aisle.dead_start, false);
        let to_end = cost(last, aisle.dead_end, true);
        let mut dirs = vec![];
        if to_end <= to_start {
            if to_end.is_finite() {
                dirs.push(aisle.dir);
            }
            if to_start.is_finite() {
                dirs.push(-aisle.dir);
            }
        } else {
            dirs.push(-aisle.dir);
            if to_end.is_finite() {
                dirs.push(aisle.dir);
            }
        }
        let statics = self.statics_for(vi);
        let checker = Checker {
            lot: self.lot,
            statics: &statics,
        };
        for d in dirs {
            let Some(pieces) = plan_unpark(&checker, &v.body, &info, spot, style, d, self.cfg.lane_offset_m) else {
                continue;
            };
            let region = self.region_of(v, &pieces, 0.0);
            let boxes: Vec<Obb> = region.iter().map(|r| r.2).collect();
            if !self.region_free(vi, &boxes, false) {
                continue;
            }
            let v = &mut self.vehicles[vi];
            v.reservation = region;
            v.goal = Goal::Exit;
            v.outcome.in_spot = false;
            v.mode = Mode::Maneuver {
                pieces,
                idx: 0,
                s: 0.0,
                pause: 0.6,
                purpose: Purpose::Unpark,
            };
            return;
        }
        let t = self.t;
        if let Mode::Parked { next_try, .. } = &mut self.vehicles[vi].mode {
            *next_try = t + 1.0;
        }
    }

    /// The distance along the path ahead to the first conflict (other vehicles, their reservations).
    fn free_distance(&self, vi: usize, path: &Path, s: f64, reverse: bool, horizon: f64, cruise: bool) -> f64 {
        let me = &self.vehicles[vi];
        let my_c = me.center();
        let mut motion = DVec2::from_angle(me.kin.heading);
        if reverse {
            motion = -motion;
        }
        let near: Vec<(Obb, bool)> = self
            .vehicles
            .iter()
            .enumerate()
            .filter(|(j, o)| *j != vi && o.active() && !self.trails(o, me, reverse))
            .map(|(_, o)| {
                (
                    o.obb(),
                    !o.reservation.is_empty() && matches!(o.mode, Mode::Maneuver { .. }),
                )
            })
            .filter(|(ob, _)| ob.center_m.distance(my_c) < horizon + 15.0)
            .filter(|(ob, _)| (ob.center_m - my_c).dot(motion) > -1.5)
            .collect();
        let reserved: Vec<Obb> = if cruise {
            self.vehicles
                .iter()
                .enumerate()
                .filter(|(j, o)| *j != vi && matches!(o.mode, Mode::Maneuver { .. }))
                .flat_map(|(_, o)| o.live_reservation().copied().collect::<Vec<_>>())
                .filter(|ob| ob.center_m.distance(my_c) < horizon + 8.0)
                .collect()
        } else {
            Vec::new()
        };
        if near.is_empty() && reserved.is_empty() {
            return horizon;
        }
        let mut d = 0.5;
        while d <= horizon {
            let b = self.sample_box(me, path, s + d, reverse).inflated(0.35, 0.05);
            if near.iter().any(|(o, _)| o.overlaps(&b)) || reserved.iter().any(|o| o.overlaps(&b)) {
                return d - 0.5;
            }
            d += 0.5;
        }
        horizon
    }

    /// True when `o` drives forward behind `me` (driving forward, `reverse` false) in about the same direction:
    /// then `o` is the one to yield, and `me` ignores it (two vehicles side by side in a merge would otherwise
    /// each wait for the other).
    fn trails(&self, o: &Vehicle, me: &Vehicle, reverse: bool) -> bool {
        if reverse || o.kin.reverse {
            return false;
        }
        let (ob, mb) = (o.obb(), me.obb());
        ob.axis.dot(mb.axis) > 0.7 && (ob.center_m - mb.center_m).dot(mb.axis) < 0.0
    }

    fn control(&self, vi: usize) -> Control {
        let v = &self.vehicles[vi];
        let cfg = self.cfg;
        let (path, s, reverse, cap, pause, cruise) = match &v.mode {
            Mode::Cruise => {
                let Some(l) = &v.lane else { return Control::None };
                let cap = if v.target.is_some() {
                    v.cruise_v.min(2.5)
                } else {
                    v.cruise_v
                };
                (&l.path, v.lane_s, false, cap, 0.0, true)
            }
            Mode::Maneuver {
                pieces, idx, s, pause, ..
            } => {
                let Some(p) = pieces.get(*idx) else {
                    return Control::None;
                };
                let cap = if p.reverse {
                    cfg.reverse_speed_mps
                } else {
                    cfg.maneuver_speed_mps
                };
                (&p.path, *s, p.reverse, cap, *pause, false)
            }
            _ => return Control::None,
        };
        let speed = v.kin.speed;
        let rem = path.length() - s;
        let mut v_des = cap;
        let exiting = cruise && v.goal == Goal::Exit;
        // The deceleration that stops the vehicle at the end of its path (or short of it, see `hold`), m/s².
        let mut stop_decel = 0.0;
        if !exiting {
            // A cruising driver still undecided about the next aisle waits where the arc of the next corner could
            // begin, not at the junction node (from there the turn would run wide).
            let hold = if cruise && !v.route_dead {
                LANE_CORNER_RADIUS_M
            } else {
                0.0
            };
            let rem = rem - hold;
            let stop = (2.0 * 1.2 * (rem - 0.03).max(0.0)).sqrt();
            v_des = v_des.min(if rem > 0.04 { stop.max(0.05) } else { 0.0 });
            if speed > stop && rem > 0.04 {
                stop_decel = speed * speed / (2.0 * (rem - 0.03).max(0.01));
            }
        }
        if cruise {
            for (sc, ang) in path.corners_between(s - CORNER_LEAD_M, s + 25.0) {
                if ang > 0.15 {
                    let vc = (3.2 - 2.0 * ang).clamp(1.0, 5.0);
                    v_des = v_des.min((vc * vc + 2.0 * 1.5 * (sc - s - CORNER_LEAD_M).max(0.0)).sqrt());
                }
            }
        }
        let horizon = speed * speed / (2.0 * COMFORT_DECEL) + 5.0;
        let free = self.free_distance(vi, path, s, reverse, horizon, cruise);
        if free < horizon {
            v_des = v_des.min((2.0 * COMFORT_DECEL * (free - 0.8).max(0.0)).sqrt());
        }
        if cruise {
            let unreserved = v
                .junction_ahead
                .iter()
                .find(|(j, d)| *d > 0.0 && !self.junctions[*j].holders.iter().any(|h| h.0 == vi));
            if let Some((_, d)) = unreserved {
                v_des = v_des.min((2.0 * COMFORT_DECEL * (d - 1.0).max(0.0)).sqrt());
            }
        }
        if cruise && v.spot_wait {
            if let (Some(id), Some((_, sign, along))) = (
                v.target,
                self.layout.aisle_at(v.center(), DVec2::from_angle(v.kin.heading)),
            ) {
                if let Some(info) = self.layout.spot(id) {
                    let rel = (info.along - along) * sign;
                    v_des = v_des.min((2.0 * COMFORT_DECEL * (rel - 9.0).max(0.0)).sqrt());
                }
            }
        }
        if pause > 0.0 || v.kin.reverse != reverse || (cruise && self.t < v.hold_until) {
            v_des = 0.0;
        }
        let steer = pursuit_steer(&v.kin, &v.body, path, s, reverse);
        // Keep the lateral acceleration of the commanded curvature gentle.
        let kappa = steer.abs().max(v.kin.steer.abs()).tan() / v.body.wheelbase;
        if kappa > 1e-6 {
            v_des = v_des.min((MAX_LATERAL_MPS2 / kappa).sqrt());
        }
        // The total (tangential and lateral) acceleration stays within MAX_TOTAL_ACCEL_MPS2.
        let lat = speed * speed * v.kin.steer.tan().abs() / v.body.wheelbase;
        let budget = (MAX_TOTAL_ACCEL_MPS2 * MAX_TOTAL_ACCEL_MPS2 - lat * lat)
            .max(0.5)
            .sqrt();
        // The speed loop lags its target by about 0.4 s; where the stopping profile binds, brake as hard as the
        // remaining distance needs, so manoeuvres end on their final pose instead of ~0.2 m past it.
        let mut p_term = 2.5 * (v_des - speed);
        if stop_decel > 0.0 {
            p_term = p_term.min(-stop_decel);
        }
        let mut accel = p_term
            .clamp(-cfg.max_decel_mps2, cfg.max_accel_mps2)
            .clamp(-budget, budget);
        if v_des < 0.05 && speed < 0.06 {
            accel = -speed / DT_S;
        }
        Control::Drive { accel, steer, reverse }
    }

    fn advance(&mut self) {
        let controls: Vec<Control> = (0..self.vehicles.len()).map(|i| self.control(i)).collect();
        for (vi, c) in controls.into_iter().enumerate() {
            let Control::Drive { accel, steer, reverse } = c else {
                // An active vehicle with nothing to follow stands: count it in the statistics' waits.
                let v = &mut self.vehicles[vi];
                if v.active() {
                    v.wait_s += DT_S;
                    if v.wait_s > v.outcome.longest_wait_s {
                        v.outcome.longest_wait_s = v.wait_s;
                        v.outcome.longest_wait_at = v.obb().center_m;
                    }
                }
                continue;
            };
            let body = self.vehicles[vi].body.clone();
            let v = &mut self.vehicles[vi];
            if v.kin.speed == 0.0 && v.kin.reverse != reverse {
                v.kin.reverse = reverse;
            }
            v.kin.step(&body, accel, steer, DT_S);
            self.after_step(vi);
        }
    }

    fn after_step(&mut self, vi: usize) {
        let t = self.t;
        let v = &mut self.vehicles[vi];
        let ra = v.kin.rear_axle;
        let speed = v.kin.speed;
        let paused = matches!(v.mode, Mode::Maneuver { pause, .. } if pause > 0.0);
        if v.spot_wait {
            v.spot_wait_s += DT_S;
        }
        if speed < 0.05 && !paused {
            v.wait_s += DT_S;
            if v.wait_s > v.outcome.longest_wait_s {
                v.outcome.longest_wait_s = v.wait_s;
                v.outcome.longest_wait_at = v.body.obb(ra, v.kin.heading).center_m;
            }
        } else {
            v.wait_s = 0.0;
        }
        let mut finished = false;
        match &mut v.mode {
            Mode::Cruise => {
                let Some(l) = &v.lane else { return };
                v.lane_s = l.path.project(ra, v.lane_s, 3.0 + speed * DT_S);
                // Out at the end of the way out, or where the centre is about to leave the paved gate road (a
                // margin ahead, so that the recorded centre, annotation noise included, stays on the pavement).
                let c = v.body.obb(ra, v.kin.heading).center_m;
                let next = c + DVec2::from_angle(v.kin.heading) * GATE_LEAVE_MARGIN_M;
                let out_of_gate = self.lot.inside_entrance(c) && !self.lot.is_drivable(next);
                if v.goal == Goal::Exit && (l.path.length() - v.lane_s < 0.8 || out_of_gate) {
                    v.mode = Mode::Gone;
                    v.outcome.left = true;
                }
            }
            Mode::Maneuver {
                pieces, idx, s, pause, ..
            } => {
                if *pause > 0.0 {
                    *pause -= DT_S;
                    return;
                }
                let Some(p) = pieces.get(*idx) else { return };
                *s = p.path.project(ra, *s, 2.0 + speed * DT_S);
                if p.path.length() - *s < 0.06 && speed < 0.06 {
                    v.kin.speed = 0.0;
                    *idx += 1;
                    *s = 0.0;
                    *pause = 0.5;
                    if *idx >= pieces.len() {
                        finished = true;
                    }
                }
            }
            _ => {}
        }
        if finished {
            self.finish_maneuver(vi, t);
        }
    }

    fn finish_maneuver(&mut self, vi: usize, t: f64) {
        let v = &mut self.vehicles[vi];
        let Mode::Maneuver { purpose, .. } = &v.mode else {
            return;
        };
        let purpose = *purpose;
        v.reservation.clear();
        match purpose {
            Purpose::Turn(_) if v.goal == Goal::Exit => self.start_exit(vi),
            Purpose::Turn(a) => self.after_turn(vi, a),
            Purpose::BackOff => {
                v.mode = Mode::Cruise;
                v.hold_until = t + 3.0;
                if let Some(l) = &v.lane {
                    v.lane_s = l.path.project(v.kin.rear_axle, (v.lane_s - 6.0).max(0.0), 10.0);
                }
            }
            Purpose::Park(id, style) => {
                v.outcome.spot = Some(id);
                v.outcome.style = Some(style);
                v.outcome.parked = true;
                v.outcome.in_spot = true;
                v.target = None;
                v.mode = Mode::Parked {
                    leave_at: v.will_leave.then_some(t + v.dwell_s),
                    next_try: t + v.dwell_s,
                };
                self.spots[id as usize - 1] = SpotState::Occupied;
            }
            Purpose::Unpark => {
                if let Some(id) = v.outcome.spot {
                    self.spots[id as usize - 1] = SpotState::Free;
                }
                self.start_exit(vi);
            }
        }
    }

    /// At the end of a dead-end aisle without a spot: plan a multi-point turn and take it when its region is free.
    fn maybe_turn(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        if !matches!(v.mode, Mode::Cruise) || !v.route_dead || self.t < v.next_turn_try {
            return;
        }
        let (Some(lane), Some(a)) = (&v.lane, v.route_aisle) else {
            return;
        };
        let at_end = lane.path.length() - v.lane_s <= 1.0;
        let queued = v.wait_s > 3.0
            && self
                .layout
                .aisle_at(v.center(), DVec2::from_angle(v.kin.heading))
                .is_some_and(|(k, _, _)| Some(k) == v.route_aisle);
        if !(at_end || queued) || v.kin.speed > 0.3 {
            return;
        }
        let statics = self.statics_for(vi);
        let plan = plan_turnaround(self.lot, &statics, &v.body, v.kin.rear_axle, v.kin.heading);
        let t = self.t;
        // The turn must end in the aisle, facing along it (a turn that swings out through a junction into another
        // aisle would leave the vehicle off the lane it cruises back on).
        let ends_in_aisle = plan.as_ref().is_some_and(|pieces| {
            pieces.last().is_some_and(|last| {
                let end = self.sample_box(v, &last.path, last.path.length(), last.reverse);
                self.layout
                    .aisle_at(end.center_m, end.axis)
                    .is_some_and(|(k, _, _)| k == a)
            })
        });
        let Some(pieces) = plan.filter(|_| ends_in_aisle) else {
            self.vehicles[vi].next_turn_try = t + 2.0;
            return;
        };
        let region = self.region_of(v, &pieces, 0.0);
        let boxes: Vec<Obb> = region.iter().map(|r| r.2).collect();
        if !self.region_free(vi, &boxes, false) {
            self.vehicles[vi].next_turn_try = t + 0.5;
            return;
        }
        self.release_claim(vi);
        let v = &mut self.vehicles[vi];
        v.reservation = region;
        v.target = None;
        v.mode = Mode::Maneuver {
            pieces,
            idx: 0,
            s: 0.0,
            pause: 0.3,
            purpose: Purpose::Turn(a),
        };
    }

    /// After a turnaround in aisle `a`: cruise back along it towards its open end and search on the way.
    fn after_turn(&mut self, vi: usize, a: usize) {
        let v = &self.vehicles[vi];
        let aisle = &self.layout.aisles[a];
        // Back on the aisle's centre line (the turn may end anywhere across it), heading the way out.
        let sign = if aisle.dead_end { -1.0 } else { 1.0 };
        let dir = aisle.dir * sign;
        let (along, _) = aisle.coords(v.kin.rear_axle);
        let center_line = aisle.start + aisle.dir * along;
        let ordered: Vec<usize> = if aisle.dead_end {
            aisle.nodes.iter().rev().copied().collect()
        } else {
            aisle.nodes.clone()
        };
        let open = *ordered.last().unwrap_or(&self.layout.gate_node);
        let mut raw = vec![center_line];
        raw.extend(
            ordered
                .iter()
                .map(|&n| self.node_pos(n))
                .filter(|p| (*p - center_line).dot(dir) > 2.0),
        );
        let radius = v.body.lane_corner_radius_m();
        let lane = LanePath::new(raw, self.cfg.lane_offset_m, radius);
        // No aisle node ahead to drive to: roll on a little and turn round again.
        let retry = lane.is_none();
        let lane = lane.or_else(|| {
            LanePath::new(
                vec![center_line, center_line + dir * 1.5],
                self.cfg.lane_offset_m,
                radius,
            )
        });
        let v = &mut self.vehicles[vi];
        v.mode = Mode::Cruise;
        v.lane_s = lane.as_ref().map_or(0.0, |l| l.path.project(v.kin.rear_axle, 0.0, 5.0));
        v.lane = lane;
        v.lane_last_node = open;
        v.route_dead = retry;
        v.route_aisle = Some(a);
        v.target = None;
    }

    fn start_exit(&mut self, vi: usize) {
        let v = &self.vehicles[vi];
        let dir = DVec2::from_angle(v.kin.heading);
        let center_line = v.kin.rear_axle + dir.perp() * self.cfg.lane_offset_m;
        let g = self.lot.lane_graph();
        // The nearest nodes ahead from which the circulation leads to the gate (heading on as now).
        let mut ahead: Vec<usize> = (0..g.node_count())
            .filter(|&n| (self.node_pos(n) - center_line).dot(dir) > 2.0)
            .collect();
        ahead.sort_by(|&a, &b| {
            let da = self.node_pos(a).distance(center_line);
            let db = self.node_pos(b).distance(center_line);
            da.total_cmp(&db).then(a.cmp(&b))
        });
        let gate = self.layout.gate_node;
        let gate_pos = self.node_pos(gate);
        let route = ahead
            .iter()
            .take(6)
            .find_map(|&n| self.layout.circ.route(n, gate, Some(dir)));
        let lane = route.and_then(|r| {
            let mut raw = vec![center_line];
            raw.extend(r.0.iter().map(|&n| self.node_pos(n)));
            raw.push(gate_pos + self.layout.gate_out * 3.2);
            // The first node ahead stays: the way out leaves straight on, not across the heading.
            self.pull_string_from(&mut raw, 2);
            LanePath::new(raw, self.cfg.lane_offset_m, v.body.lane_corner_radius_m())
        });
        // A way out that starts across the vehicle's heading (it stands in a junction, past the turn) would be
        // taken at full lock and run wide into the spots beyond: turn round instead.
        // Nor may it start across spots: its first metres (the rear axle's way) stay on the drivable area.
        let drivable_start = |l: &LanePath| {
            let end = l.path.length().min(EXIT_START_CHECK_M);
            (2..=(end / 0.5) as usize).all(|k| self.lot.is_drivable(l.path.point(0.5 * k as f64)))
        };
        let usable = lane
            .as_ref()
            .is_some_and(|l| l.path.tangent(0.0).dot(dir) > EXIT_START_MAX_TURN_RAD.cos() && drivable_start(l));
        if !usable {
            // Facing the wrong way (into a dead end): turn round first, then leave (see `finish_maneuver`).
            let statics = self.statics_for(vi);
            let aisle = self.layout.aisle_at(v.center(), dir).map(|(k, _, _)| k);
            if let (Some(a), Some(pieces)) = (
                aisle,
                plan_turnaround(self.lot, &statics, &v.body, v.kin.rear_axle, v.kin.heading),
            ) {
                let region = self.region_of(v, &pieces, 0.0);
                let v = &mut self.vehicles[vi];
                v.goal = Goal::Exit;
                v.outcome.left = true;
                v.reservation = region;
                v.mode = Mode::Maneuver {
                    pieces,
                    idx: 0,
                    s: 0.0,
                    pause: 0.5,
                    purpose: Purpose::Turn(a),
                };
                return;
            }
        }
        // With no room to turn round either, take the way out as it is rather than stand for good.
        let v = &mut self.vehicles[vi];
        v.goal = Goal::Exit;
        v.mode = Mode::Cruise;
        v.outcome.left = true;
        v.lane_s = lane.as_ref().map_or(0.0, |l| l.path.project(v.kin.rear_axle, 0.0, 5.0));
        v.lane = lane;
        v.route_dead = true;
    }
}
