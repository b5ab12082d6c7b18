//! Turning simulated tracks into DLP records (official tokens, 25 fps, rounded like DataFromSky) and statistics.

use dlp_data::paths::ScenePaths;
use dlp_data::sidecar::{Parking, SynthSidecar, SIDECAR_FORMAT};
use dlp_data::token::{AgentToken, InstanceToken, TokenScheme};
use dlp_data::types::{Acceleration, Agent, Frame, Instance, Obstacle, SceneRecord, Size};
use dlp_data::{Scene, SceneParts};
use glam::DVec2;
use serde::Serialize;

use crate::maneuver::ParkStyle;
use crate::rng::{hash_normal, mix};
use crate::sim::{SimOutput, DT_S};
use crate::Result;

/// A track moves when its speed exceeds this somewhere (the toolkit's agent/obstacle split), m/s.
pub const MOVING_THRESHOLD_MPS: f64 = 0.02;

/// Figures of one generated scene.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneStats {
    /// Scene name (`SYN_0001`).
    pub name: String,
    /// Number of frames.
    pub frames: usize,
    /// Moving tracks (agents).
    pub agents: usize,
    /// Agent instances.
    pub instances: usize,
    /// Static tracks (obstacles).
    pub obstacles: usize,
    /// Vehicles that completed a parking maneuver.
    pub parked: usize,
    /// Vehicles that left their spot.
    pub left: usize,
    /// Vehicles parked nose-in.
    pub nose_in: usize,
    /// Vehicles parked reverse-in.
    pub reverse_in: usize,
    /// Mean speed over the instances of moving vehicles that are moving, m/s.
    pub mean_speed_mps: f64,
    /// 95th percentile of the same speeds, m/s.
    pub p95_speed_mps: f64,
    /// Parked vehicles that passed at least one free spot before choosing theirs.
    pub passed_free_spot: usize,
    /// Times a driver dropped a target spot because someone else took it.
    pub mind_changes: usize,
    /// The longest time any moving vehicle stood still while driving or maneuvering, s.
    pub longest_wait_s: f64,
    /// Where that vehicle stood (box centre, lot frame, m).
    pub longest_wait_at_m: [f64; 2],
}

/// A vehicle parked when the scene ends: its agent token and spot.
#[derive(Debug, Clone, PartialEq)]
pub struct ParkedAtEnd {
    /// The agent.
    pub agent: AgentToken,
    /// The spot id in the lot.
    pub spot_id: u32,
    /// How it parked.
    pub style: ParkStyle,
}

/// One generated scene.
#[derive(Debug)]
pub struct SynthScene {
    /// The validated scene.
    pub scene: Scene,
    /// Its figures.
    pub stats: SceneStats,
    /// The vehicles parked in a spot at the end (by parking during the scene).
    pub parked_at_end: Vec<ParkedAtEnd>,
    /// What the DLP files do not say: when each vehicle that parked committed to its spot and began the manoeuvre
    /// (written beside the scene by [`SynthScene::save`]).
    pub sidecar: SynthSidecar,
}

impl SynthScene {
    /// Writes the scene's five DLP files at `prefix` and its sidecar `<prefix>_synth.json`
    /// ([`dlp_data::sidecar`]); returns the DLP files' paths.
    pub fn save(&self, prefix: impl AsRef<std::path::Path>) -> dlp_data::Result<ScenePaths> {
        let paths = self.scene.save_json(prefix.as_ref())?;
        self.sidecar.save(prefix.as_ref())?;
        Ok(paths)
    }
}

fn round_to(v: f64, step: f64) -> f64 {
    (v / step).round() * step
}

/// `"2020-MM-DD HH:MM:SS"` derived from the seed and scene index.
pub(crate) fn timestamp_for(seed: u64, index: u64) -> String {
    let h = mix(seed, index, 0x7157);
    let mut day = (h % 366) as u32;
    let hour = 8 + ((h >> 12) % 10) as u32;
    let minute = ((h >> 20) % 60) as u32;
    let second = ((h >> 28) % 60) as u32;
    let months = [31, 29, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31];
    let mut month = 1;
    for m in months {
        if day < m {
            break;
        }
        day -= m;
        month += 1;
    }
    format!("2020-{month:02}-{:02} {hour:02}:{minute:02}:{second:02}", day + 1)
}

/// The annotation-like position noise ([`crate::SynthConfig::position_noise_tau_s`] describes the process).
#[derive(Debug, Clone, Copy)]
pub(crate) struct PositionNoise {
    /// Stationary standard deviation per axis, m.
    pub(crate) sigma_m: f64,
    /// Correlation time, s (0: white).
    pub(crate) tau_s: f64,
    /// Seed of the per-vehicle draws.
    pub(crate) seed: u64,
}

impl PositionNoise {
    /// The noise of vehicle `id` at each of the frames `k0 .. k0 + n`, `[x, y]` in m: each axis an
    /// Ornstein–Uhlenbeck process started from its stationary distribution at the track's first frame.
    fn track(&self, id: u64, k0: usize, n: usize) -> Vec<[f64; 2]> {
        let a = if self.tau_s > 0.0 {
            (-DT_S / self.tau_s).exp()
        } else {
            0.0
        };
        let innovation = self.sigma_m * (1.0 - a * a).sqrt();
        let mut state = [0.0f64; 2];
        (0..n)
            .map(|i| {
                let k = (k0 + i) as u64;
                for (axis, s) in state.iter_mut().enumerate() {
                    let w = hash_normal(self.seed, id, 2 * k + axis as u64);
                    *s = if i == 0 {
                        self.sigma_m * w
                    } else {
                        a * *s + innovation * w
                    };
                }
                state
            })
            .collect()
    }
}

pub(crate) fn build(out: SimOutput, name: &str, timestamp: &str, noise: PositionNoise) -> Result<SynthScene> {
    let scheme = TokenScheme::new(name, timestamp);
    let scene_token = scheme.scene();
    let mut agents = Vec::new();
    let mut obstacles: Vec<(u64, Obstacle)> = Vec::new();
    let mut per_frame: Vec<Vec<(u64, InstanceToken)>> = vec![Vec::new(); out.frames];
    let mut instances = Vec::new();
    let mut speeds = Vec::new();
    let mut stats_parked = 0;
    let mut left = 0;
    let (mut nose_in, mut reverse_in, mut passed, mut mind) = (0, 0, 0, 0);
    let mut parked_at_end = Vec::new();
    let mut parkings = Vec::new();
    let mut longest_wait = 0.0f64;
    let mut longest_wait_at = glam::DVec2::ZERO;
    let size_of = |b: &crate::vehicle::Body| Size {
        length_m: b.length,
        width_m: b.width,
    };
    for s in &out.statics {
        obstacles.push((
            s.id,
            Obstacle {
                token: scheme.obstacle(s.id),
                scene: scene_token,
                obstacle_type: s.body.kind.clone(),
                size: size_of(&s.body),
                coords_m: DVec2::new(round_to(s.obb.center_m.x, 0.01), round_to(s.obb.center_m.y, 0.01)),
                heading_rad: round_to(s.heading, 1e-4),
            },
        ));
    }
    let mut vehicles: Vec<&crate::sim::Vehicle> = out.vehicles.iter().filter(|v| !v.track.is_empty()).collect();
    vehicles.sort_by_key(|v| v.id);
    for v in vehicles {
        let moving = v.track.iter().any(|s| s.speed > MOVING_THRESHOLD_MPS);
        if !moving && v.first_frame > 0 {
            // An arrival that never got going (it stood at the gate until the end): not yet in the lot. As a
            // static track it would become an obstacle present from the first frame, on top of earlier traffic.
            continue;
        }
        if !moving {
            let s0 = v.track[0];
            obstacles.push((
                v.id,
                Obstacle {
                    token: scheme.obstacle(v.id),
                    scene: scene_token,
                    obstacle_type: v.body.kind.clone(),
                    size: size_of(&v.body),
                    coords_m: DVec2::new(round_to(s0.center.x, 0.01), round_to(s0.center.y, 0.01)),
                    heading_rad: round_to(s0.heading, 1e-4),
                },
            ));
            continue;
        }
        let o = &v.outcome;
        if o.parked {
            stats_parked += 1;
            match o.style {
                Some(ParkStyle::NoseIn) => nose_in += 1,
                Some(ParkStyle::ReverseIn) => reverse_in += 1,
                None => {}
            }
            if o.passed_free {
                passed += 1;
            }
        }
        if o.left {
            left += 1;
        }
        mind += o.mind_changes as usize;
        if o.longest_wait_s > longest_wait {
            longest_wait = o.longest_wait_s;
            longest_wait_at = o.longest_wait_at;
        }
        let token = scheme.agent(v.id);
        let n = v.track.len();
        let k0 = v.first_frame;
        let toks: Vec<InstanceToken> = (0..n).map(|i| scheme.instance((k0 + i) as u64, v.id)).collect();
        let track_noise = noise.track(v.id, k0, n);
        for (i, s) in v.track.iter().enumerate() {
            let k = k0 + i;
            let [nx, ny] = track_noise[i];
            if s.speed > MOVING_THRESHOLD_MPS {
                speeds.push(s.speed);
            }
            per_frame[k].push((v.id, toks[i]));
            instances.push(Instance {
                token: toks[i],
                agent: token,
                frame: scheme.frame(k as u64),
                coords_m: DVec2::new(round_to(s.center.x + nx, 0.01), round_to(s.center.y + ny, 0.01)),
                heading_rad: round_to(s.heading, 1e-4),
                speed_mps: round_to(s.speed, 0.01),
                acceleration: Acceleration {
                    lateral_mps2: round_to(s.accel_lat, 1e-4),
                    tangential_mps2: round_to(s.accel_tan, 1e-4),
                },
                mode: String::new(),
                prev: (i > 0).then(|| toks[i - 1]),
                next: (i + 1 < n).then(|| toks[i + 1]),
            });
        }
        if let (true, Some(spot_id), Some(timing)) = (o.parked, o.spot, o.park_timing) {
            let frame_of = |t: f64| (t / DT_S).round().max(0.0) as usize;
            parkings.push(Parking {
                agent_token: token,
                spot_id,
                committed_frame: frame_of(timing.committed_s),
                maneuver_frame: frame_of(timing.maneuver_s),
            });
        }
        if o.parked && o.in_spot {
            if let (Some(spot_id), Some(style)) = (o.spot, o.style) {
                parked_at_end.push(ParkedAtEnd {
                    agent: token,
                    spot_id,
                    style,
                });
            }
        }
        agents.push(Agent {
            token,
            scene: scene_token,
            agent_type: v.body.kind.clone(),
            size: size_of(&v.body),
            first_instance: toks[0],
            last_instance: toks[n - 1],
        });
    }
    obstacles.sort_by_key(|(id, _)| *id);
    let obstacles: Vec<Obstacle> = obstacles.into_iter().map(|(_, o)| o).collect();
    let frames: Vec<Frame> = (0..out.frames)
        .map(|k| {
            let mut list = std::mem::take(&mut per_frame[k]);
            list.sort_by_key(|(id, _)| *id);
            Frame {
                token: scheme.frame(k as u64),
                scene: scene_token,
                timestamp_s: round_to(k as f64 * DT_S, 0.01),
                prev: (k > 0).then(|| scheme.frame(k as u64 - 1)),
                next: (k + 1 < out.frames).then(|| scheme.frame(k as u64 + 1)),
                instances: list.into_iter().map(|(_, t)| t).collect(),
            }
        })
        .collect();
    speeds.sort_by(f64::total_cmp);
    let mean = if speeds.is_empty() {
        0.0
    } else {
        speeds.iter().sum::<f64>() / speeds.len() as f64
    };
    let p95 = speeds
        .get(((speeds.len() as f64 * 0.95) as usize).min(speeds.len().saturating_sub(1)))
        .copied()
        .unwrap_or(0.0);
    let record = SceneRecord {
        token: scene_token,
        filename: name.to_owned(),
        timestamp: timestamp.to_owned(),
        first_frame: scheme.frame(0),
        last_frame: scheme.frame(out.frames as u64 - 1),
        agents: agents.iter().map(|a| a.token).collect(),
        obstacles: obstacles.iter().map(|o| o.token).collect(),
    };
    let stats = SceneStats {
        name: name.to_owned(),
        frames: frames.len(),
        agents: agents.len(),
        instances: instances.len(),
        obstacles: obstacles.len(),
        parked: stats_parked,
        left,
        nose_in,
        reverse_in,
        mean_speed_mps: round_to(mean, 1e-3),
        p95_speed_mps: round_to(p95, 1e-3),
        passed_free_spot: passed,
        mind_changes: mind,
        longest_wait_s: round_to(longest_wait, 0.01),
        longest_wait_at_m: [round_to(longest_wait_at.x, 0.01), round_to(longest_wait_at.y, 0.01)],
    };
    let parts = SceneParts {
        record,
        frames,
        agents,
        instances,
        obstacles,
    };
    let scene = Scene::from_parts(parts, ScenePaths::from_prefix(format!("<synthetic>/{name}")))?;
    Ok(SynthScene {
        scene,
        stats,
        parked_at_end,
        sidecar: SynthSidecar {
            format: SIDECAR_FORMAT,
            parkings,
        },
    })
}
