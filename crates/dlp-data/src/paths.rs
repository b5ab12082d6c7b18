//! The five files of a scene, named from a prefix such as `data/DJI_0012`.

use std::path::{Path, PathBuf};

/// Paths of one scene's five DLP files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScenePaths {
    /// `{prefix}_scene.json`.
    pub scene: PathBuf,
    /// `{prefix}_frames.json`.
    pub frames: PathBuf,
    /// `{prefix}_agents.json`.
    pub agents: PathBuf,
    /// `{prefix}_instances.json`.
    pub instances: PathBuf,
    /// `{prefix}_obstacles.json`.
    pub obstacles: PathBuf,
}

impl ScenePaths {
    /// The files of `prefix` (e.g. `data/DJI_0012` → `data/DJI_0012_scene.json`, ...), as `Dataset.load` reads them.
    pub fn from_prefix(prefix: impl AsRef<Path>) -> Self {
        let p = prefix.as_ref().as_os_str();
        let with = |suffix: &str| {
            let mut s = p.to_os_string();
            s.push(suffix);
            PathBuf::from(s)
        };
        ScenePaths {
            scene: with("_scene.json"),
            frames: with("_frames.json"),
            agents: with("_agents.json"),
            instances: with("_instances.json"),
            obstacles: with("_obstacles.json"),
        }
    }

    /// The five paths, in the order scene, frames, agents, instances, obstacles.
    pub fn all(&self) -> [&Path; 5] {
        [
            &self.scene,
            &self.frames,
            &self.agents,
            &self.instances,
            &self.obstacles,
        ]
    }
}
