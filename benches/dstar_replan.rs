//! D* Lite on a 1000 × 1000 map (DESIGN.md budget: ≤ 0.2 s first plan, ≤ 7 ms per replanning
//! cycle after one far-field frame), side by side with from-scratch plans on the same map.
//!
//! Scenario (seeded): costs from a smooth random field (0.2–4 s/m) where the map is known,
//! 1.0 s/m (unknown) elsewhere, scattered impassable blobs; start and goal 700 m apart. A cycle
//! moves the start 20 m along the current path and gives every cell of the 25–100 m ring around
//! the new start a simulated far-field prediction (a class cost 1/speed for 0.5, 2.25 or
//! 4.25 m/s, 20 % misclassified; obstacles predicted at 2 s/m like the reference), then
//! `update_cells` + `compute_path`. Single-threaded.
//!
//! Figures (criterion medians, `cargo bench --bench dstar_replan`, 2-vCPU Intel Xeon VM with
//! AVX-512 shared with other engineers' builds, load average 2.6–3.9; the code before this
//! planner rewrite and after it, built side by side and run alternately, two runs each):
//! first plan 108.5 / 102.8 ms before → 72.2 / 72.2 ms after (841,594 expansions either way),
//! replanning cycle 3.00 / 2.92 → 1.21 / 1.23 ms (29,476 ring cells changed, 10,589
//! expansions), from-scratch D* Lite on the updated map 101.8 / 98.5 → 67.5 / 68.9 ms, Dijkstra
//! (unchanged) 80.3 / 77.5 → 72.3 / 74.3 ms; the same costs and expansion counts before and
//! after. Earlier figures on this machine under heavier load (3–5.5): first plan 117–243 ms,
//! cycle 3.9–7.3 ms. Wall times here swing by ±30 % with the other builds: compare within a run.
//! The authors' planner workload, side by side with their C++, is `dstar_peer_workload`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use fitam_sim::core::CellIndex;
use fitam_sim::planner::{CostGrid, DStarLite, SearchBudget, dijkstra};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SIZE: usize = 1000;
const MIN_COST: f32 = 0.2;
const UNKNOWN: f32 = 1.0;
const START: CellIndex = CellIndex::new(160, 170);
const GOAL: CellIndex = CellIndex::new(655, 665); // 700.0 m from START

/// Smooth noise in [0, 1]: bilinear value noise of two octaves (cells of 80 and 20).
fn smooth_field(rng: &mut ChaCha8Rng) -> Vec<f32> {
    let mut field = vec![0.0f32; SIZE * SIZE];
    for (cell, weight) in [(80usize, 0.7f32), (20, 0.3)] {
        let n = SIZE / cell + 2;
        let lattice: Vec<f32> = (0..n * n).map(|_| rng.random::<f32>()).collect();
        for y in 0..SIZE {
            let (gy, fy) = (y / cell, (y % cell) as f32 / cell as f32);
            for x in 0..SIZE {
                let (gx, fx) = (x / cell, (x % cell) as f32 / cell as f32);
                let at = |i: usize, j: usize| lattice[j * n + i];
                let top = at(gx, gy) * (1.0 - fx) + at(gx + 1, gy) * fx;
                let bottom = at(gx, gy + 1) * (1.0 - fx) + at(gx + 1, gy + 1) * fx;
                field[y * SIZE + x] += weight * (top * (1.0 - fy) + bottom * fy);
            }
        }
    }
    field
}

/// The true map (for the far-field predictions) and the planner's initial map.
fn maps(rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
    let terrain = smooth_field(rng);
    let known = smooth_field(rng);
    let mut truth: Vec<f32> = terrain.iter().map(|&t| MIN_COST + 3.8 * t * t).collect();
    for _ in 0..600 {
        let (cx, cy) = (
            rng.random_range(0..SIZE as i32),
            rng.random_range(0..SIZE as i32),
        );
        let r = rng.random_range(1..7);
        let near = |c: CellIndex| (c.x - cx).pow(2) + (c.y - cy).pow(2) <= (r + 3) * (r + 3);
        if near(START) || near(GOAL) {
            continue;
        }
        for y in (cy - r).max(0)..(cy + r + 1).min(SIZE as i32) {
            for x in (cx - r).max(0)..(cx + r + 1).min(SIZE as i32) {
                if (x - cx).pow(2) + (y - cy).pow(2) <= r * r {
                    truth[y as usize * SIZE + x as usize] = f32::INFINITY;
                }
            }
        }
    }
    let planning = truth
        .iter()
        .zip(&known)
        .map(|(&t, &k)| if k > 0.5 { t } else { UNKNOWN })
        .collect();
    (truth, planning)
}

/// A far-field class prediction of a cell with true cost `t`.
fn predict(rng: &mut ChaCha8Rng, t: f32) -> f32 {
    const CLASS_COST: [f32; 3] = [1.0 / 0.5, 1.0 / 2.25, 1.0 / 4.25];
    let class = if !t.is_finite() || t > 1.0 / 1.1 {
        0
    } else if t > 1.0 / 3.5 {
        1
    } else {
        2
    };
    let class = if rng.random_bool(0.2) {
        rng.random_range(0..3)
    } else {
        class
    };
    CLASS_COST[class]
}

/// The first cell at least 20 m of path length from the start.
fn advance_20m(cells: &[CellIndex]) -> CellIndex {
    let mut len = 0.0f64;
    for w in cells.windows(2) {
        len += (((w[1].x - w[0].x).pow(2) + (w[1].y - w[0].y).pow(2)) as f64).sqrt();
        if len >= 20.0 {
            return w[1];
        }
    }
    *cells.last().expect("non-empty path")
}

/// The 25–100 m ring around `centre`, each cell with its predicted cost.
fn ring_changes(rng: &mut ChaCha8Rng, truth: &[f32], centre: CellIndex) -> Vec<(CellIndex, f32)> {
    let mut out = Vec::new();
    for dy in -100i32..=100 {
        for dx in -100i32..=100 {
            let r2 = dx * dx + dy * dy;
            let c = centre.offset(dx, dy);
            if !(625..=10_000).contains(&r2)
                || c.x < 0
                || c.y < 0
                || c.x >= SIZE as i32
                || c.y >= SIZE as i32
            {
                continue;
            }
            out.push((c, predict(rng, truth[c.y as usize * SIZE + c.x as usize])));
        }
    }
    out
}

fn dstar_replan(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(0xD57A_2025);
    let (truth, planning) = maps(&mut rng);
    let grid = CostGrid::new(SIZE, SIZE, 1.0, MIN_COST, planning).expect("valid map");

    let mut planned = DStarLite::new(grid.clone(), START, GOAL, SearchBudget::UNLIMITED)
        .expect("endpoints in the grid");
    let first = planned.compute_path().expect("a path exists");
    let first_expansions = planned.last_expansions();
    let new_start = advance_20m(&first.cells);
    let changes = ring_changes(&mut rng, &truth, new_start);
    let mut updated = grid.clone();
    for &(cell, cost) in &changes {
        updated.set_cost(cell, cost).expect("valid prediction");
    }

    // Sanity and context, outside the timings: the cycle's answer equals both oracles'.
    let mut cycle = planned.clone();
    cycle.move_start(new_start).expect("in grid");
    let changed = cycle.update_cells(changes.iter().copied()).expect("valid");
    let replanned = cycle.compute_path().expect("a path exists");
    let scratch = DStarLite::new(updated.clone(), new_start, GOAL, SearchBudget::UNLIMITED)
        .and_then(|mut d| d.compute_path())
        .expect("a path exists");
    let oracle = dijkstra(&updated, new_start, GOAL).expect("a path exists");
    for cost in [scratch.cost, oracle.cost] {
        assert!(
            (replanned.cost - cost).abs() <= 1e-6 * cost,
            "{} != {cost}",
            replanned.cost
        );
    }
    eprintln!(
        "dstar_replan: first plan {:.3} s over {} cells, {first_expansions} expansions; \
         cycle: start moved to {:?}, {} ring cells given, {changed} changed, {} expansions, \
         new cost {:.3} s (from scratch and Dijkstra agree)",
        first.cost,
        first.cells.len(),
        new_start,
        changes.len(),
        cycle.last_expansions(),
        replanned.cost
    );
    drop(cycle);

    let mut g = c.benchmark_group("dstar_1000x1000");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    g.bench_function("first_plan", |b| {
        b.iter_batched(
            || grid.clone(),
            |grid| {
                let mut d = DStarLite::new(grid, START, GOAL, SearchBudget::UNLIMITED).unwrap();
                let p = d.compute_path().unwrap();
                (d, p)
            },
            BatchSize::PerIteration,
        )
    });
    g.bench_function("replan_cycle_move20m_ring29k", |b| {
        b.iter_batched(
            || planned.clone(),
            |mut d| {
                d.move_start(new_start).unwrap();
                d.update_cells(black_box(&changes).iter().copied()).unwrap();
                let p = d.compute_path().unwrap();
                (d, p)
            },
            BatchSize::PerIteration,
        )
    });
    g.bench_function("from_scratch_dstar_updated_map", |b| {
        b.iter_batched(
            || updated.clone(),
            |grid| {
                let mut d = DStarLite::new(grid, new_start, GOAL, SearchBudget::UNLIMITED).unwrap();
                let p = d.compute_path().unwrap();
                (d, p)
            },
            BatchSize::PerIteration,
        )
    });
    g.bench_function("from_scratch_dijkstra_updated_map", |b| {
        b.iter(|| dijkstra(black_box(&updated), new_start, GOAL).unwrap())
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = dstar_replan
}
criterion_main!(benches);
