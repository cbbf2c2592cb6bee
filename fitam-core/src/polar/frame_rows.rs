//! [`FrameRows`]: the runs of all K × B polar bins of a frame, one grid row at a time.

use core::f32::consts::TAU;

use super::geometry::{PolarGeometry, SliceWedge, SwathError, WedgeKind};
use super::swath::{EMPTY, Span, Swath, ccw_span, complement, intersect, outer_extent};
use super::sweep::{HalfSweep, crossing_slack};
use crate::config::{MAX_RANGE_BINS, MAX_SLICES};
use crate::geometry::CellIndex;

/// One run of a [`FrameRows`] row: cells `x_start..x_end` (world columns) of polar bin
/// (`slice`, `bin`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRun {
    /// Slice.
    pub slice: u16,
    /// Range bin.
    pub bin: u16,
    /// First column.
    pub x_start: i32,
    /// One past the last column.
    pub x_end: i32,
}

const NO_RUN: FrameRun = FrameRun {
    slice: 0,
    bin: 0,
    x_start: 0,
    x_end: 0,
};

/// An inclusive dx span of one range bin or one slice in the current row, with its index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Part {
    pub(crate) span: Span,
    pub(crate) index: u16,
}

const NO_PART: Part = Part {
    span: EMPTY,
    index: 0,
};

/// Most slices a row may cross and still be yielded whole.
pub(crate) const ROW_SLICES: usize = 64;
/// Runs a [`FrameRows`] row holds at once: a merge of ≤ [`ROW_SLICES`] slice spans with
/// ≤ 2 · [`MAX_RANGE_BINS`] bin spans.
const ROW_RUNS: usize = ROW_SLICES + 2 * MAX_RANGE_BINS;

/// One grid row of a frame, as [`FrameRows::next_row`] yields it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRow<'a> {
    /// World row.
    pub y: i32,
    /// The runs of every (slice, bin) in the row.
    pub runs: &'a [FrameRun],
    /// The runs are the whole row, sorted west to east and pairwise disjoint, so they may be
    /// applied in any order. Otherwise (slices that overlap, as when K·Δθ exceeds 2π, or a row
    /// crossing more than 64 slices) they are in slice order, each slice's west to east — the
    /// order per-swath updates touch the cells in — and the same row comes again with the rest.
    pub disjoint: bool,
}

/// A disjoint row whose measurements [`FrameRows::next_row_painted`] wrote into per-cell
/// buffers: world cell x of the row has its z and R at index `x − x_base`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PaintedRow<'a> {
    /// World row.
    pub y: i32,
    /// World column of buffer index 0.
    pub x_base: i32,
    /// Contiguous stretches of member cells, west to east, as inclusive dx spans.
    pub segments: &'a [(i32, i32)],
    /// World column of dx = 0.
    pub dx_to_x: i32,
}

/// One row of work from [`FrameRows::next_row_painted`].
#[derive(Debug, Clone, Copy)]
pub(crate) enum RowWork<'a> {
    /// Painted into the caller's buffers.
    Painted(PaintedRow<'a>),
    /// As runs (see [`FrameRows::next_row`]).
    Runs(FrameRow<'a>),
}

/// What a painter made of a row [`FrameRows::next_row_with`] started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Painted {
    /// The row, this many contiguous segments of it (none: no member cells).
    Segments(usize),
    /// The row's slices overlap or are too many: it comes as runs in slice order.
    Overlapping,
    /// Not painted (its hull does not fit the buffers): it comes as runs.
    Unfit,
}

/// Takes rows that [`FrameRows::next_row_with`] starts whole, painting them into its buffers.
/// (A trait rather than a closure so that the painting is always inlined into the row loop.)
pub(crate) trait RowPainter {
    /// What it made of the row just started.
    fn paint(&mut self, rows: &mut FrameRows<'_>) -> Painted;
}

/// Paints nothing: every row comes as runs.
struct NoPaint;

impl RowPainter for NoPaint {
    #[inline(always)]
    fn paint(&mut self, _: &mut FrameRows<'_>) -> Painted {
        Painted::Unfit
    }
}

/// The runs of every polar bin of a frame, one grid row at a time (see
/// [`PolarGeometry::frame_rows`]).
///
/// A row's runs are those of the bins' [`Swath::runs`] in that row (same cells). Row by row
/// rather than swath by swath, runs of neighbouring slices join into long contiguous segments;
/// each boundary ray's crossing of the row is computed once for the two slices that share it,
/// and the row's bin spans once for all slices, then merged with the slices' spans. Frames of
/// disjoint slices up to 1.5 rad wide take the rows off the robot's own by a sweep:
/// the crossings in row order, without intersecting each slice's half-planes.
#[derive(Debug, Clone)]
pub struct FrameRows<'a> {
    geometry: &'a PolarGeometry,
    origin: CellIndex,
    pub(crate) slices: usize,
    /// Boundary rays b(0) … b(K) (b(K) is b(0) when the slices close the circle) and their
    /// cotangents u0 / u1.
    pub(super) rays: [[f32; 2]; MAX_SLICES + 1],
    pub(super) cots: [f32; MAX_SLICES + 1],
    /// Offset rows each slice can reach, inclusive (its sector's bounding box).
    slice_dy: [(i32, i32); MAX_SLICES],
    /// Slices in the order they enter (first row) and leave (last row) as rows go north.
    by_entry: [u16; MAX_SLICES],
    by_exit: [u16; MAX_SLICES],
    entered: usize,
    exited: usize,
    /// Slices whose rows include the current one, one bit each.
    active: ActiveSlices,
    pub(crate) dy: i32,
    dy_end: i32,
    /// The current row's annulus: its outermost extent and bin spans, west to east.
    pub(crate) hull: Span,
    pub(crate) bin_parts: [Part; 2 * MAX_RANGE_BINS],
    pub(crate) n_bin_parts: usize,
    /// The current row is being yielded in slice order; the next part starts at this slice.
    resume: Option<usize>,
    pub(crate) slice_parts: [Part; ROW_SLICES],
    runs: [FrameRun; ROW_RUNS],
    /// Contiguous segments of a painted row (dx, inclusive).
    pub(crate) segments: [Span; ROW_RUNS],
    /// The boundary rays crossing the rows north and south of the robot, in row order, when
    /// the frame's slices allow the sweep (see [`HalfSweep`]).
    pub(crate) sweeps: Option<[HalfSweep; 2]>,
}

/// A set of slices, one bit each.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct ActiveSlices([u64; MAX_SLICES.div_ceil(64)]);

impl ActiveSlices {
    #[inline(always)]
    fn set(&mut self, s: usize, on: bool) {
        let (w, bit) = (s / 64 % self.0.len(), 1u64 << (s % 64));
        if on {
            self.0[w] |= bit;
        } else {
            self.0[w] &= !bit;
        }
    }

    /// Removes and returns the lowest slice (the highest when `highest`).
    #[inline(always)]
    fn pop(&mut self, highest: bool) -> Option<usize> {
        if highest {
            for (w, word) in self.0.iter_mut().enumerate().rev() {
                if *word != 0 {
                    let bit = 63 - word.leading_zeros() as usize;
                    *word &= !(1 << bit);
                    return Some(w * 64 + bit);
                }
            }
        } else {
            for (w, word) in self.0.iter_mut().enumerate() {
                if *word != 0 {
                    let bit = word.trailing_zeros() as usize;
                    *word &= *word - 1;
                    return Some(w * 64 + bit);
                }
            }
        }
        None
    }
}

impl PolarGeometry {
    /// The rows of all K × B polar bins of a frame taken at `origin` with its left edge along
    /// `left_yaw`, or None when the slices are wider than π (use the per-bin [`Swath`]s then).
    pub fn frame_rows(
        &self,
        origin: CellIndex,
        left_yaw: f32,
    ) -> Result<Option<FrameRows<'_>>, SwathError> {
        // Checks the yaw (and K ≥ 1).
        if self.slice_wedge(left_yaw, 0)?.kind != WedgeKind::Convex {
            return Ok(None);
        }
        let (slices, bins) = (self.slice_count, self.bin_count());
        let mut rays = [[0.0; 2]; MAX_SLICES + 1];
        let mut cots = [0.0; MAX_SLICES + 1];
        let (r2_in, r2_out) = (self.edges_sq[0], self.edges_sq[bins]);
        for i in 0..=slices.min(MAX_SLICES) {
            // The same vectors as slice_wedge's, so membership is the swaths' bit for bit.
            rays[i] = self.boundary(left_yaw, i);
            cots[i] = rays[i][0] / rays[i][1];
        }
        // The sweep needs disjoint slices (closing the circle exactly, or leaving a clear gap),
        // narrow enough for its one-sided bound, and few enough for a row's buffer.
        let w = self.slice_width;
        let disjoint = self.closes_circle || slices as f32 * w <= TAU - 0.01;
        let sweeps = (disjoint && (1e-3..=1.5).contains(&w) && slices <= ROW_SLICES).then(|| {
            let reach = libm::sqrtf(r2_out) + 3.0;
            let mut slack = [0.0; ROW_SLICES + 1];
            for (s, &u) in slack.iter_mut().zip(&rays).take(slices + 1) {
                *s = crossing_slack(u, reach);
            }
            let closes = self.closes_circle;
            [true, false].map(|north| HalfSweep::new(&rays, &cots, &slack, slices, closes, north))
        });
        let mut slice_dy = [(1, 0); MAX_SLICES];
        let (mut dy0, mut dy1) = (i32::MAX, i32::MIN);
        if sweeps.is_some() {
            // Sweeping, only the robot's row takes the slices one by one: every slice is
            // active on every row (as if its bounding box were the whole annulus's).
            let lim = libm::ceilf(libm::sqrtf(r2_out)) as i32;
            slice_dy[..slices].fill((-lim, lim));
            (dy0, dy1) = (-lim, lim);
        } else {
            for (s, rows) in slice_dy.iter_mut().enumerate().take(slices) {
                let wedge = SliceWedge {
                    right: rays[s + 1],
                    left: rays[s],
                    kind: WedgeKind::Convex,
                };
                let bb = Swath::new(origin, wedge, r2_in, r2_out).bbox;
                *rows = (bb[2], bb[3]);
                dy0 = dy0.min(bb[2]);
                dy1 = dy1.max(bb[3]);
            }
        }
        let mut by_entry: [u16; MAX_SLICES] = core::array::from_fn(|s| s as u16);
        let mut by_exit = by_entry;
        if sweeps.is_none() {
            by_entry[..slices].sort_unstable_by_key(|&s| slice_dy[s as usize].0);
            by_exit[..slices].sort_unstable_by_key(|&s| slice_dy[s as usize].1);
        }
        Ok(Some(FrameRows {
            geometry: self,
            origin,
            slices,
            rays,
            cots,
            slice_dy,
            by_entry,
            by_exit,
            entered: 0,
            exited: 0,
            active: ActiveSlices::default(),
            dy: dy0.saturating_sub(1),
            dy_end: dy1,
            hull: EMPTY,
            bin_parts: [NO_PART; 2 * MAX_RANGE_BINS],
            n_bin_parts: 0,
            resume: None,
            slice_parts: [NO_PART; ROW_SLICES],
            runs: [NO_RUN; ROW_RUNS],
            segments: [EMPTY; ROW_RUNS],
            sweeps,
        }))
    }
}

impl FrameRows<'_> {
    /// `outer_extent(dy², edges_sq[e])`, −1 for None, from the geometry's table where it has one.
    #[inline(always)]
    fn extent(&self, dy: i32, e: usize) -> i32 {
        let g = self.geometry;
        let ady = dy.unsigned_abs() as usize;
        if ady < g.extent_rows {
            g.extents[ady * g.edges_sq.len() + e] as i32
        } else {
            outer_extent(dy * dy, g.edges_sq[e]).unwrap_or(-1)
        }
    }

    /// Sets up row `dy` (the one after the current): its active slices, hull and bin spans.
    /// False when no bin reaches it.
    #[inline(always)]
    fn start_row(&mut self, dy: i32) -> bool {
        self.dy = dy;
        // A slice is active from its first row to its last, so every slice with cells in the
        // row is (a slice may be active without any).
        while self.entered < self.slices
            && self.slice_dy[self.by_entry[self.entered] as usize].0 <= dy
        {
            self.active.set(self.by_entry[self.entered] as usize, true);
            self.entered += 1;
        }
        while self.exited < self.slices && self.slice_dy[self.by_exit[self.exited] as usize].1 < dy
        {
            self.active.set(self.by_exit[self.exited] as usize, false);
            self.exited += 1;
        }
        let bins = self.geometry.bin_count();
        let mut outer = self.extent(dy, bins);
        if outer < 0 {
            return false;
        }
        self.hull = (-outer, outer);
        let mut east = [NO_PART; MAX_RANGE_BINS];
        let (mut n, mut n_east) = (0, 0);
        // Bins outer to inner: west parts come out west to east, east parts east to west.
        for b in (0..bins).rev() {
            let a_out = outer;
            if a_out < 0 {
                // Inside every edge below too: no inner bin reaches this row.
                break;
            }
            let inner = self.extent(dy, b);
            outer = inner;
            let index = b as u16;
            if inner < 0 {
                // The row misses the bin's inner circle: one span, less the robot's own cell,
                // which belongs to no swath.
                if dy == 0 {
                    if a_out > 0 {
                        self.bin_parts[n] = Part {
                            span: (-a_out, -1),
                            index,
                        };
                        east[n_east] = Part {
                            span: (1, a_out),
                            index,
                        };
                        (n, n_east) = (n + 1, n_east + 1);
                    }
                } else {
                    self.bin_parts[n] = Part {
                        span: (-a_out, a_out),
                        index,
                    };
                    n += 1;
                }
            } else if inner < a_out {
                self.bin_parts[n] = Part {
                    span: (-a_out, -inner - 1),
                    index,
                };
                east[n_east] = Part {
                    span: (inner + 1, a_out),
                    index,
                };
                (n, n_east) = (n + 1, n_east + 1);
            }
        }
        for p in east[..n_east].iter().rev() {
            self.bin_parts[n] = *p;
            n += 1;
        }
        self.n_bin_parts = n;
        true
    }

    /// The dx of the current row inside slice `s`'s wedge, within the hull. `cache` holds the
    /// last boundary ray's span (ray index, span): neighbouring slices share a ray, so the ray
    /// the next slice shares (its right one going backwards, else its left) goes last.
    #[inline(always)]
    fn wedge_span(&self, s: usize, backwards: bool, cache: &mut (usize, Span)) -> Span {
        let (dy, (hx0, hx1)) = (self.dy, self.hull);
        let right_first = backwards;
        let mut ray = |j: usize| {
            if cache.0 != j {
                *cache = (j, ccw_span(self.rays[j], self.cots[j], dy, hx0, hx1));
            }
            cache.1
        };
        let (right, left) = if right_first {
            let r = ray(s + 1);
            (r, ray(s))
        } else {
            let l = ray(s);
            (ray(s + 1), l)
        };
        intersect(right, complement(left, hx0, hx1))
    }

    #[inline(always)]
    fn slice_in_row(&self, s: usize) -> bool {
        let (lo, hi) = self.slice_dy[s];
        lo <= self.dy && self.dy <= hi
    }

    /// Collects the current row's runs from slice `from` on, in slice order, until the buffer
    /// could overflow: (runs collected, slice to continue from).
    #[inline(always)]
    fn collect_in_slice_order(&mut self, from: usize) -> (usize, Option<usize>) {
        let mut cache = (usize::MAX, EMPTY);
        let mut len = 0;
        for s in from..self.slices {
            if !self.slice_in_row(s) {
                continue;
            }
            if len + self.n_bin_parts > ROW_RUNS {
                return (len, Some(s));
            }
            let w = self.wedge_span(s, false, &mut cache);
            for j in 0..self.n_bin_parts {
                let b = self.bin_parts[j];
                let (lo, hi) = intersect(w, b.span);
                if lo <= hi {
                    self.runs[len] = self.run(s as u16, b.index, lo, hi);
                    len += 1;
                }
            }
        }
        (len, None)
    }

    #[inline(always)]
    pub(super) fn run(&self, slice: u16, bin: u16, lo: i32, hi: i32) -> FrameRun {
        FrameRun {
            slice,
            bin,
            x_start: self.origin.x + lo,
            x_end: self.origin.x + hi + 1,
        }
    }

    /// Gathers the current row's slice spans west to east into `slice_parts`; None when they
    /// overlap or are too many.
    #[inline(always)]
    pub(crate) fn sorted_slice_parts(&mut self) -> Option<usize> {
        if self.dy != 0 && self.sweeps.is_some() {
            return self.sweep_slice_parts();
        }
        let mut cache = (usize::MAX, EMPTY);
        let mut ns = 0;
        // Slices follow each other clockwise: west to east along an upper row, east to west
        // along a lower one, so collecting lower rows backwards leaves little to sort.
        let backwards = self.dy < 0;
        let mut active = self.active;
        while let Some(s) = active.pop(backwards) {
            let span = self.wedge_span(s, backwards, &mut cache);
            if span.0 > span.1 {
                continue;
            }
            if ns == ROW_SLICES {
                return None;
            }
            self.slice_parts[ns] = Part {
                span,
                index: s as u16,
            };
            ns += 1;
        }
        // Insertion sort: the spans are in order but for slices past the circle's seam.
        let parts = &mut self.slice_parts[..ns];
        for i in 1..ns {
            let p = parts[i];
            let mut j = i;
            while j > 0 && parts[j - 1].span.0 > p.span.0 {
                parts[j] = parts[j - 1];
                j -= 1;
            }
            parts[j] = p;
        }
        if !parts.windows(2).all(|w| w[0].span.1 < w[1].span.0) {
            return None;
        }
        Some(ns)
    }

    /// Collects the whole current row west to east; None when its slices overlap or are too
    /// many.
    #[inline(always)]
    fn collect_disjoint(&mut self) -> Option<usize> {
        let ns = self.sorted_slice_parts()?;
        // Merge two sorted partitions: each step ends a slice span or a bin span.
        let (mut i, mut j, mut len) = (0, 0, 0);
        while i < ns && j < self.n_bin_parts {
            let (a, b) = (self.slice_parts[i], self.bin_parts[j]);
            let (lo, hi) = intersect(a.span, b.span);
            if lo <= hi {
                self.runs[len] = self.run(a.index, b.index, lo, hi);
                len += 1;
            }
            if a.span.1 < b.span.1 {
                i += 1;
            } else {
                j += 1;
            }
        }
        Some(len)
    }

    /// The frame-row loop: the next row with member cells, or the next part of a row given in
    /// slice order. `painter` may take a disjoint row (just started, see
    /// [`start_row`](Self::start_row)) whole; rows it leaves come as runs.
    #[inline(always)]
    pub(crate) fn next_row_with<'s>(
        &'s mut self,
        painter: &mut impl RowPainter,
    ) -> Option<RowWork<'s>> {
        loop {
            if let Some(from) = self.resume {
                let (len, next) = self.collect_in_slice_order(from);
                self.resume = next;
                if len == 0 {
                    continue;
                }
                return Some(RowWork::Runs(FrameRow {
                    y: self.origin.y + self.dy,
                    runs: &self.runs[..len],
                    disjoint: false,
                }));
            }
            if self.dy >= self.dy_end {
                return None;
            }
            if !self.start_row(self.dy + 1) {
                continue;
            }
            match painter.paint(self) {
                Painted::Segments(0) => continue,
                Painted::Segments(n) => {
                    return Some(RowWork::Painted(PaintedRow {
                        y: self.origin.y + self.dy,
                        x_base: self.origin.x + self.hull.0,
                        segments: &self.segments[..n],
                        dx_to_x: self.origin.x,
                    }));
                }
                Painted::Overlapping => self.resume = Some(0),
                Painted::Unfit => match self.collect_disjoint() {
                    Some(0) => continue,
                    Some(len) => {
                        return Some(RowWork::Runs(FrameRow {
                            y: self.origin.y + self.dy,
                            runs: &self.runs[..len],
                            disjoint: true,
                        }));
                    }
                    None => self.resume = Some(0),
                },
            }
        }
    }

    /// The next row with member cells, or the next part of a row given in slice order.
    pub fn next_row(&mut self) -> Option<FrameRow<'_>> {
        // Nothing painted: every row comes as runs.
        match self.next_row_with(&mut NoPaint) {
            Some(RowWork::Runs(row)) => Some(row),
            Some(RowWork::Painted(_)) | None => None,
        }
    }
}
