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
//! the camera stands its [`camera_height`](fitam_core::camera::CameraIntrinsics::camera_height)
//! above that surface. Past the last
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
//! the frame seed. A [`Season`] shifts the palette ([`SceneStyle::palette`]: colour gains per
//! cover, seeded snow on open ground, crown foliage, sky and haze) without touching geometry;
//! summer is the original palette, byte for byte.
//!
//! # Geometry
//! Column `c`'s centre looks along `left_yaw − offset(c)` with fitam-core's
//! [`CameraModel::column_offset`](fitam_core::camera::CameraModel::column_offset) (the formula
//! [`SliceLayout`](fitam_core::SliceLayout) uses): `2π(c + ½)/W` for the panorama,
//! `fov/2 − atan((W/2 − c − ½)/f)` for the forward camera, and
//! `left_yaw = CameraModel::left_yaw(pose.yaw)` (the panorama's column 0 looks along the pose
//! yaw, a forward camera's axis along it). Rows are evenly spaced in the tangent of elevation,
//! row 0 at the top ([`CameraRows`](fitam_core::camera::CameraRows)). The renderer evaluates
//! both with std's trigonometry ([`StdTrig`]), the core with `libm`: for a forward camera the
//! two differ in the last bit for under 1 % of the columns.

mod column;
mod config;
pub mod demo;
mod image;
mod march;
mod scene;
mod season;
mod shade;

pub use self::config::{PanoramaConfig, PanoramaConfigError};
pub use self::image::Image;
pub use self::scene::{Scene, SceneError, SceneStyle};
pub use self::season::{CoverShift, Palette, PaletteError, Season, UnknownSeason};

use core::f64::consts::TAU;

use fitam_core::Pose;
use fitam_core::camera::{CameraModel, StdTrig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use self::march::{fmax, fmin};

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
    #[error(
        "camera position ({x}, {y}) m lies outside the world ({}..{} × {}..{} m)",
        bounds[0], bounds[1], bounds[2], bounds[3]
    )]
    OutsideWorld {
        /// East, m.
        x: f32,
        /// North, m.
        y: f32,
        /// The world's extent, `[x_min, x_max, y_min, y_max]` in metres (cells are centred on
        /// multiples of the resolution, so it starts half a cell below 0; the ends are open).
        bounds: [f32; 4],
    },
}

/// A camera with its per-column ray directions and per-row slopes precomputed; reuse it for
/// every frame of the same [`PanoramaConfig`]. Rendering takes `&self` and is single-threaded,
/// so one renderer can serve several threads rendering different frames.
#[derive(Debug, Clone)]
pub struct Renderer {
    config: PanoramaConfig,
    /// Clockwise angle of each column centre from the left edge, f32: fitam-core's
    /// `CameraModel::column_offset`, as SliceLayout's, but with std's trigonometry.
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
        let camera = config.camera;
        let w = camera.width as usize;
        let h = camera.height as usize;
        let mut offsets = Vec::with_capacity(w);
        let mut col_k = Vec::with_capacity(w);
        for c in 0..w {
            let u = c as f32 + 0.5;
            offsets.push(camera.column_offset::<StdTrig>(u));
            // cos 0 = 1 for every panorama column.
            col_k.push(
                camera
                    .model
                    .column_axis_angle::<StdTrig>(camera.width, u)
                    .cos(),
            );
        }
        let offset_rot = match camera.model {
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
        let rows = camera.rows::<StdTrig>();
        let dt = rows.row_dt();
        let row_t: Vec<f32> = (0..h).map(|r| rows.slope_of_row(r as f32 + 0.5)).collect();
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
    /// [`CameraModel::left_yaw`](fitam_core::camera::CameraModel::left_yaw).
    pub fn left_yaw(&self, camera_yaw: f32) -> f32 {
        self.config.camera.left_yaw(camera_yaw)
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
            let r = scene.resolution;
            return Err(RenderError::OutsideWorld {
                x: pose.x,
                y: pose.y,
                bounds: [
                    -0.5 * r,
                    (scene.width as f32 - 0.5) * r,
                    -0.5 * r,
                    (scene.height as f32 - 0.5) * r,
                ],
            });
        }
        out.resize(self.config.camera.width, self.config.camera.height);
        let ground = scene.surface(u, v);
        let frame = Frame {
            scene,
            x: pose.x,
            y: pose.y,
            u,
            v,
            eye: ground + self.config.camera.camera_height,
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
    fn put(&self, rgb: &mut [u8], r: usize, c: usize, colour: [f32; 3], d: f32, haze: [f32; 3]) {
        let f = self.haze(d);
        let i = 3 * (r * self.config.camera.width as usize + c);
        // Four lanes (the fourth unused) so that LLVM keeps the blend in one SSE register.
        let c4 = [colour[0], colour[1], colour[2], 0.0];
        let sky = [haze[0], haze[1], haze[2], 0.0];
        let mut out = [0u8; 4];
        for k in 0..4 {
            out[k] = to_byte(c4[k] + (sky[k] - c4[k]) * f);
        }
        rgb[i..i + 3].copy_from_slice(&out[..3]);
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

#[cfg(test)]
mod tests;
