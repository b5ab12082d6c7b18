//! `cargo xtask eval-intent --data DIR [--run RUN_DIR] [--json]`: top-1..5 intent accuracy with 95% Wilson
//! intervals for the CNN and the physics (EKF) baseline on the test scenes of `DIR`: every scene the run neither
//! trained nor validated on. Writes `topk.csv`, a bar chart `topk.png` (like the paper's figure) and `groups.csv`
//! (one row per group: label, its distance and bearing, each model's rank of it) to `--out`.
//! With `--json` the last stdout line is `{"samples": N, "models": {"cnn": [A1..A5], "ekf": [A1..A5]}, ...}`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use dlp_data::Lot;
use plotters::prelude::*;
use raster::Renderer;

use crate::fsio::write_atomic;
use crate::runlog::{chart_png, draw_legend, PALETTE};
use crate::train_intent::{
    baseline_distances, load_run, load_scenes, mix, rank_groups_by_label, samples_of, subset, TopKByLabel,
};

/// Arguments of `eval-intent`.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct Args {
    /// Folder of DLP scenes.
    #[arg(long)]
    pub(crate) data: PathBuf,
    /// Run folder with config.json and model.safetensors (default: the shipped fixtures/models/intent).
    #[arg(long)]
    pub(crate) run: Option<PathBuf>,
    /// Where topk.csv and topk.png go (default: target/eval-intent under the workspace).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// At most this many test groups (a seeded subset).
    #[arg(long)]
    pub(crate) max_samples: Option<usize>,
    /// Print the figures as one JSON object on the last line.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let root = crate::workspace_root();
    let run_dir = args.run.clone().unwrap_or_else(|| root.join("fixtures/models/intent"));
    let out = args.out.clone().unwrap_or_else(|| root.join("target/eval-intent"));
    let v = evaluate(&args.data, &run_dir, &out, args.max_samples)?;
    let models = &v["models"];
    println!("intent top-k on {} test groups ({})", v["samples"], run_dir.display());
    for (name, key) in [("CNN", "cnn"), ("EKF", "ekf")] {
        let mut line = format!("  {name:<4}");
        for k in 0..5 {
            let a = models[key][k].as_f64().unwrap_or(f64::NAN);
            let lo = v["ci95"][key][k][0].as_f64().unwrap_or(f64::NAN);
            let hi = v["ci95"][key][k][1].as_f64().unwrap_or(f64::NAN);
            write!(line, "  top-{}: {a:.3} [{lo:.3}, {hi:.3}]", k + 1)?;
        }
        println!("{line}");
    }
    let spots = &v["spot_labelled"];
    let top = |m: &str, k: usize| spots[m][k].as_f64();
    match (top("cnn", 0), top("cnn", 2), top("ekf", 0), top("ekf", 2)) {
        (Some(c1), Some(c3), Some(e1), Some(e3)) => println!(
            "  spot-labelled groups ({}): CNN top-1 {c1:.3} top-3 {c3:.3}, EKF top-1 {e1:.3} top-3 {e3:.3}; \
             always-bypass top-1 {:.3}",
            spots["samples"],
            v["always_bypass_top1"].as_f64().unwrap_or(f64::NAN)
        ),
        _ => println!("  spot-labelled groups: none (every test group is labelled bypass)"),
    }
    println!(
        "wrote {} and {}",
        out.join("topk.csv").display(),
        out.join("topk.png").display()
    );
    if args.json {
        println!("{}", json_line(&v)?);
    }
    Ok(())
}

/// The `--json` line: `{"samples": N, "models": {"cnn": [...], "ekf": [...]}` first, in that order, then the
/// other keys.
pub(crate) fn json_line(v: &serde_json::Value) -> anyhow::Result<String> {
    let obj = v.as_object().context("evaluation figures are not an object")?;
    let mut line = format!(
        "{{\"samples\": {}, \"models\": {{\"cnn\": {}, \"ekf\": {}}}",
        v["samples"],
        serde_json::to_string(&v["models"]["cnn"])?,
        serde_json::to_string(&v["models"]["ekf"])?
    );
    for (k, x) in obj.iter().filter(|(k, _)| *k != "samples" && *k != "models") {
        write!(line, ", {}: {}", serde_json::to_string(k)?, serde_json::to_string(x)?)?;
    }
    line.push('}');
    Ok(line)
}

/// Evaluates `run_dir` on the test scenes of `data`; writes the CSV and PNG into `out`; returns the JSON figures.
pub(crate) fn evaluate(
    data: &Path,
    run_dir: &Path,
    out: &Path,
    max_samples: Option<usize>,
) -> anyhow::Result<serde_json::Value> {
    let (run, model) = load_run(run_dir)?;
    let scenes = load_scenes(data)?;
    let test: Vec<String> = scenes
        .iter()
        .map(|(n, _)| n.clone())
        .filter(|n| !run.split.train.contains(n) && !run.split.val.contains(n))
        .collect();
    if test.is_empty() {
        bail!(
            "{}: every scene was used for training or validation by {}",
            data.display(),
            run_dir.display()
        );
    }
    let lot = Lot::dlp();
    let renderer = Renderer::new(&lot, run.model.raster.clone())?;
    let samples = subset(
        samples_of(&scenes, &test, &renderer, &run.samples)?,
        max_samples,
        mix(run.train.seed, 0x7E57),
    );
    if samples.is_empty() {
        bail!("the test scenes {test:?} hold no samples");
    }
    let cnn = rank_groups_by_label(&model, &scenes, &renderer, &samples)?;
    let mut ekf = TopKByLabel::new();
    for s in &samples {
        let d = baseline_distances(&run.baseline, &scenes[s.scene].1, s, run.samples.stride_frames)?;
        ekf.push(&physics::softmax_probabilities(&d, run.baseline.temperature_m)?, s)?;
    }
    let (a_cnn, a_ekf) = (cnn.all.accuracies(), ekf.all.accuracies());
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut csv = String::from("model,k,successes,trials,value,ci95_lo,ci95_hi\n");
    for (name, acc) in [("cnn", &a_cnn), ("ekf", &a_ekf)] {
        for (k, p) in acc.iter().enumerate() {
            writeln!(
                csv,
                "{name},{},{},{},{},{},{}",
                k + 1,
                p.successes,
                p.trials,
                p.value,
                p.ci95_lo,
                p.ci95_hi
            )?;
        }
    }
    write_atomic(&out.join("topk.csv"), csv.as_bytes())?;
    write_atomic(
        &out.join("groups.csv"),
        groups_csv(&scenes, &samples, &cnn.ranks, &ekf.ranks)?.as_bytes(),
    )?;
    bar_chart(&out.join("topk.png"), &[("CNN", &a_cnn), ("EKF", &a_ekf)])?;
    let values = |a: &[metrics::Proportion]| a.iter().map(|p| p.value).collect::<Vec<_>>();
    let cis = |a: &[metrics::Proportion]| a.iter().map(|p| [p.ci95_lo, p.ci95_hi]).collect::<Vec<_>>();
    let bypass = samples.iter().filter(|s| s.is_bypass()).count();
    let mean_group = samples.iter().map(|s| s.group_size()).sum::<usize>() as f64 / samples.len() as f64;
    Ok(serde_json::json!({
        "samples": samples.len(),
        "models": {"cnn": values(&a_cnn), "ekf": values(&a_ekf)},
        "ci95": {"cnn": cis(&a_cnn), "ekf": cis(&a_ekf)},
        "ci_method": "Wilson score, 95%",
        // Top-1 of a predictor that always says "bypass": the floor any top-1 must be read against.
        "always_bypass_top1": bypass as f64 / samples.len() as f64,
        // The same top-k over the groups whose label is a spot: how well the free spot a driver takes is ranked.
        "spot_labelled": {
            "samples": samples.len() - bypass,
            "cnn": values(&cnn.spots.accuracies()),
            "ekf": values(&ekf.spots.accuracies()),
        },
        // The spot-labelled groups by the distance from the vehicle to the spot it takes: where the ranking fails.
        "spot_labelled_by_distance": by_distance(&samples, &cnn.ranks, &ekf.ranks),
        "test_scenes": test,
        "bypass_labels": bypass,
        "mean_candidates": mean_group,
        "ekf_temperature_m": run.baseline.temperature_m,
        "ekf_bypass_distance_m": run.baseline.bypass_distance_m,
    }))
}

/// Upper edges of the distance bins of `spot_labelled_by_distance`, m (the last bin is open).
const DISTANCE_BINS_M: [f64; 4] = [5.0, 8.0, 11.0, 14.0];

/// Top-1 and top-3 of both models over the spot-labelled groups, binned by the distance to the taken spot:
/// `[{"from_m", "to_m" (null: open), "samples", "cnn": [top-1, top-3], "ekf": [top-1, top-3]}, ...]`.
fn by_distance(samples: &[intent::dataset::Sample], cnn: &[usize], ekf: &[usize]) -> serde_json::Value {
    let mut lo = 0.0;
    let mut bins = Vec::new();
    for hi in DISTANCE_BINS_M.iter().copied().map(Some).chain([None]) {
        let inside: Vec<usize> = (0..samples.len())
            .filter(|&i| {
                samples[i]
                    .spots
                    .get(samples[i].label)
                    .is_some_and(|c| c.distance_m >= lo && hi.is_none_or(|h| c.distance_m < h))
            })
            .collect();
        // [top-1, top-3] of the bin, null for an empty bin.
        let top = |ranks: &[usize]| {
            let mut acc = metrics::TopKAccumulator::new(3);
            inside
                .iter()
                .filter_map(|&i| ranks.get(i))
                .for_each(|&r| acc.push_rank(r));
            if inside.is_empty() {
                serde_json::json!([null, null])
            } else {
                let a = acc.accuracies();
                serde_json::json!([a[0].value, a[2].value])
            }
        };
        bins.push(serde_json::json!({
            "from_m": lo,
            "to_m": hi,
            "samples": inside.len(),
            "cnn": top(cnn),
            "ekf": top(ekf),
        }));
        lo = hi.unwrap_or(f64::INFINITY);
    }
    serde_json::Value::Array(bins)
}

/// One row per test group: where and who, the candidates, the label and its place relative to the vehicle, and the
/// 0-based rank each model gave the label (ties pessimistic). The rows are what the top-k figures count, so any
/// breakdown (by distance to the spot, by speed, by scene) can be drawn from them.
fn groups_csv(
    scenes: &[(String, dlp_data::Scene)],
    samples: &[intent::dataset::Sample],
    cnn_ranks: &[usize],
    ekf_ranks: &[usize],
) -> anyhow::Result<String> {
    if cnn_ranks.len() != samples.len() || ekf_ranks.len() != samples.len() {
        bail!(
            "{} groups but {} CNN and {} EKF ranks",
            samples.len(),
            cnn_ranks.len(),
            ekf_ranks.len()
        );
    }
    let mut csv = String::from(
        "scene,frame_index,instance,speed_mps,candidates,label,label_distance_m,label_bearing_abs_rad,cnn_rank,ekf_rank\n",
    );
    for ((s, cnn), ekf) in samples.iter().zip(cnn_ranks).zip(ekf_ranks) {
        let (name, scene) = &scenes[s.scene];
        let speed = scene.instance(s.instance)?.speed_mps;
        let (label, dist, bearing) = match s.spots.get(s.label) {
            Some(c) => (
                c.spot_id.to_string(),
                format!("{:.3}", c.distance_m),
                format!("{:.4}", c.bearing_abs_rad),
            ),
            None => ("bypass".to_string(), String::new(), String::new()),
        };
        writeln!(
            csv,
            "{name},{},{},{speed:.3},{},{label},{dist},{bearing},{cnn},{ekf}",
            s.frame_index,
            s.instance,
            s.group_size()
        )?;
    }
    Ok(csv)
}

/// Grouped bars of top-k accuracy (k = 1..5) with 95% interval whiskers, 800 × 500 PNG.
fn bar_chart(path: &Path, models: &[(&str, &Vec<metrics::Proportion>)]) -> anyhow::Result<()> {
    chart_png(path, |root, draw| {
        let mut chart = ChartBuilder::on(root)
            .caption("intent top-k accuracy (95% Wilson intervals)", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5f64..5.5f64, 0f64..1.05f64)
            .map_err(|e| draw(&e))?;
        chart
            .configure_mesh()
            .x_desc("k")
            .y_desc("top-k accuracy")
            .x_labels(5)
            .x_label_formatter(&|x| format!("{x:.0}"))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| draw(&e))?;
        let n = models.len() as f64;
        let width = 0.8 / n;
        for (m, (name, acc)) in models.iter().enumerate() {
            let c = PALETTE[m % PALETTE.len()];
            let x0 = |k: usize| k as f64 + 1.0 - 0.4 + width * m as f64;
            chart
                .draw_series(
                    acc.iter().enumerate().map(|(k, p)| {
                        Rectangle::new([(x0(k), 0.0), (x0(k) + width * 0.9, p.value.max(0.0))], c.filled())
                    }),
                )
                .map_err(|e| draw(&e))?
                .label(*name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], c.filled()));
            chart
                .draw_series(acc.iter().enumerate().map(|(k, p)| {
                    let xc = x0(k) + width * 0.45;
                    PathElement::new(vec![(xc, p.ci95_lo), (xc, p.ci95_hi)], BLACK.stroke_width(2))
                }))
                .map_err(|e| draw(&e))?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::LowerRight, draw)
    })
}
