//! `cargo xtask train-intent --data DIR --out RUN_DIR [--preset P] [--epochs N] [--max-samples K] [--resume] ...`:
//! trains the intent CNN on the scenes of a folder.
//!
//! Scenes are split by scene name ([`SceneSplit`], recorded in `config.json`); samples are every incoming vehicle
//! on the 0.4 s grid ([`intent::dataset::scene_samples`]); every candidate of a training group is one BCE item
//! (image rendered on the fly on worker threads by [`Prefetcher`]). Adam (lr 1e-3), batch 32; after each epoch the
//! validation groups are ranked and early stopping watches top-1. The run folder holds `config.json`,
//! `model.safetensors` (the best epoch's weights), `log.csv`, `curves.png`, and the resume state:
//! `ckpt/weights-{e}.safetensors`, `ckpt/optimizer-{e}.safetensors` and `state.json` (written last, so it
//! always names a complete pair). Every random draw (shuffle, dropout, initialisation) comes from `--seed` and the
//! epoch number, so `--resume` continues an interrupted run exactly.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use dlp_data::split::{SceneSplit, SplitConfig};
use dlp_data::{Lot, Scene};
use intent::dataset::{candidate_item, group_inputs, pose_history, scene_samples, Sample, SampleConfig};
use intent::{bce_with_logits, group_softmax_loss, GroupSpan, IntentConfig, IntentModel};
use training::checkpoint::{
    load_tensors, load_varmap, load_varmap_checked, save_tensors, save_varmap, save_varmap_with_config,
};
use training::device::DeviceSpec;
use training::loader::Prefetcher;
use training::optim::{named_vars, Adam, AdamConfig, Optimizer};
use metrics::topk::TopKAccumulator;
use physics::{Ekf, EkfConfig, IntentBaseline};
use raster::Renderer;
use serde::{Deserialize, Serialize};

use crate::fsio::write_atomic;
use crate::runlog::{plot_curves, progress_bar, write_config, CsvLog};

/// Arguments of `train-intent`.
#[derive(clap::Args, Clone, Debug)]
pub(crate) struct Args {
    /// Folder of DLP scenes (`<NAME>_scene.json`, ...), e.g. from `cargo xtask synth`.
    #[arg(long)]
    pub(crate) data: PathBuf,
    /// Run folder (created).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Model preset: paper, reference or cpu.
    #[arg(long, default_value = "cpu")]
    pub(crate) preset: String,
    /// An `IntentConfig` JSON file used instead of the preset.
    #[arg(long)]
    pub(crate) config: Option<PathBuf>,
    /// Maximum number of epochs.
    #[arg(long, default_value_t = 30, value_parser = crate::cli::positive_count)]
    pub(crate) epochs: usize,
    /// At most this many training groups (a seeded random subset).
    #[arg(long)]
    pub(crate) max_samples: Option<usize>,
    /// At most this many validation groups (a seeded random subset).
    #[arg(long, default_value_t = 1500, value_parser = crate::cli::positive_count)]
    pub(crate) max_val_samples: usize,
    /// With `--max-samples`, the share of the training groups drawn from groups labelled with a spot (as far as
    /// there are): rebalances the data when most groups are "bypass" (validation and test keep their natural mix).
    #[arg(long)]
    pub(crate) spot_share: Option<f64>,
    /// Batch size (candidate images).
    #[arg(long, default_value_t = 32, value_parser = crate::cli::positive_count)]
    pub(crate) batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3, value_parser = crate::cli::positive_finite)]
    pub(crate) lr: f64,
    /// Loss: `bce` (the paper's: each candidate image alone, batches of shuffled images) or `group-softmax`
    /// (listwise: softmax cross-entropy over each group's candidates, batches of whole groups).
    #[arg(long, default_value = "bce")]
    pub(crate) loss: String,
    /// Stop after this many epochs without a better validation top-1.
    #[arg(long, default_value_t = 5)]
    pub(crate) patience: usize,
    /// Seed of the split, the shuffles, dropout and initialisation.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Share of scenes for validation.
    #[arg(long, default_value_t = 0.2, value_parser = crate::cli::fraction)]
    pub(crate) val_fraction: f64,
    /// Share of scenes held out for testing.
    #[arg(long, default_value_t = 0.2, value_parser = crate::cli::fraction)]
    pub(crate) test_fraction: f64,
    /// Image-rendering worker threads.
    #[arg(long, default_value_t = 1, value_parser = crate::cli::positive_count)]
    pub(crate) workers: usize,
    /// Device to train on: cpu, cuda or cuda:N (CUDA needs a build with `--features cuda`). Not part of the
    /// run's config: a run may be resumed on another device. Images are rendered on the CPU either way.
    #[arg(long, default_value = "cpu")]
    pub(crate) device: DeviceSpec,
    /// Continue the run in `--out` from its last finished epoch (its config.json wins over the other flags, except
    /// `--epochs`).
    #[arg(long)]
    pub(crate) resume: bool,
}

/// Training settings that shape the result (saved in config.json).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct TrainSettings {
    pub(crate) epochs: usize,
    pub(crate) max_samples: Option<usize>,
    pub(crate) max_val_samples: usize,
    /// Share of spot-labelled training groups (see `--spot-share`); `None`: the natural mix.
    #[serde(default)]
    pub(crate) spot_share: Option<f64>,
    pub(crate) batch_size: usize,
    /// The loss (runs written before it existed read as BCE).
    #[serde(default)]
    pub(crate) loss: IntentLoss,
    pub(crate) adam: AdamConfig,
    pub(crate) patience: usize,
    pub(crate) seed: u64,
}

/// The training loss of the intent CNN.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum IntentLoss {
    /// Binary cross-entropy of each candidate image against 1 (taken) or 0 (the paper's).
    #[default]
    Bce,
    /// Softmax cross-entropy over each group's candidates ([`intent::group_softmax_loss`]).
    GroupSoftmax,
}

impl IntentLoss {
    /// Parses a `--loss` value.
    pub(crate) fn parse(name: &str) -> anyhow::Result<Self> {
        match name {
            "bce" => Ok(IntentLoss::Bce),
            "group-softmax" => Ok(IntentLoss::GroupSoftmax),
            _ => bail!("unknown --loss `{name}` (known: bce, group-softmax)"),
        }
    }
}

/// The physics baseline of the evaluation, fitted on the training groups.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct BaselineSettings {
    pub(crate) ekf: EkfConfig,
    /// History poses before the current one.
    pub(crate) history_steps: usize,
    /// Propagated steps.
    pub(crate) horizon_steps: usize,
    pub(crate) dt_s: f64,
    /// Softmax temperature fitted on the training groups, m.
    pub(crate) temperature_m: f64,
    /// The bypass candidate's constant distance, fitted on the training groups, m.
    pub(crate) bypass_distance_m: f64,
    /// Groups the temperature was fitted on.
    pub(crate) fitted_on_groups: usize,
}

impl BaselineSettings {
    /// Checks every field (a hand-edited config must not give a silent or unnamed failure later).
    pub(crate) fn validate(&self) -> anyhow::Result<()> {
        self.ekf.validate().context("baseline.ekf")?;
        if self.history_steps == 0 || self.horizon_steps == 0 {
            bail!(
                "baseline: history_steps ({}) and horizon_steps ({}) must be at least 1",
                self.history_steps,
                self.horizon_steps
            );
        }
        for (field, v) in [
            ("dt_s", self.dt_s),
            ("temperature_m", self.temperature_m),
            ("bypass_distance_m", self.bypass_distance_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                bail!("baseline.{field}: {v} is not positive and finite");
            }
        }
        Ok(())
    }
}

/// `config.json` of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct RunConfig {
    pub(crate) model: IntentConfig,
    pub(crate) samples: SampleConfig,
    pub(crate) split_config: SplitConfig,
    pub(crate) split: SceneSplit,
    pub(crate) train: TrainSettings,
    pub(crate) baseline: BaselineSettings,
    /// The data folder trained on (informative).
    pub(crate) data: String,
}

/// `state.json`: where a run stands after its last finished epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TrainState {
    epochs_done: usize,
    /// Validation top-1 + 1e-6 · top-3 of the best epoch (the early-stopping score).
    best_val_top1: f64,
    best_epoch: usize,
    bad_epochs: usize,
    stopped_early: bool,
}

const LOG_HEADER: [&str; 8] = [
    "epoch",
    "train_loss",
    "val_top1",
    "val_top3",
    "val_top5",
    "val_groups",
    "seconds",
    "images_per_s",
];

/// A SplitMix64 step: the one mixing function of this module's seeds.
pub(crate) fn mix(seed: u64, salt: u64) -> u64 {
    let mut z = seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seeded Fisher-Yates shuffle.
pub(crate) fn shuffle<T>(v: &mut [T], seed: u64) {
    let mut state = seed;
    for i in (1..v.len()).rev() {
        state = mix(state, i as u64 + 1);
        let j = (state % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
}

/// The scenes of a folder, by name (the prefix of `<NAME>_scene.json`), sorted.
pub(crate) fn load_scenes(dir: &Path) -> anyhow::Result<Vec<(String, Scene)>> {
    let mut names = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let e = e.with_context(|| format!("reading {}", dir.display()))?;
        if let Some(n) = e.file_name().to_str().and_then(|n| n.strip_suffix("_scene.json")) {
            names.push(n.to_string());
        }
    }
    names.sort();
    if names.is_empty() {
        bail!("{}: no `<NAME>_scene.json` files", dir.display());
    }
    let opts = dlp_data::LoadOptions::default();
    let loaded: Vec<anyhow::Result<(String, Scene)>> = {
        use rayon::prelude::*;
        names
            .par_iter()
            .map(|n| {
                let prefix = dir.join(n);
                let (scene, _) = dlp_data::dataset::load_scene(&prefix, &opts)
                    .with_context(|| format!("loading scene {}", prefix.display()))?;
                Ok((n.clone(), scene))
            })
            .collect()
    };
    loaded.into_iter().collect()
}

/// Samples of the named scenes (indices into `scenes`), in scene order.
pub(crate) fn samples_of(
    scenes: &[(String, Scene)],
    names: &[String],
    renderer: &Renderer<'_>,
    cfg: &SampleConfig,
) -> anyhow::Result<Vec<Sample>> {
    use rayon::prelude::*;
    let per: Vec<anyhow::Result<Vec<Sample>>> = scenes
        .par_iter()
        .enumerate()
        .filter(|(_, (n, _))| names.contains(n))
        .map(|(i, (n, s))| scene_samples(i, s, renderer, cfg).with_context(|| format!("sampling scene {n}")))
        .collect();
    Ok(per.into_iter().collect::<anyhow::Result<Vec<_>>>()?.concat())
}

/// A seeded subset of at most `max` samples, in their original order.
pub(crate) fn subset(mut samples: Vec<Sample>, max: Option<usize>, seed: u64) -> Vec<Sample> {
    let Some(max) = max.filter(|&m| m < samples.len()) else {
        return samples;
    };
    let mut idx: Vec<usize> = (0..samples.len()).collect();
    shuffle(&mut idx, seed);
    let mut keep = idx[..max].to_vec();
    keep.sort_unstable();
    let mut out = Vec::with_capacity(max);
    for (i, s) in samples.drain(..).enumerate() {
        if keep.binary_search(&i).is_ok() {
            out.push(s);
        }
    }
    out
}

/// A seeded subset of at most `max` samples of which `share` (as far as there are) are labelled with a spot and
/// the rest bypass, in their original order.
pub(crate) fn balanced_subset(samples: Vec<Sample>, max: usize, share: f64, seed: u64) -> anyhow::Result<Vec<Sample>> {
    if !(0.0..=1.0).contains(&share) {
        bail!("--spot-share must lie in [0, 1], got {share}");
    }
    let (spot, bypass): (Vec<Sample>, Vec<Sample>) = samples.into_iter().partition(|s| !s.is_bypass());
    let n_spot = ((max as f64 * share).round() as usize).min(spot.len());
    let n_bypass = (max - n_spot).min(bypass.len());
    let mut out = subset(spot, Some(n_spot), mix(seed, 1));
    out.extend(subset(bypass, Some(n_bypass), mix(seed, 2)));
    out.sort_by_key(|s| (s.scene, s.frame_index));
    Ok(out)
}

/// The baseline's distances of every candidate of a sample: each spot centre's distance to the EKF path, then
/// the bypass candidate's, the constant `bypass_distance_m` (bypass wins when no spot lies within that distance
/// of the path; lane exits sit at the window's edge, far beyond a 4 s path, so their distance says nothing).
pub(crate) fn baseline_distances(
    b: &BaselineSettings,
    scene: &Scene,
    sample: &Sample,
    stride_frames: usize,
) -> anyhow::Result<Vec<f64>> {
    let history = pose_history(scene, sample.instance, b.history_steps, stride_frames)?;
    let baseline = IntentBaseline {
        ekf: Ekf::new(b.ekf)?,
        horizon_steps: b.horizon_steps,
        dt_s: b.dt_s,
        temperature_m: b.temperature_m,
    };
    let spots: Vec<[f64; 2]> = sample.spots.iter().map(|s| [s.position_m.x, s.position_m.y]).collect();
    let mut d = baseline.distances(&history, &spots).with_context(|| {
        format!(
            "EKF baseline of instance {} (frame {}) of scene {}",
            sample.instance,
            sample.frame_index,
            scene.paths().scene.display()
        )
    })?;
    d.push(b.bypass_distance_m);
    Ok(d)
}

/// Fits the baseline on labelled groups by maximum likelihood: for each bypass distance on a 0.25 m grid in
/// `[0.25, 15]` m the temperature is fitted ([`physics::fit_temperature`]); the pair with the highest
/// log-likelihood wins (ties to the smaller distance).
fn fit_baseline(scenes: &[(String, Scene)], samples: &[Sample], run: &RunConfig) -> anyhow::Result<BaselineSettings> {
    let mut b = run.baseline.clone();
    let spot_d: Vec<(Vec<f64>, usize)> = samples
        .iter()
        .map(|s| {
            let mut d = baseline_distances(&b, &scenes[s.scene].1, s, run.samples.stride_frames)?;
            d.pop();
            Ok((d, s.label))
        })
        .collect::<anyhow::Result<_>>()?;
    b.fitted_on_groups = spot_d.len();
    if spot_d.is_empty() {
        return Ok(b);
    }
    let mut best: Option<(f64, f64, f64)> = None;
    for i in 1..=60 {
        let db = 0.25 * f64::from(i);
        let groups: Vec<(Vec<f64>, usize)> = spot_d
            .iter()
            .map(|(d, l)| {
                let mut d = d.clone();
                d.push(db);
                (d, *l)
            })
            .collect();
        let t = physics::fit_temperature(&groups)?;
        let ll = physics::log_likelihood(&groups, t)?;
        if best.is_none_or(|(_, _, b)| ll > b) {
            best = Some((db, t, ll));
        }
    }
    if let Some((db, t, _)) = best {
        b.bypass_distance_m = db;
        b.temperature_m = t;
    }
    Ok(b)
}

/// Top-k (k = 1..5) of the model's normalised scores over groups.
pub(crate) fn rank_groups(
    model: &IntentModel,
    scenes: &[(String, Scene)],
    renderer: &Renderer<'_>,
    samples: &[Sample],
) -> anyhow::Result<TopKAccumulator> {
    Ok(rank_groups_by_label(model, scenes, renderer, samples)?.all)
}

/// Top-1..5 over all groups, and over the groups whose label is a spot (not the bypass candidate).
pub(crate) struct TopKByLabel {
    /// Every group.
    pub(crate) all: TopKAccumulator,
    /// The spot-labelled groups.
    pub(crate) spots: TopKAccumulator,
    /// The 0-based rank of the label in each group, in push order (ties pessimistic, as `metrics::rank_of_label`).
    pub(crate) ranks: Vec<usize>,
}

impl TopKByLabel {
    pub(crate) fn new() -> Self {
        TopKByLabel {
            all: TopKAccumulator::new(5),
            spots: TopKAccumulator::new(5),
            ranks: Vec::new(),
        }
    }

    /// Adds the candidate probabilities `p` of group `s`.
    pub(crate) fn push(&mut self, p: &[f64], s: &Sample) -> anyhow::Result<()> {
        let rank = self.all.push(p, s.label)?;
        self.ranks.push(rank);
        if !s.is_bypass() {
            self.spots.push_rank(rank);
        }
        Ok(())
    }
}

/// [`rank_groups`], split by label kind.
pub(crate) fn rank_groups_by_label(
    model: &IntentModel,
    scenes: &[(String, Scene)],
    renderer: &Renderer<'_>,
    samples: &[Sample],
) -> anyhow::Result<TopKByLabel> {
    let mut acc = TopKByLabel::new();
    for s in samples {
        let g = group_inputs(&scenes[s.scene].1, renderer, model.config(), s)?;
        let logits = model.score_group_shared(&g.base, &g.painted, &g.features)?;
        let logits: Vec<f64> = logits.iter().map(|&x| f64::from(x)).collect();
        acc.push(&intent::probs::probabilities(&logits, model.config().normalisation), s)?;
    }
    Ok(acc)
}

/// A model built on `vm` (its variables on `device`) with the dropout seed of `epoch`.
fn model_for_epoch(
    cfg: &IntentConfig,
    vm: &VarMap,
    seed: u64,
    epoch: usize,
    device: &Device,
) -> anyhow::Result<IntentModel> {
    let mut c = cfg.clone();
    c.conv.dropout_seed = mix(seed, 0xD50 + epoch as u64);
    Ok(IntentModel::new(&c, VarBuilder::from_varmap(vm, DType::F32, device))?)
}

/// Loads the model of a run folder (its `config.json` and `model.safetensors`).
pub(crate) fn load_run(run_dir: &Path) -> anyhow::Result<(RunConfig, IntentModel)> {
    let path = run_dir.join("config.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let run: RunConfig = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    run.model.validate().with_context(|| format!("{}", path.display()))?;
    run.baseline.validate().with_context(|| format!("{}", path.display()))?;
    let vm = VarMap::new();
    let model = IntentModel::new(&run.model, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    load_varmap_checked(&vm, &run_dir.join("model.safetensors"), &run.model)?;
    Ok((run, model))
}

struct Batch {
    images: Vec<f32>,
    features: Vec<f32>,
    targets: Vec<f32>,
    /// The whole groups in the batch (consecutive candidates of one sample covering its group).
    spans: Vec<GroupSpan>,
}

/// One epoch's batches of `(sample, candidate)` items, shuffled from `seed`.
///
/// - BCE: every candidate image of every group, shuffled, in batches of `batch_size` (a last batch of one image is
///   dropped: batch norm needs two).
/// - Group softmax: the groups shuffled, then packed whole and in order into batches of at most `batch_size`
///   images (a group larger than that makes a batch alone; every group has at least two candidates).
fn epoch_batches(samples: &[Sample], loss: IntentLoss, batch_size: usize, seed: u64) -> Vec<Vec<(usize, usize)>> {
    let group = |i: usize| (0..samples[i].group_size()).map(move |k| (i, k));
    match loss {
        IntentLoss::Bce => {
            let mut order: Vec<(usize, usize)> = (0..samples.len()).flat_map(group).collect();
            shuffle(&mut order, seed);
            order
                .chunks(batch_size)
                .filter(|c| c.len() > 1)
                .map(<[(usize, usize)]>::to_vec)
                .collect()
        }
        IntentLoss::GroupSoftmax => {
            let mut order: Vec<usize> = (0..samples.len()).collect();
            shuffle(&mut order, seed);
            let mut out: Vec<Vec<(usize, usize)>> = Vec::new();
            let mut cur: Vec<(usize, usize)> = Vec::new();
            for i in order {
                if !cur.is_empty() && cur.len() + samples[i].group_size() > batch_size {
                    out.push(std::mem::take(&mut cur));
                }
                cur.extend(group(i));
            }
            if !cur.is_empty() {
                out.push(cur);
            }
            out
        }
    }
}

/// Renders a batch: each run of consecutive items of one sample from one rendering of its group (a single item
/// alone); a run that covers its whole group becomes a [`GroupSpan`].
fn render_batch(
    scenes: &[(String, Scene)],
    renderer: &Renderer<'_>,
    cfg: &IntentConfig,
    samples: &[Sample],
    items: &[(usize, usize)],
) -> anyhow::Result<Batch> {
    let (s_px, f_len) = (cfg.image_size_px(), cfg.features.len());
    let mut batch = Batch {
        images: Vec::with_capacity(items.len() * 3 * s_px * s_px),
        features: Vec::with_capacity(items.len() * f_len),
        targets: Vec::with_capacity(items.len()),
        spans: Vec::new(),
    };
    let mut start = 0;
    while start < items.len() {
        let i = items[start].0;
        let len = items[start..].iter().take_while(|it| it.0 == i).count();
        let run = &items[start..start + len];
        let s = &samples[i];
        let scene = &scenes[s.scene].1;
        if len == 1 {
            let (img, f, y) = candidate_item(scene, renderer, cfg, s, run[0].1)?;
            batch.images.extend_from_slice(&img);
            batch.features.extend_from_slice(&f);
            batch.targets.push(y);
        } else {
            let g = group_inputs(scene, renderer, cfg, s)?;
            for &(_, k) in run {
                let img = g.painted.get(k).unwrap_or(&g.base);
                batch.images.extend_from_slice(&img.to_chw_f32());
                batch
                    .features
                    .extend_from_slice(&g.features[k * f_len..(k + 1) * f_len]);
                batch.targets.push(if k == s.label { 1.0 } else { 0.0 });
            }
        }
        if run.iter().map(|it| it.1).eq(0..s.group_size()) {
            batch.spans.push(GroupSpan {
                start,
                len,
                label: s.label,
            });
        }
        start += len;
    }
    Ok(batch)
}

pub(crate) fn run(args: &Args) -> anyhow::Result<()> {
    let summary = train(args)?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// Trains; returns a summary (best epoch, its validation top-1, epochs run).
pub(crate) fn train(args: &Args) -> anyhow::Result<serde_json::Value> {
    // Before anything is written: a device this build or machine cannot open stops the run here.
    let device = args.device.open()?;
    std::fs::create_dir_all(args.out.join("ckpt")).with_context(|| format!("creating {}", args.out.display()))?;
    let scenes = Arc::new(load_scenes(&args.data)?);
    let names: Vec<String> = scenes.iter().map(|(n, _)| n.clone()).collect();
    let config_path = args.out.join("config.json");
    let state_path = args.out.join("state.json");
    let resuming = args.resume && state_path.exists();

    let mut run = if resuming || (args.resume && config_path.exists()) {
        let text =
            std::fs::read_to_string(&config_path).with_context(|| format!("reading {}", config_path.display()))?;
        let mut run: RunConfig =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", config_path.display()))?;
        run.train.epochs = args.epochs;
        run
    } else {
        let mut model: IntentConfig = match &args.config {
            Some(p) => {
                let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
                serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?
            }
            None => IntentConfig::preset(&args.preset)?,
        };
        let loss = IntentLoss::parse(&args.loss)?;
        // The loss decides how the trained logits are read as probabilities.
        model.normalisation = match loss {
            IntentLoss::Bce => intent::Normalisation::Sigmoid,
            IntentLoss::GroupSoftmax => intent::Normalisation::Softmax,
        };
        model.validate()?;
        if args.batch_size < 2 {
            bail!("--batch-size must be at least 2 (batch norm), got {}", args.batch_size);
        }
        let split_config = SplitConfig {
            val_fraction: args.val_fraction,
            test_fraction: args.test_fraction,
            seed: args.seed,
        };
        RunConfig {
            model,
            samples: SampleConfig::default(),
            split: SceneSplit::new(&names, &split_config),
            split_config,
            train: TrainSettings {
                epochs: args.epochs,
                max_samples: args.max_samples,
                max_val_samples: args.max_val_samples,
                spot_share: args.spot_share,
                batch_size: args.batch_size,
                loss,
                adam: AdamConfig {
                    lr: args.lr,
                    ..AdamConfig::default()
                },
                patience: args.patience,
                seed: args.seed,
            },
            baseline: BaselineSettings {
                ekf: EkfConfig::default(),
                history_steps: 9,
                horizon_steps: 10,
                dt_s: 0.4,
                temperature_m: 1.0,
                bypass_distance_m: 5.0,
                fitted_on_groups: 0,
            },
            data: args.data.display().to_string(),
        }
    };
    for n in run.split.train.iter().chain(&run.split.val) {
        if !names.contains(n) {
            bail!("scene {n} of the run's split is not in {}", args.data.display());
        }
    }
    if run.split.train.is_empty() {
        bail!("no training scenes: {} scenes in {}", names.len(), args.data.display());
    }
    let cfg = run.model.clone();
    let seed = run.train.seed;
    let lot: &'static Lot = Box::leak(Box::new(Lot::dlp()));
    let renderer = Arc::new(Renderer::new(lot, cfg.raster.clone())?);
    let all_train = samples_of(&scenes, &run.split.train, &renderer, &run.samples)?;
    let train_samples = Arc::new(match (run.train.spot_share, run.train.max_samples) {
        (Some(share), Some(max)) => balanced_subset(all_train, max, share, mix(seed, 0x5A))?,
        _ => subset(all_train, run.train.max_samples, mix(seed, 0x5A)),
    });
    let val_samples = subset(
        samples_of(&scenes, &run.split.val, &renderer, &run.samples)?,
        Some(run.train.max_val_samples),
        mix(seed, 0x5B),
    );
    if train_samples.is_empty() {
        bail!("the training scenes hold no samples");
    }
    if val_samples.is_empty() {
        bail!(
            "the validation scenes {:?} hold no groups: early stopping and the best epoch need them (more scenes, \
             or a larger --val-fraction)",
            run.split.val
        );
    }
    if !resuming {
        run.baseline = fit_baseline(&scenes, &train_samples, &run)?;
        write_config(&args.out, &run)?;
    }
    eprintln!(
        "train-intent: {} train / {} val / {} test scenes; {} train groups ({} images), {} val groups; \
         baseline temperature {:.3} m, bypass distance {:.2} m",
        run.split.train.len(),
        run.split.val.len(),
        run.split.test.len(),
        train_samples.len(),
        train_samples.iter().map(Sample::group_size).sum::<usize>(),
        val_samples.len(),
        run.baseline.temperature_m,
        run.baseline.bypass_distance_m
    );

    let vm = VarMap::new();
    // Creates the variables (each epoch rebuilds the model on them with its own dropout seed).
    model_for_epoch(&cfg, &vm, seed, 0, &device)?;
    training::init::init_uniform_fan_in(&vm, mix(seed, 0x1417))?;
    let mut opt = Adam::new(named_vars(&vm), run.train.adam)?;
    let log_path = args.out.join("log.csv");
    let (mut state, mut log) = if resuming {
        let text = std::fs::read_to_string(&state_path).with_context(|| format!("reading {}", state_path.display()))?;
        let state: TrainState =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", state_path.display()))?;
        let e = state.epochs_done;
        load_varmap(&vm, &args.out.join(format!("ckpt/weights-{e}.safetensors")))?;
        opt.load_state(&load_tensors(
            &args.out.join(format!("ckpt/optimizer-{e}.safetensors")),
            &Device::Cpu,
        )?)?;
        let mut log = CsvLog::load(&log_path, &LOG_HEADER)?;
        log.truncate(e)?;
        eprintln!("train-intent: resuming after epoch {e}");
        (state, log)
    } else {
        (
            TrainState {
                epochs_done: 0,
                best_val_top1: f64::NEG_INFINITY,
                best_epoch: 0,
                bad_epochs: 0,
                stopped_early: false,
            },
            CsvLog::new(&log_path, &LOG_HEADER),
        )
    };

    let (s_px, f_len, bsz) = (cfg.image_size_px(), cfg.features.len(), run.train.batch_size);
    let loss_kind = run.train.loss;
    while state.epochs_done < run.train.epochs && !state.stopped_early {
        let epoch = state.epochs_done + 1;
        let model = model_for_epoch(&cfg, &vm, seed, epoch, &device)?;
        let batches = Arc::new(epoch_batches(
            &train_samples,
            loss_kind,
            bsz,
            mix(seed, 0xE0 + epoch as u64),
        ));
        let n_batches = batches.len();
        let (sc, rd, ts, cf, bs) = (
            scenes.clone(),
            renderer.clone(),
            train_samples.clone(),
            cfg.clone(),
            batches.clone(),
        );
        let loader = Prefetcher::new(n_batches, args.workers.max(1), 4, move |b| -> anyhow::Result<Batch> {
            render_batch(&sc, &rd, &cf, &ts, &bs[b])
        });
        let pb = progress_bar(n_batches as u64, &format!("epoch {epoch}/{}", run.train.epochs));
        let started = Instant::now();
        let (mut loss_sum, mut seen) = (0f64, 0usize);
        for batch in loader {
            let batch = batch?;
            let n = batch.targets.len();
            let x = Tensor::from_vec(batch.images, (n, 3, s_px, s_px), &device)?;
            let f = Tensor::from_vec(batch.features, (n, f_len), &device)?;
            let y = Tensor::from_vec(batch.targets, n, &device)?;
            let logits = model.forward_t(&x, &f, true)?;
            let loss = match loss_kind {
                IntentLoss::Bce => bce_with_logits(&logits, &y)?,
                IntentLoss::GroupSoftmax => group_softmax_loss(&logits, &batch.spans)?,
            };
            let grads = loss.backward()?;
            opt.step(&grads)?;
            loss_sum += f64::from(loss.to_scalar::<f32>()?) * n as f64;
            seen += n;
            pb.inc(1);
        }
        pb.finish_and_clear();
        if seen == 0 {
            bail!("epoch {epoch}: the loader produced no batch");
        }
        let train_s = started.elapsed().as_secs_f64();
        let acc = rank_groups(&model, &scenes, &renderer, &val_samples)?.accuracies();
        let val = |k: usize| acc.get(k - 1).map_or(f64::NAN, |p| p.value);
        let top1 = val(1);
        let seconds = started.elapsed().as_secs_f64();
        log.push(vec![
            epoch as f64,
            loss_sum / seen as f64,
            top1,
            val(3),
            val(5),
            val_samples.len() as f64,
            seconds,
            seen as f64 / train_s,
        ])?;
        eprintln!(
            "epoch {epoch}: train loss {:.4}, val top-1 {top1:.4} top-3 {:.4} ({} groups), {:.0} images/s, {seconds:.0} s",
            loss_sum / seen as f64,
            val(3),
            val_samples.len(),
            seen as f64 / train_s
        );
        // Early stopping on validation top-1, ties broken by top-3 (a top-1 that only counts the majority class
        // ties for many epochs); without validation groups the last epoch is the best.
        let score = if top1.is_finite() {
            top1 + 1e-6 * val(3)
        } else {
            -(epoch as f64)
        };
        if score > state.best_val_top1 || !top1.is_finite() {
            state.best_val_top1 = score;
            state.best_epoch = epoch;
            state.bad_epochs = 0;
            save_varmap_with_config(&vm, &run.model, &args.out.join("model.safetensors"))?;
        } else {
            state.bad_epochs += 1;
            state.stopped_early = state.bad_epochs >= run.train.patience;
        }
        save_varmap(&vm, &args.out.join(format!("ckpt/weights-{epoch}.safetensors")))?;
        save_tensors(
            &opt.state_tensors()?,
            &args.out.join(format!("ckpt/optimizer-{epoch}.safetensors")),
        )?;
        state.epochs_done = epoch;
        write_atomic(&state_path, serde_json::to_string_pretty(&state)?.as_bytes())?;
        for old in [epoch.saturating_sub(1)].into_iter().filter(|&e| e > 0) {
            for f in [
                format!("ckpt/weights-{old}.safetensors"),
                format!("ckpt/optimizer-{old}.safetensors"),
            ] {
                let p = args.out.join(f);
                if p.exists() {
                    std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
                }
            }
        }
        plot_curves(
            &args.out.join("curves.png"),
            "intent training",
            "epoch",
            &[
                ("train loss", log.series("train_loss")?),
                ("val top-1", log.series("val_top1")?),
                ("val top-3", log.series("val_top3")?),
            ],
        )?;
    }
    Ok(serde_json::json!({
        "best_epoch": state.best_epoch,
        "best_val_top1": state.best_val_top1,
        "epochs_done": state.epochs_done,
        "stopped_early": state.stopped_early,
        "train_groups": train_samples.len(),
        "val_groups": val_samples.len(),
        "device": args.device.to_string(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("xtask-train-intent-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// Three one-minute generated scenes.
    fn data(dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir)?;
        let cfg = dlp_synth::SynthConfig {
            duration_s: 60.0,
            ..dlp_synth::SynthConfig::with_seed(3)
        };
        for i in 1..=3 {
            let out = dlp_synth::generate_scene(&cfg, &Lot::dlp(), i)?;
            out.scene.save_json(dir.join(&out.stats.name))?;
        }
        Ok(())
    }

    fn tiny_args(data: &Path, out: &Path, cfg: &Path, epochs: usize) -> Args {
        Args {
            data: data.to_path_buf(),
            out: out.to_path_buf(),
            preset: "cpu".into(),
            config: Some(cfg.to_path_buf()),
            epochs,
            max_samples: Some(12),
            max_val_samples: 8,
            spot_share: Some(0.5),
            batch_size: 8,
            lr: 1e-3,
            loss: "bce".into(),
            patience: 10,
            seed: 5,
            val_fraction: 0.34,
            test_fraction: 0.0,
            workers: 1,
            device: DeviceSpec::Cpu,
            resume: false,
        }
    }

    #[test]
    fn balanced_subset_draws_the_asked_share_of_spot_groups() -> anyhow::Result<()> {
        let root = tmp("balance");
        let d = root.join("data");
        data(&d)?;
        let scenes = load_scenes(&d)?;
        let names: Vec<String> = scenes.iter().map(|(n, _)| n.clone()).collect();
        let lot = Lot::dlp();
        let renderer = Renderer::new(&lot, IntentConfig::preset("cpu")?.raster)?;
        let all = samples_of(&scenes, &names, &renderer, &SampleConfig::default())?;
        let spots = all.iter().filter(|s| !s.is_bypass()).count();
        let bypass = all.len() - spots;
        assert!(spots >= 2 && bypass >= 2, "{spots} spot and {bypass} bypass groups");
        let max = (2 * spots.min(bypass)).min(20);
        let b = balanced_subset(all.clone(), max, 0.5, 9)?;
        assert_eq!(b.len(), max);
        assert_eq!(b.iter().filter(|s| !s.is_bypass()).count(), max / 2);
        // Deterministic, and a share beyond the available spot groups takes them all.
        assert_eq!(b, balanced_subset(all.clone(), max, 0.5, 9)?);
        let all_spots = balanced_subset(all.clone(), all.len(), 1.0, 9)?;
        assert_eq!(all_spots.iter().filter(|s| !s.is_bypass()).count(), spots);
        assert!(balanced_subset(all, 4, 1.5, 9).is_err());
        std::fs::remove_dir_all(&root)?;
        Ok(())
    }

    /// Asserts that runs `a` and `b` hold bit-identical weights after `epoch`; returns `a`'s.
    fn same_weights(a: &Path, b: &Path, epoch: usize) -> anyhow::Result<HashMap<String, Tensor>> {
        let file = format!("ckpt/weights-{epoch}.safetensors");
        let wa = load_tensors(&a.join(&file), &Device::Cpu)?;
        let wb = load_tensors(&b.join(&file), &Device::Cpu)?;
        assert_eq!(wa.len(), wb.len());
        for (name, t) in &wa {
            let u = wb.get(name).ok_or_else(|| anyhow::anyhow!("{name} missing"))?;
            let diff = (t - u)?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()?;
            assert_eq!(diff, 0.0, "{name} differs by {diff}");
        }
        Ok(wa)
    }

    /// A tiny model config (32 px pictures) written to `root/tiny.json`.
    fn tiny_config(root: &Path) -> anyhow::Result<(IntentConfig, PathBuf)> {
        let mut cfg = IntentConfig::preset("cpu")?;
        cfg.raster.size_px = 32;
        cfg.raster.resolution_m_per_px = 1.25;
        cfg.raster.spot_window_half_px = 1;
        cfg.raster.tail_steps = 2;
        let path = root.join("tiny.json");
        std::fs::write(&path, serde_json::to_string(&cfg)?)?;
        Ok((cfg, path))
    }

    #[test]
    fn group_softmax_run_resumes_exactly_and_reads_its_logits_as_softmax() -> anyhow::Result<()> {
        let root = tmp("group-loss");
        let d = root.join("data");
        data(&d)?;
        let (_, cfg_path) = tiny_config(&root)?;
        let args = |out: &Path, epochs: usize| Args {
            loss: "group-softmax".into(),
            ..tiny_args(&d, out, &cfg_path, epochs)
        };
        layers::threads::single_threaded(|| -> anyhow::Result<()> {
            let (a, b) = (root.join("a"), root.join("b"));
            train(&args(&a, 2))?;
            train(&args(&b, 1))?;
            train(&Args {
                resume: true,
                ..args(&b, 2)
            })?;
            same_weights(&a, &b, 2)?;
            let (run, model) = load_run(&a)?;
            assert_eq!(run.train.loss, IntentLoss::GroupSoftmax);
            assert_eq!(model.config().normalisation, intent::Normalisation::Softmax);
            // The same run under BCE trains other weights.
            let c = root.join("c");
            train(&Args {
                loss: "bce".into(),
                ..args(&c, 2)
            })?;
            let wc = load_tensors(&c.join("ckpt/weights-2.safetensors"), &Device::Cpu)?;
            let wb = load_tensors(&b.join("ckpt/weights-2.safetensors"), &Device::Cpu)?;
            let w = "fc1.weight";
            let diff = (&wc[w] - &wb[w])?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()?;
            assert!(diff > 0.0, "the loss changed nothing");
            assert_eq!(load_run(&c)?.1.config().normalisation, intent::Normalisation::Sigmoid);
            // The weights record their config: read under the other normalisation, they are refused.
            let path = c.join("config.json");
            let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path)?)?;
            v["model"]["normalisation"] = serde_json::json!("softmax");
            std::fs::write(&path, v.to_string())?;
            let err = match load_run(&c) {
                Ok(_) => panic!("another normalisation was accepted"),
                Err(e) => format!("{e:#}"),
            };
            assert!(err.contains("normalisation: \"sigmoid\" (weights)"), "{err}");
            Ok(())
        })?;
        let _ = std::fs::remove_dir_all(&root);
        Ok(())
    }

    #[test]
    fn resumed_run_equals_uninterrupted_run() -> anyhow::Result<()> {
        let root = tmp("resume");
        let d = root.join("data");
        data(&d)?;
        let (cfg, cfg_path) = tiny_config(&root)?;
        layers::threads::single_threaded(|| -> anyhow::Result<()> {
            let a = root.join("a");
            train(&tiny_args(&d, &a, &cfg_path, 2))?;
            let b = root.join("b");
            train(&tiny_args(&d, &b, &cfg_path, 1))?;
            let mut resume = tiny_args(&d, &b, &cfg_path, 2);
            resume.resume = true;
            train(&resume)?;
            let wa = same_weights(&a, &b, 2)?;
            let la = std::fs::read_to_string(a.join("log.csv"))?;
            let lb = std::fs::read_to_string(b.join("log.csv"))?;
            let strip = |s: &str| -> Vec<String> {
                // Drop the timing columns.
                s.lines()
                    .map(|l| l.split(',').take(6).collect::<Vec<_>>().join(","))
                    .collect()
            };
            assert_eq!(strip(&la), strip(&lb));
            assert_eq!(strip(&la).len(), 3, "{la}");
            // The best weights were saved and the run reloads.
            let w1 = load_tensors(&b.join("model.safetensors"), &Device::Cpu)?;
            assert_eq!(w1.len(), wa.len());
            let (run, _model) = load_run(&a)?;
            assert_eq!(run.model, cfg);
            assert!(
                run.split.train.len() == 2 && run.split.val.len() == 1,
                "{:?}",
                run.split
            );

            // eval-intent on a folder with one scene the run never saw (and the training scenes, skipped).
            let cfg4 = dlp_synth::SynthConfig {
                duration_s: 60.0,
                ..dlp_synth::SynthConfig::with_seed(3)
            };
            let out = dlp_synth::generate_scene(&cfg4, &Lot::dlp(), 4)?;
            out.scene.save_json(d.join(&out.stats.name))?;
            let v = crate::eval_intent::evaluate(&d, &a, &root.join("eval"), Some(20))?;
            assert_eq!(v["test_scenes"], serde_json::json!([out.stats.name]));
            let line = crate::eval_intent::json_line(&v)?;
            let head = format!("{{\"samples\": {}, \"models\": {{\"cnn\": [", v["samples"]);
            assert!(line.starts_with(&head), "{line}");
            let parsed: serde_json::Value = serde_json::from_str(&line)?;
            for m in ["cnn", "ekf"] {
                let a = parsed["models"][m].as_array().ok_or_else(|| anyhow::anyhow!("{m}"))?;
                let a: Vec<f64> = a.iter().filter_map(|x| x.as_f64()).collect();
                assert_eq!(a.len(), 5);
                assert!(a.windows(2).all(|w| w[0] <= w[1]), "{a:?}");
                assert!(a.iter().all(|x| (0.0..=1.0).contains(x)), "{a:?}");
            }
            assert!(root.join("eval/topk.csv").exists() && root.join("eval/topk.png").exists());
            // groups.csv: a row per group, whose ranks give back the top-k figures.
            let groups = std::fs::read_to_string(root.join("eval/groups.csv"))?;
            let rows: Vec<Vec<&str>> = groups.lines().skip(1).map(|l| l.split(',').collect()).collect();
            assert_eq!(Some(rows.len() as u64), v["samples"].as_u64(), "{groups}");
            for (m, col) in [("cnn", 8), ("ekf", 9)] {
                for k in 1..=5usize {
                    let hits = rows
                        .iter()
                        .filter(|r| r[col].parse::<usize>().is_ok_and(|x| x < k))
                        .count();
                    let want = v["models"][m][k - 1].as_f64().unwrap_or(f64::NAN);
                    assert!((hits as f64 / rows.len() as f64 - want).abs() < 1e-12, "{m} top-{k}");
                }
            }
            let bypass = rows.iter().filter(|r| r[5] == "bypass").count();
            assert_eq!(Some(bypass as u64), v["bypass_labels"].as_u64());
            // The distance bins partition the spot-labelled groups.
            let bins = v["spot_labelled_by_distance"]
                .as_array()
                .ok_or_else(|| anyhow::anyhow!("bins"))?;
            let binned: u64 = bins.iter().filter_map(|b| b["samples"].as_u64()).sum();
            assert_eq!(Some(binned), v["spot_labelled"]["samples"].as_u64(), "{bins:?}");
            Ok(())
        })?;
        let _ = std::fs::remove_dir_all(&root);
        Ok(())
    }

    /// Samples with the given group sizes (spots + bypass), labelled bypass.
    fn fake_samples(sizes: &[usize]) -> Vec<Sample> {
        let spot = |id: u32| raster::SpotCandidate {
            spot_id: id,
            position_m: glam::DVec2::ZERO,
            ego_position_m: glam::DVec2::ZERO,
            heading_rad: 0.0,
            distance_m: 1.0,
            bearing_abs_rad: 0.0,
        };
        sizes
            .iter()
            .enumerate()
            .map(|(i, &n)| Sample {
                scene: 0,
                instance: dlp_data::token::InstanceToken::parse_hex(&"0".repeat(40)).expect("40 hex digits"),
                frame_index: i,
                spots: (1..n as u32).map(spot).collect(),
                lane_positions_m: Vec::new(),
                label: n - 1,
            })
            .collect()
    }

    #[test]
    fn epoch_batches_cover_every_item_once_and_keep_groups_whole() {
        let samples = fake_samples(&[3, 5, 2, 12, 4, 7, 2, 9]);
        let total: usize = samples.iter().map(Sample::group_size).sum();
        let sorted = |b: &[Vec<(usize, usize)>]| {
            let mut v: Vec<(usize, usize)> = b.concat();
            v.sort_unstable();
            v
        };
        let every: Vec<(usize, usize)> = (0..samples.len())
            .flat_map(|i| (0..samples[i].group_size()).map(move |k| (i, k)))
            .collect();

        // BCE: shuffled images; full batches, the last one kept unless it holds one image.
        let bce = epoch_batches(&samples, IntentLoss::Bce, 8, 3);
        assert_eq!(bce, epoch_batches(&samples, IntentLoss::Bce, 8, 3));
        assert_ne!(bce, epoch_batches(&samples, IntentLoss::Bce, 8, 4));
        assert_eq!(bce.len(), total / 8 + usize::from(total % 8 > 1));
        assert!(bce.iter().all(|b| b.len() <= 8 && b.len() > 1));
        if total % 8 != 1 {
            assert_eq!(sorted(&bce), every);
        }

        // Group softmax: whole groups, at most 8 images unless one group is larger, every group once.
        let grouped = epoch_batches(&samples, IntentLoss::GroupSoftmax, 8, 3);
        assert_eq!(grouped, epoch_batches(&samples, IntentLoss::GroupSoftmax, 8, 3));
        assert_eq!(sorted(&grouped), every);
        for b in &grouped {
            let mut seen = Vec::new();
            let mut j = 0;
            while j < b.len() {
                let i = b[j].0;
                let n = samples[i].group_size();
                assert!(b[j..j + n].iter().map(|it| it.1).eq(0..n), "{b:?}: group {i} not whole");
                seen.push(i);
                j += n;
            }
            assert!(b.len() <= 8 || seen.len() == 1, "{b:?}");
        }
        // The 12-candidate group makes a batch alone.
        assert!(grouped.iter().any(|b| b.len() == 12));
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn a_cuda_device_without_a_cuda_build_is_refused_before_anything_is_written() {
        let root = tmp("cuda");
        let out = root.join("run");
        let args = Args {
            device: DeviceSpec::Cuda(0),
            ..tiny_args(&root.join("data"), &out, &root.join("cfg.json"), 1)
        };
        let err = train(&args).expect_err("no CUDA in this build");
        assert!(format!("{err:#}").contains("--features cuda"), "{err:#}");
        assert!(!out.exists(), "the run folder was created");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_run_without_validation_groups_is_refused() -> anyhow::Result<()> {
        let root = tmp("noval");
        let d = root.join("data");
        data(&d)?;
        std::fs::create_dir_all(&root)?;
        let (_, cfg) = tiny_config(&root)?;
        let args = Args {
            val_fraction: 0.0,
            ..tiny_args(&d, &root.join("run"), &cfg, 1)
        };
        let err = train(&args).expect_err("no validation scene");
        assert!(format!("{err:#}").contains("validation scenes"), "{err:#}");
        assert!(!root.join("run/model.safetensors").exists());
        let _ = std::fs::remove_dir_all(&root);
        Ok(())
    }

    #[test]
    fn a_hand_edited_run_config_is_refused_naming_file_and_field() -> anyhow::Result<()> {
        let shipped = crate::workspace_root().join("fixtures/models/intent");
        let text = std::fs::read_to_string(shipped.join("config.json"))?;
        for (field, pointer, value) in [
            ("dt_s", "/baseline/dt_s", serde_json::json!(0.0)),
            ("horizon_steps", "/baseline/horizon_steps", serde_json::json!(0)),
            ("feature_scale", "/model/feature_scale/0", serde_json::json!(0.0)),
        ] {
            let dir = tempfile::tempdir()?;
            std::fs::copy(shipped.join("model.safetensors"), dir.path().join("model.safetensors"))?;
            let mut v: serde_json::Value = serde_json::from_str(&text)?;
            *v.pointer_mut(pointer).ok_or_else(|| anyhow::anyhow!("{pointer}"))? = value;
            std::fs::write(dir.path().join("config.json"), v.to_string())?;
            let err = match load_run(dir.path()) {
                Ok(_) => panic!("{field} edit accepted"),
                Err(e) => format!("{e:#}"),
            };
            assert!(err.contains("config.json") && err.contains(field), "{field}: {err}");
        }
        Ok(())
    }

    #[test]
    fn unknown_loss_is_refused() {
        assert_eq!(IntentLoss::parse("group-softmax").ok(), Some(IntentLoss::GroupSoftmax));
        let e = match IntentLoss::parse("hinge") {
            Ok(l) => panic!("`hinge` parsed as {l:?}"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains("hinge") && e.contains("group-softmax"), "{e}");
    }

    #[test]
    fn shuffle_is_a_seeded_permutation() {
        let mut a: Vec<u32> = (0..50).collect();
        let mut b = a.clone();
        shuffle(&mut a, 9);
        shuffle(&mut b, 9);
        assert_eq!(a, b);
        let mut c: Vec<u32> = (0..50).collect();
        shuffle(&mut c, 10);
        assert_ne!(a, c);
        a.sort_unstable();
        assert_eq!(a, (0..50).collect::<Vec<_>>());
    }
}
