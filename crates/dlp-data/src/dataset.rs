//! A set of loaded scenes, as the toolkit's `Dataset`, and the one folder loader every pipeline uses
//! ([`Dataset::load_dir`], [`Dataset::load_named`]).

use std::collections::HashMap;
use std::path::Path;

use rayon::prelude::*;

use crate::cache::{read_cache, write_cache, CacheOutcome, CachePolicy};
use crate::paths::{check_named, scene_names, ScenePaths};
use crate::scene::{Scene, SceneParts};
use crate::token::{AgentToken, FrameToken, InstanceToken, ObstacleToken, SceneToken};
use crate::types::{Agent, Frame, Instance, Obstacle};
use crate::{Error, Result};

/// How to load a scene.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Where to keep the binary cache.
    pub cache: CachePolicy,
    /// Refuse instance links to missing instances instead of tolerating them: the first one (see
    /// [`Scene::dangling`]) becomes [`Error::DanglingToken`] naming the instances file, the instance, the field
    /// (`next` or `prev`) and the missing target. Off by default, since the official data may have such links
    /// (a track with a gap); with a cache, a scene refused this way is not cached.
    pub strict_links: bool,
}

/// What a load did.
#[derive(Debug, Clone)]
pub struct LoadReport {
    /// The loaded scene.
    pub scene: SceneToken,
    /// What happened to the cache.
    pub cache: CacheOutcome,
    /// Instance links pointing to missing instances (tolerated; [`Scene::dangling`]), each printable as a line
    /// naming the file, the instance, the field and the target.
    pub dangling: Vec<crate::scene::DanglingLink>,
}

/// Scenes in load order, keyed by token. Loading a scene whose token is already present with [`Dataset::load`],
/// [`Dataset::load_with`] or [`Dataset::insert`] replaces it in place (the toolkit's `dict.update`); the folder
/// loaders [`Dataset::load_dir`] and [`Dataset::load_named`] refuse such a pair instead
/// ([`Error::DuplicateScene`]).
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    scenes: Vec<Scene>,
}

impl Dataset {
    /// An empty dataset.
    pub fn new() -> Self {
        Self::default()
    }

    /// `Dataset.load(prefix)`: reads the five JSON files of `prefix`, without a cache.
    pub fn load(&mut self, prefix: impl AsRef<Path>) -> Result<SceneToken> {
        self.load_with(prefix, &LoadOptions::default()).map(|r| r.scene)
    }

    /// Loads `prefix` with `options` (e.g. through the binary cache).
    pub fn load_with(&mut self, prefix: impl AsRef<Path>, options: &LoadOptions) -> Result<LoadReport> {
        let (scene, cache) = load_scene(prefix.as_ref(), options)?;
        let report = LoadReport {
            scene: scene.token(),
            cache,
            dangling: scene.dangling().to_vec(),
        };
        self.insert(scene);
        Ok(report)
    }

    /// Loads every scene of `dir` ([`scene_names`]: each `NAME` with a `NAME_scene.json`, sorted by name), in
    /// parallel, each through [`load_scene`] with `options` (so [`LoadOptions::cache`] applies). The dataset holds
    /// them in name order; [`Scene::name`] gives each one's `NAME`.
    ///
    /// ```
    /// # fn main() -> dlp_data::Result<()> {
    /// let dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes"));
    /// let ds = dlp_data::Dataset::load_dir(dir, &dlp_data::LoadOptions::default())?;
    /// let names: Vec<&str> = ds.scenes().iter().map(|s| s.name()).collect();
    /// assert_eq!(names, ["FIX_0001", "FIX_0002"]);
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    ///
    /// Those of [`scene_names`] ([`Error::NoScenes`], [`Error::IncompleteScene`], [`Error::Io`] naming `dir`);
    /// those of [`load_scene`], which name the failing file (`{dir}/{NAME}_frames.json`, ...) and so the scene,
    /// for the first failing scene in name order; [`Error::DuplicateScene`] naming both prefixes if two scenes have
    /// the same scene token.
    pub fn load_dir(dir: &Path, options: &LoadOptions) -> Result<Dataset> {
        let names = scene_names(dir)?;
        load_all(dir, &names, options, &|_| {})
    }

    /// Loads the scenes `names` of `dir` (each `NAME` the prefix `dir/NAME`), in parallel, each through
    /// [`load_scene`] with `options`, keeping the order of `names`. An empty `names` gives an empty dataset. Only the
    /// named scenes are checked, so other, incomplete scenes of `dir` do not matter.
    ///
    /// # Errors
    ///
    /// [`Error::UnknownScene`] naming the first name (in the order given) with no `NAME_scene.json` in `dir` (or
    /// that is not a plain file name); [`Error::IncompleteScene`] if a named scene lacks one of its other files;
    /// those of [`load_scene`] for the first failing scene in the order given; [`Error::DuplicateScene`] naming both
    /// prefixes if two of the scenes have the same scene token (as when a name is given twice).
    pub fn load_named(dir: &Path, names: &[String], options: &LoadOptions) -> Result<Dataset> {
        Dataset::load_named_observed(dir, names, options, &|_| {})
    }

    /// [`Dataset::load_named`], calling `on_loaded` with each scene as soon as it is loaded (from the loading
    /// threads, in any order): how a caller shows progress over a folder of large scenes and says what was
    /// tolerated in each ([`Scene::dangling_summary`]).
    pub fn load_named_observed(
        dir: &Path,
        names: &[String],
        options: &LoadOptions,
        on_loaded: &(dyn Fn(&Scene) + Sync),
    ) -> Result<Dataset> {
        for name in names {
            check_named(dir, name)?;
        }
        load_all(dir, names, options, on_loaded)
    }

    /// Adds a scene (replacing one with the same token in place).
    pub fn insert(&mut self, scene: Scene) {
        match self.scenes.iter_mut().find(|s| s.token() == scene.token()) {
            Some(slot) => *slot = scene,
            None => self.scenes.push(scene),
        }
    }

    /// `list_scenes`: scene tokens in load order.
    pub fn list_scenes(&self) -> Vec<SceneToken> {
        self.scenes.iter().map(Scene::token).collect()
    }

    /// The scenes in load order.
    pub fn into_scenes(self) -> Vec<Scene> {
        self.scenes
    }

    /// The scenes, in load order.
    pub fn scenes(&self) -> &[Scene] {
        &self.scenes
    }

    /// The scene with this token.
    pub fn scene(&self, token: SceneToken) -> Result<&Scene> {
        self.scenes
            .iter()
            .find(|s| s.token() == token)
            .ok_or_else(|| Error::UnknownToken {
                kind: "scene",
                token: token.to_string(),
            })
    }

    fn find<'a, T>(&'a self, kind: &'static str, token: String, f: impl Fn(&'a Scene) -> Option<T>) -> Result<T> {
        self.scenes
            .iter()
            .find_map(f)
            .ok_or(Error::UnknownToken { kind, token })
    }

    /// The scene holding a frame, and the frame.
    pub fn frame(&self, token: FrameToken) -> Result<(&Scene, &Frame)> {
        self.find("frame", token.to_string(), |s| s.frame(token).ok().map(|f| (s, f)))
    }

    /// The scene holding an agent, and the agent.
    pub fn agent(&self, token: AgentToken) -> Result<(&Scene, &Agent)> {
        self.find("agent", token.to_string(), |s| s.agent(token).ok().map(|a| (s, a)))
    }

    /// The scene holding an instance, and the instance.
    pub fn instance(&self, token: InstanceToken) -> Result<(&Scene, &Instance)> {
        self.find("instance", token.to_string(), |s| {
            s.instance(token).ok().map(|i| (s, i))
        })
    }

    /// The scene holding an obstacle, and the obstacle.
    pub fn obstacle(&self, token: ObstacleToken) -> Result<(&Scene, &Obstacle)> {
        self.find("obstacle", token.to_string(), |s| {
            s.obstacle(token).ok().map(|o| (s, o))
        })
    }
}

/// Loads `dir/NAME` for every name, in parallel, in the order of `names`; the first error in that order wins, and
/// two scenes with one token are an error rather than a replacement.
fn load_all(
    dir: &Path,
    names: &[String],
    options: &LoadOptions,
    on_loaded: &(dyn Fn(&Scene) + Sync),
) -> Result<Dataset> {
    let loaded: Vec<Result<Scene>> = names
        .par_iter()
        .map(|name| {
            let scene = load_scene(&dir.join(name), options).map(|(scene, _)| scene);
            if let Ok(s) = &scene {
                on_loaded(s);
            }
            scene
        })
        .collect();
    let scenes = loaded.into_iter().collect::<Result<Vec<Scene>>>()?;
    let mut seen: HashMap<SceneToken, usize> = HashMap::with_capacity(scenes.len());
    for (i, scene) in scenes.iter().enumerate() {
        if let Some(&first) = seen.get(&scene.token()) {
            return Err(Error::DuplicateScene {
                token: scene.token().to_string(),
                first: dir.join(&names[first]),
                second: dir.join(&names[i]),
            });
        }
        seen.insert(scene.token(), i);
    }
    Ok(Dataset { scenes })
}

/// Loads one scene, through the cache when `options` asks for one, refusing dangling instance links when
/// [`LoadOptions::strict_links`] says so.
pub fn load_scene(prefix: &Path, options: &LoadOptions) -> Result<(Scene, CacheOutcome)> {
    let strict = |scene: Scene| match scene.dangling().first() {
        Some(link) if options.strict_links => Err(link.to_error()),
        _ => Ok(scene),
    };
    let paths = ScenePaths::from_prefix(prefix);
    let Some(cache_path) = options.cache.cache_path(prefix) else {
        let parts = SceneParts::read_json(&paths)?;
        return Ok((strict(Scene::from_parts(parts, paths)?)?, CacheOutcome::Off));
    };
    let stale = match read_cache(&cache_path, &paths) {
        Ok(scene) => return Ok((strict(scene)?, CacheOutcome::Hit)),
        Err(reason) => reason,
    };
    let scene = strict(Scene::from_parts(SceneParts::read_json(&paths)?, paths.clone())?)?;
    let outcome = match write_cache(&cache_path, &paths, &scene) {
        Ok(()) => CacheOutcome::Rebuilt(stale),
        Err(e) => CacheOutcome::WriteFailed(e.to_string()),
    };
    Ok((scene, outcome))
}
