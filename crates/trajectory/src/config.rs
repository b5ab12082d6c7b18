//! The one configuration of the trajectory model, with named presets.

use layers::ConvStackConfig;
use raster::{RasterConfig, SpotTest};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Frames per second of DLP scenes (the grid stride converts to seconds with it).
pub const FRAMES_PER_S: f64 = 25.0;

/// Which inputs a model sees. Ablations are trained separately (the reference zeroes inputs of one trained model
/// at test time instead; [`crate::model::InputMask`] reproduces that for comparison).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// History poses, history images and the intent.
    Full,
    /// No intent: the intent input is fixed to zero in training and inference (same weight layout as `full`).
    NoIntent,
    /// No images: no CNN, the encoder sees the history poses only.
    NoImage,
}

impl Variant {
    /// The name used on the command line and in run folders (`full`, `no-intent`, `no-image`).
    pub fn as_str(self) -> &'static str {
        match self {
            Variant::Full => "full",
            Variant::NoIntent => "no-intent",
            Variant::NoImage => "no-image",
        }
    }

    /// The variant of a name from [`Variant::as_str`].
    pub fn parse(name: &str) -> Option<Variant> {
        [Variant::Full, Variant::NoIntent, Variant::NoImage]
            .into_iter()
            .find(|v| v.as_str() == name)
    }
}

/// What the output head predicts at each decoder position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputMode {
    /// The next pose itself (the paper).
    Absolute,
    /// The change from the decoder input pose (the previous pose) to the next one; the prediction is still a
    /// network output at every step, only expressed relative to the token it was fed.
    Delta,
}

/// Every setting of the model and of its inputs. Each field is used; [`TrajectoryConfig::validate`] checks them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Model width `D`.
    pub d_model: usize,
    /// Attention heads (divide `d_model`).
    pub heads: usize,
    /// Encoder layers.
    pub encoder_layers: usize,
    /// Decoder layers.
    pub decoder_layers: usize,
    /// Feed-forward width of every layer.
    pub d_ff: usize,
    /// Dropout of the transformer layers.
    pub dropout: f32,
    /// History poses `N_hist`, including t = 0 (the oldest is `−(N_hist − 1)·dt`).
    pub history_steps: usize,
    /// Predicted poses `N_pred`.
    pub future_steps: usize,
    /// Frames between grid points (10 frames = 0.4 s at 25 fps).
    pub stride_frames: usize,
    /// Side of each square history image, pixels (even).
    pub image_size_px: u32,
    /// Metres per pixel of the history images.
    pub image_resolution_m_per_px: f64,
    /// Past poses drawn as a fading tail in each history image.
    pub image_tail_steps: usize,
    /// How the history images judge a spot free (drawn green). The toolkit's occupancy window is 8 pixels, which
    /// is 1.6 m only at 0.1 m/px: at the coarse resolutions of these images it covers most of a spot row and marks
    /// every spot taken, so the presets use the resolution-independent geometric test. Configs without the field
    /// (the shipped weights, trained before it existed) keep the occupancy window they were trained with.
    #[serde(default = "occupancy_window")]
    pub image_spot_test: SpotTest,
    /// The base CNN run on every history image (the intent model's conv stack).
    pub conv: ConvStackConfig,
    /// Which inputs the model sees.
    pub variant: Variant,
    /// What the output head predicts.
    pub output: OutputMode,
    /// Positions (history, decoder tokens, intent) are divided by this before entering the network, and position
    /// outputs multiplied by it, metres (1 = raw metres as in the reference).
    pub position_scale_m: f64,
    /// Whether each history image carries the intent's spot painted purple (the ground-truth spot in training,
    /// each mode's own candidate in prediction). When set, the encoder input depends on the intent, so
    /// multimodal prediction encodes once per mode (all modes in one batch) instead of once per agent.
    pub paint_intent_spot: bool,
    /// Whether the decoder is fed the history poses before `z(0)` (its input `[z(−T+1), ..., z(0), future[..N−1]]`,
    /// outputs read from position `T − 1` on) instead of `z(0)` alone. Teacher forcing lets a decoder take the
    /// speed from the difference of its previous input poses, which at t = 0 it does not have; with the history
    /// as a prefix it has them at every step (an exposure-bias remedy; off in the presets and the shipped weights).
    #[serde(default)]
    pub decoder_history_prefix: bool,
    /// Seed of the weight initialisation.
    pub seed: u64,
}

impl TrajectoryConfig {
    /// The paper's model: D = 52, 16 encoder and 8 decoder layers, 4 heads, FF 2048, dropout 0.14, 10 history
    /// and 10 future poses 0.4 s apart, 100 × 100 history images at 0.4 m/px (the reference's images), Table I conv
    /// stack, absolute outputs in raw metres.
    pub fn paper() -> TrajectoryConfig {
        TrajectoryConfig {
            d_model: 52,
            heads: 4,
            encoder_layers: 16,
            decoder_layers: 8,
            d_ff: 2048,
            dropout: 0.14,
            history_steps: 10,
            future_steps: 10,
            stride_frames: 10,
            image_size_px: 100,
            image_resolution_m_per_px: 0.4,
            image_tail_steps: 10,
            image_spot_test: SpotTest::Geometric,
            conv: ConvStackConfig::table_i(),
            variant: Variant::Full,
            output: OutputMode::Absolute,
            position_scale_m: 1.0,
            paint_intent_spot: false,
            decoder_history_prefix: false,
            seed: 0,
        }
    }

    /// The CPU-trainable model behind the shipped weights: D = 32, 2 encoder and 2 decoder layers, 4 heads, FF 128,
    /// no dropout (short training runs underfit), 64 × 64 history images at 0.625 m/px (the same ±20 m window as
    /// the paper's images), Table I conv stack without dropout, per-step deltas with positions in units of 10 m.
    ///
    /// Measured on the project's 2 shared vCPUs (load average about 9 from other jobs): about 30 training
    /// samples/s with images (batch 32, images rendered on the fly), about 590 samples/s for the no-image variant;
    /// 3-mode prediction for one agent 12-25 ms (`examples/latency.rs`, `benches/`).
    pub fn small() -> TrajectoryConfig {
        TrajectoryConfig {
            d_model: 32,
            heads: 4,
            encoder_layers: 2,
            decoder_layers: 2,
            d_ff: 128,
            dropout: 0.0,
            image_size_px: 64,
            image_resolution_m_per_px: 0.625,
            conv: ConvStackConfig {
                dropout: 0.0,
                ..ConvStackConfig::table_i()
            },
            output: OutputMode::Delta,
            position_scale_m: 10.0,
            ..TrajectoryConfig::paper()
        }
    }

    /// A tiny model for tests: D = 8, one layer each, 2 heads, 4 history and 4 future poses, 32 × 32 images.
    pub fn tiny() -> TrajectoryConfig {
        TrajectoryConfig {
            d_model: 8,
            heads: 2,
            encoder_layers: 1,
            decoder_layers: 1,
            d_ff: 16,
            dropout: 0.0,
            history_steps: 4,
            future_steps: 4,
            image_size_px: 32,
            image_resolution_m_per_px: 1.25,
            image_tail_steps: 2,
            conv: ConvStackConfig {
                dropout: 0.0,
                ..ConvStackConfig::table_i()
            },
            output: OutputMode::Delta,
            position_scale_m: 10.0,
            ..TrajectoryConfig::paper()
        }
    }

    /// A preset by name: `paper`, `small` or `tiny`.
    pub fn preset(name: &str) -> Option<TrajectoryConfig> {
        match name {
            "paper" => Some(TrajectoryConfig::paper()),
            "small" => Some(TrajectoryConfig::small()),
            "tiny" => Some(TrajectoryConfig::tiny()),
            _ => None,
        }
    }

    /// The names [`TrajectoryConfig::preset`] knows.
    pub const PRESETS: &'static [&'static str] = &["paper", "small", "tiny"];

    /// This configuration with another variant.
    pub fn with_variant(mut self, variant: Variant) -> TrajectoryConfig {
        self.variant = variant;
        self
    }

    /// Poses fed to the decoder before its first prediction: the history before `z(0)` with
    /// [`TrajectoryConfig::decoder_history_prefix`], else none.
    pub fn decoder_prefix_len(&self) -> usize {
        if self.decoder_history_prefix {
            self.history_steps - 1
        } else {
            0
        }
    }

    /// Seconds between grid points.
    pub fn dt_s(&self) -> f64 {
        self.stride_frames as f64 / FRAMES_PER_S
    }

    /// Whether the model has a CNN over history images.
    pub fn uses_images(&self) -> bool {
        self.variant != Variant::NoImage
    }

    /// Whether the model sees the intent.
    pub fn uses_intent(&self) -> bool {
        self.variant != Variant::NoIntent
    }

    /// Length of one image's CNN features (0 without images).
    pub fn image_features(&self) -> usize {
        if self.uses_images() {
            self.conv
                .flat_dim(self.image_size_px as usize, self.image_size_px as usize)
                .unwrap_or(0)
        } else {
            0
        }
    }

    /// The rasterizer settings of the history images (the `trajectory` preset with this size, resolution, tail
    /// and spot test; tails use the grid stride).
    pub fn raster_config(&self) -> RasterConfig {
        RasterConfig {
            spot_test: self.image_spot_test,
            size_px: self.image_size_px,
            resolution_m_per_px: self.image_resolution_m_per_px,
            tail_steps: self.image_tail_steps,
            tail_stride: self.stride_frames,
            ..RasterConfig::trajectory()
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| Err(Error::InvalidConfig { field, reason });
        if self.d_model == 0 || self.heads == 0 || self.d_model % self.heads != 0 {
            return bad(
                "heads",
                format!(
                    "d_model {} is not a positive multiple of {} heads",
                    self.d_model, self.heads
                ),
            );
        }
        if self.encoder_layers == 0 {
            return bad("encoder_layers", "at least one layer".into());
        }
        if self.decoder_layers == 0 {
            return bad("decoder_layers", "at least one layer".into());
        }
        if self.d_ff == 0 {
            return bad("d_ff", "must be positive".into());
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", format!("{} is not in [0, 1)", self.dropout));
        }
        if self.history_steps == 0 {
            return bad("history_steps", "at least one pose (t = 0)".into());
        }
        if self.future_steps == 0 {
            return bad("future_steps", "at least one step".into());
        }
        if self.stride_frames == 0 {
            return bad("stride_frames", "must be positive".into());
        }
        if !(self.position_scale_m.is_finite() && self.position_scale_m > 0.0) {
            return bad("position_scale_m", format!("{} is not positive", self.position_scale_m));
        }
        if self.uses_images() {
            self.raster_config().validate().map_err(|e| {
                // Name the field of this config that the rasterizer's field comes from.
                let field = match &e {
                    raster::Error::InvalidConfig { field, .. } => match *field {
                        "resolution_m_per_px" => "image_resolution_m_per_px",
                        "tail_steps" => "image_tail_steps",
                        "tail_stride" => "stride_frames",
                        "spot_test" => "image_spot_test",
                        _ => "image_size_px",
                    },
                    _ => "image_size_px",
                };
                Error::InvalidConfig {
                    field,
                    reason: e.to_string(),
                }
            })?;
            if let Err((field, reason)) = self.conv.check() {
                return bad("conv", format!("{field}: {reason}"));
            }
            if self.image_features() == 0 {
                return bad(
                    "image_size_px",
                    format!("{} px is too small for the conv stack", self.image_size_px),
                );
            }
        }
        Ok(())
    }
}

/// The spot test of configs written before [`TrajectoryConfig::image_spot_test`] existed.
fn occupancy_window() -> SpotTest {
    SpotTest::OccupancyWindow
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip() {
        for name in TrajectoryConfig::PRESETS {
            let c = TrajectoryConfig::preset(name).expect("preset");
            c.validate().expect("valid");
            let json = serde_json::to_string(&c).expect("json");
            let back: TrajectoryConfig = serde_json::from_str(&json).expect("back");
            assert_eq!(back, c);
        }
        assert!(TrajectoryConfig::preset("huge").is_none());
        let p = TrajectoryConfig::paper();
        assert_eq!((p.d_model, p.encoder_layers, p.decoder_layers, p.heads), (52, 16, 8, 4));
        assert!((p.dropout - 0.14).abs() < 1e-7);
        assert!((p.dt_s() - 0.4).abs() < 1e-12);
        // 100 px under Table I: 3 x 9 x 9 features per image.
        assert_eq!(p.image_features(), 243);
        assert_eq!(p.clone().with_variant(Variant::NoImage).image_features(), 0);
        assert_eq!(p.raster_config().spot_test, SpotTest::Geometric);
        // A config without the field (the shipped weights) reads as the occupancy window it was trained with.
        let mut v = serde_json::to_value(&p).expect("value");
        v.as_object_mut().expect("object").remove("image_spot_test");
        let old: TrajectoryConfig = serde_json::from_value(v).expect("old config");
        assert_eq!(old.raster_config().spot_test, SpotTest::OccupancyWindow);
    }

    #[test]
    fn bad_fields_are_named() {
        let check = |c: TrajectoryConfig, field: &str| match c.validate() {
            Err(Error::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
            other => panic!("expected {field} error, got {other:?}"),
        };
        check(
            TrajectoryConfig {
                heads: 3,
                ..TrajectoryConfig::tiny()
            },
            "heads",
        );
        check(
            TrajectoryConfig {
                dropout: 1.5,
                ..TrajectoryConfig::tiny()
            },
            "dropout",
        );
        check(
            TrajectoryConfig {
                future_steps: 0,
                ..TrajectoryConfig::tiny()
            },
            "future_steps",
        );
        check(
            TrajectoryConfig {
                image_size_px: 16,
                ..TrajectoryConfig::tiny()
            },
            "image_size_px",
        );
        check(
            TrajectoryConfig {
                position_scale_m: f64::NAN,
                ..TrajectoryConfig::tiny()
            },
            "position_scale_m",
        );
        check(
            TrajectoryConfig {
                image_resolution_m_per_px: -1.0,
                ..TrajectoryConfig::tiny()
            },
            "image_resolution_m_per_px",
        );
        // The conv stack is checked as a whole (a zero kernel used to panic computing the image features).
        let mut zero_kernel = TrajectoryConfig::tiny();
        zero_kernel.conv.blocks[0].kernel = 0;
        check(zero_kernel, "conv");
        let mut bad_eps = TrajectoryConfig::tiny();
        bad_eps.conv.bn_eps = -1e-5;
        check(bad_eps, "conv");
        // Without images the image size is not used.
        TrajectoryConfig {
            image_size_px: 16,
            ..TrajectoryConfig::tiny().with_variant(Variant::NoImage)
        }
        .validate()
        .expect("no-image ignores the image size");
        for v in [Variant::Full, Variant::NoIntent, Variant::NoImage] {
            assert_eq!(Variant::parse(v.as_str()), Some(v));
        }
    }
}
