//! The simulator's sidecar, `<PREFIX>_synth.json`: what a generated scene knows beyond its DLP files, namely for
//! each vehicle that parked, the spot it parked in, the frame it last chose that spot (its commitment) and the
//! frame its parking manoeuvre began. It is not a DLP file: DLP readers (this crate's included) ignore it, and real
//! scenes have none. Evaluations use it to split their figures by decision phase ([`Phase`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::token::AgentToken;
use crate::{Error, Result};

/// The sidecar's file suffix after the scene prefix.
pub const SIDECAR_SUFFIX: &str = "_synth.json";

/// The format version this crate writes and reads.
pub const SIDECAR_FORMAT: u32 = 1;

/// The largest sidecar read, in bytes (a 10-minute scene's is about 10 KB).
pub const MAX_SIDECAR_BYTES: u64 = 16 << 20;

/// One vehicle that parked during the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Parking {
    /// The vehicle's agent.
    pub agent_token: AgentToken,
    /// The spot it parked in (the lot's 1-based id).
    pub spot_id: u32,
    /// The frame (0-based index in the frame chain) at which it last chose that spot.
    pub committed_frame: usize,
    /// The frame at which its parking manoeuvre into the spot began (>= `committed_frame`).
    pub maneuver_frame: usize,
}

/// The contents of `<PREFIX>_synth.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthSidecar {
    /// [`SIDECAR_FORMAT`].
    pub format: u32,
    /// Every vehicle that parked, in agent order.
    pub parkings: Vec<Parking>,
}

/// Where a vehicle stands in its decision at a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Before it chose the spot it parks in, or it never parks.
    Undecided,
    /// From that choice to the start of its parking manoeuvre.
    Committed,
    /// From the start of the manoeuvre on.
    Manoeuvring,
}

impl Phase {
    /// Every phase, in time order.
    pub const ALL: [Phase; 3] = [Phase::Undecided, Phase::Committed, Phase::Manoeuvring];

    /// The phase's name, as in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Undecided => "undecided",
            Phase::Committed => "committed",
            Phase::Manoeuvring => "manoeuvring",
        }
    }
}

impl SynthSidecar {
    /// The sidecar path of a scene prefix (`data/SYN_0001` → `data/SYN_0001_synth.json`).
    pub fn path_of(prefix: &Path) -> PathBuf {
        let mut name = prefix.file_name().map(|n| n.to_os_string()).unwrap_or_default();
        name.push(SIDECAR_SUFFIX);
        prefix.with_file_name(name)
    }

    /// Reads the sidecar of `prefix`: `None` when there is none (a real scene), an error naming the file and
    /// field when it is malformed, of another format, over [`MAX_SIDECAR_BYTES`] or inconsistent (a manoeuvre
    /// before its commitment).
    pub fn load(prefix: &Path) -> Result<Option<SynthSidecar>> {
        let path = SynthSidecar::path_of(prefix);
        let len = match std::fs::metadata(&path) {
            Ok(m) => m.len(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Error::io(e, &path)),
        };
        let invalid = |token: String, field: &str, reason: String| Error::InvalidField {
            token,
            field: field.to_string(),
            reason,
            path: path.clone(),
        };
        if len > MAX_SIDECAR_BYTES {
            return Err(invalid(
                "(file)".into(),
                "(size)",
                format!("{len} bytes, over MAX_SIDECAR_BYTES = {MAX_SIDECAR_BYTES}"),
            ));
        }
        let bytes = std::fs::read(&path).map_err(|e| Error::io(e, &path))?;
        let de = &mut serde_json::Deserializer::from_slice(&bytes);
        let sidecar: SynthSidecar = serde_path_to_error::deserialize(de).map_err(|e| Error::Json {
            at: e.path().to_string(),
            message: e.inner().to_string(),
            path: path.clone(),
        })?;
        if sidecar.format != SIDECAR_FORMAT {
            return Err(invalid(
                "(file)".into(),
                "format",
                format!("{} is not {SIDECAR_FORMAT}", sidecar.format),
            ));
        }
        if let Some((i, p)) = sidecar
            .parkings
            .iter()
            .enumerate()
            .find(|(_, p)| p.maneuver_frame < p.committed_frame)
        {
            return Err(invalid(
                p.agent_token.to_string(),
                &format!("parkings[{i}].maneuver_frame"),
                format!(
                    "the manoeuvre (frame {}) starts before the commitment (frame {})",
                    p.maneuver_frame, p.committed_frame
                ),
            ));
        }
        Ok(Some(sidecar))
    }

    /// Writes the sidecar of `prefix` atomically; returns its path.
    pub fn save(&self, prefix: &Path) -> Result<PathBuf> {
        let path = SynthSidecar::path_of(prefix);
        let json = serde_json::to_vec_pretty(self).map_err(|e| Error::io(std::io::Error::other(e), &path))?;
        crate::atomic::write_atomic(&path, |w| w.write_all(&json))?;
        Ok(path)
    }

    /// The phase of each parked agent by frame: a lookup built once per scene.
    pub fn phases(&self) -> PhaseLookup {
        PhaseLookup {
            by_agent: self.parkings.iter().map(|p| (p.agent_token, p.clone())).collect(),
        }
    }
}

/// [`SynthSidecar::phases`]: the phase of any agent at any frame.
#[derive(Debug, Clone, Default)]
pub struct PhaseLookup {
    by_agent: HashMap<AgentToken, Parking>,
}

impl PhaseLookup {
    /// The parking of `agent`, if it parks.
    pub fn parking(&self, agent: AgentToken) -> Option<&Parking> {
        self.by_agent.get(&agent)
    }

    /// The phase of `agent` at frame `frame_index`: [`Phase::Undecided`] for an agent that never parks.
    pub fn phase(&self, agent: AgentToken, frame_index: usize) -> Phase {
        match self.by_agent.get(&agent) {
            Some(p) if frame_index >= p.maneuver_frame => Phase::Manoeuvring,
            Some(p) if frame_index >= p.committed_frame => Phase::Committed,
            _ => Phase::Undecided,
        }
    }
}
