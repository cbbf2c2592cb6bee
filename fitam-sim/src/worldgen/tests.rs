use super::noise::{Coarse, Fbm, lower_quantile};
use super::water::chamfer;
use super::*;

fn small(seed: u64) -> WorldConfig {
    WorldConfig::square(384.0, seed)
}

#[test]
fn noise_row_matches_point_samples() {
    let f = Fbm::new(7, 1, 123.0, 5, 1.0);
    let mut row = vec![0.0f32; 300];
    f.add_row(17.0, &mut row);
    for (x, v) in row.iter().enumerate() {
        assert_eq!(v.to_bits(), f.sample(x as f32, 17.0).to_bits(), "x = {x}");
    }
    assert!(row.iter().all(|v| v.abs() <= 1.0));
    let spread = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max)
        - row.iter().cloned().fold(f32::INFINITY, f32::min);
    assert!(spread > 0.05, "noise is flat: {spread}");
}

#[test]
fn coarse_rows_match_point_values_and_the_noise_at_lattice_points() {
    let f = Fbm::new(3, 2, 200.0, 4, 1.0);
    let c = Coarse::new(&f, 203, 50, 6);
    let mut row = vec![0.0f32; 203];
    for y in [0, 5, 6, 49] {
        c.row(y, &mut row);
        for (x, v) in row.iter().enumerate() {
            assert_eq!(v.to_bits(), c.at(x, y).to_bits(), "({x}, {y})");
        }
    }
    assert_eq!(c.at(12, 18), f.sample(12.0, 18.0));
    assert!((c.at(13, 19) - f.sample(13.0, 19.0)).abs() < 0.02);
    assert_eq!(Coarse::step_for(400.0, 5, 1.0, 8), 6);
    assert_eq!(Coarse::step_for(80.0, 3, 5.0, 8), 1);
}

#[test]
fn banded_chamfer_equals_the_whole_grid_transform() {
    let mut cfg = small(8);
    cfg.height = 700; // several bands
    cfg.water.lake_fraction = 0.08;
    let mut g = Gen::new(&cfg);
    g.base_pass();
    g.rivers();
    let cap_cells = 30;
    let banded = g.water_distance(cap_cells);
    let mut whole: Vec<u16> = g
        .world
        .cover
        .iter()
        .map(|c| if *c == LandCover::Water { 0 } else { u16::MAX })
        .collect();
    chamfer(&mut whole, g.w, g.h, cap_cells as u16 * 3);
    assert!(banded == whole, "banded chamfer differs");
    assert!(banded.iter().any(|&v| v > 0 && v < u16::MAX));
    // 3-4 chamfer: a straight run of k cells from water is 3k.
    let i = (0..banded.len() - 1).find(|&i| banded[i] == 0 && banded[i + 1] == 3);
    assert!(i.is_some());
}

#[test]
fn quantiles() {
    let s: Vec<f32> = (0..100).map(|i| i as f32).collect();
    assert_eq!(lower_quantile(&s, 0.0), f32::NEG_INFINITY);
    assert_eq!(lower_quantile(&s, 1.0), f32::INFINITY);
    assert_eq!(lower_quantile(&s, 0.3), 30.0);
    assert_eq!(
        s.iter().filter(|&&v| v < lower_quantile(&s, 0.3)).count(),
        30
    );
}

#[test]
fn result_does_not_depend_on_thread_count() {
    let cfg = small(11).with_relief(20.0);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let three = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    let a = one.install(|| generate(&cfg)).unwrap();
    let b = three.install(|| generate(&cfg)).unwrap();
    assert!(a == b, "world differs between 1 and 3 threads");
}

#[test]
fn invalid_configs_are_rejected_with_the_field() {
    type Mutation = Box<dyn Fn(&mut WorldConfig)>;
    let cases: Vec<(&str, Mutation)> = vec![
        ("width", Box::new(|c| c.width = 3)),
        ("resolution", Box::new(|c| c.resolution = f32::NAN)),
        (
            "land.woodland_fraction",
            Box::new(|c| c.land.woodland_fraction = 1.5),
        ),
        (
            "roads.main_width_m",
            Box::new(|c| c.roads.main_width_m = (6.0, 5.0)),
        ),
        (
            "obstacles[0].parent",
            Box::new(|c| c.obstacles[0].parent = LandCover::Road),
        ),
        (
            "obstacles[2].length_m",
            Box::new(|c| c.obstacles[2].length_m = 0.0),
        ),
        (
            "relief.amplitude_m",
            Box::new(|c| c.relief.amplitude_m = -1.0),
        ),
    ];
    for (field, mutate) in cases {
        let mut cfg = WorldConfig::default();
        mutate(&mut cfg);
        match generate(&cfg) {
            Err(WorldError::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
            other => panic!(
                "{field}: expected InvalidConfig, got {:?}",
                other.map(|_| ())
            ),
        }
    }
    assert!(WorldConfig::default().validate().is_ok());
}

#[test]
fn config_json_round_trip_and_defaults() {
    let cfg = WorldConfig::square(2000.0, 99).with_relief(12.5);
    let json = serde_json::to_string(&cfg).unwrap();
    let back: WorldConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cfg);
    let partial: WorldConfig =
        serde_json::from_str(r#"{"width": 512, "height": 300, "seed": 4}"#).unwrap();
    assert_eq!((partial.width, partial.height, partial.seed), (512, 300, 4));
    assert_eq!(partial.obstacles, ObstacleRule::reference_rules());
    assert!(serde_json::from_str::<WorldConfig>(r#"{"widht": 5}"#).is_err());
}

#[test]
fn obstacle_counts_follow_the_density_formula() {
    let (world, report) = generate_with_report(&small(5)).unwrap();
    assert_eq!(
        report.obstacles.len(),
        ObstacleRule::reference_rules().len()
    );
    for (stat, rule) in report.obstacles.iter().zip(ObstacleRule::reference_rules()) {
        let expected = (stat.parent_cells as f64 * rule.density_per_m2 as f64).floor() as usize;
        assert_eq!(stat.count, expected, "{:?} on {:?}", rule.kind, rule.parent);
    }
    // Forest trees exist and have forest heights.
    let forest_trees = report.obstacles[3].count;
    assert!(forest_trees > 50, "{forest_trees}");
    let tall = world
        .cover
        .iter()
        .zip(&world.object_height)
        .filter(|(c, h)| **c == LandCover::Tree && **h >= 16)
        .count();
    assert!(tall > 0, "no tree taller than young-forest trees");
    for (c, h) in world.cover.iter().zip(&world.object_height) {
        match c {
            LandCover::Tree => assert!((5..=25).contains(h), "tree height {h}"),
            LandCover::Bush => assert!((1..=2).contains(h), "bush height {h}"),
            LandCover::Rock => assert!((1..=2).contains(h), "rock height {h}"),
            LandCover::FallenTree => assert_eq!(*h, 1),
            LandCover::Building => assert!((5..=15).contains(h), "building height {h}"),
            _ => assert_eq!(*h, 0, "{c:?} has an object height"),
        }
    }
}

#[test]
fn obstacle_footprints_cover_at_least_the_plus() {
    // One forest tree in a forest world: radius max(1, round(0.85/2)) = 1 → 5 cells.
    let mut cfg = small(3);
    cfg.land.woodland_fraction = 1.0;
    cfg.land.clearing_share = 0.0;
    cfg.land.young_forest_share = 0.0;
    cfg.water.lake_fraction = 0.0;
    cfg.water.rivers_per_km = 0.0;
    cfg.roads.towns_per_km2 = 0.0;
    cfg.roads.branches_per_km2 = 0.0;
    cfg.roads.through_roads_per_km = 0.0;
    cfg.buildings.density = 0.0;
    cfg.obstacles = vec![ObstacleRule {
        density_per_m2: 1.5 / (384.0 * 384.0),
        ..ObstacleRule::reference_rules()[3].clone()
    }];
    let (world, report) = generate_with_report(&cfg).unwrap();
    assert_eq!(report.roads, 0);
    assert_eq!(report.obstacles[0].count, 1);
    let trees: Vec<usize> = (0..world.cell_count())
        .filter(|&i| world.cover[i] == LandCover::Tree)
        .collect();
    // A plus of 5 cells, fewer only where it is clipped by the world edge.
    assert!((3..=5).contains(&trees.len()), "{} tree cells", trees.len());
    let plus = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)];
    let centre = trees.iter().map(|&i| world.cell_of(i)).find(|c| {
        plus.iter().all(|&(dx, dy)| {
            let n = c.offset(dx, dy);
            !world.contains(n) || world.cover_at(n) == Some(LandCover::Tree)
        })
    });
    assert!(centre.is_some(), "tree cells do not form a plus");
}
