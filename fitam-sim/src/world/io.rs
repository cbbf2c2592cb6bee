//! The on-disk format of a world (see the [module docs](super)): saving and loading, with
//! errors that name the file.

use std::fs;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageEncoder, ImageFormat, ImageReader};
use serde::{Deserialize, Serialize};

use super::{LandCover, MAX_WORLD_SIDE, World, WorldError};
use crate::worldgen::WorldConfig;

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

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> WorldError + '_ {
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
pub(super) fn elevation_quantisation(e: &[f32]) -> (f32, f32) {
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

pub(super) fn write_png(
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

pub(super) fn pixel_format(path: &Path, expected: &'static str, img: &DynamicImage) -> WorldError {
    WorldError::PixelFormat {
        path: path.to_owned(),
        expected,
        found: format!("{:?}", img.color()),
    }
}

/// Decodes the PNG at `path` after checking from its header that it is `w × h`.
pub(super) fn read_png(path: &Path, w: usize, h: usize) -> Result<DynamicImage, WorldError> {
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
