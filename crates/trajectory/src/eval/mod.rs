//! The trajectory benchmark on the test scenes of a data folder (every scene no run trained or validated on).
//!
//! With the ground-truth intent: `e_p(t)` and `e_a(t)` per step for each run (keyed by its variant), for the full
//! model with its intent or its images zeroed at test time (the reference's ablations), for the EKF baseline
//! (`physics`: CTRV filter over the history, propagated over the horizon), and, as a diagnostic, each run
//! teacher-forced. With predicted intents (k modes): the full model decodes the top-k intents of any
//! [`IntentSource`] (the intent CNN's, or the EKF intent baseline's: `realtime` joins them, this crate knows
//! neither) through [`MultimodalPredictor`]; the EKF predicts one trajectory.
//!
//! [`evaluate`] returns the report ([`TrajectoryEval`], what `eval-trajectory --json` prints) and the per-step
//! means with their 95% intervals (for CSV files and plots).

mod markdown;
mod report;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::Instant;

use candle_core::Device;
use dlp_data::{Dataset, LoadOptions, Lot, Scene};
use metrics::{MultimodalAccumulator, TrajectoryErrorSummary, TrajectoryErrors};
use physics::{Ekf, EkfConfig};
use raster::Renderer;

pub use markdown::{paper, LineSeries, PAPER_ORDER};
pub use report::{
    BestMode, IntentsUsed, ModeMetrics, MultimodalEval, PerStep, PredictLatency, Predictor, TrajectoryEval,
};

use crate::config::{TrajectoryConfig, Variant};
use crate::error::{Error, Result};
use crate::model::{wrap_headings, InputMask};
use crate::predictor::{IntentSource, MultimodalPredictor};
use crate::sample::{extract_subset, make_batch, Sample, SampleConfig};
use crate::train::TrainedModel;

/// The runs of one evaluation: at most one per variant, all on the same history / future grid.
pub struct EvalRuns {
    models: Vec<TrainedModel>,
}

impl EvalRuns {
    /// Checks that `models` fit together (at least one, one per variant, one grid).
    pub fn new(models: Vec<TrainedModel>) -> Result<EvalRuns> {
        let Some(first) = models.first() else {
            return Err(Error::Runs {
                reason: "no run to evaluate".into(),
            });
        };
        let grid = |c: &TrajectoryConfig| (c.history_steps, c.future_steps, c.stride_frames);
        let base = grid(first.config());
        let mut seen = BTreeSet::new();
        for m in &models {
            if !seen.insert(m.config().variant) {
                return Err(Error::Runs {
                    reason: format!("two runs of variant {} ({})", m.config().variant, m.dir.display()),
                });
            }
            if grid(m.config()) != base {
                return Err(Error::Runs {
                    reason: format!(
                        "{} has another history/future grid than {}",
                        m.dir.display(),
                        first.dir.display()
                    ),
                });
            }
        }
        Ok(EvalRuns { models })
    }

    /// The runs.
    pub fn models(&self) -> &[TrainedModel] {
        &self.models
    }

    /// The config whose grid samples are extracted on (the first run's).
    pub fn grid(&self) -> &TrajectoryConfig {
        self.models[0].config()
    }

    /// The full variant, if evaluated (it decodes the k modes).
    pub fn full(&self) -> Option<&TrainedModel> {
        self.models.iter().find(|m| m.config().variant == Variant::Full)
    }

    /// The sample settings of the first run that records them (else the defaults).
    pub fn sample_config(&self) -> SampleConfig {
        self.models
            .iter()
            .find_map(|m| m.run.as_ref().map(|r| r.samples.clone()))
            .unwrap_or_default()
    }

    /// The scenes of `names` in `dir` that no run trained or validated on, and the others with why
    /// ([`dlp_data::split::SceneSplit::held_out`]: by content where a run records its scenes' identities).
    pub fn test_scenes(&self, dir: &Path, names: &[String]) -> Result<dlp_data::split::HeldOut> {
        let mut held = dlp_data::split::HeldOut {
            test: names.to_vec(),
            skipped: Vec::new(),
        };
        for run in self.models.iter().filter_map(|m| m.run.as_ref()) {
            let h = run.split.held_out(dir, &held.test)?;
            held.test = h.test;
            held.skipped.extend(h.skipped);
        }
        Ok(held)
    }

    /// The scenes of `names` some run trained on, sorted (the EKF intent baseline is fitted on them).
    pub fn train_scenes(&self, names: &[String]) -> Vec<String> {
        self.models
            .iter()
            .filter_map(|m| m.run.as_ref())
            .flat_map(|r| r.split.train.iter().cloned())
            .filter(|n| names.contains(n))
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect()
    }
}

/// The test data: the test scenes and a seeded subset of their samples.
pub struct TestSet {
    /// The scenes' names.
    pub names: Vec<String>,
    /// The scenes (in the order of `names`; [`Sample::scene`] indexes them).
    pub scenes: Dataset,
    /// The samples.
    pub samples: Vec<Sample>,
    /// `(scene, why)` for each scene of the folder left out (a run trained or validated on it).
    pub skipped: Vec<(String, String)>,
}

impl TestSet {
    /// The test scenes of `names` (the scenes of `dir`, e.g. `dlp_data::scene_names`) for `runs`, loaded from
    /// `dir`, and at most `max_samples` of their samples (a subset seeded by `seed`). No test scene or no sample
    /// is an [`Error::NoData`].
    pub fn load(
        dir: &Path,
        names: &[String],
        runs: &EvalRuns,
        lot: &Lot,
        max_samples: usize,
        seed: u64,
    ) -> Result<TestSet> {
        let held = runs.test_scenes(dir, names)?;
        let (test, skipped) = (held.test, held.skipped);
        if test.is_empty() {
            return Err(Error::NoData {
                what: format!(
                    "every scene of {} was used for training or validation ({})",
                    dir.display(),
                    skipped
                        .iter()
                        .map(|(n, why)| format!("{n}: {why}"))
                        .collect::<Vec<_>>()
                        .join("; ")
                ),
            });
        }
        let scenes = training::progress::counted(test.len(), "loading scenes", |t| {
            Dataset::load_named_observed(dir, &test, &LoadOptions::default(), &|s| {
                t.tick_noting(s.dangling_summary())
            })
        })?;
        let samples = extract_subset(
            scenes.scenes(),
            lot,
            runs.grid(),
            &runs.sample_config(),
            Some(max_samples),
            seed,
        )?;
        if samples.is_empty() {
            return Err(Error::NoData {
                what: format!("no test samples in {test:?}"),
            });
        }
        Ok(TestSet {
            names: test,
            scenes,
            samples,
            skipped,
        })
    }
}

/// Where the k modes' intents come from.
pub struct ModeIntents<'s> {
    /// The source (its top k per agent).
    pub source: &'s dyn IntentSource,
    /// The source in words (`multimodal_k3.intents.source`).
    pub description: String,
    /// The EKF intent baseline's fitted temperature, m (reported as `multimodal_k3.intents.temperature_m`).
    pub ekf_temperature_m: f64,
}

/// An evaluation: the report, and the per-step means with their 95% intervals.
pub struct Evaluation {
    /// What `eval-trajectory --json` prints.
    pub report: TrajectoryEval,
    /// Per predictor, `e_p(t)`, `e_a(t)` (wrapped and unwrapped) with intervals.
    pub per_step: BTreeMap<Predictor, TrajectoryErrorSummary>,
}

fn to_f64(p: &[[f32; 3]]) -> Vec<[f64; 3]> {
    p.iter().map(|q| q.map(f64::from)).collect()
}

fn rows(pred: &[Vec<f32>]) -> Vec<[f32; 3]> {
    pred.iter().map(|q| [q[0], q[1], q[2]]).collect()
}

/// Evaluates `runs` on `test` (see the module docs), in batches of `batch_size` on the CPU; the k-mode figures
/// (`k` modes) when a full model is among the runs and `intents` is given.
pub fn evaluate(
    runs: &EvalRuns,
    test: &TestSet,
    lot: &Lot,
    intents: Option<&ModeIntents<'_>>,
    k: usize,
    batch_size: usize,
) -> Result<Evaluation> {
    let grid = runs.grid();
    let (n, dt) = (grid.future_steps, grid.dt_s());
    let scenes: Vec<&Scene> = test.scenes.scenes().iter().collect();
    let samples = &test.samples;
    let mut errors: BTreeMap<Predictor, TrajectoryErrors> = BTreeMap::new();
    let mut push = |p: Predictor, pred: &[Vec<Vec<f32>>], chunk: &[Sample]| -> Result<()> {
        let acc = errors.entry(p).or_insert_with(|| TrajectoryErrors::new(n));
        for (p, s) in pred.iter().zip(chunk) {
            acc.push(&to_f64(&rows(p)), &to_f64(&s.future))?;
        }
        Ok(())
    };

    // Ground-truth intent: every run, test-time zeroing of the full model, teacher forcing.
    let bar = training::progress::bar((samples.len() * runs.models().len()) as u64, "ground-truth intent");
    for m in runs.models() {
        let cfg = m.config();
        let renderer = if cfg.uses_images() {
            Some(Renderer::new(lot, cfg.raster_config())?)
        } else {
            None
        };
        let mut masks = vec![(Predictor::Model(cfg.variant), InputMask::default())];
        if cfg.variant == Variant::Full {
            let zero = |zero_images, zero_intent| InputMask {
                zero_images,
                zero_intent,
            };
            masks.push((Predictor::FullZeroedIntent, zero(false, true)));
            masks.push((Predictor::FullZeroedImages, zero(true, false)));
        }
        for chunk in samples.chunks(batch_size.max(1)) {
            let refs: Vec<&Sample> = chunk.iter().collect();
            let batch = make_batch(cfg, renderer.as_ref(), &scenes, &refs, &Device::Cpu)?;
            let forced = wrap_headings(&m.model.forward_t(&batch.input, &batch.future, false)?)?;
            push(Predictor::TeacherForced(cfg.variant), &forced.to_vec3::<f32>()?, chunk)?;
            for (p, mask) in &masks {
                let pred = m.model.predict_batch(&mask.apply(&batch.input)?)?;
                push(*p, &pred.to_vec3::<f32>()?, chunk)?;
            }
            bar.inc(chunk.len() as u64);
        }
    }
    bar.finish_and_clear();
    let ekf = Ekf::new(EkfConfig::default())?;
    let mut ekf_paths = Vec::with_capacity(samples.len());
    let mut ekf_err = TrajectoryErrors::new(n);
    for s in samples {
        let path = ekf.predict(&to_f64(&s.history), n, dt)?;
        ekf_err.push(&path, &to_f64(&s.future))?;
        ekf_paths.push(path);
    }
    errors.insert(Predictor::Ekf, ekf_err);

    let multimodal = match (runs.full(), intents) {
        (Some(full), Some(intents)) => Some(multimodal(full, test, &scenes, &ekf_paths, lot, intents, k)?),
        _ => None,
    };
    let per_step: BTreeMap<Predictor, TrajectoryErrorSummary> = errors.iter().map(|(p, e)| (*p, e.summary())).collect();
    let means = |f: &dyn Fn(&TrajectoryErrorSummary) -> &Vec<metrics::MeanCi>| -> PerStep {
        per_step
            .iter()
            .map(|(p, s)| (*p, f(s).iter().map(|m| m.mean).collect()))
            .collect()
    };
    let report = TrajectoryEval {
        samples: samples.len(),
        dt_s: dt,
        test_scenes: test.names.clone(),
        position_error_m: means(&|s| &s.position_error_m),
        heading_error_rad: means(&|s| &s.heading_error_rad),
        heading_error_unwrapped_rad: means(&|s| &s.heading_error_unwrapped_rad),
        multimodal_k3: multimodal,
        k,
        runs: runs.models().iter().map(|m| m.dir.clone()).collect(),
    };
    Ok(Evaluation { report, per_step })
}

/// The k-mode figures: `full` decoding the intents' top k for every test sample the source has intents for,
/// against the EKF's single path.
fn multimodal(
    full: &TrainedModel,
    test: &TestSet,
    scenes: &[&Scene],
    ekf_paths: &[Vec<[f64; 3]>],
    lot: &Lot,
    intents: &ModeIntents<'_>,
    k: usize,
) -> Result<MultimodalEval> {
    let predictor = MultimodalPredictor::new(&full.model, lot)?;
    let mut acc_model = MultimodalAccumulator::new(k)?;
    let mut acc_ekf = MultimodalAccumulator::new(k)?;
    let (mut top1_spot, mut scored) = (0usize, 0usize);
    let mut latency_ms = Vec::new();
    let bar = training::progress::bar(test.samples.len() as u64, "predicted intents");
    for (s, ekf_path) in test.samples.iter().zip(ekf_paths) {
        bar.inc(1);
        let scene = scenes[s.scene];
        let top = match intents.source.top_k(scene, s.instance, k) {
            Ok(i) if !i.is_empty() => i,
            _ => continue,
        };
        let t0 = Instant::now();
        let modes = predictor.predict(scene, s.instance, &top)?;
        latency_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        let xy = |p: &dlp_data::Pose| [p.position_m.x, p.position_m.y];
        let truth: Vec<[f64; 2]> = s.future_world().iter().map(xy).collect();
        let paths: Vec<Vec<[f64; 2]>> = modes.iter().map(|m| m.world.iter().map(xy).collect()).collect();
        let probs: Vec<f64> = modes.iter().map(|m| m.probability).collect();
        acc_model.push(&paths, &probs, &truth)?;
        let truth_body: Vec<[f64; 2]> = s.future.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
        let ekf_xy: Vec<[f64; 2]> = ekf_path.iter().map(|p| [p[0], p[1]]).collect();
        acc_ekf.push(&[ekf_xy], &[1.0], &truth_body)?;
        scored += 1;
        if top[0].spot_id.is_some() && top[0].spot_id == s.intent.spot_id {
            top1_spot += 1;
        }
    }
    bar.finish_and_clear();
    latency_ms.sort_by(f64::total_cmp);
    let pct = |q: f64| metrics::quantile(&latency_ms, q);
    Ok(MultimodalEval {
        model: ModeMetrics::from(&acc_model.summary()),
        ekf: ModeMetrics::from(&acc_ekf.summary()),
        intents: IntentsUsed {
            source: intents.description.clone(),
            temperature_m: intents.ekf_temperature_m,
            top1_is_ground_truth_spot: top1_spot as f64 / scored.max(1) as f64,
        },
        predict_ms: PredictLatency {
            p50: pct(0.5),
            p95: pct(0.95),
            includes: "history rendering + encoder + cached decoding of k modes".into(),
        },
    })
}
