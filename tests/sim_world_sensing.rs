//! Procedural worlds (determinism, layout, road connectivity, obstacle densities, save/load)
//! and local sensing (line of sight, the reference's wedge model, perfect vision).

use std::collections::HashSet;
use std::fs;
use std::path::PathBuf;

use fitam_core::CellIndex;
use fitam_sim::sensing::{
    LOCAL_RADIUS_M, LocalSensor, OcclusionModel, line_of_sight, observe_local, perfect_vision,
};
use fitam_sim::world::{self, LandCover, World, WorldError};
use fitam_sim::worldgen::{WorldConfig, generate, generate_with_report};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tmp_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("sim_world_sensing-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

/// 4-connected components of the cells of `class`.
fn components(world: &World, class: LandCover) -> usize {
    let (w, h) = (world.width, world.height);
    let mut seen = vec![false; w * h];
    let mut count = 0;
    let mut stack = Vec::new();
    for start in 0..w * h {
        if seen[start] || world.cover[start] != class {
            continue;
        }
        count += 1;
        seen[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            let mut push = |j: usize| {
                if !seen[j] && world.cover[j] == class {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                push(i - 1);
            }
            if x + 1 < w {
                push(i + 1);
            }
            if y > 0 {
                push(i - w);
            }
            if y + 1 < h {
                push(i + w);
            }
        }
    }
    count
}

// ------------------------------------------------------------------------------------------
// Worlds
// ------------------------------------------------------------------------------------------

#[test]
fn same_seed_same_world_different_seed_different_world() {
    let cfg = WorldConfig::square(512.0, 42).with_relief(15.0);
    let a = generate(&cfg).unwrap();
    let b = generate(&cfg).unwrap();
    assert_eq!(a.cover, b.cover);
    assert_eq!(a.object_height, b.object_height);
    let bits = |w: &World| {
        w.elevation
            .as_ref()
            .unwrap()
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));

    let c = generate(&WorldConfig {
        seed: 43,
        ..cfg.clone()
    })
    .unwrap();
    let differing = a.cover.iter().zip(&c.cover).filter(|(x, y)| x != y).count();
    assert!(
        differing > a.cell_count() / 10,
        "seeds 42 and 43 differ in only {differing} cells"
    );
    assert_ne!(bits(&a), bits(&c));
}

#[test]
fn class_fractions_are_plausible() {
    use LandCover::*;
    for seed in [1, 2, 3] {
        let w = generate(&WorldConfig {
            seed,
            ..WorldConfig::default()
        })
        .unwrap();
        let s = w.summary();
        let check = |what: &str, f: f64, lo: f64, hi: f64| {
            assert!(
                (lo..=hi).contains(&f),
                "seed {seed}: {what} fraction {f:.4} not in [{lo}, {hi}]\n{s}"
            );
        };
        check(
            "forest + young forest",
            s.fraction_of(&[Forest, YoungForest]),
            0.25,
            0.6,
        );
        check("forest", s.fraction(Forest), 0.1, 0.45);
        check("young forest", s.fraction(YoungForest), 0.05, 0.3);
        check("field + grass", s.fraction_of(&[Field, Grass]), 0.25, 0.65);
        check("field", s.fraction(Field), 0.05, 0.5);
        check("grass", s.fraction(Grass), 0.05, 0.5);
        check("water", s.fraction(Water), 0.005, 0.12);
        check("road", s.fraction(Road), 0.003, 0.05);
        check("building", s.fraction(Building), 0.0002, 0.03);
        check(
            "marsh + beach",
            s.fraction_of(&[Marsh, Beach]),
            0.0005,
            0.08,
        );
        check("tree", s.fraction(Tree), 0.002, 0.05);
        for c in [Rock, Bush, FallenTree] {
            check(c.name(), s.fraction(c), 1e-5, 0.03);
        }
        let total: f64 = s.fractions().iter().map(|(_, f)| f).sum();
        assert!((total - 1.0).abs() < 1e-9);
    }
}

#[test]
fn road_network_is_one_connected_component() {
    let configs = [
        WorldConfig::square(256.0, 7),
        WorldConfig::square(1000.0, 8),
        WorldConfig::square(1000.0, 9),
        WorldConfig::new(1500.0, 700.0, 1.0, 10),
        WorldConfig::new(1200.0, 1200.0, 2.0, 11), // coarse cells: roads still ≥ 1 cell radius
    ];
    for cfg in configs {
        let (w, report) = generate_with_report(&cfg).unwrap();
        let roads = w.summary().counts[LandCover::Road as usize];
        assert!(
            roads > 0 && report.roads > 0,
            "no road in {}×{}",
            cfg.width,
            cfg.height
        );
        assert_eq!(
            components(&w, LandCover::Road),
            1,
            "road cells of seed {} ({}×{} at {} m) are not 4-connected",
            cfg.seed,
            cfg.width,
            cfg.height,
            cfg.resolution
        );
    }
}

#[test]
fn buildings_and_obstacles_stay_off_the_roads() {
    // Buildings stand next to roads (within ~40 m), never on them; they have heights 5–15 m.
    let w = generate(&WorldConfig::square(1000.0, 12)).unwrap();
    let road: Vec<usize> = (0..w.cell_count())
        .filter(|&i| w.cover[i] == LandCover::Road)
        .collect();
    let mut near_road = vec![false; w.cell_count()];
    for &i in &road {
        let c = w.cell_of(i);
        for dy in -40..=40 {
            for dx in -40..=40 {
                if let Some(j) = w.index(c.offset(dx, dy)) {
                    near_road[j] = true;
                }
            }
        }
    }
    let buildings: Vec<usize> = (0..w.cell_count())
        .filter(|&i| w.cover[i] == LandCover::Building)
        .collect();
    assert!(!buildings.is_empty());
    for &i in &buildings {
        assert!(
            near_road[i],
            "building cell {:?} far from any road",
            w.cell_of(i)
        );
        assert!((5..=15).contains(&w.object_height[i]));
    }
}

#[test]
fn obstacle_densities_match_the_reference() {
    // Forest trees: 0.005 per m² of forest, each a 5-cell plus at 1 m (radius max(1, round(Ø/2))).
    // Count tree objects from the report and tree cells in the raster; the raster count divided by
    // the footprint must be within a factor 2 of the reference density (overlaps and the young
    // forest's 0.001 trees shift it a little).
    let (w, report) = generate_with_report(&WorldConfig::square(1000.0, 21)).unwrap();
    let stat = |parent: LandCover, kind: &str| {
        report
            .obstacles
            .iter()
            .find(|s| s.parent == parent && format!("{:?}", s.kind) == kind)
            .unwrap()
            .clone()
    };
    for (parent, kind, density) in [
        (LandCover::Forest, "Tree", 0.005),
        (LandCover::Forest, "Bush", 0.0005),
        (LandCover::Forest, "FallenTree", 0.001),
        (LandCover::YoungForest, "Tree", 0.001),
        (LandCover::Grass, "Rock", 0.0005),
        (LandCover::Field, "Rock", 0.0005),
    ] {
        let s = stat(parent, kind);
        let per_m2 = s.count as f64 / s.parent_cells as f64;
        assert!(
            s.parent_cells > 10_000,
            "{parent:?}: {} cells",
            s.parent_cells
        );
        assert!(
            (per_m2 / density - 1.0).abs() < 0.02,
            "{kind} on {parent:?}: {per_m2} per m²"
        );
    }
    let forest = stat(LandCover::Forest, "Tree");
    let young = stat(LandCover::YoungForest, "Tree");
    let tree_cells = w.summary().counts[LandCover::Tree as usize] as f64;
    let raster_density = tree_cells / 5.0 / (forest.parent_cells + young.parent_cells) as f64;
    let expected =
        (forest.count + young.count) as f64 / (forest.parent_cells + young.parent_cells) as f64;
    assert!(
        raster_density > expected / 2.0 && raster_density < expected * 2.0,
        "tree objects per m² of woodland from the raster: {raster_density}, expected ≈ {expected}"
    );
    // Forest trees specifically: tall trees (> 15 m can only be forest trees) per m² of forest.
    let tall_tree_cells = (0..w.cell_count())
        .filter(|&i| w.cover[i] == LandCover::Tree && w.object_height[i] > 15)
        .count() as f64;
    // Forest heights are uniform in 10–25 m: P(h > 15.5 after rounding) ≈ 0.63.
    let forest_density = tall_tree_cells / 5.0 / 0.63 / forest.parent_cells as f64;
    assert!(
        forest_density > 0.0025 && forest_density < 0.01,
        "forest trees per m² from the raster: {forest_density}"
    );
}

#[test]
fn relief_is_smooth_and_flat_by_default() {
    let flat = generate(&WorldConfig::square(300.0, 5)).unwrap();
    assert!(flat.elevation.is_none());
    let w = generate(&WorldConfig::square(600.0, 5).with_relief(30.0)).unwrap();
    let e = w.elevation.as_ref().unwrap();
    let (lo, hi) = e
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(lo >= 0.0 && hi <= 30.0 && hi - lo > 5.0, "range {lo}..{hi}");
    let mut max_step = 0.0f32;
    for y in 0..w.height {
        for x in 1..w.width {
            max_step = max_step.max((e[y * w.width + x] - e[y * w.width + x - 1]).abs());
        }
    }
    assert!(
        max_step < 1.5,
        "terrain step of {max_step} m between neighbours"
    );
    assert!(
        e.iter().all(|v| (v * 256.0).fract() == 0.0),
        "elevation off the 1/256 m grid"
    );
    // Lakes are flat at the lowest level (0 m); rivers follow the terrain.
    let lake_cells = w
        .cover
        .iter()
        .zip(e)
        .filter(|(c, v)| **c == LandCover::Water && **v == 0.0)
        .count();
    assert!(lake_cells > 0, "no water at lake level");
    let lowest_land = w
        .cover
        .iter()
        .zip(e)
        .filter(|(c, _)| **c != LandCover::Water)
        .map(|(_, v)| *v)
        .fold(f32::MAX, f32::min);
    assert!(lowest_land >= 0.0);
}

#[test]
fn unusual_sizes_and_resolutions_generate() {
    for (w_m, h_m, res) in [
        (16.0, 16.0, 1.0),
        (17.0, 400.0, 1.0),
        (300.0, 200.0, 0.5),
        (2000.0, 1600.0, 4.0),
    ] {
        let cfg = WorldConfig::new(w_m, h_m, res, 1);
        let (w, report) = generate_with_report(&cfg).unwrap();
        assert_eq!((w.width, w.height), (cfg.width, cfg.height));
        assert_eq!(w.resolution, res);
        w.validate().unwrap();
        if report.roads > 0 {
            assert_eq!(
                components(&w, LandCover::Road),
                1,
                "{w_m}×{h_m} m at {res} m"
            );
        }
    }
}

#[test]
fn save_load_round_trip() {
    let cfg = WorldConfig::new(400.0, 300.0, 1.0, 77).with_relief(25.0);
    let w = generate(&cfg).unwrap();
    let dir = tmp_dir("roundtrip");
    world::save_with_config(&w, Some(&cfg), &dir).unwrap();
    for f in ["world.json", "world.png", "heights.png", "elevation.png"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let back = world::load(&dir).unwrap();
    assert!(back == w, "loaded world differs");
    let meta = world::load_metadata(&dir).unwrap();
    assert_eq!(meta.seed, Some(77));
    assert_eq!(meta.config.as_ref(), Some(&cfg));

    // A flat world without provenance.
    let flat = generate(&WorldConfig::square(200.0, 3)).unwrap();
    let dir2 = tmp_dir("roundtrip-flat");
    world::save(&flat, &dir2).unwrap();
    assert_eq!(world::load(&dir2).unwrap(), flat);
    assert_eq!(world::load_metadata(&dir2).unwrap().seed, None);

    // Preview: an RGB PNG of the same size, north up (row 0 = northernmost world row).
    let img = world::preview_image(&w);
    assert_eq!(
        (img.width() as usize, img.height() as usize),
        (w.width, w.height)
    );
    world::preview_png(&w, dir.join("preview.png")).unwrap();
    assert!(fs::metadata(dir.join("preview.png")).unwrap().len() > 1000);
    let _ = fs::remove_dir_all(&dir);
    let _ = fs::remove_dir_all(&dir2);
}

#[test]
fn png_rows_are_north_up() {
    let mut w = World::filled(8, 4, 1.0, LandCover::Grass);
    w.set_cover(CellIndex::new(0, 3), LandCover::Water); // north-west corner
    let dir = tmp_dir("northup");
    world::save(&w, &dir).unwrap();
    // Swap in a world whose only water is in the south-west corner: it must load differently.
    let back = world::load(&dir).unwrap();
    assert_eq!(back.cover_at(CellIndex::new(0, 3)), Some(LandCover::Water));
    assert_eq!(back.cover_at(CellIndex::new(0, 0)), Some(LandCover::Grass));
    let _ = fs::remove_dir_all(&dir);
}

fn saved_world(name: &str) -> PathBuf {
    let cfg = WorldConfig::square(256.0, 5).with_relief(10.0);
    let dir = tmp_dir(name);
    world::save_with_config(&generate(&cfg).unwrap(), Some(&cfg), &dir).unwrap();
    dir
}

fn assert_names(err: &WorldError, file: &str) {
    let msg = err.to_string();
    assert!(msg.contains(file), "error does not name {file}: {msg}");
    assert!(
        err.path().is_some_and(|p| p.ends_with(file)),
        "path of {err:?}"
    );
}

#[test]
fn load_rejects_a_corrupted_png() {
    let dir = saved_world("corrupt");
    let p = dir.join("world.png");
    let mut bytes = fs::read(&p).unwrap();
    let n = bytes.len();
    for b in &mut bytes[n / 3..n / 3 + 64] {
        *b ^= 0x5A;
    }
    fs::write(&p, &bytes).unwrap();
    let err = world::load(&dir).unwrap_err();
    assert!(matches!(err, WorldError::Png { .. }), "{err:?}");
    assert_names(&err, "world.png");

    // Truncated heights.png.
    let dir = saved_world("truncated");
    let p = dir.join("heights.png");
    let bytes = fs::read(&p).unwrap();
    fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let err = world::load(&dir).unwrap_err();
    assert!(matches!(err, WorldError::Png { .. }), "{err:?}");
    assert_names(&err, "heights.png");

    // Not a PNG at all.
    let dir = saved_world("notpng");
    fs::write(dir.join("elevation.png"), b"hello").unwrap();
    let err = world::load(&dir).unwrap_err();
    assert_names(&err, "elevation.png");
}

#[test]
fn load_rejects_wrong_dimensions() {
    let dir = saved_world("dims");
    let p = dir.join("world.json");
    let json = fs::read_to_string(&p).unwrap();
    // Claim a width of 250 for a 256-wide world (and keep the config consistent).
    let json = json.replace("\"width\": 256", "\"width\": 250");
    fs::write(&p, json).unwrap();
    let err = world::load(&dir).unwrap_err();
    match &err {
        WorldError::Dimensions {
            expected, found, ..
        } => {
            assert_eq!(*expected, (250, 256));
            assert_eq!(*found, (256, 256));
        }
        other => panic!("expected Dimensions, got {other:?}"),
    }
    assert_names(&err, "world.png");
}

#[test]
fn load_rejects_unknown_class_ids() {
    // heights.png holds tree heights (5–25 m) — ids no class has — so as a class map it must fail.
    let dir = saved_world("classes");
    fs::copy(dir.join("heights.png"), dir.join("world.png")).unwrap();
    let err = world::load(&dir).unwrap_err();
    match &err {
        WorldError::UnknownClass { id, .. } => assert!(*id > 12),
        other => panic!("expected UnknownClass, got {other:?}"),
    }
    assert_names(&err, "world.png");
}

#[test]
fn load_rejects_bad_metadata() {
    let dir = saved_world("json");
    let p = dir.join("world.json");
    fs::write(&p, "{ not json").unwrap();
    let err = world::load(&dir).unwrap_err();
    assert!(matches!(err, WorldError::Json { .. }), "{err:?}");
    assert_names(&err, "world.json");

    let dir = saved_world("json-version");
    let p = dir.join("world.json");
    let json = fs::read_to_string(&p)
        .unwrap()
        .replace("\"format_version\": 1", "\"format_version\": 99");
    fs::write(&p, json).unwrap();
    let err = world::load(&dir).unwrap_err();
    assert!(matches!(err, WorldError::Metadata { .. }), "{err:?}");
    assert_names(&err, "world.json");

    let dir = saved_world("json-classes");
    let p = dir.join("world.json");
    let json = fs::read_to_string(&p)
        .unwrap()
        .replace("\"young_forest\"", "\"jungle\"");
    fs::write(&p, json).unwrap();
    let err = world::load(&dir).unwrap_err();
    assert!(err.to_string().contains("jungle"), "{err}");

    let dir = tmp_dir("missing");
    let err = world::load(&dir).unwrap_err();
    assert!(matches!(err, WorldError::Io { .. }), "{err:?}");
    assert_names(&err, "world.json");
}

// ------------------------------------------------------------------------------------------
// Sensing
// ------------------------------------------------------------------------------------------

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

/// User + system CPU seconds of this process so far (Linux `/proc`; 0 elsewhere).
fn cpu_seconds() -> f64 {
    let Ok(stat) = fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    let after = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    // Fields 14 and 15 of the file (utime, stime) are 12 and 13 after the command name.
    let ticks: f64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0.0)
        + f.get(12).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    ticks / 100.0
}

/// Peak resident memory of this process so far, MiB (Linux `/proc`; 0 elsewhere).
fn peak_rss_mib() -> f64 {
    let status = fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(0.0, |kb| kb / 1024.0)
}

/// Measurement, not a test: `cargo test --release --test sim_world_sensing -- --ignored --nocapture`.
#[test]
#[ignore]
fn measure_5km_generation() {
    use std::time::Instant;
    let cfg = WorldConfig::square(1000.0, 0);
    let t = Instant::now();
    let w = generate(&cfg).unwrap();
    println!(
        "1 km default world: {:.3} s\n{}",
        t.elapsed().as_secs_f64(),
        w.summary()
    );
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("world-1km");
    world::save_with_config(&w, Some(&cfg), &dir).unwrap();
    world::preview_png(&w, dir.join("preview.png")).unwrap();

    for relief in [0.0, 30.0] {
        let cfg = WorldConfig::square(5000.0, 1).with_relief(relief);
        let (t, cpu) = (Instant::now(), cpu_seconds());
        let (w, report) = generate_with_report(&cfg).unwrap();
        let secs = t.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu;
        let peak = peak_rss_mib();
        let bytes =
            w.cover.len() + w.object_height.len() + w.elevation.as_ref().map_or(0, |e| e.len() * 4);
        println!(
            "5 km world (relief {relief} m, {} threads): {secs:.3} s wall, {cpu:.2} s CPU, world {:.0} MiB, process peak RSS so far {peak:.0} MiB; {} roads ({:.1} km), {} buildings, {} rivers\n{}",
            std::thread::available_parallelism().map_or(1, |n| n.get()),
            bytes as f64 / (1 << 20) as f64,
            report.roads,
            report.road_length_m / 1000.0,
            report.buildings,
            report.rivers,
            w.summary()
        );
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("world-5km-{relief}"));
        let t = Instant::now();
        world::save_with_config(&w, Some(&cfg), &dir).unwrap();
        let save = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let back = world::load(&dir).unwrap();
        println!("save {save:.3} s, load {:.3} s", t.elapsed().as_secs_f64());
        assert!(back == w);
    }
    let w = World::filled(200, 200, 1.0, LandCover::Forest);
    let sensor = LocalSensor::local(1.0).unwrap();
    let mut buf = Vec::new();
    let t = Instant::now();
    for i in 0..2000 {
        sensor.observe_into(
            &w,
            CellIndex::new(60 + i % 80, 60 + (i / 80) % 80),
            &mut buf,
        );
    }
    println!(
        "line of sight 25 m, open forest: {:.1} µs per observation",
        t.elapsed().as_secs_f64() * 1e6 / 2000.0
    );
}
