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
use crate::polar::{BinRun, PolarGeometry, Swath, SwathError};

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
            let ms = &measurements[slice * b..slice * b + b];
            if let Some(mut rows) = geometry.slice_rows(robot, wedge) {
                // All bins of the slice at once, one row at a time.
                let mut seg = Segment::new();
                while let Some((y, runs)) = rows.next_row() {
                    total += self.apply_slice_row(y, runs, ms, &mut seg);
                }
                continue;
            }
            for bin in 0..b {
                let swath = geometry
                    .swath_in_wedge(robot, wedge, bin)
                    .map_err(FarFieldError::Swath)?;
                total += self.apply_swath(&swath, measurements[slice * b + bin]);
            }
        }
        Ok(total)
    }

    /// Fuses the runs of one slice row (west to east, bins' measurements in `ms`): contiguous
    /// runs are gathered into segments with per-cell z and R, each updated in one loop.
    fn apply_slice_row(
        &mut self,
        y: i32,
        runs: &[BinRun],
        ms: &[Measurement],
        seg: &mut Segment,
    ) -> FarFieldUpdate {
        let mut report = FarFieldUpdate::default();
        let dy = y.wrapping_sub(self.origin.y);
        if !(0..H as i32).contains(&dy) {
            for r in runs {
                report.outside += (r.x_end - r.x_start) as usize;
            }
            return report;
        }
        let sy = y.rem_euclid(H as i32) as usize;
        seg.len = 0;
        for run in runs {
            let m = ms[run.bin];
            let mut x = run.x_start;
            while x < run.x_end {
                if seg.len == SEGMENT || (seg.len > 0 && seg.x0 + seg.len as i32 != x) {
                    self.flush_segment(sy, seg, &mut report);
                }
                if seg.len == 0 {
                    seg.x0 = x;
                }
                let n = ((run.x_end - x) as usize).min(SEGMENT - seg.len);
                // Whole groups of four: the padding past `len` is overwritten by the next run
                // or never read as a cell's measurement.
                let (zv, rv) = ([m.cost; 4], [m.variance; 4]);
                let mut i = seg.len;
                while i < seg.len + n {
                    seg.z[i..i + 4].copy_from_slice(&zv);
                    seg.r[i..i + 4].copy_from_slice(&rv);
                    i += 4;
                }
                seg.len += n;
                x += n as i32;
            }
        }
        self.flush_segment(sy, seg, &mut report);
        report
    }

    /// Updates the gathered segment (clipped to the window, circularly indexed) and empties it.
    fn flush_segment(&mut self, sy: usize, seg: &mut Segment, report: &mut FarFieldUpdate) {
        let n_all = seg.len;
        seg.len = 0;
        if n_all == 0 {
            return;
        }
        let ox = self.origin.x;
        let x0 = seg.x0.max(ox);
        let x1 = (seg.x0 + n_all as i32).min(ox + W as i32);
        if x1 <= x0 {
            report.outside += n_all;
            return;
        }
        let n = (x1 - x0) as usize;
        report.outside += n_all - n;
        let off = (x0 - seg.x0) as usize;
        let s0 = x0.rem_euclid(W as i32) as usize;
        let (step, q) = (self.step, self.fusion.process_noise);
        let first = n.min(W - s0);
        for (start, len, o) in [(s0, first, off), (0, n - first, off + first)] {
            if len == 0 {
                continue;
            }
            let frozen = kalman_update_zr(
                &mut self.mean[sy],
                &mut self.variance[sy],
                &mut self.stamp[sy],
                start..start + len,
                &seg.z[o..],
                &seg.r[o..],
                q,
                step,
            );
            report.updated += len - frozen;
            report.frozen += frozen;
        }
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
        for x in entering(origin.x, W, sx) {
            let s = x.rem_euclid(W as i32) as usize;
            for y in 0..H {
                self.reset_slot(s, y);
            }
            reset += H;
        }
        for y in entering(origin.y, H, sy) {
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

    /// Keeps a robot at `cell` well inside the window: re-centres it when the robot is more than
    /// a quarter of the window from its centre (so a 100 m far field fits in 512 cells at
    /// 1 m). Returns the cells reset, 0 when it did not move.
    pub fn follow(&mut self, cell: CellIndex) -> usize {
        let centre = self.origin.offset(W as i32 / 2, H as i32 / 2);
        if (cell.x - centre.x).abs() > W as i32 / 4 || (cell.y - centre.y).abs() > H as i32 / 4 {
            self.center_on(cell)
        } else {
            0
        }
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

/// World coordinates that enter a window of `size` starting at `start` after it moved by
/// `shift` (|shift| < size): on the high side for a positive shift, the low side otherwise.
fn entering(start: i32, size: usize, shift: i64) -> core::ops::Range<i32> {
    let (size, shift) = (size as i32, shift as i32);
    if shift > 0 {
        (start + size - shift)..(start + size)
    } else {
        start..(start - shift)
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

/// Cells gathered per segment of a slice row (longer runs are split).
const SEGMENT: usize = 128;

/// A contiguous row segment being gathered: world columns `x0..x0 + len` with per-cell z, R.
struct Segment {
    x0: i32,
    len: usize,
    /// Per-cell z and R, padded by a group of four.
    z: [f32; SEGMENT + 4],
    r: [f32; SEGMENT + 4],
}

impl Segment {
    fn new() -> Self {
        Self {
            x0: 0,
            len: 0,
            z: [0.0; SEGMENT + 4],
            r: [0.0; SEGMENT + 4],
        }
    }
}

/// [`kalman_update`] on cells `range` of one grid row, with a measurement per cell (`z[i]`,
/// `r[i]` for cell `range.start + i`). On x86-64 four cells go at a time in SSE2 (part of the
/// baseline, so no runtime detection) with the same IEEE operations as the scalar loop, hence
/// bit-identical results; frozen lanes are kept by bitwise selects, never by arithmetic, so a
/// frozen +inf mean survives. A last partial group runs as a full one when the row and the
/// measurement slices extend far enough, its extra lanes masked like frozen ones (their bits
/// are stored back unchanged). Returns the number of frozen cells in `range`.
#[inline]
#[allow(clippy::too_many_arguments)]
fn kalman_update_zr(
    mean: &mut [f32],
    variance: &mut [f32],
    stamp: &mut [u32],
    range: core::ops::Range<usize>,
    z: &[f32],
    r: &[f32],
    q: f32,
    step: u32,
) -> usize {
    let row = mean.len().min(variance.len()).min(stamp.len());
    let end = range.end.min(row);
    let start = range.start.min(end);
    let n = (end - start).min(z.len()).min(r.len());
    let end = start + n;
    let mut frozen = 0usize;
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    {
        use core::arch::x86_64::*;
        // Lanes of the last group that may be computed (and masked) past the range.
        let room = (row - end).min(z.len() - n).min(r.len() - n);
        // SAFETY: SSE2 is part of the x86-64 baseline. Group i covers row slots
        // start + i .. start + i + 4 and measurement slots i .. i + 4; a group runs only when
        // i + 4 ≤ n + room, so both lie inside the slices (row ≥ end + room, z, r ≥ n + room).
        // Loads and stores are unaligned.
        unsafe {
            let ones = _mm_set1_epi32(-1);
            let stepv = _mm_set1_epi32(step as i32);
            let qv = _mm_set1_ps(q);
            let zero = _mm_setzero_ps();
            let one = _mm_set1_ps(1.0);
            let lane = _mm_set_epi32(3, 2, 1, 0);
            let (pm, pv, pt) = (
                mean.as_mut_ptr().add(start),
                variance.as_mut_ptr().add(start),
                stamp.as_mut_ptr().add(start),
            );
            // Frozen lanes counted per lane (each mask lane is −1 when counted).
            let mut count = _mm_setzero_si128();
            // One group at i; lanes in `outside` are kept as they are and not counted.
            let mut group = |i: usize, outside: __m128i| {
                let x = _mm_loadu_ps(pm.add(i));
                let v = _mm_loadu_ps(pv.add(i));
                let t = _mm_loadu_si128(pt.add(i) as *const __m128i);
                let zz = _mm_loadu_ps(z.as_ptr().add(i));
                let rr = _mm_loadu_ps(r.as_ptr().add(i));
                let fm = _mm_cmpeq_epi32(t, ones);
                let keepi = _mm_or_si128(fm, outside);
                let keep = _mm_castsi128_ps(keepi);
                let p = _mm_add_ps(v, _mm_mul_ps(qv, _mm_cvtepi32_ps(_mm_sub_epi32(stepv, t))));
                let sv = _mm_add_ps(p, rr);
                let k = _mm_and_ps(_mm_div_ps(p, sv), _mm_cmpgt_ps(sv, zero));
                let xn = _mm_add_ps(x, _mm_mul_ps(k, _mm_sub_ps(zz, x)));
                let vn = _mm_mul_ps(_mm_sub_ps(one, k), p);
                let xo = _mm_or_ps(_mm_and_ps(keep, x), _mm_andnot_ps(keep, xn));
                let vo = _mm_or_ps(_mm_and_ps(keep, v), _mm_andnot_ps(keep, vn));
                let to = _mm_or_si128(_mm_and_si128(keepi, t), _mm_andnot_si128(keepi, stepv));
                _mm_storeu_ps(pm.add(i), xo);
                _mm_storeu_ps(pv.add(i), vo);
                _mm_storeu_si128(pt.add(i) as *mut __m128i, to);
                count = _mm_sub_epi32(count, _mm_andnot_si128(outside, fm));
            };
            let none = _mm_setzero_si128();
            while done + 4 <= n {
                group(done, none);
                done += 4;
            }
            if done < n && n + room >= done + 4 {
                // Lanes at or past n are outside the range.
                group(
                    done,
                    _mm_cmpgt_epi32(lane, _mm_set1_epi32((n - done) as i32 - 1)),
                );
                done = n;
            }
            let mut lanes = [0u32; 4];
            _mm_storeu_si128(lanes.as_mut_ptr() as *mut __m128i, count);
            frozen += lanes.iter().sum::<u32>() as usize;
        }
        done = done.min(n);
    }
    let (mean, variance, stamp) = (
        &mut mean[start..end],
        &mut variance[start..end],
        &mut stamp[start..end],
    );
    for i in done..n {
        let (x, v, t) = (mean[i], variance[i], stamp[i]);
        let is_frozen = t == FROZEN;
        let p = v + q * (step.wrapping_sub(t) as i32) as f32;
        let s = p + r[i];
        let k = if s > 0.0 { p / s } else { 0.0 };
        mean[i] = if is_frozen { x } else { x + k * (z[i] - x) };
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

    /// The slice-row path of `fuse_frame` equals fusing each (slice, bin) swath on its own, bit
    /// for bit and in its report, with frozen (+inf) cells, window clipping and wrap-around.
    #[test]
    fn fuse_frame_equals_per_swath_updates() {
        let mut cfg = PolarConfig::default();
        cfg.range_edges = heapless::Vec::from_slice(&[0.0, 3.0, 9.5, 17.0, 40.0]).unwrap();
        for slices in [5usize, 8, 13] {
            cfg.slice_width = core::f32::consts::TAU / slices as f32;
            let geo = PolarGeometry::new(&cfg, 1.0).unwrap();
            let k = geo.slice_count() * geo.bin_count();
            let mut seed = 0x1234_5678_u32;
            let mut rnd = || {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (seed >> 8) as f32 / (1u32 << 24) as f32
            };
            for (robot, yaw) in [
                (CellIndex::new(0, 0), 0.3),
                (CellIndex::new(-30, 20), 2.0),
                (CellIndex::new(25, -22), -1.1),
            ] {
                let mut a = grid();
                // Frozen cells, some impassable, and a window that wraps.
                a.move_window(CellIndex::new(-45, -30));
                for i in 0..300 {
                    let c = CellIndex::new((i * 37 % 90) - 45, (i * 53 % 70) - 35);
                    let cost = if i % 3 == 0 { f32::INFINITY } else { rnd() };
                    a.observe_local(c, cost).unwrap();
                }
                a.process_noise_step();
                let mut b = a.clone();
                let ms: [Measurement; 64] =
                    core::array::from_fn(|i| m(rnd() * 5.0, if i % 7 == 0 { 0.0 } else { rnd() }));
                let ms = &ms[..k];
                for _ in 0..2 {
                    let got = a.fuse_frame(&geo, robot, yaw, ms).unwrap();
                    let mut want = FarFieldUpdate::default();
                    for s in 0..geo.slice_count() {
                        for bin in 0..geo.bin_count() {
                            let sw = geo.swath(robot, yaw, s, bin).unwrap();
                            want += b.observe_swath(&sw, ms[s * geo.bin_count() + bin]).unwrap();
                        }
                    }
                    assert_eq!(got, want);
                    assert!(
                        got.updated > 0 && got.frozen > 0 && got.outside > 0,
                        "{got:?}"
                    );
                    for y in 0..48 {
                        for x in 0..64 {
                            assert_eq!(a.mean[y][x].to_bits(), b.mean[y][x].to_bits());
                            assert_eq!(a.variance[y][x].to_bits(), b.variance[y][x].to_bits());
                            assert_eq!(a.stamp[y][x], b.stamp[y][x]);
                        }
                    }
                    a.process_noise_step();
                    b.process_noise_step();
                }
            }
        }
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
