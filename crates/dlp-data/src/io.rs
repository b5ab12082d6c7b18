//! Loading a scene from its five JSON files and saving it back.

use std::fs;
use std::path::Path;

use crate::atomic::write_atomic;
use crate::json::{raw, read, write};
use crate::paths::ScenePaths;
use crate::scene::{Scene, SceneParts};
use crate::{Error, Result};

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    fs::read(path).map_err(|e| Error::io(e, path))
}

impl SceneParts {
    /// Parses the five JSON files of `paths` (no validation of links; see [`Scene::from_parts`]).
    pub fn read_json(paths: &ScenePaths) -> Result<SceneParts> {
        let record = read::read_scene(&paths.scene, &read_bytes(&paths.scene)?)?.validate(&paths.scene)?;
        let frames = read::read_keyed(&paths.frames, &read_bytes(&paths.frames)?, |k, r: raw::RawFrame| {
            r.validate(k, &paths.frames)
        })?;
        let agents = read::read_keyed(&paths.agents, &read_bytes(&paths.agents)?, |k, r: raw::RawAgent| {
            r.validate(k, &paths.agents)
        })?;
        let instances = read::read_keyed(
            &paths.instances,
            &read_bytes(&paths.instances)?,
            |k, r: raw::RawInstance| r.validate(k, &paths.instances),
        )?;
        let obstacles = read::read_keyed(
            &paths.obstacles,
            &read_bytes(&paths.obstacles)?,
            |k, r: raw::RawObstacle| r.validate(k, &paths.obstacles),
        )?;
        Ok(SceneParts {
            record,
            frames,
            agents,
            instances,
            obstacles,
        })
    }
}

impl Scene {
    /// Loads the scene whose files start with `prefix` (`data/DJI_0012` → `data/DJI_0012_scene.json`, ...), from
    /// JSON, without any cache. See [`crate::Dataset::load_with`] for cached loading.
    pub fn load_json(prefix: impl AsRef<Path>) -> Result<Scene> {
        let paths = ScenePaths::from_prefix(prefix);
        let parts = SceneParts::read_json(&paths)?;
        Scene::from_parts(parts, paths)
    }

    /// Writes the five files of this scene under `prefix`, in the official layout (each file written atomically).
    /// Loading them again gives an identical scene.
    pub fn save_json(&self, prefix: impl AsRef<Path>) -> Result<ScenePaths> {
        let paths = ScenePaths::from_prefix(prefix);
        let p = &self.parts;
        write_atomic(&paths.scene, |w| write::write_scene_record(w, &p.record))?;
        write_atomic(&paths.frames, |w| write::write_frames(w, &p.frames))?;
        write_atomic(&paths.agents, |w| write::write_agents(w, &p.agents))?;
        write_atomic(&paths.instances, |w| write::write_instances(w, &p.instances))?;
        write_atomic(&paths.obstacles, |w| write::write_obstacles(w, &p.obstacles))?;
        Ok(paths)
    }
}
