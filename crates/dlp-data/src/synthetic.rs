//! Large, structurally valid scenes for benchmarks and tests: agents drifting on random walks, with the official
//! token scheme and realistic record sizes. No behavioural realism (that is the simulator's job); the point is
//! the size and shape of the files.

use glam::DVec2;

use crate::paths::ScenePaths;
use crate::scene::{Scene, SceneParts};
use crate::token::TokenScheme;
use crate::types::{Acceleration, Agent, AgentType, Frame, Instance, Obstacle, SceneRecord, Size};
use crate::{Result, FRAME_PERIOD_S};

fn round_to(v: f64, step: f64) -> f64 {
    (v / step).round() * step
}

/// A scene of `frames` frames at 25 Hz ([`FRAME_PERIOD_S`] apart) with `agents` agents, each present for a random contiguous part of the
/// scene, plus `obstacles` static cars; deterministic in `seed`.
pub fn random_walk_scene(name: &str, frames: usize, agents: usize, obstacles: usize, seed: u64) -> Result<Scene> {
    let scheme = TokenScheme::new(name, "2026-01-01 00:00:00");
    let mut rng = seeded::SplitMix64::new(seed);
    let frame_count = frames.max(1);
    let mut per_frame: Vec<Vec<crate::token::InstanceToken>> = vec![Vec::new(); frame_count];
    let mut agent_recs = Vec::with_capacity(agents);
    let mut instances = Vec::new();
    for id in 1..=agents as u64 {
        let len = 2 + (rng.unit_f64() * (frame_count.saturating_sub(2)) as f64) as usize;
        let len = len.min(frame_count);
        let start = (rng.unit_f64() * (frame_count - len + 1) as f64) as usize;
        let mut p = DVec2::new(5.0 + rng.unit_f64() * 130.0, 5.0 + rng.unit_f64() * 70.0);
        let mut heading = (rng.unit_f64() * 2.0 - 1.0) * std::f64::consts::PI;
        let speed = 0.5 + rng.unit_f64() * 4.0;
        let tok = scheme.agent(id);
        for (k, frame_list) in per_frame.iter_mut().enumerate().skip(start).take(len) {
            heading += (rng.unit_f64() - 0.5) * 0.05;
            p += DVec2::from_angle(heading) * speed * FRAME_PERIOD_S;
            let it = scheme.instance(k as u64, id);
            frame_list.push(it);
            instances.push(Instance {
                token: it,
                agent: tok,
                frame: scheme.frame(k as u64),
                coords_m: DVec2::new(round_to(p.x, 0.01), round_to(p.y, 0.01)),
                heading_rad: round_to(heading, 1e-4),
                speed_mps: round_to(speed, 0.01),
                acceleration: Acceleration {
                    lateral_mps2: round_to(rng.unit_f64() - 0.5, 1e-4),
                    tangential_mps2: round_to(rng.unit_f64() - 0.5, 1e-4),
                },
                mode: String::new(),
                prev: (k > start).then(|| scheme.instance(k as u64 - 1, id)),
                next: (k + 1 < start + len).then(|| scheme.instance(k as u64 + 1, id)),
            });
        }
        agent_recs.push(Agent {
            token: tok,
            scene: scheme.scene(),
            agent_type: AgentType::Car,
            size: Size {
                length_m: 4.7048,
                width_m: 1.8778,
            },
            first_instance: scheme.instance(start as u64, id),
            last_instance: scheme.instance((start + len - 1) as u64, id),
        });
    }
    let frame_recs: Vec<Frame> = (0..frame_count)
        .map(|k| Frame {
            token: scheme.frame(k as u64),
            scene: scheme.scene(),
            timestamp_s: round_to(k as f64 * FRAME_PERIOD_S, 0.01),
            prev: (k > 0).then(|| scheme.frame(k as u64 - 1)),
            next: (k + 1 < frame_count).then(|| scheme.frame(k as u64 + 1)),
            instances: std::mem::take(&mut per_frame[k]),
        })
        .collect();
    let obstacle_recs: Vec<Obstacle> = (0..obstacles as u64)
        .map(|i| Obstacle {
            token: scheme.obstacle(agents as u64 + 1 + i),
            scene: scheme.scene(),
            obstacle_type: AgentType::Car,
            size: Size {
                length_m: 4.5,
                width_m: 1.8,
            },
            coords_m: DVec2::new(
                round_to(rng.unit_f64() * 140.0, 0.01),
                round_to(rng.unit_f64() * 80.0, 0.01),
            ),
            heading_rad: round_to(rng.unit_f64() * 3.0, 1e-4),
        })
        .collect();
    let record = SceneRecord {
        token: scheme.scene(),
        filename: name.to_owned(),
        timestamp: "2026-01-01 00:00:00".to_owned(),
        first_frame: scheme.frame(0),
        last_frame: scheme.frame(frame_count as u64 - 1),
        agents: agent_recs.iter().map(|a| a.token).collect(),
        obstacles: obstacle_recs.iter().map(|o| o.token).collect(),
    };
    let parts = SceneParts {
        record,
        frames: frame_recs,
        agents: agent_recs,
        instances,
        obstacles: obstacle_recs,
    };
    Scene::from_parts(parts, ScenePaths::from_prefix(format!("<synthetic>/{name}")))
}

#[cfg(test)]
mod tests {
    #[test]
    fn deterministic_and_valid() {
        let a = super::random_walk_scene("SYN", 50, 10, 3, 7).expect("valid");
        let b = super::random_walk_scene("SYN", 50, 10, 3, 7).expect("valid");
        assert_eq!(a.parts(), b.parts());
        assert_eq!(a.frame_count(), 50);
        assert_eq!(a.agents().len(), 10);
        let total: usize = a.frames().map(|f| f.instances.len()).sum();
        assert_eq!(total, a.instances().len());
        let c = super::random_walk_scene("SYN", 50, 10, 3, 8).expect("valid");
        assert_ne!(a.parts(), c.parts());
    }
}
