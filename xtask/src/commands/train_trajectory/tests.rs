//! `train-trajectory` through its command line: runs, resumes and refusals.

use super::*;
use clap::Parser;
use dlp_data::Lot;
use std::path::Path;
use trajectory::train::TrainedModel;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: Args,
}

fn parse(extra: &[&str]) -> Result<Args, String> {
    let base = ["train-trajectory", "--data", "d", "--out", "o"];
    Cli::try_parse_from(base.iter().chain(extra))
        .map(|c| c.args)
        .map_err(|e| e.to_string())
}

/// Three one-minute generated scenes.
fn data_dir() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dlp_synth::SynthConfig {
        duration_s: 60.0,
        ..dlp_synth::SynthConfig::with_seed(3)
    };
    for i in 1..=3 {
        let out = dlp_synth::generate_scene(&cfg, &Lot::dlp(), i).expect("scene");
        out.scene.save_json(dir.path().join(&out.stats.name)).expect("save");
    }
    dir
}

fn args(data: &Path, out: &Path, epochs: usize, resume: bool) -> Args {
    let mut a = parse(&[
        "--preset",
        "tiny",
        "--optimizer",
        "adam",
        "--max-samples",
        "12",
        "--batch",
        "4",
        "--val-fraction",
        "0.34",
        "--test-fraction",
        "0",
        "--every-frames",
        "5",
        "--seed",
        "3",
    ])
    .expect("parse");
    (a.data, a.out, a.epochs, a.resume) = (data.to_path_buf(), out.to_path_buf(), epochs, resume);
    a
}

#[test]
fn names_are_checked_while_parsing() {
    let a = parse(&[]).expect("defaults");
    assert_eq!(
        (a.preset.as_str(), a.variant, a.optimizer),
        ("small", Variant::Full, OptimizerKind::Sgd)
    );
    let a = parse(&["--variant", "no-intent", "--optimizer", "adam", "--preset", "tiny"]).expect("names");
    assert_eq!((a.variant, a.optimizer), (Variant::NoIntent, OptimizerKind::Adam));
    // The spelling of the evaluation keys is accepted too.
    assert_eq!(
        parse(&["--variant", "no_image"]).expect("key spelling").variant,
        Variant::NoImage
    );
    for (flag, value) in [
        ("--optimizer", "rmsprop"),
        ("--variant", "no-intents"),
        ("--preset", "huge"),
        ("--lr", "-1"),
        ("--max-samples", "0"),
    ] {
        let pair = format!("{flag}={value}");
        let err = parse(&[&pair]).err().unwrap_or_else(|| panic!("{pair} was accepted"));
        assert!(err.contains(flag) && err.contains(value), "{pair}: {err}");
    }
    // `--max-minutes` is gone: budgets are epochs.
    assert!(parse(&["--max-minutes", "3"]).is_err());
}

#[test]
fn a_run_writes_its_folder_refuses_a_second_start_and_resumes() {
    let data = data_dir();
    let out = tempfile::tempdir().expect("out");
    let dir = out.path().join("run");
    run(&args(data.path(), &dir, 1, false)).expect("one epoch");
    for f in [
        "config.json",
        "checkpoint.safetensors",
        "model.safetensors",
        "log.csv",
        "curves.png",
        "provenance.json",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    assert!(!dir.join("checkpoint").exists(), "the old checkpoint folder");
    let config = std::fs::read_to_string(dir.join("config.json")).expect("config");
    // A second start in the same folder is refused, naming it and --resume, and leaves it as it was.
    let err = format!("{:#}", run(&args(data.path(), &dir, 1, false)).expect_err("started"));
    assert!(
        err.contains(&dir.display().to_string()) && err.contains("--resume"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("config.json")).expect("config"),
        config
    );
    run(&args(data.path(), &dir, 2, true)).expect("resume to 2 epochs");
    let log = std::fs::read_to_string(dir.join("log.csv")).expect("log");
    assert_eq!(
        log.lines().next(),
        Some("epoch,train_loss,val_loss,items_per_s,train_s")
    );
    assert_eq!(log.lines().count(), 3, "{log}");
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("provenance.json")).expect("provenance")).expect("json");
    for key in [
        "command",
        "commit",
        "preset",
        "variant",
        "split",
        "train_samples",
        "best_val_loss",
        "device",
    ] {
        assert!(p.get(key).is_some(), "provenance lacks {key}: {p}");
    }
    assert_eq!((p["epochs"].as_u64(), p["preset"].as_str()), (Some(2), Some("tiny")));
    let trained = TrainedModel::load(&dir).expect("load");
    let (cfg, run_cfg) = (trained.config().clone(), trained.run);
    assert_eq!(cfg.variant, Variant::Full);
    let run_cfg = run_cfg.expect("run config");
    assert_eq!(run_cfg.schema_version, trajectory::train::RUN_SCHEMA_VERSION);
    assert_eq!((run_cfg.split.train.len(), run_cfg.split.val.len()), (2, 1));
    // A resume asking for another run (another variant) is refused naming the field and leaves the run as it was.
    let mut other = args(data.path(), &dir, 3, true);
    other.variant = Variant::NoIntent;
    let err = format!("{:#}", run(&other).expect_err("another variant"));
    assert!(
        err.contains("`model.variant`: stored \"full\", asked \"no-intent\""),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(dir.join("log.csv")).expect("log"), log);
    // --restart starts it over with the new flags.
    other.resume = false;
    other.restart = true;
    other.epochs = 1;
    run(&other).expect("restart");
    let trained = TrainedModel::load(&dir).expect("load");
    assert_eq!(trained.config().variant, Variant::NoIntent);
    assert_eq!(
        std::fs::read_to_string(dir.join("log.csv"))
            .expect("log")
            .lines()
            .count(),
        2
    );
}

#[test]
fn refusals_come_before_anything_is_written() {
    let data = data_dir();
    let out = tempfile::tempdir().expect("out");
    let dir = out.path().join("run");
    // No scenes in the data folder.
    let empty = out.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    assert!(run(&args(&empty, &dir, 1, false)).is_err());
    // No validation scene.
    let mut no_val = args(data.path(), &dir, 1, false);
    no_val.val_fraction = 0.0;
    let err = format!("{:#}", run(&no_val).expect_err("no validation scene"));
    assert!(err.contains("validation"), "{err}");
    // A decay factor outside (0, 1].
    let mut bad = args(data.path(), &dir, 1, false);
    bad.lr_decay_factor = 1.5;
    assert!(run(&bad).is_err());
    // Nothing to resume.
    assert!(run(&args(data.path(), &dir, 1, true)).is_err());
    #[cfg(not(feature = "cuda"))]
    {
        let mut cuda = args(data.path(), &dir, 1, false);
        cuda.device = DeviceSpec::Cuda(0);
        let err = format!("{:#}", run(&cuda).expect_err("no CUDA in this build"));
        assert!(err.contains("--features cuda"), "{err}");
    }
    assert!(!dir.exists(), "a refused run wrote {}", dir.display());
}

#[test]
fn an_explicit_split_is_used_and_recorded() {
    let data = data_dir();
    let out = tempfile::tempdir().expect("out");
    let names = dlp_data::scene_names(data.path()).expect("names");
    let manifest = out.path().join("split.json");
    let text = format!(
        r#"{{"train": ["{}"], "val": ["{}"], "test": ["{}"]}}"#,
        names[2], names[0], names[1]
    );
    std::fs::write(&manifest, text).expect("manifest");
    let dir = out.path().join("run");
    let mut a = args(data.path(), &dir, 1, false);
    a.split = Some(dlp_data::split_manifest::SplitSource::File(manifest.clone()));
    run(&a).expect("a run on the manifest's split");
    let cfg = TrainedModel::load(&dir).expect("load").run.expect("run config");
    assert_eq!(
        (cfg.split.train.clone(), cfg.split.val.clone()),
        (vec![names[2].clone()], vec![names[0].clone()])
    );
    assert_eq!(cfg.split.test, vec![names[1].clone()]);
    assert_eq!(
        cfg.split_source,
        Some(dlp_data::split_manifest::SplitSource::File(manifest.clone()))
    );
    assert_eq!(cfg.split_config, None);
    // A manifest naming a scene the folder lacks is refused before anything is written.
    std::fs::write(&manifest, r#"{"train": ["NOPE"], "val": ["X"]}"#).expect("manifest");
    let other = out.path().join("other");
    let mut b = args(data.path(), &other, 1, false);
    b.split = Some(dlp_data::split_manifest::SplitSource::File(manifest));
    let err = format!("{:#}", run(&b).expect_err("unknown scene"));
    assert!(err.contains("split.json") && err.contains("NOPE"), "{err}");
    assert!(!other.exists());
}

#[test]
fn the_lot_file_is_used_and_recorded_and_a_bad_one_refused_before_anything_is_written() {
    let data = data_dir();
    let out = tempfile::tempdir().expect("out");
    let lot_file = crate::workspace_root().join("fixtures/maps/dlp.yml");
    let dir = out.path().join("run");
    let mut a = args(data.path(), &dir, 1, false);
    a.lot = Some(lot_file.clone());
    run(&a).expect("a run on the lot file");
    let cfg = TrainedModel::load(&dir).expect("load").run.expect("run config");
    assert_eq!(cfg.lot, Some(lot_file));
    let bad = out.path().join("bad.yml");
    std::fs::write(&bad, "PARKING_AREAS: [").expect("write");
    let other = out.path().join("other");
    let mut b = args(data.path(), &other, 1, false);
    b.lot = Some(bad);
    let err = format!("{:#}", run(&b).expect_err("bad lot"));
    assert!(err.contains("bad.yml"), "{err}");
    assert!(!other.join("config.json").exists());
}

#[test]
fn a_warm_started_run_begins_from_the_source_runs_weights_and_records_it() {
    let data = data_dir();
    let out = tempfile::tempdir().expect("out");
    let source = out.path().join("source");
    run(&args(data.path(), &source, 1, false)).expect("source run");
    // A fine-tune at a vanishing learning rate ends where it started: at the source's weights (batch-norm running
    // statistics move with the data whatever the rate).
    let tune = out.path().join("tune");
    let mut a = args(data.path(), &tune, 1, false);
    (a.init_from, a.lr, a.seed) = (Some(source.clone()), Some(1e-12), 4);
    run(&a).expect("fine-tune");
    let load = |d: &Path| training::checkpoint::load_tensors(&d.join("model.safetensors"), &candle_core::Device::Cpu);
    let (ws, wt) = (load(&source).expect("source"), load(&tune).expect("tune"));
    assert!(!wt.is_empty());
    for (name, t) in wt.iter().filter(|(n, _)| !n.contains("running_")) {
        let v = |x: &candle_core::Tensor| x.flatten_all().and_then(|x| x.to_vec1::<f32>()).expect("values");
        let (a, b) = (v(t), v(&ws[name]));
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst <= 1e-6, "{name}: {worst}");
    }
    let cfg = TrajectoryRunConfig::resume(&training::run_dir::RunDir::new(&tune), 1).expect("config");
    assert_eq!(cfg.train.init_from, Some(source.display().to_string()));
    // A fresh run of another seed does not start there; a missing source is refused naming it.
    let fresh = out.path().join("fresh");
    let mut f = args(data.path(), &fresh, 1, false);
    (f.lr, f.seed) = (Some(1e-12), 4);
    run(&f).expect("fresh");
    let wf = load(&fresh).expect("fresh weights");
    assert!(wf.iter().any(|(name, t)| {
        let d = (t - &ws[name]).and_then(|d| d.abs()?.max_all()?.to_scalar::<f32>());
        d.expect("difference") > 1e-3
    }));
    let mut m = args(data.path(), &out.path().join("missing"), 1, false);
    m.init_from = Some(out.path().join("nowhere"));
    let err = format!("{:#}", run(&m).expect_err("no source weights"));
    assert!(err.contains("nowhere"), "{err}");
}
