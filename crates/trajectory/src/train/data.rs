//! The data of a training run: its training and validation scenes and samples ([`TrainingData`]), and the
//! batches built from them on a loader thread ([`BatchSource`], over `training::loader::Prefetcher`).

use std::sync::Arc;

use candle_core::Device;
use dlp_data::{Dataset, LoadOptions, Lot, Scene};
use raster::Renderer;
use training::loader::Prefetcher;

use super::run_config::TrajectoryRunConfig;
use crate::config::TrajectoryConfig;
use crate::error::{Error, Result};
use crate::sample::{extract_subset, make_batch, Batch, Sample};

/// Scenes and samples a loader's workers build batches from (owned: the workers outlive any borrow).
pub struct BatchSource {
    cfg: TrajectoryConfig,
    lot: Lot,
    scenes: Dataset,
    samples: Vec<Sample>,
}

impl BatchSource {
    /// Batches of `samples` (whose [`Sample::scene`] index `scenes`) for the model `cfg`.
    pub fn new(cfg: &TrajectoryConfig, lot: &Lot, scenes: Dataset, samples: Vec<Sample>) -> Self {
        BatchSource {
            cfg: cfg.clone(),
            lot: lot.clone(),
            scenes,
            samples,
        }
    }

    /// The number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there is no sample.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The scenes.
    pub fn scenes(&self) -> &[Scene] {
        self.scenes.scenes()
    }

    /// The batch of samples `idx`, on the CPU (images rendered on the fly when the model uses them).
    pub fn batch(&self, idx: &[usize]) -> Result<Batch> {
        let renderer = if self.cfg.uses_images() {
            Some(Renderer::new(&self.lot, self.cfg.raster_config())?)
        } else {
            None
        };
        let scenes: Vec<&Scene> = self.scenes.scenes().iter().collect();
        let refs = idx
            .iter()
            .map(|&i| {
                self.samples.get(i).ok_or_else(|| Error::Input {
                    reason: format!("sample {i} of {}", self.samples.len()),
                })
            })
            .collect::<Result<Vec<&Sample>>>()?;
        make_batch(&self.cfg, renderer.as_ref(), &scenes, &refs, &Device::Cpu)
    }

    /// The batches of `order` in chunks of `batch_size`, built on one worker thread at most two batches ahead of
    /// the consumer, yielded in order.
    pub fn loader(self: &Arc<Self>, order: Vec<usize>, batch_size: usize) -> Prefetcher<Result<Batch>> {
        let batch_size = batch_size.max(1);
        let n = order.len().div_ceil(batch_size);
        let src = Arc::clone(self);
        Prefetcher::new(n, 1, 2, move |bi| {
            let end = ((bi + 1) * batch_size).min(order.len());
            src.batch(&order[bi * batch_size..end])
        })
    }
}

/// The training and validation data of a run: the scenes of its split and their samples, each capped by a
/// seeded subset (validation at a quarter of the training cap).
pub struct TrainingData {
    pub(super) model: TrajectoryConfig,
    pub(super) train: Arc<BatchSource>,
    pub(super) val: Arc<BatchSource>,
}

impl TrainingData {
    /// Loads the training and validation scenes of `cfg`'s split from its data folder
    /// (`dlp_data::Dataset::load_named`) and extracts their samples ([`TrainingData::from_scenes`]).
    pub fn load(cfg: &TrajectoryRunConfig, lot: &Lot) -> Result<TrainingData> {
        let options = LoadOptions::default();
        let names: Vec<String> = cfg.split.train.iter().chain(&cfg.split.val).cloned().collect();
        let mut all = training::progress::counted(names.len(), "loading scenes", |t| {
            Dataset::load_named_observed(&cfg.data, &names, &options, &|s| t.tick_noting(s.dangling_summary()))
        })?
        .into_scenes();
        let val_scenes = all.split_off(cfg.split.train.len());
        let (mut train, mut val) = (Dataset::new(), Dataset::new());
        all.into_iter().for_each(|s| train.insert(s));
        val_scenes.into_iter().for_each(|s| val.insert(s));
        TrainingData::from_scenes(cfg, lot, train, val)
    }

    /// The samples of `train` and `val` (the run's training and validation scenes) for `cfg`: at most
    /// `cfg.max_samples` training samples (seeded by the training seed) and a quarter of that for validation (the
    /// seed with its lowest bit flipped). No training or no validation sample is an [`Error::NoData`].
    pub fn from_scenes(cfg: &TrajectoryRunConfig, lot: &Lot, train: Dataset, val: Dataset) -> Result<TrainingData> {
        let (m, sc, seed) = (&cfg.model, &cfg.samples, cfg.train.seed);
        let train_samples = extract_subset(train.scenes(), lot, m, sc, cfg.max_samples, seed)?;
        let val_cap = cfg.max_samples.map(|c| (c / 4).max(1));
        let val_samples = extract_subset(val.scenes(), lot, m, sc, val_cap, seed ^ 1)?;
        if train_samples.is_empty() || val_samples.is_empty() {
            return Err(Error::NoData {
                what: format!(
                    "no training ({} in {} scenes) or no validation ({} in {} scenes) samples in {}",
                    train_samples.len(),
                    train.scenes().len(),
                    val_samples.len(),
                    val.scenes().len(),
                    cfg.data.display()
                ),
            });
        }
        Ok(TrainingData {
            model: m.clone(),
            train: Arc::new(BatchSource::new(m, lot, train, train_samples)),
            val: Arc::new(BatchSource::new(m, lot, val, val_samples)),
        })
    }

    /// The training batches.
    pub fn train(&self) -> &Arc<BatchSource> {
        &self.train
    }

    /// The validation batches.
    pub fn val(&self) -> &Arc<BatchSource> {
        &self.val
    }
}
