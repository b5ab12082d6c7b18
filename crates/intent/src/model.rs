//! The Table I intent CNN: the shared conv stack, then `Linear(flat + F → hidden) → Linear(hidden → 1)`, a logit.

use candle_core::{Device, Tensor};
use candle_nn::{Linear, VarBuilder};
use layers::ConvStack;

use crate::config::IntentConfig;
use crate::error::{Error, Result};

/// The eval-mode parameters of one conv block, for [`crate::shared`]: conv weight and bias, `[mean; var]` running
/// statistics and `[gamma; beta]`.
pub(crate) struct BlockParams {
    pub(crate) weight: Tensor,
    pub(crate) bias: Tensor,
    pub(crate) bn_weight: Tensor,
    pub(crate) bn_bias: Tensor,
    pub(crate) running_mean: Tensor,
    pub(crate) running_var: Tensor,
}

/// The intent model. Variables (the weight-file format, pinned by a test): `conv.blocks.{i}.conv.{weight,bias}`,
/// `conv.blocks.{i}.bn.{weight,bias,running_mean,running_var}`, `fc1.{weight,bias}`, `fc2.{weight,bias}`.
pub struct IntentModel {
    cfg: IntentConfig,
    conv: ConvStack,
    fc1: Linear,
    fc2: Linear,
    pub(crate) blocks: Vec<BlockParams>,
}

impl IntentModel {
    /// Builds the model on `vb` (fresh variables are initialised as PyTorch would: Kaiming-uniform bounds).
    pub fn new(cfg: &IntentConfig, vb: VarBuilder<'_>) -> Result<IntentModel> {
        cfg.validate()?;
        let flat = cfg.flat_dim().ok_or_else(|| Error::InvalidConfig {
            field: "raster.size_px",
            reason: "too small for the conv stack".into(),
        })?;
        let conv = ConvStack::new(&cfg.conv, vb.pp("conv"))?;
        let mut blocks = Vec::with_capacity(cfg.conv.blocks.len());
        for (i, b) in cfg.conv.blocks.iter().enumerate() {
            let vb = vb.pp("conv").pp(format!("blocks.{i}"));
            let c = b.out_channels;
            blocks.push(BlockParams {
                weight: vb.pp("conv").get((c, b.in_channels, b.kernel, b.kernel), "weight")?,
                bias: vb.pp("conv").get(c, "bias")?,
                bn_weight: vb.pp("bn").get(c, "weight")?,
                bn_bias: vb.pp("bn").get(c, "bias")?,
                running_mean: vb.pp("bn").get(c, "running_mean")?,
                running_var: vb.pp("bn").get(c, "running_var")?,
            });
        }
        let fc1 = candle_nn::linear(flat + cfg.features.len(), cfg.hidden, vb.pp("fc1"))?;
        let fc2 = candle_nn::linear(cfg.hidden, 1, vb.pp("fc2"))?;
        Ok(IntentModel {
            cfg: cfg.clone(),
            conv,
            fc1,
            fc2,
            blocks,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &IntentConfig {
        &self.cfg
    }

    /// The device the model's variables live on (inputs go there too).
    pub fn device(&self) -> &Device {
        self.fc2.weight().device()
    }

    /// Logits of `B` candidate images with their (already scaled) features. `train` selects batch statistics and
    /// dropout.
    ///
    /// # Shapes
    /// `images: [B, 3, S, S]` (S = `raster.size_px`), `features: [B, F]` → `[B]`.
    pub fn forward_t(&self, images: &Tensor, features: &Tensor, train: bool) -> Result<Tensor> {
        let (b, c, h, w) = images.dims4()?;
        let s = self.cfg.image_size_px();
        if (c, h, w) != (3, s, s) {
            return Err(Error::Shape {
                what: "images",
                expected: format!("[B, 3, {s}, {s}]"),
                got: format!("{:?}", images.dims()),
            });
        }
        let f = self.cfg.features.len();
        if features.dims() != [b, f] {
            return Err(Error::Shape {
                what: "features",
                expected: format!("[{b}, {f}]"),
                got: format!("{:?}", features.dims()),
            });
        }
        let flat = self.conv.forward_t(images, train)?;
        self.head(&flat, features)
    }

    /// The linear head on flattened conv outputs `[B, flat]` and features `[B, F]` → logits `[B]`.
    pub(crate) fn head(&self, flat: &Tensor, features: &Tensor) -> Result<Tensor> {
        let x = Tensor::cat(&[flat, &features.to_dtype(flat.dtype())?], 1)?;
        let y = layers::ops::linear(&self.fc2, &layers::ops::linear(&self.fc1, &x)?)?;
        Ok(y.squeeze(1)?)
    }
}

/// Mean binary cross-entropy of `logits` against `targets` in `[0, 1]`, in the stable form
/// `relu(x) − x·y + log(1 + exp(−|x|))` (candle's own returns inf for logits near ±30).
///
/// # Shapes
/// `logits`, `targets`: `[B]` → scalar.
pub fn bce_with_logits(logits: &Tensor, targets: &Tensor) -> Result<Tensor> {
    if logits.dims() != targets.dims() {
        return Err(Error::Shape {
            what: "targets",
            expected: format!("{:?}", logits.dims()),
            got: format!("{:?}", targets.dims()),
        });
    }
    let softplus = (logits.abs()?.neg()?.exp()? + 1.0)?.log()?;
    let loss = ((logits.relu()? - (logits * targets)?)? + softplus)?;
    Ok(loss.mean_all()?)
}

/// One group's place in a batch of logits: candidates `start..start + len`, the taken one at `start + label`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GroupSpan {
    /// Index of the group's first candidate in the batch.
    pub start: usize,
    /// Number of candidates (spots and bypass).
    pub len: usize,
    /// The label, relative to `start`.
    pub label: usize,
}

/// Mean over groups of the softmax cross-entropy of each group's logits against its label:
/// `logsumexp(x_g) − x_g[label]`. A listwise loss: it trains the taken candidate's logit against the others of its
/// own group (the ranking the top-k counts), where [`bce_with_logits`] trains each candidate alone. The max of
/// each group is subtracted before `exp` (a constant, so the gradient is unchanged).
///
/// # Shapes
/// `logits`: `[B]`; `groups`: disjoint spans inside `0..B`, each with `len ≥ 1` and `label < len` → scalar.
pub fn group_softmax_loss(logits: &Tensor, groups: &[GroupSpan]) -> Result<Tensor> {
    let n = logits.dims1()?;
    if groups.is_empty() {
        return Err(Error::Shape {
            what: "groups",
            expected: "at least one group".into(),
            got: "none".into(),
        });
    }
    let mut losses = Vec::with_capacity(groups.len());
    for g in groups {
        if g.len == 0 || g.label >= g.len || g.start + g.len > n {
            return Err(Error::Shape {
                what: "group span",
                expected: format!("a non-empty span inside 0..{n} with its label inside it"),
                got: format!("start {}, len {}, label {}", g.start, g.len, g.label),
            });
        }
        let x = logits.narrow(0, g.start, g.len)?;
        let m = x.max(0)?.to_scalar::<f32>()?;
        let lse = ((&x - f64::from(m))?.exp()?.sum_all()?.log()? + f64::from(m))?;
        losses.push((lse - x.get(g.label)?)?);
    }
    Ok(Tensor::stack(&losses, 0)?.mean_all()?)
}

/// The logistic function of a logit.
pub fn sigmoid(logit: f64) -> f64 {
    if logit >= 0.0 {
        1.0 / (1.0 + (-logit).exp())
    } else {
        let e = logit.exp();
        e / (1.0 + e)
    }
}
