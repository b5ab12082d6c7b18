//! One scene's graph: its records, the token indices and the validated frame chain.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::index::TokenMap;
use crate::paths::ScenePaths;
use crate::token::{AgentToken, FrameToken, InstanceToken, ObstacleToken};
use crate::types::{Agent, Frame, Instance, Obstacle, SceneRecord};
use crate::{Error, Result};

/// The records of one scene in file order, before validation. This is what the loader parses, what the binary
/// cache stores and what a simulator builds; [`Scene::from_parts`] validates it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneParts {
    /// The `_scene.json` record.
    pub record: SceneRecord,
    /// Frames in file order.
    pub frames: Vec<Frame>,
    /// Agents in file order.
    pub agents: Vec<Agent>,
    /// Instances in file order (grouped by agent, then frame).
    pub instances: Vec<Instance>,
    /// Obstacles in file order.
    pub obstacles: Vec<Obstacle>,
}

/// A validated scene: every structural link resolves, frames form one chain with strictly increasing timestamps,
/// every agent's instance chain is acyclic and consistent (`a.next = b` ⇔ `b.prev = a`).
///
/// Each `next` link joins consecutive frames of the frame chain (one instance per frame of an agent's life), and no
/// agent has two instances in one frame.
///
/// Instance `prev`/`next` links that point to a missing instance are tolerated, as the official toolkit's data may
/// have them (pointers are built as frame ± 1): the chain simply ends there, and [`Scene::dangling`] records each one
/// ([`crate::LoadOptions::strict_links`] refuses them instead).
#[derive(Debug, Clone)]
pub struct Scene {
    pub(crate) parts: SceneParts,
    pub(crate) paths: ScenePaths,
    /// [`ScenePaths::scene_name`] of `paths`, kept so that [`Scene::name`] can lend a `&str`.
    pub(crate) name: String,
    pub(crate) frame_ix: TokenMap<FrameToken>,
    pub(crate) agent_ix: TokenMap<AgentToken>,
    pub(crate) instance_ix: TokenMap<InstanceToken>,
    pub(crate) obstacle_ix: TokenMap<ObstacleToken>,
    /// Frame positions (into `parts.frames`) in chain order.
    pub(crate) chain: Vec<u32>,
    /// Chain position of every frame, by `parts.frames` position.
    pub(crate) chain_pos: Vec<u32>,
    /// The tolerated dangling instance links, in file order (`next` before `prev` within an instance).
    pub(crate) dangling: Vec<DanglingLink>,
}

/// An instance `prev` / `next` link to an instance the scene does not have: tolerated (the official data builds
/// links as frame ± 1, so a track with a gap points into it), the agent's chain simply ends (or starts) there. Its
/// [`Display`](fmt::Display) names the file, the instance, the field and the missing target:
///
/// ```text
/// data/DJI_0012_instances.json: instance 1f0c… field `next` points to missing instance 9a3e… (tolerated: the track ends here)
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DanglingLink {
    /// The instance holding the link.
    pub instance: InstanceToken,
    /// The link field: `"next"` or `"prev"`.
    pub field: &'static str,
    /// The missing instance it points to.
    pub target: InstanceToken,
    /// The instances file holding the instance.
    pub path: PathBuf,
}

impl DanglingLink {
    /// This link as the error that [`crate::LoadOptions::strict_links`] makes of it: [`Error::DanglingToken`] naming
    /// the instances file, the instance, the field and the missing target.
    pub fn to_error(&self) -> Error {
        dangling(self.instance, self.field, "instance", self.target, &self.path)
    }
}

impl fmt::Display for DanglingLink {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let end = if self.field == "prev" { "starts" } else { "ends" };
        write!(
            f,
            "{}: instance {} field `{}` points to missing instance {} (tolerated: the track {end} here)",
            self.path.display(),
            self.instance,
            self.field,
            self.target
        )
    }
}

/// The cache form of a [`DanglingLink`] (the path is the scene's instances file, known when the cache is read).
#[derive(Serialize, Deserialize)]
pub(crate) struct CachedLink {
    instance: InstanceToken,
    /// `true` for `next`, `false` for `prev`.
    next: bool,
    target: InstanceToken,
}

/// Indexes the keys of one keyed file; `field` is the key's field name (`frame_token`, ...), named in errors.
fn build_index<K: Copy + Eq + std::hash::Hash + std::fmt::Display>(
    keys: impl ExactSizeIterator<Item = K>,
    field: &'static str,
    path: &Path,
) -> Result<TokenMap<K>> {
    let mut map = TokenMap::with_capacity_and_hasher(keys.len(), Default::default());
    for (i, k) in keys.enumerate() {
        // Record counts are bounded by file size; u32 holds 4 billion records.
        let pos = u32::try_from(i).map_err(|_| Error::InvalidField {
            token: k.to_string(),
            field: format!("{field} (record count)"),
            reason: "more than 2^32 records".into(),
            path: path.to_path_buf(),
        })?;
        if map.insert(k, pos).is_some() {
            return Err(Error::DuplicateToken {
                token: k.to_string(),
                field,
                path: path.to_path_buf(),
            });
        }
    }
    Ok(map)
}

fn dangling(token: impl ToString, field: &str, target_kind: &'static str, target: impl ToString, path: &Path) -> Error {
    Error::DanglingToken {
        token: token.to_string(),
        field: field.to_owned(),
        target_kind,
        target: target.to_string(),
        path: path.to_path_buf(),
    }
}

/// What the binary cache stores: a scene that was validated when the cache was written (the checksum and format
/// version guard it), so loading it only rebuilds the token indices.
#[derive(Serialize)]
pub(crate) struct CachedSceneRef<'a> {
    parts: &'a SceneParts,
    chain: &'a [u32],
    dangling: Vec<CachedLink>,
}

/// The owned form of [`CachedSceneRef`].
#[derive(Deserialize)]
pub(crate) struct CachedScene {
    parts: SceneParts,
    chain: Vec<u32>,
    dangling: Vec<CachedLink>,
}

impl Scene {
    /// The cache form of this scene.
    pub(crate) fn cached(&self) -> CachedSceneRef<'_> {
        CachedSceneRef {
            parts: &self.parts,
            chain: &self.chain,
            dangling: self
                .dangling
                .iter()
                .map(|d| CachedLink {
                    instance: d.instance,
                    next: d.field == "next",
                    target: d.target,
                })
                .collect(),
        }
    }

    /// Rebuilds a scene from its cache form: indices only, plus a check that the chain is a permutation of the frames
    /// and that each recorded dangling link is one (the links themselves were validated before the cache was
    /// written).
    pub(crate) fn from_cached(cached: CachedScene, paths: ScenePaths) -> Result<Scene> {
        let CachedScene { parts, chain, dangling } = cached;
        let mut chain_pos = vec![u32::MAX; parts.frames.len()];
        let corrupt = || Error::FrameOrder {
            token: parts.record.first_frame.to_string(),
            reason: "cached frame chain does not match the frames".into(),
            path: paths.frames.clone(),
        };
        if chain.len() != parts.frames.len() {
            return Err(corrupt());
        }
        for (k, &p) in chain.iter().enumerate() {
            match chain_pos.get_mut(p as usize) {
                Some(slot) if *slot == u32::MAX => *slot = k as u32,
                _ => return Err(corrupt()),
            }
        }
        let instance_ix = build_index(
            parts.instances.iter().map(|i| i.token),
            "instance_token",
            &paths.instances,
        )?;
        let dangling = dangling
            .into_iter()
            .map(|c| {
                let link = DanglingLink {
                    instance: c.instance,
                    field: if c.next { "next" } else { "prev" },
                    target: c.target,
                    path: paths.instances.clone(),
                };
                match instance_ix.get(&c.instance) {
                    Some(&k) if !instance_ix.contains_key(&c.target) => {
                        let inst = &parts.instances[k as usize];
                        let held = if c.next { inst.next } else { inst.prev };
                        if held == Some(c.target) {
                            return Ok(link);
                        }
                    }
                    _ => {}
                }
                Err(Error::InvalidField {
                    token: c.instance.to_string(),
                    field: link.field.into(),
                    reason: "cached dangling link does not match the instances".into(),
                    path: paths.instances.clone(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Scene {
            frame_ix: build_index(parts.frames.iter().map(|f| f.token), "frame_token", &paths.frames)?,
            agent_ix: build_index(parts.agents.iter().map(|a| a.token), "agent_token", &paths.agents)?,
            instance_ix,
            obstacle_ix: build_index(
                parts.obstacles.iter().map(|o| o.token),
                "obstacle_token",
                &paths.obstacles,
            )?,
            parts,
            name: paths.scene_name(),
            paths,
            chain,
            chain_pos,
            dangling,
        })
    }

    /// Validates `parts`; `paths` are named in errors (use [`ScenePaths::from_prefix`] with any label for in-memory
    /// scenes).
    pub fn from_parts(parts: SceneParts, paths: ScenePaths) -> Result<Scene> {
        let frame_ix = build_index(parts.frames.iter().map(|f| f.token), "frame_token", &paths.frames)?;
        let agent_ix = build_index(parts.agents.iter().map(|a| a.token), "agent_token", &paths.agents)?;
        let instance_ix = build_index(
            parts.instances.iter().map(|i| i.token),
            "instance_token",
            &paths.instances,
        )?;
        let obstacle_ix = build_index(
            parts.obstacles.iter().map(|o| o.token),
            "obstacle_token",
            &paths.obstacles,
        )?;
        let mut scene = Scene {
            parts,
            name: paths.scene_name(),
            paths,
            frame_ix,
            agent_ix,
            instance_ix,
            obstacle_ix,
            chain: Vec::new(),
            chain_pos: Vec::new(),
            dangling: Vec::new(),
        };
        scene.check_record()?;
        scene.build_chain()?;
        scene.check_frames_and_agents()?;
        scene.check_instances()?;
        Ok(scene)
    }

    fn check_record(&self) -> Result<()> {
        let r = &self.parts.record;
        let path = &self.paths.scene;
        for (field, f) in [("first_frame", r.first_frame), ("last_frame", r.last_frame)] {
            if !self.frame_ix.contains_key(&f) {
                return Err(dangling(r.token, field, "frame", f, path));
            }
        }
        if let Some(a) = r.agents.iter().find(|a| !self.agent_ix.contains_key(a)) {
            return Err(dangling(r.token, "agents", "agent", a, path));
        }
        if let Some(o) = r.obstacles.iter().find(|o| !self.obstacle_ix.contains_key(o)) {
            return Err(dangling(r.token, "obstacles", "obstacle", o, path));
        }
        // The record lists every agent and obstacle of the scene's files.
        let omitted = |field: &str, token: String| Error::InvalidField {
            token: r.token.to_string(),
            field: field.into(),
            reason: format!("omits {token}, which the scene's files hold"),
            path: path.to_path_buf(),
        };
        let agents: std::collections::HashSet<_> = r.agents.iter().collect();
        if let Some(a) = self.parts.agents.iter().find(|a| !agents.contains(&a.token)) {
            return Err(omitted("agents", format!("agent {}", a.token)));
        }
        let obstacles: std::collections::HashSet<_> = r.obstacles.iter().collect();
        if let Some(o) = self.parts.obstacles.iter().find(|o| !obstacles.contains(&o.token)) {
            return Err(omitted("obstacles", format!("obstacle {}", o.token)));
        }
        Ok(())
    }

    fn build_chain(&mut self) -> Result<()> {
        let frames = &self.parts.frames;
        let path = &self.paths.frames;
        let order_err = |token: FrameToken, reason: String| Error::FrameOrder {
            token: token.to_string(),
            reason,
            path: path.to_path_buf(),
        };
        let mut chain = Vec::with_capacity(frames.len());
        let mut chain_pos = vec![u32::MAX; frames.len()];
        let mut cur = Some(self.parts.record.first_frame);
        let mut prev: Option<&Frame> = None;
        while let Some(tok) = cur {
            let Some(&pos) = self.frame_ix.get(&tok) else {
                let from = prev.map_or_else(|| self.parts.record.token.to_string(), |p| p.token.to_string());
                return Err(dangling(from, "next", "frame", tok, path));
            };
            let frame = &frames[pos as usize];
            if chain_pos[pos as usize] != u32::MAX {
                return Err(order_err(tok, "frame chain loops back to this frame".into()));
            }
            if frame.prev != prev.map(|p| p.token) {
                return Err(order_err(
                    tok,
                    format!(
                        "`prev` is {:?} but the chain arrives from {:?}",
                        frame.prev.map(|t| t.to_string()),
                        prev.map(|p| p.token.to_string())
                    ),
                ));
            }
            if let Some(p) = prev {
                if frame.timestamp_s <= p.timestamp_s {
                    return Err(order_err(
                        tok,
                        format!(
                            "timestamp {} s does not follow {} s of the previous frame",
                            frame.timestamp_s, p.timestamp_s
                        ),
                    ));
                }
            }
            chain_pos[pos as usize] = chain.len() as u32;
            chain.push(pos);
            prev = Some(frame);
            cur = frame.next;
        }
        if let Some(last) = prev {
            if last.token != self.parts.record.last_frame {
                return Err(order_err(
                    last.token,
                    "the chain ends here, not at the scene's last_frame".into(),
                ));
            }
        }
        if let Some(orphan) = frames.iter().zip(&chain_pos).find(|(_, &p)| p == u32::MAX) {
            return Err(order_err(
                orphan.0.token,
                "frame is not reachable from the scene's first_frame".into(),
            ));
        }
        self.chain = chain;
        self.chain_pos = chain_pos;
        Ok(())
    }

    fn check_frames_and_agents(&self) -> Result<()> {
        let scene_token = self.parts.record.token;
        let foreign = |token: String, owner: crate::token::SceneToken, path: &Path| Error::InvalidField {
            token,
            field: "scene_token".into(),
            reason: format!("belongs to scene {owner}, not {scene_token}"),
            path: path.to_path_buf(),
        };
        for f in &self.parts.frames {
            if f.scene != scene_token {
                return Err(foreign(f.token.to_string(), f.scene, &self.paths.frames));
            }
            if let Some(i) = f.instances.iter().find(|i| !self.instance_ix.contains_key(i)) {
                return Err(dangling(f.token, "instances", "instance", i, &self.paths.frames));
            }
        }
        if let Some(o) = self.parts.obstacles.iter().find(|o| o.scene != scene_token) {
            return Err(foreign(o.token.to_string(), o.scene, &self.paths.obstacles));
        }
        for a in &self.parts.agents {
            if a.scene != scene_token {
                return Err(foreign(a.token.to_string(), a.scene, &self.paths.agents));
            }
            for (field, i) in [("first_instance", a.first_instance), ("last_instance", a.last_instance)] {
                if !self.instance_ix.contains_key(&i) {
                    return Err(dangling(a.token, field, "instance", i, &self.paths.agents));
                }
            }
        }
        Ok(())
    }

    fn check_instances(&mut self) -> Result<()> {
        let path = &self.paths.instances;
        for inst in &self.parts.instances {
            if !self.agent_ix.contains_key(&inst.agent) {
                return Err(dangling(inst.token, "agent_token", "agent", inst.agent, path));
            }
            if !self.frame_ix.contains_key(&inst.frame) {
                return Err(dangling(inst.token, "frame_token", "frame", inst.frame, path));
            }
        }
        self.check_frame_listings()?;
        let chain_pos_of = |frame: &FrameToken| self.chain_pos[self.frame_ix[frame] as usize];
        let not_after = |t: InstanceToken, inst: &Instance, prev: InstanceToken| Error::InvalidField {
            token: t.to_string(),
            field: "frame_token".into(),
            reason: format!(
                "frame {} is not after the frame of the previous instance {prev} of agent {}",
                inst.frame, inst.agent
            ),
            path: path.to_path_buf(),
        };
        // Links are mutually inverse and of one agent; a link to a missing instance is recorded. That every `next`
        // joins consecutive frames (a forward step of one frame: no track gap, no loop) is checked here for every
        // link, including those of pieces past a dangling link that the walk below does not reach, but reported
        // after the walk, whose errors name the agent's own fields.
        let mut dangling = Vec::new();
        let mut misordered: Option<Error> = None;
        for inst in &self.parts.instances {
            for (field, link, back) in [("next", inst.next, true), ("prev", inst.prev, false)] {
                let Some(t) = link else { continue };
                let Some(&j) = self.instance_ix.get(&t) else {
                    dangling.push(DanglingLink {
                        instance: inst.token,
                        field,
                        target: t,
                        path: path.to_path_buf(),
                    });
                    continue;
                };
                let other = &self.parts.instances[j as usize];
                let points_back = if back { other.prev } else { other.next };
                if points_back != Some(inst.token) || other.agent != inst.agent {
                    return Err(Error::InvalidField {
                        token: inst.token.to_string(),
                        field: field.into(),
                        reason: format!("links to {t}, which does not link back or belongs to another agent"),
                        path: path.to_path_buf(),
                    });
                }
                // A `prev` link is the inverse of a `next` one (just checked): that one's frames are checked.
                if !back || misordered.is_some() {
                    continue;
                }
                let (from, to) = (chain_pos_of(&inst.frame), chain_pos_of(&other.frame));
                if to <= from {
                    misordered = Some(not_after(t, other, inst.token));
                } else if to - from > 1 {
                    let skipped = to - from - 1;
                    misordered = Some(Error::InvalidField {
                        token: inst.token.to_string(),
                        field: "next".into(),
                        reason: format!(
                            "links to instance {t} of the same agent {} frames later: the track skips {skipped} \
                             frame{} (links join consecutive frames: an agent has one instance in every frame of \
                             its life)",
                            to - from,
                            if skipped == 1 { "" } else { "s" }
                        ),
                        path: path.to_path_buf(),
                    });
                }
            }
        }
        // Walk each agent's chain: it must start at an instance without a (present) prev, be the agent's own, run
        // forward in time (one instance per frame), and end at the agent's last_instance unless a dangling link
        // (a gap in the track, tolerated) cuts it short. With links mutually inverse (checked above) and a start
        // without a prev, no instance can be reached twice, so the walk ends.
        let agent_err = |a: &crate::types::Agent, field: &str, reason: String| Error::InvalidField {
            token: a.token.to_string(),
            field: field.into(),
            reason,
            path: self.paths.agents.clone(),
        };
        for a in &self.parts.agents {
            let mut cur = Some(a.first_instance);
            let mut last: Option<(InstanceToken, u32)> = None;
            let mut cut_short = false;
            while let Some(t) = cur {
                let Some(&j) = self.instance_ix.get(&t) else {
                    cut_short = true;
                    break;
                };
                let inst = &self.parts.instances[j as usize];
                if last.is_none() && inst.prev.is_some_and(|p| self.instance_ix.contains_key(&p)) {
                    return Err(agent_err(
                        a,
                        "first_instance",
                        format!("{t} is not the start of the agent's chain (its prev is an instance)"),
                    ));
                }
                if inst.agent != a.token {
                    return Err(agent_err(
                        a,
                        "first_instance",
                        format!("the agent's chain reaches instance {t} of agent {}", inst.agent),
                    ));
                }
                let pos = chain_pos_of(&inst.frame);
                if let Some((prev, prev_pos)) = last {
                    if pos <= prev_pos {
                        return Err(not_after(t, inst, prev));
                    }
                }
                last = Some((t, pos));
                cur = inst.next;
            }
            if let (false, Some((end, _))) = (cut_short, last) {
                if end != a.last_instance {
                    return Err(agent_err(
                        a,
                        "last_instance",
                        format!("is {}, but the agent's chain ends at {end}", a.last_instance),
                    ));
                }
            }
        }
        if let Some(err) = misordered {
            return Err(err);
        }
        self.dangling = dangling;
        Ok(())
    }

    /// Each frame lists exactly the instances that say they are in it, each once, and no agent twice.
    fn check_frame_listings(&self) -> Result<()> {
        let instances = &self.parts.instances;
        let mut listed = vec![false; instances.len()];
        // (agent position, instance position) of one frame's instances.
        let mut agents_here: Vec<(u32, u32)> = Vec::new();
        for f in &self.parts.frames {
            agents_here.clear();
            for &i in &f.instances {
                let k = self.instance_ix[&i] as usize;
                let inst = &instances[k];
                let reason = if inst.frame != f.token {
                    format!("lists instance {i}, whose frame_token is {}", inst.frame)
                } else if listed[k] {
                    format!("lists instance {i} twice")
                } else {
                    listed[k] = true;
                    agents_here.push((self.agent_ix[&inst.agent], k as u32));
                    continue;
                };
                return Err(Error::InvalidField {
                    token: f.token.to_string(),
                    field: "instances".into(),
                    reason,
                    path: self.paths.frames.clone(),
                });
            }
            // Sorted by agent, then file position: of two instances of one agent, the later one is at fault.
            agents_here.sort_unstable();
            if let Some(w) = agents_here.windows(2).find(|w| w[0].0 == w[1].0) {
                let (first, second) = (&instances[w[0].1 as usize], &instances[w[1].1 as usize]);
                return Err(Error::InvalidField {
                    token: second.token.to_string(),
                    field: "frame_token".into(),
                    reason: format!(
                        "agent {} already has instance {} in frame {} (one instance per agent and frame)",
                        second.agent, first.token, f.token
                    ),
                    path: self.paths.instances.clone(),
                });
            }
        }
        if let Some(k) = listed.iter().position(|&l| !l) {
            let inst = &instances[k];
            return Err(Error::InvalidField {
                token: inst.token.to_string(),
                field: "frame_token".into(),
                reason: format!("frame {} does not list this instance", inst.frame),
                path: self.paths.instances.clone(),
            });
        }
        Ok(())
    }

    /// The parts this scene was built from, in file order.
    pub fn parts(&self) -> &SceneParts {
        &self.parts
    }

    /// Gives the records back.
    pub fn into_parts(self) -> SceneParts {
        self.parts
    }

    /// The files this scene was loaded from (or the label it was built with).
    pub fn paths(&self) -> &ScenePaths {
        &self.paths
    }

    /// The scene's name: the file name of the prefix it was loaded from (`data/DJI_0012` → `"DJI_0012"`), or of
    /// the label it was built with ([`crate::synthetic::random_walk_scene`]`("SYN_0001", …)` → `"SYN_0001"`). This is
    /// the name [`crate::paths::scene_names`] lists and [`crate::Dataset::load_named`] takes; it can differ from
    /// the record's own [`SceneRecord::filename`] (a renamed copy keeps its record). Taken from [`Scene::paths`]'s
    /// `scene` file without `_scene.json` (the whole file name if it lacks that suffix); non-UTF-8 bytes read as
    /// U+FFFD.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of instance `prev`/`next` links that point to a missing instance (tolerated, see the type docs):
    /// `self.dangling().len()`.
    pub fn dangling_links(&self) -> usize {
        self.dangling.len()
    }

    /// The instance `prev`/`next` links that point to a missing instance (tolerated, see the type docs), in
    /// instances-file order, `next` before `prev` within an instance.
    pub fn dangling(&self) -> &[DanglingLink] {
        &self.dangling
    }

    /// One line for the user when the scene has tolerated dangling links: how many, and the first (file,
    /// instance, field, missing target); `None` when it has none.
    pub fn dangling_summary(&self) -> Option<String> {
        let first = self.dangling.first()?;
        Some(format!(
            "{}: {} instance link(s) to missing instances tolerated, the first: {first}",
            self.name,
            self.dangling.len()
        ))
    }
}
