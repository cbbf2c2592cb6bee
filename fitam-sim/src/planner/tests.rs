//! Hand-checked planner cases. The randomised D* Lite vs Dijkstra comparison lives in the
//! workspace test `tests/planner_dstar_vs_dijkstra.rs`.

use super::*;

const INF: f32 = f32::INFINITY;
const R2: f64 = std::f64::consts::SQRT_2;

fn c(x: i32, y: i32) -> CellIndex {
    CellIndex::new(x, y)
}

/// A grid from rows written north-up (the first row is the northernmost, y = height − 1).
fn grid_from_rows(rows: &[&[f32]], resolution: f32) -> CostGrid {
    let height = rows.len();
    let width = rows[0].len();
    let costs = rows.iter().rev().flat_map(|r| r.iter().copied()).collect();
    CostGrid::new(width, height, resolution, 0.2, costs).unwrap()
}

fn plan(grid: &CostGrid, start: CellIndex, goal: CellIndex) -> Result<Path, PlanError> {
    DStarLite::new(grid.clone(), start, goal, SearchBudget::UNLIMITED)?.compute_path()
}

fn assert_close(a: f64, b: f64) {
    assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "{a} != {b}");
}

/// Connected, from start to goal, and `cost` is the summed edge cost.
fn assert_valid(grid: &CostGrid, p: &Path, start: CellIndex, goal: CellIndex) {
    assert_eq!(p.cells.first(), Some(&start));
    assert_eq!(p.cells.last(), Some(&goal));
    let sum = grid
        .path_cost(&p.cells)
        .expect("path steps between 8-neighbours");
    assert_close(sum, p.cost);
}

#[test]
fn planner_straight_line_cost_is_destination_costs() {
    let g = grid_from_rows(&[&[1.0, 2.0, 3.0, 4.0, 5.0]], 1.0);
    let p = plan(&g, c(0, 0), c(4, 0)).unwrap();
    assert_eq!(p.cells, (0..5).map(|x| c(x, 0)).collect::<Vec<_>>());
    assert_close(p.cost, 2.0 + 3.0 + 4.0 + 5.0);
    // Backwards the start's cost 5 is never paid, the goal's 1 is.
    let back = plan(&g, c(4, 0), c(0, 0)).unwrap();
    assert_close(back.cost, 4.0 + 3.0 + 2.0 + 1.0);
    assert_close(dijkstra(&g, c(0, 0), c(4, 0)).unwrap().cost, 14.0);
    assert_close(dijkstra(&g, c(4, 0), c(0, 0)).unwrap().cost, 10.0);
}

#[test]
fn planner_diagonal_steps_cost_sqrt2_times_resolution() {
    let g = CostGrid::filled(4, 4, 0.5, 0.2, 2.0).unwrap();
    let p = plan(&g, c(0, 0), c(3, 3)).unwrap();
    assert_eq!(p.cells, vec![c(0, 0), c(1, 1), c(2, 2), c(3, 3)]);
    assert_close(p.cost, 3.0 * 2.0 * 0.5 * R2);
    assert_valid(&g, &p, c(0, 0), c(3, 3));
}

#[test]
fn planner_wall_forces_detour() {
    let x = INF;
    let g = grid_from_rows(
        &[
            &[1.0, 1.0, 1.0, 1.0, 1.0],
            &[1.0, 1.0, x, 1.0, 1.0],
            &[1.0, 1.0, x, 1.0, 1.0],
            &[1.0, 1.0, x, 1.0, 1.0],
            &[1.0, 1.0, x, 1.0, 1.0],
        ],
        1.0,
    );
    let p = plan(&g, c(0, 0), c(4, 0)).unwrap();
    assert!(p.cells.contains(&c(2, 4)), "{:?}", p.cells);
    // (0,0)→(2,4) and (2,4)→(4,0): 2 diagonals + 2 straight each.
    assert_close(p.cost, 4.0 + 4.0 * R2);
    assert_valid(&g, &p, c(0, 0), c(4, 0));
    assert_close(dijkstra(&g, c(0, 0), c(4, 0)).unwrap().cost, p.cost);
}

#[test]
fn planner_corner_cutting_is_allowed() {
    let g = grid_from_rows(&[&[INF, 1.0], &[1.0, INF]], 1.0);
    let p = plan(&g, c(0, 0), c(1, 1)).unwrap();
    assert_eq!(p.cells, vec![c(0, 0), c(1, 1)]);
    assert_close(p.cost, R2);
}

#[test]
fn planner_no_path_then_opened_incrementally() {
    let x = INF;
    let g = grid_from_rows(
        &[
            &[1.0, 1.0, x, 1.0],
            &[1.0, 1.0, x, 1.0],
            &[1.0, 1.0, x, 1.0],
        ],
        1.0,
    );
    let mut d = DStarLite::new(g.clone(), c(0, 0), c(3, 0), SearchBudget::UNLIMITED).unwrap();
    assert_eq!(
        d.compute_path(),
        Err(PlanError::NoPath {
            start: c(0, 0),
            goal: c(3, 0)
        })
    );
    assert_eq!(dijkstra(&g, c(0, 0), c(3, 0)), None);
    assert!(!path_exists(&g, c(0, 0), c(3, 0)));
    assert!(path_exists(&g, c(0, 0), c(1, 2)));

    assert_eq!(d.update_cells([(c(2, 2), 3.0)]), Ok(1));
    let p = d.compute_path().unwrap();
    let mut g2 = g.clone();
    g2.set_cost(c(2, 2), 3.0).unwrap();
    assert!(path_exists(&g2, c(0, 0), c(3, 0)));
    assert_close(p.cost, dijkstra(&g2, c(0, 0), c(3, 0)).unwrap().cost);
    assert_valid(&g2, &p, c(0, 0), c(3, 0));
    // (0,0)→(0,1)→(1,2)→(2,2)→(3,1)→(3,0): entering the gap straight beats diagonally.
    assert_close(p.cost, 1.0 + R2 + 3.0 + R2 + 1.0);
}

#[test]
fn planner_budget_exhaustion_is_reported_and_resumable() {
    let g = CostGrid::filled(30, 30, 1.0, 0.2, 1.0).unwrap();
    let mut d = DStarLite::new(g.clone(), c(0, 0), c(29, 17), SearchBudget::new(10)).unwrap();
    assert_eq!(
        d.compute_path(),
        Err(PlanError::BudgetExhausted { expanded: 10 })
    );
    assert_eq!(d.last_expansions(), 10);
    // Resuming call by call finishes with the optimal path.
    let p = loop {
        match d.compute_path() {
            Ok(p) => break p,
            Err(PlanError::BudgetExhausted { expanded }) => assert_eq!(expanded, 10),
            Err(e) => panic!("{e}"),
        }
    };
    let want = dijkstra(&g, c(0, 0), c(29, 17)).unwrap().cost;
    assert_close(p.cost, want);
    assert_close(want, 12.0 + 17.0 * R2);
    // A consistent planner needs no expansions, even with a zero budget.
    d.set_budget(SearchBudget::new(0));
    assert_eq!(d.compute_path().unwrap().cost, p.cost);
    assert_eq!(d.last_expansions(), 0);
}

#[test]
fn planner_rejects_bad_inputs() {
    let g = CostGrid::filled(4, 3, 1.0, 0.5, 1.0).unwrap();
    let b = SearchBudget::UNLIMITED;
    assert_eq!(
        DStarLite::new(g.clone(), c(-1, 0), c(1, 1), b).err(),
        Some(PlanError::StartOutOfGrid { cell: c(-1, 0) })
    );
    assert_eq!(
        DStarLite::new(g.clone(), c(0, 0), c(4, 0), b).err(),
        Some(PlanError::GoalOutOfGrid { cell: c(4, 0) })
    );
    let mut d = DStarLite::new(g.clone(), c(0, 0), c(3, 2), b).unwrap();
    assert_eq!(
        d.move_start(c(0, 3)),
        Err(PlanError::StartOutOfGrid { cell: c(0, 3) })
    );
    assert_eq!(d.start(), c(0, 0));
    // Invalid entries reject the whole batch: the valid first entry is not applied either.
    for bad in [f32::NAN, -1.0, 0.0, 0.4, f32::NEG_INFINITY] {
        assert!(matches!(
            d.update_cells([(c(1, 1), 2.0), (c(2, 1), bad)]),
            Err(CellCostError::InvalidCost { cell, .. }) if cell == c(2, 1)
        ));
    }
    assert_eq!(
        d.update_cells([(c(1, 1), 2.0), (c(9, 9), 1.0)]),
        Err(CellCostError::OutOfGrid { cell: c(9, 9) })
    );
    assert_eq!(d.cost(c(1, 1)), 1.0);
    assert_eq!(d.cost(c(-5, 1)), INF);
    assert_eq!(d.grid(), &g);
    // Impassable goal.
    d.update_cells([(c(3, 2), INF)]).unwrap();
    assert_eq!(
        d.compute_path(),
        Err(PlanError::GoalImpassable { cell: c(3, 2) })
    );
    d.update_cells([(c(3, 2), 1.0)]).unwrap();
    assert_close(d.compute_path().unwrap().cost, 1.0 + 2.0 * R2);
}

#[test]
fn planner_start_cases() {
    let mut g = CostGrid::filled(5, 5, 1.0, 0.2, 1.0).unwrap();
    // Start = goal: the empty move, even on an impassable cell.
    g.set_cost(c(2, 2), INF).unwrap();
    let p = plan(&g, c(2, 2), c(2, 2)).unwrap();
    assert_eq!(p.cells, vec![c(2, 2)]);
    assert_eq!(p.cost, 0.0);
    // An impassable start can be left; its own cost is never paid.
    let p = plan(&g, c(2, 2), c(4, 2)).unwrap();
    assert_close(p.cost, 2.0);
    assert_eq!(dijkstra(&g, c(2, 2), c(4, 2)).unwrap().cost, p.cost);
    assert!(path_exists(&g, c(2, 2), c(4, 2)));
    assert!(!path_exists(&g, c(4, 2), c(2, 2)));
    assert_eq!(dijkstra(&g, c(9, 2), c(4, 2)), None);
    assert!(!path_exists(&g, c(0, 0), c(0, 9)));
}

#[test]
fn planner_unchanged_costs_are_no_ops() {
    let g = CostGrid::filled(20, 20, 1.0, 0.2, 1.0).unwrap();
    let mut d = DStarLite::new(g, c(1, 1), c(18, 15), SearchBudget::UNLIMITED).unwrap();
    let first = d.compute_path().unwrap();
    assert!(d.last_expansions() > 0);
    let same: Vec<_> = (0..20).map(|x| (c(x, 7), 1.0)).collect();
    assert_eq!(d.update_cells(same), Ok(0));
    assert_eq!(d.compute_path().unwrap(), first);
    assert_eq!(d.last_expansions(), 0);
}

#[test]
fn planner_replans_after_blocking_and_moving() {
    let mut g = CostGrid::filled(12, 9, 1.0, 0.2, 1.0).unwrap();
    let (start, goal) = (c(0, 4), c(11, 4));
    let mut d = DStarLite::new(g.clone(), start, goal, SearchBudget::UNLIMITED).unwrap();
    let p = d.compute_path().unwrap();
    assert_close(p.cost, 11.0);
    // Block the straight line with a costly band, move 3 cells along, replan.
    let band: Vec<_> = (0..9).filter(|&y| y != 0).map(|y| (c(6, y), 8.0)).collect();
    for &(cell, v) in &band {
        g.set_cost(cell, v).unwrap();
    }
    assert_eq!(d.update_cells(band.iter().copied()), Ok(8));
    d.move_start(p.cells[3]).unwrap();
    let q = d.compute_path().unwrap();
    let want = dijkstra(&g, p.cells[3], goal).unwrap();
    assert_close(q.cost, want.cost);
    assert_valid(&g, &q, p.cells[3], goal);
    // Cheaper again: back to the straight line from the new start.
    let back: Vec<_> = band.iter().map(|&(cell, _)| (cell, 1.0)).collect();
    for &(cell, v) in &back {
        g.set_cost(cell, v).unwrap();
    }
    d.update_cells(back).unwrap();
    let r = d.compute_path().unwrap();
    assert_close(r.cost, 8.0);
    assert_valid(&g, &r, p.cells[3], goal);
}

#[test]
fn planner_tiny_min_cost_still_exact() {
    // A tiny `min_cost` makes the heuristic nearly zero and the open list's buckets tiny.
    let mut costs = Vec::new();
    for i in 0..40 * 30 {
        costs.push(if i % 7 == 3 {
            INF
        } else {
            1e-6 + (i * 37 % 11) as f32
        });
    }
    let g = CostGrid::new(40, 30, 0.5, 1e-6, costs).unwrap();
    let (s, t) = (c(1, 2), c(38, 27));
    let mut d = DStarLite::new(g.clone(), s, t, SearchBudget::UNLIMITED).unwrap();
    let p = d.compute_path().unwrap();
    assert_close(p.cost, dijkstra(&g, s, t).unwrap().cost);
    assert_valid(&g, &p, s, t);
    let mut g2 = g.clone();
    let changes: Vec<_> = (5..35).map(|x| (c(x, 14), 1e-6)).collect();
    for &(cell, v) in &changes {
        g2.set_cost(cell, v).unwrap();
    }
    d.update_cells(changes).unwrap();
    d.move_start(p.cells[4]).unwrap();
    let q = d.compute_path().unwrap();
    assert_close(q.cost, dijkstra(&g2, p.cells[4], t).unwrap().cost);
    assert_valid(&g2, &q, p.cells[4], t);
}

#[test]
fn planner_tie_break_keeps_equal_cost_paths_straight() {
    // On a uniform grid every ordering of 4 straight and 2 diagonal moves costs the same; the
    // reference's tie-break (|n − goal| + |start − n|) keeps the path next to the segment.
    let g = CostGrid::filled(12, 6, 1.0, 0.2, 1.0).unwrap();
    let (s, t) = (c(0, 0), c(6, 2));
    let p = plan(&g, s, t).unwrap();
    assert_close(p.cost, 4.0 + 2.0 * R2);
    assert_eq!(p.cells.len(), 7);
    for cell in &p.cells {
        // Distance from the line through s and t: |2x − 6y| / √40.
        let off = (2 * cell.x - 6 * cell.y).abs() as f64 / 40f64.sqrt();
        assert!(
            off < 1.0,
            "{cell:?} strays {off} cells from the segment: {:?}",
            p.cells
        );
    }
    assert_eq!(plan(&g, s, t).unwrap(), p, "deterministic");
}

#[test]
fn planner_ring_replans_match_dijkstra_and_stay_compact() {
    // The far-field replanning pattern at a reduced scale: smooth costs with obstacles, then
    // many cycles of a move along the path and a fresh annulus of costs around the new start
    // (every cell of it changed at once). Exercises the open list's cursor moving back below
    // the served bucket, the far keys, and the compaction of stale entries over many cycles.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x51DE);
    let (w, h) = (160usize, 140usize);
    let smooth = |rng: &mut rand_chacha::ChaCha8Rng| {
        let lattice: Vec<f32> = (0..(w / 16 + 2) * (h / 16 + 2))
            .map(|_| rng.random::<f32>())
            .collect();
        move |x: usize, y: usize| {
            let (gx, fx) = (x / 16, (x % 16) as f32 / 16.0);
            let (gy, fy) = (y / 16, (y % 16) as f32 / 16.0);
            let at = |i: usize, j: usize| lattice[j * (w / 16 + 2) + i];
            let top = at(gx, gy) * (1.0 - fx) + at(gx + 1, gy) * fx;
            let bottom = at(gx, gy + 1) * (1.0 - fx) + at(gx + 1, gy + 1) * fx;
            0.2 + 1.8 * (top * (1.0 - fy) + bottom * fy)
        }
    };
    let field = smooth(&mut rng);
    let mut costs: Vec<f32> = (0..w * h).map(|i| field(i % w, i / w)).collect();
    for _ in 0..60 {
        let (cx, cy) = (rng.random_range(0..w as i32), rng.random_range(0..h as i32));
        let r = rng.random_range(1..4);
        for y in (cy - r).max(0)..(cy + r + 1).min(h as i32) {
            for x in (cx - r).max(0)..(cx + r + 1).min(w as i32) {
                if (x - cx).pow(2) + (y - cy).pow(2) <= r * r {
                    costs[y as usize * w + x as usize] = INF;
                }
            }
        }
    }
    let (start, goal) = (c(5, 6), c(150, 131));
    costs[6 * w + 5] = 1.0;
    costs[131 * w + 150] = 1.0;
    let mut grid = CostGrid::new(w, h, 1.0, 0.2, costs).unwrap();
    let mut d = DStarLite::new(grid.clone(), start, goal, SearchBudget::UNLIMITED).unwrap();
    let mut p = d.compute_path().unwrap();
    assert_close(p.cost, dijkstra(&grid, start, goal).unwrap().cost);
    let mut max_queue = 0;
    for cycle in 0..60 {
        // Back and forth along the path, so that the robot does not simply reach the goal.
        let here = p.cells[(p.cells.len() - 1).min(if cycle % 10 < 7 { 6 } else { 0 })];
        let field = smooth(&mut rng);
        let mut changes = Vec::new();
        for dy in -24i32..=24 {
            for dx in -24i32..=24 {
                let cell = here.offset(dx, dy);
                if (36..=576).contains(&(dx * dx + dy * dy)) && grid.contains(cell) && cell != goal
                {
                    changes.push((cell, field(cell.x as usize, cell.y as usize)));
                }
            }
        }
        for &(cell, cost) in &changes {
            grid.set_cost(cell, cost).unwrap();
        }
        d.move_start(here).unwrap();
        d.update_cells(changes).unwrap();
        p = d.compute_path().unwrap();
        assert_valid(&grid, &p, here, goal);
        let oracle = dijkstra(&grid, here, goal).unwrap();
        assert!(
            (p.cost - oracle.cost).abs() <= 1e-9 * oracle.cost,
            "cycle {cycle}: {} != {}",
            p.cost,
            oracle.cost
        );
        max_queue = max_queue.max(d.queue_len());
    }
    // Stale entries are compacted: the open list stays within a small multiple of the grid.
    assert!(
        max_queue < 2 * w * h + (1 << 16),
        "open list grew to {max_queue} entries"
    );
}

#[test]
fn planner_clone_from_into_another_planner_continues_like_a_fresh_clone() {
    // The trial runner copies a shared prior plan into the planner of an earlier trial (another
    // query, another grid size, a queue in another state): what follows must be what a fresh
    // copy does, path for path and expansion for expansion.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0xC10E);
    let random_grid = |rng: &mut rand_chacha::ChaCha8Rng, w: usize, h: usize| {
        let costs = (0..w * h)
            .map(|_| match rng.random_range(0..10) {
                0 => INF,
                _ => rng.random_range(0.2f32..2.0),
            })
            .collect();
        CostGrid::new(w, h, 1.0, 0.2, costs).unwrap()
    };
    let mut grid = random_grid(&mut rng, 90, 70);
    let (start, goal) = (c(3, 4), c(85, 66));
    grid.set_cost(start, 1.0).unwrap();
    grid.set_cost(goal, 1.0).unwrap();
    let mut prior = DStarLite::new(grid.clone(), start, goal, SearchBudget::UNLIMITED).unwrap();
    prior.compute_path().unwrap();

    let mut other_grid = random_grid(&mut rng, 40, 130);
    other_grid.set_cost(c(1, 1), 1.0).unwrap();
    other_grid.set_cost(c(38, 120), 1.0).unwrap();
    let mut reused =
        DStarLite::new(other_grid, c(1, 1), c(38, 120), SearchBudget::new(1 << 20)).unwrap();
    let _ = reused.compute_path();
    reused.clone_from(&prior);
    let mut fresh = prior.clone();

    let size = (90, 70);
    assert_replans_alike(
        &mut fresh,
        &mut reused,
        &mut rng,
        size,
        (start, goal),
        12,
        200,
        false,
    );
}

/// Drives planners `a` and `b` through the same `cycles` of `changes` random cost changes on a
/// `w × h` grid (none before the first plan when `plan_first`), moving both 3 cells along the
/// path each time: every plan must be the same path at the same cost after as many expansions.
#[allow(clippy::too_many_arguments)]
fn assert_replans_alike(
    a: &mut DStarLite,
    b: &mut DStarLite,
    rng: &mut rand_chacha::ChaCha8Rng,
    (w, h): (i32, i32),
    (start, goal): (CellIndex, CellIndex),
    cycles: usize,
    changes: usize,
    plan_first: bool,
) {
    use rand::Rng;
    let mut here = start;
    for cycle in 0..cycles {
        if cycle > 0 || !plan_first {
            let batch: Vec<(CellIndex, f32)> = (0..changes)
                .map(|_| {
                    let cell = c(rng.random_range(0..w), rng.random_range(0..h));
                    let cost = if rng.random_bool(0.2) {
                        INF
                    } else {
                        rng.random_range(0.2f32..2.0)
                    };
                    (cell, cost)
                })
                .filter(|&(cell, _)| cell != goal && cell != here)
                .collect();
            for d in [&mut *a, &mut *b] {
                d.move_start(here).unwrap();
                d.update_cells(batch.iter().copied()).unwrap();
            }
        }
        let (pa, pb) = (a.compute_path(), b.compute_path());
        assert_eq!(a.last_expansions(), b.last_expansions(), "cycle {cycle}");
        match (pa, pb) {
            (Ok(pa), Ok(pb)) => {
                assert_eq!(pa.cells, pb.cells, "cycle {cycle}");
                assert_eq!(pa.cost.to_bits(), pb.cost.to_bits(), "cycle {cycle}");
                here = pa.cells[pa.cells.len().min(4) - 1];
            }
            (pa, pb) => assert_eq!(pa.err(), pb.err(), "cycle {cycle}"),
        }
    }
}

#[test]
fn planner_reset_filled_is_a_new_planner_on_the_prior_map() {
    // The trial runner starts a query's prior plan in the memory of an earlier query's planner
    // (searched, changed, moved): what follows must be what `new` on the filled grid does.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5E7);
    let (w, h) = (80, 60);
    let costs = (0..w * h)
        .map(|_| match rng.random_range(0..8) {
            0 => INF,
            _ => rng.random_range(0.2f32..2.0),
        })
        .collect();
    let mut used = DStarLite::new(
        CostGrid::new(w, h, 1.0, 0.2, costs).unwrap(),
        c(2, 2),
        c(70, 50),
        SearchBudget::new(1 << 20),
    )
    .unwrap();
    let _ = used.compute_path();
    used.move_start(c(5, 3)).unwrap();
    used.update_cells([(c(10, 10), INF), (c(11, 10), 0.3)])
        .unwrap();
    let _ = used.compute_path();

    // Bad input leaves it as it was.
    let before = format!("{used:?}");
    assert!(matches!(
        used.reset_filled(0.1, c(1, 1), c(9, 9), SearchBudget::UNLIMITED),
        Err(ResetError::Cost { .. })
    ));
    assert!(
        used.reset_filled(1.0, c(80, 1), c(9, 9), SearchBudget::UNLIMITED)
            .is_err()
    );
    assert!(
        used.reset_filled(1.0, c(1, 1), c(9, 60), SearchBudget::UNLIMITED)
            .is_err()
    );
    assert_eq!(format!("{used:?}"), before);

    let (start, goal) = (c(4, 55), c(75, 3));
    used.reset_filled(1.0, start, goal, SearchBudget::UNLIMITED)
        .unwrap();
    let mut fresh = DStarLite::new(
        CostGrid::filled(w, h, 1.0, 0.2, 1.0).unwrap(),
        start,
        goal,
        SearchBudget::UNLIMITED,
    )
    .unwrap();
    assert_eq!(used.grid(), fresh.grid());
    let size = (w as i32, h as i32);
    assert_replans_alike(
        &mut fresh,
        &mut used,
        &mut rng,
        size,
        (start, goal),
        10,
        150,
        true,
    );
}
