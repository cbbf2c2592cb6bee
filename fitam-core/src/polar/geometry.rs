//! [`PolarGeometry`]: the range edges and slices of one configuration, and each slice's
//! wedge of bearings.

use core::f32::consts::TAU;
use core::fmt;

use heapless::Vec;

use super::swath::{Swath, outer_extent};
use crate::config::{CameraModel, ConfigError, MAX_RANGE_BINS, PolarConfig};
use crate::geometry::CellIndex;

/// Precomputed polar geometry for one configuration and grid resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct PolarGeometry {
    /// Squared range edges in cell units.
    pub(super) edges_sq: Vec<f32, { MAX_RANGE_BINS + 1 }>,
    pub(super) slice_width: f32,
    pub(super) slice_count: usize,
    /// Slices close the circle (a panorama with K·Δθ = 2π up to rounding).
    pub(super) closes_circle: bool,
    /// `outer_extent(dy², edges_sq[e])` (−1 for None) at `|dy| · (B + 1) + e` for
    /// `|dy| < extent_rows`, when the whole table fits (else `extent_rows` is 0).
    pub(super) extents: [i16; EXTENT_TABLE],
    pub(super) extent_rows: usize,
}

/// Capacity of [`PolarGeometry`]'s table of annulus extents (the default ring needs 404).
const EXTENT_TABLE: usize = 1024;

/// Why a swath could not be formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SwathError {
    /// The slice index is ≥ K.
    SliceOutOfRange {
        /// Requested slice.
        slice: usize,
        /// K.
        slice_count: usize,
    },
    /// The range-bin index is ≥ B.
    BinOutOfRange {
        /// Requested bin.
        bin: usize,
        /// B.
        bin_count: usize,
    },
    /// The frame's left yaw is NaN or infinite.
    YawNotFinite,
}

impl fmt::Display for SwathError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SwathError::SliceOutOfRange { slice, slice_count } => {
                write!(
                    f,
                    "slice {slice} out of range: the frame has {slice_count} slices"
                )
            }
            SwathError::BinOutOfRange { bin, bin_count } => {
                write!(
                    f,
                    "range bin {bin} out of range: there are {bin_count} bins"
                )
            }
            SwathError::YawNotFinite => f.write_str("frame yaw is NaN or infinite"),
        }
    }
}

impl core::error::Error for SwathError {}

/// The angular part of a slice: its two boundary rays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SliceWedge {
    /// Unit vector of the clockwise (right) boundary, where the bearing interval starts.
    pub(super) right: [f32; 2],
    /// Unit vector of the counter-clockwise (left) boundary, excluded.
    pub(super) left: [f32; 2],
    pub(super) kind: WedgeKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum WedgeKind {
    /// Δθ ≤ π: intersection of two half-planes.
    Convex,
    /// π < Δθ < 2π: union of two half-planes.
    Reflex,
    /// Δθ = 2π: every bearing.
    Full,
}

/// Bearing of `p` measured counter-clockwise from `u` lies in `[0, π)`.
#[inline(always)]
pub(super) fn ccw_from(u: [f32; 2], px: f32, py: f32) -> bool {
    let c = u[0] * py - u[1] * px;
    c > 0.0 || (c == 0.0 && u[0] * px + u[1] * py > 0.0)
}

impl SliceWedge {
    /// Whether offset `(dx, dy)` (not the origin) lies in the wedge.
    #[inline(always)]
    pub fn contains(&self, dx: f32, dy: f32) -> bool {
        match self.kind {
            WedgeKind::Convex => ccw_from(self.right, dx, dy) && !ccw_from(self.left, dx, dy),
            WedgeKind::Reflex => ccw_from(self.right, dx, dy) || !ccw_from(self.left, dx, dy),
            WedgeKind::Full => true,
        }
    }
}

impl PolarGeometry {
    /// Validates `config` and precomputes the geometry for cells of `resolution` metres.
    pub fn new(config: &PolarConfig, resolution: f32) -> Result<Self, ConfigError> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(ConfigError::OutOfRange {
                field: "map.resolution",
                index: None,
                value: resolution,
                expected: "> 0 m",
            });
        }
        config.validate(resolution)?;
        let mut edges_sq = Vec::new();
        for &e in &config.range_edges {
            let c = e / resolution;
            // Capacity is the config's own, so this cannot fail.
            let _ = edges_sq.push(c * c);
        }
        let slice_count = config.slice_count();
        let closes_circle = matches!(config.camera, CameraModel::Panorama)
            && (slice_count as f32 * config.slice_width - TAU).abs() < 1e-4;
        let edges = edges_sq.len();
        let mut extents = [0i16; EXTENT_TABLE];
        let r_max = edges_sq.last().map_or(0.0, |&r2| libm::sqrtf(r2));
        let rows = libm::ceilf(r_max) as usize + 1;
        let extent_rows = if rows * edges <= EXTENT_TABLE {
            for dy in 0..rows {
                let dy2 = (dy * dy) as i32;
                for (e, &r2) in edges_sq.iter().enumerate() {
                    // Extents are at most MAX_RANGE_CELLS, so they fit an i16.
                    extents[dy * edges + e] = outer_extent(dy2, r2).map_or(-1, |a| a as i16);
                }
            }
            rows
        } else {
            0
        };
        Ok(Self {
            edges_sq,
            slice_width: config.slice_width,
            slice_count,
            closes_circle,
            extents,
            extent_rows,
        })
    }

    /// K.
    pub fn slice_count(&self) -> usize {
        self.slice_count
    }

    /// B.
    pub fn bin_count(&self) -> usize {
        self.edges_sq.len() - 1
    }

    /// Δθ.
    pub fn slice_width(&self) -> f32 {
        self.slice_width
    }

    pub(super) fn boundary(&self, left_yaw: f32, i: usize) -> [f32; 2] {
        let i = if self.closes_circle && i == self.slice_count {
            0
        } else {
            i
        };
        let a = left_yaw - i as f32 * self.slice_width;
        let (s, c) = libm::sincosf(a);
        [c, s]
    }

    /// The wedge of slice `slice` for a frame whose left edge looks along `left_yaw`.
    pub fn slice_wedge(&self, left_yaw: f32, slice: usize) -> Result<SliceWedge, SwathError> {
        if !left_yaw.is_finite() {
            return Err(SwathError::YawNotFinite);
        }
        if slice >= self.slice_count {
            return Err(SwathError::SliceOutOfRange {
                slice,
                slice_count: self.slice_count,
            });
        }
        let kind = if self.slice_width >= TAU - 1e-6 {
            WedgeKind::Full
        } else if self.slice_width > core::f32::consts::PI {
            WedgeKind::Reflex
        } else {
            WedgeKind::Convex
        };
        Ok(SliceWedge {
            right: self.boundary(left_yaw, slice + 1),
            left: self.boundary(left_yaw, slice),
            kind,
        })
    }

    /// The swath of (slice, bin) around `origin`.
    pub fn swath(
        &self,
        origin: CellIndex,
        left_yaw: f32,
        slice: usize,
        bin: usize,
    ) -> Result<Swath, SwathError> {
        let wedge = self.slice_wedge(left_yaw, slice)?;
        self.swath_in_wedge(origin, wedge, bin)
    }

    /// The swath of range bin `bin` within an already computed wedge.
    pub fn swath_in_wedge(
        &self,
        origin: CellIndex,
        wedge: SliceWedge,
        bin: usize,
    ) -> Result<Swath, SwathError> {
        if bin >= self.bin_count() {
            return Err(SwathError::BinOutOfRange {
                bin,
                bin_count: self.bin_count(),
            });
        }
        Ok(Swath::new(
            origin,
            wedge,
            self.edges_sq[bin],
            self.edges_sq[bin + 1],
        ))
    }
}
