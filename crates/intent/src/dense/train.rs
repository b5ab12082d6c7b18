//! Training the dense model in the intent crate: batches of whole groups (one picture each), the listwise
//! group-softmax loss, Adam, validation top-k, early stopping and exact resume through [`training::fit`], on the
//! same run folder, split, groups and fitted baseline as Table I's runs.

use std::sync::Arc;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use dlp_data::Scene;
use raster::Renderer;
use training::fit::{EpochTraining, Trainee, Validation};
use training::loader::Prefetcher;
use training::optim::{named_vars, Adam, Optimizer};
use training::run_dir::RunDir;

use super::config::DenseConfig;
use super::inputs::{dense_group, DenseBatch, DenseGroup};
use super::model::{group_logits, DenseModel};
use crate::dataset::Sample;
use crate::error::{Error, Result};
use crate::eval::TopKByLabel;
use crate::model::group_softmax_loss;
use crate::train::salt;
use crate::train::{fit_baseline, run_epoch, run_groups, BaselineSettings, DenseRunConfig, TrainSummary, TrainingData};

/// The groups `order[range]` of `samples` rendered as the inputs of a model of config `cfg`.
fn render_groups(
    cfg: &DenseConfig,
    scenes: &[Scene],
    renderer: &Renderer<'_>,
    samples: &[Sample],
    order: &[usize],
    baseline: &BaselineSettings,
    stride_frames: usize,
) -> Result<Vec<DenseGroup>> {
    order
        .iter()
        .map(|&i| {
            let s = &samples[i];
            dense_group(cfg, &scenes[s.scene], renderer, s, baseline, stride_frames)
        })
        .collect()
}

/// The dense model's ranks of the labels of `samples` (softmax over each group), by label kind, scored `batch`
/// groups at a time in eval mode: what [`crate::eval::evaluate_dir_with`] takes.
pub fn rank_dense_by_label(
    model: &DenseModel,
    scenes: &[Scene],
    renderer: &Renderer<'_>,
    samples: &[Sample],
    baseline: &BaselineSettings,
    stride_frames: usize,
    batch: usize,
) -> Result<TopKByLabel> {
    let mut acc = TopKByLabel::default();
    let pb = training::progress::bar(samples.len() as u64, "scoring groups");
    let cfg = model.config();
    let order: Vec<usize> = (0..samples.len()).collect();
    for chunk in order.chunks(batch.max(1)) {
        let groups = render_groups(cfg, scenes, renderer, samples, chunk, baseline, stride_frames)?;
        for (logits, &i) in model.score_groups(&groups)?.iter().zip(chunk) {
            let x: Vec<f64> = logits.iter().map(|&v| f64::from(v)).collect();
            let p = crate::probs::probabilities(&x, crate::config::Normalisation::Softmax);
            acc.push(&p, &samples[i])?;
            pb.inc(1);
        }
    }
    pb.finish_and_clear();
    Ok(acc)
}

/// The dense model's trainer ([`Trainee`] of [`training::fit::fit`]).
pub struct DenseTrainer {
    run: DenseRunConfig,
    scenes: Arc<Vec<Scene>>,
    renderer: Arc<Renderer<'static>>,
    train: Arc<Vec<Sample>>,
    val: Vec<Sample>,
    vm: VarMap,
    model: DenseModel,
    opt: Adam,
    device: Device,
    workers: usize,
}

impl DenseTrainer {
    /// A trainer of `run` on `scenes` (`Sample::scene` indexes them) with fresh seeded weights on `device`,
    /// rendering on `workers` threads.
    pub fn new(
        run: &DenseRunConfig,
        scenes: Arc<Vec<Scene>>,
        renderer: Arc<Renderer<'static>>,
        groups: (Vec<Sample>, Vec<Sample>),
        device: &Device,
        workers: usize,
    ) -> Result<DenseTrainer> {
        let vm = VarMap::new();
        let model = DenseModel::new(&run.model, VarBuilder::from_varmap(&vm, DType::F32, device))?;
        training::init::init_uniform_fan_in(&vm, seeded::mix(run.train.seed, salt::INIT))?;
        if let Some(dir) = &run.train.init_from {
            training::checkpoint::warm_start_from_run(&vm, std::path::Path::new(dir))?;
        }
        let opt = Adam::new(named_vars(&vm), run.train.adam)?;
        Ok(DenseTrainer {
            run: run.clone(),
            scenes,
            renderer,
            train: Arc::new(groups.0),
            val: groups.1,
            vm,
            model,
            opt,
            device: device.clone(),
            workers: workers.max(1),
        })
    }
}

impl Trainee for DenseTrainer {
    type Error = Error;

    fn validation_columns(&self) -> Vec<&'static str> {
        vec!["val_top1", "val_top3", "val_top5", "val_groups"]
    }

    fn parts(&mut self) -> (&VarMap, &mut dyn Optimizer) {
        (&self.vm, &mut self.opt)
    }

    fn train_epoch(&mut self, epoch: usize) -> Result<EpochTraining> {
        let settings = &self.run.train;
        let mut order: Vec<usize> = (0..self.train.len()).collect();
        seeded::shuffle(
            &mut order,
            seeded::mix(settings.seed, salt::EPOCH_ORDER + epoch as u64 + 1),
        );
        let batches: Arc<Vec<Vec<usize>>> = Arc::new(
            order
                .chunks(settings.batch_size.max(1))
                .map(<[usize]>::to_vec)
                .collect(),
        );
        let n_batches = batches.len();
        let (sc, rd, ts, bs) = (
            self.scenes.clone(),
            self.renderer.clone(),
            self.train.clone(),
            batches.clone(),
        );
        let (baseline, stride) = (self.run.baseline.clone(), self.run.samples.stride_frames);
        let cfg = self.run.model.clone();
        let loader = Prefetcher::new(n_batches, self.workers, 4, move |b| {
            render_groups(&cfg, &sc, &rd, &ts, &bs[b], &baseline, stride)
        });
        let cfg = &self.run.model;
        let label = format!("epoch {}/{}", epoch + 1, settings.epochs);
        let (model, device, opt) = (&self.model, &self.device, &mut self.opt);
        run_epoch(loader, n_batches, &label, |groups: Vec<DenseGroup>| {
            let b = DenseBatch::new(&groups, cfg, device)?;
            let out = model.forward_batch(&b, true)?;
            let (logits, spans) = group_logits(&out, &b.spots, &b.labels)?;
            let loss = group_softmax_loss(&logits, &spans)?;
            opt.step(&loss.backward()?)?;
            Ok((f64::from(loss.to_scalar::<f32>()?), groups.len()))
        })
    }

    fn validate(&mut self, epoch: usize) -> Result<Validation> {
        let acc = rank_dense_by_label(
            &self.model,
            &self.scenes,
            &self.renderer,
            &self.val,
            &self.run.baseline,
            self.run.samples.stride_frames,
            self.run.train.batch_size,
        )?
        .all;
        let a = acc.accuracies();
        let top = |k: usize| a.get(k - 1).map_or(f64::NAN, |p| p.value);
        eprintln!(
            "epoch {}: val top-1 {:.4} top-3 {:.4} ({} groups)",
            epoch + 1,
            top(1),
            top(3),
            self.val.len()
        );
        Ok(Validation {
            figures: vec![top(1), top(3), top(5), self.val.len() as f64],
            score: -(top(1) + 1e-6 * top(3)),
        })
    }
}

/// Trains (or resumes) the dense run in `run_dir` whose config is `run` on `data`, as
/// [`crate::train::train`] does for Table I: a new run fits the baseline on its training groups and writes
/// `config.json` first, then [`training::fit::fit`] runs the epochs.
pub fn train_dense(
    run_dir: &RunDir,
    run: &mut DenseRunConfig,
    data: TrainingData,
    device: &Device,
    resume: bool,
    after_epoch: impl FnMut(&training::csv_log::CsvLog) -> Result<(), training::fit::CallbackError>,
) -> Result<TrainSummary> {
    let TrainingData { scenes, lot, workers } = data;
    run.validate()?;
    if run.train.loss != crate::train::IntentLoss::GroupSoftmax {
        return Err(Error::InvalidConfig {
            field: "train.loss",
            reason: "the dense model trains with the listwise group-softmax loss".into(),
        });
    }
    let renderer = Arc::new(Renderer::new(lot, run.model.raster.clone())?);
    let groups = run_groups(run, &scenes, &renderer)?;
    if !resume {
        run.baseline = fit_baseline(&run.baseline, &scenes, &groups.0, run.samples.stride_frames)?;
        run_dir.write_config(run)?;
    }
    let (n_train, n_val) = (groups.0.len(), groups.1.len());
    eprintln!(
        "train-intent (dense): {} train / {} val / {} test scenes; {n_train} train groups, {n_val} val groups (one \
         {} px picture each); baseline temperature {:.3} m, bypass distance {:.2} m",
        run.split.train.len(),
        run.split.val.len(),
        run.split.test.len(),
        run.model.raster.size_px,
        run.baseline.temperature_m,
        run.baseline.bypass_distance_m
    );
    let mut trainer = DenseTrainer::new(run, Arc::new(scenes), renderer, groups, device, workers)?;
    let state = training::fit::fit(run_dir, &mut trainer, run.train.fit_plan(), &run.model, after_epoch)?;
    Ok(TrainSummary::of_run(&state, n_train, n_val))
}

/// The dense model of a run folder (its `config.json` and best weights, checked against the config they record),
/// on the CPU.
pub fn load_dense(run_dir: &RunDir) -> Result<(DenseRunConfig, VarMap, DenseModel)> {
    let run: DenseRunConfig = run_dir.read_config()?;
    run.validate().map_err(|e| Error::InFile {
        path: run_dir.config_path().display().to_string(),
        source: Box::new(e),
    })?;
    let vm = VarMap::new();
    let model = DenseModel::new(&run.model, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    training::checkpoint::load_varmap_checked(&vm, &run_dir.best_weights_path(), &run.model)?;
    Ok((run, vm, model))
}

/// [`crate::eval::evaluate_dir`] for a dense run: `model` ranks the test groups of `test` (scenes of `data`), the
/// run's fitted baseline is the EKF; the same figures, files and JSON keys as a Table I run's.
pub fn evaluate_dense_dir(
    run: &DenseRunConfig,
    model: &DenseModel,
    data: &std::path::Path,
    test: Vec<String>,
    lot: &dlp_data::Lot,
    max_samples: Option<usize>,
) -> Result<crate::eval::Evaluation> {
    let (baseline, stride, batch) = (&run.baseline, run.samples.stride_frames, run.train.batch_size);
    crate::eval::evaluate_dir_with(run, data, test, lot, max_samples, &|scenes, renderer, samples| {
        rank_dense_by_label(model, scenes, renderer, samples, baseline, stride, batch)
    })
}
