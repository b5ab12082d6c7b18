//! Weight files: a model saved and loaded scores the same; a model of another configuration refuses the file with
//! an error naming the tensor and both shapes.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use intent::{IntentConfig, IntentModel};
use training::checkpoint::{load_varmap, save_varmap};

fn cfg(size: u32) -> IntentConfig {
    let mut c = IntentConfig::preset("cpu").expect("cpu");
    c.raster.size_px = size;
    c.raster.resolution_m_per_px = 40.0 / f64::from(size);
    c
}

#[test]
fn checkpoints_round_trip_and_reject_other_configs() -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("intent-checkpoint-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let path = dir.join("model.safetensors");
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let a = IntentModel::new(&cfg(48), VarBuilder::from_varmap(&vm, DType::F32, &dev))?;
    training::init::init_uniform_fan_in(&vm, 3)?;
    save_varmap(&vm, &path)?;

    let vm2 = VarMap::new();
    let b = IntentModel::new(&cfg(48), VarBuilder::from_varmap(&vm2, DType::F32, &dev))?;
    load_varmap(&vm2, &path)?;
    let x = Tensor::rand(0f32, 1.0, (2, 3, 48, 48), &dev)?;
    let f = Tensor::rand(0f32, 1.0, (2, 2), &dev)?;
    let ya = a.forward_t(&x, &f, false)?.to_vec1::<f32>()?;
    let yb = b.forward_t(&x, &f, false)?.to_vec1::<f32>()?;
    assert_eq!(ya, yb);

    // 64 px images give a longer flattened conv output: fc1.weight is [100, 3*3*3 + 2] in the file, [100, 3*5*5 + 2]
    // in the model.
    let vm3 = VarMap::new();
    IntentModel::new(&cfg(64), VarBuilder::from_varmap(&vm3, DType::F32, &dev))?;
    let err = load_varmap(&vm3, &path)
        .err()
        .ok_or_else(|| anyhow::anyhow!("accepted"))?;
    let msg = err.to_string();
    assert!(msg.contains("fc1.weight"), "{msg}");
    assert!(msg.contains("29") && msg.contains("77"), "{msg}");
    assert!(msg.contains("model.safetensors"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn seeded_init_is_deterministic_and_seed_dependent() -> anyhow::Result<()> {
    let dev = Device::Cpu;
    let weights = |seed: u64| -> anyhow::Result<Vec<f32>> {
        let vm = VarMap::new();
        IntentModel::new(&cfg(48), VarBuilder::from_varmap(&vm, DType::F32, &dev))?;
        training::init::init_uniform_fan_in(&vm, seed)?;
        let data = vm.data().lock().map_err(|_| anyhow::anyhow!("lock"))?;
        let w = data.get("fc1.weight").ok_or_else(|| anyhow::anyhow!("fc1.weight"))?;
        let bound = 1.0 / (29f32).sqrt();
        let v = w.flatten_all()?.to_vec1::<f32>()?;
        assert!(v.iter().all(|x| x.abs() <= bound), "outside +-1/sqrt(fan_in)");
        Ok(v)
    };
    assert_eq!(weights(1)?, weights(1)?);
    assert_ne!(weights(1)?, weights(2)?);
    Ok(())
}
