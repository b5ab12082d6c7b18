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
//!
//! # Performance
//! - **Fast crops draw only what can show.** [`Renderer::crop`], [`Renderer::crop_at`] and
//!   [`Renderer::intent_candidates`] collect only the boxes within the crop window's circumscribed circle (plus
//!   each box's half diagonal), tail pose by tail pose, and only the spot occupants that can reach the occupancy
//!   window of a spot near the crop; nothing of the 1400 × 800 global frame is rendered. The culling is
//!   conservative: the pictures equal those drawn from the whole frame ([`Renderer::crop_prepared`] with
//!   [`Renderer::prepare`]), which a test checks on busy frames. The compatible mode still renders the whole
//!   global frame first, as the toolkit does.
//! - **Tails walk the chain by position** ([`dlp_data::Scene::walk_past`]): no token lookup per step.
//! - **Spans are filled with 48-byte pattern stores** (16 pixels) or a byte fill for grey colours; polygon rows
//!   between two vertex rows skip Pillow's vertex rules (same pixels).
//! - **Buffers can be reused**: [`Renderer::crop_into`], [`Renderer::crop_at_into`],
//!   [`Renderer::crop_prepared_into`], [`Renderer::global_frame_into`], [`Renderer::global_frame_prepared_into`],
//!   [`Renderer::paint_spot_into`] and [`Renderer::candidate_images_into`] overwrite existing images (start from
//!   [`BevImage::default`]), so a training loop allocates nothing per image. Fresh 400 × 400 images cost page
//!   faults when the allocator maps each one anew; the `_into` forms avoid that.
//!
//! `cargo bench -p raster --bench bench_main` measures a synthetic frame at DLP's density (48 agent instances, 40
//! obstacles) and a very busy one (217 agents), intent preset (400 × 400, 10-step tails of stride 10).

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

pub use basemap::{BaseMap, MAX_BASE_MAP_BYTES, MAX_BASE_MAP_PIXELS, MAX_BASE_MAP_SIDE_PX};
pub use candidates::{IntentCandidates, LaneCandidate, SpotCandidate};
pub use color::{color_band, Palette, Rgb};
pub use config::{RasterConfig, RenderMode, SpotTest};
pub use error::{Error, Result};
pub use image::{stack, stack_sequences, BevImage, Tensor};
pub use render::{global_pixel, PreparedFrame, Renderer};
