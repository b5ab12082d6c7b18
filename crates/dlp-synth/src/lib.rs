//! A parking-lot traffic simulator that writes Dragon Lake Parking (DLP) scenes: static vehicles in a share of the
//! spots, Poisson arrivals through the entrance, drivers who search the aisles and choose spots progressively and
//! stochastically, kinematic-bicycle vehicles tracking lane paths with pure pursuit, car following with
//! reservations, nose-in and reverse-in parking along curvature-bounded paths, and parked vehicles that leave.
//! Traffic keeps flowing because the lot is driven as a one-way circulation derived from its lane graph (through
//! aisles and their links oriented so that every aisle stays reachable; dead-end spurs two-way, entered only with a
//! claimed spot), with first-come-first-served junction reservations on top.
//! Scenes are built as dlp-data records with the official token scheme and validated before they are returned.
//!
//! ```
//! use dlp_data::Lot;
//! use dlp_synth::{generate_scene, SynthConfig};
//!
//! # fn main() -> dlp_synth::Result<()> {
//! let cfg = SynthConfig { duration_s: 4.0, ..SynthConfig::with_seed(7) };
//! let lot = Lot::dlp();
//! let out = generate_scene(&cfg, &lot, 1)?;
//! assert_eq!(out.stats.name, "SYN_0001");
//! assert_eq!(out.scene.frame_count(), 100); // 4 s at 25 fps
//! # Ok(())
//! # }
//! ```
//!
//! Units: metres, radians, seconds, in the lot's local frame. The same config, lot and scene index give the same
//! records (and so byte-identical files through [`dlp_data::Scene::save_json`]).

pub mod audit;
mod circulation;
pub mod config;
pub mod error;
mod geom;
mod layout;
mod maneuver;
mod output;
mod rng;
mod sim;
mod vehicle;

use dlp_data::Lot;

pub use audit::{audit_scene, fd_speed_error_median, AuditLimits, AuditReport};
pub use config::{Range, SynthConfig};
pub use error::{Error, Result};
pub use geom::Obb;
pub use maneuver::ParkStyle;
pub use output::{ParkedAtEnd, SceneStats, SynthScene, MOVING_THRESHOLD_MPS};

/// Widest unpainted strip between a parking area and a drivable aisle band that counts as pavement, m.
pub const PAVED_GAP_M: f64 = 0.7;

/// True when `p` (metres) is paved: on the drivable area, on a parking area, or on the unpainted strip (at most
/// [`PAVED_GAP_M`] wide) between a parking area and a drivable band. Lot files trace the drivable bands and the
/// painted spots separately, and a vehicle entering or leaving a spot crosses the strip between them.
pub fn on_pavement(lot: &Lot, p: glam::DVec2) -> bool {
    if lot.is_drivable(p) || lot.inside_parking_area(p) {
        return true;
    }
    let g = PAVED_GAP_M;
    let near_area = lot.parking_areas().iter().any(|a| {
        p.x > a.bbox.min_m.x - g && p.x < a.bbox.max_m.x + g && p.y > a.bbox.min_m.y - g && p.y < a.bbox.max_m.y + g
    });
    near_area
        && [(g, 0.0), (-g, 0.0), (0.0, g), (0.0, -g)]
            .iter()
            .any(|&(dx, dy)| lot.is_drivable(p + glam::DVec2::new(dx, dy)))
}

/// The name of scene `index` (1-based in the CLI): `{prefix}_{index:04}`.
pub fn scene_name(cfg: &SynthConfig, index: u64) -> String {
    format!("{}_{index:04}", cfg.name_prefix)
}

/// Simulates scene number `index` of `cfg` on `lot` and returns it validated, with its statistics. The recording
/// timestamp string (which seeds the tokens) is derived from the seed and the index.
pub fn generate_scene(cfg: &SynthConfig, lot: &Lot, index: u64) -> Result<SynthScene> {
    cfg.validate()?;
    let layout = layout::Layout::new(lot)?;
    let out = sim::simulate(cfg, lot, layout, index);
    let name = scene_name(cfg, index);
    let timestamp = output::timestamp_for(cfg.seed, index);
    output::build(
        out,
        &name,
        &timestamp,
        output::PositionNoise {
            sigma_m: cfg.position_noise_m,
            tau_s: cfg.position_noise_tau_s,
            seed: rng::mix(cfg.seed, index, 0x0015e),
        },
    )
}
