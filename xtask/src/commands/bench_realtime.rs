//! `cargo xtask bench-realtime [--json]`: replays a busy generated scene through the [`RealtimePredictor`] at the
//! model's 0.4 s step and reports per-frame latency (p50 / p95 / max) and vehicles per frame.
//!
//! Models: the shipped weights by default (`fixtures/models/intent/`, `fixtures/models/trajectory-full/`), any run
//! folder with `--intent` / `--trajectory`, or freshly initialised presets with `--untrained` (timing only: the
//! cost of a prediction does not depend on the weights).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use intent::{IntentConfig, IntentModel, IntentPredictor};
use realtime::{RealtimeConfig, RealtimePredictor};
use trajectory::{MultimodalPredictor, TrajectoryConfig, TrajectoryModel};

use crate::workspace_root;

/// Arguments of `cargo xtask bench-realtime`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Intent run or model folder (default: the shipped weights).
    #[arg(long)]
    intent: Option<PathBuf>,
    /// Trajectory run or model folder (default: the shipped full model).
    #[arg(long)]
    trajectory: Option<PathBuf>,
    /// Use freshly initialised models of these presets, `INTENT,TRAJECTORY` (e.g. `cpu,small` or `paper,paper`),
    /// instead of trained weights: timing only.
    #[arg(long)]
    untrained: Option<String>,
    /// Minutes of generated traffic to replay (the first minute is warm-up traffic and is not timed).
    #[arg(long, default_value_t = 4.0)]
    minutes: f64,
    /// Arrivals per minute (the simulator's default is 5; busy is 12).
    #[arg(long, default_value_t = 12.0)]
    arrivals_per_min: f64,
    /// Scene seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Lot file of the replayed scene (default: the bundled DLP lot).
    #[arg(long, value_name = "FILE")]
    lot: Option<PathBuf>,
    /// Modes per vehicle.
    #[arg(long, default_value_t = 3)]
    modes: usize,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

fn fresh_intent(preset: &str) -> anyhow::Result<intent::IntentScorer> {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    let scorer = if intent::dense::DenseConfig::PRESETS.contains(&preset) {
        let model = intent::dense::DenseModel::new(&intent::dense::DenseConfig::preset(preset)?, vb)?;
        intent::DenseScorer {
            model,
            baseline: intent::train::BaselineSettings::default(),
            stride_frames: intent::dataset::SampleConfig::default().stride_frames,
        }
        .into()
    } else {
        IntentModel::new(&IntentConfig::preset(preset)?, vb)?.into()
    };
    training::init::init_uniform_fan_in(&vm, 1)?;
    Ok(scorer)
}

/// Traffic before this time is warm-up (the lot fills) and is not timed, s.
const WARMUP_S: f64 = 60.0;

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    if !(args.minutes.is_finite() && args.minutes * 60.0 > WARMUP_S + 1.0) {
        anyhow::bail!(
            "--minutes {} leaves no timed frames: the first {WARMUP_S} s are warm-up, so replay more than {:.2} minutes",
            args.minutes,
            (WARMUP_S + 1.0) / 60.0
        );
    }
    if let (Some(_), Some(p)) = (&args.untrained, args.intent.as_ref().or(args.trajectory.as_ref())) {
        anyhow::bail!(
            "--untrained uses fresh models: drop --intent/--trajectory ({}), or drop --untrained",
            p.display()
        );
    }
    let lot = crate::load_lot(args.lot.as_deref())?;
    let root = workspace_root();
    let (intent_model, traj_model, label) = match &args.untrained {
        Some(spec) => {
            let (ip, tp) = spec
                .split_once(',')
                .context("--untrained takes INTENT,TRAJECTORY presets")?;
            let tcfg = TrajectoryConfig::preset(tp)
                .with_context(|| format!("unknown trajectory preset {tp:?} ({:?})", TrajectoryConfig::PRESETS))?;
            let (_vm, tm) = TrajectoryModel::fresh(&tcfg)?;
            (
                fresh_intent(ip)?,
                tm,
                format!("untrained presets {ip} / {tp} (timing only)"),
            )
        }
        None => {
            let idir = args
                .intent
                .clone()
                .unwrap_or_else(|| root.join("fixtures/models/intent"));
            let tdir = args
                .trajectory
                .clone()
                .unwrap_or_else(|| root.join("fixtures/models/trajectory-full"));
            let im = intent::IntentScorer::load(&training::run_dir::RunDir::new(&idir))
                .with_context(|| format!("loading the intent model of {}", idir.display()))?;
            let tm = trajectory::train::TrainedModel::load(&tdir)?.model;
            (im, tm, format!("{} + {}", idir.display(), tdir.display()))
        }
    };
    let cfg = dlp_synth::SynthConfig {
        duration_s: args.minutes * 60.0,
        arrivals_per_min: args.arrivals_per_min,
        ..dlp_synth::SynthConfig::with_seed(args.seed)
    };
    let t = Instant::now();
    let scene = dlp_synth::generate_scene(&cfg, &lot, 1)?.scene;
    eprintln!(
        "generated {} frames, {} agents in {:.1} s",
        scene.frame_count(),
        scene.agents().len(),
        t.elapsed().as_secs_f64()
    );
    let stride = traj_model.config().stride_frames;
    let ip = IntentPredictor::new(intent_model, &lot)?;
    let mp = MultimodalPredictor::new(&traj_model, &lot)?;
    let mut rt = RealtimePredictor::new(
        &ip,
        &mp,
        RealtimeConfig {
            modes: args.modes,
            ..RealtimeConfig::default()
        },
    )?;
    let warmup_frames = (WARMUP_S / dlp_data::FRAME_PERIOD_S) as usize;
    let (mut lat, mut veh) = (Vec::new(), Vec::new());
    for idx in (0..scene.frame_count()).step_by(stride) {
        let frame = scene.frame_by_index(idx).context("frame index")?.token;
        let t = Instant::now();
        let out = rt.step(&scene, frame)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if idx >= warmup_frames {
            lat.push(ms);
            veh.push(out.agents.len());
        }
    }
    let s = metrics::LatencySummary::of(&lat, &veh);
    println!("models: {label}");
    println!(
        "{} frames at {:.1} s steps, {:.2} vehicles predicted per frame ({} modes): p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms",
        s.frames,
        stride as f64 * dlp_data::FRAME_PERIOD_S,
        s.vehicles_per_frame,
        args.modes,
        s.p50_ms,
        s.p95_ms,
        s.max_ms
    );
    if args.json {
        println!("{}", serde_json::to_string(&s)?);
    }
    Ok(())
}
