//! The traffic simulation: static obstacles, Poisson arrivals, cruising with progressive stochastic spot choice,
//! car following and reservations, parking and unparking maneuvers, leaving through the gate.
//!
//! This module holds the vehicle and world state, construction and the frame loop (arrivals, recording, decisions,
//! one kinematic step); the submodules each add the `World` methods of one concern.

mod arrivals;
mod control;
mod deadlock;
mod exits;
mod junctions;
mod progress;
mod reservations;
mod routing;
mod spot_choice;
mod spur_claims;
mod turnaround;

use dlp_data::types::AgentType;
use dlp_data::Lot;
use glam::DVec2;

use crate::config::SynthConfig;
use crate::geom::{Obb, Path};
use crate::layout::{LanePath, Layout};
use crate::maneuver::{ParkStyle, Piece};
use crate::rng::SimRng;
use crate::vehicle::{Body, Kin};

use control::Control;
use junctions::{junction_areas, Junction};

/// Seconds per frame (25 fps).
pub(crate) const DT_S: f64 = dlp_data::FRAME_PERIOD_S;
/// Normal braking used for following and stopping, m/s².
const COMFORT_DECEL: f64 = 1.8;
/// How often (frames) drivers look for spots.
const SEARCH_EVERY: usize = 5;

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

impl Mode {
    /// A maneuver through `pieces` from the start of the first, after a planned pause of `pause_s`.
    fn maneuver(pieces: Vec<Piece>, pause_s: f64, purpose: Purpose) -> Mode {
        Mode::Maneuver {
            pieces,
            idx: 0,
            s: 0.0,
            pause: pause_s,
            purpose,
        }
    }
}

/// When a driver committed to a spot and began parking in it, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ParkTiming {
    /// The last time its target became this spot.
    pub(crate) committed_s: f64,
    /// The start of the parking manoeuvre into it.
    pub(crate) maneuver_s: f64,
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
    /// For a vehicle that parked: when it last chose the spot it parked in and when its parking manoeuvre began
    /// (simulation time, s; frame `k` is at `k · DT_S`).
    pub(crate) park_timing: Option<ParkTiming>,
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
    /// When `target` last became the spot it holds, s.
    target_since_s: f64,
    /// The timing of the parking manoeuvre under way (moved to the outcome when it completes).
    park_timing: Option<ParkTiming>,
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
    pub(super) fn kind(&mut self) -> AgentType {
        if self.rng.chance(self.cfg.medium_vehicle_share) {
            AgentType::MediumVehicle
        } else {
            AgentType::Car
        }
    }

    pub(super) fn new_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    pub(super) fn new_vehicle(&mut self, body: Body, rear_axle: DVec2, heading: f64, goal: Goal) -> Vehicle {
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
            target_since_s: 0.0,
            park_timing: None,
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

    pub(super) fn node_pos(&self, n: usize) -> DVec2 {
        self.lot.lane_graph().position_m(n).unwrap_or(DVec2::ZERO)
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
}
