//! Bird's-eye-view semantic rasterizer for DLP scenes, compatible with the official toolkit's
//! `SemanticVisualizer`, plus intent-candidate detection.
//!
//! It renders the global semantic frame of a scene at a frame (drivable area grey, free spots green, obstacles
//! blue, agents yellow with fading tails), instance-centric crops in the target's body frame (the target red, at
//! the centre, facing east), either toolkit-compatible (the toolkit's truncation, Pillow polygon fill and Pillow
//! NEAREST rotation reproduced) or fast (every shape scan-filled straight in the ego frame), crops centred on any
//! pose, candidate spots painted purple, and the intent candidates (free spots and lane exits) of a vehicle. One
//! [`RasterConfig`] with named presets (`intent`, `paper`, `trajectory`, `toolkit`) holds every setting.
//! [`BevImage::to_chw_f32`], [`stack`] and [`stack_sequences`] give the `[3, H, W]`, `[B, 3, H, W]` and
//! `[B, T, 3, H, W]` float layouts the models consume. It depends on `dlp-data` and knows nothing of models.
//!
//! ```
//! use dlp_data::{Dataset, Lot};
//! use raster::{RasterConfig, Renderer};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let prefix = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenes/FIX_0001");
//! let mut ds = Dataset::new();
//! let token = ds.load(prefix)?;
//! let scene = ds.scene(token)?;
//! let lot = Lot::dlp();
//! let renderer = Renderer::new(&lot, RasterConfig::intent())?;
//! let frame = scene.frame_by_index(50).ok_or("no frame 50")?;
//! let inst = frame.instances[0];
//! let crop = renderer.crop(scene, inst)?; // 400 x 400, target at (200, 200) facing +column
//! assert_eq!((crop.width(), crop.height()), (400, 400));
//! assert_eq!(crop.get(200, 200), Some(renderer.config().palette.ego));
//! let cands = renderer.intent_candidates(scene, inst)?;
//! let images = renderer.candidate_images(&crop, &cands.spots.iter().map(|c| c.spot_id).collect::<Vec<_>>())?;
//! let batch = raster::stack(&images)?; // shape [n, 3, 400, 400]
//! assert_eq!(batch.shape[1..], [3, 400, 400]);
//! # Ok(())
//! # }
//! ```
//!
//! Orientation: images are stored as the toolkit's arrays, rows y-up (see [`BevImage`]);
//! [`BevImage::to_display`] flips them north-up for viewing.

pub mod basemap;
mod candidates;
pub mod color;
pub mod config;
pub mod error;
pub mod image;
pub mod polygon;
mod render;
pub mod rotate;
pub mod shapes;

pub use basemap::BaseMap;
pub use candidates::{IntentCandidates, LaneCandidate, SpotCandidate};
pub use color::{color_band, Palette, Rgb};
pub use config::{RasterConfig, RenderMode, SpotTest};
pub use error::{Error, Result};
pub use image::{stack, stack_sequences, BevImage, Tensor};
pub use render::{global_pixel, PreparedFrame, Renderer};
