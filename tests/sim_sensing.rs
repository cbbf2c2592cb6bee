//! Local sensing: line of sight, the reference's wedge model, perfect vision.

use std::collections::HashSet;

use fitam_core::CellIndex;
use fitam_sim::sensing::{
    LOCAL_RADIUS_M, LocalSensor, OcclusionModel, line_of_sight, observe_local, perfect_vision,
};
use fitam_sim::world::{LandCover, World};
use fitam_sim::worldgen::{WorldConfig, generate};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn disk_cells(robot: CellIndex, r: i32) -> HashSet<CellIndex> {
    let mut s = HashSet::new();
    for dy in -r - 1..=r + 1 {
        for dx in -r - 1..=r + 1 {
            if dx * dx + dy * dy <= r * r {
                s.insert(robot.offset(dx, dy));
            }
        }
    }
    s
}

fn set(obs: &[(CellIndex, f32)]) -> HashSet<CellIndex> {
    let s: HashSet<CellIndex> = obs.iter().map(|o| o.0).collect();
    assert_eq!(s.len(), obs.len(), "duplicate cells in an observation");
    s
}

#[test]
fn open_field_is_fully_visible_within_25_m_and_nothing_beyond() {
    let w = World::filled(100, 100, 1.0, LandCover::Field);
    let robot = CellIndex::new(50, 50);
    for model in [
        OcclusionModel::LineOfSight,
        OcclusionModel::Wedge,
        OcclusionModel::None,
    ] {
        let obs = observe_local(&w, robot, LOCAL_RADIUS_M, model);
        assert_eq!(set(&obs), disk_cells(robot, 25), "{model:?}");
        assert!(obs.iter().all(|&(_, c)| c == LandCover::Field.cost()));
        // Sorted by distance.
        let d2 = |c: CellIndex| (c.x - 50).pow(2) + (c.y - 50).pow(2);
        assert!(obs.windows(2).all(|p| d2(p[0].0) <= d2(p[1].0)));
    }
}

#[test]
fn cells_outside_the_world_are_skipped() {
    let w = World::filled(40, 30, 1.0, LandCover::Grass);
    let robot = CellIndex::new(3, 2);
    for model in [
        OcclusionModel::LineOfSight,
        OcclusionModel::Wedge,
        OcclusionModel::None,
    ] {
        let obs = observe_local(&w, robot, LOCAL_RADIUS_M, model);
        let expected: HashSet<CellIndex> = disk_cells(robot, 25)
            .into_iter()
            .filter(|c| w.contains(*c))
            .collect();
        assert_eq!(set(&obs), expected, "{model:?}");
    }
}

#[test]
fn a_wall_of_trees_hides_what_is_behind_it() {
    // Trees along x = 60 for y in 20..=80; robot at (50, 50).
    let mut w = World::filled(100, 100, 1.0, LandCover::Grass);
    for y in 20..=80 {
        w.set_cover(CellIndex::new(60, y), LandCover::Tree);
    }
    let robot = CellIndex::new(50, 50);
    let seen = set(&observe_local(
        &w,
        robot,
        LOCAL_RADIUS_M,
        OcclusionModel::LineOfSight,
    ));
    for c in disk_cells(robot, 25) {
        let behind = c.x > 60 && (20..=80).contains(&c.y);
        if behind {
            assert!(!seen.contains(&c), "{c:?} behind the wall is seen");
        }
        if c.x < 60 {
            assert!(seen.contains(&c), "{c:?} in front of the wall is hidden");
        }
    }
    // The wall itself is seen where it is the first occluder: up to 45° off its normal the ray
    // enters a wall cell straight from the open side; at grazing angles the nearer wall cells
    // hide the farther ones.
    for y in 40..=60 {
        assert!(
            seen.contains(&CellIndex::new(60, y)),
            "wall cell (60, {y}) not seen"
        );
    }
    assert!(
        !seen.contains(&CellIndex::new(60, 30)),
        "grazing wall cell seen through the wall"
    );
    // Costs are the true costs.
    for (c, cost) in observe_local(&w, robot, LOCAL_RADIUS_M, OcclusionModel::LineOfSight) {
        assert_eq!(cost, w.cost_at(c).unwrap());
    }
    // The wedge model also hides the far side (coarsely).
    let wedge = set(&observe_local(
        &w,
        robot,
        LOCAL_RADIUS_M,
        OcclusionModel::Wedge,
    ));
    assert!(!wedge.contains(&CellIndex::new(70, 50)));
    assert!(wedge.contains(&CellIndex::new(60, 50)));
}

#[test]
fn water_does_not_occlude() {
    let mut w = World::filled(100, 100, 1.0, LandCover::Grass);
    for y in 0..100 {
        for x in 55..65 {
            w.set_cover(CellIndex::new(x, y), LandCover::Water);
        }
    }
    let robot = CellIndex::new(50, 50);
    for model in [OcclusionModel::LineOfSight, OcclusionModel::Wedge] {
        let obs = observe_local(&w, robot, LOCAL_RADIUS_M, model);
        assert_eq!(set(&obs), disk_cells(robot, 25), "{model:?}");
        assert!(
            obs.iter().any(|&(_, c)| c == f32::INFINITY),
            "water cells reported with +inf cost"
        );
    }
}

#[test]
fn line_of_sight_agrees_with_the_pairwise_rule_on_random_worlds() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let sensor = LocalSensor::local(1.0).unwrap();
    let mut buf = Vec::new();
    for _ in 0..5 {
        let mut w = World::filled(70, 70, 1.0, LandCover::Forest);
        for i in 0..w.cell_count() {
            if rng.random::<f32>() < 0.04 {
                w.cover[i] = LandCover::Tree;
            }
        }
        let robot = CellIndex::new(rng.random_range(0..70), rng.random_range(0..70));
        sensor.observe_into(&w, robot, &mut buf);
        let seen = set(&buf);
        let mut hidden = 0;
        for c in disk_cells(robot, 25).into_iter().filter(|c| w.contains(*c)) {
            let expect = line_of_sight(&w, robot, c);
            assert_eq!(seen.contains(&c), expect, "{c:?} from {robot:?}");
            hidden += !expect as usize;
            // Symmetric rule.
            assert_eq!(expect, line_of_sight(&w, c, robot));
        }
        assert!(hidden > 0);
    }
}

/// Straight transcription of the reference's wedge model (`local_observe_occlusions` with the
/// swath library's local lines), for a radius of 25 cells.
fn reference_wedges(world: &World, robot: CellIndex) -> HashSet<CellIndex> {
    let tau = std::f64::consts::TAU;
    let ang = tau / 45.0;
    let mut seen = HashSet::from([robot]);
    for k in 0..45 {
        let right = k as f64 * ang - 0.05;
        let left = k as f64 * ang + ang + 0.05;
        let mut cells = Vec::new();
        for dy in -25i32..=25 {
            for dx in -25i32..=25 {
                if (dx, dy) == (0, 0) || dx * dx + dy * dy > 625 {
                    continue;
                }
                let yaw = (dy as f64).atan2(dx as f64).rem_euclid(tau);
                // Interval test with wrap-around (the reference's masks are mirrored, so wedge 0
                // reaches below 0 and wedge 44 above 2π).
                let inside = [yaw - tau, yaw, yaw + tau]
                    .iter()
                    .any(|&y| y >= right - 1e-12 && y <= left + 1e-12);
                let c = robot.offset(dx, dy);
                if inside && world.contains(c) {
                    cells.push((dx * dx + dy * dy, yaw, (dx, dy), c));
                }
            }
        }
        cells.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
        let first = cells
            .iter()
            .position(|c| world.cover_at(c.3).unwrap().occludes());
        let n = first.map_or(cells.len(), |k| (k + 4).min(cells.len()));
        seen.extend(cells[..n].iter().map(|c| c.3));
    }
    seen
}

#[test]
fn wedge_model_reproduces_the_reference_on_a_hand_built_case() {
    // One tree 20 m east of the robot in an open field.
    let mut w = World::filled(100, 100, 1.0, LandCover::Field);
    let robot = CellIndex::new(50, 50);
    w.set_cover(robot.offset(20, 0), LandCover::Tree);
    let wedge = set(&observe_local(
        &w,
        robot,
        LOCAL_RADIUS_M,
        OcclusionModel::Wedge,
    ));
    let los = set(&observe_local(
        &w,
        robot,
        LOCAL_RADIUS_M,
        OcclusionModel::LineOfSight,
    ));
    assert_eq!(wedge, reference_wedges(&w, robot));
    assert!(
        wedge.contains(&robot.offset(20, 0)),
        "the tree itself is seen"
    );
    assert!(
        wedge.contains(&robot.offset(20, 1)),
        "one of the 3 cells after the tree"
    );
    assert!(
        !wedge.contains(&robot.offset(21, 0)),
        "directly behind the tree"
    );
    // Coarse: (24, 1) is 2.4° off the tree's bearing, its ray passes the tree cell, but both
    // wedges containing it (0 and 44) are cut at the tree.
    assert!(!wedge.contains(&robot.offset(24, 1)));
    assert!(
        los.contains(&robot.offset(24, 1)),
        "line of sight sees past a single tree"
    );
    // 7.1° off: wedge 1 (no tree) sees it.
    assert!(wedge.contains(&robot.offset(24, 3)));
    // Everything else in the disk is seen: the hidden set lies within ±0.0896 rad of the tree.
    for c in disk_cells(robot, 25) {
        if !wedge.contains(&c) {
            let yaw = ((c.y - 50) as f64).atan2((c.x - 50) as f64);
            assert!(
                yaw.abs() < 0.0897 && c.x - 50 > 20,
                "{c:?} hidden at yaw {yaw}"
            );
        }
    }
    let hidden = disk_cells(robot, 25).len() - wedge.len();
    assert!(hidden >= 5, "only {hidden} cells hidden");
}

#[test]
fn wedge_model_matches_the_reference_on_random_worlds() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let sensor = LocalSensor::new(LOCAL_RADIUS_M, 1.0, OcclusionModel::Wedge).unwrap();
    for trial in 0..8 {
        let mut w = World::filled(80, 60, 1.0, LandCover::Forest);
        for i in 0..w.cell_count() {
            if rng.random::<f32>() < 0.02 {
                w.cover[i] = [
                    LandCover::Tree,
                    LandCover::Bush,
                    LandCover::Water,
                    LandCover::Building,
                ][rng.random_range(0..4)];
            }
        }
        // Include robots near the edges.
        let robot = CellIndex::new(rng.random_range(0..80), rng.random_range(0..60));
        assert_eq!(
            set(&sensor.observe(&w, robot)),
            reference_wedges(&w, robot),
            "trial {trial}, robot {robot:?}"
        );
    }
}

#[test]
fn perfect_vision_returns_exactly_the_disk() {
    let mut w = World::filled(300, 300, 1.0, LandCover::Forest);
    for y in 0..300 {
        w.set_cover(CellIndex::new(160, y), LandCover::Building);
    }
    let robot = CellIndex::new(150, 150);
    let obs = perfect_vision(&w, robot, 100.0);
    assert_eq!(set(&obs), disk_cells(robot, 100));
    for (c, cost) in &obs {
        assert_eq!(*cost, w.cost_at(*c).unwrap());
    }
    // Clipped at the world edge.
    let obs = perfect_vision(&w, CellIndex::new(10, 290), 100.0);
    let expected: HashSet<CellIndex> = disk_cells(CellIndex::new(10, 290), 100)
        .into_iter()
        .filter(|c| w.contains(*c))
        .collect();
    assert_eq!(set(&obs), expected);
}

#[test]
fn sensing_in_a_generated_forest() {
    // In a generated world the line of sight sees less in forest than in the open.
    let w = generate(&WorldConfig::square(600.0, 31)).unwrap();
    let sensor = LocalSensor::local(1.0).unwrap();
    let mut buf = Vec::new();
    let (mut forest, mut open) = (Vec::new(), Vec::new());
    for y in (30..570).step_by(15) {
        for x in (30..570).step_by(15) {
            let c = CellIndex::new(x, y);
            let cover = w.cover_at(c).unwrap();
            sensor.observe_into(&w, c, &mut buf);
            match cover {
                LandCover::Forest => forest.push(buf.len()),
                LandCover::Field => open.push(buf.len()),
                _ => {}
            }
        }
    }
    let mean = |v: &[usize]| v.iter().sum::<usize>() as f64 / v.len().max(1) as f64;
    assert!(!forest.is_empty() && !open.is_empty());
    assert!(
        mean(&forest) < mean(&open),
        "forest {} vs field {}",
        mean(&forest),
        mean(&open)
    );
}
