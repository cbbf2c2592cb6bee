//! [`KalmanGrid`]: the storage, the belief it holds and the rolling window.

use core::mem::MaybeUninit;

use super::{CellEstimate, FROZEN, LocalObservationError, STEP_LIMIT};
use crate::config::{ConfigError, FusionConfig};
use crate::geometry::CellIndex;

/// The rolling Kalman grid, W columns by H rows, with all storage inline so it can live in a
/// `static` (see [`KalmanGrid::init_in_place`]).
///
/// Storage is structure-of-arrays (means, variances, stamps), so the swath update over a row
/// run is a branch-free loop the compiler vectorises.
#[derive(Debug, Clone)]
pub struct KalmanGrid<const W: usize, const H: usize> {
    pub(super) fusion: FusionConfig,
    /// World cell at the window's south-west corner.
    pub(super) origin: CellIndex,
    pub(super) step: u32,
    pub(super) mean: [[f32; W]; H],
    pub(super) variance: [[f32; W]; H],
    /// Step at which the variance was last written, or [`FROZEN`].
    pub(super) stamp: [[u32; W]; H],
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
    /// `new_boxed` (feature `alloc`).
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
