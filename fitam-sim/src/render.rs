//! A fast, deterministic CPU renderer of panoramas (and forward pinhole frames) of a land-cover
//! [`World`](crate::world::World).
//!
//! ```no_run
//! use fitam_sim::core::Pose;
//! use fitam_sim::render::{PanoramaConfig, Renderer, Scene, demo};
//!
//! let world = demo::demo_world(7, 1000, false);
//! let scene = Scene::new(&world)?; // once per world
//! let renderer = Renderer::new(PanoramaConfig::default())?; // once per camera
//! let mut frame = Default::default();
//! renderer.render_into(&scene, Pose::new(500.0, 500.0, 0.0), 0, &mut frame)?; // per frame
//! frame.save_png("/tmp/panorama.png")?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Technique
//! A height-field ("voxel space") ray caster: every image column is one horizontal ray from
//! the camera, marched cell by cell through the grid (exact 2-D DDA, so a one-cell tree or
//! wall is never skipped) up to [`PanoramaConfig::max_range`]. Each cell is ground, optionally
//! with a solid on it: an object extruded from the ground (building, rock, bush, fallen tree,
//! a tree's round trunk) or a tree crown, a slab floating from the crown base up to a cone, so
//! that one sees under the canopy at eye level. What a cell adds to the column is found front
//! to back: rows fill from the bottom (ground and objects) with a per-column y-buffer plus a
//! bit mask for rows filled by crowns above it, so near objects, buildings and hills hide what
//! lies behind them. Ground on a hilly world is the bilinear surface through the cell corners;
//! the camera stands [`PanoramaConfig::camera_height`] above that surface. Past the last
//! sample the column shows hazy distant land below the horizon and sky above.
//!
//! Speed: 8 × 8-cell blocks whose highest point cannot reach the lowest unfilled row are
//! skipped whole, flat blocks without objects are painted row by row without stepping, the
//! per-cell data a ray reads are packed and stored in 8 × 8 tiles so neighbouring rays share
//! cache lines, and nothing allocates per frame. `benches/render_panorama.rs` measures the
//! default panorama on a 1 km demo world (single thread).
//!
//! # Appearance
//! Each class has a base colour with low-frequency variation (field parcels, grass patches,
//! forest mottling) baked into the [`Scene`] once per world, and per-pixel texture computed at
//! the exact world point a pixel sees: fine grain fading with distance, crop rows (faded where
//! a pixel spans them), road edge lines and centre dashes, building windows and storeys,
//! foliage clumps, bark, water ripples with sky reflection. Ground is lit by a fixed sun
//! through the terrain normal, object faces by their orientation, trunks by their round
//! normal; everything is hazed towards the horizon sky colour with distance. All of it is a
//! pure function of world, [`SceneStyle`], pose, configuration and (only with `jitter > 0`)
//! the frame seed.
//!
//! # Geometry
//! Column `c`'s centre looks along `left_yaw − offset(c)` with fitam-core's
//! [`SliceLayout::column_offset`](fitam_core::SliceLayout::column_offset): `2π(c + ½)/W` for
//! the panorama, `fov/2 − atan((W/2 − c − ½)/f)` for the forward camera, and
//! `left_yaw = SliceLayout::left_yaw(pose.yaw)` (the panorama's column 0 looks along the pose
//! yaw, a forward camera's axis along it). Rows are evenly spaced in the tangent of elevation,
//! row 0 at the top (see [`PanoramaConfig`]).

mod config;
pub mod demo;
mod image;
mod scene;
mod shade;

pub use self::config::{PanoramaConfig, PanoramaConfigError};
pub use self::image::Image;
pub use self::scene::{Scene, SceneError, SceneStyle};

use core::f64::consts::TAU;

use fitam_core::Pose;
use fitam_core::config::CameraModel;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use self::scene::{BLOCK, BLOCK_SHIFT, CellStyle};
use self::shade::{DISTANT_LAND, SKY_HORIZON};

/// Why a frame could not be rendered.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RenderError {
    /// A pose component is NaN or infinite.
    #[error("pose ({x}, {y}, yaw {yaw}) is not finite")]
    PoseNotFinite {
        /// East, m.
        x: f32,
        /// North, m.
        y: f32,
        /// Yaw, rad.
        yaw: f32,
    },
    /// The camera stands outside the world's cells.
    #[error("camera position ({x}, {y}) m lies outside the world")]
    OutsideWorld {
        /// East, m.
        x: f32,
        /// North, m.
        y: f32,
    },
}

/// A camera with its per-column ray directions and per-row slopes precomputed; reuse it for
/// every frame of the same [`PanoramaConfig`]. Rendering takes `&self` and is single-threaded,
/// so one renderer can serve several threads rendering different frames.
#[derive(Debug, Clone)]
pub struct Renderer {
    config: PanoramaConfig,
    /// Clockwise angle of each column centre from the left edge, f32, SliceLayout's formula.
    offsets: Vec<f32>,
    /// (cos, sin) of each column's offset, for rotating by the frame's left yaw.
    offset_rot: Vec<[f64; 2]>,
    /// Horizontal/along-axis ratio correction: slope of a row in column c is `row_t · col_k[c]`.
    col_k: Vec<f32>,
    /// Tangent of the elevation of each row centre on the camera axis, top row first.
    row_t: Vec<f32>,
    /// `1 / row_t` (0 where `row_t` is 0).
    row_inv_t: Vec<f32>,
    /// `1 / col_k`.
    col_inv_k: Vec<f32>,
    /// Sky colour of each row where `col_k` is 1 (every panorama column).
    sky_rows: Vec<[u8; 3]>,
    /// Row spacing in slope (tangent of elevation) on the camera axis.
    row_dt: f32,
    /// `1 − exp(−d / haze_range)` sampled every `1 / haze_scale` metres.
    haze_lut: Vec<f32>,
    haze_scale: f32,
    /// Skip invisible blocks and paint flat ones row by row (off only in tests, to compare
    /// against plain cell-by-cell marching).
    accelerate: bool,
}

/// Per-frame constants of a column march.
struct Frame<'a> {
    scene: &'a Scene,
    /// Camera position, metres.
    x: f32,
    y: f32,
    /// Camera position, cell units (cell i spans [i, i + 1)).
    u: f32,
    v: f32,
    /// Camera height (terrain under it plus `camera_height`), metres.
    eye: f32,
    /// Ray length, cell units.
    t_limit: f32,
    /// 1 / cell size.
    inv_res: f32,
}

impl Renderer {
    /// A renderer for `config` (validated).
    pub fn new(config: PanoramaConfig) -> Result<Self, PanoramaConfigError> {
        config.validate()?;
        let w = config.width as usize;
        let h = config.height as usize;
        let wf = config.width as f32;
        let mut offsets = Vec::with_capacity(w);
        let mut col_k = Vec::with_capacity(w);
        for c in 0..w {
            let u = c as f32 + 0.5;
            match config.camera {
                CameraModel::Panorama => {
                    offsets.push(core::f32::consts::TAU * u / wf);
                    col_k.push(1.0);
                }
                CameraModel::Forward { fov } => {
                    let f = (wf / 2.0) / (fov / 2.0).tan();
                    let a = ((wf / 2.0 - u) / f).atan();
                    offsets.push(fov / 2.0 - a);
                    col_k.push(a.cos());
                }
            }
        }
        let offset_rot = match config.camera {
            // f64 offsets so that a frame rotated by exactly one column reproduces its
            // neighbour's ray directions to the last bit almost everywhere.
            CameraModel::Panorama => (0..w)
                .map(|c| {
                    let o = TAU * (c as f64 + 0.5) / w as f64;
                    [o.cos(), o.sin()]
                })
                .collect(),
            CameraModel::Forward { .. } => offsets
                .iter()
                .map(|&o| [(o as f64).cos(), (o as f64).sin()])
                .collect(),
        };
        let t_centre = config.pitch.tan();
        let dt = 2.0 * (config.vertical_fov / 2.0).tan() / h as f32;
        let row_t: Vec<f32> = (0..h)
            .map(|r| t_centre + (h as f32 / 2.0 - r as f32 - 0.5) * dt)
            .collect();
        let row_inv_t = row_t
            .iter()
            .map(|&t| if t != 0.0 { 1.0 / t } else { 0.0 })
            .collect();
        let col_inv_k = col_k.iter().map(|&k| 1.0 / k).collect();
        let sky_rows = row_t.iter().map(|&t| shade::sky(t).map(to_byte)).collect();
        let haze_span = 4.0 * config.max_range;
        let n = HAZE_STEPS;
        let haze_scale = n as f32 / haze_span;
        let haze_lut = (0..=n)
            .map(|i| {
                let d = i as f32 / haze_scale;
                1.0 - (-d / config.haze_range).exp()
            })
            .collect();
        Ok(Self {
            config,
            offsets,
            offset_rot,
            col_k,
            row_t,
            row_inv_t,
            col_inv_k,
            sky_rows,
            row_dt: dt,
            haze_lut,
            haze_scale,
            accelerate: true,
        })
    }

    /// The same renderer marching every cell (no block skipping, no flat-block shortcut).
    #[cfg(test)]
    pub(crate) fn unaccelerated(mut self) -> Self {
        self.accelerate = false;
        self
    }

    /// The configuration.
    pub fn config(&self) -> &PanoramaConfig {
        &self.config
    }

    /// The left-edge yaw of a frame taken with camera yaw `camera_yaw` (the panorama's column 0
    /// looks along `camera_yaw`; a forward camera's left edge is half its FOV to the left), as
    /// [`SliceLayout::left_yaw`](fitam_core::SliceLayout::left_yaw).
    pub fn left_yaw(&self, camera_yaw: f32) -> f32 {
        match self.config.camera {
            CameraModel::Panorama => camera_yaw,
            CameraModel::Forward { fov } => camera_yaw + fov / 2.0,
        }
    }

    /// Yaw of column `c`'s centre ray for a frame taken with camera yaw `camera_yaw` (not
    /// wrapped), or None for a column outside the image.
    pub fn column_yaw(&self, camera_yaw: f32, c: u32) -> Option<f32> {
        let o = *self.offsets.get(c as usize)?;
        Some(self.left_yaw(camera_yaw) - o)
    }

    /// Tangent of the elevation angle seen by row `r`'s centre on the camera axis (negative
    /// below the horizon), or None for a row outside the image.
    pub fn row_slope(&self, r: u32) -> Option<f32> {
        self.row_t.get(r as usize).copied()
    }

    /// Renders the frame seen from `pose` into a new image.
    pub fn render(&self, scene: &Scene, pose: Pose, frame_seed: u64) -> Result<Image, RenderError> {
        let mut out = Image::default();
        self.render_into(scene, pose, frame_seed, &mut out)?;
        Ok(out)
    }

    /// Renders the frame seen from `pose` (camera yaw `pose.yaw`, see the module docs) into
    /// `out`, resizing it to the configured size (no allocation once it has that size).
    /// `frame_seed` drives the per-frame jitter and is ignored when `jitter` is 0.
    pub fn render_into(
        &self,
        scene: &Scene,
        pose: Pose,
        frame_seed: u64,
        out: &mut Image,
    ) -> Result<(), RenderError> {
        if pose.validate().is_err() {
            return Err(RenderError::PoseNotFinite {
                x: pose.x,
                y: pose.y,
                yaw: pose.yaw,
            });
        }
        let u = pose.x / scene.resolution + 0.5;
        let v = pose.y / scene.resolution + 0.5;
        if !(u >= 0.0 && v >= 0.0 && u < scene.width as f32 && v < scene.height as f32) {
            return Err(RenderError::OutsideWorld {
                x: pose.x,
                y: pose.y,
            });
        }
        out.resize(self.config.width, self.config.height);
        let ground = scene.surface(u, v);
        let frame = Frame {
            scene,
            x: pose.x,
            y: pose.y,
            u,
            v,
            eye: ground + self.config.camera_height,
            t_limit: self.config.max_range / scene.resolution,
            inv_res: 1.0 / scene.resolution,
        };
        let left = self.left_yaw(pose.yaw) as f64;
        let (ls, lc) = left.sin_cos();
        for (c, rot) in self.offset_rot.iter().enumerate() {
            // yaw = left − offset: rotate (cos, sin)(left) by −offset.
            let dir = [
                (lc * rot[0] + ls * rot[1]) as f32,
                (ls * rot[0] - lc * rot[1]) as f32,
            ];
            if scene.terrain.is_some() {
                self.column::<true>(&frame, c, dir, &mut out.rgb);
            } else {
                self.column::<false>(&frame, c, dir, &mut out.rgb);
            }
        }
        if self.config.jitter > 0.0 {
            self.apply_jitter(frame_seed, &mut out.rgb);
        }
        Ok(())
    }

    /// Per-frame brightness and colour-balance jitter, through a per-channel lookup table.
    fn apply_jitter(&self, frame_seed: u64, rgb: &mut [u8]) {
        let mut rng = ChaCha8Rng::seed_from_u64(frame_seed ^ 0x6a17_7e55_f00d_cafe);
        let j = self.config.jitter;
        let brightness = 1.0 + j * rng.random_range(-1.0f32..=1.0);
        let mut lut = [[0u8; 256]; 3];
        for table in &mut lut {
            let gain = brightness * (1.0 + 0.5 * j * rng.random_range(-1.0f32..=1.0));
            for (i, e) in table.iter_mut().enumerate() {
                *e = (i as f32 * gain + 0.5) as u8;
            }
        }
        for px in rgb.chunks_exact_mut(3) {
            for k in 0..3 {
                px[k] = lut[k][px[k] as usize];
            }
        }
    }

    #[inline(always)]
    fn haze(&self, d: f32) -> f32 {
        // d ≥ 0: the same mantissa trick as `to_byte`, the table has HAZE_STEPS + 1 entries.
        let x = fmin(fmax(d * self.haze_scale, 0.0), HAZE_STEPS as f32) + 8_388_608.0;
        self.haze_lut[(x.to_bits() & 0x7f_ffff) as usize]
    }

    #[inline(always)]
    fn put(&self, rgb: &mut [u8], r: usize, c: usize, colour: [f32; 3], d: f32) {
        let f = self.haze(d);
        let i = 3 * (r * self.config.width as usize + c);
        // Four lanes (the fourth unused) so that LLVM keeps the blend in one SSE register.
        let c4 = [colour[0], colour[1], colour[2], 0.0];
        let sky = [SKY_HORIZON[0], SKY_HORIZON[1], SKY_HORIZON[2], 0.0];
        let mut out = [0u8; 4];
        for k in 0..4 {
            out[k] = to_byte(c4[k] + (sky[k] - c4[k]) * f);
        }
        rgb[i..i + 3].copy_from_slice(&out[..3]);
    }

    /// Marches column `c` along horizontal direction `dir` and fills it.
    ///
    /// Cells are visited in order by a 2-D DDA; a coarse [`BLOCK`]² block whose highest point
    /// cannot reach the lowest unfilled row anywhere inside it is skipped whole, and a flat
    /// block without objects is painted row by row without stepping.
    #[inline(always)]
    fn column<const ELEV: bool>(&self, f: &Frame, c: usize, dir: [f32; 2], rgb: &mut [u8]) {
        let scene = f.scene;
        let res = scene.resolution;
        let (sw, sh) = (scene.width as i32, scene.height as i32);
        let k = self.col_k[c];
        let (dx, dy) = (dir[0], dir[1]);
        let (step_x, delta_x) = axis_step(dx);
        let (step_y, delta_y) = axis_step(dy);
        let b = BLOCK as i32;
        let surface = |t: f32| {
            if ELEV {
                scene.surface(f.u + t * dx, f.v + t * dy)
            } else {
                0.0
            }
        };
        // Terrain where the ray leaves cell (ix, iy), stored at `i`, at distance t through an
        // x face (or a y face): linear along that edge, between two of the cell's corners.
        let (quads, base, step): (&[[u16; 4]], f32, f32) = match &scene.terrain {
            Some(t) if ELEV => (&t.quads, t.base, t.step),
            _ => (&[], 0.0, 0.0),
        };
        let (edge_x, edge_y) = ((step_x > 0) as usize, 2 * (step_y > 0) as usize);
        let edge_z = |i: usize, ix: i32, iy: i32, x_cross: bool, t: f32| -> f32 {
            if !ELEV {
                return 0.0;
            }
            let q = &quads[i];
            let (a, b, frac) = if x_cross {
                (q[edge_x], q[edge_x + 2], f.v + t * dy - iy as f32)
            } else {
                (q[edge_y], q[edge_y + 1], f.u + t * dx - ix as f32)
            };
            let (a, b) = (a as f32, b as f32);
            base + step * (a + (b - a) * fmin(fmax(frac, 0.0), 1.0))
        };
        let mut words = [0u64; MAX_HEIGHT / 64];
        let mut col = Column {
            r: self,
            f,
            c,
            dir,
            k,
            inv_k: self.col_inv_k[c],
            cov: Coverage {
                bottom: self.config.height as usize,
                mask: &mut words[..(self.config.height as usize).div_ceil(64)],
                floating: false,
            },
            rgb,
        };

        // The ray ends at its length or where it leaves the world.
        let t_world = axis_exit(step_x, delta_x, f.u, sw).min(axis_exit(step_y, delta_y, f.v, sh));
        let t_limit = f.t_limit.min(t_world);

        let mut ix = f.u as i32;
        let mut iy = f.v as i32;
        let mut t_max_x = next_boundary(ix, step_x, delta_x, f.u);
        let mut t_max_y = next_boundary(iy, step_y, delta_y, f.v);
        // Outward normal of the face the ray entered the current cell through (−x, +x, −y, +y).
        let mut face;
        // The camera's own cell: only its ground (whatever stands there is around the camera).
        let (mut t_in, mut z_in);
        {
            let x_cross = t_max_x < t_max_y;
            let t_out = fmin(if x_cross { t_max_x } else { t_max_y }, t_limit);
            let z_out = surface(t_out);
            let num = z_out - f.eye;
            if num >= col.next() * t_out * res {
                let cell = scene.cells[scene.tile_index(ix as usize, iy as usize)];
                col.paint_ground(cell, num, 0.0, t_out * res);
                if col.done() {
                    return;
                }
            }
            if t_out >= t_limit {
                col.finish(t_out * res, z_out - f.eye);
                return;
            }
            if x_cross {
                ix += step_x;
                t_max_x += delta_x;
                face = if step_x > 0 { 0 } else { 1 };
            } else {
                iy += step_y;
                t_max_y += delta_y;
                face = if step_y > 0 { 2 } else { 3 };
            }
            t_in = t_out;
            z_in = z_out;
        }
        // Coarse DDA over blocks; the fine one over cells runs only inside blocks that need it.
        let shift = BLOCK_SHIFT as i32;
        let (mut bx, mut by) = (ix >> shift, iy >> shift);
        let mut tb_x = block_exit(bx << shift, b, step_x, delta_x, f.u);
        let mut tb_y = block_exit(by << shift, b, step_y, delta_y, f.v);
        let (block_dx, block_dy) = (b as f32 * delta_x, b as f32 * delta_y);
        let mut fine = true;
        let block_cols = scene.block_cols as i32;
        let block_rows = scene.height.div_ceil(BLOCK) as i32;
        let (t_end, z_end) = 'march: loop {
            if t_in >= t_limit {
                break 'march (t_in, z_in);
            }
            let (bx0, by0) = (bx << shift, by << shift);
            let t_b = fmin(fmin(tb_x, tb_y), t_limit);
            let mut next = col.next();
            let bi = by as usize * scene.block_cols + bx as usize;
            let num = scene.block_top[bi] - f.eye;
            let reach = if num >= 0.0 { t_in } else { t_b };
            let visible = !self.accelerate || num >= next * reach * res;
            let flat = if self.accelerate {
                scene.block_flat[bi] - f.eye
            } else {
                f32::NAN
            };
            if visible && flat < 0.0 {
                // Flat open ground (a NaN height fails the test): where each row's ray meets
                // the plane gives its cell directly.
                col.paint_flat(flat, t_in * res, t_b * res, [bx0, by0]);
                if col.done() {
                    return;
                }
            }
            if !visible || flat < 0.0 {
                // Nothing (more) in the block can show: on to the next block.
                if t_b >= t_limit {
                    break 'march (t_limit, surface(t_limit));
                }
                if tb_x < tb_y {
                    bx += step_x;
                    tb_x += block_dx;
                    face = if step_x > 0 { 0 } else { 1 };
                } else {
                    by += step_y;
                    tb_y += block_dy;
                    face = if step_y > 0 { 2 } else { 3 };
                }
                t_in = t_b;
                z_in = surface(t_b);
                fine = false;
                if bx < 0 || by < 0 || bx >= block_cols || by >= block_rows {
                    break 'march (t_in, z_in);
                }
                continue 'march;
            }
            if !fine {
                // Enter the block's cells where the ray enters the block.
                let (pu, pv) = (f.u + t_in * dx, f.v + t_in * dy);
                ix = imin(imax(pu as i32, bx0), imin(bx0 + b, sw) - 1);
                iy = imin(imax(pv as i32, by0), imin(by0 + b, sh) - 1);
                t_max_x = fmax(next_boundary(ix, step_x, delta_x, f.u), t_in);
                t_max_y = fmax(next_boundary(iy, step_y, delta_y, f.v), t_in);
            }
            // Cell by cell through the block. Away from the world's edge a ray cannot leave
            // the world before it leaves the block (give or take a cell of rounding).
            let interior = bx0 >= b && by0 >= b && bx0 + 2 * b <= sw && by0 + 2 * b <= sh;
            loop {
                let i = scene.tile_index(ix as usize, iy as usize);
                let [height, crown] = scene.solids[i];
                let x_cross = t_max_x < t_max_y;
                let t_out = if x_cross { t_max_x } else { t_max_y };
                let z_out = edge_z(i, ix, iy, x_cross, t_out);
                let d_in = t_in * res;
                let d_out = t_out * res;
                if height == 0 {
                    let num = z_out - f.eye;
                    if num >= next * d_out {
                        col.paint_ground(scene.cells[i], num, d_in, d_out);
                        if col.done() {
                            return;
                        }
                        next = col.next();
                    }
                } else {
                    let top = z_in + height as f32 - f.eye;
                    let reach = if top >= 0.0 { d_in } else { d_out };
                    if crown == 0 {
                        if top >= next * reach {
                            col.paint_object(scene.cells[i], height, z_in, face, d_in, d_out);
                            if col.done() {
                                return;
                            }
                            next = col.next();
                        }
                    } else {
                        let cell = scene.cells[i];
                        if top >= next * reach {
                            let under = z_in + crown as f32 - f.eye;
                            col.paint_crown(scene.tints[i], top, under, face, d_in, d_out);
                            if col.done() {
                                return;
                            }
                            next = col.next();
                        }
                        // Ground under the crown, up to the trunk if the ray meets it.
                        let trunk = if cell.class == shade::TREE {
                            let radius = scene::trunk_radius(height as f32) / res;
                            trunk_hit(f, dir, ix, iy, radius)
                        } else {
                            None
                        };
                        let (d_ground, z_ground) = match trunk {
                            Some((t, _)) => {
                                let t = fmin(fmax(t, t_in), t_out);
                                (t * res, surface(t))
                            }
                            None => (d_out, z_out),
                        };
                        let num = z_ground - f.eye;
                        if num >= next * d_ground {
                            col.paint_ground(cell, num, d_in, d_ground);
                            if col.done() {
                                return;
                            }
                            next = col.next();
                        }
                        if let Some((_, normal)) = trunk
                            && top >= next * d_ground
                        {
                            let light = scene.ambient
                                + (normal[0] * scene.sun_side[0] + normal[1] * scene.sun_side[1])
                                    .max(0.0);
                            let along = (normal[1].atan2(normal[0]) + core::f32::consts::PI)
                                * scene::trunk_radius(height as f32);
                            col.paint_side(cell, height, z_in, along, light, d_ground);
                            if col.done() {
                                return;
                            }
                            next = col.next();
                        }
                    }
                }
                if x_cross {
                    ix += step_x;
                    t_max_x += delta_x;
                    face = if step_x > 0 { 0 } else { 1 };
                } else {
                    iy += step_y;
                    t_max_y += delta_y;
                    face = if step_y > 0 { 2 } else { 3 };
                }
                if !interior && (ix < 0 || ix >= sw || iy < 0 || iy >= sh) {
                    break 'march (t_out, z_out);
                }
                t_in = t_out;
                z_in = z_out;
                if t_out >= t_b {
                    // Left the block or reached the ray's end: on to the next block; keep the
                    // cell walk if it agrees with the block walk (it may not, by rounding).
                    if tb_x < tb_y {
                        bx += step_x;
                        tb_x += block_dx;
                    } else {
                        by += step_y;
                        tb_y += block_dy;
                    }
                    fine = ix >> shift == bx && iy >> shift == by;
                    if bx < 0 || by < 0 || bx >= block_cols || by >= block_rows {
                        break 'march (t_in, z_in);
                    }
                    continue 'march;
                }
            }
        };
        col.finish(t_end * res, z_end - f.eye);
    }
}

/// Rows of one image column already filled: all rows from `bottom` down, plus (when
/// `floating`) the rows set in `mask`, filled by crowns that float above open ground.
struct Coverage<'m> {
    bottom: usize,
    mask: &'m mut [u64],
    floating: bool,
}

impl Coverage<'_> {
    #[inline(always)]
    fn covered(&self, r: usize) -> bool {
        self.floating && (self.mask[r >> 6] >> (r & 63)) & 1 != 0
    }

    #[inline(always)]
    fn set(&mut self, r: usize) {
        self.mask[r >> 6] |= 1 << (r & 63);
        self.floating = true;
    }

    /// Moves `bottom` up past rows already filled, so that `bottom − 1` is the lowest free row.
    #[inline(always)]
    fn settle(&mut self) {
        if self.floating {
            while self.bottom > 0 && self.covered(self.bottom - 1) {
                self.bottom -= 1;
            }
        }
    }
}

/// One column being painted front to back.
struct Column<'a, 'm> {
    r: &'a Renderer,
    f: &'a Frame<'a>,
    c: usize,
    dir: [f32; 2],
    /// Row slope factor of this column (`row_t · k` is a row's slope) and its inverse.
    k: f32,
    inv_k: f32,
    cov: Coverage<'m>,
    rgb: &'a mut [u8],
}

impl Column<'_, '_> {
    /// Slope of the lowest free row.
    #[inline(always)]
    fn next(&self) -> f32 {
        self.r.row_t[self.cov.bottom - 1] * self.k
    }

    #[inline(always)]
    fn done(&self) -> bool {
        self.cov.bottom == 0
    }

    /// Slope of row `r`.
    #[inline(always)]
    fn slope(&self, r: usize) -> f32 {
        self.r.row_t[r] * self.k
    }

    /// Distance at which row `r`'s ray reaches height `num` relative to the eye.
    #[inline(always)]
    fn hit(&self, r: usize, num: f32) -> f32 {
        num * self.inv_k * self.r.row_inv_t[r]
    }

    #[inline(always)]
    fn put(&mut self, r: usize, colour: [f32; 3], d: f32) {
        self.r.put(self.rgb, r, self.c, colour, d);
    }

    /// Ground pixel of `cell` for row `r` hitting the ground at distance `d`.
    #[inline(always)]
    fn ground(&mut self, r: usize, cell: CellStyle, d: f32, foot_k: f32) {
        let f = self.f;
        let inv_res = f.inv_res;
        let (wx, wy) = (f.x + d * self.dir[0], f.y + d * self.dir[1]);
        let (cu, cv) = (wx * inv_res + 0.5, wy * inv_res + 0.5);
        let col = shade::ground_pixel(
            cell.class,
            cell.flags,
            cell.colour(),
            wx,
            wy,
            shade::fract(cu),
            shade::fract(cv),
            d,
            self.dir,
            d * d * foot_k,
            f.scene.salt,
        );
        self.put(r, col, d);
    }

    /// Ground length per row at distance d is `d² · foot_k` for ground `num` below the eye.
    #[inline(always)]
    fn foot_k(&self, num: f32) -> f32 {
        self.r.row_dt * self.k / num.abs().max(0.1)
    }

    /// Rows whose rays meet a flat, object-free block's ground plane (`num` metres relative to
    /// the eye, negative) between `d_in` and `d_out`; `block` is its first cell.
    #[inline(always)]
    fn paint_flat(&mut self, num: f32, d_in: f32, d_out: f32, block: [i32; 2]) {
        let scene = self.f.scene;
        let inv_res = self.f.inv_res;
        let b = BLOCK as i32;
        let hi = [
            (block[0] + b).min(scene.width as i32) - 1,
            (block[1] + b).min(scene.height as i32) - 1,
        ];
        let foot_k = self.foot_k(num);
        while self.cov.bottom > 0 {
            let r = self.cov.bottom - 1;
            if num < self.slope(r) * d_out {
                break;
            }
            if !self.cov.covered(r) {
                let d = self.hit(r, num).max_min(d_in, d_out);
                let (wx, wy) = (self.f.x + d * self.dir[0], self.f.y + d * self.dir[1]);
                let cx = imin(imax(shade::ifloor(wx * inv_res + 0.5), block[0]), hi[0]);
                let cy = imin(imax(shade::ifloor(wy * inv_res + 0.5), block[1]), hi[1]);
                let cell = scene.cells[scene.tile_index(cx as usize, cy as usize)];
                self.ground(r, cell, d, foot_k);
            }
            self.cov.bottom = r;
        }
        self.cov.settle();
    }

    /// Rows a ground cell covers (its surface `num` metres relative to the eye at its far edge
    /// `d_out`).
    #[inline(always)]
    fn paint_ground(&mut self, cell: CellStyle, num: f32, d_in: f32, d_out: f32) {
        let foot_k = self.foot_k(num);
        while self.cov.bottom > 0 {
            let r = self.cov.bottom - 1;
            let s = self.slope(r);
            if num < s * d_out {
                break;
            }
            if !self.cov.covered(r) {
                let d = if s != 0.0 {
                    self.hit(r, num).max_min(d_in, d_out)
                } else {
                    d_out
                };
                self.ground(r, cell, d, foot_k);
            }
            self.cov.bottom = r;
        }
        self.cov.settle();
    }

    /// Rows the vertical side of an object standing on ground at `z_foot` covers, `d` away,
    /// `along` metres along the side, lit by `light`.
    #[inline(always)]
    fn paint_side(
        &mut self,
        cell: CellStyle,
        height: u8,
        z_foot: f32,
        along: f32,
        light: f32,
        d: f32,
    ) {
        let f = self.f;
        let h = height as f32;
        let num = z_foot + h - f.eye;
        let base = cell.colour();
        let salt = f.scene.salt;
        let inv_h = 1.0 / h;
        while self.cov.bottom > 0 {
            let r = self.cov.bottom - 1;
            let s = self.slope(r);
            if num < s * d {
                break;
            }
            if !self.cov.covered(r) {
                let rel = (f.eye + s * d - z_foot).clamp(0.0, h);
                let col = shade::side_pixel(cell.class, base, h, inv_h, rel, along, light, salt);
                self.put(r, col, d);
            }
            self.cov.bottom = r;
        }
        self.cov.settle();
    }

    /// Rows an object standing on the ground covers: its side facing the camera (at the entry
    /// distance `d_in`), then its top if that is below the eye.
    #[inline(always)]
    fn paint_object(
        &mut self,
        cell: CellStyle,
        height: u8,
        z_foot: f32,
        face: usize,
        d_in: f32,
        d_out: f32,
    ) {
        let f = self.f;
        let h = height as f32;
        let num = z_foot + h - f.eye;
        let base = cell.colour();
        let salt = f.scene.salt;
        if num >= self.next() * d_in {
            let along = if face < 2 {
                f.y + d_in * self.dir[1]
            } else {
                f.x + d_in * self.dir[0]
            };
            self.paint_side(cell, height, z_foot, along, f.scene.face_light[face], d_in);
        }
        if num < 0.0 {
            while self.cov.bottom > 0 {
                let r = self.cov.bottom - 1;
                let s = self.slope(r);
                if num < s * d_out {
                    break;
                }
                if !self.cov.covered(r) {
                    let d = if s < 0.0 {
                        self.hit(r, num).max_min(d_in, d_out)
                    } else {
                        d_out
                    };
                    let (wx, wy) = (f.x + d * self.dir[0], f.y + d * self.dir[1]);
                    let col = shade::top_pixel(cell.class, base, wx, wy, salt);
                    self.put(r, col, d);
                }
                self.cov.bottom = r;
            }
            self.cov.settle();
        }
    }

    /// Rows a crown slab covers: from `under` to `top` metres relative to the eye, between
    /// `d_in` and `d_out`: its side at `d_in`, its underside when above
    /// the eye, its top when below.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn paint_crown(&mut self, tint: u8, top: f32, under: f32, face: usize, d_in: f32, d_out: f32) {
        let f = self.f;
        let salt = f.scene.salt;
        // Slope interval the slab spans, and that of its side.
        let (inv_in, inv_out) = (1.0 / d_in, 1.0 / d_out);
        let side_lo = under * inv_in;
        let side_hi = top * inv_in;
        let lo = if under > 0.0 {
            under * inv_out
        } else {
            side_lo
        };
        let hi = if top > 0.0 { side_hi } else { top * inv_out };
        // Rows are evenly spaced in slope / k: row r's axis slope is row_t[0] − r · dt.
        let (t0, inv_dt) = (self.r.row_t[0], 1.0 / self.r.row_dt);
        let r_first = (-shade::ifloor(-(t0 - hi * self.inv_k) * inv_dt)).max(0) as usize;
        let r_last = shade::ifloor((t0 - lo * self.inv_k) * inv_dt);
        if r_last < 0 {
            return;
        }
        let r_last = (r_last as usize).min(self.cov.bottom - 1);
        if r_first > r_last {
            return;
        }
        // Free rows of [r_first, r_last], a 64-row word at a time.
        let (w_first, w_last) = (r_first >> 6, r_last >> 6);
        let free_in = |cov: &Coverage, w: usize| -> u64 {
            let lo = if w == w_first { r_first & 63 } else { 0 };
            let hi = if w == w_last { r_last & 63 } else { 63 };
            let range = (u64::MAX << lo) & (u64::MAX >> (63 - hi));
            if cov.floating {
                range & !cov.mask[w]
            } else {
                range
            }
        };
        if (w_first..w_last + 1).all(|w| free_in(&self.cov, w) == 0) {
            return;
        }
        let base = shade::crown_colour(tint);
        let h = top - under;
        let inv_h = 1.0 / h.max(0.5);
        let along = if face < 2 {
            f.y + d_in * self.dir[1]
        } else {
            f.x + d_in * self.dir[0]
        };
        let light = f.scene.face_light[face];
        for w in w_first..w_last + 1 {
            let mut free = free_in(&self.cov, w);
            while free != 0 {
                let r = (w << 6) + free.trailing_zeros() as usize;
                free &= free - 1;
                let s = self.slope(r);
                if s < lo || s > hi {
                    continue;
                }
                if s < side_lo {
                    let d = self.hit(r, under).max_min(d_in, d_out);
                    let (wx, wy) = (f.x + d * self.dir[0], f.y + d * self.dir[1]);
                    let col = shade::crown_under_pixel(base, wx, wy, salt);
                    self.put(r, col, d);
                } else if s > side_hi {
                    let d = self.hit(r, top).max_min(d_in, d_out);
                    let (wx, wy) = (f.x + d * self.dir[0], f.y + d * self.dir[1]);
                    let col = shade::top_pixel(shade::CANOPY, base, wx, wy, salt);
                    self.put(r, col, d);
                } else {
                    let rel = (s * d_in - under).clamp(0.0, h);
                    let col =
                        shade::side_pixel(shade::CANOPY, base, h, inv_h, rel, along, light, salt);
                    self.put(r, col, d_in);
                }
                self.cov.set(r);
            }
        }
        self.cov.settle();
    }

    /// Fills the rows no surface covered: flat land at `num` metres relative to the eye from
    /// `d_end` on, then sky.
    fn finish(&mut self, d_end: f32, num: f32) {
        for r in 0..self.cov.bottom {
            if self.cov.covered(r) {
                continue;
            }
            let s = self.slope(r);
            if num < 0.0 && s < 0.0 {
                let d = self.hit(r, num).max(d_end);
                self.put(r, DISTANT_LAND, d);
            } else {
                let sky = if self.k == 1.0 {
                    self.r.sky_rows[r]
                } else {
                    shade::sky(s).map(to_byte)
                };
                let i = 3 * (r * self.r.config.width as usize + self.c);
                self.rgb[i..i + 3].copy_from_slice(&sky);
            }
        }
    }
}

/// Most image rows a renderer supports (the coverage mask of a column lives on the stack).
const MAX_HEIGHT: usize = 4096;

/// Haze lookup-table steps over four times the ray length.
const HAZE_STEPS: usize = 4096;

/// A colour channel in [0, 1] (clamped) as a byte, rounded to nearest: adding 2²³ puts the
/// integer part in the low mantissa bits, cheaper than a saturating float-to-int cast.
#[inline(always)]
fn to_byte(v: f32) -> u8 {
    (fmin(fmax(v * 255.0, 0.0), 255.0) + 8_388_608.0).to_bits() as u8
}

/// Where a ray from the frame's camera along `dir` meets the round trunk of radius `radius`
/// (cell units) centred in cell (ix, iy): ray distance (cell units) and the trunk's outward
/// unit normal there; None if it passes beside it.
#[inline(always)]
fn trunk_hit(f: &Frame, dir: [f32; 2], ix: i32, iy: i32, radius: f32) -> Option<(f32, [f32; 2])> {
    let (ox, oy) = (ix as f32 + 0.5 - f.u, iy as f32 + 0.5 - f.v);
    let along = ox * dir[0] + oy * dir[1];
    let perp = ox * dir[1] - oy * dir[0];
    if perp.abs() > radius {
        return None;
    }
    let t = along - (radius * radius - perp * perp).sqrt();
    let inv = 1.0 / radius;
    Some((t, [(t * dir[0] - ox) * inv, (t * dir[1] - oy) * inv]))
}

/// Clamping of hit distances to a cell's span.
trait MaxMin {
    fn max_min(self, lo: Self, hi: Self) -> Self;
}

impl MaxMin for f32 {
    #[inline(always)]
    fn max_min(self, lo: f32, hi: f32) -> f32 {
        fmin(fmax(self, lo), hi)
    }
}

/// Step direction and DDA increment (cell units) along one axis.
#[inline(always)]
fn axis_step(d: f32) -> (i32, f32) {
    if d > 0.0 {
        (1, 1.0 / d)
    } else if d < 0.0 {
        (-1, -1.0 / d)
    } else {
        (0, f32::INFINITY)
    }
}

/// Ray distance (cell units) to the far boundary of cell `i` along an axis, for a ray
/// starting at `p` stepping `step` with DDA increment `delta`.
#[inline(always)]
fn next_boundary(i: i32, step: i32, delta: f32, p: f32) -> f32 {
    match step {
        1 => ((i + 1) as f32 - p) * delta,
        -1 => (p - i as f32) * delta,
        _ => f32::INFINITY,
    }
}

/// Ray distance (cell units) to where a ray from `p` leaves [0, n) along an axis.
#[inline(always)]
fn axis_exit(step: i32, delta: f32, p: f32, n: i32) -> f32 {
    match step {
        1 => (n as f32 - p) * delta,
        -1 => p * delta,
        _ => f32::INFINITY,
    }
}

/// `min` / `max` as one compare-and-select each (no NaN handling: never given NaN here).
#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

#[inline(always)]
fn imin(a: i32, b: i32) -> i32 {
    if a < b { a } else { b }
}

#[inline(always)]
fn imax(a: i32, b: i32) -> i32 {
    if a > b { a } else { b }
}

/// Ray distance to the far boundary of the block starting at cell `i0` (edge `b` cells), for a
/// ray starting at `p` stepping `step` with DDA increment `delta` = 1 / |direction|.
#[inline(always)]
fn block_exit(i0: i32, b: i32, step: i32, delta: f32, p: f32) -> f32 {
    match step {
        1 => ((i0 + b) as f32 - p) * delta,
        -1 => (p - i0 as f32) * delta,
        _ => f32::INFINITY,
    }
}

#[cfg(test)]
mod tests;
