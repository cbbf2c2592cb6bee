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
use crate::polar::{FrameRows, FrameRun, PaintedRow, PolarGeometry, RowWork, Swath, SwathError};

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
    /// controller — without building it on the stack. On the heap, use
    /// [`new_boxed`](Self::new_boxed) (feature `alloc`).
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

    /// Builds a grid straight on the heap, never on the stack (grids are megabytes): the safe
    /// form of [`init_in_place`](Self::init_in_place) into a `Box`. Needs the `alloc` feature.
    #[cfg(any(test, feature = "alloc"))]
    pub fn new_boxed(
        fusion: FusionConfig,
        origin: CellIndex,
    ) -> Result<alloc::boxed::Box<Self>, ConfigError> {
        // Nothing is allocated for a configuration that is rejected.
        fusion.validate()?;
        let mut slot = alloc::boxed::Box::<Self>::new_uninit();
        Self::init_in_place(&mut slot, fusion, origin)?;
        // SAFETY: init_in_place returned Ok, so it wrote every field.
        Ok(unsafe { slot.assume_init() })
    }

    /// Resets the grid in its own storage, as [`new`](Self::new) would build it (all of its
    /// history forgotten), without building one on the stack. On error the grid is unchanged.
    pub fn reset(&mut self, fusion: FusionConfig, origin: CellIndex) -> Result<(), ConfigError> {
        fusion.validate()?;
        self.fusion = fusion;
        self.origin = origin;
        self.step = 0;
        for row in &mut self.mean {
            row.fill(fusion.initial_mean);
        }
        for row in &mut self.variance {
            row.fill(fusion.initial_variance);
        }
        for row in &mut self.stamp {
            row.fill(0);
        }
        Ok(())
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
        // Checks the yaw, before anything is written.
        let Some(mut rows) = geometry
            .frame_rows(robot, left_yaw)
            .map_err(FarFieldError::Swath)?
        else {
            // Slices wider than π: one swath at a time.
            let mut total = FarFieldUpdate::default();
            for slice in 0..k {
                let wedge = geometry
                    .slice_wedge(left_yaw, slice)
                    .map_err(FarFieldError::Swath)?;
                for bin in 0..b {
                    let swath = geometry
                        .swath_in_wedge(robot, wedge, bin)
                        .map_err(FarFieldError::Swath)?;
                    for run in swath.runs() {
                        total += self.apply_run(
                            run.y,
                            run.x_start,
                            run.x_end,
                            measurements[slice * b + bin],
                        );
                    }
                }
            }
            return Ok(total);
        };
        Ok(self.fuse_rows(&mut rows, measurements, b))
    }

    /// Fuses a frame's rows (see [`fuse_frame`](Self::fuse_frame)), the row geometry, the
    /// painting and the filter compiled for AVX2 where the CPU has it.
    fn fuse_rows(
        &mut self,
        rows: &mut FrameRows,
        measurements: &[Measurement],
        b: usize,
    ) -> FarFieldUpdate {
        #[cfg(target_arch = "x86_64")]
        if simd::has_avx2() {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.fuse_rows_avx2(rows, measurements, b) };
        }
        self.fuse_rows_with::<false>(rows, measurements, b)
    }

    /// [`fuse_rows_with`](Self::fuse_rows_with) in AVX2 code.
    ///
    /// # Safety
    /// The CPU has AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn fuse_rows_avx2(
        &mut self,
        rows: &mut FrameRows,
        measurements: &[Measurement],
        b: usize,
    ) -> FarFieldUpdate {
        self.fuse_rows_with::<true>(rows, measurements, b)
    }

    /// The frame loop; `AVX2`: compiled where AVX2 may be used.
    #[inline(always)]
    fn fuse_rows_with<const AVX2: bool>(
        &mut self,
        rows: &mut FrameRows,
        measurements: &[Measurement],
        b: usize,
    ) -> FarFieldUpdate {
        let mut total = FarFieldUpdate::default();
        let mut seg = Segment::new();
        // Per-cell z and R of a painted row, padded by two groups.
        let mut zb = [0.0f32; PAINT + 2 * LANES];
        let mut rb = [0.0f32; PAINT + 2 * LANES];
        while let Some(work) = rows.next_row_painted::<AVX2>(measurements, b, &mut zb, &mut rb) {
            match work {
                RowWork::Painted(row) => total += self.apply_painted_row::<AVX2>(&row, &zb, &rb),
                RowWork::Runs(row) if row.disjoint => {
                    total += self.apply_frame_row(row.y, row.runs, measurements, b, &mut seg)
                }
                RowWork::Runs(row) => {
                    // Overlapping slices: run by run, in the per-swath order.
                    for r in row.runs {
                        let m = measurements[r.slice as usize * b + r.bin as usize];
                        total += self.apply_run(row.y, r.x_start, r.x_end, m);
                    }
                }
            }
        }
        total
    }

    /// Fuses a disjoint, west-to-east frame row (`ms[slice · B + bin]` for its runs): contiguous
    /// runs are gathered into segments with per-cell z and R, each updated in one loop.
    #[inline(always)]
    fn apply_frame_row(
        &mut self,
        y: i32,
        runs: &[FrameRun],
        ms: &[Measurement],
        b: usize,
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
            let m = ms[run.slice as usize * b + run.bin as usize];
            let mut x = run.x_start;
            while x < run.x_end {
                if seg.len == SEGMENT || (seg.len > 0 && seg.x0 + seg.len as i32 != x) {
                    self.flush_segment(sy, seg, &mut report);
                }
                if seg.len == 0 {
                    seg.x0 = x;
                }
                let n = ((run.x_end - x) as usize).min(SEGMENT - seg.len);
                // Whole groups of LANES (len + n ≤ SEGMENT, so they fit the padding): what lands
                // past `len` is overwritten by the next run or never read as a measurement.
                let cells = seg.len..seg.len + n.next_multiple_of(LANES);
                let (zv, rv) = ([m.cost; LANES], [m.variance; LANES]);
                // Group by group, so each is a few vector stores.
                for (z, r) in seg.z[cells.clone()]
                    .chunks_exact_mut(LANES)
                    .zip(seg.r[cells].chunks_exact_mut(LANES))
                {
                    z.copy_from_slice(&zv);
                    r.copy_from_slice(&rv);
                }
                seg.len += n;
                x += n as i32;
            }
        }
        self.flush_segment(sy, seg, &mut report);
        report
    }

    /// Fuses a painted frame row: each segment's cells with their z and R from the buffers.
    #[inline(always)]
    fn apply_painted_row<const AVX2: bool>(
        &mut self,
        row: &PaintedRow,
        z: &[f32],
        r: &[f32],
    ) -> FarFieldUpdate {
        let mut report = FarFieldUpdate::default();
        let dy = row.y.wrapping_sub(self.origin.y);
        if !(0..H as i32).contains(&dy) {
            for &(lo, hi) in row.segments {
                report.outside += (hi - lo + 1) as usize;
            }
            return report;
        }
        let sy = row.y.rem_euclid(H as i32) as usize;
        for &(lo, hi) in row.segments {
            let x0 = row.dx_to_x + lo;
            let o = (x0 - row.x_base) as usize;
            self.update_stretch::<AVX2>(
                sy,
                x0,
                (hi - lo + 1) as usize,
                &z[o.min(z.len())..],
                &r[o.min(r.len())..],
                &mut report,
            );
        }
        report
    }

    /// Updates the gathered segment (clipped to the window, circularly indexed) and empties it.
    #[inline(always)]
    fn flush_segment(&mut self, sy: usize, seg: &mut Segment, report: &mut FarFieldUpdate) {
        let n_all = seg.len;
        seg.len = 0;
        if n_all == 0 {
            return;
        }
        let (z, r) = (&seg.z[..], &seg.r[..]);
        // Split borrow: the segment's buffers are read while the grid is written.
        self.update_stretch::<false>(sy, seg.x0, n_all, z, r, report);
    }

    /// Updates cells `x_start .. x_start + n_all` of slot row `sy` (clipped to the window,
    /// circularly indexed) with per-cell `z[i]`, `r[i]` for cell `x_start + i`.
    #[inline(always)]
    fn update_stretch<const AVX2: bool>(
        &mut self,
        sy: usize,
        x_start: i32,
        n_all: usize,
        z: &[f32],
        r: &[f32],
        report: &mut FarFieldUpdate,
    ) {
        if n_all == 0 {
            return;
        }
        let ox = self.origin.x;
        let x0 = x_start.max(ox);
        let x1 = (x_start + n_all as i32).min(ox + W as i32);
        if x1 <= x0 {
            report.outside += n_all;
            return;
        }
        let n = (x1 - x0) as usize;
        report.outside += n_all - n;
        let off = (x0 - x_start) as usize;
        let s0 = x0.rem_euclid(W as i32) as usize;
        let (step, q) = (self.step, self.fusion.process_noise);
        let first = n.min(W - s0);
        for (start, len, o) in [(s0, first, off), (0, n - first, off + first)] {
            if len == 0 {
                continue;
            }
            let (z, r) = (&z[o.min(z.len())..], &r[o.min(r.len())..]);
            #[cfg(target_arch = "x86_64")]
            if AVX2 && len <= z.len().min(r.len()) {
                // Straight to the AVX2 loop, which finishes every cell (masked at the end).
                let cells = simd::Cells::new(
                    &mut self.mean[sy],
                    &mut self.variance[sy],
                    &mut self.stamp[sy],
                    start,
                    len,
                    (z, r),
                    (q, step),
                );
                // SAFETY: Cells::new keeps its contract; AVX2 callers checked the CPU.
                let (_, frozen) = unsafe { simd::update_avx2(&cells) };
                report.updated += len - frozen;
                report.frozen += frozen;
                continue;
            }
            let frozen = kalman_update_zr(
                &mut self.mean[sy],
                &mut self.variance[sy],
                &mut self.stamp[sy],
                start..start + len,
                z,
                r,
                q,
                step,
            );
            report.updated += len - frozen;
            report.frozen += frozen;
        }
    }

    fn apply_swath(&mut self, swath: &Swath, m: Measurement) -> FarFieldUpdate {
        let mut report = FarFieldUpdate::default();
        for run in swath.runs() {
            report += self.apply_run(run.y, run.x_start, run.x_end, m);
        }
        report
    }

    /// Fuses `m` into cells `x_start..x_end` of row `y`.
    fn apply_run(&mut self, y: i32, x_start: i32, x_end: i32, m: Measurement) -> FarFieldUpdate {
        let mut report = FarFieldUpdate::default();
        let (ox, oy) = (self.origin.x, self.origin.y);
        let (step, q) = (self.step, self.fusion.process_noise);
        let all = (x_end - x_start) as usize;
        let dy = y.wrapping_sub(oy);
        if !(0..H as i32).contains(&dy) {
            report.outside += all;
            return report;
        }
        // Clip the run to the window's columns.
        let x0 = x_start.max(ox);
        let x1 = x_end.min(ox + W as i32);
        if x1 <= x0 {
            report.outside += all;
            return report;
        }
        report.outside += all - (x1 - x0) as usize;
        let sy = y.rem_euclid(H as i32) as usize;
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
        // Slots advance with the cells and wrap at the end of a row (no division per cell).
        let sx0 = self.origin.x.rem_euclid(W as i32) as usize;
        let mut sy = self.origin.y.rem_euclid(H as i32) as usize;
        for r in 0..H as i32 {
            let y = self.origin.y + r;
            let mut sx = sx0;
            for c in 0..W as i32 {
                f(
                    CellIndex::new(self.origin.x + c, y),
                    &self.estimate_at(sx, sy),
                );
                sx += 1;
                if sx == W {
                    sx = 0;
                }
            }
            sy += 1;
            if sy == H {
                sy = 0;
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

/// Cells gathered per segment of a frame row (longer rows are split).
const SEGMENT: usize = 256;
/// Widest row hull painted whole (wider rows go through [`Segment`]s).
const PAINT: usize = 512;
/// Cells per group of the widest SIMD kernel; segments are padded and filled by whole groups.
const LANES: usize = 8;

/// A contiguous row segment being gathered: world columns `x0..x0 + len` with per-cell z, R.
struct Segment {
    x0: i32,
    len: usize,
    /// Per-cell z and R, padded by a group.
    z: [f32; SEGMENT + LANES],
    r: [f32; SEGMENT + LANES],
}

impl Segment {
    fn new() -> Self {
        Self {
            x0: 0,
            len: 0,
            z: [0.0; SEGMENT + LANES],
            r: [0.0; SEGMENT + LANES],
        }
    }
}

/// [`kalman_update`] on cells `range` of one grid row, with a measurement per cell (`z[i]`,
/// `r[i]` for cell `range.start + i`). On x86-64 eight cells go at a time in AVX2 when the CPU
/// has it, else four in SSE2 (part of the baseline), with the same IEEE operations as the scalar
/// loop (no fused multiply-add), hence bit-identical results whichever runs. Frozen lanes are
/// kept by bitwise selects, never by arithmetic, so a frozen +inf mean survives. A last partial
/// group runs as a full one when the row and the measurement slices extend far enough, its extra
/// lanes masked like frozen ones (their bits are stored back unchanged); where they do not (the
/// end of a grid row, where the window wraps), AVX2 loads and stores it masked and SSE2 leaves it
/// to the scalar loop. Returns the number of frozen cells in `range`.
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
    kalman_update_zr_with(Kernel::Auto, mean, variance, stamp, range, z, r, q, step)
}

/// Which loop [`kalman_update_zr`] runs (tests compare them all).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(test), allow(dead_code))]
enum Kernel {
    /// The widest the CPU has.
    Auto,
    Scalar,
    Sse2,
    Avx2,
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn kalman_update_zr_with(
    kernel: Kernel,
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
    #[cfg(not(target_arch = "x86_64"))]
    let (done, mut frozen) = {
        let _ = kernel;
        (0, 0)
    };
    #[cfg(target_arch = "x86_64")]
    let (done, mut frozen) = {
        let cells = simd::Cells::new(mean, variance, stamp, start, n, (z, r), (q, step));
        // SAFETY: Cells::new keeps its contract; AVX2 runs only where detected.
        unsafe {
            match kernel {
                Kernel::Scalar => (0, 0),
                Kernel::Sse2 => simd::update_sse2(&cells),
                Kernel::Auto | Kernel::Avx2 if simd::has_avx2() => simd::update_avx2(&cells),
                Kernel::Auto | Kernel::Avx2 => simd::update_sse2(&cells),
            }
        }
    };
    let (mean, variance, stamp) = (
        &mut mean[start..end],
        &mut variance[start..end],
        &mut stamp[start..end],
    );
    for i in done.min(n)..n {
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

/// The SIMD kernels of [`kalman_update_zr`].
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::FROZEN;
    use core::arch::x86_64::*;
    use core::sync::atomic::{AtomicU8, Ordering};

    /// A stretch of a grid row with a measurement per cell: the filter runs on cells `0..n`;
    /// all five pointers are valid for reads (the row ones for writes) over `n + room` cells.
    pub(super) struct Cells {
        pub mean: *mut f32,
        pub variance: *mut f32,
        pub stamp: *mut u32,
        pub z: *const f32,
        pub r: *const f32,
        pub n: usize,
        pub room: usize,
        pub q: f32,
        pub step: u32,
    }

    impl Cells {
        /// Cells `start .. start + n` of one grid row (clamped to the row and to the
        /// measurements `z`, `r`), with `room` as far as the row and the measurements reach.
        #[inline(always)]
        pub(super) fn new(
            mean: &mut [f32],
            variance: &mut [f32],
            stamp: &mut [u32],
            start: usize,
            n: usize,
            (z, r): (&[f32], &[f32]),
            (q, step): (f32, u32),
        ) -> Self {
            let row = mean.len().min(variance.len()).min(stamp.len());
            let start = start.min(row);
            let n = n.min(row - start).min(z.len()).min(r.len());
            Self {
                // SAFETY: start ≤ row, so the offsets stay inside (or one past) the slices.
                mean: unsafe { mean.as_mut_ptr().add(start) },
                variance: unsafe { variance.as_mut_ptr().add(start) },
                stamp: unsafe { stamp.as_mut_ptr().add(start) },
                z: z.as_ptr(),
                r: r.as_ptr(),
                n,
                // Cells past n that may be loaded (and stored back unchanged).
                room: (row - start - n).min(z.len() - n).min(r.len() - n),
                q,
                step,
            }
        }
    }

    /// Whether the CPU and OS support AVX2 (detected once; no std, so by CPUID directly).
    pub(super) fn has_avx2() -> bool {
        if cfg!(target_feature = "avx2") {
            return true;
        }
        // 0: not yet detected, 1: no, 2: yes.
        static DETECTED: AtomicU8 = AtomicU8::new(0);
        match DETECTED.load(Ordering::Relaxed) {
            1 => false,
            2 => true,
            _ => {
                let yes = detect_avx2();
                DETECTED.store(1 + yes as u8, Ordering::Relaxed);
                yes
            }
        }
    }

    fn detect_avx2() -> bool {
        // CPUID is part of x86-64 (the unsafe is for toolchains where it was an unsafe fn).
        #[allow(unused_unsafe)]
        let (max_leaf, leaf1) = unsafe { (__cpuid(0).eax, __cpuid(1)) };
        // AVX, and OSXSAVE: the OS saves the YMM registers if XCR0 has bits 1 and 2.
        if max_leaf < 7 || leaf1.ecx & (1 << 27) == 0 || leaf1.ecx & (1 << 28) == 0 {
            return false;
        }
        // SAFETY: OSXSAVE is set, so XGETBV is enabled.
        if unsafe { xcr0() } & 0b110 != 0b110 {
            return false;
        }
        #[allow(unused_unsafe)]
        let leaf7 = unsafe { __cpuid_count(7, 0) };
        leaf7.ebx & (1 << 5) != 0
    }

    #[target_feature(enable = "xsave")]
    unsafe fn xcr0() -> u64 {
        // SAFETY: the caller checked OSXSAVE.
        unsafe { _xgetbv(0) }
    }

    /// Four cells at a time; returns (cells done, frozen among them).
    ///
    /// # Safety
    /// `c` keeps the [`Cells`] contract.
    pub(super) unsafe fn update_sse2(c: &Cells) -> (usize, usize) {
        // SAFETY: SSE2 is part of the x86-64 baseline. Group i covers cells i .. i + 4 and runs
        // only when i + 4 ≤ n + room (Cells' contract). Loads and stores are unaligned.
        unsafe {
            let frozen_stamp = _mm_set1_epi32(FROZEN as i32);
            let stepv = _mm_set1_epi32(c.step as i32);
            let qv = _mm_set1_ps(c.q);
            let zero = _mm_setzero_ps();
            let one = _mm_set1_ps(1.0);
            let lane = _mm_set_epi32(3, 2, 1, 0);
            // Frozen lanes counted per lane (each mask lane is −1 when counted).
            let mut count = _mm_setzero_si128();
            // One group at i; lanes in `outside` are kept as they are and not counted.
            let mut group = |i: usize, outside: __m128i| {
                let x = _mm_loadu_ps(c.mean.add(i));
                let v = _mm_loadu_ps(c.variance.add(i));
                let t = _mm_loadu_si128(c.stamp.add(i) as *const __m128i);
                let z = _mm_loadu_ps(c.z.add(i));
                let r = _mm_loadu_ps(c.r.add(i));
                let fm = _mm_cmpeq_epi32(t, frozen_stamp);
                let keepi = _mm_or_si128(fm, outside);
                let keep = _mm_castsi128_ps(keepi);
                let p = _mm_add_ps(v, _mm_mul_ps(qv, _mm_cvtepi32_ps(_mm_sub_epi32(stepv, t))));
                let s = _mm_add_ps(p, r);
                let k = _mm_and_ps(_mm_div_ps(p, s), _mm_cmpgt_ps(s, zero));
                let xn = _mm_add_ps(x, _mm_mul_ps(k, _mm_sub_ps(z, x)));
                let vn = _mm_mul_ps(_mm_sub_ps(one, k), p);
                let xo = _mm_or_ps(_mm_and_ps(keep, x), _mm_andnot_ps(keep, xn));
                let vo = _mm_or_ps(_mm_and_ps(keep, v), _mm_andnot_ps(keep, vn));
                let to = _mm_or_si128(_mm_and_si128(keepi, t), _mm_andnot_si128(keepi, stepv));
                _mm_storeu_ps(c.mean.add(i), xo);
                _mm_storeu_ps(c.variance.add(i), vo);
                _mm_storeu_si128(c.stamp.add(i) as *mut __m128i, to);
                count = _mm_sub_epi32(count, _mm_andnot_si128(outside, fm));
            };
            let mut done = 0;
            while done + 4 <= c.n {
                group(done, _mm_setzero_si128());
                done += 4;
            }
            if done < c.n && c.n + c.room >= done + 4 {
                // Lanes at or past n are outside the range.
                group(
                    done,
                    _mm_cmpgt_epi32(lane, _mm_set1_epi32((c.n - done) as i32 - 1)),
                );
                done = c.n;
            }
            let mut lanes = [0u32; 4];
            _mm_storeu_si128(lanes.as_mut_ptr() as *mut __m128i, count);
            (done, lanes.iter().sum::<u32>() as usize)
        }
    }

    /// Eight cells at a time, all of them (a last partial group without room is masked);
    /// returns (cells done, frozen among them).
    ///
    /// # Safety
    /// `c` keeps the [`Cells`] contract and the CPU has AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn update_avx2(c: &Cells) -> (usize, usize) {
        // SAFETY: group i covers cells i .. i + 8 and runs only when i + 8 ≤ n + room (Cells'
        // contract), but for the masked last group, which touches only cells below n. Loads and
        // stores are unaligned.
        unsafe {
            let frozen_stamp = _mm256_set1_epi32(FROZEN as i32);
            let stepv = _mm256_set1_epi32(c.step as i32);
            let qv = _mm256_set1_ps(c.q);
            let zero = _mm256_setzero_ps();
            let one = _mm256_set1_ps(1.0);
            let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            let mut count = _mm256_setzero_si256();
            // The filter on eight cells: the new mean and variance.
            let filter = |x: __m256, v: __m256, t: __m256i, z: __m256, r: __m256| {
                let p = _mm256_add_ps(
                    v,
                    _mm256_mul_ps(qv, _mm256_cvtepi32_ps(_mm256_sub_epi32(stepv, t))),
                );
                let s = _mm256_add_ps(p, r);
                let k = _mm256_and_ps(_mm256_div_ps(p, s), _mm256_cmp_ps::<_CMP_GT_OQ>(s, zero));
                let xn = _mm256_add_ps(x, _mm256_mul_ps(k, _mm256_sub_ps(z, x)));
                (xn, _mm256_mul_ps(_mm256_sub_ps(one, k), p))
            };
            let mut group = |i: usize, outside: __m256i| {
                let x = _mm256_loadu_ps(c.mean.add(i));
                let v = _mm256_loadu_ps(c.variance.add(i));
                let t = _mm256_loadu_si256(c.stamp.add(i) as *const __m256i);
                let z = _mm256_loadu_ps(c.z.add(i));
                let r = _mm256_loadu_ps(c.r.add(i));
                let fm = _mm256_cmpeq_epi32(t, frozen_stamp);
                let keepi = _mm256_or_si256(fm, outside);
                let keep = _mm256_castsi256_ps(keepi);
                let (xn, vn) = filter(x, v, t, z, r);
                if _mm256_testz_si256(keepi, keepi) != 0 {
                    // No lane to keep (nearly every group of the far field): plain stores.
                    _mm256_storeu_ps(c.mean.add(i), xn);
                    _mm256_storeu_ps(c.variance.add(i), vn);
                    _mm256_storeu_si256(c.stamp.add(i) as *mut __m256i, stepv);
                } else {
                    // Mask lanes are all ones or all zeros, so the blends are bitwise selects.
                    _mm256_storeu_ps(c.mean.add(i), _mm256_blendv_ps(xn, x, keep));
                    _mm256_storeu_ps(c.variance.add(i), _mm256_blendv_ps(vn, v, keep));
                    _mm256_storeu_si256(
                        c.stamp.add(i) as *mut __m256i,
                        _mm256_blendv_epi8(stepv, t, keepi),
                    );
                    count = _mm256_sub_epi32(count, _mm256_andnot_si256(outside, fm));
                }
            };
            let mut done = 0;
            while done + 8 <= c.n {
                group(done, _mm256_setzero_si256());
                done += 8;
            }
            if done < c.n && c.n + c.room >= done + 8 {
                group(
                    done,
                    _mm256_cmpgt_epi32(lane, _mm256_set1_epi32((c.n - done) as i32 - 1)),
                );
                done = c.n;
            } else if done < c.n {
                // No room past the range (the end of a grid row, where the window wraps):
                // masked loads and stores, which touch only the lanes inside.
                let inside = _mm256_cmpgt_epi32(_mm256_set1_epi32((c.n - done) as i32), lane);
                let i = done;
                let x = _mm256_maskload_ps(c.mean.add(i), inside);
                let v = _mm256_maskload_ps(c.variance.add(i), inside);
                let t = _mm256_maskload_epi32(c.stamp.add(i) as *const i32, inside);
                let z = _mm256_maskload_ps(c.z.add(i), inside);
                let r = _mm256_maskload_ps(c.r.add(i), inside);
                let fm = _mm256_and_si256(_mm256_cmpeq_epi32(t, frozen_stamp), inside);
                let (xn, vn) = filter(x, v, t, z, r);
                // Stored: the lanes inside that are not frozen.
                let live = _mm256_andnot_si256(fm, inside);
                _mm256_maskstore_ps(c.mean.add(i), live, xn);
                _mm256_maskstore_ps(c.variance.add(i), live, vn);
                _mm256_maskstore_epi32(c.stamp.add(i) as *mut i32, live, stepv);
                count = _mm256_sub_epi32(count, fm);
                done = c.n;
            }
            let mut lanes = [0u32; 8];
            _mm256_storeu_si256(lanes.as_mut_ptr() as *mut __m256i, count);
            (done, lanes.iter().sum::<u32>() as usize)
        }
    }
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

    /// The frame-row path of `fuse_frame` equals fusing each (slice, bin) swath on its own, bit
    /// for bit and in its report, with frozen (+inf) cells, window clipping and wrap-around.
    #[test]
    fn fuse_frame_equals_per_swath_updates() {
        let mut cfg = PolarConfig::default();
        cfg.range_edges = heapless::Vec::from_slice(&[0.0, 3.0, 9.5, 17.0, 40.0]).unwrap();
        // The last two panoramas' last slice overlaps the first (K·Δθ > 2π): those rows go
        // run by run in slice order.
        // Forward cameras leave a gap without slices, on one side of the rows or (the widest,
        // whose slices span more than π) between slices on both ends of the same row.
        let pano = crate::config::CameraModel::Panorama;
        let forward = |fov| crate::config::CameraModel::Forward { fov };
        for (camera, slices, widen) in [
            (pano, 5usize, 1.0),
            (pano, 8, 1.0),
            (pano, 13, 1.0),
            (pano, 7, 0.93),
            (pano, 6, 1.07),
            (forward(2.0), 3, 1.0),
            // K = 3 slices of 1.45 rad: 4.35 rad in all.
            (forward(3.0), 2, 0.9667),
        ] {
            cfg.camera = camera;
            cfg.slice_width = camera.fov() / slices as f32 * widen;
            let geo = PolarGeometry::new(&cfg, 1.0).unwrap();
            let k = geo.slice_count() * geo.bin_count();
            let mut seen = FarFieldUpdate::default();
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
                    // The portable row loop (what a CPU without AVX2 runs) agrees too.
                    let mut c = a.clone();
                    let mut rows = geo.frame_rows(robot, yaw).unwrap().unwrap();
                    let portable = c.fuse_rows_with::<false>(&mut rows, ms, geo.bin_count());
                    let got = a.fuse_frame(&geo, robot, yaw, ms).unwrap();
                    assert_eq!(portable, got);
                    for y in 0..48 {
                        assert_eq!(c.mean[y].map(f32::to_bits), a.mean[y].map(f32::to_bits));
                        assert_eq!(
                            c.variance[y].map(f32::to_bits),
                            a.variance[y].map(f32::to_bits)
                        );
                        assert_eq!(c.stamp[y], a.stamp[y]);
                    }
                    let mut want = FarFieldUpdate::default();
                    for s in 0..geo.slice_count() {
                        for bin in 0..geo.bin_count() {
                            let sw = geo.swath(robot, yaw, s, bin).unwrap();
                            want += b.observe_swath(&sw, ms[s * geo.bin_count() + bin]).unwrap();
                        }
                    }
                    assert_eq!(got, want);
                    seen += got;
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
            // Each camera's frames updated cells, met frozen ones and left the window.
            assert!(
                seen.updated > 0 && seen.frozen > 0 && seen.outside > 0,
                "{camera:?}: {seen:?}"
            );
        }
    }

    /// The SSE2 and AVX2 loops equal the scalar one bit for bit, frozen counts included, over
    /// every length and tail (masked lanes past the range, or none to borrow), with frozen
    /// +inf cells, stale stamps and P + R = 0.
    #[test]
    fn simd_kernels_equal_scalar() {
        const N: usize = 48;
        let mut seed = 0x2545_f491_u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        let mut mean = [0.0f32; N];
        let mut variance = [0.0f32; N];
        let mut stamp = [0u32; N];
        let (mut z, mut r) = ([0.0f32; N], [0.0f32; N]);
        for i in 0..N {
            let kind = i % 5;
            mean[i] = if kind == 0 {
                f32::INFINITY
            } else {
                rnd() * 3.0
            };
            variance[i] = if kind == 1 { 0.0 } else { rnd() };
            // Kind 1 at the current step with variance 0: P = 0, and R = 0 at i = 21.
            stamp[i] = match kind {
                0 | 4 => FROZEN,
                1 => 9,
                2 => 7,
                _ => 3,
            };
            z[i] = rnd() * 2.0;
            r[i] = if i % 7 == 0 { 0.0 } else { rnd() };
        }
        let kernels = if cfg!(target_arch = "x86_64") {
            &[Kernel::Sse2, Kernel::Avx2, Kernel::Auto][..]
        } else {
            &[Kernel::Auto][..]
        };
        let mut compared = 0;
        for start in 0..5 {
            for end in start..N {
                // A measurement slice that ends at the range, or a few cells past it.
                for extra in [0, 3, 8] {
                    let zl = (end - start + extra).min(N - start);
                    let run = |kernel| {
                        let (mut m, mut v, mut t) = (mean, variance, stamp);
                        let frozen = kalman_update_zr_with(
                            kernel,
                            &mut m,
                            &mut v,
                            &mut t,
                            start..end,
                            &z[start..start + zl],
                            &r[start..start + zl],
                            0.01,
                            9,
                        );
                        (m.map(f32::to_bits), v.map(f32::to_bits), t, frozen)
                    };
                    let want = run(Kernel::Scalar);
                    for &k in kernels {
                        assert_eq!(run(k), want, "{k:?} {start}..{end} +{extra}");
                        compared += 1;
                    }
                }
            }
        }
        assert!(compared > 1000);
        #[cfg(target_arch = "x86_64")]
        if !simd::has_avx2() {
            extern crate std;
            std::eprintln!("note: no AVX2 here; Kernel::Avx2 ran the SSE2 loop");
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
    fn for_each_cell_visits_the_window_in_row_major_order() {
        let mut g = grid();
        g.observe_local(CellIndex::new(1, 1), 0.3).unwrap();
        // An origin that is no multiple of the size, so slots wrap inside rows and columns.
        g.move_window(CellIndex::new(-3, 5));
        g.observe_local(CellIndex::new(-2, 7), 0.7).unwrap();
        g.process_noise_step();
        let (w, h) = (g.mean[0].len() as i32, g.mean.len() as i32);
        let mut n = 0;
        g.for_each_cell(|cell, e| {
            let (c, r) = (n % w, n / w);
            assert_eq!(cell, CellIndex::new(-3 + c, 5 + r));
            assert_eq!(Some(*e), g.estimate(cell));
            n += 1;
        });
        assert_eq!(n, w * h);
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
    fn new_boxed_matches_new() {
        let a = Small::new_boxed(FusionConfig::default(), CellIndex::new(-32, -24)).unwrap();
        let b = grid();
        assert_eq!((a.mean, a.variance, a.stamp), (b.mean, b.variance, b.stamp));
        assert_eq!((a.origin, a.step, a.fusion), (b.origin, b.step, b.fusion));
        let mut bad = FusionConfig::default();
        bad.initial_variance = -1.0;
        assert!(Small::new_boxed(bad, CellIndex::new(0, 0)).is_err());
    }

    #[test]
    fn reset_matches_new() {
        let mut a = grid();
        a.observe_local(CellIndex::new(3, 4), 0.2).unwrap();
        a.process_noise_step();
        let mut fusion = FusionConfig::default();
        fusion.initial_mean = 2.0;
        let mut bad = fusion;
        bad.process_noise = f32::NAN;
        let before = a.clone();
        assert!(a.reset(bad, CellIndex::new(1, 2)).is_err());
        assert_eq!(
            (a.mean, a.stamp, a.step),
            (before.mean, before.stamp, before.step)
        );
        a.reset(fusion, CellIndex::new(1, 2)).unwrap();
        let b = Small::new(fusion, CellIndex::new(1, 2)).unwrap();
        assert_eq!((a.mean, a.variance, a.stamp), (b.mean, b.variance, b.stamp));
        assert_eq!((a.origin, a.step, a.fusion), (b.origin, b.step, b.fusion));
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
