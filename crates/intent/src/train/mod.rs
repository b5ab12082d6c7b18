//! Training the intent CNN, free of paths except through the run folder it is given: the run config
//! ([`config`]), the batcher ([`batcher`]), the groups of a run (seeded subsets, the spot-share rebalancing), the
//! physics baseline's fit, and [`IntentTrainer`], the [`training::fit::Trainee`] that `training::fit::fit` runs
//! epoch by epoch (checkpoints, exact resume, `log.csv`, early stopping on validation top-1).
//!
//! Every random draw (subsets, epoch orders, dropout, initialisation) comes from the run's seed and the epoch
//! number, so a resumed run continues an interrupted one exactly.

pub mod batcher;
pub mod config;

use std::sync::Arc;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use dlp_data::{Lot, Scene};
use raster::Renderer;
use serde::{Deserialize, Serialize};
use training::fit::{EpochTraining, Trainee, Validation};
use training::loader::Prefetcher;
use training::optim::{named_vars, Adam, Optimizer};
use training::run_dir::RunDir;
use training::trained::{FromRunDir, Trained};

pub use batcher::{epoch_batches, render_batch, Batch};
pub use config::{BaselineSettings, DenseRunConfig, IntentLoss, IntentRunConfig, RunModel, TrainSettings};

use crate::config::IntentConfig;
use crate::dataset::{pose_history, scene_samples_observed, Sample, SampleConfig};
use crate::error::{Error, Result};
use crate::eval::rank_groups_by_label;
use crate::model::{bce_with_logits, group_softmax_loss, IntentModel};

/// Salts of the run seed, one per purpose.
pub(crate) mod salt {
    pub const TRAIN_SUBSET: u64 = 0x5A;
    pub const VAL_SUBSET: u64 = 0x5B;
    pub const INIT: u64 = 0x1417;
    pub const EPOCH_ORDER: u64 = 0xE0;
    pub const DROPOUT: u64 = 0xD50;
}

/// The groups of the scenes whose names are in `names` (indices into `scenes`, by [`Scene::name`]), in scene
/// order.
pub fn samples_of(
    scenes: &[Scene],
    names: &[String],
    renderer: &Renderer<'_>,
    cfg: &SampleConfig,
) -> Result<Vec<Sample>> {
    use rayon::prelude::*;
    let wanted: Vec<(usize, &Scene)> = scenes
        .iter()
        .enumerate()
        .filter(|(_, s)| names.iter().any(|n| n == s.name()))
        .collect();
    let stride = cfg.stride_frames.max(1);
    let frames: usize = wanted.iter().map(|(_, s)| s.frames().len().div_ceil(stride)).sum();
    let per: Vec<Result<Vec<Sample>>> = training::progress::counted(frames, "finding groups (frames)", |t| {
        wanted
            .into_par_iter()
            .map(|(i, s)| scene_samples_observed(i, s, renderer, cfg, &|| t.tick()))
            .collect()
    });
    Ok(per.into_iter().collect::<Result<Vec<_>>>()?.concat())
}

/// A seeded subset of at most `max` groups of which `share` (as far as there are) are labelled with a spot and
/// the rest bypass, in (scene, frame) order.
pub fn balanced_subset(samples: Vec<Sample>, max: usize, share: f64, seed: u64) -> Result<Vec<Sample>> {
    if !(0.0..=1.0).contains(&share) {
        return Err(Error::InvalidConfig {
            field: "train.spot_share",
            reason: format!("{share} is not in [0, 1]"),
        });
    }
    let (spot, bypass): (Vec<Sample>, Vec<Sample>) = samples.into_iter().partition(|s| !s.is_bypass());
    let n_spot = ((max as f64 * share).round() as usize).min(spot.len());
    let n_bypass = (max - n_spot).min(bypass.len());
    let mut out = seeded::subset(spot, Some(n_spot), seeded::mix(seed, 1));
    out.extend(seeded::subset(bypass, Some(n_bypass), seeded::mix(seed, 2)));
    out.sort_by_key(|s| (s.scene, s.frame_index));
    Ok(out)
}

/// The baseline's distances of every candidate of a sample: each spot centre's distance to the EKF path, then
/// the bypass candidate's, the constant `bypass_distance_m` (bypass wins when no spot lies within that distance
/// of the path; lane exits sit at the window's edge, far beyond a 4 s path, so their distance says nothing).
pub fn baseline_distances(
    b: &BaselineSettings,
    scene: &Scene,
    sample: &Sample,
    stride_frames: usize,
) -> Result<Vec<f64>> {
    if sample.spots.is_empty() {
        // Only the bypass (a predicted vehicle with no free spot in view; training groups always have one).
        return Ok(vec![b.bypass_distance_m]);
    }
    let history = pose_history(scene, sample.instance, b.history_steps, stride_frames)?;
    let spots: Vec<[f64; 2]> = sample.spots.iter().map(|s| [s.position_m.x, s.position_m.y]).collect();
    let mut d = b.baseline()?.distances(&history, &spots).map_err(|e| Error::Baseline {
        instance: sample.instance.to_string(),
        frame_index: sample.frame_index,
        scene: scene.paths().scene.display().to_string(),
        reason: e.to_string(),
    })?;
    d.push(b.bypass_distance_m);
    Ok(d)
}

/// Fits the baseline's temperature and bypass distance on labelled groups
/// ([`physics::IntentBaseline::fit_with_bypass`]).
pub fn fit_baseline(
    settings: &BaselineSettings,
    scenes: &[Scene],
    samples: &[Sample],
    stride_frames: usize,
) -> Result<BaselineSettings> {
    let mut b = settings.clone();
    let spot_d: Vec<(Vec<f64>, usize)> = samples
        .iter()
        .map(|s| {
            let mut d = baseline_distances(&b, &scenes[s.scene], s, stride_frames)?;
            d.pop();
            Ok((d, s.label))
        })
        .collect::<Result<_>>()?;
    b.fitted_on_groups = spot_d.len();
    let mut baseline = b.baseline()?;
    if let Some(bypass) = baseline.fit_with_bypass(&spot_d)? {
        b.bypass_distance_m = bypass;
        b.temperature_m = baseline.temperature_m;
    }
    Ok(b)
}

/// The training and validation groups of a run: the split's scenes, capped by seeded subsets.
pub fn run_groups<M>(
    run: &IntentRunConfig<M>,
    scenes: &[Scene],
    renderer: &Renderer<'_>,
) -> Result<(Vec<Sample>, Vec<Sample>)> {
    let seed = run.train.seed;
    let all_train = samples_of(scenes, &run.split.train, renderer, &run.samples)?;
    let train = match (run.train.spot_share, run.train.max_samples) {
        (Some(share), Some(max)) => balanced_subset(all_train, max, share, seeded::mix(seed, salt::TRAIN_SUBSET))?,
        _ => seeded::subset(all_train, run.train.max_samples, seeded::mix(seed, salt::TRAIN_SUBSET)),
    };
    let val = seeded::subset(
        samples_of(scenes, &run.split.val, renderer, &run.samples)?,
        Some(run.train.max_val_samples),
        seeded::mix(seed, salt::VAL_SUBSET),
    );
    if train.is_empty() {
        return Err(Error::NoData {
            what: format!("the training scenes {:?} hold no groups", run.split.train),
        });
    }
    if val.is_empty() {
        return Err(Error::NoData {
            what: format!(
                "the validation scenes {:?} hold no groups: early stopping and the best epoch need them (more \
                 scenes, or a larger validation fraction)",
                run.split.val
            ),
        });
    }
    Ok((train, val))
}

/// One training epoch over the `n_batches` batches `loader` renders, with a progress bar labelled `label`:
/// `step` trains on a batch and returns its mean loss and its item count. The mean loss is weighted by items;
/// an epoch whose loader stopped early (a worker panicked) is an error, not a shorter epoch.
pub(crate) fn run_epoch<B: Send + 'static>(
    loader: Prefetcher<Result<B>>,
    n_batches: usize,
    label: &str,
    mut step: impl FnMut(B) -> Result<(f64, usize)>,
) -> Result<EpochTraining> {
    let pb = training::progress::bar(n_batches as u64, label);
    let (mut loss_sum, mut seen, mut produced) = (0f64, 0usize, 0usize);
    for batch in loader {
        produced += 1;
        let (loss, n) = step(batch?)?;
        loss_sum += loss * n as f64;
        seen += n;
        pb.inc(1);
    }
    pb.finish_and_clear();
    if produced < n_batches || seen == 0 {
        return Err(Error::NoData {
            what: format!("{label}: the loader produced {produced} of {n_batches} batches"),
        });
    }
    Ok(EpochTraining {
        loss: loss_sum / seen as f64,
        items: seen,
    })
}

/// A model on `vm` (its variables on `device`) with the dropout seed of `epoch`.
fn model_for_epoch(cfg: &IntentConfig, vm: &VarMap, seed: u64, epoch: usize, device: &Device) -> Result<IntentModel> {
    let mut c = cfg.clone();
    c.conv.dropout_seed = seeded::mix(seed, salt::DROPOUT + epoch as u64);
    IntentModel::new(&c, VarBuilder::from_varmap(vm, DType::F32, device))
}

/// The intent CNN as a [`Trainee`] of `training::fit`.
pub struct IntentTrainer {
    cfg: IntentConfig,
    settings: TrainSettings,
    scenes: Arc<Vec<Scene>>,
    renderer: Arc<Renderer<'static>>,
    train: Arc<Vec<Sample>>,
    val: Vec<Sample>,
    vm: VarMap,
    opt: Adam,
    device: Device,
    workers: usize,
}

impl IntentTrainer {
    /// A trainer of `run` on `scenes` (all scenes its split names; `Sample::scene` indexes them), with fresh
    /// seeded weights on `device`, rendering on `workers` threads.
    pub fn new(
        run: &IntentRunConfig,
        scenes: Arc<Vec<Scene>>,
        renderer: Arc<Renderer<'static>>,
        groups: (Vec<Sample>, Vec<Sample>),
        device: &Device,
        workers: usize,
    ) -> Result<Self> {
        let vm = VarMap::new();
        model_for_epoch(&run.model, &vm, run.train.seed, 0, device)?;
        training::init::init_uniform_fan_in(&vm, seeded::mix(run.train.seed, salt::INIT))?;
        if let Some(dir) = &run.train.init_from {
            training::checkpoint::warm_start_from_run(&vm, std::path::Path::new(dir))?;
        }
        let opt = Adam::new(named_vars(&vm), run.train.adam)?;
        Ok(IntentTrainer {
            cfg: run.model.clone(),
            settings: run.train.clone(),
            scenes,
            renderer,
            train: Arc::new(groups.0),
            val: groups.1,
            vm,
            opt,
            device: device.clone(),
            workers: workers.max(1),
        })
    }

    /// Training and validation group counts.
    pub fn group_counts(&self) -> (usize, usize) {
        (self.train.len(), self.val.len())
    }
}

impl Trainee for IntentTrainer {
    type Error = Error;

    fn validation_columns(&self) -> Vec<&'static str> {
        vec!["val_top1", "val_top3", "val_top5", "val_groups"]
    }

    fn parts(&mut self) -> (&VarMap, &mut dyn Optimizer) {
        (&self.vm, &mut self.opt)
    }

    fn train_epoch(&mut self, epoch: usize) -> Result<EpochTraining> {
        let (seed, bsz) = (self.settings.seed, self.settings.batch_size);
        let model = model_for_epoch(&self.cfg, &self.vm, seed, epoch + 1, &self.device)?;
        let batches = Arc::new(epoch_batches(
            &self.train,
            self.settings.loss,
            bsz,
            seeded::mix(seed, salt::EPOCH_ORDER + epoch as u64 + 1),
        ));
        let n_batches = batches.len();
        let (sc, rd, ts, cf, bs) = (
            self.scenes.clone(),
            self.renderer.clone(),
            self.train.clone(),
            self.cfg.clone(),
            batches.clone(),
        );
        let loader = Prefetcher::new(n_batches, self.workers, 4, move |b| {
            render_batch(&sc, &rd, &cf, &ts, &bs[b])
        });
        let (s_px, f_len) = (self.cfg.image_size_px(), self.cfg.features.len());
        let label = format!("epoch {}/{}", epoch + 1, self.settings.epochs);
        let (device, loss_kind, opt) = (&self.device, self.settings.loss, &mut self.opt);
        run_epoch(loader, n_batches, &label, |batch: Batch| {
            let n = batch.targets.len();
            let x = Tensor::from_vec(batch.images, (n, 3, s_px, s_px), device)?;
            let f = Tensor::from_vec(batch.features, (n, f_len), device)?;
            let y = Tensor::from_vec(batch.targets, n, device)?;
            let logits = model.forward_t(&x, &f, true)?;
            let loss = match loss_kind {
                IntentLoss::Bce => bce_with_logits(&logits, &y)?,
                IntentLoss::GroupSoftmax => group_softmax_loss(&logits, &batch.spans)?,
            };
            opt.step(&loss.backward()?)?;
            Ok((f64::from(loss.to_scalar::<f32>()?), n))
        })
    }

    fn validate(&mut self, epoch: usize) -> Result<Validation> {
        let model = model_for_epoch(&self.cfg, &self.vm, self.settings.seed, epoch + 1, &self.device)?;
        let acc = rank_groups_by_label(&model, &self.scenes, &self.renderer, &self.val)?
            .all
            .accuracies();
        let top = |k: usize| acc.get(k - 1).map_or(f64::NAN, |p| p.value);
        eprintln!(
            "epoch {}: val top-1 {:.4} top-3 {:.4} ({} groups)",
            epoch + 1,
            top(1),
            top(3),
            self.val.len()
        );
        Ok(Validation {
            figures: vec![top(1), top(3), top(5), self.val.len() as f64],
            // Top-1, ties broken by top-3 (a top-1 that only counts the majority class ties for many epochs).
            score: -(top(1) + 1e-6 * top(3)),
        })
    }
}

/// What a training run reports (the last stdout line of `train-intent`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSummary {
    /// The 1-based best epoch.
    pub best_epoch: usize,
    /// Its validation top-1.
    pub best_val_top1: f64,
    /// Epochs finished.
    pub epochs_done: usize,
    /// Early stopping ended the run.
    pub stopped_early: bool,
    /// Training groups.
    pub train_groups: usize,
    /// Validation groups.
    pub val_groups: usize,
    /// Training items seen, over every epoch and session of the run: candidate images for Table I (its
    /// `log.csv` rates count them), groups for the dense model (one picture each).
    pub items_seen: usize,
    /// Minutes spent training (validation excluded), over every session of the run.
    pub train_minutes: f64,
}

impl TrainSummary {
    /// The summary of a run that ended in `state`, on `train_groups` and `val_groups` groups.
    pub fn of_run(state: &training::fit::LoopState, train_groups: usize, val_groups: usize) -> TrainSummary {
        TrainSummary {
            best_epoch: state.best_epoch(),
            best_val_top1: state.early.best.map_or(f64::NAN, |s| -s),
            epochs_done: state.epochs_done,
            stopped_early: state.stopped,
            train_groups,
            val_groups,
            items_seen: state.items_seen,
            train_minutes: state.train_s / 60.0,
        }
    }
}

/// What an intent run trains on.
pub struct TrainingData {
    /// The scenes its split names (found by [`Scene::name`]); `Sample::scene` indexes them.
    pub scenes: Vec<Scene>,
    /// The lot (it must outlive the rendering workers, hence `'static`).
    pub lot: &'static Lot,
    /// Image-rendering worker threads.
    pub workers: usize,
}

/// Trains (or resumes) the run in `run_dir` whose config is `run` on `data`: on a new run (`resume` false) the
/// baseline is fitted on the training groups and `config.json` is written first; then [`training::fit::fit`]
/// runs the epochs. `after_epoch` is called with the log after every epoch (curves).
pub fn train(
    run_dir: &RunDir,
    run: &mut IntentRunConfig,
    data: TrainingData,
    device: &Device,
    resume: bool,
    after_epoch: impl FnMut(&training::csv_log::CsvLog) -> Result<(), training::fit::CallbackError>,
) -> Result<TrainSummary> {
    let TrainingData { scenes, lot, workers } = data;
    run.validate()?;
    for n in run.split.train.iter().chain(&run.split.val) {
        if !scenes.iter().any(|s| s.name() == n) {
            return Err(Error::NoData {
                what: format!("scene {n} of the run's split is not in the data folder"),
            });
        }
    }
    let renderer = Arc::new(Renderer::new(lot, run.model.raster.clone())?);
    let groups = run_groups(run, &scenes, &renderer)?;
    if !resume {
        run.baseline = fit_baseline(&run.baseline, &scenes, &groups.0, run.samples.stride_frames)?;
        run_dir.write_config(run)?;
    }
    let (n_train, n_val) = (groups.0.len(), groups.1.len());
    eprintln!(
        "train-intent: {} train / {} val / {} test scenes; {n_train} train groups ({} images), {n_val} val groups; \
         baseline temperature {:.3} m, bypass distance {:.2} m",
        run.split.train.len(),
        run.split.val.len(),
        run.split.test.len(),
        groups.0.iter().map(Sample::group_size).sum::<usize>(),
        run.baseline.temperature_m,
        run.baseline.bypass_distance_m
    );
    let mut trainer = IntentTrainer::new(run, Arc::new(scenes), renderer, groups, device, workers)?;
    let state = training::fit::fit(run_dir, &mut trainer, run.train.fit_plan(), &run.model, after_epoch)?;
    Ok(TrainSummary::of_run(&state, n_train, n_val))
}

/// A trained intent model on the CPU with its run folder and run config: `TrainedIntent::load(dir)`.
pub type TrainedIntent = Trained<IntentModel>;

impl FromRunDir for IntentModel {
    type Run = IntentRunConfig;
    type Config = IntentConfig;
    type Error = Error;

    /// The model of a run folder: its `config.json`, validated, and `model.safetensors`, checked against the
    /// config it records, onto the CPU.
    fn from_run_dir(run_dir: &RunDir) -> Result<(IntentRunConfig, VarMap, IntentModel)> {
        let run: IntentRunConfig = run_dir.read_config()?;
        run.validate().map_err(|e| Error::InFile {
            path: run_dir.config_path().display().to_string(),
            source: Box::new(e),
        })?;
        let vm = VarMap::new();
        let model = IntentModel::new(&run.model, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
        training::checkpoint::load_varmap_checked(&vm, &run_dir.best_weights_path(), &run.model)?;
        Ok((run, vm, model))
    }

    fn model_config(&self) -> &IntentConfig {
        self.config()
    }
}
