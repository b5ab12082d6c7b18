//! Training runs through `trajectory::train::train` on two generated one-minute scenes: an interrupted and
//! resumed run ends bit for bit where an uninterrupted one does (SGD and Adam, across a learning-rate decay step),
//! the step decay takes effect from its epoch, a started folder is refused for a new run, and the run's weights
//! load back, refusing a config they were not trained with.

use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;

use candle_core::{DType, Device};
use dlp_data::split::SceneSplit;
use dlp_data::{Dataset, Lot, Scene};
use layers::ConvStackConfig;
use training::run_dir::RunDir;
use trajectory::sample::SampleConfig;
use trajectory::train::{
    train, LrDecay, OptimizerKind, TrainSettings, TrainSummary, TrainedModel, TrainingData, TrajectoryRunConfig,
    RUN_SCHEMA_VERSION,
};
use trajectory::{Error, TrajectoryConfig};

/// Two one-minute generated scenes (one trains, one validates), generated once per test binary.
fn scenes() -> &'static [Scene; 2] {
    static SCENES: OnceLock<[Scene; 2]> = OnceLock::new();
    SCENES.get_or_init(|| {
        let cfg = dlp_synth::SynthConfig {
            duration_s: 60.0,
            ..dlp_synth::SynthConfig::with_seed(3)
        };
        let lot = Lot::dlp();
        [1, 2].map(|i| dlp_synth::generate_scene(&cfg, &lot, i).expect("scene").scene)
    })
}

fn run_config(optimizer: OptimizerKind, lr_decay: LrDecay, epochs: usize) -> TrajectoryRunConfig {
    // Dropout in the transformer and the conv stack: a resumed run must draw the masks the uninterrupted run drew.
    let tiny = TrajectoryConfig::tiny();
    let model = TrajectoryConfig {
        seed: 3,
        dropout: 0.1,
        conv: ConvStackConfig {
            dropout: 0.2,
            ..tiny.conv.clone()
        },
        ..tiny
    };
    let [a, b] = scenes();
    TrajectoryRunConfig {
        schema_version: RUN_SCHEMA_VERSION,
        preset: Some("tiny".into()),
        samples: SampleConfig {
            every_frames: 5,
            sensing_limit_m: model.raster.sensing_limit_m(),
            ..SampleConfig::default()
        },
        model,
        train: TrainSettings {
            optimizer,
            learning_rate: match optimizer {
                OptimizerKind::Sgd => 0.01,
                OptimizerKind::Adam => optimizer.default_learning_rate(),
            },
            batch_size: 4,
            max_epochs: epochs,
            patience: 10,
            seed: 3,
            lr_decay,
            ..TrainSettings::default()
        },
        max_samples: Some(12),
        data: "generated".into(),
        split_config: None,
        split_source: None,
        lot: None,
        split: SceneSplit {
            train: vec![a.name().to_owned()],
            val: vec![b.name().to_owned()],
            test: Vec::new(),
            identities: Default::default(),
        },
    }
}

fn data(cfg: &TrajectoryRunConfig) -> TrainingData {
    let [a, b] = scenes();
    let one = |s: &Scene| {
        let mut d = Dataset::new();
        d.insert(s.clone());
        d
    };
    TrainingData::from_scenes(cfg, &Lot::dlp(), one(a), one(b)).expect("data")
}

fn run(dir: &Path, cfg: &TrajectoryRunConfig, resume: bool) -> trajectory::Result<TrainSummary> {
    let mut calls = 0;
    let summary = train(&RunDir::new(dir), cfg, data(cfg), &Device::Cpu, resume, |log| {
        calls += 1;
        assert_eq!(log.rows().len(), log.rows().last().map_or(0, |r| r[0] as usize));
        Ok(())
    })?;
    assert!(calls <= cfg.train.max_epochs);
    Ok(summary)
}

/// Every tensor of a run's checkpoint (weights and optimizer state) as f64 values.
fn checkpoint(dir: &Path) -> HashMap<String, Vec<f64>> {
    let t = training::checkpoint::load_tensors(&RunDir::new(dir).checkpoint_path(), &Device::Cpu).expect("read");
    t.into_iter()
        .map(|(k, x)| {
            let v = x
                .to_dtype(DType::F64)
                .and_then(|f| f.flatten_all())
                .and_then(|f| f.to_vec1());
            (k, v.expect("values"))
        })
        .collect()
}

/// `log.csv` without its timing columns (items_per_s, train_s).
fn losses(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("log.csv")).expect("log");
    text.lines()
        .map(|l| l.split(',').take(3).collect::<Vec<_>>().join(","))
        .collect()
}

fn decay_from_epoch_2(factor: f64) -> LrDecay {
    LrDecay {
        factor,
        from_epoch: 1,
        every_epochs: 1,
    }
}

fn resumed_equals_uninterrupted(optimizer: OptimizerKind) {
    let out = tempfile::tempdir().expect("out");
    let (straight, split) = (out.path().join("straight"), out.path().join("split"));
    // A decay step between the first epoch and the resumed one: the resumed run must follow it too.
    let two = run_config(optimizer, decay_from_epoch_2(0.5), 2);
    let s = run(&straight, &two, false).expect("straight run");
    assert_eq!((s.epochs, s.train_samples, s.val_samples), (2, 12, 3));
    run(&split, &run_config(optimizer, decay_from_epoch_2(0.5), 1), false).expect("first epoch");
    let resumed = TrajectoryRunConfig::resume(&RunDir::new(&split), 2).expect("stored config");
    assert_eq!(resumed, two);
    let r = run(&split, &resumed, true).expect("resumed");
    assert_eq!(
        (r.epochs, r.best_epoch, r.best_val_loss),
        (s.epochs, s.best_epoch, s.best_val_loss)
    );
    let (a, b) = (checkpoint(&straight), checkpoint(&split));
    assert!(a.keys().any(|k| k.starts_with("optimizer/")) && a.keys().any(|k| k.starts_with("model/")));
    assert_eq!(a.len(), b.len());
    for (name, wa) in &a {
        assert_eq!(Some(wa), b.get(name), "{name} differs after resuming");
    }
    let log = losses(&split);
    assert_eq!(log[0], "epoch,train_loss,val_loss");
    assert_eq!(log, losses(&straight));
    assert_eq!(log.len(), 3, "header + 2 epochs");
    // The best weights load back as a model of the run's config.
    let trained = TrainedModel::load(&split).expect("load");
    assert_eq!(trained.config(), &two.model);
    assert_eq!(
        trained.run.as_ref().map(|r| &r.train),
        Some(&run_config(optimizer, decay_from_epoch_2(0.5), 1).train)
    );
}

#[test]
fn resumed_sgd_training_equals_an_uninterrupted_run() {
    resumed_equals_uninterrupted(OptimizerKind::Sgd);
}

#[test]
fn resumed_adam_training_equals_an_uninterrupted_run() {
    resumed_equals_uninterrupted(OptimizerKind::Adam);
}

#[test]
fn the_learning_rate_decays_from_its_epoch() {
    let out = tempfile::tempdir().expect("out");
    let (constant, decayed) = (out.path().join("constant"), out.path().join("decayed"));
    run(&constant, &run_config(OptimizerKind::Sgd, LrDecay::default(), 2), false).expect("constant rate");
    run(
        &decayed,
        &run_config(OptimizerKind::Sgd, decay_from_epoch_2(0.1), 2),
        false,
    )
    .expect("decayed rate");
    // Epoch 1 runs at the base rate in both; epoch 2 at a tenth of it in one of them.
    assert_eq!(losses(&constant)[1], losses(&decayed)[1]);
    assert_ne!(checkpoint(&constant), checkpoint(&decayed));
}

#[test]
fn a_new_run_refuses_a_started_folder_and_weights_refuse_another_config() {
    let out = tempfile::tempdir().expect("out");
    let dir = out.path().join("run");
    let cfg = run_config(OptimizerKind::Adam, LrDecay::default(), 1);
    run(&dir, &cfg, false).expect("train");
    let before = std::fs::read_to_string(dir.join("config.json")).expect("config");
    let err = run(&dir, &cfg, false).expect_err("a second new run in the same folder");
    assert!(matches!(err, Error::Run(_)), "{err}");
    assert!(err.to_string().contains(&dir.display().to_string()) && err.to_string().contains("--resume"));
    assert_eq!(
        std::fs::read_to_string(dir.join("config.json")).expect("config"),
        before
    );
    // Data prepared for another model config are refused.
    let other = TrajectoryRunConfig {
        model: TrajectoryConfig {
            seed: 4,
            ..cfg.model.clone()
        },
        ..cfg.clone()
    };
    let e = train(
        &RunDir::new(out.path().join("other")),
        &other,
        data(&cfg),
        &Device::Cpu,
        false,
        |_| Ok(()),
    );
    assert!(matches!(e, Err(Error::Input { .. })));
    assert!(
        !out.path().join("other").exists(),
        "refused before anything was written"
    );

    // Valid, same tensor shapes, another meaning: the config recorded in the weights says so.
    let mut v: serde_json::Value = serde_json::from_str(&before).expect("json");
    let steps = v["model"]["future_steps"].as_u64().expect("future_steps");
    v["model"]["future_steps"] = serde_json::json!(steps * 3);
    std::fs::write(dir.join("config.json"), v.to_string()).expect("write");
    let err = match TrainedModel::load(&dir) {
        Ok(_) => panic!("a config with another horizon was accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        err.contains("model.safetensors") && err.contains(&format!("future_steps: {steps} (weights)")),
        "{err}"
    );
}

#[test]
fn the_same_seed_gives_the_same_weights_on_one_and_two_threads() {
    let out = tempfile::tempdir().expect("out");
    let cfg = run_config(OptimizerKind::Adam, decay_from_epoch_2(0.5), 2);
    let on = |threads: usize| {
        let dir = out.path().join(format!("threads-{threads}"));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| run(&dir, &cfg, false)).expect("run");
        (checkpoint(&dir), losses(&dir))
    };
    let (one, two) = (on(1), on(2));
    assert_eq!(one.0.len(), two.0.len());
    for (name, w) in &one.0 {
        assert!(two.0.get(name) == Some(w), "{name} differs between 1 and 2 threads");
    }
    assert_eq!(one.1, two.1);
}
