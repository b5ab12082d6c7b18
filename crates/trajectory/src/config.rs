//! The one configuration of the trajectory model, with named presets.
//!
//! A config holds its whole raster config ([`TrajectoryConfig::raster`]), so what a trained model sees does not
//! change when a raster preset is edited. Configs written before that (the shipped weights: four `image_*` fields,
//! the rest taken from the `trajectory` raster preset) still read, as exactly the raster config they were trained
//! with ([`TrajectoryConfig`]'s `Deserialize` goes through a private file mirror that accepts both forms).

use std::fmt;
use std::str::FromStr;

use layers::ConvStackConfig;
use raster::{RasterConfig, SpotTest};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which inputs a model sees. Ablations are trained separately (the reference zeroes inputs of one trained model
/// at test time instead; [`crate::model::InputMask`] reproduces that for comparison).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// History poses, history images and the intent.
    Full,
    /// No intent: the intent input is fixed to zero in training and inference (same weight layout as `full`).
    #[serde(alias = "no_intent")]
    NoIntent,
    /// No images: no CNN, the encoder sees the history poses only.
    #[serde(alias = "no_image")]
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

    /// Every variant, in the order of the paper's figure.
    pub const ALL: [Variant; 3] = [Variant::Full, Variant::NoIntent, Variant::NoImage];

    /// The spelling in the keys of evaluation JSON (`full`, `no_intent`, `no_image`): [`Variant::as_str`] with
    /// `_` for `-`, kept because every evaluation output written so far uses it.
    pub fn json_key(self) -> &'static str {
        match self {
            Variant::Full => "full",
            Variant::NoIntent => "no_intent",
            Variant::NoImage => "no_image",
        }
    }

    /// The variant of a name in either spelling ([`Variant::as_str`] or [`Variant::json_key`]), so that a user
    /// may type the one they have read.
    pub fn parse(name: &str) -> Option<Variant> {
        Variant::ALL
            .into_iter()
            .find(|v| v.as_str() == name || v.json_key() == name)
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Variant {
    type Err = Error;

    /// `full`, `no-intent` or `no-image` (or `no_intent`, `no_image`; for clap: an unknown name is refused while
    /// parsing the command line).
    fn from_str(s: &str) -> Result<Variant> {
        Variant::parse(s).ok_or_else(|| Error::InvalidConfig {
            field: "variant",
            reason: format!("unknown variant {s:?} (known: full, no-intent, no-image)"),
        })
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
#[serde(try_from = "file::ConfigFile")]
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
    /// The history images, whole: square crops of `raster.size_px` pixels (even) at `raster.resolution_m_per_px`,
    /// with `raster.tail_steps` past poses as a fading tail (the presets: one tail pose per grid step). The presets
    /// judge a spot free with the resolution-independent geometric test: the toolkit's occupancy window is 8
    /// pixels, which is 1.6 m only at 0.1 m/px, and at these coarse resolutions it covers most of a spot row and
    /// marks every spot taken. (Configs written before this field read as the raster config they were trained
    /// with; see the module docs.)
    pub raster: RasterConfig,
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
            raster: RasterConfig {
                spot_test: SpotTest::Geometric,
                ..RasterConfig::trajectory()
            },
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
            raster: RasterConfig {
                size_px: 64,
                resolution_m_per_px: 0.625,
                ..TrajectoryConfig::paper().raster
            },
            conv: ConvStackConfig {
                dropout: 0.0,
                ..ConvStackConfig::table_i()
            },
            output: OutputMode::Delta,
            position_scale_m: 10.0,
            ..TrajectoryConfig::paper()
        }
    }

    /// A tiny model for tests: [`TrajectoryConfig::small`] with D = 8, one layer each, 2 heads, FF 16, 4 history
    /// and 4 future poses, 32 × 32 images at 1.25 m/px with 2 tail steps.
    pub fn tiny() -> TrajectoryConfig {
        let small = TrajectoryConfig::small();
        TrajectoryConfig {
            d_model: 8,
            heads: 2,
            encoder_layers: 1,
            decoder_layers: 1,
            d_ff: 16,
            history_steps: 4,
            future_steps: 4,
            raster: RasterConfig {
                size_px: 32,
                resolution_m_per_px: 1.25,
                tail_steps: 2,
                ..small.raster.clone()
            },
            ..small
        }
    }

    /// A preset by name: `paper`, `small` or `tiny` ([`TrajectoryConfig::PRESETS`]).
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
        // Divided by the frame rate (25, exact), not multiplied by the period: k · 0.04 is not k / 25 in floats.
        self.stride_frames as f64 / (1.0 / dlp_data::FRAME_PERIOD_S)
    }

    /// Whether the model has a CNN over history images.
    pub fn uses_images(&self) -> bool {
        self.variant != Variant::NoImage
    }

    /// Whether the model sees the intent.
    pub fn uses_intent(&self) -> bool {
        self.variant != Variant::NoIntent
    }

    /// Side of the square history images, pixels.
    pub fn image_size_px(&self) -> usize {
        self.raster.size_px as usize
    }

    /// Length of one image's CNN features (0 without images).
    pub fn image_features(&self) -> usize {
        if self.uses_images() {
            self.conv
                .flat_dim(self.image_size_px(), self.image_size_px())
                .unwrap_or(0)
        } else {
            0
        }
    }

    /// The rasterizer settings of the history images ([`TrajectoryConfig::raster`]).
    pub fn raster_config(&self) -> RasterConfig {
        self.raster.clone()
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
            self.raster.validate().map_err(|e| {
                // Name the field as this config holds it.
                let field = match &e {
                    raster::Error::InvalidConfig { field, .. } => match *field {
                        "size_px" => "raster.size_px",
                        "resolution_m_per_px" => "raster.resolution_m_per_px",
                        "spot_margin_m" => "raster.spot_margin_m",
                        "spot_window_half_px" => "raster.spot_window_half_px",
                        "tail_steps" => "raster.tail_steps",
                        "tail_stride" => "raster.tail_stride",
                        _ => "raster",
                    },
                    _ => "raster",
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
                    "raster.size_px",
                    format!("{} px is too small for the conv stack", self.raster.size_px),
                );
            }
        }
        Ok(())
    }
}

/// `config.json` as written, in both forms: with `raster` (every config written since it existed), or with the
/// four `image_*` fields of earlier configs, whose other raster settings came from the `trajectory` raster preset
/// and whose tails used the grid stride. Reading an earlier config gives exactly the raster config its model was
/// trained with (a test pins the shipped weights' configs to spelled-out values, so an edit of the preset that
/// would change them fails).
mod file {
    use layers::ConvStackConfig;
    use raster::{RasterConfig, SpotTest};
    use serde::Deserialize;

    use super::{OutputMode, TrajectoryConfig, Variant};

    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    pub(super) struct ConfigFile {
        d_model: usize,
        heads: usize,
        encoder_layers: usize,
        decoder_layers: usize,
        d_ff: usize,
        dropout: f32,
        history_steps: usize,
        future_steps: usize,
        stride_frames: usize,
        #[serde(default)]
        raster: Option<RasterConfig>,
        #[serde(default)]
        image_size_px: Option<u32>,
        #[serde(default)]
        image_resolution_m_per_px: Option<f64>,
        #[serde(default)]
        image_tail_steps: Option<usize>,
        /// Absent in the earliest configs (the shipped weights' first runs), which used the occupancy window.
        #[serde(default)]
        image_spot_test: Option<SpotTest>,
        conv: ConvStackConfig,
        variant: Variant,
        output: OutputMode,
        position_scale_m: f64,
        paint_intent_spot: bool,
        #[serde(default)]
        decoder_history_prefix: bool,
        seed: u64,
    }

    /// The raster config of a config written before [`TrajectoryConfig::raster`] existed.
    fn legacy_raster(f: &ConfigFile) -> Result<RasterConfig, String> {
        let missing = |name: &str| format!("missing field `raster` (or the earlier `{name}`)");
        Ok(RasterConfig {
            size_px: f.image_size_px.ok_or_else(|| missing("image_size_px"))?,
            resolution_m_per_px: f
                .image_resolution_m_per_px
                .ok_or_else(|| missing("image_resolution_m_per_px"))?,
            tail_steps: f.image_tail_steps.ok_or_else(|| missing("image_tail_steps"))?,
            tail_stride: f.stride_frames,
            spot_test: f.image_spot_test.unwrap_or(SpotTest::OccupancyWindow),
            ..RasterConfig::trajectory()
        })
    }

    impl TryFrom<ConfigFile> for TrajectoryConfig {
        type Error = String;

        fn try_from(f: ConfigFile) -> Result<Self, String> {
            let legacy = f.image_size_px.is_some()
                || f.image_resolution_m_per_px.is_some()
                || f.image_tail_steps.is_some()
                || f.image_spot_test.is_some();
            let raster = match f.raster.clone() {
                Some(_) if legacy => {
                    return Err("`raster` and the earlier `image_*` fields together: give `raster` alone".into())
                }
                Some(r) => r,
                None => legacy_raster(&f)?,
            };
            Ok(TrajectoryConfig {
                d_model: f.d_model,
                heads: f.heads,
                encoder_layers: f.encoder_layers,
                decoder_layers: f.decoder_layers,
                d_ff: f.d_ff,
                dropout: f.dropout,
                history_steps: f.history_steps,
                future_steps: f.future_steps,
                stride_frames: f.stride_frames,
                raster,
                conv: f.conv,
                variant: f.variant,
                output: f.output,
                position_scale_m: f.position_scale_m,
                paint_intent_spot: f.paint_intent_spot,
                decoder_history_prefix: f.decoder_history_prefix,
                seed: f.seed,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `cfg` as a config written before [`TrajectoryConfig::raster`] existed.
    fn legacy_json(cfg: &TrajectoryConfig, spot_test: Option<SpotTest>) -> serde_json::Value {
        let mut v = serde_json::to_value(cfg).expect("value");
        let o = v.as_object_mut().expect("object");
        o.remove("raster");
        o.insert("image_size_px".into(), cfg.raster.size_px.into());
        o.insert(
            "image_resolution_m_per_px".into(),
            cfg.raster.resolution_m_per_px.into(),
        );
        o.insert("image_tail_steps".into(), cfg.raster.tail_steps.into());
        if let Some(t) = spot_test {
            o.insert("image_spot_test".into(), serde_json::to_value(t).expect("spot test"));
        }
        v
    }

    #[test]
    fn presets_validate_and_round_trip() {
        for name in TrajectoryConfig::PRESETS {
            let c = TrajectoryConfig::preset(name).expect("preset");
            c.validate().expect("valid");
            let json = serde_json::to_string(&c).expect("json");
            assert!(
                json.contains("\"raster\":{") && !json.contains("image_size_px"),
                "{json}"
            );
            let back: TrajectoryConfig = serde_json::from_str(&json).expect("back");
            assert_eq!(back, c);
            // The tails follow the grid stride in every preset.
            assert_eq!(c.raster.tail_stride, c.stride_frames);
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
    }

    #[test]
    fn configs_written_before_the_raster_field_read_as_the_raster_they_were_trained_with() {
        for name in TrajectoryConfig::PRESETS {
            let c = TrajectoryConfig::preset(name).expect("preset");
            let old: TrajectoryConfig =
                serde_json::from_value(legacy_json(&c, Some(c.raster.spot_test))).expect("earlier config");
            assert_eq!(old, c, "{name}");
        }
        // Without `image_spot_test` (the earliest configs): the occupancy window they were trained with.
        let p = TrajectoryConfig::small();
        let old: TrajectoryConfig = serde_json::from_value(legacy_json(&p, None)).expect("earliest config");
        assert_eq!(old.raster.spot_test, SpotTest::OccupancyWindow);
        // Both forms at once, or neither, are refused.
        let mut both = legacy_json(&p, None);
        both["raster"] = serde_json::to_value(&p.raster).expect("raster");
        let err = serde_json::from_value::<TrajectoryConfig>(both).expect_err("both forms");
        assert!(err.to_string().contains("together"), "{err}");
        let mut neither = legacy_json(&p, None);
        neither.as_object_mut().expect("object").remove("image_size_px");
        let err = serde_json::from_value::<TrajectoryConfig>(neither).expect_err("no size");
        assert!(err.to_string().contains("image_size_px"), "{err}");
        let mut typo = serde_json::to_value(&p).expect("value");
        typo["image_sise_px"] = 3.into();
        assert!(serde_json::from_value::<TrajectoryConfig>(typo).is_err());
    }

    #[test]
    fn bad_fields_are_named() {
        let check = |c: TrajectoryConfig, field: &str| match c.validate() {
            Err(Error::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
            other => panic!("expected {field} error, got {other:?}"),
        };
        let tiny_raster = |f: &dyn Fn(&mut RasterConfig)| {
            let mut c = TrajectoryConfig::tiny();
            f(&mut c.raster);
            c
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
        check(tiny_raster(&|r| r.size_px = 16), "raster.size_px");
        check(tiny_raster(&|r| r.size_px = 31), "raster.size_px");
        check(
            TrajectoryConfig {
                position_scale_m: f64::NAN,
                ..TrajectoryConfig::tiny()
            },
            "position_scale_m",
        );
        check(
            tiny_raster(&|r| r.resolution_m_per_px = -1.0),
            "raster.resolution_m_per_px",
        );
        check(tiny_raster(&|r| r.tail_stride = 0), "raster.tail_stride");
        // The conv stack is checked as a whole (a zero kernel used to panic computing the image features).
        let mut zero_kernel = TrajectoryConfig::tiny();
        zero_kernel.conv.blocks[0].kernel = 0;
        check(zero_kernel, "conv");
        let mut bad_eps = TrajectoryConfig::tiny();
        bad_eps.conv.bn_eps = -1e-5;
        check(bad_eps, "conv");
        // Without images the image size is not used.
        let mut no_image = TrajectoryConfig::tiny().with_variant(Variant::NoImage);
        no_image.raster.size_px = 16;
        no_image.validate().expect("no-image ignores the image size");
    }

    #[test]
    fn variants_parse_and_print_their_names() {
        for v in Variant::ALL {
            assert_eq!(Variant::parse(v.as_str()), Some(v));
            assert_eq!(v.to_string().parse::<Variant>().expect("round trip"), v);
            // Either spelling reads as the variant: the one of the command line and the one of the JSON keys.
            assert_eq!(Variant::parse(v.json_key()), Some(v));
        }
        let err = "no-intents".parse::<Variant>().expect_err("not a variant");
        assert!(err.to_string().contains("no-intent"), "{err}");
    }
}
