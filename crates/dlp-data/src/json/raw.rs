//! Private serde mirrors of the five JSON records, field for field, and their validation into domain types.

use std::fmt;
use std::path::Path;

use glam::DVec2;
use serde::de::{self, Deserializer, Visitor};
use serde::Deserialize;

use crate::token::{AgentToken, FrameToken, InstanceToken, ObstacleToken, SceneToken, Token};
use crate::types::{Acceleration, Agent, AgentType, Frame, Instance, Obstacle, SceneRecord, Size};
use crate::{Error, Result};

/// A token field as written: `""`, 40 hex digits, or anything else (kept for the error message).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum RawToken {
    Empty,
    Valid(Token),
    Invalid(String),
}

impl RawToken {
    pub(crate) fn display(&self) -> String {
        match self {
            RawToken::Empty => String::new(),
            RawToken::Valid(t) => t.to_string(),
            RawToken::Invalid(s) => s.clone(),
        }
    }
}

impl<'de> Deserialize<'de> for RawToken {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = RawToken;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a token string")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<RawToken, E> {
                Ok(if v.is_empty() {
                    RawToken::Empty
                } else {
                    Token::parse_hex(v).map_or_else(|| RawToken::Invalid(v.to_owned()), RawToken::Valid)
                })
            }
        }
        deserializer.deserialize_str(V)
    }
}

/// Largest accepted coordinate magnitude, m: 100 km from the lot's origin (DLP coordinates lie within about
/// 0–150 m); anything beyond is a corrupt file, and would overflow pixel arithmetic downstream.
pub const MAX_ABS_COORD_M: f64 = 1.0e5;

/// Largest accepted agent or obstacle length or width, m.
pub const MAX_SIZE_M: f64 = 1.0e3;

/// Context for validating the records of one file.
pub(crate) struct Check<'p> {
    pub(crate) path: &'p Path,
    pub(crate) record: String,
}

impl Check<'_> {
    fn invalid(&self, field: &str, reason: impl Into<String>) -> Error {
        Error::InvalidField {
            token: self.record.clone(),
            field: field.to_owned(),
            reason: reason.into(),
            path: self.path.to_path_buf(),
        }
    }

    fn token(&self, field: &str, raw: RawToken) -> Result<Token> {
        match raw {
            RawToken::Valid(t) => Ok(t),
            RawToken::Empty => Err(self.invalid(field, "empty token where a link is required")),
            RawToken::Invalid(s) => Err(self.invalid(field, format!("not a 40-hex-digit token: {s:?}"))),
        }
    }

    fn link(&self, field: &str, raw: RawToken) -> Result<Option<Token>> {
        match raw {
            RawToken::Empty => Ok(None),
            other => self.token(field, other).map(Some),
        }
    }

    fn finite(&self, field: &str, v: f64) -> Result<f64> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.invalid(field, format!("not a finite number: {v}")))
        }
    }

    fn non_negative(&self, field: &str, v: f64) -> Result<f64> {
        let v = self.finite(field, v)?;
        if v < 0.0 {
            Err(self.invalid(field, format!("negative value {v}")))
        } else {
            Ok(v)
        }
    }

    /// A finite value of magnitude at most `max` (a plausibility bound: no lot is that big, and pixel maths on
    /// larger values overflows).
    fn bounded(&self, field: &str, v: f64, max: f64, unit: &str) -> Result<f64> {
        let v = self.finite(field, v)?;
        if v.abs() > max {
            Err(self.invalid(field, format!("{v} is beyond the plausible ±{max} {unit}")))
        } else {
            Ok(v)
        }
    }

    fn point(&self, field: &str, v: [f64; 2]) -> Result<DVec2> {
        Ok(DVec2::new(
            self.bounded(field, v[0], MAX_ABS_COORD_M, "m")?,
            self.bounded(field, v[1], MAX_ABS_COORD_M, "m")?,
        ))
    }

    fn size(&self, v: [f64; 2]) -> Result<Size> {
        Ok(Size {
            length_m: self.bounded("size", self.non_negative("size", v[0])?, MAX_SIZE_M, "m")?,
            width_m: self.bounded("size", self.non_negative("size", v[1])?, MAX_SIZE_M, "m")?,
        })
    }

    /// The record's own token, which must equal its key.
    fn own_token(&self, field: &str, key: &RawToken, raw: RawToken) -> Result<Token> {
        let token = self.token(field, raw)?;
        match key {
            RawToken::Valid(k) if *k == token => Ok(token),
            _ => Err(Error::KeyMismatch {
                key: key.display(),
                token: token.to_string(),
                path: self.path.to_path_buf(),
            }),
        }
    }
}

#[derive(Deserialize)]
pub(crate) struct RawScene {
    scene_token: RawToken,
    filename: String,
    timestamp: String,
    first_frame: RawToken,
    last_frame: RawToken,
    agents: Vec<RawToken>,
    obstacles: Vec<RawToken>,
}

impl RawScene {
    pub(crate) fn validate(self, path: &Path) -> Result<SceneRecord> {
        let c = Check {
            path,
            record: self.scene_token.display(),
        };
        Ok(SceneRecord {
            token: SceneToken(c.token("scene_token", self.scene_token)?),
            filename: self.filename,
            timestamp: self.timestamp,
            first_frame: FrameToken(c.token("first_frame", self.first_frame)?),
            last_frame: FrameToken(c.token("last_frame", self.last_frame)?),
            agents: self
                .agents
                .into_iter()
                .map(|t| c.token("agents", t).map(AgentToken))
                .collect::<Result<_>>()?,
            obstacles: self
                .obstacles
                .into_iter()
                .map(|t| c.token("obstacles", t).map(ObstacleToken))
                .collect::<Result<_>>()?,
        })
    }
}

#[derive(Deserialize)]
pub(crate) struct RawFrame {
    frame_token: RawToken,
    scene_token: RawToken,
    timestamp: f64,
    prev: RawToken,
    next: RawToken,
    instances: Vec<RawToken>,
}

impl RawFrame {
    pub(crate) fn validate(self, key: RawToken, path: &Path) -> Result<Frame> {
        let c = Check {
            path,
            record: key.display(),
        };
        Ok(Frame {
            token: FrameToken(c.own_token("frame_token", &key, self.frame_token)?),
            scene: SceneToken(c.token("scene_token", self.scene_token)?),
            timestamp_s: c.finite("timestamp", self.timestamp)?,
            prev: c.link("prev", self.prev)?.map(FrameToken),
            next: c.link("next", self.next)?.map(FrameToken),
            instances: self
                .instances
                .into_iter()
                .map(|t| c.token("instances", t).map(InstanceToken))
                .collect::<Result<_>>()?,
        })
    }
}

#[derive(Deserialize)]
pub(crate) struct RawAgent {
    agent_token: RawToken,
    scene_token: RawToken,
    #[serde(rename = "type")]
    agent_type: String,
    size: [f64; 2],
    first_instance: RawToken,
    last_instance: RawToken,
}

impl RawAgent {
    pub(crate) fn validate(self, key: RawToken, path: &Path) -> Result<Agent> {
        let c = Check {
            path,
            record: key.display(),
        };
        Ok(Agent {
            token: AgentToken(c.own_token("agent_token", &key, self.agent_token)?),
            scene: SceneToken(c.token("scene_token", self.scene_token)?),
            agent_type: AgentType::parse(&self.agent_type),
            size: c.size(self.size)?,
            first_instance: InstanceToken(c.token("first_instance", self.first_instance)?),
            last_instance: InstanceToken(c.token("last_instance", self.last_instance)?),
        })
    }
}

#[derive(Deserialize)]
pub(crate) struct RawInstance {
    instance_token: RawToken,
    agent_token: RawToken,
    frame_token: RawToken,
    coords: [f64; 2],
    heading: f64,
    speed: f64,
    acceleration: [f64; 2],
    mode: String,
    prev: RawToken,
    next: RawToken,
}

impl RawInstance {
    pub(crate) fn validate(self, key: RawToken, path: &Path) -> Result<Instance> {
        let c = Check {
            path,
            record: key.display(),
        };
        Ok(Instance {
            token: InstanceToken(c.own_token("instance_token", &key, self.instance_token)?),
            agent: AgentToken(c.token("agent_token", self.agent_token)?),
            frame: FrameToken(c.token("frame_token", self.frame_token)?),
            coords_m: c.point("coords", self.coords)?,
            heading_rad: c.finite("heading", self.heading)?,
            speed_mps: c.non_negative("speed", self.speed)?,
            acceleration: Acceleration {
                lateral_mps2: c.finite("acceleration", self.acceleration[0])?,
                tangential_mps2: c.finite("acceleration", self.acceleration[1])?,
            },
            mode: self.mode,
            prev: c.link("prev", self.prev)?.map(InstanceToken),
            next: c.link("next", self.next)?.map(InstanceToken),
        })
    }
}

#[derive(Deserialize)]
pub(crate) struct RawObstacle {
    obstacle_token: RawToken,
    scene_token: RawToken,
    #[serde(rename = "type")]
    obstacle_type: String,
    size: [f64; 2],
    coords: [f64; 2],
    heading: f64,
}

impl RawObstacle {
    pub(crate) fn validate(self, key: RawToken, path: &Path) -> Result<Obstacle> {
        let c = Check {
            path,
            record: key.display(),
        };
        Ok(Obstacle {
            token: ObstacleToken(c.own_token("obstacle_token", &key, self.obstacle_token)?),
            scene: SceneToken(c.token("scene_token", self.scene_token)?),
            obstacle_type: AgentType::parse(&self.obstacle_type),
            size: c.size(self.size)?,
            coords_m: c.point("coords", self.coords)?,
            heading_rad: c.finite("heading", self.heading)?,
        })
    }
}
