//! Polar bins, their swaths of grid cells, and image columns ↔ slices.
//!
//! # The membership rule
//! A frame is taken with its left image edge looking along `left_yaw`. Slice `i` (0-based,
//! counted clockwise like image columns) spans the yaw interval `[b(i+1), b(i))` with boundary
//! rays `b(i) = left_yaw − i·Δθ`; range bin `j` spans `[r_j, r_{j+1})`. Both intervals are
//! half-open, so adjacent bins and slices **partition** the ring: each cell belongs to exactly
//! one (slice, bin) of a full panorama (the authors' code closes both ends and updates shared
//! boundary cells twice).
//!
//! Range and bearing are those of the cell centre relative to the centre of the robot's cell,
//! in cells (the authors' integer-offset rule). Concretely, offset `(dx, dy)` is in bin `j` when
//! `(r_j/res)² ≤ dx² + dy² < (r_{j+1}/res)²` (squared distances are exact in `f32` up to the
//! configured maximum range), and in slice `i` when its bearing, measured counter-clockwise from
//! the unit vector of `b(i+1)`, is in `[0, Δθ)`; the bearing test uses the sign of `f32` cross
//! products with the boundary unit vectors (from `libm::sincosf`), a point on a boundary ray
//! belonging to the slice counter-clockwise of it. The wrap at 2π needs no special case: a
//! panorama whose slices close the circle reuses the first boundary vector as the last, so the
//! seam is shared bit-for-bit. The robot's own cell belongs to no swath.

use core::f32::consts::TAU;
use core::fmt;
use core::ops::Range;

use heapless::Vec;

use crate::config::{CameraModel, ConfigError, MAX_RANGE_BINS, MAX_SLICES, PolarConfig};
use crate::cost::Measurement;
use crate::geometry::CellIndex;

/// Precomputed polar geometry for one configuration and grid resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct PolarGeometry {
    /// Squared range edges in cell units.
    edges_sq: Vec<f32, { MAX_RANGE_BINS + 1 }>,
    slice_width: f32,
    slice_count: usize,
    /// Slices close the circle (a panorama with K·Δθ = 2π up to rounding).
    closes_circle: bool,
    /// `outer_extent(dy², edges_sq[e])` (−1 for None) at `|dy| · (B + 1) + e` for
    /// `|dy| < extent_rows`, when the whole table fits (else `extent_rows` is 0).
    extents: [i16; EXTENT_TABLE],
    extent_rows: usize,
}

/// Capacity of [`PolarGeometry`]'s table of annulus extents (the default ring needs 404).
const EXTENT_TABLE: usize = 1024;

/// Why a swath could not be formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SwathError {
    /// The slice index is ≥ K.
    SliceOutOfRange {
        /// Requested slice.
        slice: usize,
        /// K.
        slice_count: usize,
    },
    /// The range-bin index is ≥ B.
    BinOutOfRange {
        /// Requested bin.
        bin: usize,
        /// B.
        bin_count: usize,
    },
    /// The frame's left yaw is NaN or infinite.
    YawNotFinite,
}

impl fmt::Display for SwathError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            SwathError::SliceOutOfRange { slice, slice_count } => {
                write!(
                    f,
                    "slice {slice} out of range: the frame has {slice_count} slices"
                )
            }
            SwathError::BinOutOfRange { bin, bin_count } => {
                write!(
                    f,
                    "range bin {bin} out of range: there are {bin_count} bins"
                )
            }
            SwathError::YawNotFinite => f.write_str("frame yaw is NaN or infinite"),
        }
    }
}

impl core::error::Error for SwathError {}

/// The angular part of a slice: its two boundary rays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SliceWedge {
    /// Unit vector of the clockwise (right) boundary, where the bearing interval starts.
    right: [f32; 2],
    /// Unit vector of the counter-clockwise (left) boundary, excluded.
    left: [f32; 2],
    kind: WedgeKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum WedgeKind {
    /// Δθ ≤ π: intersection of two half-planes.
    Convex,
    /// π < Δθ < 2π: union of two half-planes.
    Reflex,
    /// Δθ = 2π: every bearing.
    Full,
}

/// Bearing of `p` measured counter-clockwise from `u` lies in `[0, π)`.
#[inline(always)]
fn ccw_from(u: [f32; 2], px: f32, py: f32) -> bool {
    let c = u[0] * py - u[1] * px;
    c > 0.0 || (c == 0.0 && u[0] * px + u[1] * py > 0.0)
}

impl SliceWedge {
    /// Whether offset `(dx, dy)` (not the origin) lies in the wedge.
    #[inline(always)]
    pub fn contains(&self, dx: f32, dy: f32) -> bool {
        match self.kind {
            WedgeKind::Convex => ccw_from(self.right, dx, dy) && !ccw_from(self.left, dx, dy),
            WedgeKind::Reflex => ccw_from(self.right, dx, dy) || !ccw_from(self.left, dx, dy),
            WedgeKind::Full => true,
        }
    }
}

impl PolarGeometry {
    /// Validates `config` and precomputes the geometry for cells of `resolution` metres.
    pub fn new(config: &PolarConfig, resolution: f32) -> Result<Self, ConfigError> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(ConfigError::OutOfRange {
                field: "map.resolution",
                index: None,
                value: resolution,
                expected: "> 0 m",
            });
        }
        config.validate(resolution)?;
        let mut edges_sq = Vec::new();
        for &e in &config.range_edges {
            let c = e / resolution;
            // Capacity is the config's own, so this cannot fail.
            let _ = edges_sq.push(c * c);
        }
        let slice_count = config.slice_count();
        let closes_circle = matches!(config.camera, CameraModel::Panorama)
            && (slice_count as f32 * config.slice_width - TAU).abs() < 1e-4;
        let edges = edges_sq.len();
        let mut extents = [0i16; EXTENT_TABLE];
        let r_max = edges_sq.last().map_or(0.0, |&r2| libm::sqrtf(r2));
        let rows = libm::ceilf(r_max) as usize + 1;
        let extent_rows = if rows * edges <= EXTENT_TABLE {
            for dy in 0..rows {
                let dy2 = (dy * dy) as i32;
                for (e, &r2) in edges_sq.iter().enumerate() {
                    // Extents are at most MAX_RANGE_CELLS, so they fit an i16.
                    extents[dy * edges + e] = outer_extent(dy2, r2).map_or(-1, |a| a as i16);
                }
            }
            rows
        } else {
            0
        };
        Ok(Self {
            edges_sq,
            slice_width: config.slice_width,
            slice_count,
            closes_circle,
            extents,
            extent_rows,
        })
    }

    /// K.
    pub fn slice_count(&self) -> usize {
        self.slice_count
    }

    /// B.
    pub fn bin_count(&self) -> usize {
        self.edges_sq.len() - 1
    }

    /// Δθ.
    pub fn slice_width(&self) -> f32 {
        self.slice_width
    }

    fn boundary(&self, left_yaw: f32, i: usize) -> [f32; 2] {
        let i = if self.closes_circle && i == self.slice_count {
            0
        } else {
            i
        };
        let a = left_yaw - i as f32 * self.slice_width;
        let (s, c) = libm::sincosf(a);
        [c, s]
    }

    /// The wedge of slice `slice` for a frame whose left edge looks along `left_yaw`.
    pub fn slice_wedge(&self, left_yaw: f32, slice: usize) -> Result<SliceWedge, SwathError> {
        if !left_yaw.is_finite() {
            return Err(SwathError::YawNotFinite);
        }
        if slice >= self.slice_count {
            return Err(SwathError::SliceOutOfRange {
                slice,
                slice_count: self.slice_count,
            });
        }
        let kind = if self.slice_width >= TAU - 1e-6 {
            WedgeKind::Full
        } else if self.slice_width > core::f32::consts::PI {
            WedgeKind::Reflex
        } else {
            WedgeKind::Convex
        };
        Ok(SliceWedge {
            right: self.boundary(left_yaw, slice + 1),
            left: self.boundary(left_yaw, slice),
            kind,
        })
    }

    /// The swath of (slice, bin) around `origin`.
    pub fn swath(
        &self,
        origin: CellIndex,
        left_yaw: f32,
        slice: usize,
        bin: usize,
    ) -> Result<Swath, SwathError> {
        let wedge = self.slice_wedge(left_yaw, slice)?;
        self.swath_in_wedge(origin, wedge, bin)
    }

    /// The swath of range bin `bin` within an already computed wedge.
    pub fn swath_in_wedge(
        &self,
        origin: CellIndex,
        wedge: SliceWedge,
        bin: usize,
    ) -> Result<Swath, SwathError> {
        if bin >= self.bin_count() {
            return Err(SwathError::BinOutOfRange {
                bin,
                bin_count: self.bin_count(),
            });
        }
        Ok(Swath::new(
            origin,
            wedge,
            self.edges_sq[bin],
            self.edges_sq[bin + 1],
        ))
    }
}

/// The grid cells of one polar bin at one pose: iterate them with [`Swath::cells`] or, faster,
/// row by row with [`Swath::runs`]. Neither allocates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Swath {
    origin: CellIndex,
    wedge: SliceWedge,
    r2_in: f32,
    r2_out: f32,
    /// Conservative offset bounding box, inclusive: dx0, dx1, dy0, dy1.
    bbox: [i32; 4],
}

impl Swath {
    fn new(origin: CellIndex, wedge: SliceWedge, r2_in: f32, r2_out: f32) -> Self {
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
type Span = (i32, i32);
const EMPTY: Span = (1, 0);

fn intersect(a: Span, b: Span) -> Span {
    (a.0.max(b.0), a.1.min(b.1))
}

/// The complement within `[x0, x1]` of a span that touches one of its ends.
fn complement(iv: Span, x0: i32, x1: i32) -> Span {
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
fn ccw_span(u: [f32; 2], cot: f32, dy: i32, x0: i32, x1: i32) -> Span {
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

/// Where ray `u` ends a gap of row `dy` (not the robot's) in a [`HalfSweep`]: the first dx
/// outside its half-plane north of the robot (`north`, u_y > 0: the half-plane lies west), the
/// first dx inside it south of the robot (u_y < 0: it lies east). `t` estimates the crossing
/// (cot·dy, within a few cells of the hull); the predicate, monotone along the row (see
/// [`ccw_span`]), makes the end exact. The caller clamps it to the hull, which gives
/// [`ccw_span`]'s end over the hull.
#[inline(always)]
fn sweep_end(u: [f32; 2], t: f32, dy: i32, north: bool) -> i32 {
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

/// [`FrameRows::sweep_ends`] eight rays at a time.
///
/// # Safety
/// The CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sweep_ends_avx2(
    sweep: &HalfSweep,
    dy: i32,
    (x0, x1): Span,
    ends: &mut [i32; SWEEP_LANES],
) -> bool {
    use core::arch::x86_64::*;
    let n = sweep.n.min(ROW_SLICES + 1);
    let mut doubts = 0;
    // SAFETY (every load and store): k + 8 ≤ SWEEP_LANES, the arrays' length.
    unsafe {
        let west = _mm256_set1_ps((x0 - 2) as f32);
        let east = _mm256_set1_ps((x1 + 2) as f32);
        let dyf = _mm256_set1_ps(dy as f32);
        let (lo, hi) = (_mm256_set1_epi32(x0), _mm256_set1_epi32(x1 + 1));
        let (one_f, one_i) = (_mm256_set1_ps(1.0), _mm256_set1_epi32(1));
        let doubt = _mm256_set1_epi32(i32::MIN);
        let mut k = 0;
        while k < n {
            let t = _mm256_mul_ps(_mm256_loadu_ps(sweep.cot.as_ptr().add(k)), dyf);
            let slack = _mm256_loadu_ps(sweep.slack.as_ptr().add(k));
            let floor = _mm256_floor_ps(t);
            let frac = _mm256_sub_ps(t, floor);
            let clear = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GT_OQ>(frac, slack),
                _mm256_cmp_ps::<_CMP_LT_OQ>(frac, _mm256_sub_ps(one_f, slack)),
            );
            // Lanes far outside the hull convert to garbage, which the blends below replace.
            let e = _mm256_add_epi32(_mm256_cvttps_epi32(floor), one_i);
            let e = _mm256_min_epi32(_mm256_max_epi32(e, lo), hi);
            let e = _mm256_blendv_epi8(doubt, e, _mm256_castps_si256(clear));
            let e = _mm256_blendv_epi8(
                e,
                lo,
                _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(t, west)),
            );
            let e = _mm256_blendv_epi8(
                e,
                hi,
                _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(t, east)),
            );
            _mm256_storeu_si256(ends.as_mut_ptr().add(k) as *mut __m256i, e);
            // Lanes still in doubt, among the rays (lanes past n are padding).
            let marked = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(e, doubt)));
            doubts |= marked & ((1 << (n - k).min(8)) - 1);
            k += 8;
        }
    }
    doubts != 0
}

/// The doubt around ray `u`'s crossing of a row (not the robot's) within `reach` cells of the
/// robot: if `t = cot·dy` (both rounded in `f32`) lies further than this from every integer,
/// the predicate `ccw_from(u, dx, dy)` flips between `floor(t)` and `floor(t) + 1`.
///
/// The predicate's `c = u0·dy − u1·dx` is `u1·(t* − dx)` for the exact crossing t* of the
/// rounded vector; `f32` rounding moves c by at most 2ε(|u0| + |u1|)·reach (ε = 2⁻²⁴), so c
/// keeps its sign (and is never 0) where |t* − dx| exceeds that over |u1|. The estimate t is
/// within 3ε·reach of t*. The sum, four times over, is the slack.
fn crossing_slack(u: [f32; 2], reach: f32) -> f32 {
    const EPS: f32 = f32::EPSILON / 2.0;
    let sign_doubt = 2.0 * EPS * (u[0].abs() + u[1].abs()) * reach / u[1].abs();
    let estimate_doubt = 3.0 * EPS * reach;
    // Rays along the rows (u1 = 0) cross none: infinite slack, never the fast path.
    4.0 * (sign_doubt + estimate_doubt)
}

/// Largest a ≥ 0 with a² + dy² < r2, or None.
fn outer_extent(dy2: i32, r2: f32) -> Option<i32> {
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
struct Part {
    span: Span,
    index: u16,
}

const NO_PART: Part = Part {
    span: EMPTY,
    index: 0,
};

/// Most slices a row may cross and still be yielded whole.
const ROW_SLICES: usize = 64;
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

/// Cells per group in which [`FrameRows::next_row_painted`] writes z and R (a row may spill
/// two groups past its hull).
pub(crate) const PAINT_LANES: usize = 8;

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
    slices: usize,
    /// Boundary rays b(0) … b(K) (b(K) is b(0) when the slices close the circle) and their
    /// cotangents u0 / u1.
    rays: [[f32; 2]; MAX_SLICES + 1],
    cots: [f32; MAX_SLICES + 1],
    /// Offset rows each slice can reach, inclusive (its sector's bounding box).
    slice_dy: [(i32, i32); MAX_SLICES],
    /// Slices in the order they enter (first row) and leave (last row) as rows go north.
    by_entry: [u16; MAX_SLICES],
    by_exit: [u16; MAX_SLICES],
    entered: usize,
    exited: usize,
    /// Slices whose rows include the current one, one bit each.
    active: ActiveSlices,
    dy: i32,
    dy_end: i32,
    /// The current row's annulus: its outermost extent and bin spans, west to east.
    hull: Span,
    bin_parts: [Part; 2 * MAX_RANGE_BINS],
    n_bin_parts: usize,
    /// The current row is being yielded in slice order; the next part starts at this slice.
    resume: Option<usize>,
    slice_parts: [Part; ROW_SLICES],
    runs: [FrameRun; ROW_RUNS],
    /// Contiguous segments of a painted row (dx, inclusive).
    segments: [Span; ROW_RUNS],
    /// The boundary rays crossing the rows north and south of the robot, in row order, when
    /// the frame's slices allow the sweep (see [`HalfSweep`]).
    sweeps: Option<[HalfSweep; 2]>,
}

/// Room for a half-sweep's rays (≤ [`ROW_SLICES`] + 1) in whole groups of 8.
const SWEEP_LANES: usize = (ROW_SLICES + 2).next_multiple_of(8);

/// No slice: a gap of a forward camera's frame.
const NO_SLICE: u8 = u8::MAX;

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
/// ([`sweep_end`]), as [`ccw_span`] does.
#[derive(Debug, Clone, Copy)]
struct HalfSweep {
    /// Ray indices, west to east.
    rays: [u8; ROW_SLICES + 1],
    /// Their cotangents and crossing slacks (see [`crossing_slack`]) in the same order, padded
    /// to whole groups of 8 for the AVX2 crossings.
    cot: [f32; SWEEP_LANES],
    slack: [f32; SWEEP_LANES],
    n: usize,
    /// `gaps[k]` is the slice west of `rays[k]`; `gaps[n]` the one east of the last ray.
    gaps: [u8; ROW_SLICES + 2],
    /// Every gap has a slice (the slices close the circle).
    full: bool,
}

impl HalfSweep {
    /// The sweep of the rows north (`north`) or south of the robot, for `k` slices whose rays
    /// are `rays[0..=k]` (`rays[k]` is `rays[0]` when they close the circle).
    fn new(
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
    fn run(&self, slice: u16, bin: u16, lo: i32, hi: i32) -> FrameRun {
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
    fn sorted_slice_parts(&mut self) -> Option<usize> {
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

    /// [`sorted_slice_parts`](Self::sorted_slice_parts) by the row's [`HalfSweep`] (rows off
    /// the robot's own): the gaps with a slice, west to east.
    #[inline(always)]
    fn sweep_slice_parts(&mut self) -> Option<usize> {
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

    /// The current row's (not the robot's) half-sweep (its index in `sweeps`) and its ray
    /// count n, with its gap ends written to `ends`:
    /// `ends[k]` ends gap k (which starts at `ends[k − 1]`, at the hull's west end for k = 0),
    /// clamped to the hull, and `ends[n]` is one past the hull. None when the crossings are out
    /// of order (then the general rule takes the row).
    #[inline(always)]
    fn sweep_row_ends<const AVX2: bool>(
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

    /// [`collect_painted`](Self::collect_painted) for a row off the robot's own, by its
    /// [`HalfSweep`]: the crossings west to east, each slice's span split at the bin parts as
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
    /// (see [`PaintedRow`]) rather than as runs.
    #[inline(always)]
    pub(crate) fn next_row_painted<'s, const AVX2: bool>(
        &'s mut self,
        ms: &[Measurement],
        bins: usize,
        z: &mut [f32],
        r: &mut [f32],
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
            let width = (self.hull.1 - self.hull.0 + 1) as usize;
            if width + 2 * PAINT_LANES <= z.len().min(r.len()) {
                match self.collect_painted::<AVX2>(ms, bins, z, r) {
                    Some(0) => continue,
                    Some(n) => {
                        return Some(RowWork::Painted(PaintedRow {
                            y: self.origin.y + self.dy,
                            x_base: self.origin.x + self.hull.0,
                            segments: &self.segments[..n],
                            dx_to_x: self.origin.x,
                        }));
                    }
                    None => self.resume = Some(0),
                }
            } else {
                match self.collect_disjoint() {
                    Some(0) => continue,
                    Some(len) => {
                        return Some(RowWork::Runs(FrameRow {
                            y: self.origin.y + self.dy,
                            runs: &self.runs[..len],
                            disjoint: true,
                        }));
                    }
                    None => self.resume = Some(0),
                }
            }
        }
    }

    /// The next row with member cells, or the next part of a row given in slice order.
    pub fn next_row(&mut self) -> Option<FrameRow<'_>> {
        // With no buffers to paint into, every row comes as runs.
        match self.next_row_painted::<false>(&[], 0, &mut [], &mut []) {
            Some(RowWork::Runs(row)) => Some(row),
            Some(RowWork::Painted(_)) | None => None,
        }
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

/// Maps image columns to slices for the configured camera.
///
/// Column `c`'s centre looks `offset(c)` clockwise of the frame's left yaw: `2π(c + ½)/W` for a
/// panorama, `fov/2 − atan((W/2 − c − ½)/f)` with `f = (W/2)/tan(fov/2)` for a pinhole camera. It
/// belongs to slice `floor(offset / Δθ)` (the last slice takes any remainder), matching
/// [`PolarGeometry`]'s slices for the same left yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SliceLayout {
    camera: CameraModel,
    slice_width: f32,
    slice_count: usize,
    width_px: u32,
}

/// Why a slice layout could not be made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SliceLayoutError {
    /// The polar configuration is invalid.
    Config(ConfigError),
    /// The image has fewer columns than slices.
    TooNarrow {
        /// Image width in pixels.
        width_px: u32,
        /// K.
        slice_count: usize,
    },
}

impl fmt::Display for SliceLayoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SliceLayoutError::Config(e) => write!(f, "{e}"),
            SliceLayoutError::TooNarrow {
                width_px,
                slice_count,
            } => write!(
                f,
                "image is {width_px} px wide, fewer columns than its {slice_count} slices"
            ),
        }
    }
}

impl core::error::Error for SliceLayoutError {}

impl SliceLayout {
    /// A layout for images `width_px` wide.
    pub fn new(config: &PolarConfig, width_px: u32) -> Result<Self, SliceLayoutError> {
        config.validate(1.0).map_err(SliceLayoutError::Config)?;
        let slice_count = config.slice_count();
        if (width_px as usize) < slice_count {
            return Err(SliceLayoutError::TooNarrow {
                width_px,
                slice_count,
            });
        }
        Ok(Self {
            camera: config.camera,
            slice_width: config.slice_width,
            slice_count,
            width_px,
        })
    }

    /// K.
    pub fn slice_count(&self) -> usize {
        self.slice_count
    }

    /// The frame's left yaw (the yaw [`PolarGeometry`] takes) for a camera looking along
    /// `camera_yaw`: the panorama's column-0 yaw is `camera_yaw` itself; a forward camera's left
    /// edge is half its FOV counter-clockwise of its axis.
    pub fn left_yaw(&self, camera_yaw: f32) -> f32 {
        match self.camera {
            CameraModel::Panorama => camera_yaw,
            CameraModel::Forward { fov } => camera_yaw + fov / 2.0,
        }
    }

    /// Clockwise angle of column `c`'s centre from the left edge.
    pub fn column_offset(&self, c: u32) -> f32 {
        let w = self.width_px as f32;
        let u = c as f32 + 0.5;
        match self.camera {
            CameraModel::Panorama => TAU * u / w,
            CameraModel::Forward { fov } => {
                let f = (w / 2.0) / libm::tanf(fov / 2.0);
                fov / 2.0 - libm::atanf((w / 2.0 - u) / f)
            }
        }
    }

    /// The slice column `c` belongs to, or None for a column outside the image.
    pub fn column_slice(&self, c: u32) -> Option<usize> {
        if c >= self.width_px {
            return None;
        }
        let s = libm::floorf(self.column_offset(c) / self.slice_width) as usize;
        Some(s.min(self.slice_count - 1))
    }

    /// The columns of slice `i` (empty for a slice narrower than a column), or None if i ≥ K.
    pub fn slice_columns(&self, i: usize) -> Option<Range<u32>> {
        if i >= self.slice_count {
            return None;
        }
        // column_slice is non-decreasing in c: binary-search the first column of slices i, i+1.
        let first = |s: usize| -> u32 {
            let (mut lo, mut hi) = (0u32, self.width_px);
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if self.column_slice(mid).unwrap_or(usize::MAX) >= s {
                    hi = mid
                } else {
                    lo = mid + 1
                }
            }
            lo
        };
        Some(first(i)..first(i + 1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PolarConfig;

    fn geometry() -> PolarGeometry {
        PolarGeometry::new(&PolarConfig::default(), 1.0).unwrap()
    }

    #[test]
    fn default_ring_is_partitioned_exactly() {
        let g = geometry();
        let o = CellIndex::new(7, -3);
        let mut total = 0;
        let mut per_bin = [0usize; 3];
        for s in 0..32 {
            for (b, count) in per_bin.iter_mut().enumerate() {
                let n = g.swath(o, 0.3, s, b).unwrap().cell_count();
                *count += n;
                total += n;
            }
        }
        // Annulus cell counts: every cell with 625 ≤ dx²+dy² < 10000 exactly once.
        let mut expected = 0;
        for dy in -100i32..=100 {
            for dx in -100i32..=100 {
                let q = dx * dx + dy * dy;
                if (625..10000).contains(&q) {
                    expected += 1;
                }
            }
        }
        assert_eq!(total, expected);
        // ≈ 196 / 319 / 443 cells per wedge in the reference (which double-counts boundaries).
        assert!(
            per_bin[0] / 32 > 170 && per_bin[0] / 32 < 200,
            "{per_bin:?}"
        );
        assert!(
            per_bin[2] / 32 > 410 && per_bin[2] / 32 < 450,
            "{per_bin:?}"
        );
    }

    #[test]
    fn cells_of_a_swath_match_its_predicate_and_lie_in_the_right_direction() {
        let g = geometry();
        let o = CellIndex::new(0, 0);
        // Left yaw π/2 + Δθ/2: slice 0 is centred on +y.
        let sw = g
            .swath(
                o,
                core::f32::consts::FRAC_PI_2 + g.slice_width() / 2.0,
                0,
                1,
            )
            .unwrap();
        assert!(sw.contains(CellIndex::new(0, 60)));
        assert!(!sw.contains(CellIndex::new(0, -60)));
        assert!(!sw.contains(CellIndex::new(0, 49)));
        assert!(sw.contains(CellIndex::new(0, 50)));
        assert!(!sw.contains(CellIndex::new(0, 75)));
        for c in sw.cells() {
            assert!(sw.contains(c));
            assert!(c.y > 45);
        }
    }

    /// A frame's rows yield, for every (slice, bin), exactly the runs of that bin's swath in
    /// order; disjoint rows are sorted and non-overlapping, and the other rows come in slice
    /// order. Covers panoramas that close the circle, panoramas whose last slice overlaps the
    /// first (K·Δθ > 2π), forward cameras, rows past the extent table and tiny run buffers.
    #[test]
    fn frame_rows_equal_per_swath_runs() {
        extern crate std;
        use std::vec::Vec as StdVec;
        let edge_sets: [&[f32]; 5] = [
            &[25.0, 50.0, 75.0, 100.0],
            &[0.0, 2.5, 7.0, 13.3],
            &[1.0, 1.5, 30.0],
            &[3.0, 9.0, 17.0, 30.0],
            // Too large for the geometry's extent table.
            &[10.0, 40.0, 80.0, 400.0],
        ];
        let cameras = [
            (CameraModel::Panorama, 1.0),
            (CameraModel::Panorama, 0.93),
            (CameraModel::Panorama, 1.07),
            (CameraModel::Forward { fov: 1.5 }, 1.0),
        ];
        let mut seed = 0x9e37_79b9_u32;
        let (mut checked, mut overlapping, mut ordered, mut swept) = (0, 0, 0, 0);
        for (e, edges) in edge_sets.iter().enumerate() {
            for slices in [1usize, 3, 4, 5, 7, 8, 13, 32, 41] {
                for (camera, factor) in cameras {
                    let mut cfg = PolarConfig::default();
                    cfg.range_edges = Vec::from_slice(edges).unwrap();
                    cfg.camera = camera;
                    cfg.slice_width = camera.fov() / slices as f32 * factor;
                    if cfg.validate(1.0).is_err() {
                        continue;
                    }
                    let g = PolarGeometry::new(&cfg, 1.0).unwrap();
                    assert_eq!(g.extent_rows == 0, e == 4);
                    let (k, b) = (g.slice_count(), g.bin_count());
                    let rounds = if e == 4 { 1 } else { 4 };
                    for _ in 0..rounds {
                        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                        let yaw = (seed >> 8) as f32 / (1u32 << 24) as f32 * 40.0 - 20.0;
                        let o = CellIndex::new((seed % 7) as i32 - 3, (seed % 5) as i32 - 2);
                        let Some(mut rows) = g.frame_rows(o, yaw).unwrap() else {
                            // Slices wider than π.
                            assert!(cfg.slice_width > core::f32::consts::PI);
                            continue;
                        };
                        // The sweep takes every disjoint frame of slices up to 1.5 rad.
                        let disjoint = g.closes_circle || k as f32 * cfg.slice_width <= TAU - 0.01;
                        assert_eq!(
                            rows.sweeps.is_some(),
                            disjoint && cfg.slice_width <= 1.5,
                            "K {slices} Δθ {}",
                            cfg.slice_width
                        );
                        swept += rows.sweeps.is_some() as usize;
                        let mut expected: StdVec<_> = (0..k * b)
                            .map(|i| g.swath(o, yaw, i / b, i % b).unwrap().runs())
                            .collect();
                        let mut last_y = i32::MIN;
                        let mut last_slice = 0;
                        while let Some(row) = rows.next_row() {
                            assert!(!row.runs.is_empty() && row.y >= last_y);
                            if row.disjoint {
                                assert!(row.y > last_y);
                                assert!(row.runs.windows(2).all(|w| w[0].x_end <= w[1].x_start));
                                ordered += 1;
                            } else {
                                // Parts of one row continue in slice order.
                                if row.y > last_y {
                                    last_slice = 0;
                                }
                                assert!(row.runs.windows(2).all(|w| w[0].slice <= w[1].slice));
                                assert!(row.runs[0].slice >= last_slice);
                                last_slice = row.runs[row.runs.len() - 1].slice;
                                overlapping += 1;
                            }
                            last_y = row.y;
                            for r in row.runs {
                                assert!(r.x_start < r.x_end);
                                let want = expected[r.slice as usize * b + r.bin as usize]
                                    .next()
                                    .unwrap();
                                assert_eq!(
                                    (want.y, want.x_start, want.x_end),
                                    (row.y, r.x_start, r.x_end),
                                    "edges {edges:?} K {slices} yaw {yaw} run {r:?}"
                                );
                                checked += 1;
                            }
                        }
                        for runs in &mut expected {
                            assert_eq!(runs.next(), None, "edges {edges:?} K {slices} yaw {yaw}");
                        }
                    }
                }
            }
        }
        assert!(
            checked > 50_000 && ordered > 1000 && overlapping > 100 && swept > 100,
            "{checked} {ordered} {overlapping} {swept}"
        );
    }

    /// Where the crossing estimate is clear of an integer by the slack, the exact walk ends at
    /// the first dx east of it, for rays at every bearing (nearly along the rows included) and
    /// rows on both sides; and nearly every crossing is that clear.
    #[test]
    fn crossings_clear_of_the_slack_need_no_walk() {
        let reach = 103.0;
        let mut seed = 0x51ed_2701_u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        let (mut clear, mut tested) = (0, 0);
        for i in 0..200_000 {
            // Every fourth ray within a hundredth of a radian of the rows.
            let a = if i % 4 == 0 {
                (rnd() - 0.5) * 0.02
                    + if rnd() < 0.5 {
                        0.0
                    } else {
                        core::f32::consts::PI
                    }
            } else {
                rnd() * TAU
            };
            let (sn, cs) = libm::sincosf(a);
            let u = [cs, sn];
            if u[1] == 0.0 {
                continue;
            }
            let dy = 1 + (rnd() * 100.0) as i32;
            let dy = if u[1] > 0.0 { dy } else { -dy };
            let t = u[0] / u[1] * dy as f32;
            if t.abs() > reach - 1.0 {
                continue;
            }
            tested += 1;
            let floor = libm::floorf(t) as i32;
            let frac = t - floor as f32;
            let slack = crossing_slack(u, reach);
            if frac > slack && frac < 1.0 - slack {
                clear += 1;
                // North the half-plane lies west of the end, south east of it.
                let inside = |dx: i32| ccw_from(u, dx as f32, dy as f32);
                let west_side = |dx: i32| inside(dx) == (dy > 0);
                assert!(
                    west_side(floor) && !west_side(floor + 1),
                    "u {u:?} dy {dy} t {t}"
                );
                assert_eq!(
                    sweep_end(u, t, dy, dy > 0),
                    floor + 1,
                    "u {u:?} dy {dy} t {t}"
                );
            }
        }
        assert!(
            tested > 50_000 && clear as f32 > 0.99 * tested as f32,
            "{clear} of {tested}"
        );
    }

    #[test]
    fn bad_indices_and_yaw_are_errors() {
        let g = geometry();
        let o = CellIndex::new(0, 0);
        assert_eq!(
            g.swath(o, 0.0, 32, 0),
            Err(SwathError::SliceOutOfRange {
                slice: 32,
                slice_count: 32
            })
        );
        assert_eq!(
            g.swath(o, 0.0, 0, 3),
            Err(SwathError::BinOutOfRange {
                bin: 3,
                bin_count: 3
            })
        );
        assert_eq!(g.swath(o, f32::NAN, 0, 0), Err(SwathError::YawNotFinite));
    }

    #[test]
    fn panorama_columns_partition_into_equal_slices() {
        let l = SliceLayout::new(&PolarConfig::default(), 4608).unwrap();
        let mut next = 0;
        for i in 0..32 {
            let r = l.slice_columns(i).unwrap();
            assert_eq!(r.start, next);
            assert_eq!(r.len(), 144);
            next = r.end;
        }
        assert_eq!(next, 4608);
        assert_eq!(l.column_slice(4608), None);
        assert_eq!(l.column_slice(145), Some(1));
    }

    #[test]
    fn forward_camera_columns_cover_the_image_monotonically() {
        let mut cfg = PolarConfig::default();
        cfg.slice_width = core::f32::consts::PI / 20.0;
        cfg.camera = CameraModel::Forward { fov: 1.5 };
        let l = SliceLayout::new(&cfg, 1440).unwrap();
        assert_eq!(l.slice_count(), 10);
        let mut next = 0;
        for i in 0..l.slice_count() {
            let r = l.slice_columns(i).unwrap();
            assert_eq!(r.start, next);
            for c in r.clone() {
                assert_eq!(l.column_slice(c), Some(i));
            }
            next = r.end;
        }
        assert_eq!(next, 1440);
        // Pinhole: a radian spans more pixels near the image edge (x = f·tan θ).
        let centre = l.slice_columns(4).unwrap().len();
        let edge = l.slice_columns(0).unwrap().len();
        assert!(edge > centre, "{edge} {centre}");
        assert!((l.left_yaw(0.0) - 0.75).abs() < 1e-6);
    }
}
