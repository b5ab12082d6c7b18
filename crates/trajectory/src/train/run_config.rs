//! What a trajectory training run is made of: `config.json` of its run folder ([`TrajectoryRunConfig`]), with
//! its schema version, and the checks a new run and a resumed one go through before anything is written.

use std::path::PathBuf;

use dlp_data::split::{SceneSplit, SplitConfig};
use serde::{Deserialize, Serialize};
use training::run_dir::RunDir;

use super::settings::TrainSettings;
use crate::config::TrajectoryConfig;
use crate::error::{Error, Result};
use crate::sample::SampleConfig;

use training::run_dir::schema_v1;
/// The schema version new runs write ([`training::run_dir::RUN_SCHEMA_VERSION`]). Version 1 (files without the
/// field): `checkpoint/` with three files and model configs with `image_*` fields; version 2: one-file
/// checkpoints, the whole raster config in the model config, the preset recorded.
pub use training::run_dir::RUN_SCHEMA_VERSION;

/// Everything a run was made with (`config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryRunConfig {
    /// The schema of this file (absent: 1; see [`RUN_SCHEMA_VERSION`]).
    #[serde(default = "schema_v1")]
    pub schema_version: u32,
    /// The preset the model config came from (informative; absent before schema 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// The model.
    pub model: TrajectoryConfig,
    /// Which samples.
    pub samples: SampleConfig,
    /// Optimisation.
    pub train: TrainSettings,
    /// Cap on training samples (a seeded subset); validation is capped at a quarter of it.
    pub max_samples: Option<usize>,
    /// The data folder.
    pub data: PathBuf,
    /// How the scenes were split (absent in runs made before the shared split existed).
    #[serde(default)]
    pub split_config: Option<SplitConfig>,
    /// The scene split.
    pub split: SceneSplit,
    /// Where an explicit split came from (`--split`; `None`: `split_config` split the folder's scenes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_source: Option<dlp_data::split_manifest::SplitSource>,
    /// The lot file the scenes are of (`None`: the bundled DLP lot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lot: Option<std::path::PathBuf>,
}

impl TrajectoryRunConfig {
    /// A new run of `model` (from preset `preset`) on the scenes `names` of the folder `data`, split by
    /// `split_config`; samples as [`SampleConfig::default`] in the sensing window of the model's images, every
    /// training sample (set [`TrajectoryRunConfig::max_samples`] to cap them).
    pub fn new(
        preset: &str,
        model: TrajectoryConfig,
        train: TrainSettings,
        data: PathBuf,
        names: &[String],
        split_config: SplitConfig,
    ) -> Self {
        TrajectoryRunConfig {
            schema_version: RUN_SCHEMA_VERSION,
            preset: Some(preset.to_owned()),
            samples: SampleConfig {
                sensing_limit_m: model.raster.sensing_limit_m(),
                ..SampleConfig::default()
            },
            model,
            train,
            max_samples: None,
            data,
            split: SceneSplit::new(names, &split_config),
            split_config: Some(split_config),
            split_source: None,
            lot: None,
        }
    }

    /// Checks every part: a schema this build reads, the model, samples and training settings, a positive cap,
    /// and at least one training and one validation scene.
    pub fn validate(&self) -> Result<()> {
        if self.schema_version > RUN_SCHEMA_VERSION {
            return Err(Error::SchemaVersion {
                found: self.schema_version,
                supported: RUN_SCHEMA_VERSION,
            });
        }
        self.model.validate()?;
        self.samples.validate()?;
        self.train.validate()?;
        if self.max_samples == Some(0) {
            return Err(Error::InvalidConfig {
                field: "max_samples",
                reason: "a cap of 0 samples".into(),
            });
        }
        for (what, names) in [("training", &self.split.train), ("validation", &self.split.val)] {
            if names.is_empty() {
                return Err(Error::InvalidConfig {
                    field: "split",
                    reason: format!(
                        "no {what} scene ({} train, {} validation, {} test)",
                        self.split.train.len(),
                        self.split.val.len(),
                        self.split.test.len()
                    ),
                });
            }
        }
        Ok(())
    }

    /// Refuses to start a new run in `run` when it already holds one (its `config.json` exists).
    pub fn check_new(run: &RunDir) -> Result<()> {
        Ok(run.check_new()?)
    }

    /// Reads the `config.json` of `run`: its schema version first (a newer one is refused naming the folder,
    /// whatever else the file holds: [`RunDir::check_schema`]), then the whole config (a parse error names the file and
    /// the field). Not validated.
    pub fn read(run: &RunDir) -> Result<TrajectoryRunConfig> {
        if run.has_config() {
            run.check_schema(false)?;
        }
        Ok(run.read_config()?)
    }

    /// The config of the run in `run`, to resume it for `max_epochs` epochs in all: read
    /// ([`TrajectoryRunConfig::read`]), refused when written by an earlier toolkit (its checkpoints are in
    /// another layout), and validated (an error names `config.json`).
    pub fn resume(run: &RunDir, max_epochs: usize) -> Result<TrajectoryRunConfig> {
        run.check_schema(true)?;
        let mut cfg = TrajectoryRunConfig::read(run)?;
        cfg.train.max_epochs = max_epochs;
        cfg.validate().map_err(|e| Error::InFile {
            path: run.config_path(),
            source: Box::new(e),
        })?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        (1..=5).map(|i| format!("S{i}")).collect()
    }

    fn config() -> TrajectoryRunConfig {
        let split = SplitConfig {
            val_fraction: 0.2,
            test_fraction: 0.2,
            seed: 1,
        };
        TrajectoryRunConfig::new(
            "tiny",
            TrajectoryConfig::tiny(),
            TrainSettings::default(),
            "data".into(),
            &names(),
            split,
        )
    }

    #[test]
    fn new_runs_write_the_current_schema_and_old_files_read_as_schema_1() {
        let c = config();
        c.validate().expect("valid");
        assert_eq!(c.schema_version, RUN_SCHEMA_VERSION);
        assert_eq!(c.samples.sensing_limit_m, c.model.raster.sensing_limit_m());
        let mut v = serde_json::to_value(&c).expect("json");
        assert_eq!(v["schema_version"], 2);
        let o = v.as_object_mut().expect("object");
        o.remove("schema_version");
        o.remove("preset");
        let old: TrajectoryRunConfig = serde_json::from_value(v).expect("schema 1");
        assert_eq!((old.schema_version, old.preset), (1, None));
    }

    #[test]
    fn a_newer_schema_an_empty_split_and_a_zero_cap_are_refused() {
        let newer = TrajectoryRunConfig {
            schema_version: RUN_SCHEMA_VERSION + 1,
            ..config()
        };
        assert!(matches!(
            newer.validate(),
            Err(Error::SchemaVersion { found: 3, supported: 2 })
        ));
        let mut no_val = config();
        no_val.split.test.append(&mut no_val.split.val);
        assert!(matches!(
            no_val.validate(),
            Err(Error::InvalidConfig { field: "split", .. })
        ));
        let zero = TrajectoryRunConfig {
            max_samples: Some(0),
            ..config()
        };
        assert!(matches!(
            zero.validate(),
            Err(Error::InvalidConfig {
                field: "max_samples",
                ..
            })
        ));
    }

    #[test]
    fn resume_reads_checks_and_refuses_what_it_cannot_continue() {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = RunDir::new(dir.path().join("run"));
        let e = TrajectoryRunConfig::resume(&run, 3).expect_err("nothing to resume");
        assert!(e.to_string().contains("holds no config.json"), "{e}");
        TrajectoryRunConfig::check_new(&run).expect("a fresh folder");
        let c = config();
        run.write_config(&c).expect("write");
        let e = TrajectoryRunConfig::check_new(&run).expect_err("started");
        assert!(
            e.to_string().contains("--resume") && e.to_string().contains("run"),
            "{e}"
        );
        let back = TrajectoryRunConfig::resume(&run, 7).expect("resume");
        assert_eq!(back.train.max_epochs, 7);
        // A schema-1 run (the old checkpoint layout) is not resumed.
        let mut v = serde_json::to_value(&c).expect("json");
        v.as_object_mut().expect("object").remove("schema_version");
        run.write_config(&v).expect("write");
        let e = TrajectoryRunConfig::resume(&run, 3).expect_err("schema 1");
        assert!(e.to_string().contains("schema 1"), "{e}");
        // An invalid stored config names its file and field.
        let mut bad = c.clone();
        bad.train.momentum = 2.0;
        run.write_config(&bad).expect("write");
        let e = TrajectoryRunConfig::resume(&run, 3).expect_err("invalid").to_string();
        assert!(e.contains("config.json") && e.contains("momentum"), "{e}");
        // A newer schema is refused with the typed error, even with fields this build does not know.
        let mut newer = serde_json::to_value(&c).expect("json");
        newer["schema_version"] = 9.into();
        newer["a_later_field"] = true.into();
        run.write_config(&newer).expect("write");
        let e = TrajectoryRunConfig::resume(&run, 3).expect_err("newer").to_string();
        assert!(e.contains("schema 9") && e.contains("newer"), "{e}");
    }
}
