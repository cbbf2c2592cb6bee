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

mod io;
mod model;
mod preview;

pub use io::{
    COVER_FILE, ClassEntry, ELEVATION_FILE, ELEVATION_STEP_M, ElevationRef, HEIGHTS_FILE, ImageRef,
    META_FILE, WORLD_FORMAT, WORLD_FORMAT_VERSION, WorldMeta, load, load_metadata, save,
    save_with_config,
};
pub use model::{LandCover, MAX_WORLD_SIDE, World, WorldSummary};
pub use preview::{preview_image, preview_png};

use std::path::{Path, PathBuf};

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
    #[error("{}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A PNG could not be decoded (corrupt, truncated, not a PNG) or encoded.
    #[error("{}: not a valid PNG", path.display())]
    Png {
        /// The image file.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: image::ImageError,
    },
    /// `world.json` is not valid JSON or lacks / mistypes a field.
    #[error("{}: invalid world metadata JSON", path.display())]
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

#[cfg(test)]
mod tests;
