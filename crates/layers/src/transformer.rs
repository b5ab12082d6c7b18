//! Transformer building blocks that train correctly on candle: multi-head attention, a differentiable layer norm
//! (candle-nn's fast `LayerNorm` path has no backward), post-norm encoder and decoder layers, and the sinusoidal
//! positional encoding indexed by time step.
//!
//! The decoder layer carries the ParkPredict+ "intent attention" block: after self-attention and cross-attention to
//! the encoder output, a third attention whose keys and values are the intent embedding.

use candle_core::{Module, ModuleT, Result, Tensor, D};
use candle_nn::{linear, Dropout, Init, Linear, VarBuilder};

/// Layer norm over the last dimension, built from differentiable ops. Variables `weight`, `bias`.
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
    /// Normalises over the last dimension. Training uses differentiable ops; inference uses candle's fused
    /// kernel, which has no backward but is much faster on the small tensors of autoregressive decoding.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        if train {
            candle_nn::ops::layer_norm_slow(x, &self.weight, &self.bias, self.eps)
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
    dropout: Dropout,
}

impl MultiHeadAttention {
    /// `d_model` split over `heads`, with dropout on the attention weights.
    pub fn new(d_model: usize, heads: usize, dropout: f32, vb: VarBuilder<'_>) -> Result<Self> {
        if heads == 0 || d_model % heads != 0 {
            candle_core::bail!("attention: d_model {d_model} is not divisible by {heads} heads");
        }
        Ok(MultiHeadAttention {
            q: linear(d_model, d_model, vb.pp("q"))?,
            k: linear(d_model, d_model, vb.pp("k"))?,
            v: linear(d_model, d_model, vb.pp("v"))?,
            out: linear(d_model, d_model, vb.pp("out"))?,
            heads,
            dropout: Dropout::new(dropout),
        })
    }

    fn split(&self, x: &Tensor) -> Result<Tensor> {
        let (b, t, d) = x.dims3()?;
        x.reshape((b, t, self.heads, d / self.heads))?
            .transpose(1, 2)?
            .contiguous()
    }

    /// Attention of `query` over `memory`, with an optional additive mask.
    ///
    /// # Shapes
    /// `query: [B, Tq, D]`, `memory: [B, Tk, D]`, `mask: [Tq, Tk]` → `[B, Tq, D]`.
    pub fn forward_t(&self, query: &Tensor, memory: &Tensor, mask: Option<&Tensor>, train: bool) -> Result<Tensor> {
        let (b, tq, d) = query.dims3()?;
        let q = self.split(&self.q.forward(query)?)?;
        let k = self.split(&self.k.forward(memory)?)?;
        let v = self.split(&self.v.forward(memory)?)?;
        let scale = 1.0 / ((d / self.heads) as f64).sqrt();
        let mut scores = (q.matmul(&k.t()?)? * scale)?;
        if let Some(m) = mask {
            scores = scores.broadcast_add(m)?;
        }
        let weights = self
            .dropout
            .forward_t(&candle_nn::ops::softmax(&scores, D::Minus1)?, train)?;
        let ctx = weights.matmul(&v)?.transpose(1, 2)?.reshape((b, tq, d))?;
        self.out.forward(&ctx)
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
    dropout: Dropout,
}

impl EncoderLayer {
    /// Builds the layer (`self_attn`, `ff1`, `ff2`, `norm1`, `norm2`).
    pub fn new(c: &LayerConfig, vb: VarBuilder<'_>) -> Result<Self> {
        Ok(EncoderLayer {
            attn: MultiHeadAttention::new(c.d_model, c.heads, c.dropout, vb.pp("self_attn"))?,
            ff1: linear(c.d_model, c.d_ff, vb.pp("ff1"))?,
            ff2: linear(c.d_ff, c.d_model, vb.pp("ff2"))?,
            norm1: LayerNorm::new(c.d_model, vb.pp("norm1"))?,
            norm2: LayerNorm::new(c.d_model, vb.pp("norm2"))?,
            dropout: Dropout::new(c.dropout),
        })
    }

    /// # Shapes
    /// `x: [B, T, D]` → `[B, T, D]`.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let a = self
            .dropout
            .forward_t(&self.attn.forward_t(x, x, None, train)?, train)?;
        let x = self.norm1.forward_t(&(x + a)?, train)?;
        let h = self.dropout.forward_t(&self.ff1.forward(&x)?.relu()?, train)?;
        let f = self.dropout.forward_t(&self.ff2.forward(&h)?, train)?;
        self.norm2.forward_t(&(x + f)?, train)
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
    dropout: Dropout,
}

impl DecoderLayer {
    /// Builds the layer (`self_attn`, `cross_attn`, `intent_attn`, `ff1`, `ff2`, `norm{1..4}`).
    pub fn new(c: &LayerConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let n = |i: usize| LayerNorm::new(c.d_model, vb.pp(format!("norm{i}")));
        Ok(DecoderLayer {
            self_attn: MultiHeadAttention::new(c.d_model, c.heads, c.dropout, vb.pp("self_attn"))?,
            cross_attn: MultiHeadAttention::new(c.d_model, c.heads, c.dropout, vb.pp("cross_attn"))?,
            intent_attn: MultiHeadAttention::new(c.d_model, c.heads, c.dropout, vb.pp("intent_attn"))?,
            ff1: linear(c.d_model, c.d_ff, vb.pp("ff1"))?,
            ff2: linear(c.d_ff, c.d_model, vb.pp("ff2"))?,
            norms: [n(1)?, n(2)?, n(3)?, n(4)?],
            dropout: Dropout::new(c.dropout),
        })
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
        let d = |t: Tensor| self.dropout.forward_t(&t, train);
        let x = self.norms[0].forward_t(&(x + d(self.self_attn.forward_t(x, x, Some(mask), train)?)?)?, train)?;
        let x = self.norms[1].forward_t(&(&x + d(self.cross_attn.forward_t(&x, memory, None, train)?)?)?, train)?;
        let x = self.norms[2].forward_t(&(&x + d(self.intent_attn.forward_t(&x, intent, None, train)?)?)?, train)?;
        let h = d(self.ff1.forward(&x)?.gelu_erf()?)?;
        self.norms[3].forward_t(&(&x + d(self.ff2.forward(&h)?)?)?, train)
    }
}
