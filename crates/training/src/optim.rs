//! Optimizers with exportable state, so that an interrupted training run resumes exactly.
//!
//! candle-nn 0.11 has `AdamW` (its state is private, so a resumed run restarts its moments) and an `SGD` without
//! momentum. [`Adam`] follows PyTorch's `Adam` / `AdamW` update (bias-corrected moments, decoupled weight decay when
//! `weight_decay > 0`) and [`SgdMomentum`] PyTorch's `SGD(momentum=m)` (no dampening, no Nesterov: the buffer starts
//! as the first gradient, then `b = m * b + g`, `p -= lr * b`). Both hold variables by name, so their state saves to
//! and loads from a safetensors file next to the model checkpoint ([`Optimizer::state_tensors`]).
//!
//! Variables that receive no gradient in a step (e.g. batch-norm running statistics, frozen layers) are left
//! untouched, weight decay included.

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use candle_nn::VarMap;

/// A first-order optimizer whose state can be saved and restored.
pub trait Optimizer {
    /// Applies one update from the gradients of a backward pass.
    fn step(&mut self, grads: &GradStore) -> Result<()>;
    /// The optimizer's state (moments, step counter) as named tensors.
    fn state_tensors(&self) -> Result<Vec<(String, Tensor)>>;
    /// Restores a state saved by [`Optimizer::state_tensors`]; every entry must be present with its shape.
    fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()>;
    /// The current learning rate.
    fn learning_rate(&self) -> f64;
    /// Changes the learning rate (schedules).
    fn set_learning_rate(&mut self, lr: f64);
}

/// The float variables of `varmap` with their names, sorted by name (a deterministic order for optimizers).
pub fn named_vars(varmap: &VarMap) -> Vec<(String, Var)> {
    let data = varmap.data().lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut v: Vec<(String, Var)> = data
        .iter()
        .filter(|(_, var)| var.dtype().is_float())
        .map(|(n, var)| (n.clone(), var.clone()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Settings of [`Adam`]; the defaults are PyTorch's `Adam` (lr 1e-3, betas 0.9 / 0.999, eps 1e-8, no decay).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the root of the second moment.
    pub eps: f64,
    /// Decoupled weight decay (AdamW); 0.0 gives Adam.
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

struct AdamSlot {
    name: String,
    var: Var,
    m: Tensor,
    v: Tensor,
}

/// Adam / AdamW with bias correction (PyTorch semantics) and exportable moments.
pub struct Adam {
    slots: Vec<AdamSlot>,
    step_t: u64,
    cfg: AdamConfig,
}

impl Adam {
    /// An optimizer over `named_vars` (see [`named_vars`]) with zero moments.
    pub fn new(named_vars: Vec<(String, Var)>, cfg: AdamConfig) -> Result<Self> {
        let slots = named_vars
            .into_iter()
            .map(|(name, var)| {
                let m = var.as_tensor().zeros_like()?;
                let v = var.as_tensor().zeros_like()?;
                Ok(AdamSlot { name, var, m, v })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { slots, step_t: 0, cfg })
    }

    /// The settings.
    pub fn config(&self) -> &AdamConfig {
        &self.cfg
    }

    /// Updates applied so far.
    pub fn steps(&self) -> u64 {
        self.step_t
    }
}

impl Optimizer for Adam {
    fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_t += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
            weight_decay,
        } = self.cfg;
        let t = i32::try_from(self.step_t).unwrap_or(i32::MAX);
        let scale_m = 1.0 / (1.0 - beta1.powi(t));
        let scale_v = 1.0 / (1.0 - beta2.powi(t));
        for s in &mut self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else {
                continue;
            };
            let m = ((&s.m * beta1)? + (g * (1.0 - beta1))?)?;
            let v = ((&s.v * beta2)? + (g.sqr()? * (1.0 - beta2))?)?;
            let update = ((&m * scale_m)? / ((&v * scale_v)?.sqrt()? + eps)?)?;
            let theta = s.var.as_tensor();
            let theta = if weight_decay > 0.0 {
                (theta * (1.0 - lr * weight_decay))?
            } else {
                theta.clone()
            };
            s.var.set(&(theta - (update * lr)?)?)?;
            s.m = m;
            s.v = v;
        }
        Ok(())
    }

    fn state_tensors(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::with_capacity(2 * self.slots.len() + 1);
        let dev = self
            .slots
            .first()
            .map(|s| s.m.device().clone())
            .unwrap_or(candle_core::Device::Cpu);
        // The step counter as f64 (exact up to 2^53 steps).
        out.push(("adam.step".to_string(), Tensor::new(&[self.step_t as f64], &dev)?));
        for s in &self.slots {
            out.push((format!("adam.m.{}", s.name), s.m.clone()));
            out.push((format!("adam.v.{}", s.name), s.v.clone()));
        }
        Ok(out)
    }

    fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        let step = state_entry(state, "adam.step", &[1])?.to_vec1::<f64>()?[0];
        if !(step >= 0.0 && step.fract() == 0.0) {
            candle_core::bail!("optimizer state `adam.step` is not a step count: {step}");
        }
        let mut staged = Vec::with_capacity(self.slots.len());
        for s in &self.slots {
            let m = state_entry(state, &format!("adam.m.{}", s.name), s.m.dims())?;
            let v = state_entry(state, &format!("adam.v.{}", s.name), s.v.dims())?;
            // The file is read onto any device; the moments live where their variables do.
            staged.push((
                m.to_dtype(s.m.dtype())?.to_device(s.m.device())?,
                v.to_dtype(s.v.dtype())?.to_device(s.v.device())?,
            ));
        }
        for (s, (m, v)) in self.slots.iter_mut().zip(staged) {
            s.m = m;
            s.v = v;
        }
        self.step_t = step as u64;
        Ok(())
    }

    fn learning_rate(&self) -> f64 {
        self.cfg.lr
    }

    fn set_learning_rate(&mut self, lr: f64) {
        self.cfg.lr = lr;
    }
}

struct SgdSlot {
    name: String,
    var: Var,
    buf: Option<Tensor>,
}

/// SGD with momentum, PyTorch semantics (no dampening, no Nesterov).
pub struct SgdMomentum {
    slots: Vec<SgdSlot>,
    lr: f64,
    momentum: f64,
}

impl SgdMomentum {
    /// An optimizer over `named_vars` (see [`named_vars`]); `momentum = 0.0` is plain SGD.
    pub fn new(named_vars: Vec<(String, Var)>, lr: f64, momentum: f64) -> Self {
        let slots = named_vars
            .into_iter()
            .map(|(name, var)| SgdSlot { name, var, buf: None })
            .collect();
        Self { slots, lr, momentum }
    }

    /// The momentum factor.
    pub fn momentum(&self) -> f64 {
        self.momentum
    }
}

impl Optimizer for SgdMomentum {
    fn step(&mut self, grads: &GradStore) -> Result<()> {
        for s in &mut self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else {
                continue;
            };
            let d = if self.momentum == 0.0 {
                g.clone()
            } else {
                let b = match &s.buf {
                    None => g.clone(),
                    Some(b) => ((b * self.momentum)? + g)?,
                };
                s.buf = Some(b.clone());
                b
            };
            s.var.set(&(s.var.as_tensor() - (d * self.lr)?)?)?;
        }
        Ok(())
    }

    fn state_tensors(&self) -> Result<Vec<(String, Tensor)>> {
        // Slots without a buffer yet (no gradient so far) are simply absent.
        Ok(self
            .slots
            .iter()
            .filter_map(|s| s.buf.as_ref().map(|b| (format!("sgd.buf.{}", s.name), b.clone())))
            .collect())
    }

    fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        let known: std::collections::HashSet<String> =
            self.slots.iter().map(|s| format!("sgd.buf.{}", s.name)).collect();
        if let Some(stray) = state.keys().find(|k| !known.contains(k.as_str())) {
            candle_core::bail!("optimizer state `{stray}` names no variable of this model");
        }
        let mut staged = Vec::with_capacity(self.slots.len());
        for s in &self.slots {
            let key = format!("sgd.buf.{}", s.name);
            staged.push(match state.get(&key) {
                None => None,
                Some(_) => Some(
                    state_entry(state, &key, s.var.dims())?
                        .to_dtype(s.var.dtype())?
                        .to_device(s.var.device())?,
                ),
            });
        }
        for (s, b) in self.slots.iter_mut().zip(staged) {
            s.buf = b;
        }
        Ok(())
    }

    fn learning_rate(&self) -> f64 {
        self.lr
    }

    fn set_learning_rate(&mut self, lr: f64) {
        self.lr = lr;
    }
}

fn state_entry<'a>(state: &'a HashMap<String, Tensor>, key: &str, dims: &[usize]) -> Result<&'a Tensor> {
    let Some(t) = state.get(key) else {
        candle_core::bail!("optimizer state lacks `{key}`")
    };
    if t.dims() != dims {
        candle_core::bail!(
            "optimizer state `{key}` has shape {:?}, the model needs {dims:?}",
            t.dims()
        );
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    /// Minimises sum((p - target)^2) and returns the parameter trajectory.
    fn run(opt: &mut dyn Optimizer, p: &Var, steps: usize) -> Result<Vec<Vec<f32>>> {
        let target = Tensor::new(&[1.0f32, -2.0, 0.5], &Device::Cpu)?;
        let mut out = Vec::new();
        for _ in 0..steps {
            let loss = (p.as_tensor() - &target)?.sqr()?.sum_all()?;
            opt.step(&loss.backward()?)?;
            out.push(p.as_tensor().to_vec1::<f32>()?);
        }
        Ok(out)
    }

    fn param() -> Result<Var> {
        Var::from_tensor(&Tensor::new(&[0.0f32, 0.0, 0.0], &Device::Cpu)?)
    }

    #[test]
    fn adam_matches_hand_computed_first_steps() -> Result<()> {
        // Step 1 of Adam moves every coordinate by lr * sign(g) (bias correction makes m_hat / sqrt(v_hat) = ±1).
        let p = param()?;
        let mut opt = Adam::new(
            vec![("p".into(), p.clone())],
            AdamConfig {
                lr: 0.1,
                ..Default::default()
            },
        )?;
        let traj = run(&mut opt, &p, 2)?;
        let expect1 = [0.1f32, -0.1, 0.1];
        for (a, b) in traj[0].iter().zip(expect1) {
            assert!((a - b).abs() < 1e-6, "{:?}", traj[0]);
        }
        // Step 2 by hand for coordinate 0: g1 = -2, g2 = 2 * (0.1 - 1) = -1.8.
        let (b1, b2) = (0.9f64, 0.999f64);
        let m = b1 * (0.1 * -2.0) + 0.1 * -1.8;
        let v = b2 * (0.001 * 4.0) + 0.001 * 3.24;
        let upd = (m / (1.0 - b1 * b1)) / ((v / (1.0 - b2 * b2)).sqrt() + 1e-8);
        let expect = 0.1 - 0.1 * upd;
        assert!(
            (f64::from(traj[1][0]) - expect).abs() < 1e-6,
            "{} vs {expect}",
            traj[1][0]
        );
        Ok(())
    }

    #[test]
    fn sgd_momentum_matches_hand_computed_steps() -> Result<()> {
        let p = param()?;
        let mut opt = SgdMomentum::new(vec![("p".into(), p.clone())], 0.1, 0.9);
        let traj = run(&mut opt, &p, 2)?;
        // Coordinate 0: g1 = -2 -> b = -2, p = 0.2; g2 = 2 * (0.2 - 1) = -1.6 -> b = 0.9 * -2 - 1.6 = -3.4,
        // p = 0.2 + 0.34 = 0.54.
        assert!((traj[0][0] - 0.2).abs() < 1e-6);
        assert!((traj[1][0] - 0.54).abs() < 1e-6, "{:?}", traj[1]);
        Ok(())
    }

    #[test]
    fn resumed_state_continues_exactly() -> Result<()> {
        for adam in [true, false] {
            let make = |p: &Var| -> Result<Box<dyn Optimizer>> {
                Ok(if adam {
                    Box::new(Adam::new(
                        vec![("p".into(), p.clone())],
                        AdamConfig {
                            lr: 0.05,
                            ..Default::default()
                        },
                    )?)
                } else {
                    Box::new(SgdMomentum::new(vec![("p".into(), p.clone())], 0.05, 0.9))
                })
            };
            let straight = param()?;
            let mut o = make(&straight)?;
            let full = run(o.as_mut(), &straight, 6)?;

            let first = param()?;
            let mut o1 = make(&first)?;
            run(o1.as_mut(), &first, 3)?;
            let state: HashMap<String, Tensor> = o1.state_tensors()?.into_iter().collect();
            let resumed = Var::from_tensor(first.as_tensor())?;
            let mut o2 = make(&resumed)?;
            o2.load_state(&state)?;
            let rest = run(o2.as_mut(), &resumed, 3)?;
            assert_eq!(rest, full[3..].to_vec(), "adam = {adam}");
        }
        Ok(())
    }

    #[test]
    fn bad_state_is_an_error_and_untracked_vars_stay() -> Result<()> {
        let p = param()?;
        let frozen = Var::ones(2, DType::F32, &Device::Cpu)?;
        let cfg = AdamConfig {
            weight_decay: 0.5,
            ..Default::default()
        };
        let mut opt = Adam::new(vec![("f".into(), frozen.clone()), ("p".into(), p.clone())], cfg)?;
        run(&mut opt, &p, 2)?;
        assert_eq!(frozen.as_tensor().to_vec1::<f32>()?, vec![1.0, 1.0]);
        let mut state: HashMap<String, Tensor> = opt.state_tensors()?.into_iter().collect();
        state.insert("adam.m.p".into(), Tensor::zeros(4, DType::F32, &Device::Cpu)?);
        let err = opt.load_state(&state).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err.contains("adam.m.p") && err.contains("[4]"), "{err}");
        state.remove("adam.m.p");
        assert!(opt.load_state(&state).is_err());
        Ok(())
    }
}
