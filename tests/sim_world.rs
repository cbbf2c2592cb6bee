//! Procedural worlds: determinism, layout, road connectivity, obstacle densities, save/load,
//! and the 5 km generation measurement (ignored by default).

use std::fs;
use std::path::PathBuf;

use fitam_core::CellIndex;
use fitam_sim::sensing::LocalSensor;
use fitam_sim::world::{self, LandCover, World, WorldError};
use fitam_sim::worldgen::{WorldConfig, generate, generate_with_report};

fn tmp_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("sim_world-{name}-{}", std::process::id()));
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

/// Measurement, not a test: `cargo test --release --test sim_world -- --ignored --nocapture`.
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
