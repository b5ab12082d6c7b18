//! Validated DLP records: what one scene, frame, agent, instance or obstacle holds once loaded.
//!
//! Units: metres, radians, seconds, m/s, m/s². Positions are in the DLP local frame (UTM rotated 180°: x ∈ [0, 140],
//! y ∈ [0, 80] on the Dragon Lake lot), headings counter-clockwise from +x exactly as stored (not normalised).

use std::fmt;

use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::token::{AgentToken, FrameToken, InstanceToken, ObstacleToken, SceneToken};

/// The object class string of an agent or obstacle. The seven strings DLP uses have their own variants; anything
/// else is kept verbatim in [`AgentType::Other`].
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum AgentType {
    /// `"Car"`.
    Car,
    /// `"Medium Vehicle"`.
    MediumVehicle,
    /// `"Bus"`.
    Bus,
    /// `"Motorcycle"`.
    Motorcycle,
    /// `"Bicycle"`.
    Bicycle,
    /// `"Pedestrian"`.
    Pedestrian,
    /// `"Undefined"`.
    Undefined,
    /// Any other string, kept as written.
    Other(String),
}

impl AgentType {
    /// Maps a file string to its variant.
    pub fn parse(s: &str) -> AgentType {
        match s {
            "Car" => AgentType::Car,
            "Medium Vehicle" => AgentType::MediumVehicle,
            "Bus" => AgentType::Bus,
            "Motorcycle" => AgentType::Motorcycle,
            "Bicycle" => AgentType::Bicycle,
            "Pedestrian" => AgentType::Pedestrian,
            "Undefined" => AgentType::Undefined,
            other => AgentType::Other(other.to_owned()),
        }
    }

    /// The string as written in the files.
    pub fn as_str(&self) -> &str {
        match self {
            AgentType::Car => "Car",
            AgentType::MediumVehicle => "Medium Vehicle",
            AgentType::Bus => "Bus",
            AgentType::Motorcycle => "Motorcycle",
            AgentType::Bicycle => "Bicycle",
            AgentType::Pedestrian => "Pedestrian",
            AgentType::Undefined => "Undefined",
            AgentType::Other(s) => s,
        }
    }

    /// Whether this is a road vehicle (car, medium vehicle, bus, motorcycle or an unknown string such as `Truck`).
    pub fn is_vehicle(&self) -> bool {
        !matches!(self, AgentType::Bicycle | AgentType::Pedestrian | AgentType::Undefined)
    }

    /// Whether this is one of DLP's four named road-vehicle types (car, medium vehicle, bus, motorcycle): the agents
    /// the prediction models are trained and evaluated on (unknown strings are not).
    pub fn is_known_vehicle(&self) -> bool {
        matches!(
            self,
            AgentType::Car | AgentType::MediumVehicle | AgentType::Bus | AgentType::Motorcycle
        )
    }
}

impl fmt::Display for AgentType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Footprint of a box: `size = [length, width]` in the files, length along the heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Size {
    /// Extent along the heading, m.
    pub length_m: f64,
    /// Extent across the heading, m.
    pub width_m: f64,
}

/// `acceleration = [lateral, tangential]` in the files (DataFromSky names; signs undocumented).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Acceleration {
    /// Lateral component, m/s².
    pub lateral_mps2: f64,
    /// Tangential component, m/s².
    pub tangential_mps2: f64,
}

/// The `_scene.json` record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneRecord {
    /// This scene's token.
    pub token: SceneToken,
    /// Video name, e.g. `DJI_0012`.
    pub filename: String,
    /// Recording start as written (e.g. `2020-08-08 10:08:03`); with `filename` it seeds the token scheme.
    pub timestamp: String,
    /// First frame of the chain.
    pub first_frame: FrameToken,
    /// Last frame of the chain.
    pub last_frame: FrameToken,
    /// Moving objects, ascending raw track id.
    pub agents: Vec<AgentToken>,
    /// Static objects, ascending raw track id.
    pub obstacles: Vec<ObstacleToken>,
}

/// A `_frames.json` record: one time step (25 Hz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// This frame's token.
    pub token: FrameToken,
    /// Owning scene.
    pub scene: SceneToken,
    /// Seconds from video start.
    pub timestamp_s: f64,
    /// Previous frame, `None` at the first.
    pub prev: Option<FrameToken>,
    /// Next frame, `None` at the last.
    pub next: Option<FrameToken>,
    /// Instances of the agents visible in this frame, ascending raw agent id. Obstacles are implicit.
    pub instances: Vec<InstanceToken>,
}

/// An `_agents.json` record: a track that moves (> 0.02 m/s) at some point of its life.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    /// This agent's token.
    pub token: AgentToken,
    /// Owning scene.
    pub scene: SceneToken,
    /// Object class.
    pub agent_type: AgentType,
    /// Footprint.
    pub size: Size,
    /// First instance of the chain.
    pub first_instance: InstanceToken,
    /// Last instance of the chain.
    pub last_instance: InstanceToken,
}

/// An `_instances.json` record: one agent at one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    /// This instance's token.
    pub token: InstanceToken,
    /// The agent.
    pub agent: AgentToken,
    /// The frame.
    pub frame: FrameToken,
    /// Centre position in the local frame, m.
    pub coords_m: DVec2,
    /// Heading, rad, counter-clockwise from +x, as stored.
    pub heading_rad: f64,
    /// Unsigned speed, m/s (see [`crate::Scene::signed_speed`]).
    pub speed_mps: f64,
    /// Acceleration.
    pub acceleration: Acceleration,
    /// The file's `mode` string, `""` in every published file (the toolkit fills it only in memory).
    pub mode: String,
    /// The same agent's previous instance.
    pub prev: Option<InstanceToken>,
    /// The same agent's next instance.
    pub next: Option<InstanceToken>,
}

/// An `_obstacles.json` record: a track that never moves, present in every frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    /// This obstacle's token.
    pub token: ObstacleToken,
    /// Owning scene.
    pub scene: SceneToken,
    /// Object class (any class: a static pedestrian is an obstacle too).
    pub obstacle_type: AgentType,
    /// Footprint.
    pub size: Size,
    /// Centre position, m (the track's first row).
    pub coords_m: DVec2,
    /// Heading, rad.
    pub heading_rad: f64,
}
