//! The two models of `bench-models` at the PyTorch peer's sizes and layer order (`shared/peers/torch_bench.py`),
//! built from the workspace's layers: the Table I intent CNN and the 16 + 8-layer trajectory transformer.

use anyhow::Context;
use candle_core::{Module, Tensor};
use candle_nn::{linear, Linear, VarBuilder};
use layers::transformer::{
    causal_mask, sinusoidal_encoding, DecoderLayer, DecoderMemory, EncoderLayer, LayerConfig, LayerNorm,
};
use layers::{Backend, ConvStack, ConvStackConfig};

/// The intent CNN of Table I with the paper's 2 scalar features, as the peer defines it (logits out).
pub(super) struct IntentCnn {
    stack: ConvStack,
    fc1: Linear,
    fc2: Linear,
}

impl IntentCnn {
    pub(super) fn new(size: usize, backend: Backend, vb: VarBuilder<'_>) -> anyhow::Result<Self> {
        let cfg = ConvStackConfig {
            backend,
            ..ConvStackConfig::table_i()
        };
        let flat = cfg.flat_dim(size, size).context("image too small for the conv stack")?;
        Ok(IntentCnn {
            stack: ConvStack::new(&cfg, vb.pp("stack"))?,
            fc1: linear(flat + 2, 100, vb.pp("fc1"))?,
            fc2: linear(100, 1, vb.pp("fc2"))?,
        })
    }

    pub(super) fn forward_t(&self, img: &Tensor, feat: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let f = Tensor::cat(&[&self.stack.forward_t(img, train)?, feat], 1)?;
        self.fc2.forward(&self.fc1.forward(&f)?)
    }
}

/// The trajectory model at the peer's sizes: the conv stack per history image, concat with (x, y, psi), Linear to
/// D = 52, positional encoding, 16 encoder and 8 decoder layers (4 heads, FF 2048, dropout 0.14), intent
/// embedding Linear(2, D) as the intent-attention token, output Linear(D, 3).
pub(super) struct TrajTf {
    pub(super) cnn: ConvStack,
    pub(super) enc_in: Linear,
    pub(super) dec_in: Linear,
    pub(super) intent_in: Linear,
    pub(super) enc: Vec<EncoderLayer>,
    pub(super) enc_norm: LayerNorm,
    pub(super) dec: Vec<DecoderLayer>,
    pub(super) dec_norm: LayerNorm,
    pub(super) out: Linear,
    pub(super) pe: Tensor,
}

/// The peer's model width.
pub(super) const DM: usize = 52;

impl TrajTf {
    pub(super) fn new(size: usize, backend: Backend, vb: VarBuilder<'_>) -> anyhow::Result<Self> {
        let cfg = ConvStackConfig {
            backend,
            ..ConvStackConfig::table_i()
        };
        let flat = cfg.flat_dim(size, size).context("image too small for the conv stack")?;
        let lc = LayerConfig {
            d_model: DM,
            heads: 4,
            d_ff: 2048,
            dropout: 0.14,
        };
        let clock = layers::dropout::DropoutClock::default();
        Ok(TrajTf {
            cnn: ConvStack::with_clock(&cfg, &clock, vb.pp("cnn"))?,
            enc_in: linear(flat + 3, DM, vb.pp("enc_in"))?,
            dec_in: linear(3, DM, vb.pp("dec_in"))?,
            intent_in: linear(2, DM, vb.pp("intent_in"))?,
            enc: (0..16)
                .map(|i| EncoderLayer::new(&lc, &clock, vb.pp(format!("enc.{i}"))))
                .collect::<candle_core::Result<_>>()?,
            enc_norm: LayerNorm::new(DM, vb.pp("enc_norm"))?,
            dec: (0..8)
                .map(|i| DecoderLayer::new(&lc, &clock, vb.pp(format!("dec.{i}"))))
                .collect::<candle_core::Result<_>>()?,
            dec_norm: LayerNorm::new(DM, vb.pp("dec_norm"))?,
            out: linear(DM, 3, vb.pp("out"))?,
            pe: sinusoidal_encoding(64, DM, vb.device())?,
        })
    }

    pub(super) fn encode(
        &self,
        imgs: &Tensor,
        traj: &Tensor,
        intent: &Tensor,
        train: bool,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let (b, t, c, h, w) = imgs.dims5()?;
        let f = self
            .cnn
            .forward_t(&imgs.reshape((b * t, c, h, w))?, train)?
            .reshape((b, t, ()))?;
        let x = self
            .enc_in
            .forward(&Tensor::cat(&[&f, traj], 2)?)?
            .broadcast_add(&self.pe.narrow(0, 0, t)?)?;
        let mut x = x;
        for l in &self.enc {
            x = l.forward_t(&x, train)?;
        }
        Ok((
            self.enc_norm.forward_t(&x, train)?,
            self.intent_in.forward(intent)?.unsqueeze(1)?,
        ))
    }

    /// Per decoder layer, the keys and values of the encoder output and intent embedding (fixed over decoding).
    pub(super) fn precompute(&self, mem: &Tensor, ie: &Tensor) -> candle_core::Result<Vec<DecoderMemory>> {
        self.dec.iter().map(|l| l.precompute(mem, ie)).collect()
    }

    pub(super) fn decode_cached(
        &self,
        tgt: &Tensor,
        mems: &[DecoderMemory],
        train: bool,
    ) -> candle_core::Result<Tensor> {
        let t2 = tgt.dim(1)?;
        let mask = causal_mask(t2, tgt.device())?;
        let mut y = self.dec_in.forward(tgt)?.broadcast_add(&self.pe.narrow(0, 0, t2)?)?;
        for (l, m) in self.dec.iter().zip(mems) {
            y = l.forward_cached(&y, m, &mask, train)?;
        }
        self.out.forward(&self.dec_norm.forward_t(&y, train)?)
    }

    pub(super) fn decode(&self, tgt: &Tensor, mem: &Tensor, ie: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        self.decode_cached(tgt, &self.precompute(mem, ie)?, train)
    }
}
