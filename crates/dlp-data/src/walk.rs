//! Index-based walks along an agent's instance chain: the instances of [`Scene::agent_past`] and
//! [`Scene::agent_future`] without a vector and, in the usual file layout, without a hash lookup per step.
//!
//! DLP files (and [`crate::synthetic`]) store instances grouped by agent, then frame, so an instance's `prev` is
//! normally the record just before it and its `next` the record just after it. A walk step compares that
//! neighbour's token with the link and only falls back to the token index when it differs; the result is the same
//! in every layout (a dangling link ends the walk, as in [`Scene::prev_instance`]).

use crate::token::InstanceToken;
use crate::types::Instance;
use crate::{Error, Result, Scene};

/// An iterator along one agent's instance chain, starting with the instance itself; yields
/// `(position in Scene::instances(), instance)`. Made by [`Scene::walk_past`] and [`Scene::walk_future`].
#[derive(Debug, Clone)]
pub struct ChainWalk<'a> {
    scene: &'a Scene,
    pos: Option<usize>,
    forward: bool,
}

impl<'a> Iterator for ChainWalk<'a> {
    type Item = (usize, &'a Instance);

    #[inline]
    fn next(&mut self) -> Option<Self::Item> {
        let pos = self.pos?;
        let instances = &self.scene.parts.instances;
        let inst = &instances[pos];
        let link = if self.forward { inst.next } else { inst.prev };
        self.pos = link.and_then(|t| self.scene.neighbour_position(pos, t, self.forward));
        Some((pos, inst))
    }
}

impl std::iter::FusedIterator for ChainWalk<'_> {}

impl Scene {
    /// The position of instance `token` in [`Scene::instances`] (file order).
    pub fn instance_position(&self, token: InstanceToken) -> Option<usize> {
        self.instance_ix.get(&token).map(|&i| i as usize)
    }

    /// The position of the instance `link` points to from position `pos`: the adjacent record when its token
    /// matches, else the token index (`None` for a dangling link).
    #[inline]
    fn neighbour_position(&self, pos: usize, link: InstanceToken, forward: bool) -> Option<usize> {
        let instances = &self.parts.instances;
        let guess = if forward {
            pos.checked_add(1)
        } else {
            pos.checked_sub(1)
        };
        match guess {
            Some(g) if instances.get(g).is_some_and(|i| i.token == link) => Some(g),
            _ => self.instance_position(link),
        }
    }

    fn walk(&self, start: usize, forward: bool) -> ChainWalk<'_> {
        ChainWalk {
            scene: self,
            pos: (start < self.parts.instances.len()).then_some(start),
            forward,
        }
    }

    /// The instance `inst`, then its previous instances, newest first: `walk_past(inst).take(steps + 1)` yields the
    /// instances of [`Scene::agent_past`]`(inst, steps)` in reverse order.
    pub fn walk_past(&self, inst: InstanceToken) -> Result<ChainWalk<'_>> {
        let start = self.instance_position(inst).ok_or_else(|| unknown(inst))?;
        Ok(self.walk(start, false))
    }

    /// The instance `inst`, then its next instances: `walk_future(inst).take(steps + 1)` yields the instances of
    /// [`Scene::agent_future`]`(inst, steps)`.
    pub fn walk_future(&self, inst: InstanceToken) -> Result<ChainWalk<'_>> {
        let start = self.instance_position(inst).ok_or_else(|| unknown(inst))?;
        Ok(self.walk(start, true))
    }

    /// [`Scene::walk_past`] from a position in [`Scene::instances`] (empty when out of range).
    pub fn walk_past_from(&self, position: usize) -> ChainWalk<'_> {
        self.walk(position, false)
    }

    /// [`Scene::walk_future`] from a position in [`Scene::instances`] (empty when out of range).
    pub fn walk_future_from(&self, position: usize) -> ChainWalk<'_> {
        self.walk(position, true)
    }
}

fn unknown(token: InstanceToken) -> Error {
    Error::UnknownToken {
        kind: "instance",
        token: token.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use crate::paths::ScenePaths;
    use crate::synthetic::random_walk_scene;
    use crate::Scene;

    fn check_equal(scene: &Scene) {
        for inst in scene.instances().iter().step_by(7) {
            for steps in [0, 1, 5, 30, 1000] {
                let past: Vec<_> = scene.agent_past(inst.token, steps).expect("past");
                let mut walked: Vec<_> = scene
                    .walk_past(inst.token)
                    .expect("walk")
                    .take(steps + 1)
                    .map(|(p, i)| {
                        assert_eq!(scene.instances()[p].token, i.token);
                        i
                    })
                    .collect();
                walked.reverse();
                assert_eq!(past.len(), walked.len());
                assert!(past.iter().zip(&walked).all(|(a, b)| std::ptr::eq(*a, *b)));
                let fut: Vec<_> = scene.agent_future(inst.token, steps).expect("future");
                let walked: Vec<_> = scene
                    .walk_future(inst.token)
                    .expect("walk")
                    .take(steps + 1)
                    .map(|(_, i)| i)
                    .collect();
                assert_eq!(fut.len(), walked.len());
                assert!(fut.iter().zip(&walked).all(|(a, b)| std::ptr::eq(*a, *b)));
            }
        }
    }

    #[test]
    fn walks_equal_agent_past_and_future_in_file_order_and_shuffled() {
        let scene = random_walk_scene("WALK", 60, 12, 2, 3).expect("scene");
        check_equal(&scene);
        // Reversed and interleaved instance order: every step takes the token-index fallback.
        let mut parts = scene.parts().clone();
        parts.instances.reverse();
        let n = parts.instances.len();
        parts.instances.swap(0, n / 2);
        let shuffled = Scene::from_parts(parts, ScenePaths::from_prefix("WALK")).expect("valid");
        check_equal(&shuffled);
        assert!(scene.walk_past_from(usize::MAX).next().is_none());
        assert!(scene
            .walk_past(crate::token::InstanceToken(crate::token::Token([7; 20])))
            .is_err());
    }
}
