//! D* Lite (Koenig & Likhachev 2002, the optimised version with `km`) on the 8-connected grid.
//!
//! The search runs from the goal towards the start, so `g(s)` is the cost from `s` to the goal
//! and the robot may move (only `km` and the heuristic's origin change) without invalidating the
//! tree. Edge costs are the destination cell's cost times the step length ([`CostGrid::edge_cost`]);
//! the heuristic is the octile distance times `min_cost`, admissible and consistent because every
//! finite cost is `≥ min_cost` (enforced on every write).
//!
//! Data layout, chosen for the 1000 × 1000 replanning budget: one 24-byte record per cell
//! (`g`, `rhs`: `f64`; a 32-bit queue tag; the cell's cost), so that what an expansion or a
//! relaxation reads of a cell is one cache line, and the eight neighbours of a cell are three
//! runs of three records, compared without branches; the next cell to expand is prefetched
//! while the current one is. The open list ([`OpenList`], a fine bucket queue) uses lazy
//! deletion: a cell's tag holds a version bumped on every push and a queued bit, an entry is
//! live only while its tag is the cell's, so "update key" and "remove" are O(1) and stale
//! entries are dropped when their bucket is served. g and rhs are `f64` (costs stay `f32`), so
//! path costs agree with a Dijkstra oracle to rounding after any number of repairs.
//!
//! Every `rhs(s)` but the goal's is `min over successors s' of c(s, s') + g(s')`, exactly (the
//! same float expression; `min` is exact), or, for a cell marked [`STALE`], a lower bound of it
//! that is made exact before it is used. So the paths and costs are the same as with the
//! textbook algorithm; the only liberties are in the order of equal keys and in how much work
//! reaching the same state takes.

use std::fmt;

use fitam_core::CellIndex;

use super::Path;
use super::grid::{CellCostError, CostGrid, DIRS, Topology, cost_is_valid};
use super::open_list::{Entry, Key, OpenList};

/// Limit on the work of one [`DStarLite::compute_path`] call, counted in vertex expansions
/// (a vertex made consistent, over- or under-consistent alike; key refreshes and stale heap
/// entries are not counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SearchBudget {
    max_expansions: u64,
}

impl SearchBudget {
    /// No limit.
    pub const UNLIMITED: Self = Self {
        max_expansions: u64::MAX,
    };

    /// At most `max_expansions` expansions per [`DStarLite::compute_path`] call.
    pub const fn new(max_expansions: u64) -> Self {
        Self { max_expansions }
    }

    /// The limit (`u64::MAX` when unlimited).
    pub const fn max_expansions(&self) -> u64 {
        self.max_expansions
    }
}

impl Default for SearchBudget {
    fn default() -> Self {
        Self::UNLIMITED
    }
}

/// Why the planner could not be built, moved, or produce a path.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// [`DStarLite::new`] or [`DStarLite::move_start`] got a start outside the grid.
    #[error("start cell ({}, {}) lies outside the grid", cell.x, cell.y)]
    StartOutOfGrid {
        /// The rejected start.
        cell: CellIndex,
    },
    /// [`DStarLite::new`] got a goal outside the grid.
    #[error("goal cell ({}, {}) lies outside the grid", cell.x, cell.y)]
    GoalOutOfGrid {
        /// The rejected goal.
        cell: CellIndex,
    },
    /// [`DStarLite::compute_path`]: the goal cell is impassable (and is not the start), so no
    /// edge leads into it. Checked before searching; the planner state is untouched.
    #[error("goal cell ({}, {}) is impassable", cell.x, cell.y)]
    GoalImpassable {
        /// The goal.
        cell: CellIndex,
    },
    /// [`DStarLite::compute_path`]: the search finished and the start cannot reach the goal
    /// (`g(start) = +inf`). Later cost updates may open a path; the state stays valid.
    #[error("no path from ({}, {}) to ({}, {})", start.x, start.y, goal.x, goal.y)]
    NoPath {
        /// The start searched from.
        start: CellIndex,
        /// The goal.
        goal: CellIndex,
    },
    /// [`DStarLite::compute_path`] reached its [`SearchBudget`] before the start's cost was
    /// settled. The state stays consistent: calling `compute_path` again resumes the search
    /// with a fresh budget.
    #[error("search budget exhausted after {expanded} expansions")]
    BudgetExhausted {
        /// Expansions done in this call.
        expanded: u64,
    },
    /// [`DStarLite::compute_path`]: the greedy descent from the start met a cell with no finite
    /// successor or ran longer than the grid has cells. This is an internal-invariant guard
    /// (the search guarantees a descent exists); it indicates a planner bug, not bad input.
    #[error("path extraction failed at cell ({}, {}) (planner invariant broken)", at.x, at.y)]
    ExtractionFailed {
        /// Where the descent stopped.
        at: CellIndex,
    },
}

/// Why [`DStarLite::reset_filled`] refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ResetError {
    /// The uniform cost is neither +inf nor finite and at least the grid's minimum.
    #[error("uniform cost {cost} is invalid (finite and ≥ {min_cost} s/m, or +inf)")]
    Cost {
        /// The rejected cost.
        cost: f32,
        /// The grid's minimum cost.
        min_cost: f32,
    },
    /// The start or the goal lies outside the grid.
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// A cell's queue tag: bit 0 set while the cell is in the open list, bit 1 [`STALE`], the rest
/// a version bumped on every push. An entry carries the tag without the stale mark.
const QUEUED: u32 = 1;
/// The cell's `rhs` is only a lower bound: its best successor's `g` rose to +inf (an
/// underconsistent expansion) and the recomputation over its successors is deferred until the
/// cell is popped (or is the start, or a batch of changes touches it). A stale cell is always
/// queued, with a key from the lower bound, so a lower bound of its key, like the keys `km`
/// leaves behind; a cheaper edge into it that beats the bound makes `rhs` exact again.
/// Deferring saves the repeated recomputations of a cell whose successors give way one after
/// another, and those of cells the search never reaches.
const STALE: u32 = 2;
/// One version step.
const VERSION: u32 = 4;
/// The marks an entry's tag leaves out.
const MARKS: u32 = STALE;

/// What a key needs besides the cell: the heuristic's origin and scale, and `km`.
#[derive(Debug, Clone, Copy)]
struct KeyCtx {
    sx: i64,
    sy: i64,
    km: f64,
    h_scale: f64,
}

impl KeyCtx {
    /// Octile distance (in cells) to the start times `min_cost · resolution`.
    #[inline(always)]
    fn h(&self, x: usize, y: usize) -> f64 {
        octile(self.sx - x as i64, self.sy - y as i64) * self.h_scale
    }

    /// The paper's `CalculateKey`: `[min(g, rhs) + h(start, s) + km; min(g, rhs)]`.
    #[inline(always)]
    fn key(&self, g: f64, rhs: f64, x: usize, y: usize) -> Key {
        let m = fmin(g, rhs);
        Key::new(m + self.h(x, y) + self.km, m)
    }

    /// The start's key (`h(start, start) = 0`).
    #[inline(always)]
    fn start_key(&self, g: f64, rhs: f64) -> Key {
        let m = fmin(g, rhs);
        Key::new(m + self.km, m)
    }
}

/// `min(a, b)` for values that are never NaN (costs, g and rhs), as one `minsd`: equal to
/// `f64::min` there, without its NaN handling.
#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if b < a { b } else { a }
}

/// Octile distance in cells: `max + (√2 − 1)·min` of the absolute offsets (max and min taken
/// on the integers, then converted exactly).
#[inline(always)]
fn octile(dx: i64, dy: i64) -> f64 {
    let (a, b) = (dx.abs(), dy.abs());
    a.max(b) as f64 + (std::f64::consts::SQRT_2 - 1.0) * a.min(b) as f64
}

/// One cell's search state and cost, 24 bytes: what an expansion or a relaxation reads of a
/// cell is one cache line (the search is bound by memory latency on a 1000 × 1000 grid).
#[derive(Debug, Clone, Copy)]
struct Node {
    /// Cost-to-goal estimate.
    g: f64,
    /// One-step lookahead `min_s' c(s, s') + g(s')` (0 at the goal).
    rhs: f64,
    /// Queue tag (see [`QUEUED`]).
    tag: u32,
    /// The cell's cost, s/m (a copy of the grid's, kept equal by `update_cells`).
    cost: f32,
}

/// The per-cell search state of a grid's cells, row-major.
fn fresh_nodes(costs: &[f32]) -> Vec<Node> {
    crate::mem::collected(
        costs.len(),
        costs.iter().map(|&cost| Node {
            g: f64::INFINITY,
            rhs: f64::INFINITY,
            tag: 0,
            cost,
        }),
    )
}

/// Whether an open-list entry is still its cell's current one.
#[inline(always)]
fn live(nodes: &[Node], e: &Entry) -> bool {
    nodes[e.idx as usize].tag & !MARKS == e.tag
}

/// Marks cell `i`'s new state in the open list: (re)queued with a fresh entry when
/// inconsistent, lazily removed when consistent (the paper's `UpdateVertex`). `old_min` is
/// `min(g, rhs)` before the caller's change.
///
/// A queued cell whose `min(g, rhs)` did not change keeps its entry: its key is the current
/// one, or one computed before the start last moved, which is a lower bound of the current one
/// (the property `km` exists for) and is refreshed when popped, as for any cell left in the
/// queue between searches. (The reference's port skips such pushes too.)
#[inline(always)]
fn update_vertex(
    nodes: &mut [Node],
    queue: &mut OpenList,
    ctx: &KeyCtx,
    i: usize,
    (x, y): (usize, usize),
    old_min: f64,
) {
    let n = &mut nodes[i];
    debug_assert!(n.tag & STALE == 0, "update_vertex on a stale cell");
    if n.g != n.rhs {
        if n.tag & QUEUED != 0 && fmin(n.g, n.rhs) == old_min {
            return;
        }
        push_vertex(n, queue, ctx, i, (x, y));
    } else {
        n.tag &= !QUEUED;
    }
}

/// Queues cell `i` with a fresh entry (a new version), keyed by its current `g` and `rhs`.
#[inline(always)]
fn push_vertex(n: &mut Node, queue: &mut OpenList, ctx: &KeyCtx, i: usize, (x, y): (usize, usize)) {
    n.tag = (n.tag & !(VERSION - 1)).wrapping_add(VERSION) | QUEUED | (n.tag & STALE);
    queue.push(Entry::new(ctx.key(n.g, n.rhs, x, y), i, n.tag & !MARKS));
}

/// Makes a [`STALE`] cell's `rhs` exact again and requeues it as needed.
#[cold]
fn refresh_stale(
    nodes: &mut [Node],
    queue: &mut OpenList,
    ctx: &KeyCtx,
    topo: &Topology,
    i: usize,
    xy: (usize, usize),
) {
    let old_min = fmin(nodes[i].g, nodes[i].rhs);
    nodes[i].tag &= !STALE;
    nodes[i].rhs = min_successor(nodes, topo, i, xy);
    update_vertex(nodes, queue, ctx, i, xy, old_min);
}

/// `min over successors s' of c(s, s') + g(s')` for the cell `i` at `(x, y)`.
#[inline(always)]
fn min_successor(nodes: &[Node], topo: &Topology, i: usize, (x, y): (usize, usize)) -> f64 {
    let via = |n: &Node, step: f64| n.cost as f64 * step + n.g;
    if topo.interior(x, y) {
        let w = topo.width;
        let (a, d) = (topo.step[0], topo.step[4]);
        // Rows y + 1, y and y − 1 of the 3 × 3 block around `i`: (west, centre, east).
        let up = &nodes[i + w - 1..i + w + 2];
        let mid = &nodes[i - 1..i + 2];
        let dn = &nodes[i - w - 1..i - w + 2];
        let diag = fmin(
            fmin(via(&up[0], d), via(&up[2], d)),
            fmin(via(&dn[0], d), via(&dn[2], d)),
        );
        let axis = fmin(
            fmin(via(&up[1], a), via(&mid[0], a)),
            fmin(via(&mid[2], a), via(&dn[1], a)),
        );
        return fmin(diag, axis);
    }
    let mut best = f64::INFINITY;
    for d in 0..8 {
        if let Some(j) = topo.neighbour(i, x, y, d, false) {
            best = fmin(best, via(&nodes[j], topo.step[d]));
        }
    }
    best
}

/// Asks the cache for the line holding `*p` (a hint: no effect on results, none where the
/// target has no prefetch instruction).
#[inline(always)]
fn prefetch<T>(p: &T) {
    #[cfg(all(target_arch = "x86_64", not(miri)))]
    // SAFETY: a prefetch never faults and has no architectural effect; `p` is a valid reference.
    unsafe {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        _mm_prefetch::<_MM_HINT_T0>((p as *const T).cast());
    }
    #[cfg(not(all(target_arch = "x86_64", not(miri))))]
    let _ = p;
}

/// `(x + dx, y + dy)` for direction `d`, for a neighbour known to be in the grid.
#[inline(always)]
fn shifted(x: usize, y: usize, d: usize) -> (usize, usize) {
    let (dx, dy) = DIRS[d];
    (
        x.wrapping_add_signed(dx as isize),
        y.wrapping_add_signed(dy as isize),
    )
}

/// The best next step of the path descent so far.
struct Candidate {
    /// `c(cur, n) + g(n)`.
    value: f64,
    /// `|n − goal| + |start − n|` (Euclidean, cells), the tie-break; computed when first
    /// needed (NaN until then).
    tie: f64,
    index: usize,
    /// `c(cur, n)`.
    edge: f64,
    cell: CellIndex,
}

/// An incremental shortest-path planner (D* Lite) from a moving start to a fixed goal.
///
/// Typical cycle: [`move_start`](Self::move_start) to the robot's cell,
/// [`update_cells`](Self::update_cells) with exactly the cells whose cost changed since the
/// last cycle, then [`compute_path`](Self::compute_path), which repairs only the part of the
/// search tree the changes affect. `Clone` copies the whole search state (a snapshot);
/// `clone_from` copies it into an existing planner's memory, which on a large grid is much
/// cheaper than a fresh copy (no new pages to fault in and zero).
pub struct DStarLite {
    grid: CostGrid,
    topo: Topology,
    start: CellIndex,
    goal: CellIndex,
    /// The start the current `km` refers to (the paper's `s_last`).
    last_start: CellIndex,
    km: f64,
    nodes: Vec<Node>,
    queue: OpenList,
    /// Open-list entries held after the last compaction (see `compute_shortest_path`).
    compacted_len: usize,
    /// Whether some queued key may be older than the last start move (and so lag its
    /// current value); false until the start first moves.
    keys_may_lag: bool,
    budget: SearchBudget,
    h_scale: f64,
    /// Validated changes of the batch being applied (kept to reuse its allocation).
    pending: Vec<(u32, f32)>,
    /// Scratch bitmap of [`update_cells`](Self::update_cells): one bit per cell, rows of
    /// `ceil(width / 64)` words (all clear between calls).
    changed_bits: Vec<u64>,
    last_expansions: u64,
}

impl fmt::Debug for DStarLite {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DStarLite")
            .field("width", &self.grid.width())
            .field("height", &self.grid.height())
            .field("start", &self.start)
            .field("goal", &self.goal)
            .field("km", &self.km)
            .field("queue_len", &self.queue.len())
            .field("budget", &self.budget)
            .field("last_expansions", &self.last_expansions)
            .finish()
    }
}

impl Clone for DStarLite {
    fn clone(&self) -> Self {
        Self {
            grid: self.grid.clone(),
            nodes: crate::mem::copied(&self.nodes),
            queue: self.queue.clone(),
            pending: self.pending.clone(),
            changed_bits: self.changed_bits.clone(),
            ..*self
        }
    }

    fn clone_from(&mut self, source: &Self) {
        let Self {
            grid,
            topo,
            start,
            goal,
            last_start,
            km,
            nodes,
            queue,
            compacted_len,
            keys_may_lag,
            budget,
            h_scale,
            pending,
            changed_bits,
            last_expansions,
        } = source;
        self.grid.clone_from(grid);
        self.nodes.clone_from(nodes);
        self.queue.clone_from(queue);
        self.pending.clone_from(pending);
        self.changed_bits.clone_from(changed_bits);
        (self.topo, self.start, self.goal, self.last_start) = (*topo, *start, *goal, *last_start);
        (self.km, self.h_scale, self.budget) = (*km, *h_scale, *budget);
        (self.compacted_len, self.keys_may_lag) = (*compacted_len, *keys_may_lag);
        self.last_expansions = *last_expansions;
    }
}

impl DStarLite {
    /// A planner on `grid` from `start` to `goal`. No search happens until
    /// [`compute_path`](Self::compute_path).
    ///
    /// The start may be impassable (its own cost never enters a path's cost: the robot only pays
    /// for the cells it enters); an impassable goal is reported by `compute_path`, because cost
    /// updates may change it.
    pub fn new(
        grid: CostGrid,
        start: CellIndex,
        goal: CellIndex,
        budget: SearchBudget,
    ) -> Result<Self, PlanError> {
        if !grid.contains(start) {
            return Err(PlanError::StartOutOfGrid { cell: start });
        }
        let goal_i = grid
            .index(goal)
            .ok_or(PlanError::GoalOutOfGrid { cell: goal })?;
        // Slightly below `min_cost · resolution`, so that rounding in the step lengths can never
        // make the heuristic exceed an edge cost (keeps it consistent in floating point).
        let min_edge = grid.min_cost() as f64 * grid.resolution() as f64;
        let h_scale = min_edge * (1.0 - 1e-9);
        let n = grid.costs().len();
        let mut planner = Self {
            topo: grid.topology(),
            nodes: fresh_nodes(grid.costs()),
            queue: OpenList::new(min_edge, n),
            compacted_len: 0,
            keys_may_lag: false,
            grid,
            start,
            goal,
            last_start: start,
            km: 0.0,
            budget,
            h_scale,
            pending: Vec::new(),
            changed_bits: Vec::new(),
            last_expansions: 0,
        };
        planner.seed_goal(goal_i);
        Ok(planner)
    }

    /// Makes this planner the one [`DStarLite::new`] builds on a grid of this planner's shape,
    /// resolution and minimum cost with every cell at `cost` (the prior map of a trial), in
    /// this planner's memory: on a 5 km world a new planner is 0.7 GB of fresh pages, whose
    /// faults and zeroing cost more than these writes. On an error nothing changes.
    pub fn reset_filled(
        &mut self,
        cost: f32,
        start: CellIndex,
        goal: CellIndex,
        budget: SearchBudget,
    ) -> Result<(), ResetError> {
        let min_cost = self.grid.min_cost();
        if !cost_is_valid(cost, min_cost) {
            return Err(ResetError::Cost { cost, min_cost });
        }
        if !self.grid.contains(start) {
            return Err(PlanError::StartOutOfGrid { cell: start }.into());
        }
        let goal_i = self
            .grid
            .index(goal)
            .ok_or(PlanError::GoalOutOfGrid { cell: goal })?;
        self.grid.costs_mut().fill(cost);
        self.nodes.fill(Node {
            g: f64::INFINITY,
            rhs: f64::INFINITY,
            tag: 0,
            cost,
        });
        let min_edge = min_cost as f64 * self.grid.resolution() as f64;
        self.queue.reset(min_edge, self.nodes.len());
        (self.start, self.goal, self.last_start) = (start, goal, start);
        (self.km, self.budget, self.compacted_len) = (0.0, budget, 0);
        (self.keys_may_lag, self.last_expansions) = (false, 0);
        self.pending.clear();
        self.changed_bits.fill(0); // clear between calls already, kept so for safety
        self.seed_goal(goal_i);
        Ok(())
    }

    /// The search's starting point: the goal consistent at `rhs = 0`, queued.
    fn seed_goal(&mut self, goal_i: usize) {
        let ctx = self.key_ctx();
        self.nodes[goal_i].rhs = 0.0;
        update_vertex(
            &mut self.nodes,
            &mut self.queue,
            &ctx,
            goal_i,
            (self.goal.x as usize, self.goal.y as usize),
            f64::INFINITY,
        );
    }

    /// The current start (the robot's cell).
    pub fn start(&self) -> CellIndex {
        self.start
    }

    /// The goal.
    pub fn goal(&self) -> CellIndex {
        self.goal
    }

    /// The planner's costmap (kept current by [`update_cells`](Self::update_cells)).
    pub fn grid(&self) -> &CostGrid {
        &self.grid
    }

    /// Cost of `cell` in s/m; `+inf` outside the grid (out-of-grid cells are never entered).
    pub fn cost(&self, cell: CellIndex) -> f32 {
        self.grid.cost(cell).unwrap_or(f32::INFINITY)
    }

    /// The per-call search budget.
    pub fn budget(&self) -> SearchBudget {
        self.budget
    }

    /// Replaces the per-call search budget.
    pub fn set_budget(&mut self, budget: SearchBudget) {
        self.budget = budget;
    }

    /// Open-list entries held, stale ones included (for the tests' compaction check).
    #[cfg(test)]
    pub(crate) fn queue_len(&self) -> usize {
        self.queue.len()
    }

    /// Expansions done by the last [`compute_path`](Self::compute_path) call (diagnostics).
    pub fn last_expansions(&self) -> u64 {
        self.last_expansions
    }

    /// Moves the start (the robot) to `cell`, anywhere in the grid. Cheap: the key modifier
    /// `km` absorbs the move at the next update or search, the search tree is kept.
    pub fn move_start(&mut self, cell: CellIndex) -> Result<(), PlanError> {
        if !self.grid.contains(cell) {
            return Err(PlanError::StartOutOfGrid { cell });
        }
        self.start = cell;
        Ok(())
    }

    /// Applies new costs to the given cells and marks the affected vertices for repair;
    /// returns how many cells actually changed.
    ///
    /// Pass exactly the cells whose cost changed (as tracked by whoever changed them); a cell
    /// given its current value is a cheap no-op, and a cell listed twice takes its last value.
    /// The batch is validated first and applied only if every entry is valid, so an error
    /// leaves the planner untouched.
    ///
    /// A changed cell `v` changes the edges into it, so the `rhs` of each of its neighbours
    /// may change: each such neighbour is collected once and its `rhs` recomputed over all
    /// its successors after the batch (one pass over a 3 × 3 block, cheaper than the paper's
    /// per-edge rule when, as for a far-field frame, most of a cell's neighbours changed
    /// together). A changed cell not yet reached (`g(v) = +inf`) changes nobody's `rhs`.
    pub fn update_cells(
        &mut self,
        changes: impl IntoIterator<Item = (CellIndex, f32)>,
    ) -> Result<usize, CellCostError> {
        let min_cost = self.grid.min_cost();
        let changes = changes.into_iter();
        self.pending.clear();
        self.pending.reserve(changes.size_hint().0);
        for (cell, cost) in changes {
            let i = self
                .grid
                .index(cell)
                .ok_or(CellCostError::OutOfGrid { cell })?;
            if !cost_is_valid(cost, min_cost) {
                return Err(CellCostError::InvalidCost {
                    cell,
                    cost,
                    min_cost,
                });
            }
            self.pending.push((i as u32, cost));
        }
        self.sync_start();
        let ctx = self.key_ctx();
        let goal_i = self.goal_index();
        let Self {
            grid,
            topo,
            nodes,
            queue,
            pending,
            changed_bits: bits,
            ..
        } = self;
        let topo: Topology = *topo;
        let costs = grid.costs_mut();
        let nodes: &mut [Node] = nodes;
        let (w, h) = (topo.width, topo.height);
        let row_words = w.div_ceil(64);
        if bits.len() != row_words * h {
            *bits = vec![0; row_words * h];
        }
        // Pass 1: the new costs, and a bit per changed cell that has been reached.
        let mut changed = 0;
        let (mut y_lo, mut y_hi) = (usize::MAX, 0);
        for &(v, cost) in pending.iter() {
            let v = v as usize;
            let n = &mut nodes[v];
            // `==` so that +inf → +inf is a no-op; NaN never gets here.
            if n.cost == cost {
                continue;
            }
            n.cost = cost;
            costs[v] = cost;
            changed += 1;
            if n.g == f64::INFINITY {
                continue; // every edge into v was and stays worth +inf
            }
            let (x, y) = topo.coords(v);
            bits[y * row_words + x / 64] |= 1 << (x % 64);
            y_lo = y_lo.min(y);
            y_hi = y_hi.max(y);
        }
        if y_lo > y_hi {
            return Ok(changed);
        }
        // Pass 2: every neighbour of a marked cell (the marks dilated by one cell, 64 cells a
        // word), row by row, recomputes its rhs once.
        let dilate = |row: &[u64], k: usize| {
            let v = row[k];
            let from_west = if k > 0 { row[k - 1] >> 63 } else { 0 };
            let from_east = if k + 1 < row.len() {
                row[k + 1] << 63
            } else {
                0
            };
            v | (v << 1) | from_west | (v >> 1) | from_east
        };
        let last_mask = if w % 64 == 0 {
            !0
        } else {
            (1u64 << (w % 64)) - 1
        };
        let rows = y_lo.saturating_sub(1)..(y_hi + 2).min(h);
        for y in rows.clone() {
            for k in 0..row_words {
                let row = |yy: usize| &bits[yy * row_words..(yy + 1) * row_words];
                let mut m = 0;
                if y > 0 {
                    m |= dilate(row(y - 1), k);
                }
                // A cell's own mark does not make it a neighbour of a change, but its row
                // neighbours' do (the dilation keeps the centre: clear it unless a neighbour
                // in the row is marked).
                let r = row(y);
                let west = (r[k] << 1) | if k > 0 { r[k - 1] >> 63 } else { 0 };
                let east = (r[k] >> 1) | if k + 1 < row_words { r[k + 1] << 63 } else { 0 };
                m |= west | east;
                if y + 1 < h {
                    m |= dilate(row(y + 1), k);
                }
                if k + 1 == row_words {
                    m &= last_mask;
                }
                while m != 0 {
                    let x = k * 64 + m.trailing_zeros() as usize;
                    m &= m - 1;
                    let u = y * w + x;
                    let n = &mut nodes[u];
                    // Recomputed from scratch: exact, whatever it was.
                    n.tag &= !STALE;
                    if u == goal_i {
                        continue; // rhs(goal) = 0 whatever the costs
                    }
                    let before = n.rhs;
                    let rhs = min_successor(nodes, &topo, u, (x, y));
                    if rhs != before {
                        let old_min = fmin(nodes[u].g, before);
                        nodes[u].rhs = rhs;
                        update_vertex(nodes, queue, &ctx, u, (x, y), old_min);
                    }
                }
            }
        }
        for y in y_lo..=y_hi {
            bits[y * row_words..(y + 1) * row_words].fill(0);
        }
        Ok(changed)
    }

    /// Repairs the search as far as needed for the current start and returns a shortest path
    /// from the start to the goal.
    ///
    /// The path is read off greedily from the start: each step goes to the neighbour `n`
    /// minimising `c(cur, n) + g(n)`; candidates within a relative 1e-9 of each other count as
    /// tied and the one with the smaller Euclidean `|n − goal| + |start − n|` wins (the
    /// reference's tie-break, which keeps equal-cost paths straight). `Path::cost` is the summed
    /// edge cost of the returned cells.
    pub fn compute_path(&mut self) -> Result<Path, PlanError> {
        self.sync_start();
        if self.start == self.goal {
            self.last_expansions = 0;
            return Ok(Path {
                cells: vec![self.start],
                cost: 0.0,
            });
        }
        if self.cost(self.goal) == f32::INFINITY {
            self.last_expansions = 0;
            return Err(PlanError::GoalImpassable { cell: self.goal });
        }
        let searched = self.compute_shortest_path();
        self.last_expansions = match searched {
            Ok(n) => n,
            Err(PlanError::BudgetExhausted { expanded }) => expanded,
            Err(_) => 0,
        };
        searched?;
        let start_i = self.start_index();
        if self.nodes[start_i].g == f64::INFINITY {
            return Err(PlanError::NoPath {
                start: self.start,
                goal: self.goal,
            });
        }
        self.extract_path(start_i)
    }

    /// Folds a start move into `km` (the paper does this when edge costs change; doing it
    /// before any key is computed is equivalent and keeps `move_start` trivially cheap).
    fn sync_start(&mut self) {
        if self.start != self.last_start {
            self.keys_may_lag = true;
            self.km += octile(
                (self.start.x - self.last_start.x) as i64,
                (self.start.y - self.last_start.y) as i64,
            ) * self.h_scale;
            self.last_start = self.start;
        }
    }

    fn key_ctx(&self) -> KeyCtx {
        KeyCtx {
            sx: self.start.x as i64,
            sy: self.start.y as i64,
            km: self.km,
            h_scale: self.h_scale,
        }
    }

    /// Row-major index of the start (validated on every write).
    fn start_index(&self) -> usize {
        self.start.y as usize * self.grid.width() + self.start.x as usize
    }

    /// Row-major index of the goal (validated in `new`).
    fn goal_index(&self) -> usize {
        self.goal.y as usize * self.grid.width() + self.goal.x as usize
    }

    /// The paper's `ComputeShortestPath`; returns the number of expansions.
    fn compute_shortest_path(&mut self) -> Result<u64, PlanError> {
        let ctx = self.key_ctx();
        let start_i = self.start_index();
        let goal_i = self.goal_index();
        let max = self.budget.max_expansions();
        // Stale entries beyond the frontiers of earlier searches are only dropped when a search
        // reaches them; compact when they outnumber what the last compaction kept (amortised
        // O(1) per push).
        if self.queue.len() > 2 * self.compacted_len + (self.nodes.len() / 4).max(1 << 16) {
            let nodes = &self.nodes[..];
            self.queue.compact(|e| live(nodes, e));
            self.compacted_len = self.queue.len();
        }
        if self.queue.len() == 0 {
            self.keys_may_lag = false;
        }
        let keys_may_lag = self.keys_may_lag;
        let Self {
            topo, nodes, queue, ..
        } = self;
        // Locals, so that the hot loop keeps them in registers.
        let topo: Topology = *topo;
        let nodes: &mut [Node] = nodes;
        let w = topo.width;
        let (axis, diag) = (topo.step[0], topo.step[4]);
        let mut expanded = 0u64;
        while let Some(top) = queue.pop(|e| live(nodes, e)) {
            if nodes[start_i].tag & STALE != 0 {
                // The termination test needs the start's exact rhs.
                let sxy = topo.coords(start_i);
                refresh_stale(nodes, queue, &ctx, &topo, start_i, sxy);
                if !live(nodes, &top) {
                    continue; // `top` was the start's entry, replaced
                }
            }
            let s = &nodes[start_i];
            // `top.key() >= start_key` needs k1 ≥ the start's k1 first: one float comparison
            // settles almost every iteration.
            if top.k1() >= fmin(s.g, s.rhs) + ctx.km
                && s.g == s.rhs
                && top.key() >= ctx.start_key(s.g, s.rhs)
            {
                queue.unpop(top);
                return Ok(expanded);
            }
            let u = top.idx as usize;
            if nodes[u].tag & STALE != 0 {
                // Its deferred rhs first: consistent now (dropped), or requeued with a larger
                // key, or (the same min(g, rhs)) expanded with this entry below.
                refresh_stale(nodes, queue, &ctx, &topo, u, topo.coords(u));
                if !live(nodes, &top) {
                    continue;
                }
            }
            if let Some(next) = queue.peek_hint() {
                // The search is bound by memory latency: fetch the next cell's 3 × 3 block
                // while this one is expanded.
                let v = next.idx as usize;
                prefetch(&nodes[v]);
                if v > w && v + w + 1 < nodes.len() {
                    prefetch(&nodes[v - w - 1]);
                    prefetch(&nodes[v - w + 1]);
                    prefetch(&nodes[v + w - 1]);
                    prefetch(&nodes[v + w + 1]);
                }
            }
            let (x, y) = topo.coords(u);
            let Node {
                g: gu,
                rhs: ru,
                cost,
                ..
            } = nodes[u];
            if keys_may_lag {
                let k_new = ctx.key(gu, ru, x, y);
                if top.key() < k_new {
                    // Key grew since it was queued (the start moved): requeue, not an
                    // expansion. (A live entry's key differs from the current one only then:
                    // its min(g, rhs) is the cell's, see `update_vertex`.)
                    queue.push(Entry::new(k_new, u, top.tag));
                    continue;
                }
            }
            if expanded >= max {
                queue.unpop(top);
                return Err(PlanError::BudgetExhausted { expanded });
            }
            expanded += 1;
            let cu = cost as f64;
            let interior = topo.interior(x, y);
            if gu > ru {
                // Overconsistent: settle g and relax the predecessors. Every edge into u costs
                // c(u) times the step, so a predecessor's candidate is one of two values. The
                // goal (rhs 0) never takes a candidate: they are all positive.
                let n = &mut nodes[u];
                n.g = ru;
                n.tag &= !QUEUED;
                if cu == f64::INFINITY {
                    continue; // no finite edge enters u
                }
                let (a, dg) = (cu * axis + ru, cu * diag + ru);
                let mut better = 0u32;
                if interior {
                    // Compare all eight first (no branches), then visit the improved ones.
                    let up = &nodes[u + w - 1..u + w + 2];
                    let mid = &nodes[u - 1..u + 2];
                    let dn = &nodes[u - w - 1..u - w + 2];
                    better |= (a < mid[2].rhs) as u32;
                    better |= ((a < mid[0].rhs) as u32) << 1;
                    better |= ((a < up[1].rhs) as u32) << 2;
                    better |= ((a < dn[1].rhs) as u32) << 3;
                    better |= ((dg < up[2].rhs) as u32) << 4;
                    better |= ((dg < dn[2].rhs) as u32) << 5;
                    better |= ((dg < up[0].rhs) as u32) << 6;
                    better |= ((dg < dn[0].rhs) as u32) << 7;
                } else {
                    for d in 0..8 {
                        if let Some(j) = topo.neighbour(u, x, y, d, false) {
                            let cand = if d < 4 { a } else { dg };
                            better |= ((cand < nodes[j].rhs) as u32) << d;
                        }
                    }
                }
                while better != 0 {
                    let d = better.trailing_zeros() as usize;
                    better &= better - 1;
                    let j = topo.offset(u, d);
                    debug_assert_ne!(j, goal_i);
                    let n = &mut nodes[j];
                    let old_min = fmin(n.g, n.rhs);
                    n.rhs = if d < 4 { a } else { dg };
                    // Below a stale cell's bound, the new edge is its best: rhs exact again.
                    n.tag &= !STALE;
                    if n.g == f64::INFINITY {
                        // Not reached yet (all of a first search): min(g, rhs) is the new,
                        // smaller rhs, so `update_vertex` would push; skip its tests.
                        push_vertex(n, queue, &ctx, j, shifted(x, y, d));
                    } else {
                        update_vertex(nodes, queue, &ctx, j, shifted(x, y, d), old_min);
                    }
                }
            } else {
                // Underconsistent: raise g to +inf and repair whoever relied on the old value.
                nodes[u].g = f64::INFINITY;
                update_vertex(nodes, queue, &ctx, u, (x, y), fmin(gu, ru));
                if cu == f64::INFINITY {
                    continue; // nobody's rhs came through u
                }
                for d in 0..8 {
                    let Some(j) = topo.neighbour(u, x, y, d, interior) else {
                        continue;
                    };
                    let n = &mut nodes[j];
                    if j == goal_i || n.tag & STALE != 0 || n.rhs != cu * topo.step[d] + gu {
                        continue;
                    }
                    // j's rhs came through u: defer its recomputation (see `STALE`). Its
                    // entry, if queued, is keyed by the bound already; else queue it.
                    n.tag |= STALE;
                    if n.tag & QUEUED == 0 {
                        push_vertex(n, queue, &ctx, j, shifted(x, y, d));
                    }
                }
            }
        }
        Ok(expanded)
    }

    /// Greedy descent of `c + g` from the start (see [`compute_path`](Self::compute_path)).
    fn extract_path(&self, start_i: usize) -> Result<Path, PlanError> {
        let topo = &self.topo;
        let nodes = &self.nodes[..];
        let goal_i = self.goal_index();
        let (sx, sy) = (self.start.x as f64, self.start.y as f64);
        let (gx, gy) = (self.goal.x as f64, self.goal.y as f64);
        let tie_of = |jx: usize, jy: usize| {
            let (fx, fy) = (jx as f64, jy as f64);
            (fx - gx).hypot(fy - gy) + (fx - sx).hypot(fy - sy)
        };
        let mut cells = vec![self.start];
        let mut total = 0.0;
        let mut cur = start_i;
        while cur != goal_i {
            let (x, y) = topo.coords(cur);
            let here = CellIndex::new(x as i32, y as i32);
            if cells.len() > nodes.len() {
                return Err(PlanError::ExtractionFailed { at: here });
            }
            let interior = topo.interior(x, y);
            let mut best: Option<Candidate> = None;
            for d in 0..8 {
                let Some(j) = topo.neighbour(cur, x, y, d, interior) else {
                    continue;
                };
                let c = nodes[j].cost as f64 * topo.step[d];
                let val = c + nodes[j].g;
                if !val.is_finite() {
                    continue;
                }
                let (jx, jy) = shifted(x, y, d);
                let mut tie = f64::NAN;
                let better = match &mut best {
                    None => true,
                    Some(b) => {
                        if (val - b.value).abs() <= 1e-9 * val.max(b.value) {
                            if b.tie.is_nan() {
                                let (bx, by) = (b.cell.x as usize, b.cell.y as usize);
                                b.tie = tie_of(bx, by);
                            }
                            tie = tie_of(jx, jy);
                            tie < b.tie
                        } else {
                            val < b.value
                        }
                    }
                };
                if better {
                    best = Some(Candidate {
                        value: val,
                        tie,
                        index: j,
                        edge: c,
                        cell: CellIndex::new(jx as i32, jy as i32),
                    });
                }
            }
            let Some(next) = best else {
                return Err(PlanError::ExtractionFailed { at: here });
            };
            total += next.edge;
            cells.push(next.cell);
            cur = next.index;
        }
        debug_assert!(
            (total - nodes[start_i].g).abs() <= 1e-6 * total.max(1.0),
            "extracted cost {total} differs from g(start) {}",
            nodes[start_i].g
        );
        Ok(Path { cells, cost: total })
    }
}
