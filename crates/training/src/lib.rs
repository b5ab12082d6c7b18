//! What every training run of the workspace needs besides its model: safetensors [`checkpoint`]s that check
//! what they load, [`optim`]izers whose state saves and resumes exactly, the [`device`] a run computes on, an
//! ordered multithreaded batch [`loader`], seeded initial weights ([`init`]), the one atomic file write
//! ([`fsio`]), run folders ([`run_dir`]: `config.json`, per-epoch CSV log, checkpoints written as one unit), early
//! stopping, the shared epoch loop ([`fit`]), progress bars and the peak-[`memory`] probe.
//!
//! Together with `dlp-data`'s DLP reader and writer, this is the only library crate that touches the file
//! system; the model crates keep their training logic free of paths and call into it.
//!
//! ```
//! use candle_core::{DType, Device};
//! use candle_nn::{VarBuilder, VarMap};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let vm = VarMap::new();
//! VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu).get((2, 3), "fc.weight")?;
//! training::init::init_uniform_fan_in(&vm, 7)?;
//! let dir = tempfile::tempdir()?;
//! training::checkpoint::save_varmap(&vm, &dir.path().join("m.safetensors"))?;
//! # Ok(())
//! # }
//! ```

pub mod checkpoint;
pub mod csv_log;
pub mod device;
pub mod early_stop;
pub mod fit;
pub mod init;
pub mod loader;
pub mod machine;
pub mod memory;
pub mod named;
pub mod optim;
pub mod progress;
pub mod run_dir;
pub mod trained;
