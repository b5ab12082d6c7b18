//! Dragon Lake Parking (DLP) data: the five-file JSON scene format, a validated scene graph with the official
//! Python toolkit's query semantics, a binary cache, and the parking-lot map (spots, waypoints, lane graph,
//! drivable area) read from `parking_map.yml`-style files.
//!
//! Real DLP files load unchanged; the bundled fixtures are synthetic scenes in the same format.
//!
//! ```
//! use dlp_data::{Dataset, Lot, STATIC_THRESHOLD_MPS};
//!
//! # fn main() -> dlp_data::Result<()> {
//! let prefix = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001");
//! let mut ds = Dataset::new();
//! let token = ds.load(prefix)?; // reads FIX_0001_scene.json, _frames.json, ...
//! let scene = ds.scene(token)?;
//! let frame = scene.frame_at_time(1.0, dlp_data::FRAME_TIME_TOL_S)?;
//! let lot = Lot::dlp();
//! assert_eq!(lot.spots().len(), 364);
//! for &inst in &frame.instances {
//!     let mode = scene.inst_mode(inst, &lot, STATIC_THRESHOLD_MPS)?;
//!     let traj = scene.future_traj(inst, STATIC_THRESHOLD_MPS)?; // rows [x, y, heading, signed speed]
//!     println!("{inst} {mode} {} future rows", traj.len());
//! }
//! # Ok(())
//! # }
//! ```
//!
//! Units are metres, radians, seconds; positions are in the DLP local frame (x ∈ [0, 140], y ∈ [0, 80] on the
//! Dragon Lake lot); headings are counter-clockwise from +x and kept as stored.

mod atomic;
pub mod cache;
pub mod dataset;
pub mod error;
pub mod geometry;
mod index;
mod io;
mod json;
pub mod lot;
pub mod mode;
pub mod paths;
mod query;
pub mod resample;
pub mod scene;
pub mod sidecar;
pub mod split;
pub mod split_manifest;
pub mod synthetic;
pub mod token;
pub mod types;
pub mod walk;

pub use cache::{CacheOutcome, CachePolicy};
pub use dataset::{Dataset, LoadOptions, LoadReport};
pub use error::{Error, Result};
pub use geometry::{wrap_angle, Pose};
pub use io::STREAM_ABOVE_BYTES;
pub use json::raw::{MAX_ABS_COORD_M, MAX_SIZE_M};
pub use lot::Lot;
pub use paths::{folder_fingerprint, scene_identity, scene_names, ScenePaths};
pub use query::{FRAME_PERIOD_S, FRAME_TIME_TOL_S, LOCATION_EXCLUDED_TYPES, STATIC_THRESHOLD_MPS};
pub use scene::{DanglingLink, Scene, SceneParts};
