//! A decoder layer's autoregressive inference step on plain `f32` slices.
//!
//! At inference a decoding step is a handful of tiny products (one new position per mode, D = 52): candle spends
//! far more time creating about 30 tensors per layer and step than computing them, so the step becomes
//! op-count-bound. [`FastDecoderLayer::step`] does the same arithmetic as [`DecoderLayer::forward_step`]
//! (self-attention over the cached positions, cross-attention, intent attention, GELU feed-forward, four residual
//! layer norms, PyTorch's eps 1e-5) in one pass over the weights, with no allocation beyond its scratch buffers;
//! a test pins it to `forward_step` within 1e-5. Training keeps using the candle layers.

use candle_core::{DType, Result, Tensor};

use crate::transformer::{DecoderLayer, DecoderMemory, LayerNorm, MultiHeadAttention};

/// A linear map `y = W x + b` with `W` stored row-major `[out, in]`.
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

impl Dense {
    fn from_linear(l: &candle_nn::Linear) -> Result<Self> {
        let (n_out, n_in) = l.weight().dims2()?;
        let w = l.weight().to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
        let b = match l.bias() {
            Some(b) => b.to_dtype(DType::F32)?.to_vec1::<f32>()?,
            None => vec![0.0; n_out],
        };
        Ok(Dense { w, b, n_in, n_out })
    }

    /// `out = W x + b` for one row.
    fn apply(&self, x: &[f32], out: &mut [f32]) {
        for ((o, row), bias) in out.iter_mut().zip(self.w.chunks_exact(self.n_in)).zip(&self.b) {
            *o = dot(row, x) + bias;
        }
    }
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight partial sums so the compiler vectorises the loop.
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

struct Norm {
    w: Vec<f32>,
    b: Vec<f32>,
    eps: f32,
}

impl Norm {
    fn from_layer_norm(n: &LayerNorm) -> Result<Self> {
        let (w, b, eps) = n.parts();
        Ok(Norm {
            w: w.to_dtype(DType::F32)?.to_vec1()?,
            b: b.to_dtype(DType::F32)?.to_vec1()?,
            eps,
        })
    }

    /// In place over one row.
    fn apply(&self, x: &mut [f32]) {
        let n = x.len() as f32;
        let mean = x.iter().sum::<f32>() / n;
        let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
        let inv = 1.0 / (var + self.eps).sqrt();
        for ((v, w), b) in x.iter_mut().zip(&self.w).zip(&self.b) {
            *v = (*v - mean) * inv * w + b;
        }
    }
}

struct Attn {
    q: Dense,
    k: Dense,
    v: Dense,
    out: Dense,
    heads: usize,
}

impl Attn {
    fn from_mha(m: &MultiHeadAttention) -> Result<Self> {
        let (q, k, v, out, heads) = m.parts();
        Ok(Attn {
            q: Dense::from_linear(q)?,
            k: Dense::from_linear(k)?,
            v: Dense::from_linear(v)?,
            out: Dense::from_linear(out)?,
            heads,
        })
    }

    /// Attention of one query row `x` over `t` keys and values stored `[H, t, dh]` (head-major) → `out`.
    fn attend(&self, x: &[f32], keys: &[f32], values: &[f32], t: usize, s: &mut Scratch, out: &mut [f32]) {
        let d = x.len();
        let dh = d / self.heads;
        let scale = 1.0 / (dh as f32).sqrt();
        self.q.apply(x, &mut s.q);
        s.scores.resize(t, 0.0);
        for h in 0..self.heads {
            let qh = &s.q[h * dh..(h + 1) * dh];
            let kh = &keys[h * t * dh..(h + 1) * t * dh];
            let vh = &values[h * t * dh..(h + 1) * t * dh];
            let mut max = f32::NEG_INFINITY;
            for (j, kj) in kh.chunks_exact(dh).enumerate() {
                s.scores[j] = dot(qh, kj) * scale;
                max = max.max(s.scores[j]);
            }
            let mut sum = 0.0;
            for v in s.scores.iter_mut() {
                *v = (*v - max).exp();
                sum += *v;
            }
            let ctx = &mut s.ctx[h * dh..(h + 1) * dh];
            ctx.iter_mut().for_each(|c| *c = 0.0);
            for (w, vj) in s.scores.iter().zip(vh.chunks_exact(dh)) {
                let w = w / sum;
                for (c, v) in ctx.iter_mut().zip(vj) {
                    *c += w * v;
                }
            }
        }
        self.out.apply(&s.ctx, out);
    }
}

struct Scratch {
    q: Vec<f32>,
    ctx: Vec<f32>,
    scores: Vec<f32>,
    a: Vec<f32>,
    h: Vec<f32>,
}

/// A [`DecoderLayer`]'s weights copied out for [`FastDecoderLayer::step`].
pub struct FastDecoderLayer {
    self_attn: Attn,
    cross_attn: Attn,
    intent_attn: Attn,
    ff1: Dense,
    ff2: Dense,
    norms: [Norm; 4],
    d: usize,
}

/// The encoder-side keys and values of one prediction, head-major per batch row, from [`DecoderMemory`].
pub struct FastMemory {
    cross_k: Vec<f32>,
    cross_v: Vec<f32>,
    intent_k: Vec<f32>,
    intent_v: Vec<f32>,
    batch: usize,
    t_cross: usize,
    t_intent: usize,
}

impl FastMemory {
    /// Copies the keys and values of `mem` (shapes `[B, H, T, D/H]`).
    pub fn new(mem: &DecoderMemory) -> Result<Self> {
        let (ck, cv, ik, iv) = mem.parts();
        let (batch, _, t_cross, _) = ck.dims4()?;
        let (_, _, t_intent, _) = ik.dims4()?;
        let flat = |t: &Tensor| -> Result<Vec<f32>> { t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>() };
        Ok(FastMemory {
            cross_k: flat(ck)?,
            cross_v: flat(cv)?,
            intent_k: flat(ik)?,
            intent_v: flat(iv)?,
            batch,
            t_cross,
            t_intent,
        })
    }
}

/// The self-attention keys and values of the positions seen so far, per batch row `[H, t, dh]` with room to grow.
pub struct FastCache {
    k: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    t: usize,
}

impl FastCache {
    /// An empty cache for `batch` rows.
    pub fn new(batch: usize) -> Self {
        FastCache {
            k: vec![Vec::new(); batch],
            v: vec![Vec::new(); batch],
            t: 0,
        }
    }

    /// Positions cached.
    pub fn len(&self) -> usize {
        self.t
    }

    /// Whether nothing is cached.
    pub fn is_empty(&self) -> bool {
        self.t == 0
    }
}

/// Inserts the new position's head slices `x [H·dh]` into `buf` (`[H, t, dh]` → `[H, t + 1, dh]`).
fn push_position(buf: &mut Vec<f32>, x: &[f32], heads: usize, t: usize) {
    let dh = x.len() / heads;
    let mut next = Vec::with_capacity(heads * (t + 1) * dh);
    for h in 0..heads {
        next.extend_from_slice(&buf[h * t * dh..(h + 1) * t * dh]);
        next.extend_from_slice(&x[h * dh..(h + 1) * dh]);
    }
    *buf = next;
}

impl FastDecoderLayer {
    /// Copies the weights of `layer` (f32).
    pub fn new(layer: &DecoderLayer) -> Result<Self> {
        let (sa, ca, ia, ff1, ff2, norms) = layer.parts();
        let ff1 = Dense::from_linear(ff1)?;
        Ok(FastDecoderLayer {
            self_attn: Attn::from_mha(sa)?,
            cross_attn: Attn::from_mha(ca)?,
            intent_attn: Attn::from_mha(ia)?,
            d: ff1.n_in,
            ff1,
            ff2: Dense::from_linear(ff2)?,
            norms: [
                Norm::from_layer_norm(&norms[0])?,
                Norm::from_layer_norm(&norms[1])?,
                Norm::from_layer_norm(&norms[2])?,
                Norm::from_layer_norm(&norms[3])?,
            ],
        })
    }

    /// One inference step in place: `x` holds the newest position of every batch row (`[B, D]` row-major) and
    /// receives the layer's output there; `cache` gains that position. Equal to [`DecoderLayer::forward_step`].
    pub fn step(&self, x: &mut [f32], mem: &FastMemory, cache: &mut FastCache) -> Result<()> {
        let d = self.d;
        if x.len() != mem.batch * d || cache.k.len() != mem.batch {
            candle_core::bail!(
                "decoder step: {} inputs for batch {} x D {d}, cache of {} rows",
                x.len(),
                mem.batch,
                cache.k.len()
            );
        }
        let heads = self.self_attn.heads;
        let mut s = Scratch {
            q: vec![0.0; d],
            ctx: vec![0.0; d],
            scores: Vec::new(),
            a: vec![0.0; d],
            h: vec![0.0; self.ff1.n_out],
        };
        let mut kv = vec![0.0; d];
        let t = cache.t;
        let (tc, ti) = (mem.t_cross, mem.t_intent);
        for (b, row) in x.chunks_exact_mut(d).enumerate() {
            // Masked self-attention over the cached positions and this one.
            self.self_attn.k.apply(row, &mut kv);
            push_position(&mut cache.k[b], &kv, heads, t);
            self.self_attn.v.apply(row, &mut kv);
            push_position(&mut cache.v[b], &kv, heads, t);
            self.self_attn
                .attend(row, &cache.k[b], &cache.v[b], t + 1, &mut s, &mut kv);
            add_norm(row, &kv, &self.norms[0]);
            // Cross-attention to the encoder output.
            let (ck, cv) = (
                &mem.cross_k[b * d * tc..(b + 1) * d * tc],
                &mem.cross_v[b * d * tc..(b + 1) * d * tc],
            );
            self.cross_attn.attend(row, ck, cv, tc, &mut s, &mut kv);
            add_norm(row, &kv, &self.norms[1]);
            // Intent attention.
            let (ik, iv) = (
                &mem.intent_k[b * d * ti..(b + 1) * d * ti],
                &mem.intent_v[b * d * ti..(b + 1) * d * ti],
            );
            self.intent_attn.attend(row, ik, iv, ti, &mut s, &mut kv);
            add_norm(row, &kv, &self.norms[2]);
            // GELU (erf) feed-forward.
            self.ff1.apply(row, &mut s.h);
            for v in s.h.iter_mut() {
                *v = crate::ops::gelu_erf(*v);
            }
            self.ff2.apply(&s.h, &mut s.a);
            let f = std::mem::take(&mut s.a);
            add_norm(row, &f, &self.norms[3]);
            s.a = f;
        }
        cache.t += 1;
        Ok(())
    }
}

/// `row = LN(row + delta)`.
fn add_norm(row: &mut [f32], delta: &[f32], norm: &Norm) {
    for (r, d) in row.iter_mut().zip(delta) {
        *r += d;
    }
    norm.apply(row);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transformer::{LayerConfig, SelfAttnCache};
    use candle_core::Device;
    use candle_nn::{VarBuilder, VarMap};

    #[test]
    fn equals_the_candle_step_over_a_whole_decoding() -> Result<()> {
        for (b, tm, ti) in [(3, 10, 1), (1, 4, 2)] {
            let dev = Device::Cpu;
            let vm = VarMap::new();
            let cfg = LayerConfig {
                d_model: 12,
                heads: 3,
                d_ff: 40,
                dropout: 0.0,
            };
            let layer = DecoderLayer::new(
                &cfg,
                &crate::dropout::DropoutClock::default(),
                VarBuilder::from_varmap(&vm, DType::F32, &dev),
            )?;
            // Non-trivial layer norms.
            for (name, var) in vm.data().lock().expect("lock").iter() {
                if name.contains("norm") {
                    var.set(&Tensor::randn(0.5f32, 0.3, var.dims(), &dev)?)?;
                }
            }
            let memory = Tensor::randn(0f32, 1.0, (b, tm, 12), &dev)?;
            let intent = Tensor::randn(0f32, 1.0, (b, ti, 12), &dev)?;
            let mem = layer.precompute(&memory, &intent)?;
            let fast = FastDecoderLayer::new(&layer)?;
            let fmem = FastMemory::new(&mem)?;
            let (mut cache, mut fcache) = (SelfAttnCache::new(), FastCache::new(b));
            for _ in 0..6 {
                let x = Tensor::randn(0f32, 1.0, (b, 1, 12), &dev)?;
                let want = layer
                    .forward_step(&x, &mem, &mut cache)?
                    .flatten_all()?
                    .to_vec1::<f32>()?;
                let mut got = x.flatten_all()?.to_vec1::<f32>()?;
                fast.step(&mut got, &fmem, &mut fcache)?;
                let err = want.iter().zip(&got).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
                assert!(err <= 1e-5, "batch {b}: max difference {err}");
            }
            assert_eq!(fcache.len(), 6);
            let mut wrong = vec![0.0; 5];
            assert!(fast.step(&mut wrong, &fmem, &mut fcache).is_err());
        }
        Ok(())
    }
}
