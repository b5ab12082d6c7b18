//! Seeded initial weights (candle's CPU initialisers draw from an unseeded generator, so two runs with one seed
//! would start from different weights).

use candle_core::{Result, Tensor};
use candle_nn::VarMap;

/// Re-initialises the randomly initialised variables of `varmap` from `seed`: every `*.weight` of rank ≥ 2
/// (linear and convolution weights) and the `*.bias` beside it uniform in `±1/√fan_in` (PyTorch's default bounds
/// for conv and linear layers), drawn in sorted-name order from one [`seeded::SplitMix64`] stream.
/// Constant-initialised variables (layer and batch norms, their running statistics, learned tokens) keep their
/// values. Both model crates initialise through this.
pub fn init_uniform_fan_in(varmap: &VarMap, seed: u64) -> Result<()> {
    let data = varmap.data().lock().unwrap_or_else(|p| p.into_inner());
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut rng = seeded::SplitMix64::new(seed);
    for name in names {
        let Some(prefix) = name.strip_suffix(".weight").or_else(|| name.strip_suffix(".bias")) else {
            continue;
        };
        let Some(w) = data.get(&format!("{prefix}.weight")) else {
            continue;
        };
        if w.rank() < 2 {
            continue; // a norm's affine weight
        }
        let fan_in: usize = w.dims()[1..].iter().product();
        let bound = 1.0 / (fan_in.max(1) as f64).sqrt();
        let var = &data[name];
        let values: Vec<f32> = (0..var.elem_count())
            .map(|_| rng.uniform(-bound, bound) as f32)
            .collect();
        var.set(&Tensor::from_vec(values, var.shape(), var.device())?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarBuilder;

    fn vars(vm: &VarMap) {
        let vb = VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu);
        vb.get((4, 9), "fc.weight").expect("var");
        vb.get(4, "fc.bias").expect("var");
        vb.get_with_hints(3, "ln.weight", candle_nn::Init::Const(1.0))
            .expect("var");
    }

    fn values(vm: &VarMap, name: &str) -> Vec<f32> {
        let data = vm.data().lock().expect("lock");
        data[name].flatten_all().expect("flat").to_vec1().expect("vec")
    }

    #[test]
    fn same_seed_same_weights_within_bounds_norms_untouched() {
        let (a, b, c) = (VarMap::new(), VarMap::new(), VarMap::new());
        for vm in [&a, &b, &c] {
            vars(vm);
        }
        init_uniform_fan_in(&a, 3).expect("init");
        init_uniform_fan_in(&b, 3).expect("init");
        init_uniform_fan_in(&c, 4).expect("init");
        assert_eq!(values(&a, "fc.weight"), values(&b, "fc.weight"));
        assert_eq!(values(&a, "fc.bias"), values(&b, "fc.bias"));
        assert_ne!(values(&a, "fc.weight"), values(&c, "fc.weight"));
        assert!(values(&a, "fc.weight").iter().all(|v| v.abs() <= 1.0 / 3.0));
        assert_eq!(values(&a, "ln.weight"), vec![1.0; 3]);
    }
}
