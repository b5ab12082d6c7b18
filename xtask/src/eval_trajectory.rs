//! `cargo xtask eval-trajectory --data DIR [--runs RUN...] [--json]`: the trajectory benchmark on the test scenes
//! of DIR (every scene no run trained or validated on).
//!
//! With the ground-truth intent: `e_p(t)` and `e_a(t)` per step (95% intervals) for each run (keyed by its
//! variant: `full`, `no_intent`, `no_image`), for the full model with its intent or its images zeroed at test time
//! (`full_zeroed_intent`, `full_zeroed_images`: the reference's ablations), and for the EKF baseline (physics
//! crate: CTRV filter over the history, propagated over the horizon); as a diagnostic, each run teacher-forced
//! (`<variant>_teacher_forced`: fed the true previous poses, as in training). With predicted intents, k = 3: the intents
//! are the intent CNN's top 3 (`--intent-run`, default the shipped
//! weights; `--intent-run ekf`: the EKF intent baseline's top 3 over the raster's candidates, temperature fitted
//! on the runs' training scenes), decoded by the full model as 3 modes through [`MultimodalPredictor`]; the EKF
//! itself predicts one trajectory (probability 1), so its minADE_3 is its ADE. Writes `per_step.csv`,
//! `position_error.png`, `heading_error.png` (CI bands) and `summary.json` to `--out`; with `--json` the last
//! stdout line is the summary.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use candle_core::Device;
use dlp_data::{Lot, Scene};
use metrics::{MultimodalAccumulator, TrajectoryErrors};
use physics::{fit_temperature, Ekf, EkfConfig, IntentBaseline};
use plotters::prelude::*;
use raster::Renderer;
use trajectory::predictor::{agent_history, IntentHypothesis, IntentSource, MultimodalPredictor};
use trajectory::sample::{make_batch, Sample};
use trajectory::{InputMask, TrajectoryConfig, TrajectoryModel, Variant};

use crate::fsio::write_atomic;
use crate::runlog::{chart_png, draw_legend, progress_bar, PALETTE};
use crate::train_trajectory::{load_model, load_scenes, samples_of, scene_prefixes, RunConfig};

/// Arguments of `eval-trajectory`.
#[derive(clap::Args)]
pub(crate) struct Args {
    /// Folder of DLP scenes; its scenes that no run trained or validated on are the test scenes.
    #[arg(long)]
    data: PathBuf,
    /// Run or model folders (config.json + model.safetensors); default: the shipped weights.
    #[arg(long, num_args = 1..)]
    runs: Vec<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "target/eval-trajectory")]
    out: PathBuf,
    /// Cap on test samples (a seeded subset).
    #[arg(long, default_value_t = 2000, value_parser = crate::cli::positive_count)]
    max_samples: usize,
    /// Number of modes of the multimodal figures.
    #[arg(long, default_value_t = 3, value_parser = crate::cli::positive_count)]
    k: usize,
    /// Samples per model batch.
    #[arg(long, default_value_t = 32, value_parser = crate::cli::positive_count)]
    batch: usize,
    /// Seed of the test subset.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Intent run for the k-mode figures (default: the shipped `fixtures/models/intent/`; `ekf` uses the EKF
    /// intent baseline's scores instead).
    #[arg(long)]
    intent_run: Option<String>,
    /// Print the summary as one JSON object on the last line.
    #[arg(long)]
    json: bool,
}

/// The EKF intent baseline as an intent source: candidates are the raster's free spots and lane exits.
struct EkfIntents<'a> {
    baseline: IntentBaseline,
    renderer: &'a Renderer<'a>,
    model_cfg: &'a TrajectoryConfig,
}

/// One agent's candidates: world positions and spot ids.
fn candidates(
    renderer: &Renderer<'_>,
    scene: &Scene,
    inst: dlp_data::token::InstanceToken,
) -> anyhow::Result<Vec<(glam::DVec2, Option<u32>)>> {
    let c = renderer.intent_candidates(scene, inst)?;
    Ok(c.spots
        .iter()
        .map(|s| (s.position_m, Some(s.spot_id)))
        .chain(c.lanes.iter().map(|l| (l.position_m, None)))
        .collect())
}

/// The candidates' positions in the body frame of `origin` (+x forward, +y left), m.
fn in_body_frame(cands: &[(glam::DVec2, Option<u32>)], origin: &dlp_data::Pose) -> Vec<[f64; 2]> {
    let e = origin.ego_from_world();
    cands
        .iter()
        .map(|(p, _)| {
            let q = e.transform_point2(*p);
            [q.x, q.y]
        })
        .collect()
}

impl EkfIntents<'_> {
    /// Candidates and their probabilities for the agent of `inst`, in the body frame at t = 0.
    fn scored(
        &self,
        scene: &Scene,
        inst: dlp_data::token::InstanceToken,
    ) -> anyhow::Result<Vec<(IntentHypothesis, f64)>> {
        let h = agent_history(scene, inst, self.model_cfg)?;
        let cands = candidates(self.renderer, scene, inst)?;
        if cands.is_empty() {
            bail!("no intent candidates");
        }
        let body = in_body_frame(&cands, &h.origin);
        let hist: Vec<[f64; 3]> = h.poses.iter().map(|p| p.map(f64::from)).collect();
        let scores = self.baseline.score(&hist, &body)?;
        Ok(cands
            .iter()
            .zip(scores)
            .map(|((p, id), s)| {
                (
                    IntentHypothesis {
                        position_m: *p,
                        spot_id: *id,
                        probability: s.probability,
                    },
                    s.distance_m,
                )
            })
            .collect())
    }
}

impl IntentSource for EkfIntents<'_> {
    fn top_k(
        &self,
        scene: &Scene,
        inst: dlp_data::token::InstanceToken,
        k: usize,
    ) -> trajectory::Result<Vec<IntentHypothesis>> {
        let mut s = self.scored(scene, inst).map_err(|e| trajectory::Error::Input {
            reason: format!("EKF intents: {e:#}"),
        })?;
        s.sort_by(|a, b| b.0.probability.total_cmp(&a.0.probability));
        Ok(s.into_iter().take(k).map(|(h, _)| h).collect())
    }
}

/// The index of the candidate matching a sample's ground-truth intent: the same spot, else the nearest candidate.
fn label_of(cands: &[(glam::DVec2, Option<u32>)], s: &Sample) -> Option<usize> {
    if let Some(id) = s.intent.spot_id {
        if let Some(i) = cands.iter().position(|(_, c)| *c == Some(id)) {
            return Some(i);
        }
    }
    cands
        .iter()
        .enumerate()
        .min_by(|a, b| {
            a.1 .0
                .distance(s.intent.position_m)
                .total_cmp(&b.1 .0.distance(s.intent.position_m))
        })
        .map(|(i, _)| i)
}

fn to_f64(p: &[[f32; 3]]) -> Vec<[f64; 3]> {
    p.iter().map(|q| q.map(f64::from)).collect()
}

/// Per-step errors of one predictor as JSON-ready vectors.
fn means(e: &TrajectoryErrors) -> (Vec<f64>, Vec<f64>) {
    let s = e.summary();
    (
        s.position_error_m.iter().map(|m| m.mean).collect(),
        s.heading_error_rad.iter().map(|m| m.mean).collect(),
    )
}

/// A plot of per-step means with 95% bands, one series per predictor.
fn plot_errors(
    path: &Path,
    title: &str,
    y_label: &str,
    dt_s: f64,
    series: &[(String, Vec<metrics::MeanCi>)],
) -> anyhow::Result<()> {
    let ymax = series
        .iter()
        .flat_map(|(_, v)| v.iter().map(|m| m.ci95_hi.max(m.mean)))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        * 1.05;
    let n = series.iter().map(|(_, v)| v.len()).max().unwrap_or(1);
    chart_png(path, |root, draw| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..dt_s * (n as f64 + 0.2), 0.0..ymax.max(1e-6))
            .map_err(|e| draw(&e))?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(y_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| draw(&e))?;
        for (i, (label, v)) in series.iter().enumerate() {
            let c = PALETTE[i % PALETTE.len()];
            let x = |k: usize| dt_s * (k + 1) as f64;
            let mut band: Vec<(f64, f64)> = v.iter().enumerate().map(|(k, m)| (x(k), m.ci95_lo)).collect();
            band.extend(v.iter().enumerate().rev().map(|(k, m)| (x(k), m.ci95_hi)));
            if band.iter().all(|(_, y)| y.is_finite()) {
                chart
                    .draw_series(std::iter::once(Polygon::new(band, c.mix(0.2).filled())))
                    .map_err(|e| draw(&e))?;
            }
            chart
                .draw_series(LineSeries::new(
                    v.iter().enumerate().map(|(k, m)| (x(k), m.mean)),
                    c.stroke_width(2),
                ))
                .map_err(|e| draw(&e))?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft, draw)
    })
}

fn variant_key(v: Variant) -> &'static str {
    match v {
        Variant::Full => "full",
        Variant::NoIntent => "no_intent",
        Variant::NoImage => "no_image",
    }
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let root = crate::workspace_root();
    let runs: Vec<PathBuf> = if args.runs.is_empty() {
        ["trajectory-full", "trajectory-no-intent", "trajectory-no-image"]
            .iter()
            .map(|n| root.join("fixtures/models").join(n))
            .collect()
    } else {
        args.runs.clone()
    };
    let mut models: Vec<(String, TrajectoryConfig, Option<RunConfig>, TrajectoryModel)> = Vec::new();
    for dir in &runs {
        let (cfg, run, _vm, model) = load_model(dir)?;
        let key = variant_key(cfg.variant).to_owned();
        if models.iter().any(|(k, ..)| *k == key) {
            bail!("two runs of variant {key}");
        }
        models.push((key, cfg, run, model));
    }
    let base = models[0].1.clone();
    if models.iter().any(|(_, c, ..)| {
        (c.history_steps, c.future_steps, c.stride_frames)
            != (base.history_steps, base.future_steps, base.stride_frames)
    }) {
        bail!("the runs disagree on the history/future grid");
    }
    let sample_cfg = models
        .iter()
        .find_map(|(_, _, r, _)| r.as_ref().map(|r| r.samples.clone()))
        .unwrap_or_default();
    let names: Vec<String> = scene_prefixes(&args.data)?.into_iter().map(|(n, _)| n).collect();
    let test_names: Vec<String> = names
        .iter()
        .filter(|n| {
            models
                .iter()
                .all(|(_, _, r, _)| r.as_ref().is_none_or(|r| r.split.is_held_out(n)))
        })
        .cloned()
        .collect();
    if test_names.is_empty() {
        bail!(
            "every scene of {} was used for training or validation",
            args.data.display()
        );
    }
    let train_names: Vec<String> = models
        .iter()
        .filter_map(|(_, _, r, _)| r.as_ref())
        .flat_map(|r| r.split.train.iter().cloned())
        .filter(|n| names.contains(n))
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let lot = Lot::dlp();
    let scenes = load_scenes(&args.data, &test_names)?;
    let scene_refs: Vec<&Scene> = scenes.iter().collect();
    let samples = samples_of(&scenes, &lot, &base, &sample_cfg, Some(args.max_samples), args.seed)?;
    if samples.is_empty() {
        bail!("no test samples in {:?}", test_names);
    }
    eprintln!(
        "eval-trajectory: {} samples from test scenes {:?}",
        samples.len(),
        test_names
    );
    let n = base.future_steps;
    let dt = base.dt_s();

    // Ground-truth intent: every run, test-time zeroing of the full model, the EKF.
    let mut errors: BTreeMap<String, TrajectoryErrors> = BTreeMap::new();
    let dev = Device::Cpu;
    let bar = progress_bar((samples.len() * models.len()) as u64, "ground-truth intent");
    for (key, cfg, _, model) in &models {
        let renderer = if cfg.uses_images() {
            Some(Renderer::new(&lot, cfg.raster_config())?)
        } else {
            None
        };
        let mut masks = vec![(key.clone(), InputMask::default())];
        if cfg.variant == Variant::Full {
            masks.push((
                "full_zeroed_intent".into(),
                InputMask {
                    zero_images: false,
                    zero_intent: true,
                },
            ));
            masks.push((
                "full_zeroed_images".into(),
                InputMask {
                    zero_images: true,
                    zero_intent: false,
                },
            ));
        }
        for chunk in samples.chunks(args.batch) {
            let refs: Vec<&Sample> = chunk.iter().collect();
            let batch = make_batch(cfg, renderer.as_ref(), &scene_refs, &refs, &dev)?;
            // Diagnostic: the same model teacher-forced (fed the true previous poses), as in training.
            let forced = trajectory::model::wrap_headings(&model.forward_t(&batch.input, &batch.future, false)?)?;
            let acc = errors
                .entry(format!("{key}_teacher_forced"))
                .or_insert_with(|| TrajectoryErrors::new(n));
            for (p, s) in forced.to_vec3::<f32>()?.iter().zip(chunk) {
                let p: Vec<[f32; 3]> = p.iter().map(|q| [q[0], q[1], q[2]]).collect();
                acc.push(&to_f64(&p), &to_f64(&s.future))?;
            }
            for (name, mask) in &masks {
                let pred = model.predict_batch(&mask.apply(&batch.input)?)?.to_vec3::<f32>()?;
                let acc = errors.entry(name.clone()).or_insert_with(|| TrajectoryErrors::new(n));
                for (p, s) in pred.iter().zip(chunk) {
                    let p: Vec<[f32; 3]> = p.iter().map(|q| [q[0], q[1], q[2]]).collect();
                    acc.push(&to_f64(&p), &to_f64(&s.future))?;
                }
            }
            bar.inc(chunk.len() as u64);
        }
    }
    bar.finish_and_clear();
    let ekf = Ekf::new(EkfConfig::default())?;
    let mut ekf_err = TrajectoryErrors::new(n);
    let mut ekf_paths = Vec::with_capacity(samples.len());
    for s in &samples {
        let path = ekf.predict(&to_f64(&s.history), n, dt)?;
        ekf_err.push(&path, &to_f64(&s.future))?;
        ekf_paths.push(path);
    }
    errors.insert("ekf".into(), ekf_err);

    // Predicted intents, k modes: EKF intent scores (temperature fitted on training scenes) -> the full model.
    let mut multimodal = serde_json::Map::new();
    if let Some((_, cfg, _, model)) = models.iter().find(|(_, c, ..)| c.variant == Variant::Full) {
        let predictor = MultimodalPredictor::new(model, &lot)?;
        // Candidates as the intent model sees them: the toolkit's 400 px / 0.1 m window and its free-spot test.
        let cand_renderer = Renderer::new(&lot, raster::RasterConfig::intent())?;
        let mut baseline = IntentBaseline {
            ekf,
            horizon_steps: n,
            dt_s: dt,
            temperature_m: 1.0,
        };
        let train_scenes = load_scenes(&args.data, &train_names)?;
        let fit_samples = samples_of(&train_scenes, &lot, &base, &sample_cfg, Some(400), args.seed ^ 7)?;
        let mut groups = Vec::new();
        for s in &fit_samples {
            let scene = &train_scenes[s.scene];
            let cands = candidates(&cand_renderer, scene, s.instance)?;
            let Some(label) = label_of(&cands, s) else { continue };
            let body = in_body_frame(&cands, &s.origin);
            groups.push((baseline.distances(&to_f64(&s.history), &body)?, label));
        }
        baseline.temperature_m = if groups.is_empty() {
            1.0
        } else {
            fit_temperature(&groups)?
        };
        eprintln!(
            "EKF intent temperature {:.3} m fitted on {} training samples",
            baseline.temperature_m,
            groups.len()
        );
        let source = EkfIntents {
            baseline,
            renderer: &cand_renderer,
            model_cfg: cfg,
        };
        // The model's modes follow the intent CNN's top k (ParkPredict+'s multimodality); `--intent-run ekf`
        // decodes the EKF intent baseline's instead.
        let intent_dir = match args.intent_run.as_deref() {
            Some("ekf") => None,
            Some(d) => Some(PathBuf::from(d)),
            None => Some(crate::workspace_root().join("fixtures/models/intent")),
        };
        let intent_predictor = match &intent_dir {
            Some(d) => {
                let (_, m) = crate::train_intent::load_run(d)?;
                Some(intent::IntentPredictor::new(m, &lot)?)
            }
            None => None,
        };
        let model_intents = intent_predictor.as_ref().map(realtime::ModelIntents);
        let (model_source, source_name): (&dyn IntentSource, String) = match &model_intents {
            Some(m) => (
                m,
                format!(
                    "intent CNN {}: top-k of free spots and lane exits",
                    intent_dir.as_ref().map_or(String::new(), |d| d.display().to_string())
                ),
            ),
            None => (
                &source,
                "EKF intent baseline (distance softmax), top-k of free spots and lane exits".into(),
            ),
        };
        let mut acc_model = MultimodalAccumulator::new(args.k)?;
        let mut acc_ekf = MultimodalAccumulator::new(args.k)?;
        let mut top1 = (0usize, 0usize);
        let mut latency_ms = Vec::new();
        let bar = progress_bar(samples.len() as u64, "predicted intents");
        for (s, ekf_path) in samples.iter().zip(&ekf_paths) {
            bar.inc(1);
            let scene = scene_refs[s.scene];
            let intents = match model_source.top_k(scene, s.instance, args.k) {
                Ok(i) if !i.is_empty() => i,
                _ => continue,
            };
            let t0 = Instant::now();
            let modes = predictor.predict(scene, s.instance, &intents)?;
            latency_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            let truth: Vec<[f64; 2]> = s
                .future_world()
                .iter()
                .map(|p| [p.position_m.x, p.position_m.y])
                .collect();
            let paths: Vec<Vec<[f64; 2]>> = modes
                .iter()
                .map(|m| m.world.iter().map(|p| [p.position_m.x, p.position_m.y]).collect())
                .collect();
            let probs: Vec<f64> = modes.iter().map(|m| m.probability).collect();
            acc_model.push(&paths, &probs, &truth)?;
            let truth_body: Vec<[f64; 2]> = s.future.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
            let ekf_xy: Vec<[f64; 2]> = ekf_path.iter().map(|p| [p[0], p[1]]).collect();
            acc_ekf.push(&[ekf_xy], &[1.0], &truth_body)?;
            top1.1 += 1;
            if intents[0].spot_id.is_some() && intents[0].spot_id == s.intent.spot_id {
                top1.0 += 1;
            }
        }
        bar.finish_and_clear();
        latency_ms.sort_by(f64::total_cmp);
        let pct = |q: f64| {
            latency_ms
                .get(((latency_ms.len() as f64 - 1.0) * q).round() as usize)
                .copied()
        };
        let summary = |a: &MultimodalAccumulator| {
            let s = a.summary();
            serde_json::json!({
                "minADE": s.argoverse.min_ade_m.mean,
                "minFDE": s.argoverse.min_fde_m.mean,
                "MR": s.argoverse.miss_rate.value,
                "brier_minFDE": s.argoverse.brier_min_fde.mean,
                "agents": s.agents,
                "nuscenes": {"minADE": s.nuscenes.min_ade_m.mean, "minFDE": s.nuscenes.min_fde_m.mean, "MR": s.nuscenes.miss_rate.value},
            })
        };
        multimodal.insert("model".into(), summary(&acc_model));
        multimodal.insert("ekf".into(), summary(&acc_ekf));
        multimodal.insert(
            "intents".into(),
            serde_json::json!({
                "source": source_name,
                "temperature_m": source.baseline.temperature_m,
                "top1_is_ground_truth_spot": top1.0 as f64 / top1.1.max(1) as f64,
            }),
        );
        multimodal.insert(
            "predict_ms".into(),
            serde_json::json!({"p50": pct(0.5), "p95": pct(0.95), "includes": "history rendering + encoder + cached decoding of k modes"}),
        );
    }

    // Outputs.
    let mut pos = serde_json::Map::new();
    let mut head = serde_json::Map::new();
    let mut head_unwrapped = serde_json::Map::new();
    let mut csv = String::from("predictor,step,t_s,position_error_m,position_ci95_lo,position_ci95_hi,heading_error_rad,heading_ci95_lo,heading_ci95_hi,heading_error_unwrapped_rad\n");
    for (key, e) in &errors {
        let (p, h) = means(e);
        pos.insert(key.clone(), serde_json::json!(p));
        head.insert(key.clone(), serde_json::json!(h));
        let s = e.summary();
        head_unwrapped.insert(
            key.clone(),
            serde_json::json!(s.heading_error_unwrapped_rad.iter().map(|m| m.mean).collect::<Vec<_>>()),
        );
        for k in 0..n {
            let (a, b, u) = (
                &s.position_error_m[k],
                &s.heading_error_rad[k],
                &s.heading_error_unwrapped_rad[k],
            );
            csv.push_str(&format!(
                "{key},{},{:.1},{},{},{},{},{},{},{}\n",
                k + 1,
                dt * (k + 1) as f64,
                a.mean,
                a.ci95_lo,
                a.ci95_hi,
                b.mean,
                b.ci95_lo,
                b.ci95_hi,
                u.mean
            ));
        }
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    write_atomic(&args.out.join("per_step.csv"), csv.as_bytes())?;
    let order = [
        "full",
        "no_intent",
        "no_image",
        "ekf",
        "full_zeroed_intent",
        "full_zeroed_images",
    ];
    let pick = |f: &dyn Fn(&TrajectoryErrors) -> Vec<metrics::MeanCi>| -> Vec<(String, Vec<metrics::MeanCi>)> {
        order
            .iter()
            .filter_map(|k| errors.get(*k).map(|e| ((*k).to_owned(), f(e))))
            .collect()
    };
    plot_errors(
        &args.out.join("position_error.png"),
        "mean position error, ground-truth intent (95% CI)",
        "e_p (m)",
        dt,
        &pick(&|e| e.summary().position_error_m),
    )?;
    plot_errors(
        &args.out.join("heading_error.png"),
        "mean heading error (wrapped), ground-truth intent (95% CI)",
        "e_a (rad)",
        dt,
        &pick(&|e| e.summary().heading_error_rad),
    )?;
    let summary = serde_json::json!({
        "samples": samples.len(),
        "dt_s": dt,
        "test_scenes": test_names,
        "position_error_m": pos,
        "heading_error_rad": head,
        "heading_error_unwrapped_rad": head_unwrapped,
        "multimodal_k3": multimodal,
        "k": args.k,
        "runs": runs,
    });
    write_atomic(
        &args.out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    eprintln!("wrote {}", args.out.display());
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_plot_draws_each_series_with_its_band() -> anyhow::Result<()> {
        let d = std::env::temp_dir().join(format!("xtask-eval-plot-{}", std::process::id()));
        let path = d.join("e_p.png");
        let step = |mean: f64| metrics::MeanCi {
            n: 10,
            mean,
            std_dev: 0.1,
            ci95_lo: mean - 0.05,
            ci95_hi: mean + 0.05,
        };
        let series = vec![
            ("model".to_string(), vec![step(0.1), step(0.4), step(0.9)]),
            ("EKF".to_string(), vec![step(0.2), step(0.6), step(1.3)]),
        ];
        plot_errors(&path, "e_p(t)", "m", 0.4, &series)?;
        let img = image::open(&path)?.to_rgb8();
        assert_eq!(img.dimensions(), crate::runlog::CHART_PX);
        for c in &PALETTE[..2] {
            assert!(img.pixels().any(|p| p.0 == [c.0, c.1, c.2]), "no line of {c:?}");
        }
        std::fs::remove_dir_all(&d)?;
        Ok(())
    }

    #[test]
    fn shipped_models_load_and_predict_three_modes_on_the_fixture_scene() {
        let root = crate::workspace_root();
        let scene = Scene::load_json(root.join("fixtures/scenes/FIX_0001")).expect("scene");
        let lot = Lot::dlp();
        // Car 1 at frame 95: 9 history steps of 10 frames behind it.
        let frame = scene.frame_by_index(95).expect("frame");
        let car1: dlp_data::token::AgentToken = "9b1778d96e3db86af41585a94daab1b297a5920b".parse().expect("token");
        let inst = frame
            .instances
            .iter()
            .copied()
            .find(|&i| scene.instance(i).map(|x| x.agent == car1).unwrap_or(false))
            .expect("car 1 at frame 95");
        let pose = scene.instance(inst).expect("inst");
        let intents: Vec<IntentHypothesis> = [(5.0, 0.0, 0.5), (3.0, 4.0, 0.3), (3.0, -4.0, 0.2)]
            .iter()
            .map(|&(dx, dy, p)| IntentHypothesis {
                position_m: pose.coords_m + glam::DVec2::new(dx, dy),
                spot_id: None,
                probability: p,
            })
            .collect();
        for (name, variant) in [
            ("trajectory-full", Variant::Full),
            ("trajectory-no-intent", Variant::NoIntent),
            ("trajectory-no-image", Variant::NoImage),
        ] {
            let (cfg, run, _vm, model) = load_model(&root.join("fixtures/models").join(name)).expect("load");
            assert_eq!(cfg.variant, variant);
            let run = run.expect("shipped models carry their run config");
            assert!(!run.split.test.is_empty(), "{name} holds test scenes out");
            let predictor = MultimodalPredictor::new(&model, &lot).expect("predictor");
            let modes = predictor.predict(&scene, inst, &intents).expect("predict");
            assert_eq!(modes.len(), 3);
            let total: f64 = modes.iter().map(|m| m.probability).sum();
            assert!((total - 1.0).abs() < 1e-12);
            for m in &modes {
                assert_eq!(m.body.len(), cfg.future_steps);
                assert!(m
                    .world
                    .iter()
                    .all(|p| p.position_m.is_finite() && p.heading_rad.is_finite()));
            }
        }
    }
}
