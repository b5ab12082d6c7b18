//! Curvature-bounded parking and unparking paths (arcs of radius ≥ [`MIN_PLAN_RADIUS_M`] and straights), built in
//! the frame of a spot's mouth and checked against static boxes and the drivable area.
//!
//! Local frame: `a` along the aisle (the direction of travel), `b` along the spot's outward normal (the spot is at
//! `b < 0`, the aisle centre line at `b = d_aisle`). Nose-in: an optional S-curve away from the spot, a 90° arc,
//! a straight into the spot. Reverse-in: drive past the spot, stop, reverse along a 90° arc and a straight.
//! Unparking is a parking path driven backwards in time, then a merge into the lane.

use dlp_data::Lot;
use glam::DVec2;

use crate::geom::{Obb, Path};
use crate::layout::SpotInfo;
use crate::vehicle::Body;

/// Smallest arc radius (rear axle) a plan may use, m; the vehicles' steering limit allows about 4 m.
pub(crate) const MIN_PLAN_RADIUS_M: f64 = 4.7;
const STEP_M: f64 = 0.1;

/// How a vehicle sits in its spot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum ParkStyle {
    /// Front first (heading into the spot).
    NoseIn,
    /// Back first (heading towards the aisle).
    ReverseIn,
}

/// One piece of a plan: a rear-axle path driven in one gear.
#[derive(Debug, Clone)]
pub(crate) struct Piece {
    pub(crate) path: Path,
    pub(crate) reverse: bool,
}

/// The spot-mouth frame, possibly mirrored so that travel is towards +a.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LocalFrame {
    origin: DVec2,
    t: DVec2,
    n: DVec2,
    sign: f64,
}

impl LocalFrame {
    /// The frame of `spot` in which `travel_dir` (world) points along +a.
    pub(crate) fn new(spot: &SpotInfo, travel_dir: DVec2) -> LocalFrame {
        LocalFrame {
            origin: spot.mouth,
            t: spot.t,
            n: spot.n,
            sign: if travel_dir.dot(spot.t) >= 0.0 { 1.0 } else { -1.0 },
        }
    }

    pub(crate) fn world(&self, p: DVec2) -> DVec2 {
        self.origin + self.t * (p.x * self.sign) + self.n * p.y
    }

    pub(crate) fn local(&self, p: DVec2) -> DVec2 {
        let d = p - self.origin;
        DVec2::new(d.dot(self.t) * self.sign, d.dot(self.n))
    }

    /// The lane's `b` for travel along +a (right-hand traffic).
    pub(crate) fn lane_b(&self, spot: &SpotInfo, offset: f64) -> f64 {
        spot.d_aisle - offset * self.sign
    }
}

fn line(out: &mut Vec<DVec2>, p0: DVec2, p1: DVec2) {
    let n = ((p1 - p0).length() / STEP_M).ceil().max(1.0) as usize;
    for k in 0..=n {
        out.push(p0 + (p1 - p0) * (k as f64 / n as f64));
    }
}

/// Points of a circle about `c` of radius `r` from angle `f0` to `f1`.
fn arc(out: &mut Vec<DVec2>, c: DVec2, r: f64, f0: f64, f1: f64) {
    let n = ((f1 - f0).abs() * r / STEP_M).ceil().max(1.0) as usize;
    for k in 0..=n {
        let f = f0 + (f1 - f0) * (k as f64 / n as f64);
        out.push(c + DVec2::new(f.cos(), f.sin()) * r);
    }
}

/// An S-curve from (a0, b0) heading +a to (returned a, b1) heading +a, two arcs of radius `r`.
fn s_curve(out: &mut Vec<DVec2>, a0: f64, b0: f64, b1: f64, r: f64) -> f64 {
    let delta = b1 - b0;
    if delta.abs() < 1e-6 {
        out.push(DVec2::new(a0, b0));
        return a0;
    }
    let sg = delta.signum();
    let phi = (1.0 - delta.abs() / (2.0 * r)).clamp(-1.0, 1.0).acos();
    let n = ((phi * r) / STEP_M).ceil().max(1.0) as usize;
    let a_end = a0 + 2.0 * r * phi.sin();
    for k in 0..=n {
        let th = phi * k as f64 / n as f64;
        out.push(DVec2::new(a0 + r * th.sin(), b0 + sg * r * (1.0 - th.cos())));
    }
    for k in (0..=n).rev() {
        let th = phi * k as f64 / n as f64;
        out.push(DVec2::new(a_end - r * th.sin(), b1 - sg * r * (1.0 - th.cos())));
    }
    a_end
}

/// The S-curve's length along a.
fn s_curve_len(db: f64, r: f64) -> f64 {
    if db.abs() < 1e-6 {
        0.0
    } else {
        let phi = (1.0 - db.abs() / (2.0 * r)).clamp(-1.0, 1.0).acos();
        2.0 * r * phi.sin()
    }
}

/// Rear-axle `b` of a parked body in the spot: the body centred in the spot's depth, so that both ends keep
/// the spot's slack (in double rows the vehicle nose to nose across the divide gets the other half).
fn final_b(spot: &SpotInfo, body: &Body, style: ParkStyle) -> f64 {
    let center_b = -spot.depth / 2.0;
    match style {
        ParkStyle::NoseIn => center_b + body.rear_to_center,
        ParkStyle::ReverseIn => center_b - body.rear_to_center,
    }
}

/// Nose-in spot side: from (−r, bs) heading +a, a clockwise quarter circle, then straight to (0, bf).
fn nose_side(out: &mut Vec<DVec2>, bs: f64, r: f64, bf: f64) {
    arc(out, DVec2::new(-r, bs - r), r, std::f64::consts::FRAC_PI_2, 0.0);
    line(out, DVec2::new(0.0, bs - r), DVec2::new(0.0, bf));
}

/// Reverse-in spot side: from (r + e, bs) back to (r, bs), a quarter circle, then straight to (0, bf).
fn reverse_side(out: &mut Vec<DVec2>, bs: f64, r: f64, e: f64, bf: f64) {
    line(out, DVec2::new(r + e, bs), DVec2::new(r, bs));
    arc(
        out,
        DVec2::new(r, bs - r),
        r,
        std::f64::consts::FRAC_PI_2,
        std::f64::consts::PI,
    );
    line(out, DVec2::new(0.0, bs - r), DVec2::new(0.0, bf));
}

/// What a plan is checked against.
pub(crate) struct Checker<'a> {
    pub(crate) lot: &'a Lot,
    pub(crate) statics: &'a [Obb],
}

impl Checker<'_> {
    /// True when the body along every piece stays clear of the static boxes and on drivable ground (centre on the
    /// drivable area or in the target spot; corners drivable or inside a parking area).
    fn clear(&self, body: &Body, pieces: &[Piece], spot: &SpotInfo, target: &dlp_data::lot::Spot) -> bool {
        let near: Vec<&Obb> = self
            .statics
            .iter()
            .filter(|o| o.center_m.distance(spot.mouth) < 30.0)
            .collect();
        for piece in pieces {
            let len = piece.path.length();
            let n = (len / 0.25).ceil().max(1.0) as usize;
            for k in 0..=n {
                let s = len * k as f64 / n as f64;
                let p = piece.path.point(s);
                let mut h = piece.path.tangent(s);
                if piece.reverse {
                    h = -h;
                }
                let heading = h.y.atan2(h.x);
                let obb = body.obb(p, heading).inflated(0.05, 0.06);
                if !(self.lot.is_drivable(obb.center_m)
                    || target.contains(obb.center_m)
                    || (crate::on_pavement(self.lot, obb.center_m) && !self.lot.inside_parking_area(obb.center_m)))
                {
                    return false;
                }
                if !obb.corners().iter().all(|&c| crate::on_pavement(self.lot, c)) {
                    return false;
                }
                if near.iter().any(|o| o.overlaps(&obb)) {
                    return false;
                }
            }
        }
        true
    }
}

fn to_world(frame: &LocalFrame, pts: &[DVec2]) -> Option<Path> {
    Path::new(pts.iter().map(|&p| frame.world(p)))
}

/// Plans parking into `spot` for a vehicle whose rear axle is at `rear_axle`, travelling along `travel_dir` in
/// the lane. Tries the preferred style first. Returns the pieces and the style used.
#[allow(clippy::too_many_arguments)]
pub(crate) fn plan_park(
    checker: &Checker<'_>,
    body: &Body,
    spot: &SpotInfo,
    target: &dlp_data::lot::Spot,
    rear_axle: DVec2,
    travel_dir: DVec2,
    lane_offset: f64,
    prefer: ParkStyle,
) -> Option<(Vec<Piece>, ParkStyle)> {
    let frame = LocalFrame::new(spot, travel_dir);
    let car = frame.local(rear_axle);
    let bl = frame.lane_b(spot, lane_offset);
    let other = match prefer {
        ParkStyle::NoseIn => ParkStyle::ReverseIn,
        ParkStyle::ReverseIn => ParkStyle::NoseIn,
    };
    let b_max = spot.d_aisle + 2.0;
    for style in [prefer, other] {
        let bf = final_b(spot, body, style);
        let mut swings: Vec<f64> = vec![bl, bl + 0.7, bl + 1.4, spot.d_aisle + 1.0, spot.d_aisle + 1.6, b_max];
        swings.retain(|&b| b >= bl - 1e-9 && b <= b_max + 1e-9);
        swings.dedup_by(|a, b| (*a - *b).abs() < 0.2);
        for &bs in &swings {
            for r in [6.5, 6.0, 5.5, 5.1, MIN_PLAN_RADIUS_M] {
                if bs - r - bf < 1.2 {
                    continue;
                }
                let swing_r = 6.0;
                let swing_len = s_curve_len(bs - bl, swing_r);
                let mut pts = Vec::new();
                let pieces = match style {
                    ParkStyle::NoseIn => {
                        let a1 = -r - swing_len;
                        if a1 < car.x + 0.5 {
                            continue;
                        }
                        line(&mut pts, DVec2::new(car.x, bl), DVec2::new(a1, bl));
                        let a2 = s_curve(&mut pts, a1, bl, bs, swing_r);
                        if (a2 + r).abs() > 0.05 {
                            continue;
                        }
                        nose_side(&mut pts, bs, r, bf);
                        vec![Piece {
                            path: to_world(&frame, &pts)?,
                            reverse: false,
                        }]
                    }
                    ParkStyle::ReverseIn => {
                        let e = 0.6;
                        let a1 = (car.x + 0.5).max(-2.0 - swing_len);
                        if a1 + swing_len > r + e - 0.2 || car.x > -1.0 {
                            continue;
                        }
                        line(&mut pts, DVec2::new(car.x, bl), DVec2::new(a1, bl));
                        let a2 = s_curve(&mut pts, a1, bl, bs, swing_r);
                        line(&mut pts, DVec2::new(a2, bs), DVec2::new(r + e, bs));
                        let mut back = Vec::new();
                        reverse_side(&mut back, bs, r, e, bf);
                        vec![
                            Piece {
                                path: to_world(&frame, &pts)?,
                                reverse: false,
                            },
                            Piece {
                                path: to_world(&frame, &back)?,
                                reverse: true,
                            },
                        ]
                    }
                };
                if checker.clear(body, &pieces, spot, target) {
                    return Some((pieces, style));
                }
            }
        }
    }
    None
}

/// Plans leaving `spot`, parked in `style`, towards `depart_dir` (world). The last piece ends in the lane.
#[allow(clippy::too_many_arguments)]
pub(crate) fn plan_unpark(
    checker: &Checker<'_>,
    body: &Body,
    spot: &SpotInfo,
    target: &dlp_data::lot::Spot,
    style: ParkStyle,
    depart_dir: DVec2,
    lane_offset: f64,
) -> Option<Vec<Piece>> {
    let frame = LocalFrame::new(spot, depart_dir);
    let bl = frame.lane_b(spot, lane_offset);
    let bf = final_b(spot, body, style);
    let b_max = spot.d_aisle + 2.0;
    let mut swings: Vec<f64> = vec![bl, bl + 0.7, bl - 0.7, spot.d_aisle + 1.0, spot.d_aisle + 1.6, b_max];
    swings.retain(|&b| b <= b_max + 1e-9 && b >= spot.d_aisle - 2.0);
    for &bs in &swings {
        for r in [6.0, 5.5, 5.1, MIN_PLAN_RADIUS_M] {
            if bs - r - bf < 1.2 {
                continue;
            }
            let mut side = Vec::new();
            let (start_a, pieces_first_reverse) = match style {
                ParkStyle::NoseIn => {
                    nose_side(&mut side, bs, r, bf);
                    (-r, true)
                }
                ParkStyle::ReverseIn => {
                    reverse_side(&mut side, bs, r, 0.6, bf);
                    (r + 0.6, false)
                }
            };
            side.reverse();
            let mut merge = Vec::new();
            let a2 = s_curve(&mut merge, start_a, bs, bl, 6.0);
            line(&mut merge, DVec2::new(a2, bl), DVec2::new(a2 + 4.0, bl));
            let pieces = if pieces_first_reverse {
                vec![
                    Piece {
                        path: to_world(&frame, &side)?,
                        reverse: true,
                    },
                    Piece {
                        path: to_world(&frame, &merge)?,
                        reverse: false,
                    },
                ]
            } else {
                side.extend(merge);
                vec![Piece {
                    path: to_world(&frame, &side)?,
                    reverse: false,
                }]
            };
            if checker.clear(body, &pieces, spot, target) {
                return Some(pieces);
            }
        }
    }
    None
}

/// The rear-axle pose of a body parked in `spot` in `style` (used for vehicles present at the start).
pub(crate) fn parked_pose(spot: &SpotInfo, body: &Body, style: ParkStyle) -> (DVec2, f64) {
    let frame = LocalFrame::new(spot, spot.t);
    let p = frame.world(DVec2::new(0.0, final_b(spot, body, style)));
    let h = match style {
        ParkStyle::NoseIn => -spot.n,
        ParkStyle::ReverseIn => spot.n,
    };
    (p, h.y.atan2(h.x))
}

/// True when `obb` stands on drivable ground (centre drivable; corners drivable or over a parking area) and
/// clear of `statics`.
fn pose_clear(lot: &Lot, statics: &[&Obb], obb: &Obb) -> bool {
    lot.is_drivable(obb.center_m)
        && obb.corners().iter().all(|&c| crate::on_pavement(lot, c))
        && !statics.iter().any(|o| o.overlaps(obb))
}

/// Plans a multi-point turn (forward arcs turning left, reverse arcs steering right, alternately) that turns a
/// vehicle with its rear axle at `rear_axle`, heading `heading`, by half a turn, for leaving a dead end. Each piece
/// runs until the swept body would leave the drivable ground or touch a static box, or the turn is complete.
/// Returns the pieces (at most 9), or `None` when a piece cannot make progress.
pub(crate) fn plan_turnaround(
    lot: &Lot,
    statics: &[Obb],
    body: &Body,
    rear_axle: DVec2,
    heading: f64,
) -> Option<Vec<Piece>> {
    if let Some(p) = plan_turn_from(lot, statics, body, rear_axle, heading) {
        return Some(p);
    }
    // No room here: back up straight (up to 50 m, towards the open end) to where there is.
    let near: Vec<&Obb> = statics
        .iter()
        .filter(|o| o.center_m.distance(rear_axle) < 30.0)
        .collect();
    let back = -DVec2::from_angle(heading);
    let mut d = 0.0;
    while d < 50.0 {
        d += 0.25;
        let q = rear_axle + back * d;
        if !pose_clear(lot, &near, &body.obb(q + back * 0.15, heading).inflated(0.1, 0.15)) {
            return None;
        }
        if d >= 2.0 && (d * 4.0).round() as i64 % 4 == 0 {
            if let Some(mut rest) = plan_turn_from(lot, statics, body, q, heading) {
                let mut pieces = vec![Piece {
                    path: Path::new([rear_axle, q])?,
                    reverse: true,
                }];
                pieces.append(&mut rest);
                return Some(pieces);
            }
        }
    }
    None
}

fn plan_turn_from(lot: &Lot, statics: &[Obb], body: &Body, rear_axle: DVec2, heading: f64) -> Option<Vec<Piece>> {
    const R: f64 = MIN_PLAN_RADIUS_M;
    const DS: f64 = 0.1;
    let near: Vec<&Obb> = statics
        .iter()
        .filter(|o| o.center_m.distance(rear_axle) < 20.0)
        .collect();
    let mut p = rear_axle;
    let mut h = heading;
    let mut turned = 0.0;
    let goal = std::f64::consts::PI;
    let mut pieces = Vec::new();
    for k in 0..9 {
        let reverse = k % 2 == 1;
        let mut pts = vec![p];
        let (mut q, mut hq) = (p, h);
        let mut len = 0.0;
        while turned + len / R < goal - 1e-9 {
            let step = DS.min((goal - turned) * R - len);
            let dh = step / R;
            let mid = hq + dh / 2.0;
            let dir = DVec2::from_angle(mid) * if reverse { -1.0 } else { 1.0 };
            let nq = q + dir * step;
            let nh = hq + dh;
            // Check a little beyond the step so the vehicle stops with a margin.
            let ahead = nq + DVec2::from_angle(nh + dh) * if reverse { -0.15 } else { 0.15 };
            let obb = body.obb(ahead, nh).inflated(0.15, 0.15);
            if !pose_clear(lot, &near, &obb) {
                break;
            }
            q = nq;
            hq = nh;
            len += step;
            pts.push(q);
        }
        if len < 0.4 {
            return None;
        }
        turned += len / R;
        pieces.push(Piece {
            path: Path::new(pts)?,
            reverse,
        });
        p = q;
        h = hq;
        if turned >= goal - 1e-6 {
            return Some(pieces);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlp_data::types::AgentType;

    #[test]
    fn turnaround_at_an_east_dead_end() {
        let lot = Lot::dlp();
        let body = Body {
            kind: AgentType::Car,
            length: 4.6,
            width: 1.85,
            wheelbase: 2.76,
            rear_to_center: 4.6 / 2.0 - 0.45 * (4.6 - 2.76),
        };
        for (y, expect) in [(63.55, true), (45.42, true), (26.9, true), (8.59, true)] {
            let plan = plan_turnaround(&lot, &[], &body, DVec2::new(133.6, y), 0.0);
            if let Some(p) = &plan {
                let lens: Vec<f64> = p.iter().map(|x| x.path.length()).collect();
                eprintln!("y {y}: {lens:?}");
            }
            assert_eq!(plan.is_some(), expect, "y {y}");
        }
    }
}
