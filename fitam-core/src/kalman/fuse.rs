//! Far-field measurements into the grid: one swath, or a whole frame row by row (the row
//! geometry, the painting and the filter compiled for AVX2 where the CPU has it).

#[cfg(target_arch = "x86_64")]
use super::simd;
use super::update::{kalman_update, kalman_update_zr};
use super::{FarFieldError, FarFieldUpdate, KalmanGrid, check_measurement};
use crate::cost::Measurement;
use crate::geometry::CellIndex;
use crate::polar::{FrameRows, FrameRun, PaintedRow, PolarGeometry, RowWork, Swath};

impl<const W: usize, const H: usize> KalmanGrid<W, H> {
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
    pub(super) fn fuse_rows_with<const AVX2: bool>(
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
