//! D* Lite against the Dijkstra oracle: equal path costs on random maps, from the first plan
//! through incremental cost updates, start moves along the previous path, arbitrary start
//! jumps, and budget-limited resumed searches. Every returned path is checked to be a connected
//! 8-neighbour chain from the start to the goal whose summed edge cost equals `Path::cost`.

use fitam_sim::core::CellIndex;
use fitam_sim::planner::{
    CostGrid, DStarLite, Path, PlanError, SearchBudget, dijkstra, path_exists,
};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const MIN_COST: f32 = 0.2;
const INF: f32 = f32::INFINITY;
/// Relative tolerance of the cost comparison (both sides sum f64 edge costs, in other orders).
const REL_TOL: f64 = 1e-5;
/// The reference's land-cover costs (s/m): many exact ties between equal-cost paths.
const CLASS_COSTS: [f32; 7] = [0.2, 0.333, 0.5, 1.0, 2.0, 4.0, 10.0];

fn random_cost(rng: &mut ChaCha8Rng, style: u32) -> f32 {
    match style {
        0 => rng.random_range(MIN_COST..=10.0),
        1 => CLASS_COSTS[rng.random_range(0..CLASS_COSTS.len())],
        _ => {
            if rng.random_bool(0.8) {
                1.0
            } else {
                rng.random_range(MIN_COST..=4.0)
            }
        }
    }
}

/// A random map: independent cells of one cost style, scattered obstacles, and a few
/// obstacle walls (with gaps, sometimes closed) so that detours and disconnections occur.
fn random_map(rng: &mut ChaCha8Rng) -> (CostGrid, u32) {
    let w = rng.random_range(16..=64usize);
    let h = rng.random_range(16..=64usize);
    let style = rng.random_range(0..3u32);
    let p_obstacle = rng.random_range(0.0..0.3);
    let mut costs: Vec<f32> = (0..w * h)
        .map(|_| {
            if rng.random_bool(p_obstacle) {
                INF
            } else {
                random_cost(rng, style)
            }
        })
        .collect();
    for _ in 0..rng.random_range(0..4) {
        let vertical = rng.random_bool(0.5);
        let (len, across) = if vertical { (h, w) } else { (w, h) };
        let at = rng.random_range(0..across);
        let gap = rng.random_range(0..len);
        let gap_len = rng.random_range(0..4);
        for k in 0..len {
            if k >= gap && k < gap + gap_len {
                continue;
            }
            let i = if vertical { k * w + at } else { at * w + k };
            costs[i] = INF;
        }
    }
    let resolution = [1.0, 0.5, 2.0][rng.random_range(0..3)];
    let grid = CostGrid::new(w, h, resolution, MIN_COST, costs).expect("valid random map");
    (grid, style)
}

fn random_cell(rng: &mut ChaCha8Rng, grid: &CostGrid) -> CellIndex {
    CellIndex::new(
        rng.random_range(0..grid.width() as i32),
        rng.random_range(0..grid.height() as i32),
    )
}

/// Connected chain from `start` to `goal` through enterable cells, `cost` = summed edge cost
/// (computed here independently of the library's own `path_cost`).
fn check_path(grid: &CostGrid, p: &Path, start: CellIndex, goal: CellIndex, ctx: &str) {
    assert_eq!(
        p.cells.first(),
        Some(&start),
        "{ctx}: path does not start at the start"
    );
    assert_eq!(
        p.cells.last(),
        Some(&goal),
        "{ctx}: path does not end at the goal"
    );
    let mut sum = 0.0f64;
    for w in p.cells.windows(2) {
        let (dx, dy) = ((w[1].x - w[0].x).abs(), (w[1].y - w[0].y).abs());
        assert!(
            dx <= 1 && dy <= 1 && dx + dy > 0,
            "{ctx}: step {:?} → {:?} is not between 8-neighbours",
            w[0],
            w[1]
        );
        let cost = grid
            .cost(w[1])
            .unwrap_or_else(|| panic!("{ctx}: path leaves the grid at {:?}", w[1]));
        assert!(cost.is_finite(), "{ctx}: path enters impassable {:?}", w[1]);
        let step = if dx + dy == 2 {
            std::f64::consts::SQRT_2
        } else {
            1.0
        };
        sum += cost as f64 * (grid.resolution() as f64 * step);
    }
    assert!(
        (sum - p.cost).abs() <= 1e-9 * sum.max(1.0),
        "{ctx}: summed edge cost {sum} != Path::cost {}",
        p.cost
    );
}

/// Runs `compute_path`, resuming after `BudgetExhausted` (a budget-limited planner must reach
/// the same answer in several calls).
fn plan(d: &mut DStarLite) -> Result<Path, PlanError> {
    for _ in 0..1_000_000 {
        match d.compute_path() {
            Err(PlanError::BudgetExhausted { expanded }) => {
                assert_eq!(expanded, d.budget().max_expansions());
            }
            other => return other,
        }
    }
    panic!("budget-limited search never finished");
}

/// Compares the planner's answer with Dijkstra's on `grid` (the oracle's copy of the map).
/// Returns the planner's path, if any.
fn compare(d: &mut DStarLite, grid: &CostGrid, ctx: &str) -> Option<Path> {
    let (start, goal) = (d.start(), d.goal());
    let got = plan(d);
    let want = dijkstra(grid, start, goal);
    assert_eq!(
        path_exists(grid, start, goal),
        want.is_some(),
        "{ctx}: path_exists disagrees with Dijkstra"
    );
    match (got, want) {
        (Ok(p), Some(o)) => {
            assert!(
                (p.cost - o.cost).abs() <= REL_TOL * o.cost.max(1e-9),
                "{ctx}: D* Lite cost {} != Dijkstra {} ({start:?} → {goal:?})",
                p.cost,
                o.cost
            );
            check_path(grid, &p, start, goal, ctx);
            check_path(grid, &o, start, goal, &format!("{ctx} (oracle)"));
            Some(p)
        }
        (Err(PlanError::NoPath { .. }), None) => None,
        (Err(PlanError::GoalImpassable { cell }), None) => {
            assert_eq!(cell, goal);
            assert_eq!(grid.cost(goal), Some(INF), "{ctx}");
            None
        }
        (got, want) => panic!(
            "{ctx}: D* Lite {got:?} vs Dijkstra {:?} ({start:?} → {goal:?})",
            want.map(|p| p.cost)
        ),
    }
}

/// One batch of cost changes: random cells made impassable, cheaper, re-drawn, re-opened or
/// left equal, plus (often) a few cells of the current path, which force a real repair.
fn random_changes(
    rng: &mut ChaCha8Rng,
    grid: &CostGrid,
    style: u32,
    path: Option<&Path>,
) -> Vec<(CellIndex, f32)> {
    let n = grid.width() * grid.height();
    let count = rng.random_range(1..=(n / 8).max(1));
    let mut cells: Vec<CellIndex> = (0..count).map(|_| random_cell(rng, grid)).collect();
    if let Some(p) = path.filter(|_| rng.random_bool(0.7)) {
        for _ in 0..rng.random_range(1..=3) {
            cells.push(p.cells[rng.random_range(0..p.cells.len())]);
        }
    }
    cells
        .into_iter()
        .map(|cell| {
            let old = grid.cost(cell).expect("in grid");
            let new = match rng.random_range(0..100) {
                0..30 => INF,
                30..55 if old.is_finite() => (old * rng.random_range(0.1..1.0)).max(MIN_COST),
                30..55 => random_cost(rng, style),
                55..65 => old,
                _ => random_cost(rng, style),
            };
            (cell, new)
        })
        .collect()
}

#[test]
fn planner_dstar_lite_matches_dijkstra_on_random_maps_and_replans() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x00F1_7A3D);
    let maps = 240;
    let mut compared = 0;
    let mut with_path = 0;
    for m in 0..maps {
        let (mut grid, style) = random_map(&mut rng);
        let goal = loop {
            let g = random_cell(&mut rng, &grid);
            if grid.cost(g).is_some_and(f32::is_finite) || rng.random_bool(0.05) {
                break g;
            }
        };
        let start = random_cell(&mut rng, &grid);
        let budget = if m % 5 == 4 {
            SearchBudget::new(rng.random_range(1..200))
        } else {
            SearchBudget::UNLIMITED
        };
        let mut d = DStarLite::new(grid.clone(), start, goal, budget).expect("in-grid endpoints");
        let mut path = compare(&mut d, &grid, &format!("map {m} first plan"));
        compared += 1;
        with_path += path.is_some() as usize;

        for round in 0..6 {
            let ctx = format!("map {m} round {round}");
            let changes = random_changes(&mut rng, &grid, style, path.as_ref());
            let mut expect_changed = 0;
            for &(cell, cost) in &changes {
                let old = grid.set_cost(cell, cost).expect("valid change");
                expect_changed += (old != cost) as usize;
            }
            assert_eq!(
                d.update_cells(changes.iter().copied()),
                Ok(expect_changed),
                "{ctx}: changed-cell count"
            );
            assert_eq!(
                d.grid(),
                &grid,
                "{ctx}: planner map diverged from the oracle's"
            );

            // Move along the previous path (the robot's motion), or sometimes jump anywhere.
            let next = match &path {
                Some(p) if rng.random_bool(0.85) => p.cells[rng.random_range(0..p.cells.len())],
                _ if rng.random_bool(0.5) => random_cell(&mut rng, &grid),
                _ => d.start(),
            };
            d.move_start(next).expect("in grid");
            path = compare(&mut d, &grid, &ctx);
            compared += 1;
            with_path += path.is_some() as usize;
        }
    }
    // The generator must exercise both outcomes substantially.
    assert!(compared >= 7 * maps);
    assert!(
        with_path * 2 > compared,
        "only {with_path}/{compared} plans had a path"
    );
    assert!(
        compared - with_path > 20,
        "only {} plans had no path",
        compared - with_path
    );
}

/// Several move/update cycles before a single search: `km` must absorb every move.
#[test]
fn planner_dstar_lite_matches_dijkstra_after_batched_moves() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for m in 0..60 {
        let (mut grid, style) = random_map(&mut rng);
        let goal = random_cell(&mut rng, &grid);
        let start = random_cell(&mut rng, &grid);
        let mut d = DStarLite::new(grid.clone(), start, goal, SearchBudget::UNLIMITED).unwrap();
        let mut path = compare(&mut d, &grid, &format!("batched map {m}"));
        for round in 0..3 {
            for _ in 0..3 {
                let changes = random_changes(&mut rng, &grid, style, path.as_ref());
                for &(cell, cost) in &changes {
                    grid.set_cost(cell, cost).unwrap();
                }
                d.update_cells(changes).unwrap();
                d.move_start(random_cell(&mut rng, &grid)).unwrap();
            }
            path = compare(&mut d, &grid, &format!("batched map {m} round {round}"));
        }
    }
}

fn small_map() -> impl Strategy<Value = (usize, usize, Vec<f32>)> {
    (2usize..9, 2usize..9).prop_flat_map(|(w, h)| {
        let cost = prop_oneof![1 => Just(INF), 3 => MIN_COST..10.0f32, 1 => Just(1.0f32)];
        (Just(w), Just(h), proptest::collection::vec(cost, w * h))
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Tiny maps, shrinkable counterexamples: first plan and one replan after a batch of
    /// changes and a start move.
    #[test]
    fn planner_dstar_lite_matches_dijkstra_small_maps(
        (w, h, costs) in small_map(),
        s in any::<(u8, u8)>(),
        t in any::<(u8, u8)>(),
        changes in proptest::collection::vec(
            (any::<(u8, u8)>(), prop_oneof![Just(INF), MIN_COST..10.0f32]), 0..12),
        moved in any::<(u8, u8)>(),
    ) {
        let cell = |(x, y): (u8, u8)| CellIndex::new(x as i32 % w as i32, y as i32 % h as i32);
        let mut grid = CostGrid::new(w, h, 1.0, MIN_COST, costs).unwrap();
        let mut d = DStarLite::new(grid.clone(), cell(s), cell(t), SearchBudget::UNLIMITED)
            .unwrap();
        compare(&mut d, &grid, "small first plan");
        let changes: Vec<_> = changes.into_iter().map(|(c, v)| (cell(c), v)).collect();
        for &(c, v) in &changes {
            grid.set_cost(c, v).unwrap();
        }
        d.update_cells(changes).unwrap();
        d.move_start(cell(moved)).unwrap();
        compare(&mut d, &grid, "small replan");
    }
}
