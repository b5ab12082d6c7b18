//! Shared-computation scoring equals scoring every candidate image from scratch.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use dlp_data::{Dataset, Lot};
use intent::{IntentConfig, IntentModel};
use raster::{BevImage, Renderer};

fn tiny(size: u32) -> IntentConfig {
    let mut cfg = IntentConfig::preset("cpu").expect("cpu");
    cfg.raster.size_px = size;
    cfg.raster.resolution_m_per_px = 40.0 / f64::from(size);
    cfg
}

/// A model with non-trivial running statistics (so the test sees them used).
fn model(cfg: &IntentConfig, vm: &VarMap) -> anyhow::Result<IntentModel> {
    let m = IntentModel::new(cfg, VarBuilder::from_varmap(vm, DType::F32, &Device::Cpu))?;
    training::init::init_uniform_fan_in(vm, 9)?;
    let data = vm.data().lock().map_err(|_| anyhow::anyhow!("lock"))?;
    for (name, var) in data.iter() {
        let n = var.elem_count();
        // Fixed values spread over the ranges, so every run and machine checks the same model.
        let spread = |lo: f32, hi: f32| -> Vec<f32> {
            (0..n)
                .map(|i| lo + (hi - lo) * (0.5 + 0.5 * (i as f32 * 1.7 + 0.3).sin()))
                .collect()
        };
        if name.ends_with("running_mean") {
            var.set(&Tensor::from_vec(spread(-0.3, 0.3), n, &Device::Cpu)?)?;
        } else if name.ends_with("running_var") {
            var.set(&Tensor::from_vec(spread(0.5, 2.0), n, &Device::Cpu)?)?;
        }
    }
    Ok(m)
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// Deterministic pseudo-random bytes.
fn bytes(n: usize, seed: u64) -> Vec<u8> {
    let mut z = seed;
    (0..n)
        .map(|_| {
            z = z.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (z >> 56) as u8
        })
        .collect()
}

#[test]
fn shared_equals_from_scratch_on_edge_rectangles() -> anyhow::Result<()> {
    let s = 64u32;
    let cfg = tiny(s);
    let vm = VarMap::new();
    let m = model(&cfg, &vm)?;
    let base = BevImage::from_raw(s, s, bytes((3 * s * s) as usize, 7))?;
    // Rectangles (r0, r1, c0, c1) at corners, edges, the middle, one pixel, the whole image; plus no change.
    let rects = [
        (0, 5, 0, 5),
        (58, 63, 58, 63),
        (0, 63, 30, 31),
        (20, 40, 0, 63),
        (31, 31, 32, 32),
        (62, 63, 0, 10),
        (0, 63, 0, 63),
        (10, 17, 44, 60),
    ];
    let mut painted = Vec::new();
    for (k, &(r0, r1, c0, c1)) in rects.iter().enumerate() {
        let mut im = base.clone();
        for r in r0..=r1 {
            for c in c0..=c1 {
                im.put(c, r, [(k * 30) as u8, 0, 128]);
            }
        }
        painted.push(im);
    }
    painted.push(base.clone());
    let features: Vec<f32> = (0..(painted.len() + 1) * 2).map(|i| (i as f32 * 0.37).sin()).collect();
    let full = m.score_group_full(&base, &painted, &features)?;
    let shared = m.score_group_shared(&base, &painted, &features)?;
    let d = max_diff(&full, &shared);
    assert!(d <= 1e-5, "max |full - shared| = {d}: {full:?} vs {shared:?}");
    // The paint matters (the test would notice a shared path that ignored it).
    assert!(max_diff(&full[..1], &full[8..9]) > 1e-4, "{full:?}");
    Ok(())
}

#[test]
fn shared_equals_from_scratch_on_painted_spots() -> anyhow::Result<()> {
    let cfg = tiny(64);
    let vm = VarMap::new();
    let m = model(&cfg, &vm)?;
    let prefix = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001");
    let mut ds = Dataset::new();
    let token = ds.load(prefix)?;
    let scene = ds.scene(token)?;
    let lot = Lot::dlp();
    let renderer = Renderer::new(&lot, cfg.raster.clone())?;
    let frame = scene.frame_by_index(50).ok_or_else(|| anyhow::anyhow!("frame 50"))?;
    let inst = frame.instances[0];
    let base = renderer.crop(scene, inst)?;
    let pos = scene.instance(inst)?.coords_m;
    let mut spots: Vec<_> = lot.spots().iter().map(|s| (s.center().distance(pos), s.id)).collect();
    spots.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Near spots, spots at the window's edge and one far outside it.
    let ids: Vec<u32> = spots
        .iter()
        .take(6)
        .chain(spots.iter().skip(40).take(3))
        .map(|s| s.1)
        .collect();
    let painted = renderer.candidate_images(&base, &ids)?;
    assert!(painted.iter().take(6).all(|p| p != &base), "the near spots are painted");
    let features = vec![0.25f32; (ids.len() + 1) * 2];
    let full = m.score_group_full(&base, &painted, &features)?;
    let shared = m.score_group_shared(&base, &painted, &features)?;
    let d = max_diff(&full, &shared);
    assert!(d <= 1e-5, "max |full - shared| = {d}");
    Ok(())
}

#[test]
fn group_inputs_are_checked() -> anyhow::Result<()> {
    let cfg = tiny(48);
    let vm = VarMap::new();
    let m = model(&cfg, &vm)?;
    let base = BevImage::from_raw(48, 48, vec![0; 3 * 48 * 48])?;
    let err = m
        .score_group_shared(&base, std::slice::from_ref(&base), &[0.0; 3])
        .err()
        .ok_or_else(|| anyhow::anyhow!("accepted"))?;
    assert!(err.to_string().contains("features"), "{err}");
    let small = BevImage::from_raw(40, 40, vec![0; 3 * 40 * 40])?;
    let err = m
        .score_group_shared(&base, &[small], &[0.0; 4])
        .err()
        .ok_or_else(|| anyhow::anyhow!("accepted"))?;
    assert!(err.to_string().contains("candidate image"), "{err}");
    Ok(())
}
