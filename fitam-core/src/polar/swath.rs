//! One polar bin's [`Swath`] of grid cells at one pose, as row runs or cells, and the row
//! arithmetic (spans, half-planes, annulus extents) the frame rows share.

use super::geometry::{SliceWedge, WedgeKind, ccw_from};
use crate::geometry::CellIndex;

/// The grid cells of one polar bin at one pose: iterate them with [`Swath::cells`] or, faster,
/// row by row with [`Swath::runs`]. Neither allocates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Swath {
    origin: CellIndex,
    wedge: SliceWedge,
    r2_in: f32,
    r2_out: f32,
    /// Conservative offset bounding box, inclusive: dx0, dx1, dy0, dy1.
    pub(super) bbox: [i32; 4],
}

impl Swath {
    pub(super) fn new(origin: CellIndex, wedge: SliceWedge, r2_in: f32, r2_out: f32) -> Self {
        let r_out = libm::sqrtf(r2_out);
        let r_in = libm::sqrtf(r2_in);
        let lim = libm::ceilf(r_out) as i32;
        let bbox = if wedge.kind == WedgeKind::Convex {
            let mut lo = [f32::INFINITY; 2];
            let mut hi = [f32::NEG_INFINITY; 2];
            let mut add = |p: [f32; 2]| {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            };
            for u in [wedge.right, wedge.left] {
                add([u[0] * r_in, u[1] * r_in]);
                add([u[0] * r_out, u[1] * r_out]);
            }
            for axis in [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]] {
                if wedge.contains(axis[0], axis[1]) {
                    add([axis[0] * r_out, axis[1] * r_out]);
                }
            }
            // One cell of padding absorbs rounding in the corner points.
            let f = |v: f32, pad: i32| (v as i32 + pad).clamp(-lim, lim);
            [
                f(libm::floorf(lo[0]), -1),
                f(libm::ceilf(hi[0]), 1),
                f(libm::floorf(lo[1]), -1),
                f(libm::ceilf(hi[1]), 1),
            ]
        } else {
            [-lim, lim, -lim, lim]
        };
        Self {
            origin,
            wedge,
            r2_in,
            r2_out,
            bbox,
        }
    }

    /// The robot cell the swath is centred on.
    pub fn origin(&self) -> CellIndex {
        self.origin
    }

    /// Whether world cell `cell` belongs to the swath (the rule in the module docs).
    #[inline]
    pub fn contains(&self, cell: CellIndex) -> bool {
        let dx = cell.x - self.origin.x;
        let dy = cell.y - self.origin.y;
        let lim = libm::ceilf(libm::sqrtf(self.r2_out)) as i32;
        if dx.abs() > lim || dy.abs() > lim {
            return false;
        }
        self.contains_offset(dx, dy)
    }

    #[inline(always)]
    fn contains_offset(&self, dx: i32, dy: i32) -> bool {
        if dx == 0 && dy == 0 {
            return false;
        }
        let q = (dx * dx + dy * dy) as f32;
        q >= self.r2_in && q < self.r2_out && self.wedge.contains(dx as f32, dy as f32)
    }

    /// Runs of consecutive member cells, one row segment at a time, rows bottom to top.
    pub fn runs(&self) -> SwathRuns {
        SwathRuns {
            swath: *self,
            dy: self.bbox[2] - 1,
            runs: [EMPTY; 5],
            len: 0,
            next: 0,
        }
    }

    /// Every member cell, row by row.
    pub fn cells(&self) -> SwathCells {
        SwathCells {
            runs: self.runs(),
            current: None,
        }
    }

    /// Number of member cells.
    pub fn cell_count(&self) -> usize {
        self.runs().map(|r| r.len()).sum()
    }
}

/// A row segment of a swath: cells `x_start..x_end` of row `y` (world cells).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SwathRun {
    /// World row.
    pub y: i32,
    /// First column.
    pub x_start: i32,
    /// One past the last column.
    pub x_end: i32,
}

impl SwathRun {
    /// Cells in the run.
    pub fn len(&self) -> usize {
        (self.x_end - self.x_start) as usize
    }

    /// Whether the run is empty (never true for runs a swath yields).
    pub fn is_empty(&self) -> bool {
        self.x_end <= self.x_start
    }
}

/// Iterator over a swath's [`SwathRun`]s.
///
/// Each row's runs are computed, not searched cell by cell: the annulus gives at most two
/// spans (integer square-root extents, checked exactly), and each boundary half-plane restricted
/// to a row is a half-line of dx because the `f32` cross product is monotone in dx; its end is
/// found from the analytic crossing and confirmed with the exact predicate.
#[derive(Debug, Clone)]
pub struct SwathRuns {
    swath: Swath,
    dy: i32,
    runs: [(i32, i32); 5],
    len: usize,
    next: usize,
}

/// Inclusive interval; empty when lo > hi.
pub(crate) type Span = (i32, i32);
/// The empty span.
pub(crate) const EMPTY: Span = (1, 0);

pub(super) fn intersect(a: Span, b: Span) -> Span {
    (a.0.max(b.0), a.1.min(b.1))
}

/// The complement within `[x0, x1]` of a span that touches one of its ends.
pub(super) fn complement(iv: Span, x0: i32, x1: i32) -> Span {
    if iv.0 > iv.1 {
        (x0, x1)
    } else if iv.0 <= x0 && iv.1 >= x1 {
        EMPTY
    } else if iv.0 <= x0 {
        (iv.1 + 1, x1)
    } else {
        (x0, iv.0 - 1)
    }
}

/// The dx in `[x0, x1]` of row `dy` with `ccw_from(u, dx, dy)`: a half-line clipped to the range.
///
/// `c(dx) = u0·dy − u1·dx` is monotone in dx (rounding is monotone), decreasing when u1 > 0, so
/// the set is `dx < crossing` (u1 > 0) or `dx > crossing` (u1 < 0); exact ties (c = 0, at most
/// one dx per row) are settled by the predicate itself during the walk to the exact end.
/// `cot` is u0 / u1, which only estimates the crossing (callers that reuse a ray pass it in).
#[inline]
pub(super) fn ccw_span(u: [f32; 2], cot: f32, dy: i32, x0: i32, x1: i32) -> Span {
    let p = |dx: i32| ccw_from(u, dx as f32, dy as f32);
    if x0 > x1 {
        return EMPTY;
    }
    if u[1] == 0.0 {
        // Boundary parallel to the rows: constant off the axis, a half-line on it.
        return if dy != 0 {
            if p(x0) { (x0, x1) } else { EMPTY }
        } else if u[0] > 0.0 {
            intersect((1, x1), (x0, x1))
        } else {
            intersect((x0, -1), (x0, x1))
        };
    }
    // Start at the analytic crossing clamped into the range; the walks then make the end exact
    // whatever the range (so a span over a wider range, clipped, equals the span over a
    // narrower one, which the frame rows rely on). The clamp keeps the conversion in range;
    // the offset makes truncation a floor (|x| ≤ MAX_RANGE_CELLS + 1), so the first test below
    // nearly always holds whichever side of the robot the crossing is.
    let t = (cot * dy as f32).max(x0 as f32).min(x1 as f32);
    let floor = (t + 8192.0) as i32 - 8192;
    let mut g = if u[1] > 0.0 {
        floor
    } else {
        (floor + 1).min(x1)
    };
    if u[1] > 0.0 {
        // True on the left: g ends as the last true dx (x0 − 1 when none).
        // The crossing estimate is nearly always right: test one step before walking.
        if p(g) {
            if g < x1 && p(g + 1) {
                g += 1;
                while g < x1 && p(g + 1) {
                    g += 1;
                }
            }
        } else {
            g -= 1;
            if g >= x0 && !p(g) {
                g -= 1;
                while g >= x0 && !p(g) {
                    g -= 1;
                }
            }
        }
        (x0, g)
    } else {
        // True on the right: g ends as the first true dx (x1 + 1 when none).
        if p(g) {
            if g > x0 && p(g - 1) {
                g -= 1;
                while g > x0 && p(g - 1) {
                    g -= 1;
                }
            }
        } else {
            g += 1;
            if g <= x1 && !p(g) {
                g += 1;
                while g <= x1 && !p(g) {
                    g += 1;
                }
            }
        }
        (g, x1)
    }
}

/// Largest a ≥ 0 with a² + dy² < r2, or None.
pub(super) fn outer_extent(dy2: i32, r2: f32) -> Option<i32> {
    if dy2 as f32 >= r2 {
        return None;
    }
    // Truncation is floor here; the walks below make the extent exact.
    let mut a = libm::sqrtf((r2 - dy2 as f32).max(0.0)) as i32;
    // The estimate is off by at most one: test once before walking, so the (rarely taken)
    // walks cost nothing in the common case.
    if a > 0 && (a * a + dy2) as f32 >= r2 {
        a -= 1;
        while a > 0 && (a * a + dy2) as f32 >= r2 {
            a -= 1;
        }
    } else if (((a + 1) * (a + 1) + dy2) as f32) < r2 {
        a += 1;
        while (((a + 1) * (a + 1) + dy2) as f32) < r2 {
            a += 1;
        }
    }
    Some(a)
}

/// Smallest a ≥ 0 with a² + dy² ≥ r2.
fn inner_extent(dy2: i32, r2: f32) -> i32 {
    if dy2 as f32 >= r2 {
        return 0;
    }
    let mut a = libm::sqrtf(r2 - dy2 as f32) as i32 + 1;
    while a > 0 && (((a - 1) * (a - 1) + dy2) as f32) >= r2 {
        a -= 1;
    }
    while ((a * a + dy2) as f32) < r2 {
        a += 1;
    }
    a
}

impl SwathRuns {
    /// Computes the runs of the next non-empty row; false when the rows are exhausted.
    fn next_row(&mut self) -> bool {
        let s = &self.swath;
        loop {
            self.dy += 1;
            let dy = self.dy;
            if dy > s.bbox[3] {
                return false;
            }
            let dy2 = dy * dy;
            let Some(a_out) = outer_extent(dy2, s.r2_out) else {
                continue;
            };
            let a_in = inner_extent(dy2, s.r2_in);
            if a_in > a_out {
                continue;
            }
            let (x0, x1) = (s.bbox[0].max(-a_out), s.bbox[1].min(a_out));
            let annulus = if a_in == 0 {
                [(x0, x1), EMPTY]
            } else {
                [(x0, -a_in), (a_in, x1)]
            };
            let w = &s.wedge;
            let wedge = match w.kind {
                WedgeKind::Full => [(x0, x1), EMPTY],
                WedgeKind::Convex => {
                    let right = ccw_span(w.right, w.right[0] / w.right[1], dy, x0, x1);
                    let not_left =
                        complement(ccw_span(w.left, w.left[0] / w.left[1], dy, x0, x1), x0, x1);
                    [intersect(right, not_left), EMPTY]
                }
                WedgeKind::Reflex => {
                    let right = ccw_span(w.right, w.right[0] / w.right[1], dy, x0, x1);
                    let not_left =
                        complement(ccw_span(w.left, w.left[0] / w.left[1], dy, x0, x1), x0, x1);
                    // Union of two spans, each touching an end of [x0, x1].
                    let (a, b) = if right.0 <= not_left.0 {
                        (right, not_left)
                    } else {
                        (not_left, right)
                    };
                    if a.0 > a.1 {
                        [b, EMPTY]
                    } else if b.0 > b.1 {
                        [a, EMPTY]
                    } else if b.0 <= a.1 + 1 {
                        [(a.0, a.1.max(b.1)), EMPTY]
                    } else {
                        [a, b]
                    }
                }
            };
            self.len = 0;
            for an in annulus {
                for we in wedge {
                    let r = intersect(an, we);
                    if r.0 > r.1 {
                        continue;
                    }
                    // The robot's own cell belongs to no swath.
                    if dy == 0 && r.0 <= 0 && r.1 >= 0 {
                        for part in [(r.0, -1), (1, r.1)] {
                            if part.0 <= part.1 {
                                self.runs[self.len] = part;
                                self.len += 1;
                            }
                        }
                    } else {
                        self.runs[self.len] = r;
                        self.len += 1;
                    }
                }
            }
            // Runs come out west to east: annulus spans and wedge spans are each ordered.
            if self.len == 0 {
                continue;
            }
            self.next = 0;
            return true;
        }
    }
}

impl Iterator for SwathRuns {
    type Item = SwathRun;

    fn next(&mut self) -> Option<SwathRun> {
        if self.next >= self.len && !self.next_row() {
            return None;
        }
        let (lo, hi) = self.runs[self.next];
        self.next += 1;
        let o = self.swath.origin;
        Some(SwathRun {
            y: o.y + self.dy,
            x_start: o.x + lo,
            x_end: o.x + hi + 1,
        })
    }
}

/// Iterator over a swath's cells.
#[derive(Debug, Clone)]
pub struct SwathCells {
    runs: SwathRuns,
    current: Option<SwathRun>,
}

impl Iterator for SwathCells {
    type Item = CellIndex;

    fn next(&mut self) -> Option<CellIndex> {
        loop {
            if let Some(run) = &mut self.current
                && run.x_start < run.x_end
            {
                let c = CellIndex::new(run.x_start, run.y);
                run.x_start += 1;
                return Some(c);
            }
            self.current = Some(self.runs.next()?);
        }
    }
}
