//! Plain reference searches with the planner's edge model: the oracle D* Lite is tested against,
//! and the ground-truth trial cost of the evaluation.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use fitam_core::CellIndex;

use super::Path;
use super::grid::CostGrid;

/// Shortest path from `start` to `goal` by Dijkstra's algorithm with the same edges as
/// [`DStarLite`](super::DStarLite) (destination cost × step length, 8-connected, corner cutting
/// allowed). None when either cell is outside the grid or the goal cannot be reached.
///
/// Deliberately simple (no heuristic, no incremental state), so that it is an independent check.
pub fn dijkstra(grid: &CostGrid, start: CellIndex, goal: CellIndex) -> Option<Path> {
    let s = grid.index(start)?;
    let t = grid.index(goal)?;
    let n = grid.costs().len();
    let w = grid.width();
    let step = grid.step_lengths();
    let costs = grid.costs();
    let mut dist = vec![f64::INFINITY; n];
    let mut parent = vec![u32::MAX; n];
    let mut heap = BinaryHeap::new();
    dist[s] = 0.0;
    // Distances are non-negative, so their bit patterns order like their values.
    heap.push(Reverse((0.0f64.to_bits(), s as u32)));
    while let Some(Reverse((bits, u))) = heap.pop() {
        let u = u as usize;
        let du = f64::from_bits(bits);
        if du > dist[u] {
            continue;
        }
        if u == t {
            break;
        }
        grid.for_each_neighbour(u, u % w, u / w, |v, d| {
            let c = costs[v] as f64 * step[d];
            let nd = du + c;
            if nd < dist[v] {
                dist[v] = nd;
                parent[v] = u as u32;
                heap.push(Reverse((nd.to_bits(), v as u32)));
            }
        });
    }
    if dist[t] == f64::INFINITY {
        return None;
    }
    let mut cells = vec![goal];
    let mut cur = t;
    while cur != s {
        cur = parent[cur] as usize;
        cells.push(grid.cell(cur));
    }
    cells.reverse();
    Some(Path {
        cells,
        cost: dist[t],
    })
}

/// True when some path leads from `start` to `goal` through cells the robot may enter (finite
/// cost; the start's own cost does not matter). A breadth-first flood, no costs involved: for
/// validating start/goal requests before planning. False when either cell is outside the grid.
pub fn path_exists(grid: &CostGrid, start: CellIndex, goal: CellIndex) -> bool {
    let (Some(s), Some(t)) = (grid.index(start), grid.index(goal)) else {
        return false;
    };
    if s == t {
        return true;
    }
    let costs = grid.costs();
    let w = grid.width();
    let mut seen = vec![false; costs.len()];
    let mut stack = vec![s];
    seen[s] = true;
    while let Some(u) = stack.pop() {
        let mut found = false;
        grid.for_each_neighbour(u, u % w, u / w, |v, _| {
            if !seen[v] && costs[v].is_finite() {
                seen[v] = true;
                found |= v == t;
                stack.push(v);
            }
        });
        if found {
            return true;
        }
    }
    false
}
