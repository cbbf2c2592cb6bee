//! D* Lite (Koenig & Likhachev 2002, the optimised version with `km`) on the 8-connected grid.
//!
//! The search runs from the goal towards the start, so `g(s)` is the cost from `s` to the goal
//! and the robot may move (only `km` and the heuristic's origin change) without invalidating the
//! tree. Edge costs are the destination cell's cost times the step length ([`CostGrid::edge_cost`]);
//! the heuristic is the octile distance times `min_cost`, admissible and consistent because every
//! finite cost is `≥ min_cost` (enforced on every write).
//!
//! Data layout, chosen for the 1000 × 1000 replanning budget: one flat `Vec<Node>` (g, rhs and
//! the queue bookkeeping of a cell share a cache line), and an open list with lazy deletion
//! ([`OpenList`], a bucket queue): a node carries a version, an entry is live only while its
//! version matches and the node is marked queued, so "update key" and "remove" are O(1) and
//! stale entries are dropped when they surface. g and rhs are `f64` (costs stay `f32`), so
//! path costs agree with a Dijkstra oracle to rounding after any number of repairs.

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

/// Per-cell search state.
#[derive(Debug, Clone, Copy)]
struct Node {
    /// Cost-to-goal estimate.
    g: f64,
    /// One-step lookahead `min_s' c(s, s') + g(s')` (0 at the goal).
    rhs: f64,
    /// Bumped on every push, so older heap entries of this node are recognised as stale.
    version: u32,
    /// In the open list (with the entry of the current `version`).
    queued: bool,
    /// Scratch mark for [`DStarLite::update_cells`] (collects each affected cell once).
    dirty: bool,
}

const FRESH: Node = Node {
    g: f64::INFINITY,
    rhs: f64::INFINITY,
    version: 0,
    queued: false,
    dirty: false,
};

/// What a key needs besides the node: the heuristic's origin and scale, and `km`.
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
    fn key(&self, n: &Node, x: usize, y: usize) -> Key {
        let m = n.g.min(n.rhs);
        Key::new(m + self.h(x, y) + self.km, m)
    }

    /// The start's key (`h(start, start) = 0`).
    #[inline(always)]
    fn start_key(&self, n: &Node) -> Key {
        let m = n.g.min(n.rhs);
        Key::new(m + self.km, m)
    }
}

/// Octile distance in cells: `max + (√2 − 1)·min` of the absolute offsets (branch-free).
#[inline(always)]
fn octile(dx: i64, dy: i64) -> f64 {
    let (a, b) = ((dx as f64).abs(), (dy as f64).abs());
    a.max(b) + (std::f64::consts::SQRT_2 - 1.0) * a.min(b)
}

/// Marks a node's new state in the open list: (re)queued with a fresh entry when inconsistent,
/// lazily removed when consistent (the paper's `UpdateVertex`).
#[inline(always)]
fn update_vertex(n: &mut Node, queue: &mut OpenList, ctx: &KeyCtx, i: usize, x: usize, y: usize) {
    if n.g != n.rhs {
        n.version = n.version.wrapping_add(1);
        n.queued = true;
        queue.push(Entry::new(ctx.key(n, x, y), i, n.version));
    } else {
        n.queued = false;
    }
}

/// `min over successors s' of c(s, s') + g(s')` for the cell `i` at `(x, y)`.
#[inline(always)]
fn min_successor(
    topo: &Topology,
    costs: &[f32],
    nodes: &[Node],
    i: usize,
    x: usize,
    y: usize,
) -> f64 {
    let interior = topo.interior(x, y);
    let mut best = f64::INFINITY;
    for d in 0..8 {
        if let Some(j) = topo.neighbour(i, x, y, d, interior) {
            let v = costs[j] as f64 * topo.step[d] + nodes[j].g;
            best = best.min(v);
        }
    }
    best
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
    /// `|n − goal| + |start − n|` (Euclidean, cells), the tie-break.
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
/// search tree the changes affect. `Clone` copies the whole search state (a snapshot).
#[derive(Clone)]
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
    budget: SearchBudget,
    h_scale: f64,
    /// Validated changes of the batch being applied (kept to reuse its allocation).
    pending: Vec<(u32, f32)>,
    /// Cells whose `rhs` a batch of changes may alter.
    dirty: Vec<u32>,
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
        let mut planner = Self {
            topo: grid.topology(),
            nodes: vec![FRESH; grid.costs().len()],
            grid,
            start,
            goal,
            last_start: start,
            km: 0.0,
            queue: OpenList::new(min_edge),
            budget,
            h_scale,
            pending: Vec::new(),
            dirty: Vec::new(),
            last_expansions: 0,
        };
        let ctx = planner.key_ctx();
        let n = &mut planner.nodes[goal_i];
        n.rhs = 0.0;
        update_vertex(
            n,
            &mut planner.queue,
            &ctx,
            goal_i,
            goal.x as usize,
            goal.y as usize,
        );
        Ok(planner)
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
    pub fn update_cells(
        &mut self,
        changes: impl IntoIterator<Item = (CellIndex, f32)>,
    ) -> Result<usize, CellCostError> {
        let min_cost = self.grid.min_cost();
        self.pending.clear();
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
            dirty,
            ..
        } = self;
        let topo: &Topology = topo;
        dirty.clear();
        let mut changed = 0;
        {
            let costs = grid.costs_mut();
            for &(i, cost) in pending.iter() {
                let i = i as usize;
                // `==` so that +inf → +inf is a no-op; NaN never gets here.
                if costs[i] == cost {
                    continue;
                }
                costs[i] = cost;
                changed += 1;
                // The edges into `i` changed, so the rhs of every neighbour may have.
                let (x, y) = topo.coords(i);
                let interior = topo.interior(x, y);
                for d in 0..8 {
                    if let Some(j) = topo.neighbour(i, x, y, d, interior) {
                        let n = &mut nodes[j];
                        if !n.dirty {
                            n.dirty = true;
                            dirty.push(j as u32);
                        }
                    }
                }
            }
        }
        let costs = grid.costs();
        for &j in dirty.iter() {
            let j = j as usize;
            let (x, y) = topo.coords(j);
            let rhs = if j == goal_i {
                0.0
            } else {
                min_successor(topo, costs, nodes, j, x, y)
            };
            let n = &mut nodes[j];
            n.dirty = false;
            if n.rhs != rhs {
                n.rhs = rhs;
                update_vertex(n, queue, &ctx, j, x, y);
            }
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
        let Self {
            grid,
            topo,
            nodes,
            queue,
            ..
        } = self;
        let costs = grid.costs();
        let topo: &Topology = topo;
        queue.rebase();
        let mut expanded = 0u64;
        while let Some(top) = queue.pop() {
            let u = top.idx as usize;
            let nu = nodes[u];
            if !(nu.queued && nu.version == top.version) {
                continue; // stale entry
            }
            let s = &nodes[start_i];
            if top.key() >= ctx.start_key(s) && s.rhs == s.g {
                queue.push(top);
                return Ok(expanded);
            }
            let (x, y) = topo.coords(u);
            let k_new = ctx.key(&nu, x, y);
            if top.key() < k_new {
                // Key grew since it was queued (the start moved): requeue, not an expansion.
                queue.push(Entry::new(k_new, u, nu.version));
                continue;
            }
            if expanded >= max {
                queue.push(top);
                return Err(PlanError::BudgetExhausted { expanded });
            }
            expanded += 1;
            let cu = costs[u] as f64;
            let interior = topo.interior(x, y);
            if nu.g > nu.rhs {
                // Overconsistent: settle g and relax the predecessors.
                let n = &mut nodes[u];
                n.g = n.rhs;
                n.queued = false;
                let gu = n.g;
                if cu == f64::INFINITY {
                    continue; // no finite edge enters u
                }
                for d in 0..8 {
                    let Some(j) = topo.neighbour(u, x, y, d, interior) else {
                        continue;
                    };
                    let cand = cu * topo.step[d] + gu;
                    let n = &mut nodes[j];
                    if cand < n.rhs && j != goal_i {
                        n.rhs = cand;
                        let (jx, jy) = shifted(x, y, d);
                        update_vertex(n, queue, &ctx, j, jx, jy);
                    }
                }
            } else {
                // Underconsistent: raise g to +inf and repair whoever relied on the old value.
                let g_old = nu.g;
                let n = &mut nodes[u];
                n.g = f64::INFINITY;
                update_vertex(n, queue, &ctx, u, x, y);
                if cu == f64::INFINITY {
                    continue; // nobody's rhs came through u
                }
                for d in 0..8 {
                    let Some(j) = topo.neighbour(u, x, y, d, interior) else {
                        continue;
                    };
                    if j == goal_i || nodes[j].rhs != cu * topo.step[d] + g_old {
                        continue;
                    }
                    let (jx, jy) = shifted(x, y, d);
                    let rhs = min_successor(topo, costs, nodes, j, jx, jy);
                    let n = &mut nodes[j];
                    n.rhs = rhs;
                    update_vertex(n, queue, &ctx, j, jx, jy);
                }
            }
        }
        Ok(expanded)
    }

    /// Greedy descent of `c + g` from the start (see [`compute_path`](Self::compute_path)).
    fn extract_path(&self, start_i: usize) -> Result<Path, PlanError> {
        let topo = &self.topo;
        let costs = self.grid.costs();
        let goal_i = self.goal_index();
        let (sx, sy) = (self.start.x as f64, self.start.y as f64);
        let (gx, gy) = (self.goal.x as f64, self.goal.y as f64);
        let mut cells = vec![self.start];
        let mut total = 0.0;
        let mut cur = start_i;
        while cur != goal_i {
            let (x, y) = topo.coords(cur);
            let here = CellIndex::new(x as i32, y as i32);
            if cells.len() > costs.len() {
                return Err(PlanError::ExtractionFailed { at: here });
            }
            let interior = topo.interior(x, y);
            let mut best: Option<Candidate> = None;
            for d in 0..8 {
                let Some(j) = topo.neighbour(cur, x, y, d, interior) else {
                    continue;
                };
                let c = costs[j] as f64 * topo.step[d];
                let val = c + self.nodes[j].g;
                if !val.is_finite() {
                    continue;
                }
                let (jx, jy) = shifted(x, y, d);
                let (fx, fy) = (jx as f64, jy as f64);
                let tie = (fx - gx).hypot(fy - gy) + (fx - sx).hypot(fy - sy);
                let better = match &best {
                    None => true,
                    Some(b) => {
                        if (val - b.value).abs() <= 1e-9 * val.max(b.value) {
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
            (total - self.nodes[start_i].g).abs() <= 1e-6 * total.max(1.0),
            "extracted cost {total} differs from g(start) {}",
            self.nodes[start_i].g
        );
        Ok(Path { cells, cost: total })
    }
}
