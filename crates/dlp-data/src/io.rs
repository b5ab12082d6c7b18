//! Loading a scene from its five JSON files and saving it back.

use std::fs;
use std::io::Read;
use std::path::Path;

use crate::atomic::write_atomic;
use crate::json::{raw, read, write};
use crate::paths::ScenePaths;
use crate::scene::{Scene, SceneParts};
use crate::{Error, Result};

/// Instance files larger than this are parsed as a stream rather than read whole (see [`SceneParts::read_json`]).
pub const STREAM_ABOVE_BYTES: u64 = 64 << 20;

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    fs::read(path).map_err(|e| Error::io(e, path))
}

impl SceneParts {
    /// Parses the five JSON files of `paths` (no validation of links; see [`Scene::from_parts`]).
    pub fn read_json(paths: &ScenePaths) -> Result<SceneParts> {
        Self::read_json_streaming_above(paths, STREAM_ABOVE_BYTES)
    }

    /// [`SceneParts::read_json`], streaming an instance file larger than `stream_above` bytes.
    fn read_json_streaming_above(paths: &ScenePaths, stream_above: u64) -> Result<SceneParts> {
        let record = read::read_scene(&paths.scene, &read_bytes(&paths.scene)?)?.validate(&paths.scene)?;
        let frames = read::read_keyed(&paths.frames, &read_bytes(&paths.frames)?, |k, r: raw::RawFrame| {
            r.validate(k, &paths.frames)
        })?;
        let agents = read::read_keyed(&paths.agents, &read_bytes(&paths.agents)?, |k, r: raw::RawAgent| {
            r.validate(k, &paths.agents)
        })?;
        // The instance file is most of a scene's bytes: a large one is streamed, so that its text and its records
        // are never in memory together (peak RSS about 0.6x the file instead of 1.5x; about 30% slower to parse).
        let file = fs::File::open(&paths.instances).map_err(|e| Error::io(e, &paths.instances))?;
        let len = file.metadata().map_err(|e| Error::io(e, &paths.instances))?.len();
        let validate = |k, r: raw::RawInstance| r.validate(k, &paths.instances);
        let instances = if len > stream_above {
            read::read_keyed_reader(&paths.instances, file, || read_bytes(&paths.instances), validate)?
        } else {
            let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
            (&file)
                .read_to_end(&mut bytes)
                .map_err(|e| Error::io(e, &paths.instances))?;
            read::read_keyed(&paths.instances, &bytes, validate)?
        };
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

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture() -> ScenePaths {
        ScenePaths::from_prefix(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001"))
    }

    #[test]
    fn a_streamed_instance_file_reads_as_the_whole_one_and_its_errors_name_the_field() {
        let paths = fixture();
        let whole = SceneParts::read_json_streaming_above(&paths, u64::MAX).expect("whole");
        let streamed = SceneParts::read_json_streaming_above(&paths, 0).expect("streamed");
        assert_eq!(format!("{:?}", whole.instances), format!("{:?}", streamed.instances));
        // A bad value in the streamed file is named by record and field, like the whole file's.
        let dir = tempfile::tempdir().expect("tempdir");
        let copy = ScenePaths::from_prefix(dir.path().join("FIX_0001"));
        for (from, to) in [
            (&paths.scene, &copy.scene),
            (&paths.frames, &copy.frames),
            (&paths.agents, &copy.agents),
            (&paths.obstacles, &copy.obstacles),
        ] {
            fs::copy(from, to).expect("copy");
        }
        let text = fs::read_to_string(&paths.instances).expect("read");
        fs::write(
            &copy.instances,
            text.replacen("\"heading\": ", "\"heading\": \"north\", \"x\": ", 1),
        )
        .expect("write");
        let err = SceneParts::read_json_streaming_above(&copy, 0)
            .expect_err("a string heading")
            .to_string();
        assert!(err.contains("instances.json") && err.contains("heading"), "{err}");
        fs::write(&copy.instances, &text[..text.len() / 2]).expect("truncate");
        let err = SceneParts::read_json_streaming_above(&copy, 0)
            .expect_err("truncated")
            .to_string();
        assert!(err.contains("instances.json"), "{err}");
    }
}
