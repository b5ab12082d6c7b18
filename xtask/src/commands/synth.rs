//! `cargo xtask synth --out DIR [--scenes N] [--minutes M] [--seed S] [--lot FILE] [--audit] [--json]`.

use std::path::PathBuf;

use anyhow::Context;
use dlp_synth::{audit_scene, generate_scene, AuditLimits, SynthConfig};

/// Arguments of `synth`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Output folder; each scene writes `<NAME>_scene.json`, `_frames.json`, ... there.
    #[arg(long)]
    out: PathBuf,
    /// Number of scenes (named SYN_0001, SYN_0002, ...).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    scenes: u64,
    /// Simulated minutes per scene.
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Lot file in the `parking_map.yml` format (default: the bundled DLP lot).
    #[arg(long)]
    lot: Option<PathBuf>,
    /// Audit every scene's physical plausibility (overlaps on every frame, speed, acceleration, heading steps,
    /// pavement) against the acceptance-test bounds; the report is printed and, with `--json`, added per scene.
    #[arg(long)]
    audit: bool,
    /// Print the figures as one JSON object on the last line.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let lot = crate::load_lot(args.lot.as_deref())?;
    let cfg = SynthConfig {
        duration_s: args.minutes * 60.0,
        ..SynthConfig::with_seed(args.seed)
    };
    cfg.validate()?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut all = Vec::new();
    for index in 1..=args.scenes {
        let started = std::time::Instant::now();
        let out = generate_scene(&cfg, &lot, index).with_context(|| format!("simulating scene {index}"))?;
        let prefix = args.out.join(&out.stats.name);
        out.save(&prefix)
            .with_context(|| format!("writing {}", prefix.display()))?;
        let s = &out.stats;
        eprintln!(
            "{}: {} frames, {} agents, {} instances, {} obstacles; parked {} (nose-in {}, reverse-in {}), left {}, \
             passed a free spot {}; speed mean {:.2} m/s p95 {:.2} m/s; {:.1} s",
            s.name,
            s.frames,
            s.agents,
            s.instances,
            s.obstacles,
            s.parked,
            s.nose_in,
            s.reverse_in,
            s.left,
            s.passed_free_spot,
            s.mean_speed_mps,
            s.p95_speed_mps,
            started.elapsed().as_secs_f64()
        );
        let mut stats = serde_json::to_value(&out.stats)?;
        if args.audit {
            let limits = AuditLimits {
                frame_stride: 1,
                ..AuditLimits::default()
            };
            let report = audit_scene(&out.scene, &lot, &limits);
            eprintln!(
                "{}: audit {}: {} of {} frames with an overlap over {} m (vehicle pairs {}, vehicle-obstacle {}); \
                 speeding {}, hard acceleration {}, heading jumps {}, off pavement {}; median |finite-difference \
                 speed - speed field| {}",
                s.name,
                if report.is_clean() { "clean" } else { "FAILED" },
                report.frames_with_overlap,
                report.frames_checked,
                limits.overlap_m,
                report.vehicle_overlaps.count,
                report.obstacle_overlaps.count,
                report.speeding.count,
                report.hard_acceleration.count,
                report.heading_jumps.count,
                report.off_pavement.count,
                report
                    .median_fd_speed_error_mps
                    .map_or("n/a".into(), |e| format!("{e:.3} m/s")),
            );
            stats["audit"] = serde_json::to_value(&report)?;
        }
        all.push(stats);
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&serde_json::json!({ "seed": args.seed, "scenes": all }))?
        );
    }
    Ok(())
}
