//! The far-field belief: a fixed W × H rolling window of per-cell 1-D Kalman filters.
//!
//! Each cell holds a mean cost x (s/m) and variance P. Local (ground-truth) observations set
//! x = cost, P = 0 and **freeze** the cell: nothing changes it again until it leaves the window.
//! A far-field measurement (z, R) of a polar bin updates every unfrozen cell of its swath with
//! K = P/(P+R) (0 when P + R = 0), x ← x + K(z − x), P ← (1 − K)P; a +inf mean stays +inf.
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

use core::fmt;
use core::mem::MaybeUninit;

use crate::config::{ConfigError, FusionConfig};
use crate::cost::Measurement;
use crate::geometry::CellIndex;
use crate::polar::{PolarGeometry, Swath, SwathError};

/// Stamp that marks a frozen (locally observed) cell.
const FROZEN: u32 = u32::MAX;
/// The step counter is rebased (one pass over the grid) before it reaches this, so elapsed
/// step counts always fit an `i32`.
const STEP_LIMIT: u32 = i32::MAX as u32;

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

/// The rolling Kalman grid, W columns by H rows, with all storage inline so it can live in a
/// `static` (see [`KalmanGrid::init_in_place`]).
///
/// Storage is structure-of-arrays (means, variances, stamps), so the swath update over a row
/// run is a branch-free loop the compiler vectorises.
#[derive(Debug, Clone)]
pub struct KalmanGrid<const W: usize, const H: usize> {
    fusion: FusionConfig,
    /// World cell at the window's south-west corner.
    origin: CellIndex,
    step: u32,
    mean: [[f32; W]; H],
    variance: [[f32; W]; H],
    /// Step at which the variance was last written, or [`FROZEN`].
    stamp: [[u32; W]; H],
}

impl<const W: usize, const H: usize> KalmanGrid<W, H> {
    /// Builds a grid by value. Large grids (1000 × 1000 is 12 MB) would overflow a stack: place
    /// those with [`init_in_place`](Self::init_in_place) in a `static` or heap slot instead.
    pub fn new(fusion: FusionConfig, origin: CellIndex) -> Result<Self, ConfigError> {
        fusion.validate()?;
        Ok(Self {
            fusion,
            origin,
            step: 0,
            mean: [[fusion.initial_mean; W]; H],
            variance: [[fusion.initial_variance; W]; H],
            stamp: [[0; W]; H],
        })
    }

    /// Initialises a grid in caller-provided storage — a `static` `MaybeUninit` on a vehicle
    /// controller, or `Box::new_uninit()` on std — without building it on the stack.
    pub fn init_in_place(
        slot: &mut MaybeUninit<Self>,
        fusion: FusionConfig,
        origin: CellIndex,
    ) -> Result<&mut Self, ConfigError> {
        fusion.validate()?;
        let p = slot.as_mut_ptr();
        // SAFETY: every field is written through raw pointers before the reference is formed;
        // all fields are plain numbers without drop glue.
        unsafe {
            core::ptr::addr_of_mut!((*p).fusion).write(fusion);
            core::ptr::addr_of_mut!((*p).origin).write(origin);
            core::ptr::addr_of_mut!((*p).step).write(0);
            let mean = core::ptr::addr_of_mut!((*p).mean) as *mut f32;
            let variance = core::ptr::addr_of_mut!((*p).variance) as *mut f32;
            let stamp = core::ptr::addr_of_mut!((*p).stamp) as *mut u32;
            for i in 0..W * H {
                mean.add(i).write(fusion.initial_mean);
                variance.add(i).write(fusion.initial_variance);
                stamp.add(i).write(0);
            }
            Ok(slot.assume_init_mut())
        }
    }

    /// Filter parameters.
    pub fn fusion(&self) -> &FusionConfig {
        &self.fusion
    }

    /// World cell at the window's south-west corner.
    pub fn origin(&self) -> CellIndex {
        self.origin
    }

    /// Process-noise steps taken since the last rebase.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// Whether world cell `cell` is inside the window.
    #[inline]
    pub fn contains(&self, cell: CellIndex) -> bool {
        let dx = cell.x.wrapping_sub(self.origin.x);
        let dy = cell.y.wrapping_sub(self.origin.y);
        (0..W as i32).contains(&dx) && (0..H as i32).contains(&dy)
    }

    #[inline]
    fn slot(&self, cell: CellIndex) -> Option<(usize, usize)> {
        if !self.contains(cell) {
            return None;
        }
        Some((
            cell.x.rem_euclid(W as i32) as usize,
            cell.y.rem_euclid(H as i32) as usize,
        ))
    }

    #[inline]
    fn estimate_at(&self, sx: usize, sy: usize) -> CellEstimate {
        let (mean, variance, stamp) =
            (self.mean[sy][sx], self.variance[sy][sx], self.stamp[sy][sx]);
        if stamp == FROZEN {
            CellEstimate {
                mean,
                variance,
                local: true,
            }
        } else {
            let elapsed = self.step.wrapping_sub(stamp) as f32;
            CellEstimate {
                mean,
                variance: variance + self.fusion.process_noise * elapsed,
                local: false,
            }
        }
    }

    /// The belief at `cell`, or None outside the window.
    pub fn estimate(&self, cell: CellIndex) -> Option<CellEstimate> {
        let (sx, sy) = self.slot(cell)?;
        Some(self.estimate_at(sx, sy))
    }

    /// The cost the planner sees at `cell` (None outside the window): the local observation if
    /// there is one, else the mean if its variance is ≤ σ²_th, else the unknown cost.
    pub fn planning_cost(&self, cell: CellIndex) -> Option<f32> {
        self.estimate(cell).map(|e| self.planning_cost_of(&e))
    }

    /// The planning view of an estimate (see [`planning_cost`](Self::planning_cost)).
    #[inline]
    pub fn planning_cost_of(&self, e: &CellEstimate) -> f32 {
        if self.is_confident(e) {
            e.mean
        } else {
            self.fusion.unknown_cost
        }
    }

    /// Whether the planning view at an estimate comes from an observation (local or confident
    /// far-field) rather than the unknown cost.
    #[inline]
    pub fn is_confident(&self, e: &CellEstimate) -> bool {
        e.local || e.variance <= self.fusion.variance_threshold
    }

    /// Records a local (ground-truth) observation: mean = cost, variance 0, frozen. Returns
    /// false (and stores nothing) when the cell is outside the window.
    pub fn observe_local(
        &mut self,
        cell: CellIndex,
        cost: f32,
    ) -> Result<bool, LocalObservationError> {
        if cost.is_nan() || cost < 0.0 {
            return Err(LocalObservationError::InvalidCost { cell, cost });
        }
        let Some((sx, sy)) = self.slot(cell) else {
            return Ok(false);
        };
        self.mean[sy][sx] = cost;
        self.variance[sy][sx] = 0.0;
        self.stamp[sy][sx] = FROZEN;
        Ok(true)
    }

    /// Fuses one far-field measurement into every cell of `swath`.
    pub fn observe_swath(
        &mut self,
        swath: &Swath,
        m: Measurement,
    ) -> Result<FarFieldUpdate, FarFieldError> {
        check_measurement(&m)
            .map_err(|fault| FarFieldError::InvalidMeasurement { index: 0, fault })?;
        Ok(self.apply_swath(swath, m))
    }

    /// Fuses a whole frame: `measurements[slice · B + bin]` for the K slices of a frame taken at
    /// `robot` with its left edge along `left_yaw`. All measurements are checked before any cell
    /// changes. Call [`process_noise_step`](Self::process_noise_step) once after each step.
    pub fn fuse_frame(
        &mut self,
        geometry: &PolarGeometry,
        robot: CellIndex,
        left_yaw: f32,
        measurements: &[Measurement],
    ) -> Result<FarFieldUpdate, FarFieldError> {
        let (k, b) = (geometry.slice_count(), geometry.bin_count());
        if measurements.len() != k * b {
            return Err(FarFieldError::WrongMeasurementCount {
                expected: k * b,
                found: measurements.len(),
            });
        }
        for (index, m) in measurements.iter().enumerate() {
            check_measurement(m)
                .map_err(|fault| FarFieldError::InvalidMeasurement { index, fault })?;
        }
        // Checks the yaw once, before anything is written.
        geometry
            .slice_wedge(left_yaw, 0)
            .map_err(FarFieldError::Swath)?;
        let mut total = FarFieldUpdate::default();
        for slice in 0..k {
            let wedge = geometry
                .slice_wedge(left_yaw, slice)
                .map_err(FarFieldError::Swath)?;
            for bin in 0..b {
                let swath = geometry
                    .swath_in_wedge(robot, wedge, bin)
                    .map_err(FarFieldError::Swath)?;
                total += self.apply_swath(&swath, measurements[slice * b + bin]);
            }
        }
        Ok(total)
    }

    fn apply_swath(&mut self, swath: &Swath, m: Measurement) -> FarFieldUpdate {
        let mut report = FarFieldUpdate::default();
        let (ox, oy) = (self.origin.x, self.origin.y);
        let (step, q) = (self.step, self.fusion.process_noise);
        for run in swath.runs() {
            let dy = run.y.wrapping_sub(oy);
            if !(0..H as i32).contains(&dy) {
                report.outside += run.len();
                continue;
            }
            // Clip the run to the window's columns.
            let x0 = run.x_start.max(ox);
            let x1 = run.x_end.min(ox + W as i32);
            if x1 <= x0 {
                report.outside += run.len();
                continue;
            }
            report.outside += run.len() - (x1 - x0) as usize;
            let sy = run.y.rem_euclid(H as i32) as usize;
            let s0 = x0.rem_euclid(W as i32) as usize;
            let n = (x1 - x0) as usize;
            // Circular indexing: the run may wrap around the end of the row.
            let first = n.min(W - s0);
            for (start, len) in [(s0, first), (0, n - first)] {
                let range = start..start + len;
                let frozen = kalman_update(
                    &mut self.mean[sy][range.clone()],
                    &mut self.variance[sy][range.clone()],
                    &mut self.stamp[sy][range],
                    m.cost,
                    m.variance,
                    q,
                    step,
                );
                report.updated += len - frozen;
                report.frozen += frozen;
            }
        }
        report
    }

    /// Ends an update step: Q is added to every unfrozen cell (lazily, in O(1)).
    pub fn process_noise_step(&mut self) {
        if self.step >= STEP_LIMIT {
            self.rebase();
        }
        self.step += 1;
    }

    /// Folds the accumulated process noise into every cell and restarts the step count; runs
    /// once every 2³¹ − 1 steps.
    fn rebase(&mut self) {
        let (step, q) = (self.step, self.fusion.process_noise);
        for (v, t) in self
            .variance
            .iter_mut()
            .flatten()
            .zip(self.stamp.iter_mut().flatten())
        {
            if *t != FROZEN {
                *v += q * step.wrapping_sub(*t) as f32;
                *t = 0;
            }
        }
        self.step = 0;
    }

    fn reset_slot(&mut self, sx: usize, sy: usize) {
        self.mean[sy][sx] = self.fusion.initial_mean;
        self.variance[sy][sx] = self.fusion.initial_variance;
        self.stamp[sy][sx] = self.step;
    }

    /// Moves the window so that its south-west corner is `origin`. Slots whose world cells
    /// left the window are reset to the initial belief; nothing else is touched or copied.
    /// Returns the number of slots reset.
    pub fn move_window(&mut self, origin: CellIndex) -> usize {
        let sx = origin.x as i64 - self.origin.x as i64;
        let sy = origin.y as i64 - self.origin.y as i64;
        if sx == 0 && sy == 0 {
            return 0;
        }
        self.origin = origin;
        if sx.unsigned_abs() >= W as u64 || sy.unsigned_abs() >= H as u64 {
            for y in 0..H {
                for x in 0..W {
                    self.reset_slot(x, y);
                }
            }
            return W * H;
        }
        let mut reset = 0;
        // Columns entering on the east (sx > 0) or west (sx < 0) side.
        let cols = if sx > 0 {
            (origin.x + W as i32 - sx as i32)..(origin.x + W as i32)
        } else {
            origin.x..(origin.x - sx as i32)
        };
        for x in cols {
            let s = x.rem_euclid(W as i32) as usize;
            for y in 0..H {
                self.reset_slot(s, y);
            }
            reset += H;
        }
        let rows = if sy > 0 {
            (origin.y + H as i32 - sy as i32)..(origin.y + H as i32)
        } else {
            origin.y..(origin.y - sy as i32)
        };
        for y in rows {
            let s = y.rem_euclid(H as i32) as usize;
            for x in 0..W {
                self.reset_slot(x, s);
            }
            reset += W;
        }
        reset
    }

    /// Moves the window so that `cell` is at its centre (slot W/2, H/2).
    pub fn center_on(&mut self, cell: CellIndex) -> usize {
        self.move_window(cell.offset(-(W as i32 / 2), -(H as i32 / 2)))
    }

    /// Visits every cell of the window in row-major order from the south-west corner, with its
    /// world cell and estimate. This is how maps are exported without knowing the slot layout.
    pub fn for_each_cell(&self, mut f: impl FnMut(CellIndex, &CellEstimate)) {
        for r in 0..H as i32 {
            let y = self.origin.y + r;
            let sy = y.rem_euclid(H as i32) as usize;
            for c in 0..W as i32 {
                let x = self.origin.x + c;
                f(
                    CellIndex::new(x, y),
                    &self.estimate_at(x.rem_euclid(W as i32) as usize, sy),
                );
            }
        }
    }
}

/// The per-cell filter over one contiguous run of slots, branch-free. Returns the number of
/// frozen cells left alone.
#[inline]
fn kalman_update(
    mean: &mut [f32],
    variance: &mut [f32],
    stamp: &mut [u32],
    z: f32,
    r: f32,
    q: f32,
    step: u32,
) -> usize {
    let n = mean.len().min(variance.len()).min(stamp.len());
    let (mean, variance, stamp) = (&mut mean[..n], &mut variance[..n], &mut stamp[..n]);
    let mut frozen = 0;
    for i in 0..n {
        let (x, v, t) = (mean[i], variance[i], stamp[i]);
        let is_frozen = t == FROZEN;
        // Elapsed steps; the i32 conversion is one instruction and exact below 2³¹ (STEP_LIMIT).
        let p = v + q * (step.wrapping_sub(t) as i32) as f32;
        let s = p + r;
        let k = if s > 0.0 { p / s } else { 0.0 };
        // Unfrozen means are always finite (the initial mean and every z are), so the
        // reference's "+inf stays +inf" only concerns frozen cells, which keep everything.
        mean[i] = if is_frozen { x } else { x + k * (z - x) };
        variance[i] = if is_frozen { v } else { (1.0 - k) * p };
        stamp[i] = if is_frozen { t } else { step };
        frozen += is_frozen as usize;
    }
    frozen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PolarConfig;

    type Small = KalmanGrid<64, 48>;

    fn grid() -> Small {
        Small::new(FusionConfig::default(), CellIndex::new(-32, -24)).unwrap()
    }

    fn m(cost: f32, variance: f32) -> Measurement {
        Measurement {
            cost,
            variance,
            class: 0,
        }
    }

    #[test]
    fn kalman_formula_and_process_noise() {
        let mut g = grid();
        let geo = PolarGeometry::new(
            &PolarConfig {
                range_edges: heapless::Vec::from_slice(&[5.0, 20.0]).unwrap(),
                ..PolarConfig::default()
            },
            1.0,
        )
        .unwrap();
        let sw = geo.swath(CellIndex::new(0, 0), 0.0, 3, 0).unwrap();
        let cell = sw.cells().next().unwrap();
        g.process_noise_step();
        g.process_noise_step();
        let p0 = 0.4 + 2.0 * 0.001;
        assert!((g.estimate(cell).unwrap().variance - p0).abs() < 1e-6);
        let up = g.observe_swath(&sw, m(0.2, 0.141)).unwrap();
        assert_eq!(up.updated, sw.cell_count());
        let k = p0 / (p0 + 0.141);
        let e = g.estimate(cell).unwrap();
        assert!((e.mean - (1.0 + k * (0.2 - 1.0))).abs() < 1e-6);
        assert!((e.variance - (1.0 - k) * p0).abs() < 1e-6);
        assert_eq!(g.planning_cost(cell), Some(e.mean));
        // A cell far from the swath keeps the prior and is hidden (0.402 > σ²_th).
        assert_eq!(g.planning_cost(CellIndex::new(-30, -20)), Some(1.0));
    }

    #[test]
    fn local_observations_freeze_cells() {
        let mut g = grid();
        let c = CellIndex::new(3, 4);
        assert_eq!(g.observe_local(c, f32::INFINITY), Ok(true));
        let geo = PolarGeometry::new(
            &PolarConfig {
                range_edges: heapless::Vec::from_slice(&[1.0, 10.0]).unwrap(),
                ..PolarConfig::default()
            },
            1.0,
        )
        .unwrap();
        let mut frame = [m(0.2, 0.01); 32];
        frame[0].cost = 0.3;
        let up = g
            .fuse_frame(&geo, CellIndex::new(0, 0), 0.0, &frame)
            .unwrap();
        assert_eq!(up.frozen, 1);
        g.process_noise_step();
        let e = g.estimate(c).unwrap();
        assert_eq!((e.mean, e.variance, e.local), (f32::INFINITY, 0.0, true));
        assert_eq!(g.planning_cost(c), Some(f32::INFINITY));
        assert_eq!(g.observe_local(CellIndex::new(100, 0), 1.0), Ok(false));
        assert!(g.observe_local(c, f32::NAN).is_err());
        assert!(g.observe_local(c, -1.0).is_err());
    }

    #[test]
    fn bad_frames_change_nothing() {
        let mut g = grid();
        let geo = PolarGeometry::new(
            &PolarConfig {
                range_edges: heapless::Vec::from_slice(&[1.0, 10.0]).unwrap(),
                ..PolarConfig::default()
            },
            1.0,
        )
        .unwrap();
        let before = g.clone();
        let mut frame = [m(0.2, 0.1); 32];
        frame[7].variance = f32::NAN;
        assert!(matches!(
            g.fuse_frame(&geo, CellIndex::new(0, 0), 0.0, &frame),
            Err(FarFieldError::InvalidMeasurement { index: 7, fault: MeasurementFault::Variance(v) }) if v.is_nan()
        ));
        assert!(matches!(
            g.fuse_frame(&geo, CellIndex::new(0, 0), 0.0, &frame[..5]),
            Err(FarFieldError::WrongMeasurementCount {
                expected: 32,
                found: 5
            })
        ));
        frame[7].variance = 0.1;
        assert!(matches!(
            g.fuse_frame(&geo, CellIndex::new(0, 0), f32::NAN, &frame),
            Err(FarFieldError::Swath(SwathError::YawNotFinite))
        ));
        assert_eq!(
            (g.mean, g.variance, g.stamp),
            (before.mean, before.variance, before.stamp)
        );
    }

    #[test]
    fn moving_the_window_resets_only_cells_that_left() {
        let mut g = grid();
        let keep = CellIndex::new(10, 10);
        let gone = CellIndex::new(-30, 10);
        g.observe_local(keep, 0.2).unwrap();
        g.observe_local(gone, 0.2).unwrap();
        // Shift east by 5 columns and north by 3 rows.
        let reset = g.move_window(CellIndex::new(-27, -21));
        assert_eq!(reset, 5 * 48 + 3 * 64);
        assert!(g.estimate(keep).unwrap().local);
        assert_eq!(g.estimate(gone), None);
        // The cell that re-enters the slot of `gone` is fresh.
        let new = CellIndex::new(gone.x + 64, gone.y);
        let e = g.estimate(new).unwrap();
        assert!(!e.local && e.mean == 1.0);
        // Moving back and forth never resurrects old data.
        g.move_window(CellIndex::new(-32, -24));
        assert!(!g.estimate(gone).unwrap().local);
        assert!(g.estimate(keep).unwrap().local);
        assert_eq!(g.move_window(CellIndex::new(1000, 1000)), 64 * 48);
        assert!(!g.estimate(CellIndex::new(1010, 1010)).unwrap().local);
    }

    #[test]
    fn init_in_place_matches_new() {
        let mut slot = MaybeUninit::<Small>::uninit();
        let a = Small::init_in_place(&mut slot, FusionConfig::default(), CellIndex::new(-32, -24))
            .unwrap();
        let b = grid();
        assert_eq!((a.mean, a.variance, a.stamp), (b.mean, b.variance, b.stamp));
        let mut bad = FusionConfig::default();
        bad.process_noise = f32::NAN;
        assert!(Small::new(bad, CellIndex::new(0, 0)).is_err());
    }

    #[test]
    fn rebase_keeps_variances() {
        let mut g = grid();
        g.step = STEP_LIMIT - 1;
        let c = CellIndex::new(0, 0);
        g.stamp[0][0] = STEP_LIMIT - 3;
        let before = g.estimate(c).unwrap().variance;
        g.process_noise_step();
        g.process_noise_step();
        assert_eq!(g.step(), 1);
        let after = g.estimate(c).unwrap().variance;
        assert!(
            (after - (before + 2.0 * 0.001)).abs() < 1e-6,
            "{before} {after}"
        );
    }
}
