//! Writing the node's fused map (512 × 512: planning cost, variance and Nav2 byte per cell)
//! from its Kalman grid, as `fitam run` does for every published map. The grid is a robot's
//! after a few frames: its 25 m local disk frozen at the classes' costs, the far field of six
//! frames fused around it, the rest of the window the prior. A second case gives every cell its
//! own confident cost (no two bytes alike), the worst case for the map's byte cache.
//!
//! ```text
//! cargo bench -p fitam-core-benches --bench map_write
//! ```

use criterion::{Criterion, criterion_group, criterion_main};
use fitam_core::config::FitamConfig;
use fitam_core::message::{FusedMap, MapStamp};
use fitam_core::{CellIndex, KalmanGrid, PolarGeometry};

const SIDE: usize = 512;
type Grid = KalmanGrid<SIDE, SIDE>;
type Map = FusedMap<SIDE, SIDE>;

fn grid(cfg: &FitamConfig) -> Box<Grid> {
    Grid::new_boxed(cfg.fusion, CellIndex::new(-256, -256)).unwrap()
}

/// A robot's grid: six frames 20 m apart along x, each with its local disk.
fn driven(cfg: &FitamConfig) -> Box<Grid> {
    let mut g = grid(cfg);
    let geometry = PolarGeometry::new(&cfg.polar, cfg.map.resolution).unwrap();
    let n = geometry.slice_count() * geometry.bin_count();
    let costs = [0.2f32, 0.5, 2.0];
    for f in 0..6i32 {
        let robot = CellIndex::new(-50 + 20 * f, 0);
        let ms: Vec<_> = (0..n)
            .map(|k| {
                let p = [0.2, 0.3, 0.5].map(|v: f32| v + 0.01 * ((k as i32 + f) % 7) as f32);
                let s: f32 = p.iter().sum();
                cfg.classes
                    .decode(&p.map(|v| v / s), cfg.classes.variance_model)
                    .unwrap()
            })
            .collect();
        g.fuse_frame(&geometry, robot, 0.3 * f as f32, &ms).unwrap();
        for dy in -25i32..=25 {
            for dx in -25i32..=25 {
                if dx * dx + dy * dy <= 625 {
                    let c = costs[((dx + dy).rem_euclid(3)) as usize];
                    g.observe_local(robot.offset(dx, dy), c).unwrap();
                }
            }
        }
        g.process_noise_step();
    }
    g
}

/// Every cell local, each with its own cost.
fn distinct(cfg: &FitamConfig) -> Box<Grid> {
    let mut g = grid(cfg);
    for y in -256..256i32 {
        for x in -256..256i32 {
            let c = 0.3 + (x * 512 + y) as f32 * 1e-5;
            g.observe_local(CellIndex::new(x, y), c.abs()).unwrap();
        }
    }
    g
}

fn map_write(c: &mut Criterion) {
    let cfg = FitamConfig::default();
    let stamp = MapStamp {
        seq: 1,
        stamp_ns: 1,
        model_id: 1,
        resolution_m: cfg.map.resolution,
        byte_min_cost: 1.0 / cfg.robot_max_speed,
        byte_max_cost: 10.0,
    };
    // A zeroed map, filled over and over (as a reused shared-memory sample is).
    let mut map: Box<Map> = Box::new(Map::zeroed());
    for (name, g) in [("driven", driven(&cfg)), ("distinct", distinct(&cfg))] {
        c.bench_function(&format!("map_write/512x512_{name}"), |b| {
            b.iter(|| map.fill_from_grid(&g, stamp))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4));
    targets = map_write
}
criterion_main!(benches);
