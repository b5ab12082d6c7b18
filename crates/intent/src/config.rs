//! The intent model's one configuration, with named presets.

use layers::ConvStackConfig;
use raster::RasterConfig;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which scalar features accompany each candidate image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureSet {
    /// The paper's two: distance from the vehicle to the candidate `‖η‖` (m) and the absolute bearing `|Δψ|` of the
    /// candidate from the vehicle's heading (rad). The bypass candidate has `[0, 0]`.
    Paper,
    /// The five of the authors' code, computed correctly: cosine between the vehicle's heading and the first edge of
    /// the lane-graph route to the spot, that route's length (m), the vehicle's speed (m/s), its distance to the
    /// centre of the lot's entrance area (m) and its time in the scene so far (min). The bypass candidate has
    /// `[0, 0, speed, entrance distance, time]`.
    Reference,
}

impl FeatureSet {
    /// Number of scalars per candidate.
    pub fn len(self) -> usize {
        match self {
            FeatureSet::Paper => 2,
            FeatureSet::Reference => 5,
        }
    }

    /// Always false (every set has features); present for API symmetry with `len`.
    pub fn is_empty(self) -> bool {
        false
    }
}

/// How a group's logits `x_0 … x_M` (spots, then bypass) become probabilities.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Normalisation {
    /// `p_i = σ(x_i) / Σ_j σ(x_j)`: the paper's, for a model trained with binary cross-entropy (each score is that
    /// candidate's own probability of being taken).
    #[default]
    Sigmoid,
    /// `p_i = exp(x_i) / Σ_j exp(x_j)`: for a model trained with the listwise
    /// [`group_softmax_loss`](crate::group_softmax_loss), whose logits are calibrated against each other.
    Softmax,
}

/// Everything that defines an intent model: its input pictures, conv stack, head and feature scaling. Saved as
/// `config.json` next to the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntentConfig {
    /// The preset this configuration came from (informative).
    pub preset: String,
    /// The pictures: crop size, resolution (hence the sensing window), tails, free-spot test.
    pub raster: RasterConfig,
    /// The Table I convolution stack.
    pub conv: ConvStackConfig,
    /// The scalar features.
    pub features: FeatureSet,
    /// Feature normalisation: the model sees `raw[i] · feature_scale[i]` (one factor per feature, so every input
    /// is of order one; see [`IntentConfig::preset`] for the values).
    pub feature_scale: Vec<f64>,
    /// Width of the hidden linear layer (Table I: 100).
    pub hidden: usize,
    /// How the logits of a group become probabilities (configs written before it existed read as the paper's
    /// sigmoid normalisation).
    #[serde(default)]
    pub normalisation: Normalisation,
}

impl IntentConfig {
    /// The names [`IntentConfig::preset`] knows.
    pub const PRESETS: &'static [&'static str] = &["paper", "reference", "cpu"];

    /// A named preset:
    /// - `paper`: Table I on the 400 × 400, 0.1 m/px `intent` raster preset (±20 m; 3·47·47 + 2 = 6629 inputs to
    ///   the first linear layer), [`FeatureSet::Paper`] scaled by `[1/L, 1/π]` (L = 20 m, the sensing limit).
    /// - `reference`: the same pictures, [`FeatureSet::Reference`] scaled by `[1, 1/(2L), 1/5 s/m, 1/100 m⁻¹,
    ///   1/10 min⁻¹]`.
    /// - `cpu`: the same ±20 m window at 0.4 m/px (100 × 100, the trajectory model's picture; 3·9·9 + 2 = 245
    ///   inputs), the free-spot occupancy window scaled to 2 px so it covers the same 1.6 m square, paper features:
    ///   16× fewer pixels, trainable on two shared CPU cores (the shipped weights; 200 px at 0.2 m/px trained
    ///   at about 12 images/s there, too slow for the time budget).
    pub fn preset(name: &str) -> Result<IntentConfig> {
        let intent = RasterConfig::intent();
        let paper_scale = |r: &RasterConfig| vec![1.0 / r.sensing_limit_m(), 1.0 / std::f64::consts::PI];
        let cfg = match name {
            "paper" => IntentConfig {
                preset: name.into(),
                feature_scale: paper_scale(&intent),
                raster: intent,
                conv: ConvStackConfig::table_i(),
                features: FeatureSet::Paper,
                hidden: 100,
                normalisation: Normalisation::Sigmoid,
            },
            "reference" => {
                let l = intent.sensing_limit_m();
                IntentConfig {
                    preset: name.into(),
                    feature_scale: vec![1.0, 1.0 / (2.0 * l), 1.0 / 5.0, 1.0 / 100.0, 1.0 / 10.0],
                    raster: intent,
                    conv: ConvStackConfig::table_i(),
                    features: FeatureSet::Reference,
                    hidden: 100,
                    normalisation: Normalisation::Sigmoid,
                }
            }
            "cpu" => {
                let raster = RasterConfig {
                    size_px: 100,
                    resolution_m_per_px: 0.4,
                    spot_window_half_px: 2,
                    ..RasterConfig::intent()
                };
                IntentConfig {
                    preset: name.into(),
                    feature_scale: paper_scale(&raster),
                    raster,
                    conv: ConvStackConfig::table_i(),
                    features: FeatureSet::Paper,
                    hidden: 100,
                    normalisation: Normalisation::Sigmoid,
                }
            }
            _ => {
                return Err(Error::UnknownPreset {
                    name: name.into(),
                    known: Self::PRESETS.join(", "),
                })
            }
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        if let Err(e) = self.raster.validate() {
            return bad("raster", e.to_string());
        }
        if let Err((field, reason)) = self.conv.check() {
            return bad(field, reason);
        }
        if self.flat_dim().is_none() {
            return bad(
                "raster.size_px",
                format!("{} px is too small for the conv stack", self.raster.size_px),
            );
        }
        if self.feature_scale.len() != self.features.len() {
            return bad(
                "feature_scale",
                format!(
                    "{} factors for {} features ({:?})",
                    self.feature_scale.len(),
                    self.features.len(),
                    self.features
                ),
            );
        }
        if let Some(s) = self.feature_scale.iter().find(|s| !s.is_finite() || **s == 0.0) {
            return bad("feature_scale", format!("{s} is not a finite, non-zero factor"));
        }
        if self.hidden == 0 {
            return bad("hidden", "0".into());
        }
        Ok(())
    }

    /// Image side, pixels.
    pub fn image_size_px(&self) -> usize {
        self.raster.size_px as usize
    }

    /// Length of the flattened conv output (`None` if the image is too small).
    pub fn flat_dim(&self) -> Option<usize> {
        let s = self.image_size_px();
        self.conv.flat_dim(s, s)
    }

    /// Inputs of the first linear layer: flattened conv output plus the features.
    pub fn head_input_dim(&self) -> Option<usize> {
        self.flat_dim().map(|f| f + self.features.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_have_the_papers_sizes() {
        let p = IntentConfig::preset("paper").expect("paper");
        assert_eq!(p.head_input_dim(), Some(6629));
        let r = IntentConfig::preset("reference").expect("reference");
        assert_eq!(r.head_input_dim(), Some(6632));
        let c = IntentConfig::preset("cpu").expect("cpu");
        assert_eq!(c.head_input_dim(), Some(3 * 9 * 9 + 2));
        assert_eq!(c.raster.sensing_limit_m(), p.raster.sensing_limit_m());
    }

    #[test]
    fn bad_fields_are_named() {
        let err = IntentConfig::preset("nope").expect_err("unknown");
        assert!(err.to_string().contains("nope"), "{err}");
        let mut c = IntentConfig::preset("paper").expect("paper");
        c.feature_scale.pop();
        let err = c.validate().expect_err("short scale");
        assert!(err.to_string().contains("feature_scale"), "{err}");
        let mut c = IntentConfig::preset("paper").expect("paper");
        c.raster.size_px = 20;
        let err = c.validate().expect_err("too small");
        assert!(err.to_string().contains("size_px"), "{err}");
    }
}
