//! The dense intent model's configuration, with named presets.

use raster::RasterConfig;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Everything that defines a dense intent model ([`super::DenseModel`]): its one picture per group, the
/// encoder-decoder, the readout and the heads. Saved next to the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DenseConfig {
    /// The preset this configuration came from (informative).
    pub preset: String,
    /// The picture: one crop per (vehicle, frame), candidates not painted. Its window also bounds the candidates
    /// (the sensing limit) when the model sees no picture.
    pub raster: RasterConfig,
    /// Whether the model sees the picture. Without it (`false`) there is no encoder: a spot's logit comes from its
    /// scalar features and the vehicle's alone, the bypass logit from the vehicle's, so a comparison shows what the
    /// image adds. Configs written before the field existed read as `true`.
    #[serde(default = "sees_picture")]
    pub picture: bool,
    /// Output channels of each encoder stage; stage `k` runs at stride `2^k` (a 2×2 max pool before each stage
    /// but the first). The input has two coordinate channels (x, y in [−1, 1]) beside its three colours.
    pub channels: Vec<usize>,
    /// Same-padded 3×3 convolutions per encoder stage.
    pub convs_per_stage: usize,
    /// Stride of the map the candidates are read from (a power of two): the decoder upsamples the deepest stage
    /// ×2 at a time, each time concatenating the encoder stage of that stride and convolving, until it gets there.
    pub readout_stride_px: usize,
    /// Channels of the readout map (what each candidate reads at its pixel).
    pub readout_channels: usize,
    /// Width of the pooled summary of the deepest stage (given to every candidate and to the bypass head).
    pub global_channels: usize,
    /// Scalar features of each spot candidate (already scaled).
    pub spot_features: usize,
    /// Scalar features of the vehicle (the bypass head's input beside the summary).
    pub vehicle_features: usize,
    /// Width of the heads' hidden layer.
    pub hidden: usize,
    /// Batch-norm epsilon.
    pub bn_eps: f64,
    /// Batch-norm running-statistics momentum (PyTorch convention).
    pub bn_momentum: f64,
    /// Negative slope of every LeakyReLU.
    pub leaky_slope: f64,
}

fn sees_picture() -> bool {
    true
}

impl DenseConfig {
    /// The names [`DenseConfig::preset`] knows.
    pub const PRESETS: &'static [&'static str] = &["dense", "dense-200", "dense-scalars", "dense-tiny"];

    /// A named preset:
    /// - `dense`: the paper's window and resolution (the `intent` raster preset: 400 × 400 px, 0.1 m/px, ±20 m),
    ///   a U-Net-lite encoder of five stages of two 3×3 convolutions (16, 32, 64, 64, 64 channels, strides 1 to
    ///   16), decoded to stride 4 (a spot, 25 × 50 px, spans 6 × 12 cells of the readout map), 32 readout and 32
    ///   summary channels, a 64-wide hidden layer; 8 spot and 3 vehicle features.
    /// - `dense-200`: the same ±20 m window at 0.2 m/px (200 × 200 px), four stages (16, 32, 64, 64; strides 1 to
    ///   8), read at stride 4 (a spot spans 3 × 6 cells): a quarter of the pixels.
    /// - `dense-scalars`: `dense-200` without the picture (the scalar features alone, same candidates and heads).
    /// - `dense-tiny`: the same design at 48 px, 0.8 m/px and 4-8-8 channels read at stride 2, for tests.
    pub fn preset(name: &str) -> Result<DenseConfig> {
        let dense = DenseConfig {
            preset: name.into(),
            raster: RasterConfig::intent(),
            picture: true,
            channels: vec![16, 32, 64, 64, 64],
            convs_per_stage: 2,
            readout_stride_px: 4,
            readout_channels: 32,
            global_channels: 32,
            spot_features: super::SPOT_FEATURES,
            vehicle_features: super::VEHICLE_FEATURES,
            hidden: 64,
            bn_eps: 1e-5,
            bn_momentum: 0.1,
            leaky_slope: 0.01,
        };
        let dense_200 = DenseConfig {
            raster: RasterConfig {
                size_px: 200,
                resolution_m_per_px: 0.2,
                spot_window_half_px: 4,
                ..RasterConfig::intent()
            },
            channels: vec![16, 32, 64, 64],
            ..dense.clone()
        };
        let cfg = match name {
            "dense" => dense,
            "dense-scalars" => DenseConfig {
                picture: false,
                ..dense_200
            },
            "dense-200" => dense_200,
            "dense-tiny" => DenseConfig {
                raster: RasterConfig {
                    size_px: 48,
                    resolution_m_per_px: 0.8,
                    spot_window_half_px: 1,
                    ..RasterConfig::intent()
                },
                channels: vec![4, 8, 8],
                readout_stride_px: 2,
                readout_channels: 8,
                global_channels: 8,
                hidden: 16,
                ..dense
            },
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

    /// The stride of the deepest encoder stage, pixels.
    pub fn deepest_stride_px(&self) -> usize {
        1 << self.channels.len().saturating_sub(1)
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        self.raster.validate().map_err(|e| Error::InvalidConfig {
            field: "raster",
            reason: e.to_string(),
        })?;
        if self.channels.is_empty() || self.channels.len() > 8 || self.channels.contains(&0) {
            return bad(
                "channels",
                format!("{:?}: 1 to 8 stages, each with channels", self.channels),
            );
        }
        if self.convs_per_stage == 0 {
            return bad("convs_per_stage", "must be at least 1".into());
        }
        let deepest = self.deepest_stride_px();
        let s = self.raster.size_px as usize;
        if s % deepest != 0 {
            return bad(
                "raster.size_px",
                format!("{s} px is not a multiple of the deepest stride {deepest} px"),
            );
        }
        let r = self.readout_stride_px;
        if !r.is_power_of_two() || r > deepest {
            return bad(
                "readout_stride_px",
                format!("{r} is not a power of two up to the deepest stride {deepest}"),
            );
        }
        for (field, v) in [
            ("readout_channels", self.readout_channels),
            ("global_channels", self.global_channels),
            ("hidden", self.hidden),
        ] {
            if v == 0 {
                return bad(field, "must be at least 1".into());
            }
        }
        if !(self.bn_eps.is_finite() && self.bn_eps > 0.0) {
            return bad("bn_eps", format!("{} is not a positive number", self.bn_eps));
        }
        if !(0.0..=1.0).contains(&self.bn_momentum) {
            return bad("bn_momentum", format!("{} is not in [0, 1]", self.bn_momentum));
        }
        if !(0.0..1.0).contains(&self.leaky_slope) {
            return bad("leaky_slope", format!("{} is not in [0, 1)", self.leaky_slope));
        }
        // A run of another feature set cannot be fed by this build's inputs (a shape error deep in a forward).
        for (field, v, built) in [
            ("spot_features", self.spot_features, super::SPOT_FEATURES),
            ("vehicle_features", self.vehicle_features, super::VEHICLE_FEATURES),
        ] {
            if v != built {
                return bad(
                    field,
                    format!("{v}, but this build computes {built}: the run was made by another version of the features; retrain it"),
                );
            }
        }
        Ok(())
    }
}
