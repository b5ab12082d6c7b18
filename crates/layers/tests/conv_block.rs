//! `conv_block::ConvBnLeaky`: keeps height and width, and its fast f32 path (custom conv and batch-norm ops) agrees
//! with candle's own ops in f64 in the forward and in the gradients of input and weights, in training mode.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use layers::conv_block::{BnLeaky, ConvBnLeaky};

const ACT: BnLeaky = BnLeaky {
    eps: 1e-5,
    momentum: 0.1,
    slope: 0.01,
};

fn input(dtype: DType) -> Tensor {
    let v: Vec<f64> = (0..2 * 3 * 7 * 6)
        .map(|i| ((i * 29 % 97) as f64 - 48.0) / 20.0)
        .collect();
    Tensor::from_vec(v, (2, 3, 7, 6), &Device::Cpu)
        .and_then(|t| t.to_dtype(dtype))
        .expect("input")
}

/// Output, input gradient and conv-weight gradient of `sum(block(x) * r)` in `dtype`, from weights seeded alike.
fn run(dtype: DType) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, dtype, &Device::Cpu);
    let block = ConvBnLeaky::new(3, 4, 3, ACT, vb).expect("block");
    for (name, var) in vm.data().lock().expect("lock").iter() {
        if name.ends_with("conv.weight") || name.ends_with("conv.bias") {
            let n = var.elem_count();
            let v: Vec<f64> = (0..n).map(|i| ((i * 13 % 23) as f64 - 11.0) / 40.0).collect();
            let t = Tensor::from_vec(v, var.shape(), &Device::Cpu)
                .and_then(|t| t.to_dtype(dtype))
                .expect("w");
            var.set(&t).expect("set");
        }
    }
    let x = candle_core::Var::from_tensor(&input(dtype)).expect("var");
    let y = block.forward_t(x.as_tensor(), true).expect("forward");
    assert_eq!(y.dims(), &[2, 4, 7, 6], "same height and width");
    let r = Tensor::arange(0f64, y.elem_count() as f64, &Device::Cpu)
        .and_then(|t| ((t * 0.37)?.sin()?).reshape(y.shape())?.to_dtype(dtype))
        .expect("r");
    let grads = (&y * &r)
        .and_then(|t| t.sum_all())
        .and_then(|l| l.backward())
        .expect("backward");
    let flat = |t: &Tensor| -> Vec<f64> {
        t.to_dtype(DType::F64)
            .and_then(|t| t.flatten_all()?.to_vec1())
            .expect("v")
    };
    let weight = vm
        .data()
        .lock()
        .expect("lock")
        .iter()
        .find(|(n, _)| n.ends_with("conv.weight"))
        .map(|(_, v)| v.as_tensor().clone())
        .expect("weight");
    (
        flat(&y),
        flat(grads.get(x.as_tensor()).expect("gx")),
        flat(grads.get(&weight).expect("gw")),
    )
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs())).max(1e-12);
    a.iter().zip(b).fold(0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

#[test]
fn the_fast_path_matches_candle_in_f64() {
    let (y32, gx32, gw32) = run(DType::F32);
    let (y64, gx64, gw64) = run(DType::F64);
    assert!(rel(&y32, &y64) < 1e-4, "forward {}", rel(&y32, &y64));
    assert!(rel(&gx32, &gx64) < 1e-3, "input gradient {}", rel(&gx32, &gx64));
    assert!(rel(&gw32, &gw64) < 1e-3, "weight gradient {}", rel(&gw32, &gw64));
    assert!(gw64.iter().any(|g| g.abs() > 1e-3), "the weights receive gradient");
}

#[test]
fn even_kernels_and_empty_channels_are_refused() {
    let vm = VarMap::new();
    let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
    assert!(ConvBnLeaky::new(3, 4, 2, ACT, vb.pp("a")).is_err());
    assert!(ConvBnLeaky::new(0, 4, 3, ACT, vb.pp("b")).is_err());
}
