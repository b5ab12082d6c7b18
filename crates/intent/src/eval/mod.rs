//! Evaluating an intent model against the physics baseline on held-out groups: top-k (with Wilson intervals)
//! over every group and over the spot-labelled ones, the spot-labelled groups by distance to the taken spot, and
//! each group's ranks. [`IntentEval`] is the typed result that `eval-intent --json` prints and every pipeline
//! (`reproduce`, `demo`, the regression test) reads back.

mod markdown;
pub mod phase;

pub use markdown::paper;
pub use phase::PhaseRow;

use dlp_data::Scene;
use metrics::topk::TopKAccumulator;
use metrics::Proportion;
use raster::Renderer;
use serde::{Deserialize, Serialize};

use crate::dataset::{group_inputs, Sample};
use crate::error::{Error, Result};
use crate::model::IntentModel;
use crate::train::{baseline_distances, BaselineSettings, IntentRunConfig};

/// Top-1..5 over all groups, and over the groups whose label is a spot (not the bypass candidate).
#[derive(Debug, Clone)]
pub struct TopKByLabel {
    /// Every group.
    pub all: TopKAccumulator,
    /// The spot-labelled groups.
    pub spots: TopKAccumulator,
    /// The 0-based rank of the label in each group, in push order (ties pessimistic, as `metrics::rank_of_label`).
    pub ranks: Vec<usize>,
}

impl Default for TopKByLabel {
    fn default() -> Self {
        TopKByLabel {
            all: TopKAccumulator::new(5),
            spots: TopKAccumulator::new(5),
            ranks: Vec::new(),
        }
    }
}

impl TopKByLabel {
    /// Top-1..5 over every group as `(value, 95% low, 95% high)` (a chart's bars).
    pub fn bars(&self) -> Vec<(f64, f64, f64)> {
        self.all
            .accuracies()
            .iter()
            .map(|p| (p.value, p.ci95_lo, p.ci95_hi))
            .collect()
    }

    /// Adds the candidate probabilities `p` of group `s`.
    pub fn push(&mut self, p: &[f64], s: &Sample) -> Result<()> {
        let rank = self.all.push(p, s.label)?;
        self.ranks.push(rank);
        if !s.is_bypass() {
            self.spots.push_rank(rank);
        }
        Ok(())
    }
}

/// The model's normalised scores over `samples` (of `scenes`, indexed by `Sample::scene`), ranked by label kind.
pub fn rank_groups_by_label(
    model: &IntentModel,
    scenes: &[Scene],
    renderer: &Renderer<'_>,
    samples: &[Sample],
) -> Result<TopKByLabel> {
    let mut acc = TopKByLabel::default();
    let pb = training::progress::bar(samples.len() as u64, "scoring groups");
    for s in samples {
        pb.inc(1);
        let g = group_inputs(&scenes[s.scene], renderer, model.config(), s)?;
        let logits = model.score_group_shared(&g.base, &g.painted, &g.features)?;
        let logits: Vec<f64> = logits.iter().map(|&x| f64::from(x)).collect();
        acc.push(&crate::probs::probabilities(&logits, model.config().normalisation), s)?;
    }
    pb.finish_and_clear();
    Ok(acc)
}

/// The physics baseline's scores over `samples`, ranked by label kind.
pub fn rank_baseline_by_label(
    baseline: &BaselineSettings,
    scenes: &[Scene],
    samples: &[Sample],
    stride_frames: usize,
) -> Result<TopKByLabel> {
    let mut acc = TopKByLabel::default();
    for s in samples {
        let d = baseline_distances(baseline, &scenes[s.scene], s, stride_frames)?;
        acc.push(&physics::softmax_probabilities(&d, baseline.temperature_m)?, s)?;
    }
    Ok(acc)
}

/// A value per model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PerModel<T> {
    /// The intent model.
    pub cnn: T,
    /// The physics (EKF) baseline.
    pub ekf: T,
}

/// Top-k of the spot-labelled groups.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpotLabelled {
    /// Spot-labelled groups.
    pub samples: usize,
    /// Top-1..5 of the intent model (null when there are none).
    pub cnn: Vec<Option<f64>>,
    /// Top-1..5 of the baseline (null when there are none).
    pub ekf: Vec<Option<f64>>,
}

/// One distance bin of the spot-labelled groups.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DistanceBin {
    /// Lower edge, m.
    pub from_m: f64,
    /// Upper edge, m (`None`: open).
    pub to_m: Option<f64>,
    /// Groups in the bin.
    pub samples: usize,
    /// `[top-1, top-3]` of the intent model (null for an empty bin).
    pub cnn: [Option<f64>; 2],
    /// `[top-1, top-3]` of the baseline.
    pub ekf: [Option<f64>; 2],
}

/// The figures of an evaluation (what `eval-intent --json` prints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IntentEval {
    /// Test groups.
    pub samples: usize,
    /// Top-1..5 of each model.
    pub models: PerModel<Vec<f64>>,
    /// 95% Wilson intervals of `models`, `[lo, hi]` per k.
    pub ci95: PerModel<Vec<[f64; 2]>>,
    /// How the intervals are computed.
    pub ci_method: String,
    /// Top-1 of a predictor that always says "bypass": the floor any top-1 must be read against.
    pub always_bypass_top1: f64,
    /// The same top-k over the groups whose label is a spot.
    pub spot_labelled: SpotLabelled,
    /// The spot-labelled groups by the distance from the vehicle to the spot it takes.
    pub spot_labelled_by_distance: Vec<DistanceBin>,
    /// Every group by decision phase ([`phase::by_phase`]), when every test scene has a simulator sidecar; empty
    /// (and absent from the JSON) otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub by_phase: Vec<PhaseRow>,
    /// The manoeuvring groups before and after the vehicle first moved backwards in its manoeuvre
    /// ([`phase::manoeuvring_by_reversal`]); empty (and absent from the JSON) without sidecars.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub manoeuvring_by_reversal: Vec<phase::ReversalRow>,
    /// The scenes evaluated.
    pub test_scenes: Vec<String>,
    /// Bypass-labelled groups.
    pub bypass_labels: usize,
    /// Mean candidates per group.
    pub mean_candidates: f64,
    /// The baseline's fitted temperature, m.
    pub ekf_temperature_m: f64,
    /// The baseline's fitted bypass distance, m.
    pub ekf_bypass_distance_m: f64,
}

/// Upper edges of the distance bins of [`IntentEval::spot_labelled_by_distance`], m (the last bin is open).
pub const DISTANCE_BINS_M: [f64; 4] = [5.0, 8.0, 11.0, 14.0];

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// `[top-1, top-3]` of the groups `inside` (indices into `ranks`, each group's 0-based rank of its label); nulls
/// when there are none.
pub(crate) fn top1_top3(inside: &[usize], ranks: &[usize]) -> [Option<f64>; 2] {
    if inside.is_empty() {
        return [None, None];
    }
    let mut acc = TopKAccumulator::new(3);
    inside
        .iter()
        .filter_map(|&i| ranks.get(i))
        .for_each(|&r| acc.push_rank(r));
    let a = acc.accuracies();
    [finite(a[0].value), finite(a[2].value)]
}

/// Top-1 and top-3 of both models over the spot-labelled groups, binned by the distance to the taken spot.
pub fn by_distance(samples: &[Sample], cnn: &[usize], ekf: &[usize]) -> Vec<DistanceBin> {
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
        bins.push(DistanceBin {
            from_m: lo,
            to_m: hi,
            samples: inside.len(),
            cnn: top1_top3(&inside, cnn),
            ekf: top1_top3(&inside, ekf),
        });
        lo = hi.unwrap_or(f64::INFINITY);
    }
    bins
}

/// The figures of `cnn` and `ekf` (ranked over `samples` of the scenes `test_scenes`).
pub fn summarise(
    samples: &[Sample],
    cnn: &TopKByLabel,
    ekf: &TopKByLabel,
    test_scenes: Vec<String>,
    baseline: &BaselineSettings,
) -> IntentEval {
    let (a_cnn, a_ekf) = (cnn.all.accuracies(), ekf.all.accuracies());
    let values = |a: &[Proportion]| a.iter().map(|p| p.value).collect::<Vec<_>>();
    let cis = |a: &[Proportion]| a.iter().map(|p| [p.ci95_lo, p.ci95_hi]).collect::<Vec<_>>();
    let opt = |a: &[Proportion]| a.iter().map(|p| finite(p.value)).collect::<Vec<_>>();
    let bypass = samples.iter().filter(|s| s.is_bypass()).count();
    let n = samples.len().max(1) as f64;
    IntentEval {
        samples: samples.len(),
        models: PerModel {
            cnn: values(&a_cnn),
            ekf: values(&a_ekf),
        },
        ci95: PerModel {
            cnn: cis(&a_cnn),
            ekf: cis(&a_ekf),
        },
        ci_method: "Wilson score, 95%".into(),
        always_bypass_top1: bypass as f64 / n,
        spot_labelled: SpotLabelled {
            samples: samples.len() - bypass,
            cnn: opt(&cnn.spots.accuracies()),
            ekf: opt(&ekf.spots.accuracies()),
        },
        spot_labelled_by_distance: by_distance(samples, &cnn.ranks, &ekf.ranks),
        by_phase: Vec::new(),
        manoeuvring_by_reversal: Vec::new(),
        test_scenes,
        bypass_labels: bypass,
        mean_candidates: samples.iter().map(Sample::group_size).sum::<usize>() as f64 / n,
        ekf_temperature_m: baseline.temperature_m,
        ekf_bypass_distance_m: baseline.bypass_distance_m,
    }
}

/// An evaluation with what its outputs are made of.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The figures.
    pub figures: IntentEval,
    /// The test groups.
    pub samples: Vec<Sample>,
    /// The model's ranks.
    pub cnn: TopKByLabel,
    /// The baseline's ranks.
    pub ekf: TopKByLabel,
    /// `topk.csv`: `model,k,successes,trials,value,ci95_lo,ci95_hi`.
    pub topk_csv: String,
    /// `groups.csv`: one row per group (see [`groups_csv`]).
    pub groups_csv: String,
}

/// Salt of the test-group subset.
const TEST_SUBSET_SALT: u64 = 0x7E57;

/// Evaluates `model` of `run` on the scenes `test` of `data` (a folder read through `dlp_data::Dataset`),
/// at most `max_samples` groups (a seeded subset).
pub fn evaluate_dir(
    run: &IntentRunConfig,
    model: &IntentModel,
    data: &std::path::Path,
    test: Vec<String>,
    lot: &dlp_data::Lot,
    max_samples: Option<usize>,
) -> Result<Evaluation> {
    evaluate_dir_with(run, data, test, lot, max_samples, &|scenes, renderer, samples| {
        rank_groups_by_label(model, scenes, renderer, samples)
    })
}

/// How a model ranks the labels of test groups (for [`evaluate_dir_with`]).
pub type RankGroups<'a> = dyn Fn(&[Scene], &Renderer<'_>, &[Sample]) -> Result<TopKByLabel> + 'a;

/// [`evaluate_dir`] of any intent model of a run: `cnn` ranks the groups (the JSON key stays `cnn`: it is the
/// run's model, whatever its kind), the run's fitted baseline is the EKF.
pub fn evaluate_dir_with<M: crate::train::RunModel>(
    run: &IntentRunConfig<M>,
    data: &std::path::Path,
    test: Vec<String>,
    lot: &dlp_data::Lot,
    max_samples: Option<usize>,
    cnn: &RankGroups<'_>,
) -> Result<Evaluation> {
    let scenes = training::progress::counted(test.len(), "loading scenes", |t| {
        dlp_data::Dataset::load_named_observed(data, &test, &dlp_data::LoadOptions::default(), &|s| {
            t.tick_noting(s.dangling_summary())
        })
    })?
    .into_scenes();
    let renderer = Renderer::new(lot, run.model.raster().clone())?;
    let samples = seeded::subset(
        crate::train::samples_of(&scenes, &test, &renderer, &run.samples)?,
        max_samples,
        seeded::mix(run.train.seed, TEST_SUBSET_SALT),
    );
    if samples.is_empty() {
        return Err(Error::NoData {
            what: format!("the test scenes {test:?} hold no groups"),
        });
    }
    let cnn = cnn(&scenes, &renderer, &samples)?;
    let ekf = rank_baseline_by_label(&run.baseline, &scenes, &samples, run.samples.stride_frames)?;
    let topk_csv = topk_csv(&[("cnn", &cnn), ("ekf", &ekf)]);
    let groups_csv = groups_csv(&scenes, &samples, &cnn.ranks, &ekf.ranks)?;
    let phases = test
        .iter()
        .map(|name| Ok(dlp_data::sidecar::SynthSidecar::load(&data.join(name))?.map(|s| s.phases())))
        .collect::<Result<Vec<_>>>()?;
    let by_phase = phase::by_phase(&scenes, &phases, &samples, &cnn.ranks, &ekf.ranks)?;
    let mut figures = summarise(&samples, &cnn, &ekf, test, &run.baseline);
    figures.by_phase = by_phase;
    figures.manoeuvring_by_reversal =
        phase::manoeuvring_by_reversal(&scenes, &phases, &samples, &cnn.ranks, &ekf.ranks)?;
    Ok(Evaluation {
        figures,
        samples,
        cnn,
        ekf,
        topk_csv,
        groups_csv,
    })
}

/// `model,k,successes,trials,value,ci95_lo,ci95_hi`, a row per model and k.
pub fn topk_csv(models: &[(&str, &TopKByLabel)]) -> String {
    let mut csv = String::from("model,k,successes,trials,value,ci95_lo,ci95_hi\n");
    for (name, acc) in models {
        for (k, p) in acc.all.accuracies().iter().enumerate() {
            csv.push_str(&format!(
                "{name},{},{},{},{},{},{}\n",
                k + 1,
                p.successes,
                p.trials,
                p.value,
                p.ci95_lo,
                p.ci95_hi
            ));
        }
    }
    csv
}

/// One row per test group: where and who, the candidates, the label and its place relative to the vehicle, and
/// the 0-based rank each model gave the label (ties pessimistic). The rows are what the top-k figures count, so
/// any breakdown (by distance to the spot, by speed, by scene) can be drawn from them.
pub fn groups_csv(scenes: &[Scene], samples: &[Sample], cnn_ranks: &[usize], ekf_ranks: &[usize]) -> Result<String> {
    if cnn_ranks.len() != samples.len() || ekf_ranks.len() != samples.len() {
        return Err(Error::Shape {
            what: "ranks of groups.csv",
            expected: format!("{} groups", samples.len()),
            got: format!("{} CNN and {} EKF ranks", cnn_ranks.len(), ekf_ranks.len()),
        });
    }
    let mut csv = String::from(
        "scene,frame_index,instance,speed_mps,candidates,label,label_distance_m,label_bearing_abs_rad,cnn_rank,ekf_rank\n",
    );
    for ((s, cnn), ekf) in samples.iter().zip(cnn_ranks).zip(ekf_ranks) {
        let scene = &scenes[s.scene];
        let speed = scene.instance(s.instance)?.speed_mps;
        let (label, dist, bearing) = match s.spots.get(s.label) {
            Some(c) => (
                c.spot_id.to_string(),
                format!("{:.3}", c.distance_m),
                format!("{:.4}", c.bearing_abs_rad),
            ),
            None => ("bypass".to_string(), String::new(), String::new()),
        };
        csv.push_str(&format!(
            "{},{},{},{speed:.3},{},{label},{dist},{bearing},{cnn},{ekf}\n",
            scene.name(),
            s.frame_index,
            s.instance,
            s.group_size()
        ));
    }
    Ok(csv)
}
