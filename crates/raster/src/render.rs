//! The renderer: global semantic frames, instance-centric crops (compatible and fast) and candidate painting.

use dlp_data::geometry::Pose;
use dlp_data::token::{FrameToken, InstanceToken};
use dlp_data::{Lot, Scene};
use glam::{DAffine2, DVec2};

use crate::basemap::BaseMap;
use crate::color::Rgb;
use crate::config::{RasterConfig, RenderMode, SpotTest, MAX_SIDE_PX};
use crate::error::{Error, Result};
use crate::image::BevImage;
use crate::polygon::{fill_polygon, fill_polygon_rows};
use crate::rotate::RotateMap;
use crate::shapes::{ego_shapes, frame_shapes, quads_overlap, ColoredQuad, FrameShapes};

/// World metres → integer pixel of the global canvas, as the toolkit: `astype(int32)` of `coord / res`
/// (truncation toward zero, division rather than multiplication).
#[inline]
pub fn global_pixel(p: DVec2, resolution_m_per_px: f64) -> [i32; 2] {
    [(p.x / resolution_m_per_px) as i32, (p.y / resolution_m_per_px) as i32]
}

/// Renders a [`RasterConfig`] for one lot. Cheap to build; precomputes the spot and drivable geometry.
#[derive(Debug, Clone)]
pub struct Renderer<'a> {
    lot: &'a Lot,
    cfg: RasterConfig,
    base_map: Option<&'a BaseMap>,
    canvas_w: i32,
    canvas_h: i32,
    /// Inset spot corners, world metres, in id order.
    spots_m: Vec<[DVec2; 4]>,
    /// The same on the global canvas.
    spots_px: Vec<[[i32; 2]; 4]>,
    /// Drivable outlines, world metres.
    drivable_m: Vec<Vec<DVec2>>,
}

/// One frame's shapes prepared for drawing: reuse it for several crops of the same frame.
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    frame: FrameToken,
    shapes: FrameShapes,
    occupants_px: Vec<[[i32; 2]; 4]>,
}

impl PreparedFrame {
    /// The frame these shapes are of.
    pub fn frame(&self) -> FrameToken {
        self.frame
    }
}

impl<'a> Renderer<'a> {
    /// A renderer of `cfg` (validated here) for `lot`; the drivable layer comes from `lot.drivable_area()`.
    pub fn new(lot: &'a Lot, cfg: RasterConfig) -> Result<Renderer<'a>> {
        cfg.validate()?;
        let res = cfg.resolution_m_per_px;
        let size = lot.map_size_m();
        let (w, h) = (size.x / res, size.y / res);
        if !(w >= 1.0 && h >= 1.0 && w <= f64::from(MAX_SIDE_PX) && h <= f64::from(MAX_SIDE_PX)) {
            return Err(Error::InvalidConfig {
                field: "resolution_m_per_px",
                reason: format!("a {} x {} m lot gives a {w:.0} x {h:.0} px canvas", size.x, size.y),
            });
        }
        let spots_m: Vec<[DVec2; 4]> = lot.spots().iter().map(|s| s.inset(cfg.spot_margin_m)).collect();
        let spots_px = spots_m.iter().map(|q| q.map(|p| global_pixel(p, res))).collect();
        let drivable_m = lot
            .drivable_area()
            .shapes()
            .iter()
            .map(|s| s.shape.outline_m())
            .collect();
        Ok(Renderer {
            lot,
            canvas_w: w as i32,
            canvas_h: h as i32,
            cfg,
            base_map: None,
            spots_m,
            spots_px,
            drivable_m,
        })
    }

    /// Uses an official-style base map for the drivable layer instead of the lot's shapes.
    pub fn with_base_map(mut self, base_map: &'a BaseMap) -> Renderer<'a> {
        self.base_map = Some(base_map);
        self
    }

    /// The configuration.
    pub fn config(&self) -> &RasterConfig {
        &self.cfg
    }

    /// The lot.
    pub fn lot(&self) -> &Lot {
        self.lot
    }

    /// The global canvas size `(int(map_x / res), int(map_y / res))`, pixels.
    pub fn canvas_size(&self) -> (u32, u32) {
        (self.canvas_w as u32, self.canvas_h as u32)
    }

    /// Collects the shapes of `frame` once, for [`Renderer::global_frame_prepared`] and the crops.
    pub fn prepare(&self, scene: &Scene, frame: FrameToken) -> Result<PreparedFrame> {
        let f = scene.frame(frame)?;
        let shapes = frame_shapes(scene, f, &self.cfg)?;
        let res = self.cfg.resolution_m_per_px;
        let occupants_px = shapes
            .occupants
            .iter()
            .map(|q| q.map(|p| global_pixel(p, res)))
            .collect();
        Ok(PreparedFrame {
            frame,
            shapes,
            occupants_px,
        })
    }

    /// Whether spot `index` (0-based, id order) is free among `prep`'s occupants, by the configured test.
    fn spot_free(&self, prep: &PreparedFrame, index: usize) -> bool {
        match self.cfg.spot_test {
            SpotTest::Geometric => {
                let spot = &self.spots_m[index];
                !prep.shapes.occupants.iter().any(|o| quads_overlap(spot, o))
            }
            SpotTest::OccupancyWindow => {
                let q = &self.spots_px[index];
                let sum = q
                    .iter()
                    .fold([0f64; 2], |a, p| [a[0] + f64::from(p[0]), a[1] + f64::from(p[1])]);
                let (cx, cy) = ((sum[0] / 4.0) as i32, (sum[1] / 4.0) as i32);
                let h = self.cfg.spot_window_half_px as i32;
                let (x0, x1, y0, y1) = (cx - h, cx + h, cy - h, cy + h);
                for occ in &prep.occupants_px {
                    let (mut lo, mut hi) = ([i32::MAX; 2], [i32::MIN; 2]);
                    for p in occ {
                        for k in 0..2 {
                            lo[k] = lo[k].min(p[k]);
                            hi[k] = hi[k].max(p[k]);
                        }
                    }
                    if hi[0] + 2 < x0 || lo[0] - 2 >= x1 || hi[1] < y0 || lo[1] >= y1 {
                        continue;
                    }
                    let mut hit = false;
                    fill_polygon_rows(occ, self.canvas_w, self.canvas_h, y0, y1, |_, a, b| {
                        hit |= b >= x0 && a < x1;
                    });
                    if hit {
                        return false;
                    }
                }
                true
            }
        }
    }

    /// The ids of the spots free at `frame`, ascending.
    pub fn free_spots(&self, scene: &Scene, frame: FrameToken) -> Result<Vec<u32>> {
        let prep = self.prepare(scene, frame)?;
        Ok(self.free_spots_prepared(&prep))
    }

    /// [`Renderer::free_spots`] on a prepared frame.
    pub fn free_spots_prepared(&self, prep: &PreparedFrame) -> Vec<u32> {
        (0..self.spots_m.len())
            .filter(|&i| self.spot_free(prep, i))
            .map(|i| self.lot.spots()[i].id)
            .collect()
    }

    /// The global semantic frame (`plot_frame`): `int(map_x/res) × int(map_y/res)`, rows y-up.
    pub fn global_frame(&self, scene: &Scene, frame: FrameToken) -> Result<BevImage> {
        let prep = self.prepare(scene, frame)?;
        Ok(self.global_frame_prepared(&prep))
    }

    /// [`Renderer::global_frame`] on a prepared frame.
    pub fn global_frame_prepared(&self, prep: &PreparedFrame) -> BevImage {
        let res = self.cfg.resolution_m_per_px;
        let (w, h) = (self.canvas_w, self.canvas_h);
        let pal = &self.cfg.palette;
        let pixel_from_world = DAffine2::from_scale(DVec2::splat(1.0 / res));
        let mut img = BevImage::filled(w as u32, h as u32, pal.background, pixel_from_world);
        match self.base_map {
            Some(bm) => {
                for row in 0..h {
                    for col in 0..w {
                        if let Some(c) = bm.sample(col, row, w, h) {
                            img.put(col as u32, row as u32, c);
                        }
                    }
                }
            }
            None => {
                for outline in &self.drivable_m {
                    let px: Vec<[i32; 2]> = outline.iter().map(|&p| global_pixel(p, res)).collect();
                    fill(&mut img, &px, pal.drivable);
                }
            }
        }
        for (i, q) in self.spots_px.iter().enumerate() {
            if self.spot_free(prep, i) {
                fill(&mut img, q, pal.spot);
            }
        }
        for q in &prep.shapes.obstacles {
            fill(&mut img, &q.map(|p| global_pixel(p, res)), pal.obstacle);
        }
        for cq in &prep.shapes.agents {
            fill(&mut img, &cq.corners_m.map(|p| global_pixel(p, res)), cq.color);
        }
        img
    }

    /// The crop of `inst` (the target, drawn red with its tail) at its own frame, centred on its pose, in the
    /// configured mode.
    pub fn crop(&self, scene: &Scene, inst: InstanceToken) -> Result<BevImage> {
        let i = scene.instance(inst)?;
        let prep = self.prepare(scene, i.frame)?;
        self.crop_prepared(scene, &prep, inst, None)
    }

    /// The crop of `inst` centred on `center` (world pose) instead of the instance's own pose: the trajectory
    /// model's history images all use the t = 0 pose.
    pub fn crop_at(&self, scene: &Scene, inst: InstanceToken, center: Pose) -> Result<BevImage> {
        let i = scene.instance(inst)?;
        let prep = self.prepare(scene, i.frame)?;
        self.crop_prepared(scene, &prep, inst, Some(center))
    }

    /// A crop from a prepared frame (`inst` must be an instance of that frame); `center` defaults to the
    /// instance's pose.
    pub fn crop_prepared(
        &self,
        scene: &Scene,
        prep: &PreparedFrame,
        inst: InstanceToken,
        center: Option<Pose>,
    ) -> Result<BevImage> {
        let i = scene.instance(inst)?;
        if i.frame != prep.frame {
            return Err(Error::InstanceNotInFrame {
                instance: inst.to_string(),
                frame: prep.frame.to_string(),
            });
        }
        let center = center.unwrap_or(Pose::new(i.coords_m, i.heading_rad));
        if !(center.position_m.is_finite() && center.heading_rad.is_finite()) {
            return Err(Error::NonFinite {
                what: "crop centre pose",
                value: format!("{center:?}"),
            });
        }
        let ego = ego_shapes(scene, inst, &self.cfg)?;
        Ok(match self.cfg.mode {
            RenderMode::Fast => self.crop_fast(prep, &ego, center),
            RenderMode::Compat => {
                let global = self.global_frame_prepared(prep);
                self.crop_compat(global, &ego, center)
            }
        })
    }

    /// The toolkit-compatible crop (`inst_centric`) from an already rendered global frame of the instance's frame
    /// (as the toolkit takes `img_frame`), whatever the configured mode.
    pub fn crop_compat_from_frame(
        &self,
        global: &BevImage,
        scene: &Scene,
        inst: InstanceToken,
        center: Option<Pose>,
    ) -> Result<BevImage> {
        let i = scene.instance(inst)?;
        let center = center.unwrap_or(Pose::new(i.coords_m, i.heading_rad));
        let ego = ego_shapes(scene, inst, &self.cfg)?;
        Ok(self.crop_compat(global.clone(), &ego, center))
    }

    fn crop_compat(&self, mut global: BevImage, ego: &[ColoredQuad], center: Pose) -> BevImage {
        let res = self.cfg.resolution_m_per_px;
        for cq in ego {
            fill(&mut global, &cq.corners_m.map(|p| global_pixel(p, res)), cq.color);
        }
        let c = global_pixel(center.position_m, res);
        let angle_deg = center.heading_rad / std::f64::consts::PI * 180.0;
        let s = (self.cfg.size_px / 2) as i32;
        let o = (f64::from(s) * std::f64::consts::SQRT_2).ceil() as i32;
        let map = RotateMap::new((2 * o) as u32, angle_deg);
        let n = self.cfg.size_px;
        let bg = self.cfg.palette.background;
        let pixel_from_ego = self.pixel_from_ego();
        let center_px = Pose::new(DVec2::new(f64::from(c[0]), f64::from(c[1])) * res, center.heading_rad);
        let pixel_from_world = pixel_from_ego * center_px.ego_from_world();
        let mut out = BevImage::filled(n, n, bg, pixel_from_world).with_transforms(pixel_from_world, pixel_from_ego);
        let (gw, gh) = (global.width() as i32, global.height() as i32);
        for y in 0..n as i32 {
            for x in 0..n as i32 {
                let Some((sx, sy)) = map.source(x + o - s, y + o - s) else {
                    continue;
                };
                let (gx, gy) = (c[0] - o + sx, c[1] - o + sy);
                if gx >= 0 && gy >= 0 && gx < gw && gy < gh {
                    if let Some(col) = global.get(gx as u32, gy as u32) {
                        out.put(x as u32, y as u32, col);
                    }
                }
            }
        }
        out
    }

    /// Ego metres → crop pixel coordinates: `(x/res + S, y/res + S)`, `S = size_px / 2`.
    fn pixel_from_ego(&self) -> DAffine2 {
        let res = self.cfg.resolution_m_per_px;
        let s = f64::from(self.cfg.size_px / 2);
        DAffine2::from_scale_angle_translation(DVec2::splat(1.0 / res), 0.0, DVec2::splat(s))
    }

    fn crop_fast(&self, prep: &PreparedFrame, ego: &[ColoredQuad], center: Pose) -> BevImage {
        let n = self.cfg.size_px;
        let pal = &self.cfg.palette;
        let pixel_from_ego = self.pixel_from_ego();
        let pixel_from_world = pixel_from_ego * center.ego_from_world();
        let mut img =
            BevImage::filled(n, n, pal.background, pixel_from_world).with_transforms(pixel_from_world, pixel_from_ego);
        let to_px = |p: DVec2| -> [i32; 2] {
            let q = pixel_from_world.transform_point2(p);
            [q.x.floor() as i32, q.y.floor() as i32]
        };
        let res = self.cfg.resolution_m_per_px;
        match self.base_map {
            Some(bm) => {
                let world_from_pixel = pixel_from_world.inverse();
                for row in 0..n {
                    for col in 0..n {
                        let p =
                            world_from_pixel.transform_point2(DVec2::new(f64::from(col) + 0.5, f64::from(row) + 0.5));
                        let g = global_pixel(p, res);
                        if let Some(c) = bm.sample(g[0], g[1], self.canvas_w, self.canvas_h) {
                            img.put(col, row, c);
                        }
                    }
                }
            }
            None => {
                let mut px = Vec::new();
                for outline in &self.drivable_m {
                    px.clear();
                    px.extend(outline.iter().map(|&p| to_px(p)));
                    fill_visible(&mut img, &px, pal.drivable);
                }
            }
        }
        // Only spots near the window can show; the test is the same as on the global frame.
        let reach = self.cfg.sensing_limit_m() * std::f64::consts::SQRT_2 + 10.0;
        for (i, q) in self.spots_m.iter().enumerate() {
            if q[0].distance_squared(center.position_m) > reach * reach {
                continue;
            }
            let px = q.map(to_px);
            if visible(&px, n) && self.spot_free(prep, i) {
                fill(&mut img, &px, pal.spot);
            }
        }
        for q in &prep.shapes.obstacles {
            fill_visible(&mut img, &q.map(to_px), pal.obstacle);
        }
        for cq in prep.shapes.agents.iter().chain(ego) {
            fill_visible(&mut img, &cq.corners_m.map(to_px), cq.color);
        }
        img
    }

    /// A copy of `crop` with spot `spot_id`'s inset rectangle filled with the candidate colour, placed by the
    /// crop's `pixel_from_world`.
    pub fn paint_spot(&self, crop: &BevImage, spot_id: u32) -> Result<BevImage> {
        let mut out = crop.clone();
        self.paint_spot_in_place(&mut out, spot_id)?;
        Ok(out)
    }

    /// [`Renderer::paint_spot`] into an existing image (its buffer is reused: no allocation, no page faults when
    /// painting many candidates in a loop).
    pub fn paint_spot_into(&self, crop: &BevImage, spot_id: u32, out: &mut BevImage) -> Result<()> {
        out.clone_from(crop);
        self.paint_spot_in_place(out, spot_id)
    }

    /// [`Renderer::paint_spot`] for several spots: one image per id, all copies of the same base crop.
    pub fn candidate_images(&self, crop: &BevImage, spot_ids: &[u32]) -> Result<Vec<BevImage>> {
        spot_ids.iter().map(|&id| self.paint_spot(crop, id)).collect()
    }

    fn paint_spot_in_place(&self, img: &mut BevImage, spot_id: u32) -> Result<()> {
        let index = self
            .lot
            .spots()
            .iter()
            .position(|s| s.id == spot_id)
            .ok_or(Error::UnknownSpot { id: spot_id })?;
        let t = img.pixel_from_world();
        let px = self.spots_m[index].map(|p| {
            let q = t.transform_point2(p);
            [q.x.floor() as i32, q.y.floor() as i32]
        });
        fill(img, &px, self.cfg.palette.candidate);
        Ok(())
    }
}

/// Pillow-fills `px` on `img` with `color`.
fn fill(img: &mut BevImage, px: &[[i32; 2]], color: Rgb) {
    let (w, h) = (img.width() as i32, img.height() as i32);
    fill_polygon(px, w, h, |y, a, b| img.hline(y, a, b, color));
}

/// Whether the pixel bounding box of `px` meets an `n × n` image (with a 2 px margin for Pillow's corner tweak).
fn visible(px: &[[i32; 2]], n: u32) -> bool {
    let n = n as i32;
    let (mut lo, mut hi) = ([i32::MAX; 2], [i32::MIN; 2]);
    for p in px {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    hi[0] >= -2 && hi[1] >= -2 && lo[0] < n + 2 && lo[1] < n + 2
}

fn fill_visible(img: &mut BevImage, px: &[[i32; 2]], color: Rgb) {
    if visible(px, img.width().max(img.height())) {
        fill(img, px, color);
    }
}
