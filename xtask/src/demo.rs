//! `cargo xtask demo`: the main job on embedded defaults. Until the models land it loads the bundled fixture scene
//! with the bundled DLP lot and prints what the toolkit sees: the scene summary, every agent's track and modes,
//! and a lane-graph route from the entrance to the spot nearest each parked agent.

use anyhow::Context;
use dlp_data::lot::Lot;
use dlp_data::{Scene, STATIC_THRESHOLD_MPS};

use crate::inspect::scene_report;
use crate::workspace_root;

/// The bundled fixture scene the demo reads.
const DEMO_SCENE: &str = "fixtures/scenes/FIX_0001";

pub(crate) fn run() -> anyhow::Result<()> {
    let prefix = workspace_root().join(DEMO_SCENE);
    let scene = Scene::load_json(&prefix).with_context(|| format!("loading {}", prefix.display()))?;
    let lot = Lot::dlp();
    println!("lot: {} spots, {} waypoints", lot.spots().len(), lot.waypoints().len());
    println!(
        "scene {}:\n{}",
        prefix.display(),
        serde_json::to_string_pretty(&scene_report(&scene, &lot)?)?
    );
    let area = lot.entrance_area();
    let entrance = (area.min_m + area.max_m) / 2.0;
    for agent in scene.agents() {
        let modes = scene.agent_modes(agent.token, &lot, STATIC_THRESHOLD_MPS)?;
        let chain = scene.agent_instances(agent.token)?;
        let (Some(first), Some(last)) = (chain.first(), chain.last()) else {
            continue;
        };
        let mut runs: Vec<(&str, usize)> = Vec::new();
        for (_, m) in &modes {
            match runs.last_mut() {
                Some((name, n)) if *name == m.as_str() => *n += 1,
                _ => runs.push((m.as_str(), 1)),
            }
        }
        let runs: Vec<String> = runs.iter().map(|(m, n)| format!("{m}×{n}")).collect();
        println!(
            "agent {} {:<15} frames {:>3}..{:<3} ({:6.2},{:6.2}) -> ({:6.2},{:6.2})  modes {}",
            &agent.token.to_string()[..8],
            agent.agent_type.as_str(),
            scene.frame_index(first.frame)?,
            scene.frame_index(last.frame)?,
            first.coords_m.x,
            first.coords_m.y,
            last.coords_m.x,
            last.coords_m.y,
            runs.join(" "),
        );
        if let Some(spot) = lot.spots().iter().find(|s| s.contains(last.coords_m)) {
            if let Some(route) = lot.lane_graph().route(entrance, spot.center()) {
                println!(
                    "    ends in spot {} ({}); lane route from the entrance: {} waypoints, {:.1} m",
                    spot.id,
                    spot.area,
                    route.nodes.len(),
                    route.length_m
                );
            }
        }
    }
    Ok(())
}
