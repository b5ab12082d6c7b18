//! Autoregressive prediction.
//!
//! Every predicted step is a network output: the decoder is fed `z(0) = (0, 0, 0)` and then its own outputs (the
//! reference hard-codes the first step as a constant-velocity guess: its defect 3). The fast path
//! ([`TrajectoryModel::predict`]) encodes once and shares the memory across all intents of an agent, decodes all
//! intents as one batch, projects the memory's and intents' keys and values once per layer, and keeps each
//! decoder layer's self-attention keys and values across steps, so a step costs one position per layer. The
//! reference path ([`TrajectoryModel::predict_naive`]) re-runs the whole model (CNN and encoder included) on the
//! whole sequence at every step, one intent at a time; the two agree to float rounding (a test checks ≤ 1e-5).

use candle_core::Tensor;
use layers::decoder_step::{FastCache, FastDecoderLayer, FastMemory};

use crate::error::{shape_error, Error, Result};
use crate::model::{all_finite, wrap_headings, ModelInput, TrajectoryModel};

impl TrajectoryModel {
    /// Predicts the future of one agent for `M` intents (modes), encoding its history once.
    ///
    /// `input` holds one sample (`B = 1`; its `intent` is ignored) and `intents` the `M` intent points. With
    /// [`crate::TrajectoryConfig::paint_intent_spot`] the images differ per mode: use
    /// [`TrajectoryModel::predict_batch`] with one sample per mode instead.
    ///
    /// # Shapes
    /// `input`: `images [1, T, 3, H, W]`, `history [1, T, 3]`; `intents: [M, 2]` → `[M, N, 3]` poses in the body
    /// frame at t = 0, headings wrapped to [−π, π).
    pub fn predict(&self, input: &ModelInput, intents: &Tensor) -> Result<Tensor> {
        let m = match intents.dims() {
            [m, 2] if *m > 0 => *m,
            d => return Err(shape_error("intents", "[M, 2] with M >= 1", d)),
        };
        if !all_finite(intents)? {
            return Err(Error::NonFinite { what: "intents" });
        }
        let one = ModelInput {
            intent: intents.narrow(0, 0, 1)?,
            ..input.clone()
        };
        if self.check_input(&one)? != 1 {
            return Err(shape_error("history", "one sample [1, T, 3]", input.history.dims()));
        }
        let memory = self.encode(&one, false)?;
        let (_, t, d) = memory.dims3()?;
        let memory = memory.broadcast_as((m, t, d))?.contiguous()?;
        let history = input.history.broadcast_as((m, t, 3))?.contiguous()?;
        self.decode_autoregressive(&memory, &history, intents)
    }

    /// Predicts `B` independent samples (each with its own images, history and intent) in one batch: the encoder
    /// runs once on the batch, then the cached decoder.
    ///
    /// # Shapes
    /// As [`ModelInput`] → `[B, N, 3]`.
    pub fn predict_batch(&self, input: &ModelInput) -> Result<Tensor> {
        let memory = self.encode(input, false)?;
        self.decode_autoregressive(&memory, &input.history, &input.intent)
    }

    /// The cached autoregressive decoder on a memory `[M, T, D]`, histories `[M, T, 3]` (the decoder's prefix when
    /// configured) and intents `[M, 2]`.
    fn decode_autoregressive(&self, memory: &Tensor, history: &Tensor, intents: &Tensor) -> Result<Tensor> {
        let m = memory.dim(0)?;
        let n = self.config().future_steps;
        let prefix = self.config().decoder_prefix_len();
        let intent_tokens = self.intent_tokens(intents)?;
        // The decoder's tensors are tiny: candle splitting each op over threads costs more than it saves.
        let out = layers::threads::single_threaded(|| -> Result<Tensor> {
            // Each layer's step runs fused on f32 slices (`layers::decoder_step`, equal to `forward_step`): a step
            // is a few tiny products, which candle's per-op cost would dominate. Weights are copied per call, so
            // a prediction always uses the model's current weights.
            let fast = self
                .decoder
                .iter()
                .map(FastDecoderLayer::new)
                .collect::<candle_core::Result<Vec<_>>>()?;
            let mems = self
                .decoder
                .iter()
                .map(|l| l.precompute(memory, &intent_tokens).and_then(|p| FastMemory::new(&p)))
                .collect::<candle_core::Result<Vec<_>>>()?;
            let mut caches: Vec<FastCache> = self.decoder.iter().map(|_| FastCache::new(m)).collect();
            let d = self.config().d_model;
            let run_layers = |y: Tensor, caches: &mut [FastCache]| -> Result<Tensor> {
                let mut rows = y.flatten_all()?.to_vec1::<f32>()?;
                for ((layer, mem), cache) in fast.iter().zip(&mems).zip(caches.iter_mut()) {
                    layer.step(&mut rows, mem, cache)?;
                }
                Ok(Tensor::from_vec(rows, (m, 1, d), memory.device())?)
            };
            // The prefix only fills the self-attention caches; its outputs are not predictions.
            for pos in 0..prefix {
                run_layers(self.embed_tokens(&history.narrow(1, pos, 1)?, pos)?, &mut caches)?;
            }
            let mut fed = Tensor::zeros((m, 1, 3), memory.dtype(), memory.device())?;
            let mut steps = Vec::with_capacity(n);
            for step in 0..n {
                let y = run_layers(self.embed_tokens(&fed, prefix + step)?, &mut caches)?;
                let next = wrap_headings(&self.head_out(&y, &fed, false)?)?;
                steps.push(next.clone());
                fed = next;
            }
            Ok(Tensor::cat(&steps, 1)?)
        })?;
        if !all_finite(&out)? {
            return Err(Error::NonFinite { what: "prediction" });
        }
        Ok(out)
    }

    /// The reference decoding, for tests and benchmarks: for each intent separately and at every step, the whole
    /// model (CNN, encoder, decoder) re-run on the whole sequence fed so far; the last position's output is the
    /// next pose. Equal to [`TrajectoryModel::predict`] up to float rounding.
    ///
    /// # Shapes
    /// As [`TrajectoryModel::predict`].
    pub fn predict_naive(&self, input: &ModelInput, intents: &Tensor) -> Result<Tensor> {
        let m = match intents.dims() {
            [m, 2] if *m > 0 => *m,
            d => return Err(shape_error("intents", "[M, 2] with M >= 1", d)),
        };
        let n = self.config().future_steps;
        let mut modes = Vec::with_capacity(m);
        for k in 0..m {
            let one = ModelInput {
                intent: intents.narrow(0, k, 1)?,
                ..input.clone()
            };
            let p = self.config().decoder_prefix_len();
            let z0 = Tensor::zeros((1, 1, 3), input.history.dtype(), input.history.device())?;
            let mut fed = if p == 0 {
                z0
            } else {
                Tensor::cat(&[&input.history.narrow(1, 0, p)?, &z0], 1)?
            };
            for _ in 0..n {
                let memory = self.encode(&one, false)?;
                let intent_tokens = self.intent_tokens(&one.intent)?;
                let out = self.decode(&fed, &memory, &intent_tokens, false)?;
                let s = out.dim(1)?;
                let next = wrap_headings(&out.narrow(1, s - 1, 1)?)?;
                fed = Tensor::cat(&[&fed, &next], 1)?;
            }
            modes.push(fed.narrow(1, p + 1, n)?);
        }
        Ok(Tensor::cat(&modes, 0)?)
    }
}
