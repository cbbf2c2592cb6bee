//! Polar bins, their swaths of grid cells, and image columns ↔ slices.
//!
//! # The membership rule
//! A frame is taken with its left image edge looking along `left_yaw`. Slice `i` (0-based,
//! counted clockwise like image columns) spans the yaw interval `[b(i+1), b(i))` with boundary
//! rays `b(i) = left_yaw − i·Δθ`; range bin `j` spans `[r_j, r_{j+1})`. Both intervals are
//! half-open, so adjacent bins and slices **partition** the ring: each cell belongs to exactly
//! one (slice, bin) of a full panorama (the authors' code closes both ends and updates shared
//! boundary cells twice).
//!
//! Range and bearing are those of the cell centre relative to the centre of the robot's cell,
//! in cells (the authors' integer-offset rule). Concretely, offset `(dx, dy)` is in bin `j` when
//! `(r_j/res)² ≤ dx² + dy² < (r_{j+1}/res)²` (squared distances are exact in `f32` up to the
//! configured maximum range), and in slice `i` when its bearing, measured counter-clockwise from
//! the unit vector of `b(i+1)`, is in `[0, Δθ)`; the bearing test uses the sign of `f32` cross
//! products with the boundary unit vectors (from `libm::sincosf`), a point on a boundary ray
//! belonging to the slice counter-clockwise of it. The wrap at 2π needs no special case: a
//! panorama whose slices close the circle reuses the first boundary vector as the last, so the
//! seam is shared bit-for-bit. The robot's own cell belongs to no swath.
//!
//! # Where things are
//! - `geometry`: [`PolarGeometry`] (range edges, slices) and each slice's [`SliceWedge`];
//! - `swath`: one bin's [`Swath`] at a pose, its [`SwathRuns`] and [`SwathCells`], and the
//!   row arithmetic (spans, half-planes, annulus extents);
//! - `frame_rows`: [`FrameRows`], every bin of a frame one grid row at a time;
//! - `sweep`: the half-plane sweep that takes the rows off the robot's own, and `simd` its
//!   AVX2 crossings;
//! - `layout`: [`SliceLayout`], image columns ↔ slices.
//!
//! Painting a frame row's measurements into the filter's buffers is the Kalman grid's
//! (`kalman::paint`).

mod frame_rows;
mod geometry;
mod layout;
#[cfg(target_arch = "x86_64")]
mod simd;
mod swath;
mod sweep;
#[cfg(test)]
mod tests;

pub use frame_rows::{FrameRow, FrameRows, FrameRun};
pub use geometry::{PolarGeometry, SliceWedge, SwathError};
pub use layout::{SliceLayout, SliceLayoutError};
pub use swath::{Swath, SwathCells, SwathRun, SwathRuns};

// For the painting in `kalman::paint`, which fills the filter's buffers from a frame's rows.
pub(crate) use frame_rows::{Painted, PaintedRow, RowPainter, RowWork};
pub(crate) use swath::{EMPTY, Span};
pub(crate) use sweep::{NO_SLICE, SWEEP_LANES};
