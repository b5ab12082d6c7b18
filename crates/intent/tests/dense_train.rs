//! Training the dense model (`intent::dense::train_dense`) on two generated scenes: a run writes the usual run
//! folder, a resumed run ends bit-identical to an uninterrupted one, and the trained weights load back.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::Device;
use dlp_data::split::{SceneSplit, SplitConfig};
use dlp_data::{Dataset, LoadOptions, Lot};
use intent::dense::{load_dense, rank_dense_by_label, train_dense, DenseConfig};
use intent::train::{DenseRunConfig, IntentLoss, TrainSettings, TrainingData};
use training::optim::AdamConfig;
use training::run_dir::RunDir;

fn scenes(dir: &Path) -> anyhow::Result<Vec<dlp_data::Scene>> {
    let cfg = dlp_synth::SynthConfig {
        duration_s: 60.0,
        ..dlp_synth::SynthConfig::with_seed(17)
    };
    for i in 1..=2 {
        let out = dlp_synth::generate_scene(&cfg, &Lot::dlp(), i)?;
        out.scene.save_json(dir.join(&out.stats.name))?;
    }
    let names = ["SYN_0001".to_string(), "SYN_0002".to_string()];
    Ok(Dataset::load_named(dir, &names, &LoadOptions::default())?.into_scenes())
}

fn run_config(data: &Path, epochs: usize) -> DenseRunConfig {
    let split = SceneSplit {
        train: vec!["SYN_0001".into()],
        val: vec!["SYN_0002".into()],
        test: vec![],
        identities: BTreeMap::new(),
    };
    let train = TrainSettings {
        epochs,
        max_samples: Some(12),
        max_val_samples: 6,
        spot_share: None,
        batch_size: 4,
        loss: IntentLoss::Bce, // replaced: the dense model trains listwise
        adam: AdamConfig::default(),
        patience: 5,
        seed: 9,
        max_train_minutes: None,
        init_from: None,
    };
    let cfg = DenseConfig::preset("dense-tiny").expect("preset");
    let split_config = SplitConfig {
        val_fraction: 0.5,
        test_fraction: 0.0,
        seed: 9,
    };
    DenseRunConfig::new_dense(cfg, split_config, split, train, data.display().to_string())
}

fn train(dir: &Path, scenes: &[dlp_data::Scene], epochs: usize, resume: bool) -> anyhow::Result<f64> {
    let lot: &'static Lot = Box::leak(Box::new(Lot::dlp()));
    let data = TrainingData {
        scenes: scenes.to_vec(),
        lot,
        workers: 2,
    };
    let run_dir = RunDir::new(dir);
    let mut run = if resume {
        run_dir.read_config()?
    } else {
        run_config(dir, epochs)
    };
    run.train.epochs = epochs;
    let summary = train_dense(&run_dir, &mut run, data, &Device::Cpu, resume, |_| Ok(()))?;
    Ok(summary.best_val_top1)
}

#[test]
fn a_dense_run_trains_resumes_exactly_and_loads() -> anyhow::Result<()> {
    let root = tempfile::tempdir()?;
    let data = root.path().join("data");
    std::fs::create_dir_all(&data)?;
    let scenes = scenes(&data)?;
    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let top1 = train(&a, &scenes, 2, false)?;
    assert!((0.0..=1.0 + 1e-5).contains(&top1), "{top1}"); // top-1 + 1e-6 · top-3, the early-stopping score
    for f in ["config.json", "checkpoint.safetensors", "model.safetensors", "log.csv"] {
        assert!(a.join(f).is_file(), "{f}");
    }
    let run: DenseRunConfig = RunDir::new(&a).read_config()?;
    assert_eq!(run.train.loss, IntentLoss::GroupSoftmax);
    // One epoch, then a resumed second: the same weights and optimizer state, bit for bit.
    train(&b, &scenes, 1, false)?;
    train(&b, &scenes, 2, true)?;
    let load = |d: &Path| training::checkpoint::load_tensors(&d.join("checkpoint.safetensors"), &Device::Cpu);
    let (wa, wb) = (load(&a)?, load(&b)?);
    assert_eq!(wa.len(), wb.len());
    for (name, t) in &wa {
        let v = |x: &candle_core::Tensor| x.flatten_all()?.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>();
        assert_eq!(v(t)?, v(&wb[name])?, "{name}");
    }
    assert_eq!(std::fs::read_to_string(a.join("log.csv"))?.lines().count(), 3);
    // The best weights load back and score the validation groups.
    let (run, _vm, model) = load_dense(&RunDir::new(&a))?;
    let renderer = raster::Renderer::new(Box::leak(Box::new(Lot::dlp())), run.model.raster.clone())?;
    let (_, val) = intent::train::run_groups(&run, &scenes, &renderer)?;
    let acc = rank_dense_by_label(
        &model,
        &scenes,
        &renderer,
        &val,
        &run.baseline,
        run.samples.stride_frames,
        4,
    )?
    .all;
    assert_eq!(acc.accuracies()[0].trials, val.len() as u64);
    // A run warm-started from `a` trains (the warm start itself is tested in tests/dense.rs); a missing source is
    // refused naming it.
    let lot: &'static Lot = Box::leak(Box::new(Lot::dlp()));
    let warm = root.path().join("warm");
    let mut w = run_config(&warm, 1);
    w.train.init_from = Some(a.display().to_string());
    let warm_dir = RunDir::new(&warm);
    let data = || TrainingData {
        scenes: scenes.clone(),
        lot,
        workers: 1,
    };
    train_dense(&warm_dir, &mut w, data(), &Device::Cpu, false, |_| Ok(()))?;
    let missing = root.path().join("missing");
    let mut m = run_config(&missing, 1);
    m.train.init_from = Some(root.path().join("nowhere").display().to_string());
    let err = train_dense(&RunDir::new(&missing), &mut m, data(), &Device::Cpu, false, |_| Ok(()))
        .expect_err("no weights to start from");
    assert!(err.to_string().contains("nowhere"), "{err}");
    // The run folder loads as the predictor's model of the dense kind, and as a run of either kind whose
    // evaluation is the dense evaluation.
    assert!(matches!(
        intent::IntentScorer::load(&RunDir::new(&a))?,
        intent::IntentScorer::Dense(_)
    ));
    let any = intent::TrainedRun::load(&a)?;
    assert!(matches!(any, intent::TrainedRun::Dense { .. }));
    assert!(intent::is_dense_run(&RunDir::new(&a)));
    assert!(any.weights_record_config(&a.join("model.safetensors"))?);
    let names = vec!["SYN_0002".to_string()];
    let folder = root.path().join("data");
    let via_any = any.evaluate_dir(&folder, names.clone(), lot, Some(8))?.figures;
    let direct = intent::dense::evaluate_dense_dir(&run, &model, &folder, names, lot, Some(8))?.figures;
    assert_eq!(serde_json::to_string(&via_any)?, serde_json::to_string(&direct)?);
    assert_eq!(any.into_scorer().preset(), "dense-tiny");
    Ok(())
}
