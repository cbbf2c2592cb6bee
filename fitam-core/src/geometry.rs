//! Frames, poses and grid cells.
//!
//! World frame: x east, y north, metres; yaw 0 along +x, counter-clockwise positive.
//! Cells are squares of `resolution` metres whose **centres** lie on integer multiples of the
//! resolution: cell `(i, j)` covers `x ∈ [(i − ½)·res, (i + ½)·res)` and likewise in y, so a point
//! maps to `floor(x / res + ½)` (the authors' `point→index` rule, without their row flip).

use core::f32::consts::TAU;
use core::fmt;

use serde::{Deserialize, Serialize};

/// Largest |cell index| accepted; keeps every offset sum inside `i32`.
pub const MAX_CELL_INDEX: i32 = 1 << 28;

/// A grid cell in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[repr(C)]
pub struct CellIndex {
    /// Column (east).
    pub x: i32,
    /// Row (north).
    pub y: i32,
}

impl CellIndex {
    /// A cell from its indices.
    pub const fn new(x: i32, y: i32) -> Self {
        Self { x, y }
    }

    /// The cell containing world point `(x, y)` at `resolution` metres per cell.
    pub fn containing(x: f32, y: f32, resolution: f32) -> Result<Self, PoseError> {
        if !x.is_finite() || !y.is_finite() {
            return Err(PoseError::NotFinite);
        }
        let cx = libm::floorf(x / resolution + 0.5);
        let cy = libm::floorf(y / resolution + 0.5);
        let lim = MAX_CELL_INDEX as f32;
        if cx.abs() > lim || cy.abs() > lim {
            return Err(PoseError::OutOfRange);
        }
        Ok(Self {
            x: cx as i32,
            y: cy as i32,
        })
    }

    /// World coordinates of the cell centre.
    pub fn centre(self, resolution: f32) -> (f32, f32) {
        (self.x as f32 * resolution, self.y as f32 * resolution)
    }

    /// `self + (dx, dy)`.
    pub const fn offset(self, dx: i32, dy: i32) -> Self {
        Self {
            x: self.x + dx,
            y: self.y + dy,
        }
    }
}

/// A planar robot pose: position in metres, yaw in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[repr(C)]
pub struct Pose {
    /// East, metres.
    pub x: f32,
    /// North, metres.
    pub y: f32,
    /// Heading, radians, 0 along +x, CCW positive. Any finite value; it is wrapped where used.
    pub yaw: f32,
}

impl Pose {
    /// A pose from its parts.
    pub const fn new(x: f32, y: f32, yaw: f32) -> Self {
        Self { x, y, yaw }
    }

    /// Rejects NaN or infinite components.
    pub fn validate(&self) -> Result<(), PoseError> {
        if self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite() {
            Ok(())
        } else {
            Err(PoseError::NotFinite)
        }
    }

    /// The cell the robot stands in.
    pub fn cell(&self, resolution: f32) -> Result<CellIndex, PoseError> {
        self.validate()?;
        CellIndex::containing(self.x, self.y, resolution)
    }

    /// The pose as a nalgebra isometry (for consumers doing frame algebra).
    pub fn to_isometry(&self) -> nalgebra::Isometry2<f32> {
        nalgebra::Isometry2::new(nalgebra::Vector2::new(self.x, self.y), self.yaw)
    }
}

/// Why a pose or point cannot be placed on the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseError {
    /// A coordinate or the yaw is NaN or infinite.
    NotFinite,
    /// The point lies further than [`MAX_CELL_INDEX`] cells from the origin.
    OutOfRange,
}

impl fmt::Display for PoseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PoseError::NotFinite => f.write_str("pose has a NaN or infinite component"),
            PoseError::OutOfRange => {
                f.write_str("pose lies outside the representable grid (|cell| > 2^28)")
            }
        }
    }
}

impl core::error::Error for PoseError {}

/// Wraps an angle to `[0, 2π)`.
pub fn wrap_angle(a: f32) -> f32 {
    let w = a - TAU * libm::floorf(a / TAU);
    // floorf rounding can leave w == TAU for tiny negative inputs.
    if w >= TAU { 0.0 } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_rounding_puts_centres_on_multiples() {
        assert_eq!(
            CellIndex::containing(0.49, -0.49, 1.0).unwrap(),
            CellIndex::new(0, 0)
        );
        assert_eq!(
            CellIndex::containing(0.5, -0.51, 1.0).unwrap(),
            CellIndex::new(1, -1)
        );
        assert_eq!(
            CellIndex::containing(10.0, 4.9, 2.0).unwrap(),
            CellIndex::new(5, 2)
        );
        assert_eq!(CellIndex::new(3, -2).centre(0.5), (1.5, -1.0));
    }

    #[test]
    fn nan_pose_is_an_error() {
        assert_eq!(
            Pose::new(f32::NAN, 0.0, 0.0).cell(1.0),
            Err(PoseError::NotFinite)
        );
        assert_eq!(
            Pose::new(0.0, 0.0, f32::INFINITY).validate(),
            Err(PoseError::NotFinite)
        );
        assert_eq!(
            Pose::new(1e12, 0.0, 0.0).cell(1.0),
            Err(PoseError::OutOfRange)
        );
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-1e-9_f32, -TAU, 0.0, TAU, 3.0 * TAU + 0.1, -0.1] {
            let w = wrap_angle(a);
            assert!((0.0..TAU).contains(&w), "{a} → {w}");
        }
        assert!((wrap_angle(-0.5) - (TAU - 0.5)).abs() < 1e-6);
    }
}
