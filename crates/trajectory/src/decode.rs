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
use layers::transformer::SelfAttnCache;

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
        self.decode_autoregressive(&memory, intents)
    }

    /// Predicts `B` independent samples (each with its own images, history and intent) in one batch: the encoder
    /// runs once on the batch, then the cached decoder.
    ///
    /// # Shapes
    /// As [`ModelInput`] → `[B, N, 3]`.
    pub fn predict_batch(&self, input: &ModelInput) -> Result<Tensor> {
        let memory = self.encode(input, false)?;
        self.decode_autoregressive(&memory, &input.intent)
    }

    /// The cached autoregressive decoder on a memory `[M, T, D]` and intents `[M, 2]`.
    fn decode_autoregressive(&self, memory: &Tensor, intents: &Tensor) -> Result<Tensor> {
        let m = memory.dim(0)?;
        let n = self.config().future_steps;
        let intent_tokens = self.intent_tokens(intents)?;
        // The decoder's tensors are tiny: candle splitting each op over threads costs more than it saves.
        let out = layers::threads::single_threaded(|| -> Result<Tensor> {
            let mems = self
                .decoder
                .iter()
                .map(|l| l.precompute(memory, &intent_tokens))
                .collect::<candle_core::Result<Vec<_>>>()?;
            let mut caches: Vec<SelfAttnCache> = self.decoder.iter().map(|_| SelfAttnCache::new()).collect();
            let mut fed = Tensor::zeros((m, 1, 3), memory.dtype(), memory.device())?;
            let mut steps = Vec::with_capacity(n);
            for step in 0..n {
                let mut y = self.embed_tokens(&fed, step)?;
                for ((layer, mem), cache) in self.decoder.iter().zip(&mems).zip(caches.iter_mut()) {
                    y = layer.forward_step(&y, mem, cache)?;
                }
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
            let mut fed = Tensor::zeros((1, 1, 3), input.history.dtype(), input.history.device())?;
            for _ in 0..n {
                let memory = self.encode(&one, false)?;
                let intent_tokens = self.intent_tokens(&one.intent)?;
                let out = self.decode(&fed, &memory, &intent_tokens, false)?;
                let s = out.dim(1)?;
                let next = wrap_headings(&out.narrow(1, s - 1, 1)?)?;
                fed = Tensor::cat(&[&fed, &next], 1)?;
            }
            modes.push(fed.narrow(1, 1, n)?);
        }
        Ok(Tensor::cat(&modes, 0)?)
    }
}
