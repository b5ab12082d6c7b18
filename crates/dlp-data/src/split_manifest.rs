//! Explicit splits: a manifest naming the training, validation and test scenes (a JSON file, or the built-in
//! [`SplitManifest::paper`] protocol), turned into a [`SceneSplit`] of a folder's scenes. What `--split` of the
//! train and eval commands reads.
//!
//! A manifest file: `{"train": ["DJI_0012", ...], "val": ["DJI_0017"], "test": ["DJI_0021"]}`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::split::SceneSplit;
use crate::{Error, Result};

/// The largest manifest file read, bytes (a manifest names scenes; a larger file is not one).
pub const MAX_MANIFEST_BYTES: u64 = 1 << 20;

/// Scene names by part, as a user writes them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitManifest {
    /// Training scenes.
    pub train: Vec<String>,
    /// Validation scenes (early stopping).
    pub val: Vec<String>,
    /// Test scenes.
    #[serde(default)]
    pub test: Vec<String>,
}

impl SplitManifest {
    /// The paper's intent protocol on the real DLP data (ParkPredict+: trained on DJI_0012 to DJI_0017, tested on
    /// DJI_0021). Our trainers stop early on a validation scene, which the paper does not name: DJI_0017, the last
    /// of its training scenes, is the validation scene here, and DJI_0012 to DJI_0016 are trained on.
    pub fn paper() -> SplitManifest {
        SplitManifest {
            train: (12..=16).map(|i| format!("DJI_{i:04}")).collect(),
            val: vec!["DJI_0017".into()],
            test: vec!["DJI_0021".into()],
        }
    }

    /// Reads a manifest file; a malformed one is an [`Error::Json`] naming the file and the field, an unreadable or
    /// oversized one an [`Error::Io`].
    pub fn load(path: &Path) -> Result<SplitManifest> {
        let len = std::fs::metadata(path).map_err(|e| Error::io(e, path))?.len();
        if len > MAX_MANIFEST_BYTES {
            let e = std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{len} bytes, more than MAX_MANIFEST_BYTES = {MAX_MANIFEST_BYTES}: not a split manifest"),
            );
            return Err(Error::io(e, path));
        }
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(e, path))?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        serde_path_to_error::deserialize(de).map_err(|e| Error::Manifest {
            path: path.to_path_buf(),
            reason: format!("at `{}`: {}", e.path(), e.inner()),
        })
    }

    /// The split of the scenes `names` of `dir` this manifest makes. Refused, naming the scene: a scene named in two
    /// parts or twice, a scene the folder does not hold, no training or no validation scene.
    pub fn to_split(&self, source: &Path, names: &[String], dir: &Path) -> Result<SceneSplit> {
        let bad = |reason: String| Error::Manifest {
            path: source.to_path_buf(),
            reason,
        };
        let mut seen = BTreeSet::new();
        for (part, list) in [("train", &self.train), ("val", &self.val), ("test", &self.test)] {
            for n in list {
                if !seen.insert(n) {
                    return Err(bad(format!("scene {n} is named twice (in `{part}` again)")));
                }
                if !names.contains(n) {
                    return Err(bad(format!(
                        "`{part}` names scene {n}, which {} does not hold",
                        dir.display()
                    )));
                }
            }
        }
        for (part, list) in [("train", &self.train), ("val", &self.val)] {
            if list.is_empty() {
                return Err(bad(format!("`{part}` names no scene")));
            }
        }
        let sorted = |v: &[String]| {
            let mut v = v.to_vec();
            v.sort();
            v
        };
        Ok(SceneSplit {
            train: sorted(&self.train),
            val: sorted(&self.val),
            test: sorted(&self.test),
            identities: Default::default(),
        })
    }
}

/// Where a split comes from: a manifest file, or the built-in `paper` protocol.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitSource {
    /// The built-in [`SplitManifest::paper`].
    Paper,
    /// A manifest file.
    File(PathBuf),
}

impl SplitSource {
    /// `paper`, or the path of a manifest file.
    pub fn parse(s: &str) -> SplitSource {
        if s == "paper" {
            SplitSource::Paper
        } else {
            SplitSource::File(PathBuf::from(s))
        }
    }

    /// The manifest.
    pub fn manifest(&self) -> Result<SplitManifest> {
        match self {
            SplitSource::Paper => Ok(SplitManifest::paper()),
            SplitSource::File(p) => SplitManifest::load(p),
        }
    }

    /// The manifest's test scenes, each checked to be a scene of `dir` (what `--split` of the eval commands
    /// evaluates; the run's own split still leaves out any it trained or validated on).
    pub fn test_scenes(&self, dir: &Path) -> Result<Vec<String>> {
        let names = crate::scene_names(dir)?;
        let m = self.manifest()?;
        if let Some(missing) = m.test.iter().find(|n| !names.contains(n)) {
            return Err(Error::Manifest {
                path: self.path().to_path_buf(),
                reason: format!("`test` names scene {missing}, which {} does not hold", dir.display()),
            });
        }
        Ok(m.test)
    }

    /// The manifest's path (a description for the built-in split).
    fn path(&self) -> &Path {
        match self {
            SplitSource::Paper => Path::new("the built-in paper split"),
            SplitSource::File(p) => p.as_path(),
        }
    }

    /// The split of the scenes of `dir` (with the training and validation scenes' identities).
    pub fn split_of(&self, dir: &Path) -> Result<SceneSplit> {
        let names = crate::scene_names(dir)?;
        self.manifest()?
            .to_split(self.path(), &names, dir)?
            .with_identities(dir)
    }
}
