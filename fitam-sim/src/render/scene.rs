//! A world prepared for rendering: one packed style record per cell, terrain corner heights and
//! the lighting of object faces. Built once per world, shared by every frame.

use super::season::{Palette, PaletteError};
use super::shade::{self, CENTRE, EDGE_E, EDGE_N, EDGE_S, EDGE_W, ROW_DIR_SHIFT};
use crate::world::{LandCover, World};
use rayon::prelude::*;

/// Scene-wide appearance: the sun, tree crowns, the texture seed and the season's palette.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneStyle {
    /// Direction towards the sun, radians, yaw convention (0 along +x, counter-clockwise).
    pub sun_azimuth: f32,
    /// Sun elevation above the horizon, radians, in (0, π/2].
    pub sun_elevation: f32,
    /// Give each tree a cone-shaped crown a few metres wide (radius 0.22 × height, clamped to
    /// 1.2–4.5 m) from max(2 m, 0.3 × height) up, over the one-cell trunk; one sees under it
    /// at eye level. Off: trees are one-cell columns.
    pub tree_crowns: bool,
    /// Seed of the procedural textures (the same world with another seed looks slightly
    /// different: field parcels, building colours, mottling).
    pub texture_seed: u64,
    /// Colours of the season (see [`Season`](super::Season)); the default is summer, the
    /// original palette. The snow patches are seeded by `texture_seed`.
    pub palette: Palette,
}

impl Default for SceneStyle {
    fn default() -> Self {
        Self {
            sun_azimuth: -2.2,
            sun_elevation: 0.7,
            tree_crowns: true,
            texture_seed: 0,
            palette: Palette::summer(),
        }
    }
}

/// Why a world could not be prepared for rendering.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// The world has no cells.
    #[error("the world has no cells ({width} × {height})")]
    Empty {
        /// World width.
        width: usize,
        /// World height.
        height: usize,
    },
    /// A per-cell vector does not hold `width × height` entries.
    #[error("world.{field} has {actual} entries, expected width × height = {expected}")]
    LengthMismatch {
        /// `"cover"`, `"object_height"` or `"elevation"`.
        field: &'static str,
        /// width × height.
        expected: usize,
        /// Its length.
        actual: usize,
    },
    /// The cell size is not a positive finite number.
    #[error("world.resolution = {0} is not a positive finite number of metres")]
    BadResolution(f32),
    /// A terrain height is NaN or infinite.
    #[error("world.elevation[{index}] = {value} is not finite")]
    ElevationNotFinite {
        /// Row-major cell index.
        index: usize,
        /// The value.
        value: f32,
    },
    /// The sun elevation is outside (0, π/2] or the azimuth is not finite.
    #[error("sun elevation {elevation} / azimuth {azimuth} out of range")]
    BadSun {
        /// Elevation, radians.
        elevation: f32,
        /// Azimuth, radians.
        azimuth: f32,
    },
    /// A palette field is out of range.
    #[error("scene style")]
    Palette(#[from] PaletteError),
}

/// The underside and colour of the crown slab over a cell: the slab spans `base` to the cell's
/// height above its ground; `base == 0` means no crown (the cell's solid, if any, stands on
/// the ground).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Crown {
    /// Underside of the crown above the ground, metres (≥ 2).
    pub base: u8,
    /// Foliage tint, 0 dark … 255 light.
    pub tint: u8,
}

/// Terrain heights at the corners of every cell, stored with the cell (tiled like it) so that
/// a ray reads one record per cell; the surface inside a cell is the bilinear blend of its
/// corners. Heights are `base + q · step` metres.
#[derive(Debug, Clone)]
pub(crate) struct Terrain {
    /// Corners (south-west, south-east, north-west, north-east) of each cell.
    pub quads: Vec<[u16; 4]>,
    pub base: f32,
    pub step: f32,
}

impl Terrain {
    /// The four corner heights of the cell stored at `i`, metres.
    #[inline(always)]
    pub fn quad(&self, i: usize) -> [f32; 4] {
        self.quads[i].map(|q| self.base + q as f32 * self.step)
    }
}

/// Style of one cell, 6 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub(crate) struct CellStyle {
    /// Ground colour (lit) or object material colour (unlit).
    pub rgb: [u8; 3],
    /// Land-cover id.
    pub class: u8,
    /// Height of the object standing on the cell, metres; 0 for open ground (crowns are in
    /// [`Scene::heights`] only).
    pub height: u8,
    /// Road markings / field-row direction.
    pub flags: u8,
}

impl CellStyle {
    #[inline(always)]
    pub fn colour(&self) -> [f32; 3] {
        const K: f32 = 1.0 / 255.0;
        [
            self.rgb[0] as f32 * K,
            self.rgb[1] as f32 * K,
            self.rgb[2] as f32 * K,
        ]
    }
}

fn to_u8(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| (v * 255.0 + 0.5) as u8)
}

/// A world prepared for rendering (see the module docs of [`render`](super)). Independent of
/// camera settings: one scene serves every [`Renderer`](super::Renderer) and pose.
#[derive(Debug, Clone)]
pub struct Scene {
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) resolution: f32,
    pub(crate) cells: Vec<CellStyle>,
    /// Per cell `[top, crown]`: the top of the solid on it above its ground, metres (0: open
    /// ground), and the underside of the tree crown forming that solid (0: the solid stands on
    /// the ground). Packed densely: all a ray reads of a cell while it paints nothing, so the
    /// far march stays in cache.
    pub(crate) solids: Vec<[u8; 2]>,
    /// Foliage tint of each crown cell.
    pub(crate) tints: Vec<u8>,
    /// Terrain, None on a flat world.
    pub(crate) terrain: Option<Terrain>,
    /// Lighting of object faces whose outward normal is −x, +x, −y, +y.
    pub(crate) face_light: [f32; 4],
    /// Lighting of a vertical surface with horizontal unit normal n: `ambient + max(0, n ·
    /// sun_side)` (relative to flat ground).
    pub(crate) ambient: f32,
    pub(crate) sun_side: [f32; 2],
    /// Highest solid point (terrain corner + object) of each [`BLOCK`]² block of cells,
    /// metres; `block_cols` blocks per row.
    pub(crate) block_top: Vec<f32>,
    /// Terrain height of each block that is flat (all its cell corners equal) and holds no
    /// object, NaN for every other block: rays paint such blocks row by row without stepping.
    pub(crate) block_flat: Vec<f32>,
    pub(crate) block_cols: usize,
    pub(crate) salt: u32,
    /// The palette's crown foliage (dark, light), sky and distant land.
    pub(crate) foliage: [[f32; 3]; 2],
    pub(crate) sky_horizon: [f32; 3],
    pub(crate) sky_zenith: [f32; 3],
    pub(crate) distant_land: [f32; 3],
    /// The sky is the original one, so the renderer's precomputed sky rows hold.
    pub(crate) original_sky: bool,
}

/// Edge of the coarse blocks that let rays skip terrain that cannot show, cells.
pub(crate) const BLOCK: usize = 1 << BLOCK_SHIFT;
pub(crate) const BLOCK_SHIFT: u32 = 3;

/// Default solid height of an occluding class whose cell has no object height, metres.
fn default_height(c: LandCover) -> u8 {
    match c {
        LandCover::Building => 8,
        LandCover::Tree => 10,
        LandCover::Rock | LandCover::Bush | LandCover::FallenTree => 1,
        _ => 0,
    }
}

impl Scene {
    /// Prepares `world` with the default [`SceneStyle`].
    pub fn new(world: &World) -> Result<Self, SceneError> {
        Self::with_style(world, &SceneStyle::default())
    }

    /// Prepares `world`. Occluding classes are drawn as vertical solids of their
    /// `object_height` (or, where that is 0, a class default: building 8 m, tree 10 m, rock,
    /// bush and fallen tree 1 m); `object_height` on non-occluding classes is ignored.
    pub fn with_style(world: &World, style: &SceneStyle) -> Result<Self, SceneError> {
        let (w, h) = (world.width, world.height);
        let n = w * h;
        if n == 0 {
            return Err(SceneError::Empty {
                width: w,
                height: h,
            });
        }
        if !(world.resolution.is_finite() && world.resolution > 0.0) {
            return Err(SceneError::BadResolution(world.resolution));
        }
        let check = |field, actual| {
            if actual == n {
                Ok(())
            } else {
                Err(SceneError::LengthMismatch {
                    field,
                    expected: n,
                    actual,
                })
            }
        };
        check("cover", world.cover.len())?;
        check("object_height", world.object_height.len())?;
        if let Some(e) = &world.elevation {
            check("elevation", e.len())?;
            if let Some(i) = e.iter().position(|v| !v.is_finite()) {
                return Err(SceneError::ElevationNotFinite {
                    index: i,
                    value: e[i],
                });
            }
        }
        if !(style.sun_elevation > 0.0
            && style.sun_elevation <= core::f32::consts::FRAC_PI_2
            && style.sun_azimuth.is_finite())
        {
            return Err(SceneError::BadSun {
                elevation: style.sun_elevation,
                azimuth: style.sun_azimuth,
            });
        }
        style.palette.validate()?;
        let palette = style.palette;
        let recolour = !palette.keeps_cells();
        let res = world.resolution;
        let salt = (style.texture_seed ^ (style.texture_seed >> 32)) as u32 ^ 0x5eed_f17a;

        // Lighting: Lambert with ambient, normalised so that flat ground is 1.
        let sun = [
            style.sun_azimuth.cos() * style.sun_elevation.cos(),
            style.sun_azimuth.sin() * style.sun_elevation.cos(),
            style.sun_elevation.sin(),
        ];
        const AMBIENT: f32 = 0.45;
        const DIFFUSE: f32 = 0.75;
        let flat = AMBIENT + DIFFUSE * sun[2];
        let light = |n: [f32; 3]| {
            (AMBIENT + DIFFUSE * (n[0] * sun[0] + n[1] * sun[1] + n[2] * sun[2]).max(0.0)) / flat
        };
        let face_light = [
            light([-1.0, 0.0, 0.0]),
            light([1.0, 0.0, 0.0]),
            light([0.0, -1.0, 0.0]),
            light([0.0, 1.0, 0.0]),
        ];

        let road_dist = road_distance(world);

        // Each cell's style is a pure function of the world: rows in parallel, same result.
        let mut cells = vec![CellStyle::default(); n];
        cells.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                let i = y * w + x;
                let class = world.cover[i];
                let id = class as u8;
                let (px, py) = (x as f32 * res, y as f32 * res);
                let mut flags = 0u8;
                let height = if class.occludes() {
                    match world.object_height[i] {
                        0 => default_height(class),
                        v => v,
                    }
                } else {
                    0
                };
                let mut colour = shade::cell_colour(id, px, py, salt);
                if recolour {
                    colour = palette.recolour(id, colour, px, py, salt);
                }
                match class {
                    LandCover::Road => {
                        let other = |dx: isize, dy: isize| {
                            let (nx, ny) = (x as isize + dx, y as isize + dy);
                            nx >= 0
                                && ny >= 0
                                && (nx as usize) < w
                                && (ny as usize) < h
                                && world.cover[ny as usize * w + nx as usize] != LandCover::Road
                        };
                        for (bit, dx, dy) in [
                            (EDGE_W, -1, 0),
                            (EDGE_E, 1, 0),
                            (EDGE_S, 0, -1),
                            (EDGE_N, 0, 1),
                        ] {
                            if other(dx, dy) {
                                flags |= bit;
                            }
                        }
                        let d = road_dist[i];
                        let at = |dx: isize, dy: isize| {
                            let (nx, ny) = (x as isize + dx, y as isize + dy);
                            if nx >= 0 && ny >= 0 && (nx as usize) < w && (ny as usize) < h {
                                road_dist[ny as usize * w + nx as usize]
                            } else {
                                0
                            }
                        };
                        if d >= 2
                            && [(-1, 0), (1, 0), (0, -1), (0, 1)]
                                .iter()
                                .all(|&(a, b)| at(a, b) <= d)
                        {
                            flags |= CENTRE;
                        }
                    }
                    LandCover::Field => {
                        let parcel = shade::hash2(
                            shade::ifloor(px / 60.0),
                            shade::ifloor(py / 60.0),
                            salt ^ 0xf1e1d,
                        );
                        flags |= ((parcel % 4) as u8) << ROW_DIR_SHIFT;
                    }
                    _ => {}
                }
                if let (0, Some(e)) = (height, &world.elevation) {
                    let at = |xx: usize, yy: usize| e[yy * w + xx];
                    let gx = (at((x + 1).min(w - 1), y) - at(x.saturating_sub(1), y))
                        / (res * ((x + 1).min(w - 1) - x.saturating_sub(1)).max(1) as f32);
                    let gy = (at(x, (y + 1).min(h - 1)) - at(x, y.saturating_sub(1)))
                        / (res * ((y + 1).min(h - 1) - y.saturating_sub(1)).max(1) as f32);
                    let norm = (gx * gx + gy * gy + 1.0).sqrt();
                    colour = shade::scale(colour, light([-gx / norm, -gy / norm, 1.0 / norm]));
                }
                *out = CellStyle {
                    rgb: to_u8(colour),
                    class: id,
                    height,
                    flags,
                };
            }
        });
        colour_buildings(world, &mut cells, salt);
        let mut heights: Vec<u8> = cells.iter().map(|c| c.height).collect();
        let mut crowns = vec![Crown::default(); n];
        if style.tree_crowns {
            stamp_crowns(world, &mut cells, &mut heights, &mut crowns, salt);
        }

        let corners = world.elevation.as_ref().map(|e| {
            let (cw, ch) = (w + 1, h + 1);
            let mut c = vec![0.0f32; cw * ch];
            for j in 0..ch {
                for i in 0..cw {
                    let (mut sum, mut k) = (0.0, 0.0);
                    for (cx, cy) in [
                        (i.wrapping_sub(1), j.wrapping_sub(1)),
                        (i, j.wrapping_sub(1)),
                        (i.wrapping_sub(1), j),
                        (i, j),
                    ] {
                        if cx < w && cy < h {
                            sum += e[cy * w + cx];
                            k += 1.0;
                        }
                    }
                    c[j * cw + i] = sum / k;
                }
            }
            c
        });
        // Quantised to `step` (≤ 1/256 m) above the lowest corner, and used as quantised
        // everywhere (block tables, surface), so that all agree exactly.
        let quant = corners.as_ref().map(|c| {
            let lo = c.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = c.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let step = ((hi - lo) / 65_535.0).max(1.0 / 256.0);
            let q: Vec<u16> = c.iter().map(|&v| ((v - lo) / step + 0.5) as u16).collect();
            (q, lo, step)
        });
        let corners: Option<Vec<f32>> = quant
            .as_ref()
            .map(|(q, lo, step)| q.iter().map(|&v| lo + v as f32 * step).collect());
        let terrain = quant.map(|(q, base, step)| {
            let cw = w + 1;
            let quads: Vec<[u16; 4]> = (0..n)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let k = y * cw + x;
                    [q[k], q[k + 1], q[k + cw], q[k + cw + 1]]
                })
                .collect();
            Terrain {
                quads: tiled(&quads, w, h),
                base,
                step,
            }
        });

        let block_cols = w.div_ceil(BLOCK);
        let block_rows = h.div_ceil(BLOCK);
        let mut block_top = vec![f32::NEG_INFINITY; block_cols * block_rows];
        let mut block_flat = vec![f32::NAN; block_cols * block_rows];
        let mut block_seen = vec![false; block_cols * block_rows];
        for y in 0..h {
            for x in 0..w {
                let height = heights[y * w + x];
                let (lo, hi) = match &corners {
                    Some(c) => {
                        let k = y * (w + 1) + x;
                        let q = [c[k], c[k + 1], c[k + w + 1], c[k + w + 2]];
                        (
                            q.iter().copied().fold(f32::INFINITY, f32::min),
                            q.iter().copied().fold(f32::NEG_INFINITY, f32::max),
                        )
                    }
                    None => (0.0, 0.0),
                };
                let bi = (y / BLOCK) * block_cols + x / BLOCK;
                block_top[bi] = block_top[bi].max(hi + height as f32);
                let flat_cell = height == 0 && lo == hi;
                if !block_seen[bi] {
                    block_seen[bi] = true;
                    block_flat[bi] = if flat_cell { lo } else { f32::NAN };
                } else if !(flat_cell && block_flat[bi] == lo) {
                    block_flat[bi] = f32::NAN;
                }
            }
        }

        let solids: Vec<[u8; 2]> = heights
            .iter()
            .zip(&crowns)
            .map(|(&h, c)| [h, c.base])
            .collect();
        let tints: Vec<u8> = crowns.iter().map(|c| c.tint).collect();
        let cells = tiled(&cells, w, h);
        let solids = tiled(&solids, w, h);
        let tints = tiled(&tints, w, h);
        Ok(Self {
            width: w,
            height: h,
            resolution: res,
            cells,
            solids,
            tints,
            terrain,
            face_light,
            ambient: AMBIENT / flat,
            sun_side: [DIFFUSE * sun[0] / flat, DIFFUSE * sun[1] / flat],
            block_top,
            block_flat,
            block_cols,
            salt,
            foliage: palette.foliage,
            sky_horizon: palette.sky_horizon,
            sky_zenith: palette.sky_zenith,
            distant_land: palette.distant_land,
            original_sky: palette.keeps_sky(),
        })
    }

    /// Foliage colour of a crown with the given tint, in this scene's palette.
    #[inline(always)]
    pub(crate) fn crown_colour(&self, tint: u8) -> [f32; 3] {
        shade::mix(
            self.foliage[0],
            self.foliage[1],
            tint as f32 * (1.0 / 255.0),
        )
    }

    /// Storage index of cell (x, y) in `cells`, `solids` and `tints`, which are kept in
    /// [`BLOCK`]² tiles (row-major tiles of row-major cells) so that a ray's next cells, and the
    /// neighbouring columns' rays, mostly hit cache lines already loaded.
    #[inline(always)]
    pub(crate) fn tile_index(&self, x: usize, y: usize) -> usize {
        let tile = (y >> BLOCK_SHIFT) * self.block_cols + (x >> BLOCK_SHIFT);
        (tile << (2 * BLOCK_SHIFT)) | ((y & (BLOCK - 1)) << BLOCK_SHIFT) | (x & (BLOCK - 1))
    }

    /// World width, cells.
    pub fn width(&self) -> usize {
        self.width
    }

    /// World height, cells.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Cell size, metres.
    pub fn resolution(&self) -> f32 {
        self.resolution
    }

    /// Terrain height of the rendered surface at world point (x, y) metres (0 on flat worlds;
    /// clamped to the world's edge outside it).
    pub fn ground_height(&self, x: f32, y: f32) -> f32 {
        let u = x / self.resolution + 0.5;
        let v = y / self.resolution + 0.5;
        self.surface(u, v)
    }

    /// Terrain height at corner (i, j), i ≤ width, j ≤ height (0 on a flat world).
    #[cfg(test)]
    pub(crate) fn corner(&self, i: usize, j: usize) -> f32 {
        let Some(t) = &self.terrain else { return 0.0 };
        let (x, y) = (i.min(self.width - 1), j.min(self.height - 1));
        let q = t.quad(self.tile_index(x, y));
        q[(i > x) as usize + 2 * (j > y) as usize]
    }

    /// Bilinear terrain height at grid point (u, v) in cell units (cell i spans [i, i + 1)).
    #[inline(always)]
    pub(crate) fn surface(&self, u: f32, v: f32) -> f32 {
        let Some(t) = &self.terrain else { return 0.0 };
        let u = u.clamp(0.0, self.width as f32);
        let v = v.clamp(0.0, self.height as f32);
        let i = (u as usize).min(self.width - 1);
        let j = (v as usize).min(self.height - 1);
        let (fu, fv) = (u - i as f32, v - j as f32);
        let [a, b, cc, d] = t.quad(self.tile_index(i, j));
        let lo = a + (b - a) * fu;
        let hi = cc + (d - cc) * fu;
        lo + (hi - lo) * fv
    }
}

/// A row-major `w × h` grid rearranged into [`BLOCK`]² tiles (see [`Scene::tile_index`]); the
/// padding of partial tiles holds defaults.
fn tiled<T: Copy + Default>(v: &[T], w: usize, h: usize) -> Vec<T> {
    let cols = w.div_ceil(BLOCK);
    let rows = h.div_ceil(BLOCK);
    let mut out = vec![T::default(); cols * rows * BLOCK * BLOCK];
    for y in 0..h {
        for x in 0..w {
            let tile = (y >> BLOCK_SHIFT) * cols + (x >> BLOCK_SHIFT);
            let i = (tile << (2 * BLOCK_SHIFT))
                | ((y & (BLOCK - 1)) << BLOCK_SHIFT)
                | (x & (BLOCK - 1));
            out[i] = v[y * w + x];
        }
    }
    out
}

/// City-block distance of each road cell to the nearest non-road cell (capped at 255; 0 off
/// the road; the world's border counts as road, so roads leaving the map keep their width).
fn road_distance(world: &World) -> Vec<u8> {
    let (w, h) = (world.width, world.height);
    let mut d: Vec<u8> = world
        .cover
        .iter()
        .map(|&c| if c == LandCover::Road { 255 } else { 0 })
        .collect();
    if !d.contains(&255) {
        return d;
    }
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if d[i] == 0 {
                continue;
            }
            let mut v = d[i];
            if x > 0 {
                v = v.min(d[i - 1].saturating_add(1));
            }
            if y > 0 {
                v = v.min(d[i - w].saturating_add(1));
            }
            d[i] = v;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let i = y * w + x;
            if d[i] == 0 {
                continue;
            }
            let mut v = d[i];
            if x + 1 < w {
                v = v.min(d[i + 1].saturating_add(1));
            }
            if y + 1 < h {
                v = v.min(d[i + w].saturating_add(1));
            }
            d[i] = v;
        }
    }
    d
}

/// One wall colour per 4-connected building, from the hash of its first cell.
fn colour_buildings(world: &World, cells: &mut [CellStyle], salt: u32) {
    let (w, h) = (world.width, world.height);
    let n = w * h;
    let mut seen = vec![false; n];
    let mut stack = Vec::new();
    for start in 0..n {
        if seen[start] || world.cover[start] != LandCover::Building {
            continue;
        }
        let colour = to_u8(shade::wall_colour(shade::hash2(start as i32, 0x0b1d, salt)));
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            cells[i].rgb = colour;
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if !seen[j] && world.cover[j] == LandCover::Building {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
    }
}

/// Lowest point of the crown of a tree `height` metres tall, metres.
pub(crate) fn crown_base(height: f32) -> f32 {
    (0.3 * height).max(2.0)
}

/// Trunk radius of a tree `height` metres tall, metres.
pub(crate) fn trunk_radius(height: f32) -> f32 {
    (0.018 * height).clamp(0.15, 0.45)
}

/// Crown radius of a tree `height` metres tall, metres.
fn crown_radius(height: f32) -> f32 {
    (0.22 * height).clamp(1.2, 4.5)
}

/// Puts a cone-shaped crown around every tree: each open cell within the crown radius gets a
/// floating slab from the crown base up to the cone, and its ground is shaded.
fn stamp_crowns(
    world: &World,
    cells: &mut [CellStyle],
    heights: &mut [u8],
    crowns: &mut [Crown],
    salt: u32,
) {
    let (w, h) = (world.width as isize, world.height as isize);
    let res = world.resolution;
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            if world.cover[i] != LandCover::Tree {
                continue;
            }
            let ht = heights[i] as f32;
            let base = crown_base(ht);
            let radius = crown_radius(ht);
            let reach = (radius / res) as isize;
            let tint = (shade::hash2(x as i32, y as i32, salt ^ 0xc0de) >> 24) as u8;
            if ht - base >= 1.0 {
                // The tree's own cell: a round trunk (see `trunk_radius`) under the crown.
                crowns[i] = Crown {
                    base: (base + 0.5) as u8,
                    tint,
                };
            }
            for dy in -reach..=reach {
                for dx in -reach..=reach {
                    let (nx, ny) = (x + dx, y + dy);
                    if (dx == 0 && dy == 0) || nx < 0 || ny < 0 || nx >= w || ny >= h {
                        continue;
                    }
                    let r = ((dx * dx + dy * dy) as f32).sqrt() * res;
                    let top = ht - (ht - base) * r / radius;
                    if r > radius || top - base < 1.0 {
                        continue;
                    }
                    let j = (ny * w + nx) as usize;
                    let open = (crowns[j].base > 0 && world.cover[j] != LandCover::Tree)
                        || heights[j] == 0;
                    if !open {
                        continue;
                    }
                    let (top, base) = ((top + 0.5) as u8, (base + 0.5) as u8);
                    if crowns[j].base == 0 {
                        // First crown over this cell: shade the ground under it.
                        let c = shade::scale(cells[j].colour(), 0.72);
                        cells[j].rgb = to_u8(c);
                        crowns[j] = Crown { base, tint };
                        heights[j] = top;
                    } else {
                        crowns[j].base = crowns[j].base.min(base);
                        if top > heights[j] {
                            heights[j] = top;
                            crowns[j].tint = tint;
                        }
                    }
                }
            }
        }
    }
}
