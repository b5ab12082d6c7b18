//! A trained model loaded from its folder, the same type for every model: the folder, what made the model (its
//! run config), its variables and the model. A model crate implements [`FromRunDir`] once; `Trained::load` does
//! the rest.

use std::path::{Path, PathBuf};

use candle_nn::VarMap;

use crate::run_dir::RunDir;

/// A model that can be read from a run (or model) folder: its config, weights checked against it.
pub trait FromRunDir: Sized {
    /// What the folder says made the model (a run config; `Option` where a bare model folder has none).
    type Run;
    /// The model's own config.
    type Config;
    /// The model crate's error.
    type Error;

    /// Reads the folder: the run, the model's variables and the model (on the CPU).
    fn from_run_dir(dir: &RunDir) -> Result<(Self::Run, VarMap, Self), Self::Error>;

    /// The model's config.
    fn model_config(&self) -> &Self::Config;
}

/// A trained model with the folder and the run it came from.
pub struct Trained<M: FromRunDir> {
    /// The run or model folder.
    pub dir: PathBuf,
    /// What made the model.
    pub run: M::Run,
    /// The model's variables.
    pub varmap: VarMap,
    /// The model.
    pub model: M,
}

impl<M: FromRunDir> Trained<M> {
    /// Loads the model of the folder `dir` (see the model crate's [`FromRunDir`] for what is checked).
    pub fn load(dir: &Path) -> Result<Self, M::Error> {
        let (run, varmap, model) = M::from_run_dir(&RunDir::new(dir))?;
        Ok(Trained {
            dir: dir.to_path_buf(),
            run,
            varmap,
            model,
        })
    }

    /// The model's config.
    pub fn config(&self) -> &M::Config {
        self.model.model_config()
    }
}
