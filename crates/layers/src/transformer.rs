//! Transformer building blocks that train correctly on candle: multi-head attention, a differentiable layer norm
//! (candle-nn's fast `LayerNorm` path has no backward; [`crate::ops::layer_norm`] has one), post-norm encoder
//! and decoder layers, and the sinusoidal positional encoding indexed by time step.
//!
//! The decoder layer carries the ParkPredict+ "intent attention" block: after self-attention and cross-attention to
//! the encoder output, a third attention whose keys and values are the intent embedding.

use candle_core::{Result, Tensor};
use candle_nn::{linear, Init, Linear, VarBuilder};

use crate::dropout::{DropoutClock, SeededDropout};
use crate::ops::{activation_dropout, Activation};

/// Layer norm over the last dimension, with a backward ([`crate::ops::layer_norm`]). Variables `weight`, `bias`.
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f32,
}

impl LayerNorm {
    /// A layer norm over `d` features (PyTorch's eps 1e-5).
    pub fn new(d: usize, vb: VarBuilder<'_>) -> Result<Self> {
        Ok(LayerNorm {
            weight: vb.get_with_hints(d, "weight", Init::Const(1.0))?,
            bias: vb.get_with_hints(d, "bias", Init::Const(0.0))?,
            eps: 1e-5,
        })
    }
}

impl LayerNorm {
    /// Weight, bias and eps (for [`crate::decoder_step`]).
    pub(crate) fn parts(&self) -> (&Tensor, &Tensor, f32) {
        (&self.weight, &self.bias, self.eps)
    }

    /// Normalises over the last dimension: on the CPU in f32 [`crate::ops::layer_norm`]'s custom op (with its
    /// backward); elsewhere differentiable ops in training and candle's fused kernel (no backward) in inference.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let cpu_f32 = x.device().is_cpu() && x.dtype() == candle_core::DType::F32;
        if train || cpu_f32 {
            crate::ops::layer_norm(x, &self.weight, &self.bias, self.eps)
        } else {
            candle_nn::ops::layer_norm(&x.contiguous()?, &self.weight, &self.bias, self.eps)
        }
    }
}

/// Multi-head attention with separate query/key/value/output projections (`q`, `k`, `v`, `out`).
pub struct MultiHeadAttention {
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
    heads: usize,
    dropout: SeededDropout,
}

impl MultiHeadAttention {
    /// `d_model` split over `heads`, with dropout on the attention weights (masks from `clock`).
    pub fn new(d_model: usize, heads: usize, dropout: f32, clock: &DropoutClock, vb: VarBuilder<'_>) -> Result<Self> {
        if heads == 0 || d_model % heads != 0 {
            candle_core::bail!("attention: d_model {d_model} is not divisible by {heads} heads");
        }
        Ok(MultiHeadAttention {
            q: linear(d_model, d_model, vb.pp("q"))?,
            k: linear(d_model, d_model, vb.pp("k"))?,
            v: linear(d_model, d_model, vb.pp("v"))?,
            out: linear(d_model, d_model, vb.pp("out"))?,
            heads,
            dropout: SeededDropout::new(dropout, clock, &vb.prefix()),
        })
    }

    fn split(&self, x: &Tensor) -> Result<Tensor> {
        let (b, t, d) = x.dims3()?;
        x.reshape((b, t, self.heads, d / self.heads))?
            .transpose(1, 2)?
            .contiguous()
    }

    /// The projections and head count (for [`crate::decoder_step`]).
    pub(crate) fn parts(&self) -> (&Linear, &Linear, &Linear, &Linear, usize) {
        (&self.q, &self.k, &self.v, &self.out, self.heads)
    }

    /// Projects `memory` to split-head keys and values `[B, H, Tk, D/H]`, for reuse over several queries.
    pub fn project_memory(&self, memory: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((
            self.split(&crate::ops::linear(&self.k, memory)?)?,
            self.split(&crate::ops::linear(&self.v, memory)?)?,
        ))
    }

    /// Attention of `query` over keys and values from [`MultiHeadAttention::project_memory`].
    ///
    /// # Shapes
    /// `query: [B, Tq, D]`, `k, v: [B, H, Tk, D/H]`, `mask: [Tq, Tk]` → `[B, Tq, D]`.
    pub fn forward_kv(
        &self,
        query: &Tensor,
        k: &Tensor,
        v: &Tensor,
        mask: Option<&Tensor>,
        train: bool,
    ) -> Result<Tensor> {
        let (b, tq, d) = query.dims3()?;
        if !train && mask.is_none() && k.dim(2)? == 1 {
            // One key: the softmax weight is exactly 1, so every query gets the value itself (the same numbers as
            // the general path, without the query projection and the two products).
            let ctx = v
                .transpose(1, 2)?
                .reshape((b, 1, d))?
                .broadcast_as((b, tq, d))?
                .contiguous()?;
            return crate::ops::linear(&self.out, &ctx);
        }
        let q = crate::ops::linear(&self.q, query)?;
        let ctx = crate::ops::attention(&q, k, v, self.heads, mask, self.dropout.draw(train))?;
        crate::ops::linear(&self.out, &ctx)
    }

    /// Attention of `query` over `memory`, with an optional additive mask.
    ///
    /// # Shapes
    /// `query: [B, Tq, D]`, `memory: [B, Tk, D]`, `mask: [Tq, Tk]` → `[B, Tq, D]`.
    pub fn forward_t(&self, query: &Tensor, memory: &Tensor, mask: Option<&Tensor>, train: bool) -> Result<Tensor> {
        let (k, v) = self.project_memory(memory)?;
        self.forward_kv(query, &k, &v, mask, train)
    }
}

/// The causal mask `[t, t]`: 0 on and below the diagonal, −∞ above.
pub fn causal_mask(t: usize, device: &candle_core::Device) -> Result<Tensor> {
    let v: Vec<f32> = (0..t)
        .flat_map(|i| (0..t).map(move |j| if j > i { f32::NEG_INFINITY } else { 0.0 }))
        .collect();
    Tensor::from_vec(v, (t, t), device)
}

/// Sinusoidal positional encoding `[len, d]`, row `t` for time step `t` (sin on even, cos on odd features).
pub fn sinusoidal_encoding(len: usize, d: usize, device: &candle_core::Device) -> Result<Tensor> {
    let mut v = vec![0f32; len * d];
    for t in 0..len {
        for i in (0..d).step_by(2) {
            let freq = (-(i as f64) * (10000f64).ln() / d as f64).exp();
            v[t * d + i] = (t as f64 * freq).sin() as f32;
            if i + 1 < d {
                v[t * d + i + 1] = (t as f64 * freq).cos() as f32;
            }
        }
    }
    Tensor::from_vec(v, (len, d), device)
}

/// Sizes of a transformer layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LayerConfig {
    /// Model width.
    pub d_model: usize,
    /// Attention heads.
    pub heads: usize,
    /// Feed-forward width.
    pub d_ff: usize,
    /// Dropout probability.
    pub dropout: f32,
}

/// Post-norm encoder layer: `x = LN(x + SelfAttn(x))`, `x = LN(x + FF(x))` with a ReLU feed-forward.
pub struct EncoderLayer {
    attn: MultiHeadAttention,
    ff1: Linear,
    ff2: Linear,
    norm1: LayerNorm,
    norm2: LayerNorm,
    dropout: SeededDropout,
}

impl EncoderLayer {
    /// Builds the layer (`self_attn`, `ff1`, `ff2`, `norm1`, `norm2`); its dropout masks come from `clock`.
    pub fn new(c: &LayerConfig, clock: &DropoutClock, vb: VarBuilder<'_>) -> Result<Self> {
        Ok(EncoderLayer {
            attn: MultiHeadAttention::new(c.d_model, c.heads, c.dropout, clock, vb.pp("self_attn"))?,
            ff1: linear(c.d_model, c.d_ff, vb.pp("ff1"))?,
            ff2: linear(c.d_ff, c.d_model, vb.pp("ff2"))?,
            norm1: LayerNorm::new(c.d_model, vb.pp("norm1"))?,
            norm2: LayerNorm::new(c.d_model, vb.pp("norm2"))?,
            dropout: SeededDropout::new(c.dropout, clock, &vb.prefix()),
        })
    }

    /// # Shapes
    /// `x: [B, T, D]` → `[B, T, D]`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let a = self
            .dropout
            .forward_t(&self.attn.forward_t(x, x, None, train)?, train)?;
        let x = self.norm1.forward_t(&(x + a)?, train)?;
        let f = feed_forward(
            &self.ff1,
            &self.ff2,
            Activation::Relu,
            self.dropout.draw(train),
            &x,
            train,
        )?;
        let f = self.dropout.forward_t(&f, train)?;
        self.norm2.forward_t(&(x + f)?, train)
    }
}

/// `ff2(dropout(act(ff1(x))))` with the dropout `(p, seed, train)`: in training, one fused op
/// ([`crate::ops::feed_forward`]) when both layers have biases (every layer here), whose gain is in the backward;
/// else the composed ops, which skip the op's copy of the weights (it costs more than the block itself on the
/// few rows of an inference step). The same mask either way.
fn feed_forward(
    ff1: &Linear,
    ff2: &Linear,
    act: Activation,
    drop: (f32, u64, bool),
    x: &Tensor,
    train: bool,
) -> Result<Tensor> {
    match (ff1.bias(), ff2.bias()) {
        (Some(b1), Some(b2)) if train => crate::ops::feed_forward(x, (ff1.weight(), b1), (ff2.weight(), b2), act, drop),
        _ => {
            let h = activation_dropout(&crate::ops::linear(ff1, x)?, act, drop.0, drop.1, drop.2)?;
            crate::ops::linear(ff2, &h)
        }
    }
}

/// Post-norm decoder layer with intent attention: masked self-attention, cross-attention to the encoder output,
/// attention to the intent embedding, then a GELU feed-forward; each followed by residual + layer norm.
pub struct DecoderLayer {
    self_attn: MultiHeadAttention,
    cross_attn: MultiHeadAttention,
    intent_attn: MultiHeadAttention,
    ff1: Linear,
    ff2: Linear,
    norms: [LayerNorm; 4],
    dropout: SeededDropout,
}

impl DecoderLayer {
    /// Builds the layer (`self_attn`, `cross_attn`, `intent_attn`, `ff1`, `ff2`, `norm{1..4}`); its dropout masks
    /// come from `clock`.
    pub fn new(c: &LayerConfig, clock: &DropoutClock, vb: VarBuilder<'_>) -> Result<Self> {
        let n = |i: usize| LayerNorm::new(c.d_model, vb.pp(format!("norm{i}")));
        let attn = |name: &str| MultiHeadAttention::new(c.d_model, c.heads, c.dropout, clock, vb.pp(name));
        Ok(DecoderLayer {
            self_attn: attn("self_attn")?,
            cross_attn: attn("cross_attn")?,
            intent_attn: attn("intent_attn")?,
            ff1: linear(c.d_model, c.d_ff, vb.pp("ff1"))?,
            ff2: linear(c.d_ff, c.d_model, vb.pp("ff2"))?,
            norms: [n(1)?, n(2)?, n(3)?, n(4)?],
            dropout: SeededDropout::new(c.dropout, clock, &vb.prefix()),
        })
    }

    /// The sub-layers (for [`crate::decoder_step`]).
    #[allow(clippy::type_complexity)]
    pub(crate) fn parts(
        &self,
    ) -> (
        &MultiHeadAttention,
        &MultiHeadAttention,
        &MultiHeadAttention,
        &Linear,
        &Linear,
        &[LayerNorm; 4],
    ) {
        (
            &self.self_attn,
            &self.cross_attn,
            &self.intent_attn,
            &self.ff1,
            &self.ff2,
            &self.norms,
        )
    }

    /// Keys and values of the encoder output and the intent embedding for every decoding step of one prediction
    /// (they do not depend on the decoder input, so autoregressive decoding computes them once).
    pub fn precompute(&self, memory: &Tensor, intent: &Tensor) -> Result<DecoderMemory> {
        let (cross_k, cross_v) = self.cross_attn.project_memory(memory)?;
        let (intent_k, intent_v) = self.intent_attn.project_memory(intent)?;
        Ok(DecoderMemory {
            cross_k,
            cross_v,
            intent_k,
            intent_v,
        })
    }

    /// The layer with precomputed memory keys and values; equal to [`DecoderLayer::forward_t`].
    ///
    /// # Shapes
    /// `x: [B, T, D]`, `mask: [T, T]` → `[B, T, D]`.
    pub fn forward_cached(&self, x: &Tensor, mem: &DecoderMemory, mask: &Tensor, train: bool) -> Result<Tensor> {
        let d = |t: Tensor| self.dropout.forward_t(&t, train);
        let x = self.norms[0].forward_t(&(x + d(self.self_attn.forward_t(x, x, Some(mask), train)?)?)?, train)?;
        let cross = self
            .cross_attn
            .forward_kv(&x, &mem.cross_k, &mem.cross_v, None, train)?;
        let x = self.norms[1].forward_t(&(&x + d(cross)?)?, train)?;
        let intent = self
            .intent_attn
            .forward_kv(&x, &mem.intent_k, &mem.intent_v, None, train)?;
        let x = self.norms[2].forward_t(&(&x + d(intent)?)?, train)?;
        let f = feed_forward(
            &self.ff1,
            &self.ff2,
            Activation::GeluErf,
            self.dropout.draw(train),
            &x,
            train,
        )?;
        self.norms[3].forward_t(&(&x + d(f)?)?, train)
    }

    /// # Shapes
    /// `x: [B, T, D]`, `memory: [B, Tm, D]`, `intent: [B, Ti, D]`, `mask: [T, T]` → `[B, T, D]`.
    pub fn forward_t(
        &self,
        x: &Tensor,
        memory: &Tensor,
        intent: &Tensor,
        mask: &Tensor,
        train: bool,
    ) -> Result<Tensor> {
        self.forward_cached(x, &self.precompute(memory, intent)?, mask, train)
    }
}

impl DecoderLayer {
    /// One autoregressive inference step: the layer's output at the newest position only, with the self-attention
    /// keys and values of the earlier positions taken from `cache` (and the newest appended to it). A causal
    /// decoder's outputs at earlier positions never depend on later ones, so feeding the positions one at a time
    /// equals [`DecoderLayer::forward_cached`] on the whole sequence (inference mode, no dropout).
    ///
    /// # Shapes
    /// `x: [B, 1, D]` (the newest position's input) → `[B, 1, D]`; the cache grows by one position.
    pub fn forward_step(&self, x: &Tensor, mem: &DecoderMemory, cache: &mut SelfAttnCache) -> Result<Tensor> {
        let (_, t, _) = x.dims3()?;
        if t != 1 {
            candle_core::bail!("decoder step: expected one new position, got {t}");
        }
        let (k_new, v_new) = self.self_attn.project_memory(x)?;
        let (k, v) = match (cache.k.take(), cache.v.take()) {
            (Some(k), Some(v)) => (Tensor::cat(&[&k, &k_new], 2)?, Tensor::cat(&[&v, &v_new], 2)?),
            _ => (k_new, v_new),
        };
        let sa = self.self_attn.forward_kv(x, &k, &v, None, false)?;
        cache.k = Some(k);
        cache.v = Some(v);
        let x = self.norms[0].forward_t(&(x + sa)?, false)?;
        let cross = self
            .cross_attn
            .forward_kv(&x, &mem.cross_k, &mem.cross_v, None, false)?;
        let x = self.norms[1].forward_t(&(&x + cross)?, false)?;
        let intent = self
            .intent_attn
            .forward_kv(&x, &mem.intent_k, &mem.intent_v, None, false)?;
        let x = self.norms[2].forward_t(&(&x + intent)?, false)?;
        let f = feed_forward(&self.ff1, &self.ff2, Activation::GeluErf, (0.0, 0, false), &x, false)?;
        self.norms[3].forward_t(&(&x + f)?, false)
    }
}

/// The self-attention keys and values `[B, H, t, D/H]` of the positions a decoder layer has seen so far in
/// [`DecoderLayer::forward_step`]; start each prediction with an empty one.
#[derive(Default)]
pub struct SelfAttnCache {
    k: Option<Tensor>,
    v: Option<Tensor>,
}

impl SelfAttnCache {
    /// An empty cache.
    pub fn new() -> Self {
        SelfAttnCache::default()
    }

    /// Number of cached positions.
    pub fn len(&self) -> usize {
        self.k.as_ref().and_then(|k| k.dim(2).ok()).unwrap_or(0)
    }

    /// Whether no position is cached.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Split-head keys and values `[B, H, T, D/H]` of a decoder layer's cross-attention (encoder output) and intent
/// attention (intent embedding), from [`DecoderLayer::precompute`].
pub struct DecoderMemory {
    cross_k: Tensor,
    cross_v: Tensor,
    intent_k: Tensor,
    intent_v: Tensor,
}

impl DecoderMemory {
    /// Cross keys, cross values, intent keys, intent values (for [`crate::decoder_step`]).
    pub(crate) fn parts(&self) -> (&Tensor, &Tensor, &Tensor, &Tensor) {
        (&self.cross_k, &self.cross_v, &self.intent_k, &self.intent_v)
    }
}
