//! `cargo xtask demo`: the main job on embedded defaults. Until the models land it loads the bundled fixture scene
//! with the bundled DLP lot and prints what the toolkit sees: the scene summary, every agent's track and modes,
//! and a lane-graph route from the entrance to the spot nearest each parked agent; and it renders the semantic
//! bird's-eye frame and the parking car's intent crop with its candidate spots to `target/demo/`.

use anyhow::Context;
use dlp_data::lot::Lot;
use dlp_data::{Scene, STATIC_THRESHOLD_MPS};
use raster::{RasterConfig, Renderer};

use crate::inspect::scene_report;
use crate::workspace_root;

/// The bundled fixture scene the demo reads.
const DEMO_SCENE: &str = "fixtures/scenes/FIX_0001";
/// The frame the demo renders.
const DEMO_FRAME: usize = 50;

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
    render(&scene, &lot)
}

/// Writes the global semantic frame and, for the first car incoming at that frame, its intent crop with the
/// candidate spots painted, to `target/demo/`.
fn render(scene: &Scene, lot: &dlp_data::Lot) -> anyhow::Result<()> {
    let out = workspace_root().join("target/demo");
    let frame = scene
        .frame_by_index(DEMO_FRAME)
        .context("the demo scene is shorter than the demo frame")?;
    let global = Renderer::new(lot, RasterConfig::paper())?
        .global_frame(scene, frame.token)?
        .to_display();
    let global_path = out.join(format!("frame_{DEMO_FRAME:03}.png"));
    crate::fsio::write_atomic(&global_path, &global.to_png()?)?;
    println!("wrote {}", global_path.display());
    let renderer = Renderer::new(lot, RasterConfig::intent())?;
    let incoming = frame.instances.iter().copied().find(|&i| {
        scene
            .instance(i)
            .and_then(|inst| scene.agent(inst.agent))
            .is_ok_and(|a| a.agent_type.is_vehicle())
            && scene
                .inst_mode(i, lot, STATIC_THRESHOLD_MPS)
                .is_ok_and(|m| m == dlp_data::mode::InstanceMode::Incoming)
    });
    if let Some(inst) = incoming {
        let mut crop = renderer.crop(scene, inst)?;
        let cands = renderer.intent_candidates(scene, inst)?;
        for c in &cands.spots {
            crop = renderer.paint_spot(&crop, c.spot_id)?;
        }
        let path = out.join(format!("crop_{DEMO_FRAME:03}_candidates.png"));
        crate::fsio::write_atomic(&path, &crop.to_display().to_png()?)?;
        println!(
            "wrote {} ({} candidate spots, {} lane exits in view)",
            path.display(),
            cands.spots.len(),
            cands.lanes.len()
        );
    }
    Ok(())
}
