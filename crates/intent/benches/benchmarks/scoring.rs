//! Scoring a group of M = 10 candidates at the `paper` preset (400 × 400): every image from scratch against
//! shared computation (base feature maps once, only each painted spot's receptive field again), and the dense
//! model's one pass over the unpainted picture (`dense` preset, same 400 px picture; `dense-200` on the same
//! window at 200 px); and a whole prediction of one vehicle by the shipped model against Table I's.

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use criterion::{criterion_group, Criterion, Throughput};
use dlp_data::{Dataset, Lot};
use intent::dense::{DenseConfig, DenseModel, SpotPixel};
use intent::{IntentConfig, IntentModel};
use raster::Renderer;

const M: usize = 10;

fn scoring(c: &mut Criterion) {
    let cfg = IntentConfig::preset("paper").expect("paper preset");
    let vm = VarMap::new();
    let model = IntentModel::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).expect("model");
    let prefix = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001");
    let mut ds = Dataset::new();
    let token = ds.load(prefix).expect("fixture scene");
    let scene = ds.scene(token).expect("scene");
    let lot = Lot::dlp();
    let renderer = Renderer::new(&lot, cfg.raster.clone()).expect("renderer");
    let frame = scene.frame_by_index(50).expect("frame 50");
    let inst = frame.instances[0];
    let base = renderer.crop(scene, inst).expect("crop");
    // The M spots nearest the vehicle (free or not: painting is what matters here).
    let pos = scene.instance(inst).expect("instance").coords_m;
    let mut spots: Vec<_> = lot.spots().iter().map(|s| (s.center().distance(pos), s.id)).collect();
    spots.sort_by(|a, b| a.0.total_cmp(&b.0));
    let ids: Vec<u32> = spots.iter().take(M).map(|s| s.1).collect();
    let painted = renderer.candidate_images(&base, &ids).expect("paint");
    let features: Vec<f32> = (0..(M + 1) * cfg.features.len()).map(|i| i as f32 * 0.01).collect();

    let mut g = c.benchmark_group("intent_group_m10_400px");
    g.throughput(Throughput::Elements(M as u64));
    g.sample_size(10);
    g.bench_function("from_scratch", |b| {
        b.iter(|| model.score_group_full(&base, &painted, &features).expect("full"))
    });
    g.bench_function("shared", |b| {
        b.iter(|| model.score_group_shared(&base, &painted, &features).expect("shared"))
    });
    // The dense model scores the same group from one pass over the unpainted picture.
    let dense_cfg = DenseConfig::preset("dense").expect("dense preset");
    let dense_vm = VarMap::new();
    let dense =
        DenseModel::new(&dense_cfg, VarBuilder::from_varmap(&dense_vm, DType::F32, &Device::Cpu)).expect("dense");
    let s = dense_cfg.raster.size_px as usize;
    let image = candle_core::Tensor::from_vec(base.to_chw_f32(), (1, 3, s, s), &Device::Cpu).expect("image");
    let pixels: Vec<SpotPixel> = (0..M)
        .map(|k| SpotPixel {
            item: 0,
            col_px: 40.0 + 30.0 * k as f64,
            row_px: 200.0 + 10.0 * k as f64,
        })
        .collect();
    let spot_f = candle_core::Tensor::zeros((M, dense_cfg.spot_features), DType::F32, &Device::Cpu).expect("f");
    let vehicle_f = candle_core::Tensor::zeros((1, dense_cfg.vehicle_features), DType::F32, &Device::Cpu).expect("f");
    g.bench_function("dense", |b| {
        b.iter(|| {
            dense
                .forward_t(&image, &pixels, &spot_f, &vehicle_f, false)
                .expect("dense")
        })
    });
    // The same window at 0.2 m/px (`dense-200`): a quarter of the pixels.
    let cfg200 = DenseConfig::preset("dense-200").expect("dense-200 preset");
    let vm200 = VarMap::new();
    let dense200 = DenseModel::new(&cfg200, VarBuilder::from_varmap(&vm200, DType::F32, &Device::Cpu)).expect("dense");
    let crop200 = Renderer::new(&lot, cfg200.raster.clone())
        .and_then(|r| r.crop(scene, inst))
        .expect("200 px crop");
    let image200 = candle_core::Tensor::from_vec(crop200.to_chw_f32(), (1, 3, 200, 200), &Device::Cpu).expect("image");
    let pixels200: Vec<SpotPixel> = pixels
        .iter()
        .map(|p| SpotPixel {
            col_px: p.col_px / 2.0,
            row_px: p.row_px / 2.0,
            ..*p
        })
        .collect();
    g.bench_function("dense_200px", |b| {
        b.iter(|| {
            dense200
                .forward_t(&image200, &pixels200, &spot_f, &vehicle_f, false)
                .expect("dense")
        })
    });
    g.finish();
}

/// A whole prediction of one vehicle (render its crop and candidates, compute every feature, score, normalise:
/// what the real-time predictor pays per vehicle), for the shipped model (`fixtures/models/intent`, whatever its
/// kind) against Table I's trained CNN (`fixtures/models/intent-table-i`) and an untrained Table I CNN at the
/// paper's 400 px, on the fixture scene's vehicle with the most candidates.
fn prediction(c: &mut Criterion) {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures");
    let mut ds = Dataset::new();
    let token = ds.load(format!("{root}/scenes/FIX_0001")).expect("fixture scene");
    let scene = ds.scene(token).expect("scene");
    let lot = Lot::dlp();
    let load = |name: &str| {
        intent::IntentScorer::load(&training::run_dir::RunDir::new(format!("{root}/models/{name}"))).expect(name)
    };
    let paper_cfg = IntentConfig::preset("paper").expect("paper preset");
    let vm = VarMap::new();
    let paper = IntentModel::new(&paper_cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).expect("model");
    let shipped = intent::IntentPredictor::new(load("intent"), &lot).expect("shipped");
    // The (frame, vehicle) with the most spot candidates in the shipped model's window.
    let (frame, inst, m) = (0..scene.frame_count())
        .step_by(10)
        .flat_map(|k| {
            let frame = scene.frame_by_index(k).expect("frame");
            frame.instances.iter().map(move |&i| (k, i)).collect::<Vec<_>>()
        })
        .filter_map(|(k, i)| {
            let n = shipped.renderer().intent_candidates(scene, i).ok()?.spots.len();
            Some((k, i, n))
        })
        .max_by_key(|&(_, _, n)| n)
        .expect("a vehicle");
    let mut g = c.benchmark_group("intent_prediction");
    g.sample_size(10);
    eprintln!("intent_prediction: frame {frame}, {m} spot candidates in the shipped model's window");
    for (name, predictor) in [
        (format!("shipped_{}", shipped.scorer().preset()), shipped),
        (
            "table_i_cpu".to_string(),
            intent::IntentPredictor::new(load("intent-table-i"), &lot).expect("table i"),
        ),
        (
            "table_i_paper_400px".to_string(),
            intent::IntentPredictor::new(paper, &lot).expect("paper"),
        ),
    ] {
        g.bench_function(name, |b| b.iter(|| predictor.predict(scene, inst).expect("predict")));
    }
    g.finish();
}

criterion_group!(benches, scoring, prediction);
