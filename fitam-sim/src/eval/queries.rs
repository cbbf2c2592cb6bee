//! Start–goal queries (reference `sample_start_goal_pairs`, §7.3).

use fitam_core::CellIndex;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::trial::Query;
use crate::planner::{CostGrid, dijkstra, path_exists};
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

/// A query with the cost of the optimal path on the true map (seconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlannedQuery {
    /// The pair.
    pub query: Query,
    /// Optimal cost on the fully known map (Dijkstra), seconds.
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
        if d < cfg.min_distance_m || !path_exists(&truth, start, goal) {
            continue;
        }
        let optimal = dijkstra(&truth, start, goal)
            .map(|p| p.cost)
            .unwrap_or(f64::INFINITY);
        out.push(PlannedQuery {
            query: Query { start, goal },
            optimal_cost_s: optimal,
        });
    }
    Ok(out)
}
