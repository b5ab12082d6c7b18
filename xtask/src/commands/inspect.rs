//! `cargo xtask inspect <PREFIX> [--instance TOKEN] [--json]`.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context;
use dlp_data::lot::Lot;
use dlp_data::mode::InstanceMode;
use dlp_data::token::InstanceToken;
use dlp_data::{Scene, STATIC_THRESHOLD_MPS};
use serde_json::json;

/// Arguments of `inspect`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Scene prefix: the path of the five files without `_scene.json` etc.
    prefix: PathBuf,
    /// Report one instance instead of the scene.
    #[arg(long)]
    instance: Option<String>,
    /// Lot file in the `parking_map.yml` format (default: the bundled DLP lot).
    #[arg(long)]
    lot: Option<PathBuf>,
    /// Print the figures as one JSON object on the last line.
    #[arg(long)]
    json: bool,
    /// Steps of the past/future token lists (with `--instance`).
    #[arg(long, default_value_t = 5, requires = "instance")]
    steps: usize,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let scene = Scene::load_json(&args.prefix).with_context(|| format!("loading {}", args.prefix.display()))?;
    if let Some(note) = scene.dangling_summary() {
        eprintln!("{note}");
    }
    let lot = crate::load_lot(args.lot.as_deref())?;
    let out = match &args.instance {
        Some(tok) => instance_report(&scene, &lot, tok, args.steps)?,
        None => scene_report(&scene, &lot)?,
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    Ok(())
}

/// The scene summary: counts, duration, agent types and instance modes.
pub(crate) fn scene_report(scene: &Scene, lot: &Lot) -> anyhow::Result<serde_json::Value> {
    let mut types = BTreeMap::<String, usize>::new();
    let mut modes = BTreeMap::<&str, usize>::new();
    for agent in scene.agents() {
        *types.entry(agent.agent_type.to_string()).or_default() += 1;
        for (_, m) in scene.agent_modes(agent.token, lot, STATIC_THRESHOLD_MPS)? {
            *modes.entry(m.as_str()).or_default() += 1;
        }
    }
    let r = scene.record();
    let dangling: Vec<_> = scene
        .dangling()
        .iter()
        .map(|d| json!({"instance": d.instance.to_string(), "field": d.field, "target": d.target.to_string()}))
        .collect();
    Ok(json!({
        "scene_token": r.token.to_string(),
        "filename": r.filename,
        "frames": scene.frame_count(),
        "agents": scene.agents().len(),
        "instances": scene.instances().len(),
        "obstacles": scene.obstacles().len(),
        "duration_s": scene.duration_s(),
        "dangling_links": scene.dangling_links(),
        "dangling": dangling,
        "agent_types": types,
        "instance_modes": modes,
    }))
}

fn instance_report(scene: &Scene, lot: &Lot, token: &str, steps: usize) -> anyhow::Result<serde_json::Value> {
    let tok: InstanceToken = token.parse()?;
    let inst = scene.instance(tok)?;
    let mode: InstanceMode = scene.inst_mode(tok, lot, STATIC_THRESHOLD_MPS)?;
    let tokens = |v: Vec<&dlp_data::types::Instance>| v.iter().map(|i| i.token.to_string()).collect::<Vec<_>>();
    Ok(json!({
        "instance_token": tok.to_string(),
        "agent_token": inst.agent.to_string(),
        "frame_token": inst.frame.to_string(),
        "coords": [inst.coords_m.x, inst.coords_m.y],
        "heading": inst.heading_rad,
        "speed": inst.speed_mps,
        "mode": mode.as_str(),
        "signed_speed": scene.signed_speed(tok)?,
        "future_traj": scene.future_traj(tok, STATIC_THRESHOLD_MPS)?,
        "past": tokens(scene.agent_past(tok, steps)?),
        "future": tokens(scene.agent_future(tok, steps)?),
    }))
}
