//! Painting: a frame row's measurements written straight into per-cell z and R buffers as
//! the row's runs are found, for the filter kernel to read ([`FrameRows::next_row_painted`]).

use crate::cost::Measurement;
use crate::polar::{EMPTY, FrameRows, NO_SLICE, Painted, RowPainter, RowWork, SWEEP_LANES, Span};

/// Cells per group in which [`FrameRows::next_row_painted`] writes z and R (a row may spill
/// two groups past its hull).
pub(crate) const PAINT_LANES: usize = 8;

impl FrameRows<'_> {
    /// Like [`collect_disjoint`](Self::collect_disjoint), but writes each run's measurement
    /// straight into `z` and `r` (cell dx at index dx − hull start, whole groups of
    /// [`PAINT_LANES`] at a time, so a run may spill into the cells after it, which the next run
    /// overwrites) and gathers the runs into contiguous segments: the number of segments in
    /// `segments`, or None when the slices overlap or are too many. The caller has checked that
    /// the hull, plus a group, fits the buffers.
    #[inline(always)]
    fn collect_painted<const AVX2: bool>(
        &mut self,
        ms: &[Measurement],
        bins: usize,
        z: &mut [f32],
        r: &mut [f32],
    ) -> Option<usize> {
        if self.dy != 0 && self.sweeps.is_some() {
            return self.sweep_painted::<AVX2>(ms, bins, z, r);
        }
        let ns = self.sorted_slice_parts()?;
        let nb = self.n_bin_parts;
        let base = self.hull.0;
        // Every run lies in the hull, and the caller checked that the hull plus a group fits.
        let width = (self.hull.1 - base + 1) as usize;
        let (z, r) = (&mut z[..width + PAINT_LANES], &mut r[..width + PAINT_LANES]);
        let (slices, parts) = (&self.slice_parts[..ns], &self.bin_parts[..nb]);
        let (mut i, mut j, mut n_seg) = (0, 0, 0);
        let mut seg: Span = EMPTY;
        while i < ns && j < nb {
            let (a, b) = (slices[i].span, parts[j].span);
            let (lo, hi) = (a.0.max(b.0), a.1.min(b.1));
            if lo <= hi {
                let m = ms[slices[i].index as usize * bins + parts[j].index as usize];
                let (zv, rv) = ([m.cost; PAINT_LANES], [m.variance; PAINT_LANES]);
                let (off, end) = ((lo - base) as usize, (hi - base) as usize);
                // Whole groups: the last may spill into the next run's cells, which that run
                // overwrites (or past the hull, into the padding).
                let mut c = off;
                while c <= end {
                    z[c..c + PAINT_LANES].copy_from_slice(&zv);
                    r[c..c + PAINT_LANES].copy_from_slice(&rv);
                    c += PAINT_LANES;
                }
                if lo == seg.1 + 1 && seg.0 <= seg.1 {
                    seg.1 = hi;
                } else {
                    if seg.0 <= seg.1 {
                        self.segments[n_seg] = seg;
                        n_seg += 1;
                    }
                    seg = (lo, hi);
                }
            }
            if a.1 < b.1 {
                i += 1;
            } else {
                j += 1;
            }
        }
        if seg.0 <= seg.1 {
            self.segments[n_seg] = seg;
            n_seg += 1;
        }
        Some(n_seg)
    }

    /// [`collect_painted`](Self::collect_painted) for a row off the robot's own, by its
    /// `HalfSweep`: the crossings west to east, each slice's span split at the bin parts as
    /// it comes, without gathering the slice spans first.
    #[inline(always)]
    fn sweep_painted<const AVX2: bool>(
        &mut self,
        ms: &[Measurement],
        bins: usize,
        z: &mut [f32],
        r: &mut [f32],
    ) -> Option<usize> {
        let (x0, x1) = self.hull;
        let mut ends = [0i32; SWEEP_LANES];
        let (half, n) = self.sweep_row_ends::<AVX2>(&mut ends)?;
        let sweep = self.sweeps.as_ref()?.get(half)?;
        let width = (x1 - x0 + 1) as usize;
        let (z, r) = (
            z.get_mut(..width + 2 * PAINT_LANES)?,
            r.get_mut(..width + 2 * PAINT_LANES)?,
        );
        let parts = &self.bin_parts[..self.n_bin_parts];
        // Gaps west to east within each bin part west to east.
        let (gap_ends, gaps) = (&ends[..=n], &sweep.gaps[..=n]);
        let row_ms = ms.get(..self.slices * bins)?;
        let (zp, rp) = (z.as_mut_ptr(), r.as_mut_ptr());
        let mut k = 0;
        for part in parts {
            let (blo, bhi) = part.span;
            // Skip the gaps that end before the part.
            while k < n && gap_ends[k] <= blo {
                k += 1;
            }
            let mut start = if k == 0 { x0 } else { gap_ends[k - 1] };
            for (&end, &slice) in gap_ends[k..].iter().zip(&gaps[k..]) {
                let (lo, hi) = (start.max(blo), (end - 1).min(bhi));
                if lo <= hi && slice != NO_SLICE {
                    let m = row_ms.get(slice as usize * bins + part.index as usize)?;
                    let (zv, rv) = ([m.cost; PAINT_LANES], [m.variance; PAINT_LANES]);
                    // Whole groups: the last may spill into the next run's cells, which that
                    // run overwrites (or into the padding past the hull).
                    let (mut c, last) = ((lo - x0) as usize, (hi - x0) as usize);
                    // Two groups whatever the length (most runs are shorter), so the branch
                    // below is rarely taken and predicted.
                    loop {
                        // SAFETY: c ≤ last < width and both buffers hold width + 2 groups.
                        unsafe {
                            zp.add(c).cast::<[f32; PAINT_LANES]>().write_unaligned(zv);
                            rp.add(c).cast::<[f32; PAINT_LANES]>().write_unaligned(rv);
                            let c2 = c + PAINT_LANES;
                            zp.add(c2).cast::<[f32; PAINT_LANES]>().write_unaligned(zv);
                            rp.add(c2).cast::<[f32; PAINT_LANES]>().write_unaligned(rv);
                        }
                        c += 2 * PAINT_LANES;
                        if c > last {
                            break;
                        }
                    }
                }
                if end > bhi {
                    break;
                }
                start = end;
                k += 1;
            }
        }
        // The member cells: the bin parts, joined where they touch, less the gaps without a
        // slice (a forward camera's).
        let segments = &mut self.segments;
        let mut n_seg = 0;
        let mut push = |span: Span| {
            if span.0 > span.1 {
                return;
            }
            if n_seg > 0 && segments[n_seg - 1].1 + 1 == span.0 {
                segments[n_seg - 1].1 = span.1;
            } else if n_seg < segments.len() {
                segments[n_seg] = span;
                n_seg += 1;
            }
        };
        if sweep.full {
            for part in parts {
                push(part.span);
            }
        } else {
            let mut g = 0;
            for part in parts {
                let (blo, bhi) = part.span;
                while g < n && ends[g] <= blo {
                    g += 1;
                }
                let mut h = g;
                loop {
                    let start = if h == 0 { x0 } else { ends[h - 1] };
                    if sweep.gaps[h] != NO_SLICE {
                        push((start.max(blo), (ends[h] - 1).min(bhi)));
                    }
                    if ends[h] > bhi || h >= n {
                        break;
                    }
                    h += 1;
                }
                g = h;
            }
        }
        Some(n_seg)
    }

    /// Like [`next_row`](Self::next_row), but a disjoint row whose hull fits `z` and `r` (less
    /// two groups of [`PAINT_LANES`]) comes painted: per-cell z and R written into the buffers
    /// (see [`PaintedRow`](crate::polar::PaintedRow)) rather than as runs.
    #[inline(always)]
    pub(crate) fn next_row_painted<'s, const AVX2: bool>(
        &'s mut self,
        ms: &[Measurement],
        bins: usize,
        z: &mut [f32],
        r: &mut [f32],
    ) -> Option<RowWork<'s>> {
        self.next_row_with(&mut Buffers::<AVX2> { ms, bins, z, r })
    }
}

/// A frame's measurements (`ms[slice · bins + bin]`) and the per-cell buffers its rows are
/// painted into.
struct Buffers<'b, const AVX2: bool> {
    ms: &'b [Measurement],
    bins: usize,
    z: &'b mut [f32],
    r: &'b mut [f32],
}

impl<const AVX2: bool> RowPainter for Buffers<'_, AVX2> {
    #[inline(always)]
    fn paint(&mut self, rows: &mut FrameRows<'_>) -> Painted {
        let width = (rows.hull.1 - rows.hull.0 + 1) as usize;
        if width + 2 * PAINT_LANES <= self.z.len().min(self.r.len()) {
            match rows.collect_painted::<AVX2>(self.ms, self.bins, self.z, self.r) {
                Some(n) => Painted::Segments(n),
                None => Painted::Overlapping,
            }
        } else {
            Painted::Unfit
        }
    }
}
