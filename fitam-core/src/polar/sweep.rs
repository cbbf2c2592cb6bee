//! The half-plane sweep: the rows off the robot's own, where each boundary ray's crossing
//! ends one slice's span and starts the next one's ([`HalfSweep`]), found once per row in row
//! order (eight at a time in AVX2, see [`super::simd`]).

use super::frame_rows::{FrameRows, Part, ROW_SLICES};
use super::geometry::ccw_from;
#[cfg(target_arch = "x86_64")]
use super::simd::sweep_ends_avx2;
use super::swath::Span;
use crate::config::MAX_SLICES;

/// Room for a half-sweep's rays (≤ [`ROW_SLICES`] + 1) in whole groups of 8.
pub(crate) const SWEEP_LANES: usize = (ROW_SLICES + 2).next_multiple_of(8);

/// No slice: a gap of a forward camera's frame.
pub(crate) const NO_SLICE: u8 = u8::MAX;

/// The boundary rays whose lines cross the rows on one side of the robot (north: u_y > 0,
/// south: u_y < 0), sorted west to east, and the slice in each gap between them.
///
/// Along a row north of the robot the bearing falls from π to 0 west to east, so the slices
/// follow each other clockwise and each boundary ray ends one slice's span and starts the
/// next one's (south of the robot the bearing rises from π to 2π, so they come counter-
/// clockwise). A slice's span in such a row is bounded by its rays on that side only: with
/// Δθ < π/2 its other ray (pointing to the other side, or along the rows) leaves every cell of
/// the row on the slice's side by a wide margin, so its predicate is constant there. The sweep
/// therefore finds each crossing once, in row order, and the gaps between crossings are the very
/// spans the per-slice intersection gives. A crossing's estimate cot·dy settles it when it lies
/// clear of an integer by its rounding slack ([`crossing_slack`]); the rest walk the predicate
/// ([`sweep_end`]), as [`ccw_span`](super::swath::ccw_span) does.
#[derive(Debug, Clone, Copy)]
pub(crate) struct HalfSweep {
    /// Ray indices, west to east.
    pub(super) rays: [u8; ROW_SLICES + 1],
    /// Their cotangents and crossing slacks (see [`crossing_slack`]) in the same order, padded
    /// to whole groups of 8 for the AVX2 crossings.
    pub(super) cot: [f32; SWEEP_LANES],
    pub(super) slack: [f32; SWEEP_LANES],
    pub(super) n: usize,
    /// `gaps[k]` is the slice west of `rays[k]`; `gaps[n]` the one east of the last ray.
    pub(crate) gaps: [u8; ROW_SLICES + 2],
    /// Every gap has a slice (the slices close the circle).
    pub(crate) full: bool,
}

impl HalfSweep {
    /// The sweep of the rows north (`north`) or south of the robot, for `k` slices whose rays
    /// are `rays[0..=k]` (`rays[k]` is `rays[0]` when they close the circle).
    pub(super) fn new(
        rays: &[[f32; 2]],
        cots: &[f32],
        slack: &[f32],
        k: usize,
        closes: bool,
        north: bool,
    ) -> Self {
        let mut sweep = Self {
            rays: [0; ROW_SLICES + 1],
            cot: [0.0; SWEEP_LANES],
            slack: [0.0; SWEEP_LANES],
            n: 0,
            gaps: [NO_SLICE; ROW_SLICES + 2],
            full: false,
        };
        let count = if closes { k } else { k + 1 };
        // Clockwise (j rising) is eastwards north of the robot, westwards south of it.
        for i in 0..count.min(ROW_SLICES + 1) {
            let j = if north { i } else { count - 1 - i };
            let u = rays[j];
            if (north && u[1] > 0.0) || (!north && u[1] < 0.0) {
                sweep.rays[sweep.n] = j as u8;
                sweep.n += 1;
            }
        }
        let n = sweep.n;
        // A crossing lies at dx = cot·dy: west to east is cot rising north, falling south. The
        // rays so taken are in that order but for one wrap (at the circle's seam, or between
        // a forward camera's two pieces): rotate it away, or sort where it is not one.
        let before = |a: u8, b: u8| {
            let (ca, cb) = (cots[a as usize], cots[b as usize]);
            if north { ca < cb } else { ca > cb }
        };
        let rays_n = &mut sweep.rays[..n];
        let descents = rays_n.windows(2).filter(|w| !before(w[0], w[1])).count();
        let wrapped = n > 1 && !before(rays_n[n - 1], rays_n[0]);
        if descents == 1 && !wrapped {
            let at = rays_n
                .windows(2)
                .position(|w| !before(w[0], w[1]))
                .unwrap_or(0);
            rays_n.rotate_left(at + 1);
        } else if descents > 0 {
            rays_n.sort_unstable_by(|&a, &b| {
                let o = cots[a as usize].total_cmp(&cots[b as usize]);
                if north { o } else { o.reverse() }
            });
        }
        for (i, &j) in sweep.rays[..n].iter().enumerate() {
            (sweep.cot[i], sweep.slack[i]) = (cots[j as usize], slack[j as usize]);
        }
        if n == 0 {
            // With Δθ < π no slice covers a whole side.
            return sweep;
        }
        // The ray clockwise after ray j.
        let after = |j: usize| {
            if closes {
                Some((j + 1) % k)
            } else {
                (j < k).then_some(j + 1)
            }
        };
        let before = |j: usize| {
            if closes {
                Some((j + k - 1) % k)
            } else {
                j.checked_sub(1)
            }
        };
        let slice = |s: Option<usize>| match s {
            Some(s) if s < k => s as u8,
            _ => NO_SLICE,
        };
        let (first, last) = (sweep.rays[0] as usize, sweep.rays[n - 1] as usize);
        if north {
            // Bearings fall eastwards: between rays w and e lies slice w when e follows w.
            sweep.gaps[0] = slice(before(first));
            for g in 1..n {
                let (w, e) = (sweep.rays[g - 1] as usize, sweep.rays[g] as usize);
                sweep.gaps[g] = slice((after(w) == Some(e)).then_some(w));
            }
            sweep.gaps[n] = slice(Some(last));
        } else {
            // Bearings rise eastwards: between rays w and e lies slice e when w follows e.
            sweep.gaps[0] = slice(Some(first));
            for g in 1..n {
                let (w, e) = (sweep.rays[g - 1] as usize, sweep.rays[g] as usize);
                sweep.gaps[g] = slice((after(e) == Some(w)).then_some(e));
            }
            sweep.gaps[n] = slice(before(last));
        }
        sweep.full = sweep.gaps[..=n].iter().all(|&g| g != NO_SLICE);
        sweep
    }
}

/// Where ray `u` ends a gap of row `dy` (not the robot's) in a [`HalfSweep`]: the first dx
/// outside its half-plane north of the robot (`north`, u_y > 0: the half-plane lies west), the
/// first dx inside it south of the robot (u_y < 0: it lies east). `t` estimates the crossing
/// (cot·dy, within a few cells of the hull); the predicate, monotone along the row (see
/// [`ccw_span`](super::swath::ccw_span)), makes the end exact. The caller clamps it to the hull, which gives
/// [`ccw_span`](super::swath::ccw_span)'s end over the hull.
#[inline(always)]
pub(super) fn sweep_end(u: [f32; 2], t: f32, dy: i32, north: bool) -> i32 {
    let p = |dx: i32| ccw_from(u, dx as f32, dy as f32);
    // A floor for |t| < 8192; e is the first dx east of the estimate.
    let mut e = (t + 8192.0) as i32 - 8191;
    // North the predicate holds west of the end, south east of it: walk to where it flips.
    let inside_west = north;
    if p(e) == inside_west {
        e += 1;
        while p(e) == inside_west {
            e += 1;
        }
    } else {
        while p(e - 1) != inside_west {
            e -= 1;
        }
    }
    e
}

/// The doubt around ray `u`'s crossing of a row (not the robot's) within `reach` cells of the
/// robot: if `t = cot·dy` (both rounded in `f32`) lies further than this from every integer,
/// the predicate `ccw_from(u, dx, dy)` flips between `floor(t)` and `floor(t) + 1`.
///
/// The predicate's `c = u0·dy − u1·dx` is `u1·(t* − dx)` for the exact crossing t* of the
/// rounded vector; `f32` rounding moves c by at most 2ε(|u0| + |u1|)·reach (ε = 2⁻²⁴), so c
/// keeps its sign (and is never 0) where |t* − dx| exceeds that over |u1|. The estimate t is
/// within 3ε·reach of t*. The sum, four times over, is the slack.
pub(super) fn crossing_slack(u: [f32; 2], reach: f32) -> f32 {
    const EPS: f32 = f32::EPSILON / 2.0;
    let sign_doubt = 2.0 * EPS * (u[0].abs() + u[1].abs()) * reach / u[1].abs();
    let estimate_doubt = 3.0 * EPS * reach;
    // Rays along the rows (u1 = 0) cross none: infinite slack, never the fast path.
    4.0 * (sign_doubt + estimate_doubt)
}

impl FrameRows<'_> {
    /// [`sorted_slice_parts`](Self::sorted_slice_parts) by the row's [`HalfSweep`] (rows off
    /// the robot's own): the gaps with a slice, west to east.
    #[inline(always)]
    pub(super) fn sweep_slice_parts(&mut self) -> Option<usize> {
        let x0 = self.hull.0;
        let mut ends = [0i32; SWEEP_LANES];
        let (half, n) = self.sweep_row_ends::<false>(&mut ends)?;
        let gaps = self.sweeps.as_ref()?.get(half)?.gaps;
        let mut ns = 0;
        let mut start = x0;
        for (&end, &slice) in ends[..=n].iter().zip(&gaps[..=n]) {
            if end > start && slice != NO_SLICE {
                if ns == ROW_SLICES {
                    return None;
                }
                self.slice_parts[ns] = Part {
                    span: (start, end - 1),
                    index: slice as u16,
                };
                ns += 1;
            }
            start = end;
        }
        Some(ns)
    }

    /// The current row's (not the robot's) half-sweep (its index in `sweeps`) and its ray
    /// count n, with its gap ends written to `ends`:
    /// `ends[k]` ends gap k (which starts at `ends[k − 1]`, at the hull's west end for k = 0),
    /// clamped to the hull, and `ends[n]` is one past the hull. None when the crossings are out
    /// of order (then the general rule takes the row).
    #[inline(always)]
    pub(crate) fn sweep_row_ends<const AVX2: bool>(
        &self,
        ends: &mut [i32; SWEEP_LANES],
    ) -> Option<(usize, usize)> {
        let (dy, (x0, x1)) = (self.dy, self.hull);
        let north = dy > 0;
        let half = !north as usize;
        let sweep = self.sweeps.as_ref()?.get(half)?;
        let n = sweep.n.min(ROW_SLICES + 1);
        #[cfg(target_arch = "x86_64")]
        let doubt = if AVX2 {
            // SAFETY: AVX2 is only asked for by callers that checked the CPU.
            unsafe { sweep_ends_avx2(sweep, dy, (x0, x1), ends) }
        } else {
            self.sweep_ends(sweep, (x0, x1), ends)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let doubt = self.sweep_ends(sweep, (x0, x1), ends);
        if doubt {
            // The estimates near an integer (marked i32::MIN): the predicate decides.
            for (k, end) in ends[..n].iter_mut().enumerate() {
                if *end == i32::MIN {
                    let j = sweep.rays[k] as usize % (MAX_SLICES + 1);
                    let t = self.cots[j] * dy as f32;
                    *end = sweep_end(self.rays[j], t, dy, north).clamp(x0, x1 + 1);
                }
            }
        }
        ends[n] = x1 + 1;
        if ends[..=n].windows(2).any(|w| w[1] < w[0]) {
            return None;
        }
        Some((half, n))
    }

    /// The end of each gap of the current row (not the robot's) but the last: `ends[k]` for
    /// ray `sweep.rays[k]`, clamped to the hull, or i32::MIN where the crossing estimate lies
    /// within its slack of an integer and the predicate must decide.
    #[inline(always)]
    fn sweep_ends(&self, sweep: &HalfSweep, (x0, x1): Span, ends: &mut [i32; SWEEP_LANES]) -> bool {
        // A crossing estimated this far outside the hull is outside it.
        let (west, east) = ((x0 - 2) as f32, (x1 + 2) as f32);
        let dyf = self.dy as f32;
        let n = sweep.n.min(ROW_SLICES + 1);
        let mut doubt = false;
        for ((end, &cot), &slack) in ends.iter_mut().zip(&sweep.cot[..n]).zip(&sweep.slack) {
            let t = cot * dyf;
            *end = if t < west {
                x0
            } else if t > east {
                x1 + 1
            } else {
                // Away from an integer the end is the first dx east of the estimate.
                let i = t as i32;
                let floor = i - (t < i as f32) as i32;
                let frac = t - floor as f32;
                if frac > slack && frac < 1.0 - slack {
                    (floor + 1).clamp(x0, x1 + 1)
                } else {
                    doubt = true;
                    i32::MIN
                }
            };
        }
        doubt
    }
}
