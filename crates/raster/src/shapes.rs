//! What a frame puts on the picture, in world metres: box corners, tails, the spot occupants.

use std::f64::consts::PI;

use dlp_data::token::InstanceToken;
use dlp_data::types::{Frame, Size};
use dlp_data::Scene;
use glam::DVec2;

use crate::color::{color_band, Rgb};
use crate::config::RasterConfig;
use crate::error::Result;

/// A box's corners, world metres, exactly as the toolkit's `_get_corners(center, (length, width), heading)`:
/// rear-left... in the order `(+½L, −½W), (+½L, +½W), (−½L, +½W), (−½L, −½W)` rotated by the matrix
/// `[[c, s], [−s, c]]` with `c = cos(π − θ)`, `s = sin(π − θ)` computed literally (bit-compatible with numpy).
pub fn box_corners(center_m: DVec2, size: Size, heading_rad: f64) -> [DVec2; 4] {
    let (l, w) = (size.length_m, size.width_m);
    let adj = PI - heading_rad;
    let (c, s) = (adj.cos(), adj.sin());
    let offsets = [(0.5, -0.5), (0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5)];
    offsets.map(|(ox, oy)| {
        let (ox, oy) = (ox * l, oy * w);
        DVec2::new(c * ox + s * oy + center_m.x, -s * ox + c * oy + center_m.y)
    })
}

/// A filled quad with its colour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ColoredQuad {
    pub corners_m: [DVec2; 4],
    pub color: Rgb,
}

/// The dynamic content of one frame, in draw order.
#[derive(Debug, Clone, Default)]
pub(crate) struct FrameShapes {
    /// Every scene obstacle (no type filter).
    pub obstacles: Vec<[DVec2; 4]>,
    /// The agents' timelines (oldest first per agent, agents in `frame.instances` order), filtered by type.
    pub agents: Vec<ColoredQuad>,
    /// Obstacles plus the current (tail-less) boxes of the drawn agents: what occupies a spot.
    pub occupants: Vec<[DVec2; 4]>,
}

/// A disc of the world outside which shapes cannot show on (or change) one picture: a crop window's
/// circumscribed circle plus margins. A box is kept when its centre lies within `radius + half diagonal`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Region {
    /// The disc's centre, world metres.
    pub center_m: DVec2,
    /// Boxes drawn on the picture: the radius, metres.
    pub draw_radius_m: f64,
    /// Spot occupants (which decide whether a spot near the picture is free): the radius, metres.
    pub occupant_radius_m: f64,
}

impl Region {
    #[inline]
    fn keeps(center: DVec2, radius: f64, box_center: DVec2, half_diag: f64) -> bool {
        let r = radius + half_diag;
        box_center.distance_squared(center) <= r * r
    }

    /// Whether a box centred at `c` with half diagonal `hd` can show on the picture.
    #[inline]
    pub fn draws(&self, c: DVec2, hd: f64) -> bool {
        Region::keeps(self.center_m, self.draw_radius_m, c, hd)
    }

    /// Whether a box centred at `c` with half diagonal `hd` can occupy a spot that matters to the picture.
    #[inline]
    pub fn occupies(&self, c: DVec2, hd: f64) -> bool {
        Region::keeps(self.center_m, self.occupant_radius_m, c, hd)
    }
}

/// Half the diagonal of a box, metres (with a relative margin for rounding).
#[inline]
fn half_diag(size: Size) -> f64 {
    0.5 * size.length_m.hypot(size.width_m) * (1.0 + 1e-9) + 1e-9
}

fn skipped(cfg: &RasterConfig, type_str: &str) -> bool {
    cfg.skip_agent_types.iter().any(|t| t == type_str)
}

/// Appends `inst`'s timeline (`agent_past(inst, steps·stride)`, every `stride`-th pose, `band[-1-k]` for the pose
/// `k` strides back, the current pose last) unless the agent's type is skipped. Returns the current box if drawn.
/// The chain is walked by position ([`Scene::walk_past`]), not by a token lookup per step. With a `region`, only
/// the boxes it draws are appended (the current box is returned all the same).
pub(crate) fn push_timeline(
    scene: &Scene,
    inst: InstanceToken,
    band: &[Rgb],
    cfg: &RasterConfig,
    region: Option<&Region>,
    out: &mut Vec<ColoredQuad>,
) -> Result<Option<[DVec2; 4]>> {
    let mut walk = scene.walk_past(inst)?;
    let Some((_, cur)) = walk.next() else {
        return Ok(None);
    };
    let agent = scene.agent(cur.agent)?;
    if skipped(cfg, agent.agent_type.as_str()) {
        return Ok(None);
    }
    let stride = cfg.tail_stride.max(1);
    let max_steps = band.len().saturating_sub(1);
    let hd = half_diag(agent.size);
    let start = out.len();
    let current = box_corners(cur.coords_m, agent.size, cur.heading_rad);
    if region.is_none_or(|r| r.draws(cur.coords_m, hd)) {
        out.push(ColoredQuad {
            corners_m: current,
            color: band[band.len() - 1],
        });
    }
    // Newest first: pose k strides back is the (k·stride)-th step of the walk.
    let mut k = 0;
    let mut skip = stride - 1;
    if max_steps > 0 {
        for (_, i) in walk {
            if skip > 0 {
                skip -= 1;
                continue;
            }
            k += 1;
            if region.is_none_or(|r| r.draws(i.coords_m, hd)) {
                out.push(ColoredQuad {
                    corners_m: box_corners(i.coords_m, agent.size, i.heading_rad),
                    color: band[band.len() - 1 - k],
                });
            }
            if k == max_steps {
                break;
            }
            skip = stride - 1;
        }
    }
    out[start..].reverse();
    Ok(Some(current))
}

/// Collects the obstacles, agent timelines and spot occupants of `frame`; with a `region`, only what can matter
/// to a picture of it.
pub(crate) fn frame_shapes(
    scene: &Scene,
    frame: &Frame,
    cfg: &RasterConfig,
    region: Option<&Region>,
) -> Result<FrameShapes> {
    let mut s = FrameShapes::default();
    for o in scene.obstacles() {
        let hd = half_diag(o.size);
        let (draw, occ) = region.map_or((true, true), |r| (r.draws(o.coords_m, hd), r.occupies(o.coords_m, hd)));
        if !(draw || occ) {
            continue;
        }
        let q = box_corners(o.coords_m, o.size, o.heading_rad);
        if draw {
            s.obstacles.push(q);
        }
        if occ {
            s.occupants.push(q);
        }
    }
    let band = color_band(cfg.palette.agent, cfg.tail_steps);
    for &inst in &frame.instances {
        if let Some(current) = push_timeline(scene, inst, &band, cfg, region, &mut s.agents)? {
            let keep = region.is_none_or(|r| {
                let c = (current[0] + current[2]) * 0.5;
                r.occupies(c, 0.5 * current[0].distance(current[2]) * (1.0 + 1e-9) + 1e-9)
            });
            if keep {
                s.occupants.push(current);
            }
        }
    }
    Ok(s)
}

/// The ego's timeline in the ego colour band.
pub(crate) fn ego_shapes(scene: &Scene, inst: InstanceToken, cfg: &RasterConfig) -> Result<Vec<ColoredQuad>> {
    let band = color_band(cfg.palette.ego, cfg.tail_steps);
    let mut out = Vec::with_capacity(cfg.tail_steps.min(64) + 1);
    push_timeline(scene, inst, &band, cfg, None, &mut out)?;
    Ok(out)
}

/// True when two convex quads overlap with positive area (separating-axis test; touching, or an overlap thinner
/// than 1 nm along some axis, is no overlap).
pub(crate) fn quads_overlap(a: &[DVec2; 4], b: &[DVec2; 4]) -> bool {
    for quad in [a, b] {
        for i in 0..4 {
            let edge = quad[(i + 1) % 4] - quad[i];
            let axis = edge.perp();
            if axis.length_squared() == 0.0 {
                continue;
            }
            let (amin, amax) = project(a, axis);
            let (bmin, bmax) = project(b, axis);
            if amin.max(bmin) + 1e-9 >= amax.min(bmax) {
                return false;
            }
        }
    }
    true
}

fn project(q: &[DVec2; 4], axis: DVec2) -> (f64, f64) {
    q.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        let d = p.dot(axis);
        (lo.min(d), hi.max(d))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_are_the_toolkit_order() {
        let size = Size {
            length_m: 4.0,
            width_m: 2.0,
        };
        let q = box_corners(DVec2::new(10.0, 5.0), size, 0.0);
        // Heading 0 (east): rear-left, rear-right, front-right, front-left of R(θ+π).
        let want = [(8.0, 6.0), (8.0, 4.0), (12.0, 4.0), (12.0, 6.0)];
        for (p, (x, y)) in q.iter().zip(want) {
            assert!((p.x - x).abs() < 1e-12 && (p.y - y).abs() < 1e-12, "{q:?}");
        }
        // Literal cos/sin(π − θ), as numpy computes it.
        let th = 1.328_607_346_410_206_8;
        let q = box_corners(DVec2::ZERO, size, th);
        let (c, s) = ((PI - th).cos(), (PI - th).sin());
        assert_eq!(q[0].x, c * 2.0 + s * (-0.5 * 2.0));
    }

    #[test]
    fn overlap_test() {
        let size = Size {
            length_m: 2.0,
            width_m: 2.0,
        };
        let a = box_corners(DVec2::ZERO, size, 0.0);
        assert!(quads_overlap(&a, &box_corners(DVec2::new(1.9, 0.0), size, 0.3)));
        assert!(!quads_overlap(&a, &box_corners(DVec2::new(2.0, 0.0), size, 0.0)));
        assert!(!quads_overlap(&a, &box_corners(DVec2::new(2.9, 0.0), size, PI / 4.0)));
        assert!(quads_overlap(&a, &box_corners(DVec2::new(2.3, 0.0), size, PI / 4.0)));
    }
}
