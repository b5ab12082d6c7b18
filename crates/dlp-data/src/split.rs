//! Scene-level train / validation / test splits.
//!
//! Samples of one scene never land in two parts (the authors' code split by sample, so one trajectory could be in
//! both training and validation). The split depends only on the set of scene names and the seed, not on load order:
//! scenes are ranked by SHA-1 of `"{seed}:{name}"`, the first `round(test_fraction * n)` are test, the next
//! `round(val_fraction * n)` validation, the rest training. A positive fraction gets at least one scene while at
//! least one scene is left for training.
//!
//! ```
//! use dlp_data::split::{SceneSplit, SplitConfig, SplitRole};
//! let names: Vec<String> = (1..=10).map(|i| format!("SYN_{i:04}")).collect();
//! let split = SceneSplit::new(&names, &SplitConfig { val_fraction: 0.2, test_fraction: 0.1, seed: 7 });
//! assert_eq!((split.train.len(), split.val.len(), split.test.len()), (7, 2, 1));
//! assert_eq!(split.role("SYN_0003").is_some(), true);
//! assert_eq!(split.role("OTHER"), None);
//! # let _ = SplitRole::Train;
//! ```

use std::collections::BTreeMap;
use std::path::Path;

use sha1::{Digest, Sha1};

use crate::Result;

/// Fractions and seed of a split.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplitConfig {
    /// Share of scenes for validation (early stopping).
    pub val_fraction: f64,
    /// Share of scenes held out for testing.
    pub test_fraction: f64,
    /// Seed of the ranking.
    pub seed: u64,
}

/// Which part a scene belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SplitRole {
    /// Training scenes.
    Train,
    /// Validation scenes.
    Val,
    /// Test scenes.
    Test,
}

/// Scene names by part, each sorted by name, and what identifies the scenes a run learnt from. Recorded in a run's
/// `config.json`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SceneSplit {
    /// Training scenes.
    pub train: Vec<String>,
    /// Validation scenes.
    pub val: Vec<String>,
    /// Test scenes.
    pub test: Vec<String>,
    /// The [`crate::scene_identity`] of each training and validation scene, by name ([`SceneSplit::with_identities`];
    /// empty in runs written before identities were recorded, whose scenes are recognised by name only).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub identities: BTreeMap<String, String>,
}

/// The scenes of a folder a run may be evaluated on, and those it may not, with why.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct HeldOut {
    /// Scenes the run neither trained nor validated on, in the order given.
    pub test: Vec<String>,
    /// `(scene, why)` for each scene left out.
    pub skipped: Vec<(String, String)>,
}

impl SceneSplit {
    /// Splits `names` (duplicates are counted once) by `cfg`; fractions are clamped to [0, 1].
    pub fn new(names: &[String], cfg: &SplitConfig) -> Self {
        let mut unique: Vec<&String> = names.iter().collect();
        unique.sort();
        unique.dedup();
        let mut ranked: Vec<([u8; 20], &String)> = unique
            .into_iter()
            .map(|n| (Sha1::digest(format!("{}:{n}", cfg.seed).as_bytes()).into(), n))
            .collect();
        ranked.sort();
        let n = ranked.len();
        let count = |f: f64, left: usize| -> usize {
            let f = if f.is_finite() { f.clamp(0.0, 1.0) } else { 0.0 };
            let want = (f * n as f64).round() as usize;
            let want = if f > 0.0 { want.max(1) } else { want };
            want.min(left.saturating_sub(1))
        };
        let n_test = count(cfg.test_fraction, n);
        let n_val = count(cfg.val_fraction, n - n_test);
        let part = |range: std::ops::Range<usize>| {
            let mut v: Vec<String> = ranked[range].iter().map(|(_, s)| (*s).clone()).collect();
            v.sort();
            v
        };
        let test = part(0..n_test);
        let val = part(n_test..n_test + n_val);
        let train = part(n_test + n_val..n);
        Self {
            train,
            val,
            test,
            identities: BTreeMap::new(),
        }
    }

    /// The split with the identity of each training and validation scene, read from `dir`.
    ///
    /// # Errors
    ///
    /// [`crate::Error::Io`] naming a scene file that cannot be read.
    pub fn with_identities(mut self, dir: &Path) -> Result<Self> {
        self.identities = self
            .train
            .iter()
            .chain(&self.val)
            .map(|n| Ok((n.clone(), crate::scene_identity(dir, n)?)))
            .collect::<Result<_>>()?;
        Ok(self)
    }

    /// Which of the scenes `names` of `dir` this split's run may be evaluated on. With identities recorded, a scene
    /// is left out when its content is one the run trained or validated on (whatever its name), and evaluated
    /// otherwise, even under a training scene's name; without them (an older run), by name.
    ///
    /// # Errors
    ///
    /// [`crate::Error::Io`] naming a scene file that cannot be read.
    pub fn held_out(&self, dir: &Path, names: &[String]) -> Result<HeldOut> {
        let mut out = HeldOut::default();
        if self.identities.is_empty() {
            for n in names {
                match self.role(n) {
                    Some(role @ (SplitRole::Train | SplitRole::Val)) => out.skipped.push((
                        n.clone(),
                        format!(
                            "the run {} on a scene of this name (it records no scene identities, an older run: \
                             scenes are matched by name)",
                            if role == SplitRole::Train {
                                "trained"
                            } else {
                                "validated"
                            }
                        ),
                    )),
                    _ => out.test.push(n.clone()),
                }
            }
            return Ok(out);
        }
        let learnt: BTreeMap<&String, &String> = self.identities.iter().map(|(n, id)| (id, n)).collect();
        for n in names {
            match learnt.get(&crate::scene_identity(dir, n)?) {
                Some(seen) => out.skipped.push((
                    n.clone(),
                    format!(
                        "the same scene as the run's {} scene {seen}",
                        if self.val.contains(seen) {
                            "validation"
                        } else {
                            "training"
                        }
                    ),
                )),
                None => out.test.push(n.clone()),
            }
        }
        Ok(out)
    }

    /// The part `name` belongs to, or `None` for a scene the split never saw (evaluation treats those as test).
    pub fn role(&self, name: &str) -> Option<SplitRole> {
        let has = |v: &[String]| v.binary_search_by(|s| s.as_str().cmp(name)).is_ok();
        if has(&self.train) {
            Some(SplitRole::Train)
        } else if has(&self.val) {
            Some(SplitRole::Val)
        } else if has(&self.test) {
            Some(SplitRole::Test)
        } else {
            None
        }
    }

    /// Whether `name` was neither trained nor validated on: a test scene or one the split never saw (by name alone:
    /// [`SceneSplit::held_out`] recognises scenes by content).
    pub fn is_held_out(&self, name: &str) -> bool {
        !matches!(self.role(name), Some(SplitRole::Train | SplitRole::Val))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("S{i:03}")).collect()
    }

    #[test]
    fn parts_are_disjoint_cover_and_ignore_order() {
        let cfg = SplitConfig {
            val_fraction: 0.15,
            test_fraction: 0.15,
            seed: 3,
        };
        let a = SceneSplit::new(&names(20), &cfg);
        let mut rev = names(20);
        rev.reverse();
        rev.push("S001".into());
        assert_eq!(a, SceneSplit::new(&rev, &cfg));
        assert_eq!((a.train.len(), a.val.len(), a.test.len()), (14, 3, 3));
        let mut all: Vec<String> = a.train.iter().chain(&a.val).chain(&a.test).cloned().collect();
        all.sort();
        assert_eq!(all, names(20));
        for n in &a.val {
            assert_eq!(a.role(n), Some(SplitRole::Val));
            assert!(!a.is_held_out(n));
        }
        for n in &a.test {
            assert!(a.is_held_out(n));
        }
        assert!(a.is_held_out("NEVER_SEEN"));
    }

    #[test]
    fn seed_changes_the_split_and_small_sets_keep_a_training_scene() {
        let a = SceneSplit::new(
            &names(20),
            &SplitConfig {
                val_fraction: 0.2,
                test_fraction: 0.2,
                seed: 1,
            },
        );
        let b = SceneSplit::new(
            &names(20),
            &SplitConfig {
                val_fraction: 0.2,
                test_fraction: 0.2,
                seed: 2,
            },
        );
        assert_ne!(a, b);
        let two = SceneSplit::new(
            &names(2),
            &SplitConfig {
                val_fraction: 0.5,
                test_fraction: 0.5,
                seed: 1,
            },
        );
        assert_eq!((two.train.len(), two.val.len(), two.test.len()), (1, 0, 1));
        let one = SceneSplit::new(
            &names(1),
            &SplitConfig {
                val_fraction: 0.5,
                test_fraction: 0.5,
                seed: 1,
            },
        );
        assert_eq!(one.train.len(), 1);
        let nan = SceneSplit::new(
            &names(4),
            &SplitConfig {
                val_fraction: f64::NAN,
                test_fraction: 0.0,
                seed: 1,
            },
        );
        assert_eq!(nan.train.len(), 4);
    }
}
