//! The CNN-Transformer trajectory model with intent attention.
//!
//! Per history image a base CNN (the intent model's Table I conv stack) gives a feature vector; it is concatenated
//! with the history pose `z(t) = (x, y, ψ)` (body frame at t = 0), mapped to `D` by a linear layer, and given the
//! sinusoidal positional encoding of its **time step** (the reference indexes it by batch position: its defect 1).
//! A post-norm Transformer encoder (with a final layer norm) turns the history into the memory. The intent, a
//! point `(x, y)` in the body frame, is embedded by `Linear(2 → D)`; the decoder's intent attention attends over
//! two tokens: that embedding and a learned "null" token (one extra `[1, D]` parameter: with a single key the
//! softmax weight is constantly 1 and the block's query and key projections could never train). Each decoder
//! layer runs masked self-attention, cross-attention to the memory, the intent attention and a feed-forward,
//! each with residual and layer norm; a final layer norm and `Linear(D → 3)` give a pose per step.
//!
//! Variable names (the weight-file format, pinned by a test): `cnn.blocks.{i}.conv.*`, `cnn.blocks.{i}.bn.*`,
//! `enc_in.*`, `encoder.{i}.*`, `encoder_norm.*`, `intent.embed.*`, `intent.null_token`, `dec_in.*`,
//! `decoder.{i}.*`, `decoder_norm.*`, `head.*`.

use std::f64::consts::TAU;

use candle_core::{DType, Device, Tensor};
use candle_nn::{linear, Init, Linear, VarBuilder, VarMap};
use layers::dropout::DropoutClock;
use layers::transformer::{causal_mask, sinusoidal_encoding, DecoderLayer, EncoderLayer, LayerConfig, LayerNorm};
use layers::ConvStack;

use crate::config::{OutputMode, TrajectoryConfig};
use crate::error::{shape_error, Error, Result};

/// The model's inputs for a batch of `B` samples.
#[derive(Debug, Clone)]
pub struct ModelInput {
    /// History images `[B, T, 3, H, W]` in [0, 1] (`None` for the no-image variant).
    pub images: Option<Tensor>,
    /// History poses `[B, T, 3]` (x m, y m, ψ rad) in the body frame at t = 0, oldest first; the last is `(0, 0, 0)`.
    pub history: Tensor,
    /// Intent points `[B, 2]` (x m, y m) in the same body frame.
    pub intent: Tensor,
}

impl ModelInput {
    /// The same input with every tensor on `device` (a no-op for tensors already there).
    pub fn to_device(&self, device: &Device) -> Result<ModelInput> {
        Ok(ModelInput {
            images: self.images.as_ref().map(|t| t.to_device(device)).transpose()?,
            history: self.history.to_device(device)?,
            intent: self.intent.to_device(device)?,
        })
    }
}

/// Test-time zeroing of inputs, as the reference's ablations do with one trained model (for comparison only;
/// the ablation variants proper are trained separately).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct InputMask {
    /// Replace every history image by black.
    pub zero_images: bool,
    /// Replace the intent by (0, 0).
    pub zero_intent: bool,
}

impl InputMask {
    /// The input with the masked parts zeroed.
    pub fn apply(&self, input: &ModelInput) -> Result<ModelInput> {
        Ok(ModelInput {
            images: match (&input.images, self.zero_images) {
                (Some(i), true) => Some(i.zeros_like()?),
                (i, _) => i.clone(),
            },
            history: input.history.clone(),
            intent: if self.zero_intent {
                input.intent.zeros_like()?
            } else {
                input.intent.clone()
            },
        })
    }
}

/// The trajectory model. Build with [`TrajectoryModel::new`]; train with [`TrajectoryModel::forward_t`] (teacher
/// forcing); predict with [`TrajectoryModel::predict`] (see [`crate::decode`]).
pub struct TrajectoryModel {
    cfg: TrajectoryConfig,
    cnn: Option<ConvStack>,
    enc_in: Linear,
    pub(crate) encoder: Vec<EncoderLayer>,
    encoder_norm: LayerNorm,
    intent_embed: Linear,
    intent_null: Tensor,
    dec_in: Linear,
    pub(crate) decoder: Vec<DecoderLayer>,
    decoder_norm: LayerNorm,
    head: Linear,
    pe: Tensor,
    in_scale: Tensor,
    out_scale: Tensor,
    dropout_clock: DropoutClock,
}

impl TrajectoryModel {
    /// Builds the model's layers from `vb` (validating `cfg` first).
    pub fn new(cfg: &TrajectoryConfig, vb: VarBuilder<'_>) -> Result<TrajectoryModel> {
        cfg.validate()?;
        let d = cfg.d_model;
        let lc = LayerConfig {
            d_model: d,
            heads: cfg.heads,
            d_ff: cfg.d_ff,
            dropout: cfg.dropout,
        };
        let clock = DropoutClock::new(cfg.conv.dropout_seed);
        let cnn = if cfg.uses_images() {
            Some(ConvStack::with_clock(&cfg.conv, &clock, vb.pp("cnn"))?)
        } else {
            None
        };
        let encoder = (0..cfg.encoder_layers)
            .map(|i| EncoderLayer::new(&lc, &clock, vb.pp(format!("encoder.{i}"))))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let decoder = (0..cfg.decoder_layers)
            .map(|i| DecoderLayer::new(&lc, &clock, vb.pp(format!("decoder.{i}"))))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let dev = vb.device().clone();
        let s = 1.0 / cfg.position_scale_m as f32;
        Ok(TrajectoryModel {
            cnn,
            enc_in: linear(cfg.image_features() + 3, d, vb.pp("enc_in"))?,
            encoder,
            encoder_norm: LayerNorm::new(d, vb.pp("encoder_norm"))?,
            intent_embed: linear(2, d, vb.pp("intent").pp("embed"))?,
            intent_null: vb.pp("intent").get_with_hints((1, d), "null_token", Init::Const(0.0))?,
            dec_in: linear(3, d, vb.pp("dec_in"))?,
            decoder,
            decoder_norm: LayerNorm::new(d, vb.pp("decoder_norm"))?,
            head: linear(d, 3, vb.pp("head"))?,
            pe: sinusoidal_encoding(
                cfg.history_steps.max(cfg.decoder_prefix_len() + cfg.future_steps + 1),
                d,
                &dev,
            )?,
            in_scale: Tensor::new(&[s, s, 1.0], &dev)?,
            out_scale: Tensor::new(&[cfg.position_scale_m as f32, cfg.position_scale_m as f32, 1.0], &dev)?,
            cfg: cfg.clone(),
            dropout_clock: clock,
        })
    }

    /// Restarts every dropout mask sequence of the model (conv stack and transformer layers) at `seed`: the
    /// trainer calls it at the start of each epoch with a seed of the run and the epoch, so the masks of an epoch
    /// are the same whether the run was interrupted before it or not.
    pub fn reseed_dropout(&self, seed: u64) {
        self.dropout_clock.reseed(seed);
    }

    /// A model with fresh weights on the CPU: its variables (in `VarMap`) initialised from `cfg.seed`
    /// ([`training::init::init_uniform_fan_in`]).
    pub fn fresh(cfg: &TrajectoryConfig) -> Result<(VarMap, TrajectoryModel)> {
        TrajectoryModel::fresh_on(cfg, &Device::Cpu)
    }

    /// [`TrajectoryModel::fresh`] with the variables on `device`; the same seed gives the same initial weights
    /// on every device (they are drawn on the host).
    pub fn fresh_on(cfg: &TrajectoryConfig, device: &Device) -> Result<(VarMap, TrajectoryModel)> {
        let varmap = VarMap::new();
        let model = TrajectoryModel::new(cfg, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
        training::init::init_uniform_fan_in(&varmap, cfg.seed)?;
        Ok((varmap, model))
    }

    /// The configuration.
    pub fn config(&self) -> &TrajectoryConfig {
        &self.cfg
    }

    /// Checks the shapes and finiteness of a batch; returns `B`.
    pub fn check_input(&self, input: &ModelInput) -> Result<usize> {
        let t = self.cfg.history_steps;
        let dims = input.history.dims();
        let b = match dims {
            [b, tt, 3] if *tt == t && *b > 0 => *b,
            _ => return Err(shape_error("history", format!("[B, {t}, 3]"), dims)),
        };
        let idims = input.intent.dims();
        if idims != [b, 2] {
            return Err(shape_error("intent", format!("[{b}, 2]"), idims));
        }
        if self.cfg.uses_images() {
            let s = self.cfg.image_size_px();
            let images = input
                .images
                .as_ref()
                .ok_or_else(|| shape_error("images", format!("[{b}, {t}, 3, {s}, {s}]"), &[]))?;
            if images.dims() != [b, t, 3, s, s] {
                return Err(shape_error("images", format!("[{b}, {t}, 3, {s}, {s}]"), images.dims()));
            }
        }
        for (what, x) in [("history", &input.history), ("intent", &input.intent)] {
            if !all_finite(x)? {
                return Err(Error::NonFinite { what });
            }
        }
        Ok(b)
    }

    /// Positions divided by the position scale (headings unchanged).
    fn scale_in(&self, poses: &Tensor) -> Result<Tensor> {
        Ok(poses.broadcast_mul(&self.in_scale)?)
    }

    /// Encodes the history into the memory `[B, T, D]` (the images' CNN features, the poses, the time-step
    /// positional encoding, the encoder and its final layer norm).
    ///
    /// # Shapes
    /// As [`ModelInput`]; images are ignored by the no-image variant.
    pub fn encode(&self, input: &ModelInput, train: bool) -> Result<Tensor> {
        let b = self.check_input(input)?;
        let t = self.cfg.history_steps;
        let hist = self.scale_in(&input.history)?;
        let x = match (&self.cnn, &input.images) {
            (Some(cnn), Some(images)) => {
                let (_, _, c, h, w) = images.dims5()?;
                let f = cnn
                    .forward_t(&images.reshape((b * t, c, h, w))?, train)?
                    .reshape((b, t, ()))?;
                Tensor::cat(&[&f, &hist], 2)?
            }
            _ => hist,
        };
        let mut x = layers::ops::linear(&self.enc_in, &x)?.broadcast_add(&self.pe.narrow(0, 0, t)?)?;
        for layer in &self.encoder {
            x = layer.forward_t(&x, train)?;
        }
        Ok(self.encoder_norm.forward_t(&x, train)?)
    }

    /// The intent attention's keys and values source `[B, 2, D]`: the embedded intent and the null token. The
    /// no-intent variant embeds (0, 0) whatever it is given.
    pub fn intent_tokens(&self, intent: &Tensor) -> Result<Tensor> {
        let (b, two) = intent.dims2()?;
        if two != 2 {
            return Err(shape_error("intent", "[B, 2]", intent.dims()));
        }
        let intent = if self.cfg.uses_intent() {
            intent.broadcast_mul(&self.in_scale.narrow(0, 0, 2)?)?
        } else {
            intent.zeros_like()?
        };
        let e = layers::ops::linear(&self.intent_embed, &intent)?.unsqueeze(1)?;
        let d = self.cfg.d_model;
        let null = self.intent_null.unsqueeze(0)?.broadcast_as((b, 1, d))?.contiguous()?;
        Ok(Tensor::cat(&[&e, &null], 1)?)
    }

    /// The decoder's input embedding of poses `[B, S, 3]` at positions `offset..offset + S`.
    pub(crate) fn embed_tokens(&self, poses: &Tensor, offset: usize) -> Result<Tensor> {
        let (_, s, _) = poses.dims3()?;
        if offset + s > self.pe.dim(0)? {
            return Err(shape_error(
                "decoder tokens",
                format!("at most {} positions", self.pe.dim(0)?),
                poses.dims(),
            ));
        }
        Ok(layers::ops::linear(&self.dec_in, &self.scale_in(poses)?)?.broadcast_add(&self.pe.narrow(0, offset, s)?)?)
    }

    /// The output head on decoder states `[B, S, D]` fed with poses `[B, S, 3]`: the next poses `[B, S, 3]`.
    pub(crate) fn head_out(&self, y: &Tensor, fed: &Tensor, train: bool) -> Result<Tensor> {
        let out =
            layers::ops::linear(&self.head, &self.decoder_norm.forward_t(y, train)?)?.broadcast_mul(&self.out_scale)?;
        Ok(match self.cfg.output {
            OutputMode::Absolute => out,
            OutputMode::Delta => (out + fed)?,
        })
    }

    /// Teacher-forced decoding: the next pose at every position of `tokens`.
    ///
    /// # Shapes
    /// `tokens: [B, S, 3]` (poses fed to the decoder, the first `z(0)`), `memory: [B, T, D]`, `intent_tokens:
    /// [B, 2, D]` → `[B, S, 3]`.
    pub fn decode(&self, tokens: &Tensor, memory: &Tensor, intent_tokens: &Tensor, train: bool) -> Result<Tensor> {
        let (_, s, _) = tokens.dims3()?;
        let mask = causal_mask(s, tokens.device())?;
        let mut y = self.embed_tokens(tokens, 0)?;
        for layer in &self.decoder {
            y = layer.forward_t(&y, memory, intent_tokens, &mask, train)?;
        }
        self.head_out(&y, tokens, train)
    }

    /// The training forward pass with teacher forcing: decoder input `[z(0), future[..N−1]]`, output the predicted
    /// future `[B, N, 3]`.
    ///
    /// # Shapes
    /// `future: [B, N, 3]` with `N = future_steps` → `[B, N, 3]`.
    pub fn forward_t(&self, input: &ModelInput, future: &Tensor, train: bool) -> Result<Tensor> {
        let b = self.check_input(input)?;
        let n = self.cfg.future_steps;
        if future.dims() != [b, n, 3] {
            return Err(shape_error("future", format!("[{b}, {n}, 3]"), future.dims()));
        }
        let tokens = teacher_forcing_tokens(future)?;
        let memory = self.encode(input, train)?;
        let intent = self.intent_tokens(&input.intent)?;
        let p = self.cfg.decoder_prefix_len();
        if p == 0 {
            return self.decode(&tokens, &memory, &intent, train);
        }
        // The history before z(0) as the decoder's prefix; predictions are read from z(0)'s position on.
        let prefix = input.history.narrow(1, 0, p)?;
        let out = self.decode(&Tensor::cat(&[&prefix, &tokens], 1)?, &memory, &intent, train)?;
        Ok(out.narrow(1, p, n)?)
    }
}

/// The teacher-forcing decoder input: `[z(0) = (0, 0, 0), future[0], ..., future[N − 2]]`.
///
/// # Shapes
/// `future: [B, N, 3]` → `[B, N, 3]`.
pub fn teacher_forcing_tokens(future: &Tensor) -> Result<Tensor> {
    let (b, n, c) = future.dims3()?;
    let z0 = Tensor::zeros((b, 1, c), future.dtype(), future.device())?;
    if n == 1 {
        return Ok(z0);
    }
    Ok(Tensor::cat(&[&z0, &future.narrow(1, 0, n - 1)?], 1)?)
}

/// Headings (last feature of `[.., 3]` poses) wrapped to [−π, π); positions unchanged. The wrap is
/// `ψ − 2π·⌊(ψ + π) / 2π⌋` with the integer part computed off the graph, so gradients pass through unchanged.
pub fn wrap_headings(poses: &Tensor) -> Result<Tensor> {
    let last = poses.rank().saturating_sub(1);
    let c = poses.dim(last)?;
    if c != 3 {
        return Err(shape_error("poses", "[.., 3]", poses.dims()));
    }
    let xy = poses.narrow(last, 0, 2)?;
    let psi = poses.narrow(last, 2, 1)?;
    Ok(Tensor::cat(&[&xy, &wrap_angles(&psi)?], last)?)
}

/// Angles wrapped to [−π, π), gradient 1 (the integer number of turns is computed off the graph).
pub fn wrap_angles(angles: &Tensor) -> Result<Tensor> {
    let turns = angles.detach().affine(1.0 / TAU, 0.5)?.floor()?;
    Ok((angles - turns.affine(TAU, 0.0)?)?)
}

/// The training loss: mean absolute error over x, y and the **wrapped** heading difference (the reference never
/// wraps headings: its defect 2).
///
/// # Shapes
/// `pred, target: [B, N, 3]` → scalar.
pub fn l1_loss_wrapped(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    if pred.dims() != target.dims() {
        return Err(shape_error(
            "loss target",
            format!("{:?} (the prediction's shape)", pred.dims()),
            target.dims(),
        ));
    }
    let diff = wrap_headings(&(pred - target)?)?;
    Ok(diff.abs()?.mean_all()?)
}

/// Whether every element of `x` is finite.
pub(crate) fn all_finite(x: &Tensor) -> Result<bool> {
    let v = x.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    Ok(v.iter().all(|f| f.is_finite()))
}

/// Every variable of `varmap` by name (what a weight file holds).
pub fn weights(varmap: &VarMap) -> Result<std::collections::HashMap<String, Tensor>> {
    let data = varmap.data().lock().map_err(|_| Error::Checkpoint {
        reason: "variable map lock poisoned".into(),
    })?;
    Ok(data.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect())
}

/// Sets every variable of `varmap` from `tensors`: each must be present with the variable's shape and finite
/// values; tensors the model does not have are an error too (a file of another variant or preset).
pub fn load_weights(varmap: &VarMap, tensors: &std::collections::HashMap<String, Tensor>) -> Result<()> {
    let data = varmap.data().lock().map_err(|_| Error::Checkpoint {
        reason: "variable map lock poisoned".into(),
    })?;
    let mut extra: Vec<&String> = tensors.keys().filter(|k| !data.contains_key(*k)).collect();
    if !extra.is_empty() {
        extra.sort();
        return Err(Error::Checkpoint {
            reason: format!("tensors the model does not have: {extra:?}"),
        });
    }
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let t = tensors.get(name).ok_or_else(|| Error::Checkpoint {
            reason: format!("missing tensor `{name}` (shape {:?})", var.dims()),
        })?;
        if t.dims() != var.dims() {
            return Err(Error::Checkpoint {
                reason: format!("tensor `{name}` has shape {:?}, the model {:?}", t.dims(), var.dims()),
            });
        }
        let t = t.to_dtype(DType::F32)?.to_device(var.device())?;
        if !all_finite(&t)? {
            return Err(Error::Checkpoint {
                reason: format!("tensor `{name}` holds NaN or infinite values"),
            });
        }
        var.set(&t)?;
    }
    Ok(())
}

impl TrajectoryModel {
    /// A CPU model of `cfg` with the given weights ([`load_weights`]).
    pub fn from_weights(
        cfg: &TrajectoryConfig,
        tensors: &std::collections::HashMap<String, Tensor>,
    ) -> Result<(VarMap, TrajectoryModel)> {
        let (varmap, model) = TrajectoryModel::fresh(cfg)?;
        load_weights(&varmap, tensors)?;
        Ok((varmap, model))
    }
}
