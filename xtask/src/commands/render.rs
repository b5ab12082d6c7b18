//! `cargo xtask render <PREFIX> --frame K [--agent TOKEN] [--preset P] [--candidates] [--raw]
//! [--tail-steps N --tail-stride S] [--base-map FILE] [--compat] --out FILE.png`.

use std::path::PathBuf;

use anyhow::{bail, Context};
use dlp_data::token::AgentToken;
use dlp_data::Scene;
use raster::{BaseMap, RasterConfig, RenderMode, Renderer};

/// Arguments of `render`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Scene prefix: the path of the five files without `_scene.json` etc.
    prefix: PathBuf,
    /// Frame index (0-based).
    #[arg(long)]
    frame: usize,
    /// Render the crop of this agent (its instance at the frame) instead of the global frame.
    #[arg(long)]
    agent: Option<String>,
    /// Configuration preset: intent, paper, trajectory or toolkit.
    #[arg(long, default_value = "intent")]
    preset: String,
    /// Paint every intent-candidate spot purple (needs --agent) and print the candidates as JSON.
    #[arg(long)]
    candidates: bool,
    /// Write the array orientation the toolkit returns (rows y-up) instead of the north-up display.
    #[arg(long)]
    raw: bool,
    /// Override the preset's tail steps.
    #[arg(long)]
    tail_steps: Option<usize>,
    /// Override the preset's tail stride (frames).
    #[arg(long)]
    tail_stride: Option<usize>,
    /// An official-style base map PNG for the drivable layer.
    #[arg(long)]
    base_map: Option<PathBuf>,
    /// Toolkit-compatible rendering (truncated centre, Pillow rotation) instead of the fast ego-frame renderer.
    #[arg(long)]
    compat: bool,
    /// Lot file in the `parking_map.yml` format (default: the bundled DLP lot).
    #[arg(long)]
    lot: Option<PathBuf>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let scene = Scene::load_json(&args.prefix).with_context(|| format!("loading {}", args.prefix.display()))?;
    let lot = crate::load_lot(args.lot.as_deref())?;
    let Some(mut cfg) = RasterConfig::preset(&args.preset) else {
        bail!(
            "unknown preset {:?}; known: {}",
            args.preset,
            RasterConfig::PRESETS.join(", ")
        );
    };
    if let Some(n) = args.tail_steps {
        cfg.tail_steps = n;
    }
    if let Some(s) = args.tail_stride {
        cfg.tail_stride = s;
    }
    if args.compat {
        cfg.mode = RenderMode::Compat;
    }
    let base_map = match &args.base_map {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
            Some(BaseMap::from_png(&bytes).with_context(|| format!("decoding {}", p.display()))?)
        }
        None => None,
    };
    let mut renderer = Renderer::new(&lot, cfg)?;
    if let Some(bm) = &base_map {
        renderer = renderer.with_base_map(bm);
    }
    let frame = scene.frame_by_index(args.frame).with_context(|| {
        format!(
            "frame {} is past the scene's {} frames",
            args.frame,
            scene.frame_count()
        )
    })?;
    let img = match &args.agent {
        None => {
            if args.candidates {
                bail!("--candidates needs --agent");
            }
            renderer.global_frame(&scene, frame.token)?
        }
        Some(tok) => {
            let agent: AgentToken = tok.parse().with_context(|| format!("agent token {tok:?}"))?;
            let inst = frame
                .instances
                .iter()
                .copied()
                .find(|&i| scene.instance(i).is_ok_and(|i| i.agent == agent))
                .with_context(|| format!("agent {agent} has no instance in frame {}", args.frame))?;
            let mut crop = renderer.crop(&scene, inst)?;
            if args.candidates {
                let cands = renderer.intent_candidates(&scene, inst)?;
                for s in &cands.spots {
                    crop = renderer.paint_spot(&crop, s.spot_id)?;
                }
                println!("{}", serde_json::to_string_pretty(&cands)?);
            }
            crop
        }
    };
    let img = if args.raw { img } else { img.to_display() };
    let png = img.to_png()?;
    crate::write_file(&args.out, &png)?;
    eprintln!("wrote {} ({}x{})", args.out.display(), img.width(), img.height());
    Ok(())
}
