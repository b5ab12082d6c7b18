//! The dense intent model: one encoder-decoder pass per group picture, every spot candidate scored from the
//! feature vector read (bilinearly) at its pixel, the bypass from a pooled summary.

use candle_core::{Device, Tensor};
use candle_nn::{Linear, VarBuilder};
use layers::conv_block::{BnLeaky, ConvBnLeaky};
use layers::readout::{bilinear_read, ReadPoint};

use super::config::DenseConfig;
use crate::error::{Error, Result};
use crate::model::GroupSpan;

/// A spot candidate's place in the batch: its picture (batch item) and pixel (image column, row in the picture's
/// row order).
pub type SpotPixel = ReadPoint;

/// The logits of a forward pass.
#[derive(Debug, Clone)]
pub struct DenseLogits {
    /// One per spot candidate, in the order given: `[N]`.
    pub spots: Tensor,
    /// One per picture (its bypass candidate): `[B]`.
    pub bypass: Tensor,
}

/// A two-layer head: `Linear → LeakyReLU → Linear(1)`.
struct Head {
    fc1: Linear,
    fc2: Linear,
    slope: f64,
}

impl Head {
    fn new(inputs: usize, hidden: usize, slope: f64, vb: VarBuilder<'_>) -> Result<Head> {
        Ok(Head {
            fc1: candle_nn::linear(inputs, hidden, vb.pp("fc1"))?,
            fc2: candle_nn::linear(hidden, 1, vb.pp("fc2"))?,
            slope,
        })
    }

    /// `[N, inputs]` → `[N]`.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = candle_nn::ops::leaky_relu(&layers::ops::linear(&self.fc1, x)?, self.slope)?;
        Ok(layers::ops::linear(&self.fc2, &h)?.squeeze(1)?)
    }
}

/// The encoder-decoder of the picture and its two outputs' last layers.
struct Picture {
    encoder: Vec<Vec<ConvBnLeaky>>,
    /// Decoder steps from the deepest stage up, each arriving at the stage of index `level`.
    decoder: Vec<(usize, ConvBnLeaky)>,
    read: ConvBnLeaky,
    global: Linear,
}

/// What the picture adds: its own heads, whose outputs are scaled by a learned gate (initially 0) and added to
/// the scalar heads' logits.
struct PictureBranch {
    net: Picture,
    spot_head: Head,
    bypass_head: Head,
    /// `[spot gate, bypass gate]`.
    gate: Tensor,
}

/// The dense intent model. Variables: `spot.{fc1,fc2}.*` and `bypass.{fc1,fc2}.*` (the scalar heads: a spot's sees
/// `[spot features, vehicle features]`, the bypass's `[vehicle features]`), and when the config sees the picture
/// `enc.{k}.{j}.{conv,bn}.*` (stage `k`, convolution `j`), `dec.{l}.*` (the decoder step that arrives at encoder
/// stage `l`), `read.*` (1×1 to the readout channels), `global.{weight,bias}`, the picture heads `spot_pic.*`
/// (`[readout, spot features, summary, vehicle features]`) and `bypass_pic.*` (`[summary, vehicle features]`), and
/// `picture.gate` (`[2]`, initially 0).
///
/// A logit is the scalar head's plus its gate times the picture head's (ReZero-style): at initialisation the
/// model is the scalar model, so the picture can only add what it learns, and a scalar run's heads warm-start it
/// (`train.init_from`).
pub struct DenseModel {
    cfg: DenseConfig,
    picture: Option<PictureBranch>,
    spot_head: Head,
    bypass_head: Head,
}

impl DenseModel {
    /// Builds the model on `vb` (PyTorch's default initialisation).
    pub fn new(cfg: &DenseConfig, vb: VarBuilder<'_>) -> Result<DenseModel> {
        cfg.validate()?;
        let act = BnLeaky {
            eps: cfg.bn_eps,
            momentum: cfg.bn_momentum,
            slope: cfg.leaky_slope,
        };
        let (hidden, slope) = (cfg.hidden, cfg.leaky_slope);
        let picture = if cfg.picture {
            let (r, g) = (cfg.readout_channels, cfg.global_channels);
            Some(PictureBranch {
                net: Picture::new(cfg, act, vb.clone())?,
                spot_head: Head::new(
                    r + cfg.spot_features + g + cfg.vehicle_features,
                    hidden,
                    slope,
                    vb.pp("spot_pic"),
                )?,
                bypass_head: Head::new(g + cfg.vehicle_features, hidden, slope, vb.pp("bypass_pic"))?,
                gate: vb
                    .pp("picture")
                    .get_with_hints(2, "gate", candle_nn::Init::Const(0.0))?,
            })
        } else {
            None
        };
        let spot_head = Head::new(cfg.spot_features + cfg.vehicle_features, hidden, slope, vb.pp("spot"))?;
        let bypass_head = Head::new(cfg.vehicle_features, hidden, slope, vb.pp("bypass"))?;
        Ok(DenseModel {
            cfg: cfg.clone(),
            picture,
            spot_head,
            bypass_head,
        })
    }
}

impl Picture {
    fn new(cfg: &DenseConfig, act: BnLeaky, vb: VarBuilder<'_>) -> Result<Picture> {
        let mut encoder = Vec::with_capacity(cfg.channels.len());
        let mut c_in = 5; // RGB + x, y coordinates
        for (k, &c) in cfg.channels.iter().enumerate() {
            let mut stage = Vec::with_capacity(cfg.convs_per_stage);
            for j in 0..cfg.convs_per_stage {
                stage.push(ConvBnLeaky::new(c_in, c, 3, act, vb.pp(format!("enc.{k}.{j}")))?);
                c_in = c;
            }
            encoder.push(stage);
        }
        let mut decoder = Vec::new();
        let mut level = cfg.channels.len() - 1;
        let mut c_here = cfg.channels[level];
        while (1usize << level) > cfg.readout_stride_px {
            let target = level - 1;
            let c_skip = cfg.channels[target];
            let block = ConvBnLeaky::new(c_here + c_skip, c_skip, 3, act, vb.pp(format!("dec.{target}")))?;
            decoder.push((target, block));
            level = target;
            c_here = c_skip;
        }
        let read = ConvBnLeaky::new(c_here, cfg.readout_channels, 1, act, vb.pp("read"))?;
        let deepest = cfg.channels[cfg.channels.len() - 1];
        let global = candle_nn::linear(deepest, cfg.global_channels, vb.pp("global"))?;
        Ok(Picture {
            encoder,
            decoder,
            read,
            global,
        })
    }

    /// The readout map and the pooled summary of `images` (`[B, 3, S, S]`): `([B, R, S/r, S/r], [B, G])`.
    fn encode(&self, images: &Tensor, slope: f64, train: bool) -> Result<(Tensor, Tensor)> {
        let (b, _, s, _) = images.dims4()?;
        let ramp = Tensor::arange(0u32, s as u32, images.device())?
            .to_dtype(images.dtype())?
            .affine(2.0 / s as f64, 1.0 / s as f64 - 1.0)?;
        let xs = ramp.reshape((1, 1, 1, s))?.broadcast_as((b, 1, s, s))?;
        let ys = ramp.reshape((1, 1, s, 1))?.broadcast_as((b, 1, s, s))?;
        let mut h = Tensor::cat(&[images, &xs, &ys], 1)?;
        let mut skips = Vec::with_capacity(self.encoder.len());
        for (k, stage) in self.encoder.iter().enumerate() {
            if k > 0 {
                h = layers::ops::max_pool2x2(&h)?;
            }
            for block in stage {
                h = block.forward_t(&h, train)?;
            }
            skips.push(h.clone());
        }
        let pooled = h.flatten_from(2)?.mean(2)?;
        let summary = candle_nn::ops::leaky_relu(&layers::ops::linear(&self.global, &pooled)?, slope)?;
        for (level, block) in &self.decoder {
            let up = layers::ops::upsample_nearest2x(&h)?;
            h = block.forward_t(&Tensor::cat(&[&up, &skips[*level]], 1)?, train)?;
        }
        Ok((self.read.forward_t(&h, train)?, summary))
    }
}

impl DenseModel {
    /// The configuration.
    pub fn config(&self) -> &DenseConfig {
        &self.cfg
    }

    /// The device of the model's variables.
    pub fn device(&self) -> &Device {
        self.spot_head.fc1.weight().device()
    }

    /// Logits of every spot candidate and of each picture's bypass. `train` selects batch statistics.
    ///
    /// # Shapes
    /// `images: [B, 3, S, S]` (S = `raster.size_px`; `[B, 0]` when the config sees no picture), `spots`: N pixels (items `< B`), `spot_features:
    /// [N, spot_features]`, `vehicle_features: [B, vehicle_features]` → `spots: [N]`, `bypass: [B]`.
    pub fn forward_t(
        &self,
        images: &Tensor,
        spots: &[SpotPixel],
        spot_features: &Tensor,
        vehicle_features: &Tensor,
        train: bool,
    ) -> Result<DenseLogits> {
        let s = self.cfg.raster.size_px as usize;
        let shape = |what: &'static str, expected: String, got: &Tensor| Error::Shape {
            what,
            expected,
            got: format!("{:?}", got.dims()),
        };
        let b = match (self.cfg.picture, images.dims()) {
            (true, &[b, 3, h, w]) if b > 0 && (h, w) == (s, s) => b,
            (false, &[b, 0]) if b > 0 => b,
            (true, _) => return Err(shape("images", format!("[B >= 1, 3, {s}, {s}]"), images)),
            (false, _) => {
                return Err(shape(
                    "images",
                    "[B >= 1, 0] (the model sees no picture)".into(),
                    images,
                ))
            }
        };
        if spot_features.dims() != [spots.len(), self.cfg.spot_features] {
            return Err(shape(
                "spot_features",
                format!("[{}, {}]", spots.len(), self.cfg.spot_features),
                spot_features,
            ));
        }
        if vehicle_features.dims() != [b, self.cfg.vehicle_features] {
            return Err(shape(
                "vehicle_features",
                format!("[{b}, {}]", self.cfg.vehicle_features),
                vehicle_features,
            ));
        }
        let dtype = images.dtype();
        let vehicle = vehicle_features.to_dtype(dtype)?;
        let encoded = match &self.picture {
            Some(p) => Some((p, p.net.encode(images, self.cfg.leaky_slope, train)?)),
            None => None,
        };
        let mut bypass = self.bypass_head.forward(&vehicle)?;
        if let Some((p, (_, summary))) = &encoded {
            let extra = p.bypass_head.forward(&Tensor::cat(&[summary, &vehicle], 1)?)?;
            bypass = (bypass + extra.broadcast_mul(&p.gate.narrow(0, 1, 1)?)?)?;
        }
        let spots_logits = if spots.is_empty() {
            Tensor::zeros(0, dtype, images.device())?
        } else {
            let items: Vec<u32> = spots.iter().map(|p| p.item as u32).collect();
            let items = Tensor::from_vec(items, spots.len(), images.device())?;
            let of_item = vehicle.index_select(&items, 0)?;
            let own = spot_features.to_dtype(dtype)?;
            let mut logits = self.spot_head.forward(&Tensor::cat(&[&own, &of_item], 1)?)?;
            if let Some((p, (map, summary))) = &encoded {
                let read = bilinear_read(map, spots, self.cfg.readout_stride_px as f64)?;
                let x = Tensor::cat(&[&read, &own, &summary.index_select(&items, 0)?, &of_item], 1)?;
                let extra = p.spot_head.forward(&x)?;
                logits = (logits + extra.broadcast_mul(&p.gate.narrow(0, 0, 1)?)?)?;
            }
            logits
        };
        Ok(DenseLogits {
            spots: spots_logits,
            bypass,
        })
    }
}

impl DenseModel {
    /// [`DenseModel::forward_t`] on a batch's tensors.
    pub fn forward_batch(&self, batch: &super::DenseBatch, train: bool) -> Result<DenseLogits> {
        self.forward_t(
            &batch.images,
            &batch.spots,
            &batch.spot_features,
            &batch.vehicle_features,
            train,
        )
    }

    /// Each group's logits in eval mode (its spots in order, then its bypass), scored in one batch: what the
    /// evaluation ranks and the predictor normalises.
    pub fn score_groups(&self, groups: &[super::DenseGroup]) -> Result<Vec<Vec<f32>>> {
        let b = super::DenseBatch::new(groups, &self.cfg, self.device())?;
        let out = self.forward_batch(&b, false)?;
        let (logits, spans) = group_logits(&out, &b.spots, &b.labels)?;
        let logits: Vec<f32> = logits.to_vec1()?;
        Ok(spans
            .iter()
            .map(|s| logits[s.start..s.start + s.len].to_vec())
            .collect())
    }
}

/// The logits of each group in one vector, a group per picture: its spots (in the order given to
/// [`DenseModel::forward_t`], which lists each picture's spots together, pictures in order) then its bypass, with
/// the span of each and its label (`labels[b]` indexes group `b`'s candidates, spots first: the bypass is the
/// number of its spots).
///
/// # Shapes
/// `logits.spots: [N]` for the N `spots`, `logits.bypass: [B]`, `labels`: B → `([N + B], B spans)`.
pub fn group_logits(logits: &DenseLogits, spots: &[SpotPixel], labels: &[usize]) -> Result<(Tensor, Vec<GroupSpan>)> {
    let n = logits.spots.dims1()?;
    let b = logits.bypass.dims1()?;
    let mismatch = |expected: String, got: String| Error::Shape {
        what: "groups",
        expected,
        got,
    };
    if spots.len() != n || labels.len() != b {
        return Err(mismatch(
            format!("{n} spots and {b} labels"),
            format!("{} spots and {} labels", spots.len(), labels.len()),
        ));
    }
    if let Some(w) = spots.windows(2).find(|w| w[1].item < w[0].item) {
        return Err(mismatch(
            "spots listed picture by picture".into(),
            format!("picture {} after picture {}", w[1].item, w[0].item),
        ));
    }
    let mut counts = vec![0usize; b];
    for p in spots {
        match counts.get_mut(p.item) {
            Some(c) => *c += 1,
            None => return Err(mismatch(format!("pictures below {b}"), format!("picture {}", p.item))),
        }
    }
    let mut parts = Vec::with_capacity(2 * b);
    let mut spans = Vec::with_capacity(b);
    let (mut at_spot, mut at_out) = (0, 0);
    for (g, (&k, &label)) in counts.iter().zip(labels).enumerate() {
        if label > k {
            return Err(Error::Shape {
                what: "label",
                expected: format!("at most {k} (the bypass) in group {g}"),
                got: label.to_string(),
            });
        }
        if k > 0 {
            parts.push(logits.spots.narrow(0, at_spot, k)?);
        }
        parts.push(logits.bypass.narrow(0, g, 1)?);
        spans.push(GroupSpan {
            start: at_out,
            len: k + 1,
            label,
        });
        at_spot += k;
        at_out += k + 1;
    }
    Ok((Tensor::cat(&parts, 0)?, spans))
}
