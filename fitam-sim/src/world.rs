//! Land-cover worlds: the classes, their true costs, and the world grid; summaries, the on-disk
//! format (`save` / `load`) and a colour preview. The procedural generator is in
//! [`crate::worldgen`].
//!
//! # On-disk format (a directory)
//!
//! | file | content |
//! |---|---|
//! | `world.json` | metadata ([`WorldMeta`]): size, resolution, seed and generator version (when generated), the class id table, the file table, the generator config |
//! | `world.png` | 8-bit grayscale, one pixel per cell, value = class id ([`LandCover`] discriminant) |
//! | `heights.png` | 8-bit grayscale, object height above the ground in metres (0 = none) |
//! | `elevation.png` | optional, 16-bit grayscale; elevation = `offset_m + value · scale_m` (both in `world.json`) |
//!
//! Row 0 of every PNG is the **northernmost** row (y = height − 1), so the images look like a
//! map; the world itself stores row 0 southernmost. `world.json` is written last, so a directory
//! without it is an incomplete save.
//!
//! Elevation is stored losslessly when every value lies on the grid of
//! [`ELEVATION_STEP_M`] (1/256 m, what the generator produces) within a span of 256 m; other
//! values are rounded to the nearest step (power-of-two multiples of 1/256 m for larger spans).

use std::fmt;
use std::fs;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use fitam_core::CellIndex;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageEncoder, ImageFormat, ImageReader, RgbImage};
use serde::{Deserialize, Serialize};

use crate::worldgen::WorldConfig;

/// Land-cover classes of the reference (`semantic_class_to_occ_grid_cost`), plus the obstacle
/// classes placed on top of them. Discriminants are the class ids stored in world PNGs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum LandCover {
    /// 0.2 s/m.
    Road = 0,
    /// 0.333 s/m.
    Field = 1,
    /// 0.5 s/m.
    Grass = 2,
    /// 1 s/m.
    YoungForest = 3,
    /// 2 s/m.
    Forest = 4,
    /// 4 s/m.
    Marsh = 5,
    /// 10 s/m.
    Beach = 6,
    /// Impassable, not occluding.
    Water = 7,
    /// Impassable, occluding.
    Building = 8,
    /// Impassable, occluding.
    Tree = 9,
    /// Impassable, occluding.
    Rock = 10,
    /// 10 s/m, occluding.
    Bush = 11,
    /// 10 s/m, occluding.
    FallenTree = 12,
}

impl LandCover {
    /// Every class, in id order.
    pub const ALL: [LandCover; 13] = [
        LandCover::Road,
        LandCover::Field,
        LandCover::Grass,
        LandCover::YoungForest,
        LandCover::Forest,
        LandCover::Marsh,
        LandCover::Beach,
        LandCover::Water,
        LandCover::Building,
        LandCover::Tree,
        LandCover::Rock,
        LandCover::Bush,
        LandCover::FallenTree,
    ];

    /// The class with id `id`.
    pub fn from_id(id: u8) -> Option<Self> {
        Self::ALL.get(id as usize).copied()
    }

    /// True traversal cost, s/m (+inf impassable), as in the reference.
    pub fn cost(self) -> f32 {
        match self {
            LandCover::Road => 0.2,
            LandCover::Field => 0.333,
            LandCover::Grass => 0.5,
            LandCover::YoungForest => 1.0,
            LandCover::Forest => 2.0,
            LandCover::Marsh => 4.0,
            LandCover::Beach | LandCover::Bush | LandCover::FallenTree => 10.0,
            LandCover::Water | LandCover::Building | LandCover::Tree | LandCover::Rock => {
                f32::INFINITY
            }
        }
    }

    /// Blocks the line of sight (reference: structure, buildings, trees, rocks, bushes, fallen
    /// trees; water does not).
    pub fn occludes(self) -> bool {
        matches!(
            self,
            LandCover::Building
                | LandCover::Tree
                | LandCover::Rock
                | LandCover::Bush
                | LandCover::FallenTree
        )
    }

    /// Lower-case name, as used in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            LandCover::Road => "road",
            LandCover::Field => "field",
            LandCover::Grass => "grass",
            LandCover::YoungForest => "young_forest",
            LandCover::Forest => "forest",
            LandCover::Marsh => "marsh",
            LandCover::Beach => "beach",
            LandCover::Water => "water",
            LandCover::Building => "building",
            LandCover::Tree => "tree",
            LandCover::Rock => "rock",
            LandCover::Bush => "bush",
            LandCover::FallenTree => "fallen_tree",
        }
    }
}

/// A world grid (conventions in the crate docs): land cover per cell, the height of the object
/// standing on it (0 for open ground; trees, buildings, rocks, …), and optional terrain.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Columns (east).
    pub width: usize,
    /// Rows (north).
    pub height: usize,
    /// Cell edge, metres.
    pub resolution: f32,
    /// Land cover, row-major.
    pub cover: Vec<LandCover>,
    /// Height of the object on each cell above the ground, metres (0 = none).
    pub object_height: Vec<u8>,
    /// Ground elevation per cell, metres; None for flat ground at 0 m.
    pub elevation: Option<Vec<f32>>,
}

impl World {
    /// Row-major index of `cell`, or None outside the world.
    #[inline]
    pub fn index(&self, cell: CellIndex) -> Option<usize> {
        crate::row_major_index(self.width, self.height, cell)
    }

    /// Land cover at `cell`, or None outside.
    #[inline]
    pub fn cover_at(&self, cell: CellIndex) -> Option<LandCover> {
        self.index(cell).map(|i| self.cover[i])
    }

    /// True cost at `cell` (s/m), or None outside.
    #[inline]
    pub fn cost_at(&self, cell: CellIndex) -> Option<f32> {
        self.cover_at(cell).map(LandCover::cost)
    }

    /// Ground elevation at `cell`, metres (0 on flat worlds and outside).
    #[inline]
    pub fn elevation_at(&self, cell: CellIndex) -> f32 {
        match (&self.elevation, self.index(cell)) {
            (Some(e), Some(i)) => e[i],
            _ => 0.0,
        }
    }

    /// The true cost of every cell, row-major.
    pub fn cost_grid(&self) -> Vec<f32> {
        self.cover.iter().map(|c| c.cost()).collect()
    }
}

impl LandCover {
    /// Colour of the class in [`preview_image`] (RGB).
    pub fn preview_rgb(self) -> [u8; 3] {
        match self {
            LandCover::Road => [120, 120, 120],
            LandCover::Field => [226, 205, 120],
            LandCover::Grass => [150, 200, 95],
            LandCover::YoungForest => [80, 160, 70],
            LandCover::Forest => [30, 100, 40],
            LandCover::Marsh => [110, 130, 95],
            LandCover::Beach => [238, 222, 170],
            LandCover::Water => [60, 110, 200],
            LandCover::Building => [190, 60, 50],
            LandCover::Tree => [10, 55, 20],
            LandCover::Rock => [90, 80, 75],
            LandCover::Bush => [120, 110, 40],
            LandCover::FallenTree => [110, 70, 40],
        }
    }

    /// An obstacle class placed on top of a land-cover class (tree, rock, bush, fallen tree).
    pub fn is_obstacle(self) -> bool {
        matches!(
            self,
            LandCover::Tree | LandCover::Rock | LandCover::Bush | LandCover::FallenTree
        )
    }
}

impl World {
    /// A world of `width × height` cells at `resolution` m, every cell `cover`, no objects, flat.
    pub fn filled(width: usize, height: usize, resolution: f32, cover: LandCover) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            resolution,
            cover: vec![cover; n],
            object_height: vec![0; n],
            elevation: None,
        }
    }

    /// Number of cells.
    #[inline]
    pub fn cell_count(&self) -> usize {
        self.width * self.height
    }

    /// Whether `cell` lies inside the world.
    #[inline]
    pub fn contains(&self, cell: CellIndex) -> bool {
        self.index(cell).is_some()
    }

    /// The cell of row-major index `i` (`i < cell_count()`).
    #[inline]
    pub fn cell_of(&self, i: usize) -> CellIndex {
        CellIndex::new((i % self.width) as i32, (i / self.width) as i32)
    }

    /// Sets the land cover at `cell` (ignored outside); returns whether it was inside.
    pub fn set_cover(&mut self, cell: CellIndex, cover: LandCover) -> bool {
        match self.index(cell) {
            Some(i) => {
                self.cover[i] = cover;
                true
            }
            None => false,
        }
    }

    /// Checks the invariants every consumer relies on: a non-empty grid, a finite positive
    /// resolution, and every per-cell vector of length `width · height`, finite elevations.
    pub fn validate(&self) -> Result<(), WorldError> {
        let bad = |r: String| Err(WorldError::InvalidWorld(r));
        if self.width == 0 || self.height == 0 {
            return bad(format!("empty grid {}×{}", self.width, self.height));
        }
        if self.width > MAX_WORLD_SIDE || self.height > MAX_WORLD_SIDE {
            return bad(format!(
                "grid {}×{} exceeds {MAX_WORLD_SIDE} cells per side",
                self.width, self.height
            ));
        }
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return bad(format!(
                "resolution {} m is not finite and positive",
                self.resolution
            ));
        }
        let n = self.cell_count();
        if self.cover.len() != n {
            return bad(format!(
                "cover has {} cells, expected {n}",
                self.cover.len()
            ));
        }
        if self.object_height.len() != n {
            return bad(format!(
                "object_height has {} cells, expected {n}",
                self.object_height.len()
            ));
        }
        if let Some(e) = &self.elevation {
            if e.len() != n {
                return bad(format!("elevation has {} cells, expected {n}", e.len()));
            }
            if let Some(i) = e.iter().position(|v| !v.is_finite()) {
                let c = self.cell_of(i);
                return bad(format!("elevation at ({}, {}) is {}", c.x, c.y, e[i]));
            }
        }
        Ok(())
    }

    /// Cell counts and fractions per class.
    pub fn summary(&self) -> WorldSummary {
        let mut counts = [0u64; 13];
        for c in &self.cover {
            counts[*c as usize] += 1;
        }
        let elevation_range = self.elevation.as_ref().map(|e| {
            e.iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                    (lo.min(v), hi.max(v))
                })
        });
        WorldSummary {
            width: self.width,
            height: self.height,
            resolution: self.resolution,
            counts,
            elevation_range,
        }
    }
}

/// Largest accepted side of a world, cells (64 Ki; a 5 km world at 1 m is 5000).
pub const MAX_WORLD_SIDE: usize = 1 << 16;

/// Per-class cell counts of a world ([`World::summary`]).
#[derive(Debug, Clone, PartialEq)]
pub struct WorldSummary {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Cell edge, metres.
    pub resolution: f32,
    /// Cells per class, indexed by class id.
    pub counts: [u64; 13],
    /// (min, max) ground elevation, metres, when the world has terrain.
    pub elevation_range: Option<(f32, f32)>,
}

impl WorldSummary {
    /// Fraction of the world's cells in `class` (0 for an empty world).
    pub fn fraction(&self, class: LandCover) -> f64 {
        let n: u64 = self.counts.iter().sum();
        if n == 0 {
            0.0
        } else {
            self.counts[class as usize] as f64 / n as f64
        }
    }

    /// Summed fraction of several classes.
    pub fn fraction_of(&self, classes: &[LandCover]) -> f64 {
        classes.iter().map(|&c| self.fraction(c)).sum()
    }

    /// `(class, fraction)` for every class, in id order.
    pub fn fractions(&self) -> [(LandCover, f64); 13] {
        LandCover::ALL.map(|c| (c, self.fraction(c)))
    }
}

impl fmt::Display for WorldSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}×{} cells at {} m ({:.0} m × {:.0} m)",
            self.width,
            self.height,
            self.resolution,
            self.width as f32 * self.resolution,
            self.height as f32 * self.resolution
        )?;
        for (c, frac) in self.fractions() {
            writeln!(
                f,
                "  {:<12} {:>7.3} %  ({} cells)",
                c.name(),
                100.0 * frac,
                self.counts[c as usize]
            )?;
        }
        if let Some((lo, hi)) = self.elevation_range {
            writeln!(f, "  elevation {lo:.2} … {hi:.2} m")?;
        }
        Ok(())
    }
}

/// Errors of world generation, saving and loading. File errors name the file.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// A generator configuration value is out of range.
    #[error("invalid world config: {field}: {reason}")]
    InvalidConfig {
        /// Dotted path of the offending field, e.g. `roads.main_width_m`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A `World` value breaks its invariants (see [`World::validate`]).
    #[error("inconsistent world: {0}")]
    InvalidWorld(String),
    /// Reading or writing a file or directory failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A PNG could not be decoded (corrupt, truncated, not a PNG) or encoded.
    #[error("{}: not a valid PNG: {source}", path.display())]
    Png {
        /// The image file.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: image::ImageError,
    },
    /// `world.json` is not valid JSON or lacks / mistypes a field.
    #[error("{}: invalid world metadata JSON: {source}", path.display())]
    Json {
        /// The metadata file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// `world.json` parses but its content is unusable (format, version, class table, sizes…).
    #[error("{}: {reason}", path.display())]
    Metadata {
        /// The metadata file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An image's size differs from the size in `world.json`.
    #[error(
        "{}: image is {}×{} pixels but world.json says {}×{}",
        path.display(), found.0, found.1, expected.0, expected.1
    )]
    Dimensions {
        /// The image file.
        path: PathBuf,
        /// (width, height) from `world.json`.
        expected: (u32, u32),
        /// (width, height) of the image.
        found: (u32, u32),
    },
    /// An image has the wrong pixel format (e.g. RGB where 8-bit gray is required).
    #[error("{}: pixel format is {found}, expected {expected}", path.display())]
    PixelFormat {
        /// The image file.
        path: PathBuf,
        /// Required format.
        expected: &'static str,
        /// Found format.
        found: String,
    },
    /// A pixel of the class map holds an id that is no [`LandCover`].
    #[error("{}: unknown class id {id} at cell ({x}, {y}) (PNG row {row})", path.display())]
    UnknownClass {
        /// The class-map file.
        path: PathBuf,
        /// The offending id.
        id: u8,
        /// World column of the first such pixel.
        x: usize,
        /// World row (north) of the first such pixel.
        y: usize,
        /// PNG row (0 = north) of that pixel.
        row: usize,
    },
}

impl WorldError {
    /// The file the error is about, if any.
    pub fn path(&self) -> Option<&Path> {
        match self {
            WorldError::InvalidConfig { .. } | WorldError::InvalidWorld(_) => None,
            WorldError::Io { path, .. }
            | WorldError::Png { path, .. }
            | WorldError::Json { path, .. }
            | WorldError::Metadata { path, .. }
            | WorldError::Dimensions { path, .. }
            | WorldError::PixelFormat { path, .. }
            | WorldError::UnknownClass { path, .. } => Some(path),
        }
    }
}

/// Name of the metadata file in a world directory.
pub const META_FILE: &str = "world.json";
/// Name of the class-map image in a world directory.
pub const COVER_FILE: &str = "world.png";
/// Name of the object-height image in a world directory.
pub const HEIGHTS_FILE: &str = "heights.png";
/// Name of the elevation image in a world directory.
pub const ELEVATION_FILE: &str = "elevation.png";
/// Value of `world.json`'s `format` field.
pub const WORLD_FORMAT: &str = "fitam-world";
/// Version of the directory format written by [`save`]; [`load`] accepts it and older ones.
pub const WORLD_FORMAT_VERSION: u32 = 1;
/// Elevation quantum of the generator and of `elevation.png`, metres (1/256 m).
pub const ELEVATION_STEP_M: f32 = 1.0 / 256.0;

/// One row of the class id table in `world.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassEntry {
    /// Pixel value in `world.png`.
    pub id: u8,
    /// [`LandCover::name`].
    pub name: String,
    /// True cost, s/m; `null` when impassable.
    pub cost_s_per_m: Option<f32>,
    /// Blocks the line of sight.
    pub occludes: bool,
}

/// Reference to an image in `world.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRef {
    /// File name relative to the world directory.
    pub file: String,
    /// Pixel encoding, for humans (`gray8-class-id`, `gray8-metres`, `gray16-scaled`).
    pub encoding: String,
}

/// The elevation image and its decoding: elevation = `offset_m + value · scale_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ElevationRef {
    /// File name relative to the world directory.
    pub file: String,
    /// Elevation of pixel value 0, metres.
    pub offset_m: f32,
    /// Metres per pixel step.
    pub scale_m: f32,
}

/// Content of `world.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldMeta {
    /// Always [`WORLD_FORMAT`].
    pub format: String,
    /// Directory format version ([`WORLD_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Columns (east).
    pub width: usize,
    /// Rows (north).
    pub height: usize,
    /// Cell edge, metres.
    pub resolution: f32,
    /// Generator seed, when the world was generated.
    #[serde(default)]
    pub seed: Option<u64>,
    /// [`crate::worldgen::GENERATOR_VERSION`] that produced the world, when generated.
    #[serde(default)]
    pub generator_version: Option<u32>,
    /// Always `"north-up"`: PNG row 0 is the northernmost world row.
    pub png_row_order: String,
    /// The class id table.
    pub classes: Vec<ClassEntry>,
    /// The class map.
    pub cover: ImageRef,
    /// Object heights.
    pub object_height: ImageRef,
    /// Ground elevation; `null` for flat worlds.
    #[serde(default)]
    pub elevation: Option<ElevationRef>,
    /// The full generator configuration, when generated.
    #[serde(default)]
    pub config: Option<WorldConfig>,
}

impl WorldMeta {
    /// The class id table of this build.
    pub fn class_table() -> Vec<ClassEntry> {
        LandCover::ALL
            .iter()
            .map(|&c| ClassEntry {
                id: c as u8,
                name: c.name().to_owned(),
                cost_s_per_m: c.cost().is_finite().then(|| c.cost()),
                occludes: c.occludes(),
            })
            .collect()
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> WorldError + '_ {
    move |source| WorldError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Saves `world` into directory `dir` (created if needed), without generator provenance.
/// See the module docs for the format.
pub fn save(world: &World, dir: impl AsRef<Path>) -> Result<(), WorldError> {
    save_with_config(world, None, dir)
}

/// Saves `world` into directory `dir`, recording the seed, generator version and full
/// configuration of `config` in `world.json` when given.
pub fn save_with_config(
    world: &World,
    config: Option<&WorldConfig>,
    dir: impl AsRef<Path>,
) -> Result<(), WorldError> {
    world.validate()?;
    let dir = dir.as_ref();
    fs::create_dir_all(dir).map_err(io_err(dir))?;
    let (w, h) = (world.width, world.height);

    let mut cover = Vec::with_capacity(w * h);
    let mut heights = Vec::with_capacity(w * h);
    for y in (0..h).rev() {
        let row = y * w..(y + 1) * w;
        cover.extend(world.cover[row.clone()].iter().map(|&c| c as u8));
        heights.extend_from_slice(&world.object_height[row]);
    }
    write_png(&dir.join(COVER_FILE), &cover, w, h, ExtendedColorType::L8)?;
    write_png(
        &dir.join(HEIGHTS_FILE),
        &heights,
        w,
        h,
        ExtendedColorType::L8,
    )?;
    drop((cover, heights));

    let elevation = match &world.elevation {
        None => None,
        Some(e) => {
            let (offset_m, scale_m) = elevation_quantisation(e);
            let mut bytes = Vec::with_capacity(w * h * 2);
            for y in (0..h).rev() {
                for &v in &e[y * w..(y + 1) * w] {
                    let q = ((v - offset_m) / scale_m).round().clamp(0.0, 65535.0) as u16;
                    bytes.extend_from_slice(&q.to_ne_bytes());
                }
            }
            write_png(
                &dir.join(ELEVATION_FILE),
                &bytes,
                w,
                h,
                ExtendedColorType::L16,
            )?;
            Some(ElevationRef {
                file: ELEVATION_FILE.to_owned(),
                offset_m,
                scale_m,
            })
        }
    };

    let meta = WorldMeta {
        format: WORLD_FORMAT.to_owned(),
        format_version: WORLD_FORMAT_VERSION,
        width: w,
        height: h,
        resolution: world.resolution,
        seed: config.map(|c| c.seed),
        generator_version: config.map(|_| crate::worldgen::GENERATOR_VERSION),
        png_row_order: "north-up".to_owned(),
        classes: WorldMeta::class_table(),
        cover: ImageRef {
            file: COVER_FILE.to_owned(),
            encoding: "gray8-class-id".to_owned(),
        },
        object_height: ImageRef {
            file: HEIGHTS_FILE.to_owned(),
            encoding: "gray8-metres".to_owned(),
        },
        elevation,
        config: config.cloned(),
    };
    let path = dir.join(META_FILE);
    let json = serde_json::to_string_pretty(&meta).map_err(|source| WorldError::Json {
        path: path.clone(),
        source,
    })?;
    fs::write(&path, json + "\n").map_err(io_err(&path))
}

/// (offset, scale) for a 16-bit elevation image: scale = the smallest power-of-two multiple of
/// [`ELEVATION_STEP_M`] whose 65 535 steps span the values, offset = the minimum rounded down to
/// a multiple of the scale. Values on that grid round-trip exactly.
fn elevation_quantisation(e: &[f32]) -> (f32, f32) {
    let (lo, hi) = e
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let mut scale = ELEVATION_STEP_M;
    loop {
        let offset = (lo / scale).floor() * scale;
        if ((hi - offset) / scale).round() <= 65535.0 || scale > 1.0e30 {
            return (offset, scale);
        }
        scale *= 2.0;
    }
}

fn write_png(
    path: &Path,
    buf: &[u8],
    w: usize,
    h: usize,
    color: ExtendedColorType,
) -> Result<(), WorldError> {
    let file = fs::File::create(path).map_err(io_err(path))?;
    let mut out = BufWriter::new(file);
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(buf, w as u32, h as u32, color)
        .map_err(|source| WorldError::Png {
            path: path.to_owned(),
            source,
        })?;
    out.flush().map_err(io_err(path))
}

/// Reads and checks `world.json` of directory `dir` (format, version, sizes, class table, file
/// names) without reading the images.
pub fn load_metadata(dir: impl AsRef<Path>) -> Result<WorldMeta, WorldError> {
    let path = dir.as_ref().join(META_FILE);
    let text = fs::read_to_string(&path).map_err(io_err(&path))?;
    let meta: WorldMeta = serde_json::from_str(&text).map_err(|source| WorldError::Json {
        path: path.clone(),
        source,
    })?;
    let bad = |reason: String| {
        Err(WorldError::Metadata {
            path: path.clone(),
            reason,
        })
    };
    if meta.format != WORLD_FORMAT {
        return bad(format!(
            "format is {:?}, expected {WORLD_FORMAT:?}",
            meta.format
        ));
    }
    if meta.format_version == 0 || meta.format_version > WORLD_FORMAT_VERSION {
        return bad(format!(
            "format_version {} is not supported (this build reads 1..={WORLD_FORMAT_VERSION})",
            meta.format_version
        ));
    }
    if meta.width == 0
        || meta.height == 0
        || meta.width > MAX_WORLD_SIDE
        || meta.height > MAX_WORLD_SIDE
    {
        return bad(format!(
            "size {}×{} is outside 1..={MAX_WORLD_SIDE} cells per side",
            meta.width, meta.height
        ));
    }
    if !(meta.resolution.is_finite() && meta.resolution > 0.0) {
        return bad(format!(
            "resolution {} m is not finite and positive",
            meta.resolution
        ));
    }
    if meta.png_row_order != "north-up" {
        return bad(format!(
            "png_row_order is {:?}, expected \"north-up\"",
            meta.png_row_order
        ));
    }
    for entry in &meta.classes {
        match LandCover::from_id(entry.id) {
            None => {
                return bad(format!(
                    "class table has unknown id {} ({:?})",
                    entry.id, entry.name
                ));
            }
            Some(c) if c.name() != entry.name => {
                return bad(format!(
                    "class table maps id {} to {:?}, this build to {:?}",
                    entry.id,
                    entry.name,
                    c.name()
                ));
            }
            Some(_) => {}
        }
    }
    for (what, file) in [
        ("cover", Some(&meta.cover.file)),
        ("object_height", Some(&meta.object_height.file)),
        ("elevation", meta.elevation.as_ref().map(|e| &e.file)),
    ] {
        if let Some(f) = file {
            let p = Path::new(f);
            if f.is_empty() || p.components().count() != 1 || p.is_absolute() || f == ".." {
                return bad(format!("{what}.file {f:?} must be a plain file name"));
            }
        }
    }
    if let Some(e) = &meta.elevation
        && !(e.offset_m.is_finite() && e.scale_m.is_finite() && e.scale_m > 0.0)
    {
        return bad(format!(
            "elevation offset_m {} / scale_m {} must be finite, scale positive",
            e.offset_m, e.scale_m
        ));
    }
    if let Some(cfg) = &meta.config
        && (cfg.width != meta.width
            || cfg.height != meta.height
            || cfg.resolution != meta.resolution)
    {
        return bad(format!(
            "config describes {}×{} at {} m but the world is {}×{} at {} m",
            cfg.width, cfg.height, cfg.resolution, meta.width, meta.height, meta.resolution
        ));
    }
    Ok(meta)
}

/// Loads a world saved by [`save`], validating every file: metadata, image decodability, pixel
/// format, dimensions against `world.json`, and class ids.
pub fn load(dir: impl AsRef<Path>) -> Result<World, WorldError> {
    let dir = dir.as_ref();
    let meta = load_metadata(dir)?;
    let (w, h) = (meta.width, meta.height);

    let cover_path = dir.join(&meta.cover.file);
    let ids = read_png(&cover_path, w, h)?;
    let DynamicImage::ImageLuma8(ids) = ids else {
        return Err(pixel_format(
            &cover_path,
            "8-bit grayscale (class ids)",
            &ids,
        ));
    };
    let ids = ids.into_raw();
    let mut cover = Vec::with_capacity(w * h);
    for y in 0..h {
        let row = h - 1 - y;
        for (x, &id) in ids[row * w..(row + 1) * w].iter().enumerate() {
            match LandCover::from_id(id) {
                Some(c) => cover.push(c),
                None => {
                    return Err(WorldError::UnknownClass {
                        path: cover_path,
                        id,
                        x,
                        y,
                        row,
                    });
                }
            }
        }
    }
    drop(ids);

    let heights_path = dir.join(&meta.object_height.file);
    let img = read_png(&heights_path, w, h)?;
    let DynamicImage::ImageLuma8(img) = img else {
        return Err(pixel_format(
            &heights_path,
            "8-bit grayscale (metres)",
            &img,
        ));
    };
    let raw = img.into_raw();
    let mut object_height = Vec::with_capacity(w * h);
    for y in 0..h {
        let row = h - 1 - y;
        object_height.extend_from_slice(&raw[row * w..(row + 1) * w]);
    }
    drop(raw);

    let elevation = match &meta.elevation {
        None => None,
        Some(e) => {
            let path = dir.join(&e.file);
            let img = read_png(&path, w, h)?;
            let DynamicImage::ImageLuma16(img) = img else {
                return Err(pixel_format(
                    &path,
                    "16-bit grayscale (scaled elevation)",
                    &img,
                ));
            };
            let raw = img.into_raw();
            let mut out = Vec::with_capacity(w * h);
            for y in 0..h {
                let row = h - 1 - y;
                out.extend(
                    raw[row * w..(row + 1) * w]
                        .iter()
                        .map(|&q| e.offset_m + q as f32 * e.scale_m),
                );
            }
            Some(out)
        }
    };

    let world = World {
        width: w,
        height: h,
        resolution: meta.resolution,
        cover,
        object_height,
        elevation,
    };
    world.validate()?;
    Ok(world)
}

fn pixel_format(path: &Path, expected: &'static str, img: &DynamicImage) -> WorldError {
    WorldError::PixelFormat {
        path: path.to_owned(),
        expected,
        found: format!("{:?}", img.color()),
    }
}

/// Decodes the PNG at `path` after checking from its header that it is `w × h`.
fn read_png(path: &Path, w: usize, h: usize) -> Result<DynamicImage, WorldError> {
    let open = || -> Result<ImageReader<BufReader<fs::File>>, WorldError> {
        let file = fs::File::open(path).map_err(io_err(path))?;
        Ok(ImageReader::with_format(
            BufReader::new(file),
            ImageFormat::Png,
        ))
    };
    let png_err = |source| WorldError::Png {
        path: path.to_owned(),
        source,
    };
    let found = open()?.into_dimensions().map_err(png_err)?;
    let expected = (w as u32, h as u32);
    if found != expected {
        return Err(WorldError::Dimensions {
            path: path.to_owned(),
            expected,
            found,
        });
    }
    let mut reader = open()?;
    reader.no_limits(); // size already checked against world.json
    reader.decode().map_err(png_err)
}

/// A colour rendering of the class map, north up, shaded by the terrain when there is one.
pub fn preview_image(world: &World) -> RgbImage {
    let (w, h) = (world.width, world.height);
    let mut img = RgbImage::new(w as u32, h as u32);
    for (row, pixels) in img.rows_mut().enumerate() {
        let y = h - 1 - row;
        for (x, px) in pixels.enumerate() {
            let i = y * w + x;
            let mut rgb = world.cover[i].preview_rgb();
            if let Some(e) = &world.elevation {
                // Lambert shading, light from the north-west, slopes from central differences.
                let ex = |xx: usize| e[y * w + xx];
                let ey = |yy: usize| e[yy * w + x];
                let dzdx =
                    (ex((x + 1).min(w - 1)) - ex(x.saturating_sub(1))) / (2.0 * world.resolution);
                let dzdy =
                    (ey((y + 1).min(h - 1)) - ey(y.saturating_sub(1))) / (2.0 * world.resolution);
                let (lx, ly, lz) = (-0.5f32, 0.5f32, std::f32::consts::FRAC_1_SQRT_2);
                let norm = (dzdx * dzdx + dzdy * dzdy + 1.0).sqrt();
                let shade = ((-dzdx * lx - dzdy * ly + lz) / norm).clamp(0.0, 1.0);
                let k = 0.55 + 0.6 * shade;
                rgb = rgb.map(|c| (c as f32 * k).clamp(0.0, 255.0) as u8);
            }
            *px = image::Rgb(rgb);
        }
    }
    img
}

/// Writes [`preview_image`] to `path` as an RGB PNG.
pub fn preview_png(world: &World, path: impl AsRef<Path>) -> Result<(), WorldError> {
    world.validate()?;
    let path = path.as_ref();
    let img = preview_image(world);
    write_png(
        path,
        img.as_raw(),
        world.width,
        world.height,
        ExtendedColorType::Rgb8,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("fitam-world-unit-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    fn sample_world() -> World {
        let mut w = World::filled(7, 5, 2.0, LandCover::Field);
        for (i, c) in LandCover::ALL.iter().enumerate() {
            w.cover[i] = *c;
            w.object_height[i] = (i * 3) as u8;
        }
        w.elevation = Some(
            (0..35)
                .map(|i| -3.0 + i as f32 * ELEVATION_STEP_M * 7.0)
                .collect(),
        );
        w
    }

    #[test]
    fn summary_counts_and_fractions() {
        let mut w = World::filled(10, 10, 1.0, LandCover::Grass);
        for i in 0..25 {
            w.cover[i] = LandCover::Forest;
        }
        let s = w.summary();
        assert_eq!(s.counts[LandCover::Forest as usize], 25);
        assert_eq!(s.fraction(LandCover::Forest), 0.25);
        assert_eq!(s.fraction_of(&[LandCover::Forest, LandCover::Grass]), 1.0);
        assert!(s.to_string().contains("forest"));
        assert_eq!(s.elevation_range, None);
    }

    #[test]
    fn validate_catches_inconsistent_worlds() {
        let mut w = World::filled(4, 4, 1.0, LandCover::Road);
        assert!(w.validate().is_ok());
        w.object_height.pop();
        assert!(matches!(w.validate(), Err(WorldError::InvalidWorld(_))));
        let mut w = World::filled(4, 4, 0.0, LandCover::Road);
        assert!(w.validate().is_err());
        w.resolution = 1.0;
        w.elevation = Some(vec![f32::NAN; 16]);
        assert!(w.validate().unwrap_err().to_string().contains("elevation"));
    }

    #[test]
    fn elevation_quantisation_is_exact_on_the_grid_and_close_elsewhere() {
        let (o, s) = elevation_quantisation(&[-3.0, 10.0, 250.0]);
        assert_eq!((o, s), (-3.0, ELEVATION_STEP_M));
        // 258 m > 65535 steps of 1/256 m: the next power of two.
        let (o, s) = elevation_quantisation(&[-3.0, 255.0]);
        assert_eq!((o, s), (-3.0, 2.0 * ELEVATION_STEP_M));
        // A 1000 m span needs a coarser, power-of-two scale.
        let (o, s) = elevation_quantisation(&[0.0, 1000.0]);
        assert_eq!(o, 0.0);
        assert_eq!(s, 4.0 * ELEVATION_STEP_M);
        assert!(1000.0 / s <= 65535.0);

        let dir = tmp("elev");
        let mut w = World::filled(3, 2, 1.0, LandCover::Grass);
        w.elevation = Some(vec![0.1, 0.2, 0.3, 1.0, 2.5, -0.7]);
        save(&w, &dir).unwrap();
        let back = load(&dir).unwrap();
        for (a, b) in back
            .elevation
            .unwrap()
            .iter()
            .zip(w.elevation.as_ref().unwrap())
        {
            assert!((a - b).abs() <= ELEVATION_STEP_M / 2.0, "{a} vs {b}");
        }
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn round_trip_of_every_class_and_orientation() {
        let w = sample_world();
        let dir = tmp("all");
        save(&w, &dir).unwrap();
        assert_eq!(load(&dir).unwrap(), w);
        // PNG row 0 is the northern row: cell (0, 4) is the first pixel.
        let img = image::open(dir.join(COVER_FILE)).unwrap().into_luma8();
        assert_eq!(img.get_pixel(0, 0).0[0], w.cover[4 * 7] as u8);
        assert_eq!(img.get_pixel(0, 4).0[0], w.cover[0] as u8);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn load_reports_unknown_ids_and_pixel_formats_with_the_file() {
        let w = sample_world();
        let dir = tmp("bad");
        save(&w, &dir).unwrap();
        // An id of 200 at PNG pixel (5, 1) = world cell (5, 3).
        let mut img = image::open(dir.join(COVER_FILE)).unwrap().into_luma8();
        img.put_pixel(5, 1, image::Luma([200]));
        img.save(dir.join(COVER_FILE)).unwrap();
        match load(&dir) {
            Err(WorldError::UnknownClass {
                id,
                x,
                y,
                row,
                path,
            }) => {
                assert_eq!((id, x, y, row), (200, 5, 3, 1));
                assert!(path.ends_with(COVER_FILE));
            }
            other => panic!("expected UnknownClass, got {other:?}"),
        }
        // An RGB heights.png.
        save(&w, &dir).unwrap();
        image::RgbImage::new(7, 5)
            .save(dir.join(HEIGHTS_FILE))
            .unwrap();
        let err = load(&dir).unwrap_err();
        assert!(matches!(err, WorldError::PixelFormat { .. }), "{err:?}");
        assert!(err.to_string().contains(HEIGHTS_FILE), "{err}");
        // An 8-bit elevation.png where 16-bit is required.
        save(&w, &dir).unwrap();
        image::GrayImage::new(7, 5)
            .save(dir.join(ELEVATION_FILE))
            .unwrap();
        let err = load(&dir).unwrap_err();
        assert!(matches!(err, WorldError::PixelFormat { .. }), "{err:?}");
        // Wrong size of heights.png.
        save(&w, &dir).unwrap();
        image::GrayImage::new(7, 6)
            .save(dir.join(HEIGHTS_FILE))
            .unwrap();
        match load(&dir) {
            Err(WorldError::Dimensions {
                expected, found, ..
            }) => {
                assert_eq!((expected, found), ((7, 5), (7, 6)));
            }
            other => panic!("expected Dimensions, got {other:?}"),
        }
        // A file name escaping the directory.
        save(&w, &dir).unwrap();
        let json = fs::read_to_string(dir.join(META_FILE)).unwrap();
        fs::write(
            dir.join(META_FILE),
            json.replace("\"heights.png\"", "\"../heights.png\""),
        )
        .unwrap();
        assert!(matches!(load(&dir), Err(WorldError::Metadata { .. })));
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn class_table_and_preview_colours() {
        let table = WorldMeta::class_table();
        assert_eq!(table.len(), 13);
        assert_eq!(table[7].name, "water");
        assert_eq!(table[7].cost_s_per_m, None);
        assert_eq!(table[0].cost_s_per_m, Some(0.2));
        let colours: std::collections::HashSet<[u8; 3]> =
            LandCover::ALL.iter().map(|c| c.preview_rgb()).collect();
        assert_eq!(colours.len(), 13, "two classes share a preview colour");
        let w = sample_world();
        let img = preview_image(&w);
        assert_eq!(img.dimensions(), (7, 5));
    }
}
