//! The result of the trajectory benchmark as `eval-trajectory --json` prints it and `reproduce` reads it back
//! ([`TrajectoryEval`]). Key names and nesting are those of the JSON the pipelines have always written: per-step
//! means keyed by predictor (`full`, `no_intent`, `no_image`, `ekf`, `full_zeroed_intent`, `full_zeroed_images`,
//! `<variant>_teacher_forced`), and `multimodal_k3` (an empty object when no full model was evaluated). Numbers
//! that are undefined (a metric over no agent) are written as `null` and read back as NaN.

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::config::Variant;
use crate::error::Error;

/// One predictor of the ground-truth-intent benchmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Predictor {
    /// A trained variant, predicting autoregressively (`full`, `no_intent`, `no_image`).
    Model(Variant),
    /// The EKF baseline (`ekf`).
    Ekf,
    /// The full model with its intent zeroed at test time (`full_zeroed_intent`; the reference's ablation).
    FullZeroedIntent,
    /// The full model with its images zeroed at test time (`full_zeroed_images`).
    FullZeroedImages,
    /// A trained variant teacher-forced, fed the true previous poses as in training (`<variant>_teacher_forced`;
    /// a diagnostic).
    TeacherForced(Variant),
}

impl fmt::Display for Predictor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Predictor::Model(v) => f.write_str(v.json_key()),
            Predictor::Ekf => f.write_str("ekf"),
            Predictor::FullZeroedIntent => f.write_str("full_zeroed_intent"),
            Predictor::FullZeroedImages => f.write_str("full_zeroed_images"),
            Predictor::TeacherForced(v) => write!(f, "{}_teacher_forced", v.json_key()),
        }
    }
}

impl FromStr for Predictor {
    type Err = Error;

    /// A key as [`Predictor`]'s `Display` writes it; a variant may also be spelled as on the command line
    /// (`no-intent_teacher_forced` reads as `no_intent_teacher_forced`).
    fn from_str(key: &str) -> Result<Predictor, Error> {
        let s = key.replace('-', "_");
        let fixed = [Predictor::Ekf, Predictor::FullZeroedIntent, Predictor::FullZeroedImages];
        Variant::ALL
            .into_iter()
            .flat_map(|v| [Predictor::Model(v), Predictor::TeacherForced(v)])
            .chain(fixed)
            .find(|p| p.to_string() == s)
            .ok_or_else(|| Error::InvalidConfig {
                field: "predictor",
                reason: format!("unknown predictor key {key:?}"),
            })
    }
}

impl Serialize for Predictor {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Predictor {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Predictor, D::Error> {
        String::deserialize(d)?.parse().map_err(D::Error::custom)
    }
}

/// Per-step means, one series per predictor.
pub type PerStep = BTreeMap<Predictor, Vec<f64>>;

/// What `eval-trajectory --json` prints (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryEval {
    /// Test samples.
    pub samples: usize,
    /// Seconds between steps.
    pub dt_s: f64,
    /// The test scenes (every scene of the folder no run trained or validated on).
    pub test_scenes: Vec<String>,
    /// Mean position error per step, m, ground-truth intent.
    #[serde(deserialize_with = "per_step")]
    pub position_error_m: PerStep,
    /// Mean heading error per step, wrapped to (−π, π], rad.
    #[serde(deserialize_with = "per_step")]
    pub heading_error_rad: PerStep,
    /// Mean heading error per step in the paper's unwrapped convention, rad.
    #[serde(deserialize_with = "per_step")]
    pub heading_error_unwrapped_rad: PerStep,
    /// The k-mode figures with predicted intents (`None`, written `{}`, without a full model).
    #[serde(default, with = "empty_object_as_none")]
    pub multimodal_k3: Option<MultimodalEval>,
    /// Modes of the multimodal figures.
    pub k: usize,
    /// The run or model folders evaluated.
    pub runs: Vec<PathBuf>,
}

/// The k-mode figures with predicted intents: the full model decoding the top-k intents of a source, and the
/// EKF's single trajectory (probability 1, so its minADE_k is its ADE).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultimodalEval {
    /// The full model.
    pub model: ModeMetrics,
    /// The EKF.
    pub ekf: ModeMetrics,
    /// Where the intents came from.
    pub intents: IntentsUsed,
    /// Prediction latency of the full model per agent.
    pub predict_ms: PredictLatency,
}

/// Multimodal metrics over the agents: Argoverse 2 conventions at the top level, nuScenes' beside them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeMetrics {
    /// minADE_k (the ADE of the mode with the best FDE), minFDE_k and the miss rate (FDE of the best mode > 2 m).
    #[serde(flatten)]
    pub argoverse: BestMode,
    /// brier-minFDE_k.
    #[serde(rename = "brier_minFDE", deserialize_with = "nan_if_null")]
    pub brier_min_fde: f64,
    /// Agents scored.
    pub agents: u64,
    /// The nuScenes conventions (true minima; an agent misses when every mode's largest error is 2 m or more).
    pub nuscenes: BestMode,
}

/// The best-of-k errors of one convention.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BestMode {
    /// minADE_k, m.
    #[serde(rename = "minADE", deserialize_with = "nan_if_null")]
    pub min_ade_m: f64,
    /// minFDE_k, m.
    #[serde(rename = "minFDE", deserialize_with = "nan_if_null")]
    pub min_fde_m: f64,
    /// Miss rate.
    #[serde(rename = "MR", deserialize_with = "nan_if_null")]
    pub miss_rate: f64,
}

impl From<&metrics::MultimodalSummary> for ModeMetrics {
    fn from(s: &metrics::MultimodalSummary) -> Self {
        let (a, n) = (&s.argoverse, &s.nuscenes);
        ModeMetrics {
            argoverse: BestMode {
                min_ade_m: a.min_ade_m.mean,
                min_fde_m: a.min_fde_m.mean,
                miss_rate: a.miss_rate.value,
            },
            brier_min_fde: a.brier_min_fde.mean,
            agents: s.agents,
            nuscenes: BestMode {
                min_ade_m: n.min_ade_m.mean,
                min_fde_m: n.min_fde_m.mean,
                miss_rate: n.miss_rate.value,
            },
        }
    }
}

/// The intents of the k-mode figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IntentsUsed {
    /// The intent source, in words.
    pub source: String,
    /// The EKF intent baseline's temperature fitted on the runs' training scenes, m (reported also when the modes
    /// follow another source).
    #[serde(deserialize_with = "nan_if_null")]
    pub temperature_m: f64,
    /// Share of the scored agents whose top intent is their ground-truth spot.
    #[serde(deserialize_with = "nan_if_null")]
    pub top1_is_ground_truth_spot: f64,
}

/// Percentiles of the per-agent prediction time, ms (`None` without predictions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictLatency {
    /// Median.
    pub p50: Option<f64>,
    /// 95th percentile.
    pub p95: Option<f64>,
    /// What the time covers.
    pub includes: String,
}

/// A number written as `null` when undefined (serde_json writes NaN so) reads back as NaN.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// [`nan_if_null`] for every value of a [`PerStep`] map.
fn per_step<'de, D: Deserializer<'de>>(d: D) -> Result<PerStep, D::Error> {
    let raw = BTreeMap::<Predictor, Vec<Option<f64>>>::deserialize(d)?;
    Ok(raw
        .into_iter()
        .map(|(k, v)| (k, v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect()))
        .collect())
}

/// `Option<MultimodalEval>` as the object itself, or `{}` for `None`.
mod empty_object_as_none {
    use serde::de::Error as _;
    use serde::ser::SerializeMap;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use super::MultimodalEval;

    pub(super) fn serialize<S: Serializer>(v: &Option<MultimodalEval>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(m) => m.serialize(s),
            None => s.serialize_map(Some(0))?.end(),
        }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<MultimodalEval>, D::Error> {
        let v = serde_json::Value::deserialize(d)?;
        if v.is_null() || v.as_object().is_some_and(|o| o.is_empty()) {
            return Ok(None);
        }
        serde_json::from_value(v).map(Some).map_err(D::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn predictor_keys_round_trip_and_keep_their_json_spelling() {
        let all: Vec<Predictor> = Variant::ALL
            .into_iter()
            .flat_map(|v| [Predictor::Model(v), Predictor::TeacherForced(v)])
            .chain([Predictor::Ekf, Predictor::FullZeroedIntent, Predictor::FullZeroedImages])
            .collect();
        for p in &all {
            assert_eq!(p.to_string().parse::<Predictor>().expect("round trip"), *p);
        }
        assert_eq!(Predictor::Model(Variant::NoIntent).to_string(), "no_intent");
        assert_eq!(
            Predictor::TeacherForced(Variant::NoImage).to_string(),
            "no_image_teacher_forced"
        );
        // The command line's spelling of a variant reads as the same predictor; unknown keys are refused.
        assert_eq!(
            "no-intent".parse::<Predictor>().ok(),
            Some(Predictor::Model(Variant::NoIntent))
        );
        assert!("no-intents".parse::<Predictor>().is_err());
    }

    #[test]
    fn an_evaluation_reads_back_with_nulls_and_an_empty_multimodal_object() {
        let text = r#"{"samples": 2, "dt_s": 0.4, "test_scenes": ["A"], "k": 3, "runs": ["r"],
            "position_error_m": {"full": [0.1, null], "ekf": [0.2, 0.3]},
            "heading_error_rad": {"full": [0.01, 0.02]}, "heading_error_unwrapped_rad": {},
            "multimodal_k3": {}}"#;
        let e: TrajectoryEval = serde_json::from_str(text).expect("parse");
        assert_eq!(e.multimodal_k3, None);
        let full = &e.position_error_m[&Predictor::Model(Variant::Full)];
        assert!(full[0] == 0.1 && full[1].is_nan());
        let json = serde_json::to_value(&e).expect("json");
        assert_eq!(json["multimodal_k3"], serde_json::json!({}));
        assert_eq!(json["position_error_m"]["full"][1], serde_json::Value::Null);
        let nan = ModeMetrics {
            argoverse: BestMode {
                min_ade_m: f64::NAN,
                min_fde_m: 1.0,
                miss_rate: 0.5,
            },
            brier_min_fde: 1.5,
            agents: 0,
            nuscenes: BestMode {
                min_ade_m: 1.0,
                min_fde_m: 1.0,
                miss_rate: 0.0,
            },
        };
        let m = MultimodalEval {
            model: nan.clone(),
            ekf: nan,
            intents: IntentsUsed {
                source: "s".into(),
                temperature_m: 2.0,
                top1_is_ground_truth_spot: 0.5,
            },
            predict_ms: PredictLatency {
                p50: None,
                p95: Some(3.0),
                includes: "x".into(),
            },
        };
        let with = TrajectoryEval {
            multimodal_k3: Some(m),
            ..e
        };
        let json = serde_json::to_string(&with).expect("json");
        assert!(
            json.contains(r#""minADE":null"#) && json.contains(r#""brier_minFDE":1.5"#),
            "{json}"
        );
        let back: TrajectoryEval = serde_json::from_str(&json).expect("back");
        let mm = back.multimodal_k3.expect("multimodal");
        assert!(mm.model.argoverse.min_ade_m.is_nan());
        assert_eq!(mm.predict_ms.p95, Some(3.0));
    }
}
