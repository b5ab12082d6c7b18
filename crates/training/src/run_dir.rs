//! A training run's folder, the same for every trainer:
//!
//! - `config.json`: everything the run was made with (the trainer's own serde type), written once at the start;
//! - `checkpoint.safetensors`: the last finished epoch as **one file**: the model's variables under `model/`,
//!   the optimizer's state under `optimizer/`, and the trainer's loop state (JSON) in the header metadata. It is
//!   written atomically, so a kill at any point leaves either the previous epoch's checkpoint or this one, never
//!   weights of one epoch with the optimizer state of another;
//! - `model.safetensors`: the best epoch's weights, recording the model config
//!   ([`crate::checkpoint::save_varmap_with_config`]);
//! - `log.csv`: one row per finished epoch ([`CsvLog`]); on resume, rows past the checkpoint's epoch are dropped.
//!
//! A run is resumable from the moment its config exists: without a checkpoint, a resume starts at epoch 1 from
//! the config's seed, which is what the interrupted run did.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::Device;
use candle_nn::VarMap;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::checkpoint::{self, CheckpointError};
use crate::csv_log::{CsvLog, CsvLogError};
use crate::optim::Optimizer;
use fsio::write_atomic;

/// The layout version new runs write into their `config.json` (`schema_version`). Version 1 (files without the
/// field) is the run folder of earlier toolkits (checkpoints in several files): such runs still load for
/// evaluation, but cannot be resumed. Version 2: the one-file `checkpoint.safetensors` of [`RunDir`].
pub const RUN_SCHEMA_VERSION: u32 = 2;

/// The schema of a `config.json` without `schema_version` (serde default).
pub fn schema_v1() -> u32 {
    1
}

/// Metadata key of the loop state in `checkpoint.safetensors`.
const STATE_KEY: &str = "loop_state";

/// The files a run folder owns (see the module docs).
const CONFIG: &str = "config.json";
const CHECKPOINT: &str = "checkpoint.safetensors";
const BEST_WEIGHTS: &str = "model.safetensors";
const LOG: &str = "log.csv";
/// Every file of a run, in the order `--restart` removes them (the config last: until it goes, the folder still
/// holds a run).
const OWN_FILES: [&str; 4] = [CHECKPOINT, BEST_WEIGHTS, LOG, CONFIG];
/// The training curves both trainers draw into the folder after each epoch (atomically, so a kill mid-write leaves
/// its temporary file too); `--restart` leaves the picture, the next epoch redraws it.
pub const CURVES: &str = "curves.png";

/// Why a run folder could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A JSON file (or the checkpoint's loop state) does not parse as what the run expects.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message, with the field path where it failed.
        message: String,
    },
    /// The checkpoint or best-weights file is bad (see [`CheckpointError`]).
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The log is bad.
    #[error(transparent)]
    Log(#[from] CsvLogError),
    /// The caller's end-of-epoch callback failed (e.g. drawing the curves).
    #[error("after epoch {epoch}: {message}")]
    Callback {
        /// The epoch just finished (1-based).
        epoch: usize,
        /// The callback's error.
        message: String,
    },
    /// The folder cannot be used as asked: a new run in a started folder, a resume of nothing or of an older
    /// layout, a config of a newer toolkit.
    #[error("run folder {dir}: {reason}")]
    Layout {
        /// The folder.
        dir: PathBuf,
        /// Why, and what to do instead.
        reason: String,
    },
    /// The checkpoint's parts do not fit the model or the optimizer.
    #[error("{path}: {message}")]
    Mismatch {
        /// The checkpoint file.
        path: PathBuf,
        /// What does not fit.
        message: String,
    },
}

type Result<T> = std::result::Result<T, RunDirError>;

/// Appends `path: stored X, asked Y` to `out` for every leaf where `a` (stored) and `b` (asked) differ.
fn json_differences(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                let sub = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                json_differences(
                    &sub,
                    x.get(k).unwrap_or(&Value::Null),
                    y.get(k).unwrap_or(&Value::Null),
                    out,
                );
            }
        }
        _ if a != b => {
            let short = |v: &Value| {
                let t = v.to_string();
                if t.chars().count() > 60 {
                    format!("{}…", t.chars().take(60).collect::<String>())
                } else {
                    t
                }
            };
            out.push(format!("`{path}`: stored {}, asked {}", short(a), short(b)));
        }
        _ => {}
    }
}

/// A training run's folder (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The run folder at `root` (nothing is created until something is written).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunDir { root: root.into() }
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// A file of the run.
    pub fn file(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// `config.json`.
    pub fn config_path(&self) -> PathBuf {
        self.file(CONFIG)
    }

    /// `checkpoint.safetensors`.
    pub fn checkpoint_path(&self) -> PathBuf {
        self.file(CHECKPOINT)
    }

    /// `model.safetensors`, the best epoch's weights.
    pub fn best_weights_path(&self) -> PathBuf {
        self.file(BEST_WEIGHTS)
    }

    /// Whether the run has been started (its config exists).
    pub fn has_config(&self) -> bool {
        self.config_path().exists()
    }

    /// Refuses to start a new run here when the folder already holds one (its `config.json` exists).
    pub fn check_new(&self) -> Result<()> {
        if self.has_config() {
            return Err(self.layout("already holds a run (config.json): resume it (--resume) or choose another folder"));
        }
        Ok(())
    }

    /// The schema version of `config.json`, read before anything else in it: a version newer than
    /// [`RUN_SCHEMA_VERSION`] is refused; when `resuming`, so are a missing config and an older layout (its
    /// checkpoints are not where [`RunDir::load_checkpoint`] looks, so a resume would silently start over).
    pub fn check_schema(&self, resuming: bool) -> Result<u32> {
        #[derive(serde::Deserialize)]
        struct Version {
            #[serde(default = "schema_v1")]
            schema_version: u32,
        }
        if !self.has_config() {
            return Err(self.layout("holds no config.json: there is no run to resume"));
        }
        let v: Version = self.read_config()?;
        if v.schema_version > RUN_SCHEMA_VERSION {
            return Err(self.layout(&format!(
                "config.json has schema {}, newer than this build's {RUN_SCHEMA_VERSION}: update the toolkit",
                v.schema_version
            )));
        }
        if resuming && v.schema_version < RUN_SCHEMA_VERSION {
            return Err(self.layout(&format!(
                "a run of schema {} (an earlier toolkit, checkpoints in another layout) cannot be resumed: start \
                 a new run in another folder",
                v.schema_version
            )));
        }
        Ok(v.schema_version)
    }

    /// Refuses a resume whose command asks for another run than the one stored: `asked` is the config the
    /// command would have written for a new run (with the fields that may change on resume, such as the epoch
    /// budget, set as stored). The error names every differing field with both values.
    pub fn check_resumed_config<C: Serialize>(&self, stored: &C, asked: &C) -> Result<()> {
        let json = |c: &C| {
            serde_json::to_value(c).map_err(|e| RunDirError::Json {
                path: self.config_path(),
                message: e.to_string(),
            })
        };
        let mut differences = Vec::new();
        json_differences("", &json(stored)?, &json(asked)?, &mut differences);
        if differences.is_empty() {
            return Ok(());
        }
        Err(self.layout(&format!(
            "was started with other settings than this command asks for ({}): resume with the flags it was \
             started with, pass --restart to start it over, or choose another folder",
            differences.join("; ")
        )))
    }

    /// Removes the run's own files (config, checkpoint, best weights, log) so that a new run can start here;
    /// other files in the folder are left alone. A folder without a run is left as it is.
    pub fn restart(&self) -> Result<()> {
        for path in OWN_FILES.map(|name| self.file(name)) {
            match std::fs::remove_file(&path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(RunDirError::Io { path, source: e }),
                _ => {}
            }
        }
        Ok(())
    }

    /// Removes the temporary files that a killed write of the run's own files left behind (`<file>.tmp<pid>`
    /// beside `config.json`, the checkpoint, the best weights, the log and [`CURVES`]; a kill cannot clean up
    /// after itself).
    /// Called by the epoch loop when it starts, so a resumed run leaves a clean folder.
    pub fn remove_stale_temporaries(&self) -> Result<()> {
        let entries = match std::fs::read_dir(&self.root) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            entries => entries.map_err(|source| RunDirError::Io {
                path: self.root.clone(),
                source,
            })?,
        };
        for entry in entries {
            let entry = entry.map_err(|source| RunDirError::Io {
                path: self.root.clone(),
                source,
            })?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let stale = OWN_FILES.iter().chain(&[CURVES]).any(|f| {
                name.strip_prefix(f)
                    .and_then(|rest| rest.strip_prefix(".tmp"))
                    .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
            });
            if stale {
                let path = entry.path();
                std::fs::remove_file(&path).map_err(|source| RunDirError::Io { path, source })?;
            }
        }
        Ok(())
    }

    fn layout(&self, reason: &str) -> RunDirError {
        RunDirError::Layout {
            dir: self.root.clone(),
            reason: reason.to_string(),
        }
    }

    /// Writes `value` as pretty JSON to `name` in the folder, atomically.
    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<PathBuf> {
        let path = self.file(name);
        let mut text = serde_json::to_string_pretty(value).map_err(|e| RunDirError::Json {
            path: path.clone(),
            message: e.to_string(),
        })?;
        text.push('\n');
        write_atomic(&path, text.as_bytes()).map_err(|(path, source)| RunDirError::Io { path, source })?;
        Ok(path)
    }

    /// Reads `name` from the folder as `T`; a parse failure names the file and the field path.
    pub fn read_json<T: DeserializeOwned>(&self, name: &str) -> Result<T> {
        read_json_file(&self.file(name))
    }

    /// Writes the run's config (`config.json`).
    pub fn write_config<C: Serialize>(&self, config: &C) -> Result<PathBuf> {
        self.write_json(CONFIG, config)
    }

    /// Reads the run's config.
    pub fn read_config<C: DeserializeOwned>(&self) -> Result<C> {
        self.read_json(CONFIG)
    }

    /// Saves the epoch just finished: `model`'s variables, `optimizer`'s state and the loop `state`, as one
    /// atomically written file.
    pub fn save_checkpoint<S: Serialize>(&self, model: &VarMap, optimizer: &dyn Optimizer, state: &S) -> Result<()> {
        let path = self.checkpoint_path();
        let candle = |source| CheckpointError::Candle {
            path: path.clone(),
            source,
        };
        let mut tensors: Vec<(String, candle_core::Tensor)> = checkpoint::varmap_tensors(model)
            .into_iter()
            .map(|(n, t)| (format!("model/{n}"), t))
            .collect();
        for (n, t) in optimizer.state_tensors().map_err(candle)? {
            tensors.push((format!("optimizer/{n}"), t));
        }
        let json = serde_json::to_string(state).map_err(|e| RunDirError::Json {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let meta = HashMap::from([(STATE_KEY.to_string(), json)]);
        checkpoint::save_tensors_with_metadata(&tensors, Some(meta), &path)?;
        Ok(())
    }

    /// Restores the last checkpoint into `model` and `optimizer` and returns its loop state; `None` when the run
    /// has none yet (interrupted before its first epoch ended). Everything is checked before anything changes:
    /// missing, extra, mis-shaped or non-finite tensors, and a loop state that does not parse, are errors naming
    /// the file.
    pub fn load_checkpoint<S: DeserializeOwned>(
        &self,
        model: &VarMap,
        optimizer: &mut dyn Optimizer,
    ) -> Result<Option<S>> {
        let path = self.checkpoint_path();
        if !path.exists() {
            return Ok(None);
        }
        let (tensors, meta) = checkpoint::load_tensors_with_metadata(&path, &Device::Cpu)?;
        let state_json = meta.get(STATE_KEY).ok_or_else(|| RunDirError::Mismatch {
            path: path.clone(),
            message: format!("no `{STATE_KEY}` in the header: not a checkpoint of a run folder"),
        })?;
        let state: S = parse_json(state_json, &path)?;
        let (mut weights, mut opt) = (HashMap::new(), HashMap::new());
        for (name, t) in tensors {
            if let Some(n) = name.strip_prefix("model/") {
                weights.insert(n.to_string(), t);
            } else if let Some(n) = name.strip_prefix("optimizer/") {
                opt.insert(n.to_string(), t);
            } else {
                return Err(RunDirError::Mismatch {
                    path,
                    message: format!("tensor `{name}` belongs to neither model/ nor optimizer/"),
                });
            }
        }
        // The model first: its checks cover every variable before anything is set.
        checkpoint::set_varmap(model, &path, weights)?;
        optimizer.load_state(&opt).map_err(|e| RunDirError::Mismatch {
            path: path.clone(),
            message: format!("optimizer state: {e}"),
        })?;
        Ok(Some(state))
    }

    /// Saves `model` as the run's best weights, recording `config`.
    pub fn save_best<C: Serialize>(&self, model: &VarMap, config: &C) -> Result<()> {
        checkpoint::save_varmap_with_config(model, config, &self.best_weights_path())?;
        Ok(())
    }

    /// The run's `log.csv` with these columns: the rows of the first `epochs_done` epochs of the existing file
    /// (an epoch logged after the last checkpoint is run again), or an empty log when `epochs_done` is 0.
    pub fn log(&self, header: &[&str], epochs_done: usize) -> Result<CsvLog> {
        let path = self.file(LOG);
        if epochs_done == 0 {
            return Ok(CsvLog::new(&path, header));
        }
        let mut log = CsvLog::load(&path, header)?;
        log.truncate(epochs_done)?;
        Ok(log)
    }
}

/// Reads a JSON file as `T`; a parse failure names the file and the field path (`train.batch_size: ...`).
pub fn read_json_file<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| RunDirError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_json(&text, path)
}

fn parse_json<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| RunDirError::Json {
        path: path.to_path_buf(),
        message: if e.path().to_string() == "." {
            e.inner().to_string()
        } else {
            format!("{}: {}", e.path(), e.inner())
        },
    })
}
