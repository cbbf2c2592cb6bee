//! The global planner: D* Lite on the 8-connected costmap, and a Dijkstra oracle.
//!
//! Edge model (the reference's `dstar-lite` port, `fitam-reference-code.md` §8): moving from a
//! cell to one of its 8 neighbours costs the **destination** cell's cost (s/m) times the step
//! length (resolution, × √2 diagonally); `+inf` cells cannot be entered; corner cutting is
//! allowed; out-of-grid neighbours do not exist. Path costs are therefore in seconds, and equal
//! the reference's trial-cost accounting ([`CostGrid::path_cost`]).
//!
//! The replanning loop hands [`DStarLite::update_cells`] exactly the cells whose cost changed
//! (tracked where they changed), instead of the reference's full-map diff per iteration.

mod dijkstra;
mod dstar;
mod grid;
mod open_list;

pub use dijkstra::{dijkstra, path_exists};
pub use dstar::{DStarLite, PlanError, ResetError, SearchBudget};
pub(crate) use grid::DIRS;
pub use grid::{CellCostError, CostGrid, CostGridError};

use fitam_core::CellIndex;

/// A path from a start to a goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    /// Cells from the start to the goal, both included; consecutive cells are 8-neighbours.
    pub cells: Vec<CellIndex>,
    /// Summed edge cost in seconds (see the module docs); 0 when start = goal.
    pub cost: f64,
}

/// Length in metres of the step from `from` to its 8-neighbour `to` at `resolution` metres per
/// cell: the edge model's step (× √2 diagonally), in the `f32` arithmetic with which the trial
/// and the explorer account the distance driven and its cost.
#[inline]
pub fn step_length_m(from: CellIndex, to: CellIndex, resolution: f32) -> f32 {
    let diagonal = to.x != from.x && to.y != from.y;
    (if diagonal {
        std::f32::consts::SQRT_2
    } else {
        1.0
    }) * resolution
}

#[cfg(test)]
mod tests;
