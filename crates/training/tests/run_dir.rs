//! The run folder: one-file checkpoints that restore model and optimizer exactly, typed refusals.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};
use training::optim::{named_vars, Adam, AdamConfig, Optimizer};
use training::run_dir::{RunDir, RunDirError};

#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct LoopState {
    epochs_done: usize,
    best: f64,
}

fn model(rows: usize) -> VarMap {
    let vm = VarMap::new();
    VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)
        .get((rows, 3), "fc.weight")
        .expect("var");
    training::init::init_uniform_fan_in(&vm, 1).expect("init");
    vm
}

/// One Adam step on a quadratic loss.
fn step(vm: &VarMap, opt: &mut Adam) {
    let w = vm.data().lock().expect("lock")["fc.weight"].as_tensor().clone();
    let loss = w.sqr().expect("sqr").sum_all().expect("sum");
    opt.step(&loss.backward().expect("backward")).expect("step");
}

fn weights(vm: &VarMap) -> Vec<f32> {
    let t: Tensor = vm.data().lock().expect("lock")["fc.weight"].as_tensor().clone();
    t.flatten_all().expect("flat").to_vec1().expect("vec")
}

#[test]
fn a_checkpoint_restores_weights_optimizer_and_state_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = RunDir::new(dir.path().join("run"));
    let vm = model(4);
    let mut opt = Adam::new(named_vars(&vm), AdamConfig::default()).expect("adam");
    assert!(run
        .load_checkpoint::<LoopState>(&vm, &mut opt)
        .expect("no checkpoint yet")
        .is_none());
    step(&vm, &mut opt);
    let state = LoopState {
        epochs_done: 1,
        best: 0.5,
    };
    run.save_checkpoint(&vm, &opt, &state).expect("save");
    // The uninterrupted run goes on one more step.
    step(&vm, &mut opt);
    let expected = weights(&vm);

    let vm2 = model(4);
    let mut opt2 = Adam::new(named_vars(&vm2), AdamConfig::default()).expect("adam");
    let back: LoopState = run.load_checkpoint(&vm2, &mut opt2).expect("load").expect("some");
    assert_eq!(back, state);
    step(&vm2, &mut opt2);
    assert_eq!(weights(&vm2), expected, "moments or step count were not restored");
    // Nothing but the checkpoint file is left in the folder (no temporary files).
    let names: Vec<_> = std::fs::read_dir(run.root()).expect("list").collect();
    assert_eq!(names.len(), 1);
}

#[test]
fn a_checkpoint_of_another_model_or_a_torn_file_is_refused_with_the_file_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = RunDir::new(dir.path());
    let vm = model(4);
    let opt = Adam::new(named_vars(&vm), AdamConfig::default()).expect("adam");
    run.save_checkpoint(
        &vm,
        &opt,
        &LoopState {
            epochs_done: 1,
            best: 0.0,
        },
    )
    .expect("save");
    let other = model(5);
    let before = weights(&other);
    let mut opt5 = Adam::new(named_vars(&other), AdamConfig::default()).expect("adam");
    let err = run
        .load_checkpoint::<LoopState>(&other, &mut opt5)
        .expect_err("shape differs");
    assert!(
        err.to_string().contains("checkpoint.safetensors") && err.to_string().contains("fc.weight"),
        "{err}"
    );
    assert_eq!(weights(&other), before, "a refused checkpoint changed the model");
    // Torn: the file cut in half.
    let path = run.checkpoint_path();
    let bytes = std::fs::read(&path).expect("read");
    std::fs::write(&path, &bytes[..bytes.len() / 2]).expect("cut");
    let mut opt4 = Adam::new(named_vars(&vm), AdamConfig::default()).expect("adam");
    let err = run.load_checkpoint::<LoopState>(&vm, &mut opt4).expect_err("torn");
    assert!(matches!(err, RunDirError::Checkpoint(_)), "{err}");
}

#[test]
fn a_bad_config_names_the_file_and_the_field() {
    #[derive(Debug, Serialize, Deserialize)]
    struct Train {
        batch_size: usize,
    }
    #[derive(Debug, Serialize, Deserialize)]
    struct Config {
        train: Train,
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let run = RunDir::new(dir.path());
    run.write_config(&Config {
        train: Train { batch_size: 4 },
    })
    .expect("write");
    std::fs::write(run.config_path(), r#"{"train": {"batch_size": -1}}"#).expect("edit");
    let err = run.read_config::<Config>().expect_err("negative").to_string();
    assert!(err.contains("config.json") && err.contains("train.batch_size"), "{err}");
}

#[test]
fn the_log_resumes_at_the_checkpoint_epoch() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = RunDir::new(dir.path());
    let mut log = run.log(&["epoch", "loss"], 0).expect("new");
    for e in 1..=3 {
        log.push(vec![f64::from(e), 1.0]).expect("push");
    }
    assert_eq!(run.log(&["epoch", "loss"], 2).expect("resume").rows().len(), 2);
    assert!(run.log(&["epoch", "other"], 2).is_err());
}

#[test]
fn a_resume_that_asks_for_another_run_is_refused_naming_each_field_and_restart_clears_the_run() {
    #[derive(Debug, Serialize)]
    struct Config {
        seed: u64,
        train: LoopState,
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let run = RunDir::new(dir.path());
    let stored = Config {
        seed: 1,
        train: LoopState {
            epochs_done: 3,
            best: 0.5,
        },
    };
    run.write_config(&stored).expect("write");
    run.check_resumed_config(&stored, &stored).expect("the same run");
    let asked = Config {
        seed: 2,
        train: LoopState {
            epochs_done: 3,
            best: 0.25,
        },
    };
    let err = run
        .check_resumed_config(&stored, &asked)
        .expect_err("another seed")
        .to_string();
    for part in [
        "`seed`: stored 1, asked 2",
        "`train.best`: stored 0.5, asked 0.25",
        "--restart",
    ] {
        assert!(err.contains(part), "{part} not in {err}");
    }
    assert!(!err.contains("epochs_done"), "{err}");
    // --restart: the run's files go, others stay, and the folder takes a new run.
    std::fs::write(run.file("notes.txt"), "mine").expect("notes");
    assert!(run.check_new().is_err());
    run.restart().expect("restart");
    run.check_new().expect("a new run may start");
    assert!(run.file("notes.txt").exists());
    run.restart().expect("nothing to remove is no error");
}

#[test]
fn stale_temporaries_of_the_run_files_are_removed_and_nothing_else() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = RunDir::new(dir.path());
    for name in [
        "checkpoint.safetensors.tmp123",
        "log.csv.tmp9",
        "curves.png.tmp26970",
        "config.json",
        "notes.tmp1",
        "model.safetensors.tmpx",
    ] {
        std::fs::write(run.file(name), "x").expect("write");
    }
    run.remove_stale_temporaries().expect("clean");
    let mut left: Vec<String> = std::fs::read_dir(dir.path())
        .expect("list")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, ["config.json", "model.safetensors.tmpx", "notes.tmp1"]);
    RunDir::new(dir.path().join("absent"))
        .remove_stale_temporaries()
        .expect("no folder is no error");
}
