//! Start–goal queries (reference `sample_start_goal_pairs`, §7.3).

use fitam_core::CellIndex;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::trial::Query;
use crate::planner::CostGrid;
use crate::planner::DIRS;
use crate::world::World;

/// How queries are drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QueryConfig {
    /// Queries per world.
    pub count: usize,
    /// Minimum straight-line start–goal distance, metres (paper: 1000 m on 5 km maps).
    pub min_distance_m: f32,
    /// Start and goal keep this far from the world's edges, metres (reference: 100 m).
    pub edge_margin_m: f32,
    /// Every cell within this radius of start and goal must be passable (reference: 2 m).
    pub clearance_m: f32,
    /// Random draws per query before giving up.
    pub max_attempts: usize,
}

impl Default for QueryConfig {
    fn default() -> Self {
        Self {
            count: 100,
            min_distance_m: 1000.0,
            edge_margin_m: 100.0,
            clearance_m: 2.0,
            max_attempts: 10_000,
        }
    }
}

/// A [`QueryConfig`] field out of range.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("queries.{field} = {value} is out of range, expected {expected}")]
pub struct QueryConfigError {
    /// The field, e.g. `"min_distance_m"`.
    pub field: &'static str,
    /// Its value (counts converted to `f64`).
    pub value: f64,
    /// What it accepts.
    pub expected: &'static str,
}

impl QueryConfig {
    /// Checks every field: distances finite and ≥ 0, at least one draw per query.
    pub fn validate(&self) -> Result<(), QueryConfigError> {
        let metres = [
            ("min_distance_m", self.min_distance_m),
            ("edge_margin_m", self.edge_margin_m),
            ("clearance_m", self.clearance_m),
        ];
        for (field, v) in metres {
            if !(v.is_finite() && v >= 0.0) {
                return Err(QueryConfigError {
                    field,
                    value: v as f64,
                    expected: "finite and ≥ 0 m",
                });
            }
        }
        if self.max_attempts == 0 {
            return Err(QueryConfigError {
                field: "max_attempts",
                value: 0.0,
                expected: "≥ 1 draw",
            });
        }
        Ok(())
    }
}

/// Why queries could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum QueryError {
    /// No valid pair was found within the attempt budget.
    #[error(
        "found only {found} of {wanted} start–goal pairs ≥ {min_distance_m} m apart after {attempts} draws: \
         the world is too small or too blocked (lower min_distance_m or edge_margin_m)"
    )]
    NotEnough {
        /// Pairs found.
        found: usize,
        /// Pairs wanted.
        wanted: usize,
        /// Distance asked for.
        min_distance_m: f32,
        /// Draws made.
        attempts: usize,
    },
    /// The world's cost grid is invalid for planning.
    #[error("world cannot be planned on")]
    Grid(#[source] crate::planner::CostGridError),
}

fn clear(world: &World, c: CellIndex, radius: i32) -> bool {
    for dy in -radius..=radius {
        for dx in -radius..=radius {
            if dx * dx + dy * dy <= radius * radius {
                match world.cost_at(c.offset(dx, dy)) {
                    Some(v) if v.is_finite() => {}
                    _ => return false,
                }
            }
        }
    }
    true
}

/// A min-queue of `(priority, cell)` for priorities that never fall below the last one popped
/// (a radix heap: bucket `i > 0` holds priorities whose highest bit differing from the last
/// popped one is bit `i − 1`; a pop re-bins only the first non-empty bucket). Priorities are
/// bit patterns of non-negative `f64`s, which order like their values. A* with a consistent
/// heuristic pushes only such priorities; one pushed at or below the last popped goes to
/// bucket 0 and is popped next, so the order stays exact even then.
struct RadixHeap {
    last: u64,
    /// Entries: priority bits, the cell's cost so far (`g`), the cell.
    buckets: [Vec<(u64, f64, u32)>; 65],
    len: usize,
}

impl RadixHeap {
    fn new() -> Self {
        Self {
            last: 0,
            buckets: std::array::from_fn(|_| Vec::new()),
            len: 0,
        }
    }

    fn clear(&mut self) {
        self.buckets.iter_mut().for_each(Vec::clear);
        (self.last, self.len) = (0, 0);
    }

    #[inline(always)]
    fn bucket(&self, key: u64) -> usize {
        if key <= self.last {
            0
        } else {
            64 - (key ^ self.last).leading_zeros() as usize
        }
    }

    #[inline(always)]
    fn push(&mut self, key: u64, g: f64, cell: u32) {
        let b = self.bucket(key);
        self.buckets[b].push((key, g, cell));
        self.len += 1;
    }

    /// A `(g, cell)` entry with the smallest priority (ties in no particular order);
    /// `soon(cell)` is called for the cells that re-binning puts next in line.
    #[inline]
    fn pop(&mut self, soon: impl Fn(u32)) -> Option<(f64, u32)> {
        if self.buckets[0].is_empty() {
            let i = (1..65).find(|&i| !self.buckets[i].is_empty())?;
            let moved = std::mem::take(&mut self.buckets[i]);
            self.last = moved.iter().map(|&(k, _, _)| k).min().expect("non-empty");
            for &(k, g, c) in &moved {
                let b = self.bucket(k);
                if b < SOON_BUCKETS {
                    soon(c);
                }
                self.buckets[b].push((k, g, c));
            }
            // Keep the allocation: bucket i is empty now and fills again later.
            let mut moved = moved;
            moved.clear();
            self.buckets[i] = moved;
        }
        self.len -= 1;
        self.buckets[0].pop().map(|(_, g, c)| (g, c))
    }
}

/// Radix-heap buckets whose entries are popped within the next few pops (their cells are
/// prefetched when they land there).
const SOON_BUCKETS: usize = 8;

/// The buffers of [`optimal_cost`] and [`connected`], kept across the queries of a world (on a
/// 5 km world a fresh set is 0.3 GB to fault in and zero per query).
pub(crate) struct TruthScratch {
    /// Per cell its cost and its search state, side by side: a relaxation reads one cache
    /// line, where separate cost and distance arrays of a 5 km world miss twice.
    cells: Vec<TruthCell>,
    /// The search `cells` last belonged to (a cell of an older one counts as unreached, so
    /// nothing is reset between queries).
    search: u32,
    heap: RadixHeap,
    /// Per cell, its passable component's number (0 = not labelled yet); a component is
    /// labelled whole the first time one of its cells is asked about.
    component: Vec<u32>,
    components: u32,
    stack: Vec<u32>,
    /// The grid's coarse lower bound, built by the first [`optimal_cost`] (per world).
    coarse: Option<CoarseBound>,
}

/// One cell of [`optimal_cost`]'s search.
#[derive(Clone, Copy)]
struct TruthCell {
    /// Cost from the start, negative (sign bit set) once the cell is closed; meaningful only
    /// when `search` is the current search.
    dist: f64,
    /// The grid's cost.
    cost: f32,
    search: u32,
}

impl TruthScratch {
    pub(crate) fn new() -> Self {
        Self {
            cells: Vec::new(),
            search: 0,
            heap: RadixHeap::new(),
            component: Vec::new(),
            components: 0,
            stack: Vec::new(),
            coarse: None,
        }
    }
}

/// A consistent lower bound on the cost to the goal that sees the terrain, for [`optimal_cost`]'s
/// A*: the octile bound at the grid's minimum cost expands nearly a disc around the goal on a
/// 5 km world, because most terrain costs far more than the minimum.
///
/// The grid is covered by squares of `B × B` cells whose corners are the nodes of a coarse
/// 4-connected graph. Square `S` spans the closed cell range `[iB, (i+1)B] × [jB, (j+1)B]`
/// (neighbouring squares share their edge cells) and `μ_S` is its cheapest cell. Two
/// potentials are searched on that graph, each from a corner of the goal's square: one whose
/// horizontal sides cost `a = 1` and vertical sides `b = √2 − 1`, times `B · res · μ · (1 − 10⁻⁶)`
/// with `μ` the cheaper of the (one or two) squares beside the side, and one with `a` and `b`
/// swapped. A cell's bound is the larger potential, each interpolated bilinearly over the
/// cell's square, less its value at the goal. On uniform terrain the pair is exactly the
/// octile distance at that terrain's cost; a single potential with `a = b` would give only
/// `1/√2` of it along the axes.
///
/// Why each is consistent (`h(u) ≤ c_v · step(u, v) + h(v)` for every step, `c_v` the cost
/// of the cell entered): every step's segment lies in one closed square `S` that holds both
/// its cells, so `c_v ≥ μ_S`. In `S` the bilinear `Φ` has `|∂Φ/∂x|` at most the larger
/// difference along its bottom and top sides over `B` cells, and shortest-path distances
/// differ along a side by at most the side's cost: `|∂Φ/∂x| ≤ a · res · μ_S · (1 − 10⁻⁶)` per
/// cell, `|∂Φ/∂y|` likewise with `b`. A step moves `|Δx|, |Δy| ≤ 1` cells, so `Φ` falls by at
/// most `(a|Δx| + b|Δy|) · res · μ_S · (1 − 10⁻⁶)`, which is at most `(1 − 10⁻⁶) · μ_S · step`
/// because `a, b ≤ 1` and `a + b = √2`. The margin is far above the rounding of the
/// interpolation, and a maximum of consistent bounds is consistent. A square with no finite
/// cell is a wall of the coarse graph; a passable cell's square is finite, so its four corners
/// share a coarse component, which holds the goal's whenever the cell can reach the goal.
struct CoarseBound {
    /// Squares along x and y.
    sx: usize,
    sy: usize,
    /// `μ_S · res`, row-major over squares (∞ for a square without a finite cell).
    mu: Vec<f64>,
    /// Both potentials per node (x-wide, y-wide), row-major over `(sx + 1) × (sy + 1)` nodes,
    /// side by side so that one lookup reads one cache line per row.
    phi: Vec<[f64; 2]>,
    /// Both potentials interpolated at the goal.
    phi_goal: [f64; 2],
    heap: std::collections::BinaryHeap<std::cmp::Reverse<(u64, u32)>>,
}

/// [`optimal_cost`]'s heuristic towards one goal: the larger of the octile bound at the grid's
/// minimum cost, shrunk by a relative 1e-9, and the [`CoarseBound`] aimed at the goal.
struct GoalBound<'a> {
    coarse: &'a CoarseBound,
    goal: (i64, i64),
    /// Octile metres to seconds.
    scale: f64,
}

impl<'a> GoalBound<'a> {
    fn new(grid: &CostGrid, coarse: &'a CoarseBound, goal: CellIndex) -> Self {
        Self {
            coarse,
            goal: (goal.x as i64, goal.y as i64),
            scale: grid.min_cost() as f64 * grid.resolution() as f64 * (1.0 - 1e-9),
        }
    }

    #[inline(always)]
    fn at(&self, x: usize, y: usize) -> f64 {
        let (dx, dy) = (
            (x as i64 - self.goal.0).abs(),
            (y as i64 - self.goal.1).abs(),
        );
        let (a, b) = (dx.max(dy) as f64, dx.min(dy) as f64);
        let octile = (a + (std::f64::consts::SQRT_2 - 1.0) * b) * self.scale;
        // NaN (a cell cut off from the goal) leaves the octile bound.
        octile.max(self.coarse.at(x, y))
    }
}

/// Cells per side of a [`CoarseBound`] square: small enough that `μ` follows the terrain,
/// large enough that the coarse search (≈ 10⁵ nodes on a 5 km world) costs little.
const COARSE_CELLS: usize = 16;

impl CoarseBound {
    fn new(grid: &CostGrid) -> Self {
        let (w, h) = (grid.width(), grid.height());
        let b = COARSE_CELLS;
        let (sx, sy) = ((w - 1).div_ceil(b).max(1), (h - 1).div_ceil(b).max(1));
        let costs = grid.costs();
        // Row minima over each square's closed x range, then over its closed y range.
        let mut row_min = vec![f32::INFINITY; sx * h];
        for y in 0..h {
            let row = &costs[y * w..(y + 1) * w];
            for i in 0..sx {
                let x1 = ((i + 1) * b).min(w - 1);
                row_min[y * sx + i] = row[i * b..=x1]
                    .iter()
                    .copied()
                    .fold(f32::INFINITY, f32::min);
            }
        }
        let res = grid.resolution() as f64;
        let mut mu = vec![f64::INFINITY; sx * sy];
        for j in 0..sy {
            let y1 = ((j + 1) * b).min(h - 1);
            for i in 0..sx {
                let m = (j * b..=y1)
                    .map(|y| row_min[y * sx + i])
                    .fold(f32::INFINITY, f32::min);
                mu[j * sx + i] = m as f64 * res;
            }
        }
        Self {
            sx,
            sy,
            mu,
            phi: vec![[f64::INFINITY; 2]; (sx + 1) * (sy + 1)],
            phi_goal: [0.0; 2],
            heap: Default::default(),
        }
    }

    /// The square of cell `(x, y)` and its position in it, each in `[0, 1]`.
    #[inline(always)]
    fn locate(&self, x: usize, y: usize) -> (usize, usize, f64, f64) {
        let b = COARSE_CELLS;
        let (i, j) = ((x / b).min(self.sx - 1), (y / b).min(self.sy - 1));
        let tx = (x - i * b) as f64 / b as f64;
        let ty = (y - j * b) as f64 / b as f64;
        (i, j, tx, ty)
    }

    /// Both potentials at cell `(x, y)`.
    #[inline(always)]
    fn phi_at(&self, x: usize, y: usize) -> [f64; 2] {
        let (i, j, tx, ty) = self.locate(x, y);
        let n = self.sx + 1;
        let (lo, hi) = (
            &self.phi[j * n + i..j * n + i + 2],
            &self.phi[(j + 1) * n + i..(j + 1) * n + i + 2],
        );
        let lerp = |k: usize| {
            (lo[0][k] * (1.0 - tx) + lo[1][k] * tx) * (1.0 - ty)
                + (hi[0][k] * (1.0 - tx) + hi[1][k] * tx) * ty
        };
        [lerp(0), lerp(1)]
    }

    /// The bound at cell `(x, y)` for the goal last aimed at (NaN for a cell cut off from the
    /// goal, whose corners are all ∞).
    #[inline(always)]
    fn at(&self, x: usize, y: usize) -> f64 {
        let [p, q] = self.phi_at(x, y);
        (p - self.phi_goal[0]).max(q - self.phi_goal[1])
    }

    /// Computes both potentials from a corner of the goal's square (Dijkstra on the coarse
    /// graph, once per potential).
    fn aim(&mut self, goal: CellIndex) {
        let (i, j, _, _) = self.locate(goal.x as usize, goal.y as usize);
        let root = j * (self.sx + 1) + i;
        let (long, short) = (1.0, std::f64::consts::SQRT_2 - 1.0);
        self.search(root, 0, long, short);
        self.search(root, 1, short, long);
        self.phi_goal = self.phi_at(goal.x as usize, goal.y as usize);
    }

    /// Potential `k`: horizontal sides cost `a`, vertical sides `b`, per cell at `μ`.
    fn search(&mut self, root: usize, k: usize, a: f64, b: f64) {
        let (n, sx, sy) = (self.sx + 1, self.sx, self.sy);
        let scale = COARSE_CELLS as f64 * (1.0 - 1e-6);
        let (side_x, side_y) = (scale * a, scale * b);
        self.phi.iter_mut().for_each(|p| p[k] = f64::INFINITY);
        self.phi[root][k] = 0.0;
        self.heap.clear();
        self.heap
            .push(std::cmp::Reverse((0f64.to_bits(), root as u32)));
        let mu = |i: usize, j: usize| self.mu[j * sx + i];
        while let Some(std::cmp::Reverse((d, u))) = self.heap.pop() {
            let (d, u) = (f64::from_bits(d), u as usize);
            if d > self.phi[u][k] {
                continue;
            }
            let (x, y) = (u % n, u / n);
            let mut relax = |v: usize, side: f64| {
                let nd = d + side;
                if nd < self.phi[v][k] {
                    self.phi[v][k] = nd;
                    self.heap.push(std::cmp::Reverse((nd.to_bits(), v as u32)));
                }
            };
            // A side costs at the cheaper of the squares beside it.
            let beside_x = |x: usize| {
                // Squares below and above the horizontal side from node x to x + 1.
                let below = if y > 0 { mu(x, y - 1) } else { f64::INFINITY };
                let above = if y < sy { mu(x, y) } else { f64::INFINITY };
                below.min(above)
            };
            let beside_y = |y: usize| {
                let left = if x > 0 { mu(x - 1, y) } else { f64::INFINITY };
                let right = if x < sx { mu(x, y) } else { f64::INFINITY };
                left.min(right)
            };
            if x + 1 < n {
                relax(u + 1, side_x * beside_x(x));
            }
            if x > 0 {
                relax(u - 1, side_x * beside_x(x - 1));
            }
            if y < sy {
                relax(u + n, side_y * beside_y(y));
            }
            if y > 0 {
                relax(u - n, side_y * beside_y(y - 1));
            }
        }
    }
}

/// Whether the robot can drive from passable `start` to passable `goal` on `grid` (8-connected,
/// corner cutting allowed: [`path_exists`](crate::planner::path_exists)'s answer for passable
/// ends). The first question about a component labels it whole, so every later one about a
/// world's queries is O(1). `scratch` must only ever be used with this grid.
pub(crate) fn connected(
    grid: &CostGrid,
    start: CellIndex,
    goal: CellIndex,
    scratch: &mut TruthScratch,
) -> bool {
    let (Some(s), Some(t)) = (grid.index(start), grid.index(goal)) else {
        return false;
    };
    let costs = grid.costs();
    if !costs[s].is_finite() || !costs[t].is_finite() {
        return false;
    }
    if scratch.component.len() != costs.len() {
        scratch.component = crate::mem::filled(costs.len(), 0);
        scratch.components = 0;
    }
    if scratch.component[s] == 0 {
        scratch.components += 1;
        let label = scratch.components;
        let w = grid.width();
        let (component, stack) = (&mut scratch.component, &mut scratch.stack);
        component[s] = label;
        stack.push(s as u32);
        while let Some(u) = stack.pop() {
            let u = u as usize;
            grid.for_each_neighbour(u, u % w, u / w, |v, _| {
                if component[v] == 0 && costs[v].is_finite() {
                    component[v] = label;
                    stack.push(v as u32);
                }
            });
        }
    }
    scratch.component[s] == scratch.component[t]
}

/// The optimal cost from `start` to `goal` on `grid` (seconds; the planner's edge model), or
/// None when the goal cannot be reached or either cell is outside the grid: bit for bit
/// [`dijkstra`](crate::planner::dijkstra)'s `Path::cost`, found by A* with [`GoalBound`]: the
/// octile heuristic at the grid's minimum cost, shrunk by a relative 1e-9, or the terrain's
/// [`CoarseBound`] where that is larger.
///
/// Why the bits agree: both relax `g(u) + c(u, v)` in the same `f64` arithmetic, so the value
/// Dijkstra returns is the least fixpoint `F` of those relaxations (rounding is monotone).
/// Both bounds are consistent with a relative margin of at least 1e-9 on every step, so the
/// heuristic undershoots the rest of any path by at least 1e-9 of its cost — about 10⁻¹⁰ s per cell at 0.2 s/m — which is
/// orders of magnitude more than the rounding of the sums (≈ 10⁻¹² s per cell at 10⁴ s). While
/// the goal's entry carries a value above `F(goal)`, the first cell of an `F`-optimal chain not
/// yet expanded at its `F` therefore has a strictly smaller priority and is expanded first; so
/// the goal is popped with `F(goal)`. The same holds for every cell, so a cell's first pop is
/// final and later (stale) entries are skipped. The argument needs an exact min-queue, not
/// an order among equal priorities, so the radix heap gives the same bits as a binary heap.
/// `tests` checks all this against Dijkstra on random maps.
pub(crate) fn optimal_cost(
    grid: &CostGrid,
    start: CellIndex,
    goal: CellIndex,
    scratch: &mut TruthScratch,
) -> Option<f64> {
    let s = grid.index(start)?;
    let t = grid.index(goal)?;
    let n = grid.costs().len();
    let w = grid.width();
    let step = grid.step_lengths();
    let costs = grid.costs();
    let coarse = scratch.coarse.get_or_insert_with(|| CoarseBound::new(grid));
    coarse.aim(goal);
    let bound = GoalBound::new(grid, coarse, goal);
    let TruthScratch {
        cells,
        search,
        heap,
        ..
    } = scratch;
    if cells.len() != n || *search == u32::MAX {
        // Once per world: the costs, and no search yet.
        *cells = crate::mem::collected(
            n,
            costs.iter().map(|&cost| TruthCell {
                dist: f64::INFINITY,
                cost,
                search: 0,
            }),
        );
        *search = 0;
    }
    *search += 1;
    let id = *search;
    heap.clear();
    cells[s].dist = 0.0;
    cells[s].search = id;
    heap.push(bound.at(s % w, s / w).to_bits(), 0.0, s as u32);
    // An entry of a cell not closed yet carries the cell's `dist`: a lower one pushed later
    // would have been popped, and closed it, first.
    let cells_at = cells.as_ptr();
    // The cells popped within the next few pops: their three rows load while this one is
    // expanded (on a 5 km world nearly every pop misses the caches otherwise).
    let soon = |c: u32| {
        let c = c as usize;
        for p in [c.wrapping_sub(w), c, c + w] {
            crate::mem::prefetch(cells_at.wrapping_add(p));
        }
    };
    while let Some((du, u)) = heap.pop(soon) {
        let u = u as usize;
        // A closed cell's `dist` carries a set sign bit (-0.0 for the start): one load tells
        // both, and a relaxation never beats a negative value.
        if cells[u].dist.is_sign_negative() {
            continue;
        }
        if u == t {
            return Some(du);
        }
        cells[u].dist = -du;
        let (ux, uy) = (u % w, u / w);
        grid.for_each_neighbour(u, ux, uy, |v, d| {
            let c = &mut cells[v];
            let nd = du + c.cost as f64 * step[d];
            let known = if c.search == id {
                c.dist
            } else {
                f64::INFINITY
            };
            if nd < known {
                (c.dist, c.search) = (nd, id);
                // The neighbour's coordinates from the step, not from two divisions.
                let (dx, dy) = DIRS[d];
                let (vx, vy) = (
                    ux.wrapping_add_signed(dx as isize),
                    uy.wrapping_add_signed(dy as isize),
                );
                heap.push((nd + bound.at(vx, vy)).to_bits(), nd, v as u32);
            }
        });
    }
    None
}

/// A query with the cost of the optimal path on the true map (seconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlannedQuery {
    /// The pair.
    pub query: Query,
    /// Optimal cost on the fully known map (Dijkstra's value, found by A*), seconds.
    pub optimal_cost_s: f64,
}

/// Draws `cfg.count` queries with a seeded RNG: both ends passable with clearance, inside the
/// margin, far enough apart, and connected on the true map.
pub fn sample_queries(
    world: &World,
    cfg: &QueryConfig,
    min_cost: f32,
    seed: u64,
) -> Result<Vec<PlannedQuery>, QueryError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let res = world.resolution;
    let margin = (cfg.edge_margin_m / res).ceil() as i32;
    let radius = (cfg.clearance_m / res).ceil() as i32;
    let (w, h) = (world.width as i32, world.height as i32);
    let truth = CostGrid::new(world.width, world.height, res, min_cost, world.cost_grid())
        .map_err(QueryError::Grid)?;
    let mut out = Vec::with_capacity(cfg.count);
    let mut scratch = TruthScratch::new();
    let mut attempts = 0;
    let too_small = || QueryError::NotEnough {
        found: 0,
        wanted: cfg.count,
        min_distance_m: cfg.min_distance_m,
        attempts: 0,
    };
    if w <= 2 * margin || h <= 2 * margin {
        return Err(too_small());
    }
    let draw = |rng: &mut ChaCha8Rng| -> Option<CellIndex> {
        let c = CellIndex::new(
            rng.random_range(margin..w - margin),
            rng.random_range(margin..h - margin),
        );
        clear(world, c, radius).then_some(c)
    };
    while out.len() < cfg.count {
        if attempts >= cfg.max_attempts {
            return Err(QueryError::NotEnough {
                found: out.len(),
                wanted: cfg.count,
                min_distance_m: cfg.min_distance_m,
                attempts,
            });
        }
        attempts += 1;
        let (Some(start), Some(goal)) = (draw(&mut rng), draw(&mut rng)) else {
            continue;
        };
        let d = (((start.x - goal.x).pow(2) + (start.y - goal.y).pow(2)) as f32).sqrt() * res;
        if d < cfg.min_distance_m || !connected(&truth, start, goal, &mut scratch) {
            continue;
        }
        let optimal = optimal_cost(&truth, start, goal, &mut scratch).unwrap_or(f64::INFINITY);
        out.push(PlannedQuery {
            query: Query { start, goal },
            optimal_cost_s: optimal,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::{dijkstra, path_exists};

    /// A* returns Dijkstra's cost bit for bit (and None where Dijkstra does) on random maps
    /// with roads at the minimum cost (long exact ties), obstacles and mixed terrain, on
    /// straight, diagonal and random queries.
    #[test]
    fn a_star_cost_is_dijkstras_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let min_cost = 0.2f32;
        for round in 0..60 {
            // Up to several coarse squares a side, so the coarse bound steers the search.
            let (w, h) = if round % 3 == 0 {
                (
                    rng.random_range(40..150usize),
                    rng.random_range(40..150usize),
                )
            } else {
                (rng.random_range(2..70usize), rng.random_range(2..70usize))
            };
            let res = [1.0f32, 0.5, 2.0, 0.3][round % 4];
            let roads = rng.random_bool(0.5);
            let costs: Vec<f32> = if round % 3 == 0 {
                blobby(&mut rng, w, h, min_cost)
            } else {
                (0..w * h)
                    .map(|i| {
                        let (x, y) = (i % w, i / w);
                        if roads && (x % 9 == 3 || y % 7 == 2 || x == y) {
                            return min_cost;
                        }
                        match rng.random_range(0..10) {
                            0 => f32::INFINITY,
                            1 => min_cost,
                            2..5 => 0.5,
                            5..7 => 1.0,
                            _ => rng.random_range(min_cost..3.0),
                        }
                    })
                    .collect()
            };
            let grid = CostGrid::new(w, h, res, min_cost, costs).unwrap();
            let mut scratch = TruthScratch::new();
            for q in 0..25 {
                let cell = |rng: &mut ChaCha8Rng| {
                    CellIndex::new(rng.random_range(0..w as i32), rng.random_range(0..h as i32))
                };
                let start = cell(&mut rng);
                let goal = match q % 3 {
                    0 => CellIndex::new(
                        (start.x + 40).min(w as i32 - 1),
                        (start.y + 40).min(h as i32 - 1),
                    ),
                    1 => CellIndex::new(w as i32 - 1 - start.x, start.y),
                    _ => cell(&mut rng),
                };
                let want = dijkstra(&grid, start, goal).map(|p| p.cost.to_bits());
                // One scratch per grid, reused over its queries as sample_queries does.
                let got = optimal_cost(&grid, start, goal, &mut scratch).map(f64::to_bits);
                assert_eq!(got, want, "round {round} query {q}: {start:?} → {goal:?}");
                let passable = |c: CellIndex| grid.cost(c).is_some_and(f32::is_finite);
                if passable(start) && passable(goal) {
                    assert_eq!(
                        connected(&grid, start, goal, &mut scratch),
                        path_exists(&grid, start, goal),
                        "round {round} query {q}: {start:?} → {goal:?}"
                    );
                }
            }
        }
        let grid = CostGrid::filled(4, 4, 1.0, min_cost, 1.0).unwrap();
        let mut scratch = TruthScratch::new();
        assert_eq!(
            optimal_cost(
                &grid,
                CellIndex::new(0, 0),
                CellIndex::new(9, 0),
                &mut scratch
            ),
            None
        );
        assert_eq!(
            optimal_cost(
                &grid,
                CellIndex::new(2, 2),
                CellIndex::new(2, 2),
                &mut scratch
            ),
            Some(0.0)
        );
    }

    /// Terrain of a 5 km world in miniature: smooth costs from 0.3 to 3 s/m, a road at the
    /// minimum, and impassable blobs.
    fn blobby(rng: &mut ChaCha8Rng, w: usize, h: usize, min_cost: f32) -> Vec<f32> {
        let (fx, fy, ph) = (
            rng.random_range(0.02..0.2f32),
            rng.random_range(0.02..0.2f32),
            rng.random_range(0.0..6.0f32),
        );
        let blobs: Vec<(f32, f32, f32)> = (0..(w * h / 400).max(1))
            .map(|_| {
                (
                    rng.random_range(0.0..w as f32),
                    rng.random_range(0.0..h as f32),
                    rng.random_range(1.0..6.0f32),
                )
            })
            .collect();
        let road = rng.random_range(0.0..w as f32);
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                if blobs
                    .iter()
                    .any(|&(bx, by, r)| (x - bx).powi(2) + (y - by).powi(2) < r * r)
                {
                    return f32::INFINITY;
                }
                if (x - road).abs() < 1.0 {
                    return min_cost;
                }
                let s = ((x * fx + ph).sin() * (y * fy).cos() + 1.0) * 0.5;
                0.3 + 2.7 * s
            })
            .collect()
    }

    /// The truth's heuristic is consistent with a margin, on every step of random terrain
    /// (`h(u) ≤ (1 − 5·10⁻¹⁰) · c_v · step + h(v)`, which the bit-for-bit argument needs), is 0
    /// at the goal, and where the terrain costs more than the minimum it is well above the
    /// octile bound (so the coarse bound is what guides the search).
    #[test]
    fn truth_heuristic_is_consistent_and_sees_the_terrain() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let min_cost = 0.2f32;
        let mut gain = Vec::new();
        for round in 0..12 {
            let (w, h) = (
                rng.random_range(17..180usize),
                rng.random_range(17..180usize),
            );
            let res = [1.0f32, 0.5, 2.0][round % 3];
            let grid =
                CostGrid::new(w, h, res, min_cost, blobby(&mut rng, w, h, min_cost)).unwrap();
            let mut coarse = CoarseBound::new(&grid);
            let step = grid.step_lengths();
            let costs = grid.costs();
            for _ in 0..4 {
                let goal =
                    CellIndex::new(rng.random_range(0..w as i32), rng.random_range(0..h as i32));
                coarse.aim(goal);
                let bound = GoalBound::new(&grid, &coarse, goal);
                let octile = GoalBound {
                    coarse: &CoarseBound {
                        phi: vec![[f64::NEG_INFINITY; 2]; coarse.phi.len()],
                        ..CoarseBound::new(&grid)
                    },
                    ..GoalBound::new(&grid, &coarse, goal)
                };
                assert_eq!(
                    bound.at(goal.x as usize, goal.y as usize),
                    0.0,
                    "round {round}"
                );
                let (mut sum, mut sum_octile) = (0.0, 0.0);
                for u in 0..w * h {
                    let hu = bound.at(u % w, u / w);
                    assert!(hu >= 0.0, "round {round}: h = {hu}");
                    if costs[u].is_finite() && hu.is_finite() {
                        sum += hu;
                        sum_octile += octile.at(u % w, u / w);
                    }
                    grid.for_each_neighbour(u, u % w, u / w, |v, d| {
                        if costs[v].is_finite() {
                            let c = costs[v] as f64 * step[d];
                            let hv = bound.at(v % w, v / w);
                            assert!(
                                hu <= (1.0 - 5e-10) * c + hv,
                                "round {round}, goal {goal:?}: h({u}) = {hu} > {c} + h({v}) = {hv}"
                            );
                        }
                    });
                }
                gain.push(sum / sum_octile);
            }
        }
        let mean = gain.iter().sum::<f64>() / gain.len() as f64;
        assert!(
            mean > 1.25,
            "the coarse bound adds little: mean ratio {mean:.2} over the octile bound"
        );
    }
}
