//! The lane graph: the waypoints as nodes, joined along each segment and between segments, with A* routing.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap, HashSet};

use glam::DVec2;

use super::check::{Check, MAX_LANE_LINKS};
use super::waypoints::{Segment, Waypoint};
use crate::Result;

/// When a lot file has no `LANE_LINKS`, each segment's first and last point is linked to the nearest point of every
/// other segment that lies within this distance, metres. 5 m joins every segment of the official DLP file into one
/// graph (the entrance lane `EXT` is 4.63 m from the curve points `EXTL`/`EXTR`).
pub const AUTO_LINK_RADIUS_M: f64 = 5.0;

/// A directed half of a two-way edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// The node at the other end.
    pub to: usize,
    /// The Euclidean length of the edge, metres.
    pub length_m: f64,
}

/// How the links between segments were made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Links {
    /// From the file's `LANE_LINKS` (each pair joins the closest pair of points of two segments).
    FromFile,
    /// The file has no `LANE_LINKS`: segment ends joined to other segments within [`AUTO_LINK_RADIUS_M`].
    Auto,
}

/// A route through the lane graph.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// Node (waypoint) indices from start to goal, both included.
    pub nodes: Vec<usize>,
    /// The nodes' positions, metres.
    pub points_m: Vec<DVec2>,
    /// The length along the waypoints (sum of edge lengths), metres. The snap distances are **not** included.
    pub length_m: f64,
    /// Distance from the query start point to the first node, metres (0 for a node-to-node route).
    pub snap_start_m: f64,
    /// Distance from the last node to the query goal point, metres (0 for a node-to-node route).
    pub snap_end_m: f64,
}

/// An undirected, weighted graph over the lot's waypoints. Node `i` is [`super::Lot::waypoints`]`[i]`; every edge
/// is stored in both directions and each node's edges are sorted by the neighbour's index.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneGraph {
    positions_m: Vec<DVec2>,
    adjacency: Vec<Vec<Edge>>,
    links: Links,
}

impl LaneGraph {
    /// The number of nodes (= waypoints).
    pub fn node_count(&self) -> usize {
        self.positions_m.len()
    }

    /// The number of undirected edges.
    pub fn edge_count(&self) -> usize {
        self.adjacency.iter().map(Vec::len).sum::<usize>() / 2
    }

    /// How the links between segments were made.
    pub fn links(&self) -> Links {
        self.links
    }

    /// The position of `node`, metres; `None` when out of range.
    pub fn position_m(&self, node: usize) -> Option<DVec2> {
        self.positions_m.get(node).copied()
    }

    /// The edges leaving `node`, sorted by neighbour index; empty when `node` is out of range.
    pub fn neighbors(&self, node: usize) -> &[Edge] {
        self.adjacency.get(node).map_or(&[], Vec::as_slice)
    }

    /// The node nearest to `p` (metres), ties going to the lower index; `None` for an empty graph or a non-finite `p`.
    pub fn nearest_node(&self, p: DVec2) -> Option<usize> {
        if !p.is_finite() {
            return None;
        }
        let mut best: Option<(usize, f64)> = None;
        for (i, q) in self.positions_m.iter().enumerate() {
            let d = q.distance_squared(p);
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((i, d));
            }
        }
        best.map(|(i, _)| i)
    }

    /// True when every node can reach every other (an empty graph is connected).
    pub fn is_connected(&self) -> bool {
        let n = self.node_count();
        if n == 0 {
            return true;
        }
        let mut seen = vec![false; n];
        let mut stack = vec![0];
        seen[0] = true;
        let mut count = 1;
        while let Some(u) = stack.pop() {
            for e in self.neighbors(u) {
                if !seen[e.to] {
                    seen[e.to] = true;
                    count += 1;
                    stack.push(e.to);
                }
            }
        }
        count == n
    }

    /// The shortest route from the node nearest `from_m` to the node nearest `to_m` (points in metres), by A* with
    /// the Euclidean distance as heuristic. `None` when the graph is empty, a point is not finite, or the goal is
    /// unreachable. The snap distances are reported in the route but not added to its length.
    pub fn route(&self, from_m: DVec2, to_m: DVec2) -> Option<Route> {
        let start = self.nearest_node(from_m)?;
        let goal = self.nearest_node(to_m)?;
        let mut route = self.route_nodes(start, goal)?;
        route.snap_start_m = from_m.distance(self.positions_m[start]);
        route.snap_end_m = to_m.distance(self.positions_m[goal]);
        Some(route)
    }

    /// The shortest route between two nodes by A* (Euclidean heuristic). Deterministic: among open nodes with equal
    /// estimated cost the lower index is expanded first, and a node's predecessor only changes on a strictly
    /// shorter path. `None` when a node is out of range or the goal is unreachable.
    pub fn route_nodes(&self, start: usize, goal: usize) -> Option<Route> {
        let n = self.node_count();
        let goal_pos = self.position_m(goal)?;
        self.position_m(start)?;
        let mut g = vec![f64::INFINITY; n];
        let mut came_from: Vec<Option<usize>> = vec![None; n];
        let mut closed = vec![false; n];
        let mut open = BinaryHeap::new();
        g[start] = 0.0;
        open.push(Frontier {
            cost: self.positions_m[start].distance(goal_pos),
            node: start,
        });
        while let Some(Frontier { node, .. }) = open.pop() {
            if closed[node] {
                continue;
            }
            if node == goal {
                return Some(self.trace(&came_from, goal));
            }
            closed[node] = true;
            for e in self.neighbors(node) {
                let tentative = g[node] + e.length_m;
                if tentative < g[e.to] {
                    g[e.to] = tentative;
                    came_from[e.to] = Some(node);
                    open.push(Frontier {
                        cost: tentative + self.positions_m[e.to].distance(goal_pos),
                        node: e.to,
                    });
                }
            }
        }
        None
    }

    fn trace(&self, came_from: &[Option<usize>], goal: usize) -> Route {
        let mut nodes = vec![goal];
        let mut cur = goal;
        while let Some(prev) = came_from[cur] {
            nodes.push(prev);
            cur = prev;
        }
        nodes.reverse();
        let points_m: Vec<DVec2> = nodes.iter().map(|&i| self.positions_m[i]).collect();
        let length_m = nodes
            .windows(2)
            .fold(0.0, |acc, w| acc + self.edge_length(w[0], w[1]).unwrap_or(f64::NAN));
        Route {
            nodes,
            points_m,
            length_m,
            snap_start_m: 0.0,
            snap_end_m: 0.0,
        }
    }

    /// The length of the edge `a`–`b`, metres; `None` when there is no such edge.
    pub fn edge_length(&self, a: usize, b: usize) -> Option<f64> {
        let edges = self.neighbors(a);
        edges.binary_search_by(|e| e.to.cmp(&b)).ok().map(|k| edges[k].length_m)
    }

    fn add_edge(&mut self, a: usize, b: usize) {
        if a == b || self.adjacency[a].iter().any(|e| e.to == b) {
            return;
        }
        let length_m = self.positions_m[a].distance(self.positions_m[b]);
        self.adjacency[a].push(Edge { to: b, length_m });
        self.adjacency[b].push(Edge { to: a, length_m });
    }
}

/// An entry of a best-first search's open set (Dijkstra, A*): `BinaryHeap<Frontier>` pops the smallest `cost`
/// first, ties going to the smallest `node` index, so searches are deterministic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frontier {
    /// The entry's priority (path cost, or cost plus heuristic), m.
    pub cost: f64,
    /// The search state (a node index, or any state numbered by the caller).
    pub node: usize,
}

impl Eq for Frontier {}

impl Ord for Frontier {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .cost
            .total_cmp(&self.cost)
            .then_with(|| other.node.cmp(&self.node))
    }
}

impl PartialOrd for Frontier {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The closest pair of points `(i, j)` with `i` in `a` and `j` in `b`; ties go to the first pair in index order.
fn closest_pair(pos: &[DVec2], a: &Segment, b: &Segment) -> Option<(usize, usize)> {
    let mut best: Option<(usize, usize, f64)> = None;
    for i in a.indices.clone() {
        for j in b.indices.clone() {
            let d = pos[i].distance_squared(pos[j]);
            if best.is_none_or(|(_, _, bd)| d < bd) {
                best = Some((i, j, d));
            }
        }
    }
    best.map(|(i, j, _)| (i, j))
}

/// Builds the graph: consecutive points of each segment, then `LANE_LINKS` when the file has them, else automatic
/// links (see [`AUTO_LINK_RADIUS_M`]). Fails when a link names an unknown segment or is not a pair of two segments,
/// or when there are more than [`MAX_LANE_LINKS`] links. A link repeated in the same order joins the same points
/// again, so its closest pair is searched once: the links cost at most one `|a|·|b|` search per ordered pair of
/// segments, `MAX_WAYPOINTS²` distances in all (see [`super::check::MAX_WAYPOINTS`]).
pub(crate) fn build(
    ck: Check<'_>,
    segments: &[Segment],
    waypoints: &[Waypoint],
    links: Option<&[Vec<String>]>,
) -> Result<LaneGraph> {
    let positions_m: Vec<DVec2> = waypoints.iter().map(|w| w.position_m).collect();
    let mut graph = LaneGraph {
        adjacency: vec![Vec::new(); positions_m.len()],
        positions_m,
        links: if links.is_some() { Links::FromFile } else { Links::Auto },
    };
    for seg in segments {
        for i in seg.indices.clone().skip(1) {
            graph.add_edge(i - 1, i);
        }
    }
    match links {
        Some(links) => {
            if links.len() > MAX_LANE_LINKS {
                return Err(ck.invalid(
                    "LANE_LINKS",
                    format!(
                        "{} links, more than the limit MAX_LANE_LINKS = {MAX_LANE_LINKS}",
                        links.len()
                    ),
                ));
            }
            let by_name: HashMap<&str, &Segment> = segments.iter().map(|s| (s.name.as_str(), s)).collect();
            let mut linked: HashSet<(usize, usize)> = HashSet::new();
            for (k, link) in links.iter().enumerate() {
                let field = format!("LANE_LINKS[{k}]");
                let [a, b] = <[&String; 2]>::try_from(link.iter().collect::<Vec<_>>()).map_err(|v| {
                    ck.invalid(
                        &field,
                        format!("expected a pair of segment names, found {} names", v.len()),
                    )
                })?;
                let find = |name: &str| {
                    by_name
                        .get(name)
                        .copied()
                        .ok_or_else(|| ck.invalid(&field, format!("unknown segment `{name}`")))
                };
                let (sa, sb) = (find(a)?, find(b)?);
                if sa.name == sb.name {
                    return Err(ck.invalid(&field, format!("links segment `{a}` to itself")));
                }
                if !linked.insert((sa.indices.start, sb.indices.start)) {
                    continue;
                }
                if let Some((i, j)) = closest_pair(&graph.positions_m, sa, sb) {
                    graph.add_edge(i, j);
                }
            }
        }
        None => auto_link(&mut graph, segments),
    }
    for edges in &mut graph.adjacency {
        edges.sort_by_key(|e| e.to);
    }
    Ok(graph)
}

fn auto_link(graph: &mut LaneGraph, segments: &[Segment]) {
    for seg in segments {
        let ends = [seg.indices.start, seg.indices.end.saturating_sub(1)];
        let ends = if ends[0] == ends[1] { &ends[..1] } else { &ends[..] };
        for &end in ends {
            let p = graph.positions_m[end];
            for other in segments.iter().filter(|o| o.name != seg.name) {
                let nearest = other.indices.clone().min_by(|&i, &j| {
                    let (di, dj) = (graph.positions_m[i].distance(p), graph.positions_m[j].distance(p));
                    di.total_cmp(&dj).then(i.cmp(&j))
                });
                if let Some(j) = nearest {
                    if graph.positions_m[j].distance(p) <= AUTO_LINK_RADIUS_M {
                        graph.add_edge(end, j);
                    }
                }
            }
        }
    }
}
