//! The renderer: global semantic frames, instance-centric crops (compatible and fast) and candidate painting.

use dlp_data::geometry::Pose;
use dlp_data::token::{FrameToken, InstanceToken};
use dlp_data::{Lot, Scene};
use glam::{DAffine2, DVec2};

use crate::basemap::BaseMap;
use crate::config::{RasterConfig, RenderMode, SpotTest, MAX_SIDE_PX};
use crate::error::{Error, Result};
use crate::image::{BevImage, Pen};
use crate::polygon::{fill_polygon, fill_polygon_rows};
use crate::rotate::RotateMap;
use crate::shapes::{ego_shapes, frame_shapes, quads_overlap, ColoredQuad, FrameShapes, Region};

/// World metres → integer pixel of the global canvas, as the toolkit: `astype(int32)` of `coord / res`
/// (truncation toward zero, division rather than multiplication). Never panics: a quotient beyond the `i32` range
/// saturates to `i32::MIN` or `i32::MAX` (far outside any canvas) and NaN gives 0. The renderer refuses lots whose
/// geometry would lie beyond ±2^28 pixels (see [`Renderer::new`]), so lot shapes are always placed exactly.
#[inline]
pub fn global_pixel(p: DVec2, resolution_m_per_px: f64) -> [i32; 2] {
    // `as` from f64 to i32 saturates (and maps NaN to 0) by definition.
    [(p.x / resolution_m_per_px) as i32, (p.y / resolution_m_per_px) as i32]
}

/// The largest global-canvas pixel coordinate magnitude (2^28) that a lot's spots and drivable shapes may reach:
/// the polygon filler clamps vertices to this bound, and spot windows (±1024 px) around such pixels stay far from
/// `i32` overflow. With coordinates within ±[`dlp_data::MAX_ABS_COORD_M`] it only excludes resolutions below about
/// 0.4 mm per pixel.
const MAX_LOT_PIXEL: f64 = (1u32 << 28) as f64;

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
    /// The occupancy-window centre of every spot on the global canvas (the integer mean of its pixel corners).
    spot_centers_px: Vec<[i32; 2]>,
    /// The longest inset spot diagonal, metres.
    max_spot_diag_m: f64,
    /// Drivable outlines, world metres.
    drivable_m: Vec<Vec<DVec2>>,
}

/// A spot occupant (obstacle or current agent box) with its global-canvas pixels precomputed.
#[derive(Debug, Clone)]
struct Occupant {
    corners_m: [DVec2; 4],
    px: [[i32; 2]; 4],
    /// Pixel bounding box, inclusive.
    lo: [i32; 2],
    hi: [i32; 2],
    /// Centre and half diagonal, metres (for distance culling).
    center_m: DVec2,
    half_diag_m: f64,
}

impl Occupant {
    fn new(corners_m: [DVec2; 4], res: f64) -> Occupant {
        let px = corners_m.map(|p| global_pixel(p, res));
        let (mut lo, mut hi) = ([i32::MAX; 2], [i32::MIN; 2]);
        for p in &px {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let center_m = corners_m.iter().fold(DVec2::ZERO, |a, &p| a + p) * 0.25;
        let half_diag_m = corners_m.iter().map(|p| p.distance(center_m)).fold(0.0, f64::max) * (1.0 + 1e-9) + 1e-9;
        Occupant {
            corners_m,
            px,
            lo,
            hi,
            center_m,
            half_diag_m,
        }
    }
}

/// One frame's shapes prepared for drawing: reuse it for several crops of the same frame.
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    frame: FrameToken,
    shapes: FrameShapes,
    occupants: Vec<Occupant>,
}

impl PreparedFrame {
    /// The frame these shapes are of.
    pub fn frame(&self) -> FrameToken {
        self.frame
    }
}

impl<'a> Renderer<'a> {
    /// A renderer of `cfg` (validated here) for `lot`; the drivable layer comes from `lot.drivable_area()`.
    /// Fails with [`Error::InvalidConfig`] (`resolution_m_per_px`) when the canvas would be empty or larger than
    /// [`MAX_SIDE_PX`] on a side, or when a spot or drivable vertex would lie beyond ±2^28 pixels of the origin
    /// (where the pixel arithmetic could no longer place it exactly).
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
        let drivable_m: Vec<Vec<DVec2>> = lot
            .drivable_area()
            .shapes()
            .iter()
            .map(|s| s.shape.outline_m())
            .collect();
        let extent_m = spots_m
            .iter()
            .flatten()
            .chain(drivable_m.iter().flatten())
            .map(|p| p.abs().max_element())
            .fold(0.0, f64::max);
        let extent_px = extent_m / res;
        if extent_px.is_nan() || extent_px > MAX_LOT_PIXEL {
            return Err(Error::InvalidConfig {
                field: "resolution_m_per_px",
                reason: format!(
                    "the lot reaches {extent_m} m from the origin, {extent_px:.3e} px at {res} m/px, beyond the \
                     ±2^28 px the rasterizer can place"
                ),
            });
        }
        let spot_centers_px = spots_m
            .iter()
            .map(|q| {
                let sum = q
                    .iter()
                    .map(|&p| global_pixel(p, res))
                    .fold([0f64; 2], |a, p| [a[0] + f64::from(p[0]), a[1] + f64::from(p[1])]);
                [(sum[0] / 4.0) as i32, (sum[1] / 4.0) as i32]
            })
            .collect();
        let max_spot_diag_m = spots_m
            .iter()
            .map(|q| q[0].distance(q[2]).max(q[1].distance(q[3])))
            .fold(0.0, f64::max);
        Ok(Renderer {
            lot,
            canvas_w: w as i32,
            canvas_h: h as i32,
            cfg,
            base_map: None,
            spots_m,
            spot_centers_px,
            max_spot_diag_m,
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
        self.prepare_in(scene, frame, None)
    }

    fn prepare_in(&self, scene: &Scene, frame: FrameToken, region: Option<&Region>) -> Result<PreparedFrame> {
        let f = scene.frame(frame)?;
        let mut shapes = frame_shapes(scene, f, &self.cfg, region)?;
        let res = self.cfg.resolution_m_per_px;
        let occupants = std::mem::take(&mut shapes.occupants)
            .into_iter()
            .map(|q| Occupant::new(q, res))
            .collect();
        Ok(PreparedFrame {
            frame,
            shapes,
            occupants,
        })
    }

    /// Spots whose first corner lies farther than this from a crop centre are not drawn on the crop (nor are they
    /// intent candidates): `L·√2 + 10 m`.
    fn spot_reach_m(&self) -> f64 {
        self.cfg.sensing_limit_m() * std::f64::consts::SQRT_2 + 10.0
    }

    /// The region of a crop (or of the intent candidates) centred at `center`: shapes outside it cannot show on
    /// the crop, occupants outside it cannot touch the occupancy window (or rectangle) of a spot within
    /// [`Renderer::spot_reach_m`].
    fn crop_region(&self, center: DVec2) -> Region {
        let res = self.cfg.resolution_m_per_px;
        let sqrt2 = std::f64::consts::SQRT_2;
        let window = (f64::from(self.cfg.spot_window_half_px) + 4.0) * res * sqrt2;
        Region {
            center_m: center,
            draw_radius_m: self.cfg.sensing_limit_m() * sqrt2 + 4.0 * res + 0.5,
            occupant_radius_m: self.spot_reach_m() + self.max_spot_diag_m + window + 0.5,
        }
    }

    /// The occupants of `prep` that can decide a spot of the crop region around `center`.
    fn occupants_near<'p>(&self, prep: &'p PreparedFrame, center: DVec2) -> Vec<&'p Occupant> {
        let r = self.crop_region(center).occupant_radius_m;
        prep.occupants
            .iter()
            .filter(|o| o.center_m.distance_squared(center) <= (r + o.half_diag_m) * (r + o.half_diag_m))
            .collect()
    }

    /// Whether spot `index` (0-based, id order) is free among `occupants`, by the configured test.
    fn spot_free<'o>(&self, index: usize, occupants: impl IntoIterator<Item = &'o Occupant>) -> bool {
        match self.cfg.spot_test {
            SpotTest::Geometric => {
                let spot = &self.spots_m[index];
                !occupants.into_iter().any(|o| quads_overlap(spot, &o.corners_m))
            }
            SpotTest::OccupancyWindow => {
                let [cx, cy] = self.spot_centers_px[index];
                let h = i32::try_from(self.cfg.spot_window_half_px).unwrap_or(i32::MAX);
                let (x0, x1) = (cx.saturating_sub(h), cx.saturating_add(h));
                let (y0, y1) = (cy.saturating_sub(h), cy.saturating_add(h));
                for occ in occupants {
                    let (lo, hi) = (occ.lo, occ.hi);
                    if hi[0].saturating_add(2) < x0 || lo[0].saturating_sub(2) >= x1 || hi[1] < y0 || lo[1] >= y1 {
                        continue;
                    }
                    let mut hit = false;
                    fill_polygon_rows(&occ.px, self.canvas_w, self.canvas_h, y0, y1, |_, a, b| {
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
            .filter(|&i| self.spot_free(i, &prep.occupants))
            .map(|i| self.lot.spots()[i].id)
            .collect()
    }

    /// The free spots of the crop region around `center` whose inset rectangle satisfies `keep`, as indices
    /// (ascending). `prep` may be culled to that region.
    pub(crate) fn free_spots_near(
        &self,
        prep: &PreparedFrame,
        center: DVec2,
        mut keep: impl FnMut(&[DVec2; 4]) -> bool,
    ) -> Vec<usize> {
        let reach = self.spot_reach_m();
        let near = self.occupants_near(prep, center);
        (0..self.spots_m.len())
            .filter(|&i| {
                let q = &self.spots_m[i];
                q[0].distance_squared(center) <= reach * reach && keep(q) && self.spot_free(i, near.iter().copied())
            })
            .collect()
    }

    /// [`Renderer::prepare`] restricted to what can matter to a crop centred at `center` (or to the intent
    /// candidates of a vehicle there).
    pub(crate) fn prepare_near(&self, scene: &Scene, frame: FrameToken, center: DVec2) -> Result<PreparedFrame> {
        self.prepare_in(scene, frame, Some(&self.crop_region(center)))
    }

    /// The global semantic frame (`plot_frame`): `int(map_x/res) × int(map_y/res)`, rows y-up.
    pub fn global_frame(&self, scene: &Scene, frame: FrameToken) -> Result<BevImage> {
        let mut out = BevImage::default();
        self.global_frame_into(scene, frame, &mut out)?;
        Ok(out)
    }

    /// [`Renderer::global_frame`] into `out`, reusing its buffer.
    pub fn global_frame_into(&self, scene: &Scene, frame: FrameToken, out: &mut BevImage) -> Result<()> {
        let prep = self.prepare(scene, frame)?;
        self.global_frame_prepared_into(&prep, out);
        Ok(())
    }

    /// [`Renderer::global_frame`] on a prepared frame.
    pub fn global_frame_prepared(&self, prep: &PreparedFrame) -> BevImage {
        let mut out = BevImage::default();
        self.global_frame_prepared_into(prep, &mut out);
        out
    }

    /// [`Renderer::global_frame_prepared`] into `out`, reusing its buffer.
    pub fn global_frame_prepared_into(&self, prep: &PreparedFrame, out: &mut BevImage) {
        let res = self.cfg.resolution_m_per_px;
        let (w, h) = (self.canvas_w, self.canvas_h);
        let pal = &self.cfg.palette;
        let pixel_from_world = DAffine2::from_scale(DVec2::splat(1.0 / res));
        out.reset(w as u32, h as u32, pal.background, pixel_from_world, pixel_from_world);
        let img = out;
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
                let pen = Pen::new(pal.drivable);
                let mut px = Vec::new();
                for outline in &self.drivable_m {
                    px.clear();
                    px.extend(outline.iter().map(|&p| global_pixel(p, res)));
                    fill(img, &px, &pen);
                }
            }
        }
        let pen = Pen::new(pal.spot);
        for (i, &q) in self.spots_m.iter().enumerate() {
            if self.spot_free(i, &prep.occupants) {
                fill(img, &q.map(|p| global_pixel(p, res)), &pen);
            }
        }
        let pen = Pen::new(pal.obstacle);
        for q in &prep.shapes.obstacles {
            fill(img, &q.map(|p| global_pixel(p, res)), &pen);
        }
        let mut pen = Pen::new(pal.agent);
        let mut pen_color = pal.agent;
        for cq in &prep.shapes.agents {
            if cq.color != pen_color {
                pen = Pen::new(cq.color);
                pen_color = cq.color;
            }
            fill(img, &cq.corners_m.map(|p| global_pixel(p, res)), &pen);
        }
    }

    /// The crop of `inst` (the target, drawn red with its tail) at its own frame, centred on its pose, in the
    /// configured mode.
    pub fn crop(&self, scene: &Scene, inst: InstanceToken) -> Result<BevImage> {
        let mut out = BevImage::default();
        self.crop_into(scene, inst, &mut out)?;
        Ok(out)
    }

    /// [`Renderer::crop`] into `out`, reusing its buffer. In fast mode only the shapes near the crop are collected
    /// (nothing of the rest of the frame is computed).
    pub fn crop_into(&self, scene: &Scene, inst: InstanceToken, out: &mut BevImage) -> Result<()> {
        self.crop_scratch(scene, inst, None, out)
    }

    /// The crop of `inst` centred on `center` (world pose) instead of the instance's own pose: the trajectory
    /// model's history images all use the t = 0 pose.
    pub fn crop_at(&self, scene: &Scene, inst: InstanceToken, center: Pose) -> Result<BevImage> {
        let mut out = BevImage::default();
        self.crop_at_into(scene, inst, center, &mut out)?;
        Ok(out)
    }

    /// [`Renderer::crop_at`] into `out`, reusing its buffer.
    pub fn crop_at_into(&self, scene: &Scene, inst: InstanceToken, center: Pose, out: &mut BevImage) -> Result<()> {
        self.crop_scratch(scene, inst, Some(center), out)
    }

    fn crop_scratch(&self, scene: &Scene, inst: InstanceToken, center: Option<Pose>, out: &mut BevImage) -> Result<()> {
        let i = scene.instance(inst)?;
        let prep = match self.cfg.mode {
            RenderMode::Compat => self.prepare(scene, i.frame)?,
            RenderMode::Fast => {
                let c = center.unwrap_or(Pose::new(i.coords_m, i.heading_rad));
                check_center(c)?;
                self.prepare_near(scene, i.frame, c.position_m)?
            }
        };
        self.crop_prepared_into(scene, &prep, inst, center, out)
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
        let mut out = BevImage::default();
        self.crop_prepared_into(scene, prep, inst, center, &mut out)?;
        Ok(out)
    }

    /// [`Renderer::crop_prepared`] into `out`, reusing its buffer (in fast mode nothing is allocated but a few
    /// small vectors).
    pub fn crop_prepared_into(
        &self,
        scene: &Scene,
        prep: &PreparedFrame,
        inst: InstanceToken,
        center: Option<Pose>,
        out: &mut BevImage,
    ) -> Result<()> {
        let i = scene.instance(inst)?;
        if i.frame != prep.frame {
            return Err(Error::InstanceNotInFrame {
                instance: inst.to_string(),
                frame: prep.frame.to_string(),
            });
        }
        let center = center.unwrap_or(Pose::new(i.coords_m, i.heading_rad));
        check_center(center)?;
        let ego = ego_shapes(scene, inst, &self.cfg)?;
        match self.cfg.mode {
            RenderMode::Fast => self.crop_fast(prep, &ego, center, out),
            RenderMode::Compat => {
                let global = self.global_frame_prepared(prep);
                self.crop_compat(global, &ego, center, out);
            }
        }
        Ok(())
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
        check_center(center)?;
        let ego = ego_shapes(scene, inst, &self.cfg)?;
        let mut out = BevImage::default();
        self.crop_compat(global.clone(), &ego, center, &mut out);
        Ok(out)
    }

    fn crop_compat(&self, mut global: BevImage, ego: &[ColoredQuad], center: Pose, out: &mut BevImage) {
        let res = self.cfg.resolution_m_per_px;
        for cq in ego {
            fill(
                &mut global,
                &cq.corners_m.map(|p| global_pixel(p, res)),
                &Pen::new(cq.color),
            );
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
        out.reset(n, n, bg, pixel_from_world, pixel_from_ego);
        // The source pixel in i64: a centre far off the canvas saturates to ±2^31 in `c`, and must not overflow.
        let (gw, gh) = (i64::from(global.width()), i64::from(global.height()));
        let (cx, cy) = (i64::from(c[0]) - i64::from(o), i64::from(c[1]) - i64::from(o));
        for y in 0..n as i32 {
            for x in 0..n as i32 {
                let Some((sx, sy)) = map.source(x + o - s, y + o - s) else {
                    continue;
                };
                let (gx, gy) = (cx + i64::from(sx), cy + i64::from(sy));
                if gx >= 0 && gy >= 0 && gx < gw && gy < gh {
                    if let Some(col) = global.get(gx as u32, gy as u32) {
                        out.put(x as u32, y as u32, col);
                    }
                }
            }
        }
    }

    /// Ego metres → crop pixel coordinates: `(x/res + S, y/res + S)`, `S = size_px / 2`.
    fn pixel_from_ego(&self) -> DAffine2 {
        let res = self.cfg.resolution_m_per_px;
        let s = f64::from(self.cfg.size_px / 2);
        DAffine2::from_scale_angle_translation(DVec2::splat(1.0 / res), 0.0, DVec2::splat(s))
    }

    fn crop_fast(&self, prep: &PreparedFrame, ego: &[ColoredQuad], center: Pose, img: &mut BevImage) {
        let n = self.cfg.size_px;
        let pal = &self.cfg.palette;
        let pixel_from_ego = self.pixel_from_ego();
        let pixel_from_world = pixel_from_ego * center.ego_from_world();
        img.reset(n, n, pal.background, pixel_from_world, pixel_from_ego);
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
                let pen = Pen::new(pal.drivable);
                let mut px = Vec::new();
                for outline in &self.drivable_m {
                    px.clear();
                    px.extend(outline.iter().map(|&p| to_px(p)));
                    fill_visible(img, &px, &pen);
                }
            }
        }
        // Only spots near the window can show; the test is the same as on the global frame, among the occupants
        // that can reach their windows.
        let pen = Pen::new(pal.spot);
        let reach = self.spot_reach_m();
        let mut near: Option<Vec<&Occupant>> = None;
        for (i, q) in self.spots_m.iter().enumerate() {
            if q[0].distance_squared(center.position_m) > reach * reach {
                continue;
            }
            let px = q.map(to_px);
            if !visible(&px, n) {
                continue;
            }
            let near = near.get_or_insert_with(|| self.occupants_near(prep, center.position_m));
            if self.spot_free(i, near.iter().copied()) {
                fill(img, &px, &pen);
            }
        }
        let pen = Pen::new(pal.obstacle);
        for q in &prep.shapes.obstacles {
            fill_visible(img, &q.map(to_px), &pen);
        }
        let mut pen = Pen::new(pal.agent);
        let mut pen_color = pal.agent;
        for cq in prep.shapes.agents.iter().chain(ego) {
            let px = cq.corners_m.map(to_px);
            if !visible(&px, n) {
                continue;
            }
            if cq.color != pen_color {
                pen = Pen::new(cq.color);
                pen_color = cq.color;
            }
            fill(img, &px, &pen);
        }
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
        let mut out = Vec::with_capacity(spot_ids.len());
        self.candidate_images_into(crop, spot_ids, &mut out)?;
        Ok(out)
    }

    /// [`Renderer::candidate_images`] into `out`: it ends with one image per id, the images it already held
    /// overwritten in place (their buffers reused), new ones appended, extra ones dropped. Allocation-free when
    /// `out` already holds enough images of the crop's size.
    pub fn candidate_images_into(&self, crop: &BevImage, spot_ids: &[u32], out: &mut Vec<BevImage>) -> Result<()> {
        out.truncate(spot_ids.len());
        for (k, &id) in spot_ids.iter().enumerate() {
            match out.get_mut(k) {
                Some(img) => self.paint_spot_into(crop, id, img)?,
                None => out.push(self.paint_spot(crop, id)?),
            }
        }
        Ok(())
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
        fill(img, &px, &Pen::new(self.cfg.palette.candidate));
        Ok(())
    }
}

/// Pillow-fills `px` on `img` with the pen's colour.
fn fill(img: &mut BevImage, px: &[[i32; 2]], pen: &Pen) {
    let (w, h) = (img.width() as i32, img.height() as i32);
    fill_polygon(px, w, h, |y, a, b| img.hline(y, a, b, pen));
}

/// Errors on a non-finite crop centre.
fn check_center(center: Pose) -> Result<()> {
    if center.position_m.is_finite() && center.heading_rad.is_finite() {
        Ok(())
    } else {
        Err(Error::NonFinite {
            what: "crop centre pose",
            value: format!("{center:?}"),
        })
    }
}

/// Whether the pixel bounding box of `px` meets an `n × n` image (with a 2 px margin for Pillow's corner tweak).
fn visible(px: &[[i32; 2]], n: u32) -> bool {
    let n = i32::try_from(n).unwrap_or(i32::MAX);
    let (mut lo, mut hi) = ([i32::MAX; 2], [i32::MIN; 2]);
    for p in px {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    hi[0] >= -2 && hi[1] >= -2 && lo[0] < n.saturating_add(2) && lo[1] < n.saturating_add(2)
}

fn fill_visible(img: &mut BevImage, px: &[[i32; 2]], pen: &Pen) {
    if visible(px, img.width().max(img.height())) {
        fill(img, px, pen);
    }
}
