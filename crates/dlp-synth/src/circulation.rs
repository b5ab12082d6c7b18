//! One-way circulation: which way each lane-graph edge may be driven, and directed routing on it.
//!
//! Head-on meetings are what jams a two-way lot (a vehicle swinging out to park, turning at a corner or backing
//! off faces the oncoming lane, and neither can pass). The simulator therefore makes every *through* aisle one-way
//! and keeps flows consistent: each waypoint segment of three or more points that lies on a cycle of the lane
//! graph is oriented as a whole, greedily in file order, choosing the direction that keeps every aisle reachable
//! from the gate and the gate from every aisle (routes with no U-turn at a node) with the shortest total
//! gate-to-aisle-to-gate distance; a segment that cannot be oriented without cutting a route stays two-way.
//! Dead-end spurs and the gate road (bridges of the lane graph) stay two-way, and so do the short links inside
//! junction areas (corner connectors), whose conflicts the junction reservations resolve. Nothing about the lot
//! is hard-coded: the orientation is derived from the lane graph of whatever lot is loaded.

use std::collections::BinaryHeap;

use dlp_data::lot::Frontier;
use dlp_data::Lot;
use glam::DVec2;

/// Largest turn a route may make at a node, rad: sharp corner connectors pass, U-turns do not.
const MAX_ROUTE_TURN_RAD: f64 = 2.8;

/// One aisle to keep reachable: its nodes in order and whether each end is a dead end.
#[derive(Debug, Clone)]
pub(crate) struct AisleNodes {
    pub(crate) nodes: Vec<usize>,
    pub(crate) dead_start: bool,
    pub(crate) dead_end: bool,
}

/// The drivable directions of the lane graph.
#[derive(Debug, Clone)]
pub(crate) struct Circulation {
    /// Per node, the neighbours it may be left towards, with the edge length (ascending neighbour index).
    out: Vec<Vec<(usize, f64)>>,
    /// Per node, all its lane-graph neighbours (ascending): the predecessor slot of a routing state.
    nbr: Vec<Vec<usize>>,
    pos: Vec<DVec2>,
}

/// The bridges of the lane graph (edges on no cycle), as `(min, max)` node pairs, sorted.
fn bridges(lot: &Lot) -> Vec<(usize, usize)> {
    let g = lot.lane_graph();
    let n = g.node_count();
    let mut disc = vec![usize::MAX; n];
    let mut low = vec![usize::MAX; n];
    let mut parent = vec![usize::MAX; n];
    let mut out = Vec::new();
    let mut time = 0;
    for r in 0..n {
        if disc[r] != usize::MAX {
            continue;
        }
        disc[r] = time;
        low[r] = time;
        time += 1;
        let mut stack: Vec<(usize, usize)> = vec![(r, 0)];
        while let Some(top) = stack.last_mut() {
            let (u, next) = (top.0, top.1);
            let nb = g.neighbors(u);
            if next < nb.len() {
                top.1 += 1;
                let v = nb[next].to;
                if disc[v] == usize::MAX {
                    parent[v] = u;
                    disc[v] = time;
                    low[v] = time;
                    time += 1;
                    stack.push((v, 0));
                } else if v != parent[u] {
                    low[u] = low[u].min(disc[v]);
                }
            } else {
                stack.pop();
                if let Some(&(p, _)) = stack.last() {
                    low[p] = low[p].min(low[u]);
                    if low[u] > disc[p] {
                        out.push((p.min(u), p.max(u)));
                    }
                }
            }
        }
    }
    out.sort_unstable();
    out
}

/// The links between aisles (corner connectors, gate links) as chains: maximal runs of edges that are not inside
/// a segment, through nodes of degree two that belong to no segment, in order of their first node.
fn link_chains(lot: &Lot, segments: &[Vec<usize>]) -> Vec<Vec<usize>> {
    let g = lot.lane_graph();
    let n = g.node_count();
    let mut in_segment = vec![false; n];
    let mut seg_edge: Vec<(usize, usize)> = Vec::new();
    for seg in segments {
        for &k in seg {
            if k < n {
                in_segment[k] = true;
            }
        }
        for w in seg.windows(2) {
            seg_edge.push((w[0].min(w[1]), w[0].max(w[1])));
        }
    }
    seg_edge.sort_unstable();
    let is_seg_edge = |a: usize, b: usize| seg_edge.binary_search(&(a.min(b), a.max(b))).is_ok();
    // A node a chain runs through: degree two, in no segment.
    let through = |k: usize| !in_segment[k] && g.neighbors(k).len() == 2;
    let mut used: Vec<(usize, usize)> = Vec::new();
    let mut out = Vec::new();
    for a in 0..n {
        for e in g.neighbors(a) {
            let b = e.to;
            let key = (a.min(b), a.max(b));
            if is_seg_edge(a, b) || used.contains(&key) || through(a) {
                continue;
            }
            // Walk from the end node `a` through `b` while the nodes are pass-through.
            let mut chain = vec![a, b];
            used.push(key);
            let mut prev = a;
            let mut cur = b;
            while through(cur) {
                let Some(next) = g.neighbors(cur).iter().map(|x| x.to).find(|&x| x != prev) else {
                    break;
                };
                let k2 = (cur.min(next), cur.max(next));
                if used.contains(&k2) || chain.contains(&next) {
                    break;
                }
                used.push(k2);
                chain.push(next);
                prev = cur;
                cur = next;
            }
            out.push(chain);
        }
    }
    out
}

impl Circulation {
    /// Every edge two-way.
    fn two_way_everywhere(lot: &Lot) -> Circulation {
        let g = lot.lane_graph();
        let n = g.node_count();
        let pos: Vec<DVec2> = (0..n).map(|k| g.position_m(k).unwrap_or(DVec2::ZERO)).collect();
        let mut out: Vec<Vec<(usize, f64)>> = (0..n)
            .map(|a| g.neighbors(a).iter().map(|e| (e.to, e.length_m)).collect())
            .collect();
        for o in &mut out {
            o.sort_by_key(|x| x.0);
        }
        let nbr = out.iter().map(|o| o.iter().map(|x| x.0).collect()).collect();
        Circulation { out, nbr, pos }
    }

    /// Orients the through segments of `lot` (see the module doc). `segments` are the candidate node chains (the
    /// waypoint segments of three or more points), `aisles` the aisles that must stay reachable from and to
    /// `gate`.
    pub(crate) fn new(lot: &Lot, gate: usize, segments: &[Vec<usize>], aisles: &[AisleNodes]) -> Circulation {
        let mut circ = Circulation::two_way_everywhere(lot);
        let bridges = bridges(lot);
        let is_bridge = |a: usize, b: usize| bridges.binary_search(&(a.min(b), a.max(b))).is_ok();
        if !circ.score(gate, aisles).is_finite() {
            return circ;
        }
        let chains: Vec<Vec<usize>> = segments.iter().cloned().chain(link_chains(lot, segments)).collect();
        for seg in &chains {
            let edges: Vec<(usize, usize)> = seg
                .windows(2)
                .map(|w| (w[0], w[1]))
                .filter(|&(a, b)| !is_bridge(a, b))
                .collect();
            if edges.is_empty() {
                continue;
            }
            let mut choice: Option<(f64, Circulation)> = None;
            for forward in [true, false] {
                let mut trial = circ.clone();
                for &(a, b) in &edges {
                    let (from, to) = if forward { (a, b) } else { (b, a) };
                    trial.out[to].retain(|x| x.0 != from);
                }
                let sc = trial.score(gate, aisles);
                if sc.is_finite() && choice.as_ref().is_none_or(|(c, _)| sc < *c) {
                    choice = Some((sc, trial));
                }
            }
            if let Some((_, trial)) = choice {
                circ = trial;
            }
        }
        circ
    }

    /// The total gate → aisle → gate distance over `aisles` (each by its best drivable direction), or infinity
    /// when some aisle cannot be driven from the gate and back.
    fn score(&self, gate: usize, aisles: &[AisleNodes]) -> f64 {
        let mut total = 0.0;
        for a in aisles {
            let mut best = f64::INFINITY;
            for forward in [true, false] {
                let nodes: Vec<usize> = if forward {
                    a.nodes.clone()
                } else {
                    a.nodes.iter().rev().copied().collect()
                };
                let (dead_in, dead_out) = if forward {
                    (a.dead_start, a.dead_end)
                } else {
                    (a.dead_end, a.dead_start)
                };
                if dead_in || nodes.len() < 2 || !self.allowed_path(&nodes) {
                    continue;
                }
                let (e, second) = (nodes[0], nodes[1]);
                let into = (self.pos[second] - self.pos[e]).normalize_or_zero();
                let Some((_, d_in)) = self.route_into(gate, e, None, Some(into)) else {
                    continue;
                };
                // Leaving: from the far end, or (a dead end) from the entry after turning round.
                let (x, leave_dir) = if dead_out {
                    (e, -into)
                } else {
                    let k = nodes.len();
                    (
                        nodes[k - 1],
                        (self.pos[nodes[k - 1]] - self.pos[nodes[k - 2]]).normalize_or_zero(),
                    )
                };
                let Some((_, d_out)) = self.route(x, gate, Some(leave_dir)) else {
                    continue;
                };
                best = best.min(d_in + d_out);
            }
            total += best;
        }
        total
    }

    /// True when the edge may be driven from `a` to `b`.
    pub(crate) fn allowed(&self, a: usize, b: usize) -> bool {
        self.out.get(a).is_some_and(|o| o.iter().any(|x| x.0 == b))
    }

    /// True when a vehicle may drive the node sequence in order.
    pub(crate) fn allowed_path(&self, nodes: &[usize]) -> bool {
        nodes.windows(2).all(|w| self.allowed(w[0], w[1]))
    }

    /// The shortest drivable route from `start` to `goal` (node list and length, m), entering `start` along
    /// `arrive_dir` when given; no turn sharper than [`MAX_ROUTE_TURN_RAD`] at a node. Deterministic (ties by
    /// state index). `None` when the goal cannot be reached.
    pub(crate) fn route(&self, start: usize, goal: usize, arrive_dir: Option<DVec2>) -> Option<(Vec<usize>, f64)> {
        self.route_into(start, goal, arrive_dir, None)
    }

    /// [`Circulation::route`] that also ends heading so that it can go on along `leave_dir` at the goal without
    /// a turn sharper than [`MAX_ROUTE_TURN_RAD`].
    pub(crate) fn route_into(
        &self,
        start: usize,
        goal: usize,
        arrive_dir: Option<DVec2>,
        leave_dir: Option<DVec2>,
    ) -> Option<(Vec<usize>, f64)> {
        let n = self.out.len();
        if start >= n || goal >= n {
            return None;
        }
        let turn_ok = |inc: Option<DVec2>, dir: DVec2| {
            inc.is_none_or(|inc| {
                inc == DVec2::ZERO || inc.perp_dot(dir).atan2(inc.dot(dir)).abs() <= MAX_ROUTE_TURN_RAD
            })
        };
        if start == goal && leave_dir.is_none_or(|d| turn_ok(arrive_dir, d)) {
            return Some((vec![start], 0.0));
        }
        // State: (node, index of the predecessor among its neighbours) flattened; the start has its own state.
        let deg_max = self.nbr.iter().map(Vec::len).max().unwrap_or(0) + 1;
        let idx = |node: usize, slot: usize| node * deg_max + slot;
        let total = n * deg_max;
        let mut cost = vec![f64::INFINITY; total];
        let mut came: Vec<usize> = vec![usize::MAX; total];
        let mut heap = BinaryHeap::new();
        let start_state = idx(start, deg_max - 1);
        cost[start_state] = 0.0;
        heap.push(Frontier {
            cost: 0.0,
            node: start_state,
        });
        let mut prev_of: Vec<usize> = vec![usize::MAX; total];
        while let Some(Frontier { cost: c, node: state }) = heap.pop() {
            if c > cost[state] {
                continue;
            }
            let node = state / deg_max;
            let incoming = if state == start_state {
                arrive_dir
            } else {
                let p = prev_of[state];
                Some((self.pos[node] - self.pos[p]).normalize_or_zero())
            };
            if node == goal && state != start_state && leave_dir.is_none_or(|d| turn_ok(incoming, d)) {
                let mut nodes = vec![goal];
                let mut s = state;
                while came[s] != usize::MAX {
                    s = came[s];
                    nodes.push(s / deg_max);
                }
                nodes.reverse();
                return Some((nodes, c));
            }
            for &(next, len) in &self.out[node] {
                let dir = (self.pos[next] - self.pos[node]).normalize_or_zero();
                if !turn_ok(incoming, dir) {
                    continue;
                }
                // The state of `next` is keyed by the slot `node` has among `next`'s own neighbours.
                let Some(back_slot) = self.nbr[next].iter().position(|&x| x == node) else {
                    continue;
                };
                let s2 = idx(next, back_slot);
                let c2 = c + len;
                if c2 < cost[s2] {
                    cost[s2] = c2;
                    came[s2] = state;
                    prev_of[s2] = node;
                    heap.push(Frontier { cost: c2, node: s2 });
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use dlp_data::Lot;

    use crate::layout::Layout;

    #[test]
    fn through_aisles_one_way_spurs_two_way_all_reachable() {
        let lot = Lot::dlp();
        let layout = Layout::new(&lot).expect("layout");
        let gate = layout.gate_node;
        let mut one_way = 0;
        for (k, a) in layout.aisles.iter().enumerate() {
            let (fwd, back) = (layout.aisle_drivable(k, true), layout.aisle_drivable(k, false));
            if a.dead_start || a.dead_end {
                assert!(fwd && back, "dead-end aisle {k} must stay two-way");
            } else {
                assert!(fwd != back, "through aisle {k} must be one-way ({fwd}, {back})");
                one_way += 1;
            }
            // Reachable from the gate along a drivable direction, and the gate from its far end.
            let reach = [true, false].iter().any(|&forward| {
                let nodes: Vec<usize> = if forward {
                    a.nodes.clone()
                } else {
                    a.nodes.iter().rev().copied().collect()
                };
                let dead_in = if forward { a.dead_start } else { a.dead_end };
                !dead_in
                    && layout.aisle_drivable(k, forward)
                    && layout.circ.route(gate, nodes[0], None).is_some()
                    && layout.circ.route(nodes[nodes.len() - 1], gate, None).is_some()
            });
            assert!(reach, "aisle {k} cannot be driven from the gate and back");
        }
        assert_eq!(one_way, 4, "the four west aisles run between the two columns");
        // A drivable route never takes an edge against its direction.
        let (route, len) = layout.circ.route(gate, layout.aisles[0].nodes[3], None).expect("route");
        assert!(len > 0.0 && layout.circ.allowed_path(&route));
    }
}
