//! [`SliceLayout`]: image columns ↔ slices, for a panorama or a pinhole camera.

use core::f32::consts::TAU;
use core::fmt;
use core::ops::Range;

use crate::camera::Libm;
use crate::config::{CameraModel, ConfigError, PolarConfig};

/// Tolerance of [`SliceLayout::whole_panorama_columns`]: how far from a whole number of
/// columns an angle may be.
const WHOLE_COLUMNS_TOLERANCE: f32 = 1e-3;

/// Maps image columns to slices for the configured camera.
///
/// Column `c`'s centre looks `offset(c)` clockwise of the frame's left yaw: `2π(c + ½)/W` for a
/// panorama, `fov/2 − atan((W/2 − c − ½)/f)` with `f = (W/2)/tan(fov/2)` for a pinhole camera
/// ([`CameraModel::column_offset`], evaluated with the core's [`Libm`]). It
/// belongs to slice `floor(offset / Δθ)` (the last slice takes any remainder), matching
/// [`PolarGeometry`](super::PolarGeometry)'s slices for the same left yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SliceLayout {
    camera: CameraModel,
    slice_width: f32,
    slice_count: usize,
    width_px: u32,
}

/// Why a slice layout could not be made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SliceLayoutError {
    /// The polar configuration is invalid.
    Config(ConfigError),
    /// The image has fewer columns than slices.
    TooNarrow {
        /// Image width in pixels.
        width_px: u32,
        /// K.
        slice_count: usize,
    },
}

impl fmt::Display for SliceLayoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SliceLayoutError::Config(e) => write!(f, "{e}"),
            SliceLayoutError::TooNarrow {
                width_px,
                slice_count,
            } => write!(
                f,
                "image is {width_px} px wide, fewer columns than its {slice_count} slices"
            ),
        }
    }
}

impl core::error::Error for SliceLayoutError {}

impl SliceLayout {
    /// A layout for images `width_px` wide.
    pub fn new(config: &PolarConfig, width_px: u32) -> Result<Self, SliceLayoutError> {
        config.validate(1.0).map_err(SliceLayoutError::Config)?;
        let slice_count = config.slice_count();
        if (width_px as usize) < slice_count {
            return Err(SliceLayoutError::TooNarrow {
                width_px,
                slice_count,
            });
        }
        Ok(Self {
            camera: config.camera,
            slice_width: config.slice_width,
            slice_count,
            width_px,
        })
    }

    /// K.
    pub fn slice_count(&self) -> usize {
        self.slice_count
    }

    /// The frame's left yaw (the yaw [`PolarGeometry`](super::PolarGeometry) takes) for a camera looking along
    /// `camera_yaw`: the panorama's column-0 yaw is `camera_yaw` itself; a forward camera's left
    /// edge is half its FOV counter-clockwise of its axis.
    pub fn left_yaw(&self, camera_yaw: f32) -> f32 {
        self.camera.left_yaw(camera_yaw)
    }

    /// Clockwise angle of column `c`'s centre from the left edge.
    pub fn column_offset(&self, c: u32) -> f32 {
        self.camera
            .column_offset::<Libm>(self.width_px, c as f32 + 0.5)
    }

    /// Clockwise angle of column `c`'s left edge from the frame's left edge (`c = W`: the right
    /// edge): the left yaw of a slice cut from column `c` on is `left_yaw − edge_offset(c)`.
    pub fn edge_offset(&self, c: u32) -> f32 {
        self.camera.column_offset::<Libm>(self.width_px, c as f32)
    }

    /// Columns of a panorama `width_px` wide that `angle` radians span: `angle / 2π · W`.
    pub fn panorama_columns(angle: f32, width_px: u32) -> f32 {
        angle / TAU * width_px as f32
    }

    /// [`panorama_columns`](Self::panorama_columns) as a whole number of columns (≥ 1), or
    /// `Err(exact)` when it is more than 10⁻³ column from one: the columns of a slice when every
    /// slice of a panorama is to be the same image.
    pub fn whole_panorama_columns(angle: f32, width_px: u32) -> Result<u32, f32> {
        let exact = Self::panorama_columns(angle, width_px);
        let px = libm::roundf(exact);
        if px < 1.0 || libm::fabsf(exact - px) > WHOLE_COLUMNS_TOLERANCE {
            return Err(exact);
        }
        Ok(px as u32)
    }

    /// First columns of the whole slices of `slice_px` columns a panorama `width_px` wide is
    /// cut into (at least one): slice `i` spans columns `i · slice_px .. (i + 1) · slice_px`,
    /// what [`whole_panorama_columns`](Self::whole_panorama_columns) of Δθ makes the slices of
    /// [`column_slice`](Self::column_slice).
    pub fn whole_slice_starts(width_px: u32, slice_px: u32) -> impl Iterator<Item = u32> {
        let k = (width_px / slice_px).max(1);
        (0..k).map(move |i| i * slice_px)
    }

    /// The slice column `c` belongs to, or None for a column outside the image.
    pub fn column_slice(&self, c: u32) -> Option<usize> {
        if c >= self.width_px {
            return None;
        }
        let s = libm::floorf(self.column_offset(c) / self.slice_width) as usize;
        Some(s.min(self.slice_count - 1))
    }

    /// The columns of slice `i` (empty for a slice narrower than a column), or None if i ≥ K.
    pub fn slice_columns(&self, i: usize) -> Option<Range<u32>> {
        if i >= self.slice_count {
            return None;
        }
        // column_slice is non-decreasing in c: binary-search the first column of slices i, i+1.
        let first = |s: usize| -> u32 {
            let (mut lo, mut hi) = (0u32, self.width_px);
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if self.column_slice(mid).unwrap_or(usize::MAX) >= s {
                    hi = mid
                } else {
                    lo = mid + 1
                }
            }
            lo
        };
        Some(first(i)..first(i + 1))
    }
}
