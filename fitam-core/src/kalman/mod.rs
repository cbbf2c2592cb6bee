//! The far-field belief: a fixed W × H rolling window of per-cell 1-D Kalman filters.
//!
//! Each cell holds a mean cost x (s/m) and variance P. Local (ground-truth) observations set
//! x = cost, P = 0 and **freeze** the cell: nothing changes it again until it leaves the window.
//! A far-field measurement (z, R) of a polar bin updates every unfrozen cell of its swath with
//! K = P/(P+R) (0 when P + R = 0), x ← x + K(z − x), P ← KR (= (1 − K)P = PR/(P + R), in the
//! form that keeps its precision when R ≪ P); a +inf mean stays +inf.
//! After each step's measurements, [`KalmanGrid::process_noise_step`] adds Q to every unfrozen
//! cell, observed or not (the authors' rule).
//!
//! Process noise is **lazy**: the grid counts steps and each cell remembers the step its
//! variance was last written at, so a step costs O(1) and a cell's variance is
//! `P_stored + Q · (step − stamp)` whenever it is read or updated. This equals Q added every step
//! up to floating-point rounding (one multiply instead of a sum).
//!
//! The window follows the robot with circular indexing: world cell (x, y) lives in slot
//! (x mod W, y mod H). Moving the window resets only the slots whose world cells left it;
//! nothing is copied.

//!
//! # Where things are
//! - `window`: [`KalmanGrid`] itself, its storage and the rolling window: building it (also in
//!   place, or boxed with the `alloc` feature), reading the belief, local observations,
//!   process noise, moving the window;
//! - `fuse`: far-field measurements into the grid: a swath, a whole frame row by row;
//! - `paint`: a frame row's measurements written into per-cell buffers as its runs are found;
//! - `update`: the per-cell filter over a run of slots, and `simd` its SSE2/AVX2 kernels.

use core::fmt;

use crate::cost::Measurement;
use crate::geometry::CellIndex;
use crate::polar::SwathError;

mod fuse;
mod paint;
#[cfg(target_arch = "x86_64")]
mod simd;
#[cfg(test)]
mod tests;
mod update;
mod window;

pub use window::KalmanGrid;

/// Stamp that marks a frozen (locally observed) cell.
pub(super) const FROZEN: u32 = u32::MAX;
/// The step counter is rebased (one pass over the grid) before it reaches this, so elapsed
/// step counts always fit an `i32`.
pub(super) const STEP_LIMIT: u32 = i32::MAX as u32;

/// What the grid believes about one cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellEstimate {
    /// Mean cost, s/m.
    pub mean: f32,
    /// Variance including all process noise so far.
    pub variance: f32,
    /// The cell holds a local (ground-truth) observation.
    pub local: bool,
}

/// Why a local observation was rejected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LocalObservationError {
    /// The cost is NaN or negative (+inf, impassable, is valid).
    InvalidCost {
        /// The cell.
        cell: CellIndex,
        /// The rejected cost.
        cost: f32,
    },
}

impl fmt::Display for LocalObservationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            LocalObservationError::InvalidCost { cell, cost } => write!(
                f,
                "local observation of cell ({}, {}) has invalid cost {cost} (must be ≥ 0 or +inf)",
                cell.x, cell.y
            ),
        }
    }
}

impl core::error::Error for LocalObservationError {}

/// What is wrong with a far-field measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MeasurementFault {
    /// z is NaN, infinite or negative.
    Cost(f32),
    /// R is NaN, infinite or negative.
    Variance(f32),
}

/// Why a far-field update was rejected; when it is, the grid is unchanged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FarFieldError {
    /// A frame needs K · B measurements, slice-major.
    WrongMeasurementCount {
        /// K · B.
        expected: usize,
        /// Measurements given.
        found: usize,
    },
    /// Measurement `index` (slice · B + bin) is invalid.
    InvalidMeasurement {
        /// Flat index.
        index: usize,
        /// What is wrong.
        fault: MeasurementFault,
    },
    /// The frame's geometry is invalid (its yaw is not finite).
    Swath(SwathError),
}

impl fmt::Display for FarFieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FarFieldError::WrongMeasurementCount { expected, found } => {
                write!(
                    f,
                    "far-field frame has {found} measurements, expected K·B = {expected}"
                )
            }
            FarFieldError::InvalidMeasurement { index, fault } => match fault {
                MeasurementFault::Cost(z) => {
                    write!(f, "far-field measurement {index} has invalid cost {z}")
                }
                MeasurementFault::Variance(r) => {
                    write!(f, "far-field measurement {index} has invalid variance {r}")
                }
            },
            FarFieldError::Swath(e) => write!(f, "far-field frame: {e}"),
        }
    }
}

impl core::error::Error for FarFieldError {}

/// Cells touched by a far-field update.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FarFieldUpdate {
    /// Unfrozen cells inside the window that were updated.
    pub updated: usize,
    /// Swath cells inside the window that were frozen (local) and left alone.
    pub frozen: usize,
    /// Swath cells outside the window.
    pub outside: usize,
}

impl core::ops::AddAssign for FarFieldUpdate {
    fn add_assign(&mut self, o: Self) {
        self.updated += o.updated;
        self.frozen += o.frozen;
        self.outside += o.outside;
    }
}

/// Validates a measurement for the update.
pub fn check_measurement(m: &Measurement) -> Result<(), MeasurementFault> {
    if !(m.cost.is_finite() && m.cost >= 0.0) {
        return Err(MeasurementFault::Cost(m.cost));
    }
    if !(m.variance.is_finite() && m.variance >= 0.0) {
        return Err(MeasurementFault::Variance(m.variance));
    }
    Ok(())
}
