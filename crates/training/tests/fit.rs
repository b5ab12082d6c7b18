//! The shared epoch loop's budgets: the epoch cap and the training-time budget, across a resume.

use std::time::Duration;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use training::fit::{fit, EpochTraining, FitPlan, Trainee, Validation};
use training::optim::{named_vars, Adam, AdamConfig, Optimizer};
use training::run_dir::{RunDir, RunDirError};

/// The toy trainer's error: the message of a run-folder or candle error.
#[derive(Debug)]
struct ToyError(String);

impl std::fmt::Display for ToyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl From<RunDirError> for ToyError {
    fn from(e: RunDirError) -> Self {
        ToyError(e.to_string())
    }
}

impl From<candle_core::Error> for ToyError {
    fn from(e: candle_core::Error) -> Self {
        ToyError(e.to_string())
    }
}

/// One weight descending a quadratic; each epoch takes at least `epoch_time`.
struct Toy {
    vm: VarMap,
    opt: Adam,
    epoch_time: Duration,
}

impl Toy {
    fn new(epoch_time: Duration) -> Toy {
        let vm = VarMap::new();
        VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)
            .get((1, 2), "w")
            .expect("var");
        training::init::init_uniform_fan_in(&vm, 3).expect("init");
        let opt = Adam::new(named_vars(&vm), AdamConfig::default()).expect("adam");
        Toy { vm, opt, epoch_time }
    }
}

impl Trainee for Toy {
    type Error = ToyError;

    fn validation_columns(&self) -> Vec<&'static str> {
        vec!["val_loss"]
    }

    fn parts(&mut self) -> (&VarMap, &mut dyn Optimizer) {
        (&self.vm, &mut self.opt)
    }

    fn train_epoch(&mut self, _epoch: usize) -> Result<EpochTraining, ToyError> {
        std::thread::sleep(self.epoch_time);
        let w = self.vm.data().lock().expect("lock")["w"].as_tensor().clone();
        let loss = w.sqr()?.sum_all()?;
        self.opt.step(&loss.backward()?)?;
        Ok(EpochTraining {
            loss: f64::from(loss.to_scalar::<f32>()?),
            items: 1,
        })
    }

    fn validate(&mut self, epoch: usize) -> Result<Validation, ToyError> {
        // Always improving: early stopping never ends these runs.
        let score = -(epoch as f64);
        Ok(Validation {
            figures: vec![score],
            score,
        })
    }
}

fn plan(max_epochs: usize, max_train_s: Option<f64>) -> FitPlan {
    FitPlan {
        max_epochs,
        patience: 2,
        max_train_s,
    }
}

#[test]
fn the_time_budget_stops_the_run_after_the_epoch_that_reaches_it_and_a_resume_respects_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = RunDir::new(dir.path().join("run"));
    run.write_config(&"toy").expect("config");
    let mut toy = Toy::new(Duration::from_millis(5));
    // Any epoch reaches a 1 ns budget: one epoch runs, not the ten of the cap.
    let state = fit(&run, &mut toy, plan(10, Some(1e-9)), &"toy", |_| Ok(())).expect("fit");
    assert_eq!(state.epochs_done, 1, "{state:?}");
    assert!(state.train_s >= 0.005 && !state.stopped, "{state:?}");
    // Resuming under the same budget trains nothing more; a budget just above the time spent allows exactly one
    // more epoch of the same run.
    let mut again = Toy::new(Duration::from_millis(5));
    let same = fit(&run, &mut again, plan(10, Some(1e-9)), &"toy", |_| Ok(())).expect("resume");
    assert_eq!(same.epochs_done, 1);
    let budget = same.train_s + 1e-9;
    let more = fit(&run, &mut again, plan(10, Some(budget)), &"toy", |_| Ok(())).expect("resume");
    assert_eq!((more.epochs_done, more.items_seen), (2, 2), "{more:?}");
    assert!(more.train_s >= budget);
}

#[test]
fn without_a_budget_the_epoch_cap_ends_the_run() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = RunDir::new(dir.path().join("run"));
    run.write_config(&"toy").expect("config");
    let mut toy = Toy::new(Duration::from_millis(1));
    let state = fit(&run, &mut toy, plan(3, None), &"toy", |_| Ok(())).expect("fit");
    assert_eq!((state.epochs_done, state.items_seen), (3, 3));
    assert_eq!(state.best_epoch(), 3);
}
