//! Property tests of fitam-core's invariants against plain reference implementations.

use std::collections::HashMap;

use fitam_core::config::{
    CameraModel, FitamConfig, FusionConfig, LabelConfig, LabelDenominator, NoWinnerRule,
    PolarConfig,
};
use fitam_core::label::{CellObservation, LocalCostmap, label_bin};
use fitam_core::{CellIndex, KalmanGrid, Measurement, PolarGeometry};
use proptest::prelude::*;

const W: usize = 48;
const H: usize = 40;

fn small_polar(slices: usize) -> PolarConfig {
    PolarConfig {
        range_edges: heapless::Vec::from_slice(&[3.0, 9.0, 17.0, 30.0]).unwrap(),
        slice_width: std::f32::consts::TAU / slices as f32,
        camera: CameraModel::Panorama,
    }
}

/// One step of a random belief history.
#[derive(Debug, Clone)]
enum Op {
    Local {
        x: i32,
        y: i32,
        cost: f32,
    },
    Frame {
        rx: i32,
        ry: i32,
        yaw: f32,
        z: Vec<f32>,
        r: Vec<f32>,
    },
    Noise,
    Move {
        dx: i32,
        dy: i32,
    },
}

fn op() -> impl Strategy<Value = Op> {
    let cost = prop_oneof![4 => 0.0f32..12.0, 1 => Just(f32::INFINITY)];
    prop_oneof![
        3 => (-40i32..40, -40i32..40, cost).prop_map(|(x, y, cost)| Op::Local { x, y, cost }),
        3 => (-40i32..40, -40i32..40, -10.0f32..10.0, prop::collection::vec(0.0f32..10.0, 24), prop::collection::vec(prop_oneof![Just(0.0f32), 0.0f32..2.0], 24))
            .prop_map(|(rx, ry, yaw, z, r)| Op::Frame { rx, ry, yaw, z, r }),
        3 => Just(Op::Noise),
        1 => (-20i32..20, -20i32..20).prop_map(|(dx, dy)| Op::Move { dx, dy }),
    ]
}

/// The eager, obviously-correct model: a map of world cell → (mean, variance, frozen), Q added
/// to every cell on every step, cells outside the window forgotten.
struct Reference {
    fusion: FusionConfig,
    origin: CellIndex,
    cells: HashMap<(i32, i32), (f32, f64, bool)>,
}

impl Reference {
    fn get(&self, x: i32, y: i32) -> (f32, f64, bool) {
        *self.cells.get(&(x, y)).unwrap_or(&(
            self.fusion.initial_mean,
            self.fusion.initial_variance as f64,
            false,
        ))
    }
    fn inside(&self, x: i32, y: i32) -> bool {
        (0..W as i32).contains(&(x - self.origin.x)) && (0..H as i32).contains(&(y - self.origin.y))
    }
}

fn run_ops(ops: &[Op]) -> Result<(), TestCaseError> {
    let fusion = FusionConfig {
        process_noise: 0.01,
        ..FusionConfig::default()
    };
    let geo = PolarGeometry::new(&small_polar(8), 1.0).unwrap();
    let origin = CellIndex::new(-24, -20);
    let mut grid = Box::new(KalmanGrid::<W, H>::new(fusion, origin).unwrap());
    let mut reference = Reference {
        fusion,
        origin,
        cells: HashMap::new(),
    };
    // Every cell in the window at the start, to track all of them.
    for op in ops {
        match op {
            &Op::Local { x, y, cost } => {
                let stored = grid.observe_local(CellIndex::new(x, y), cost).unwrap();
                prop_assert_eq!(stored, reference.inside(x, y));
                if stored {
                    reference.cells.insert((x, y), (cost, 0.0, true));
                }
            }
            Op::Frame { rx, ry, yaw, z, r } => {
                let ms: Vec<Measurement> = z
                    .iter()
                    .zip(r)
                    .map(|(&cost, &variance)| Measurement {
                        cost,
                        variance,
                        class: 0,
                    })
                    .collect();
                let robot = CellIndex::new(*rx, *ry);
                grid.fuse_frame(&geo, robot, *yaw, &ms).unwrap();
                for s in 0..geo.slice_count() {
                    for b in 0..geo.bin_count() {
                        let m = ms[s * geo.bin_count() + b];
                        for c in geo.swath(robot, *yaw, s, b).unwrap().cells() {
                            if !reference.inside(c.x, c.y) {
                                continue;
                            }
                            let (x, p, frozen) = reference.get(c.x, c.y);
                            if frozen {
                                continue;
                            }
                            let k = if p + m.variance as f64 > 0.0 {
                                p / (p + m.variance as f64)
                            } else {
                                0.0
                            };
                            let nx = if x.is_infinite() {
                                x
                            } else {
                                x + k as f32 * (m.cost - x)
                            };
                            reference
                                .cells
                                .insert((c.x, c.y), (nx, (1.0 - k) * p, false));
                        }
                    }
                }
            }
            Op::Noise => {
                grid.process_noise_step();
                // Eager: Q on every unfrozen cell of the window, including untouched ones.
                for y in reference.origin.y..reference.origin.y + H as i32 {
                    for x in reference.origin.x..reference.origin.x + W as i32 {
                        let (m, p, frozen) = reference.get(x, y);
                        if !frozen {
                            reference
                                .cells
                                .insert((x, y), (m, p + fusion.process_noise as f64, false));
                        }
                    }
                }
            }
            &Op::Move { dx, dy } => {
                let new = reference.origin.offset(dx, dy);
                grid.move_window(new);
                reference.origin = new;
                let (o, cells) = (reference.origin, std::mem::take(&mut reference.cells));
                reference.cells = cells
                    .into_iter()
                    .filter(|&((x, y), _)| {
                        (0..W as i32).contains(&(x - o.x)) && (0..H as i32).contains(&(y - o.y))
                    })
                    .collect();
                // Cells entering the window start fresh at this step's variance.
                for y in o.y..o.y + H as i32 {
                    for x in o.x..o.x + W as i32 {
                        reference.cells.entry((x, y)).or_insert((
                            fusion.initial_mean,
                            fusion.initial_variance as f64,
                            false,
                        ));
                    }
                }
            }
        }
    }
    // Compare every cell of the window.
    for y in reference.origin.y..reference.origin.y + H as i32 {
        for x in reference.origin.x..reference.origin.x + W as i32 {
            let e = grid.estimate(CellIndex::new(x, y)).unwrap();
            let (m, p, frozen) = reference.get(x, y);
            prop_assert!(
                e.variance.is_finite() && e.variance >= 0.0,
                "variance {} at ({x},{y})",
                e.variance
            );
            prop_assert_eq!(e.local, frozen, "frozen flag at ({},{})", x, y);
            if frozen {
                prop_assert_eq!(e.variance, 0.0);
                prop_assert!(
                    e.mean == m,
                    "frozen cell ({x},{y}) changed: {} vs {m}",
                    e.mean
                );
            } else {
                prop_assert!(
                    (e.variance as f64 - p).abs() <= 1e-4 * (1.0 + p),
                    "P at ({x},{y}): {} vs {p}",
                    e.variance
                );
                prop_assert!(
                    (m.is_infinite() && e.mean == m)
                        || (e.mean - m).abs() <= 1e-3 * (1.0 + m.abs()),
                    "x at ({x},{y}): {} vs {m}",
                    e.mean
                );
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The lazy, circular grid equals an eager per-cell model; variances stay finite and ≥ 0,
    /// and frozen cells never change, under any history.
    #[test]
    fn kalman_grid_matches_eager_reference(ops in prop::collection::vec(op(), 1..40)) {
        run_ops(&ops)?;
    }

    /// The swath iterator yields exactly the cells of a brute-force mask of the membership
    /// predicate, for any pose, heading, slice width and bin.
    #[test]
    fn swath_cells_equal_brute_force_mask(
        ox in -1000i32..1000, oy in -1000i32..1000, yaw in -20.0f32..20.0,
        slices in prop_oneof![Just(1usize), Just(2), Just(3), 1usize..64],
        bin in 0usize..3,
    ) {
        let geo = PolarGeometry::new(&small_polar(slices), 1.0).unwrap();
        let o = CellIndex::new(ox, oy);
        for slice in 0..slices.min(4) {
            let sw = geo.swath(o, yaw, slice, bin).unwrap();
            let mut yielded: Vec<(i32, i32)> = sw.cells().map(|c| (c.x, c.y)).collect();
            let n = yielded.len();
            yielded.sort_unstable();
            yielded.dedup();
            prop_assert_eq!(yielded.len(), n, "duplicates");
            let mut mask = Vec::new();
            for dy in -31..=31 {
                for dx in -31..=31 {
                    if sw.contains(o.offset(dx, dy)) {
                        mask.push((ox + dx, oy + dy));
                    }
                }
            }
            mask.sort_unstable();
            prop_assert_eq!(yielded, mask);
        }
    }

    /// The predicate agrees with range and atan2 bearing for every cell not within a hair of a
    /// boundary, and a full panorama's slices partition the ring.
    #[test]
    fn swath_predicate_is_the_polar_rule(yaw in -20.0f32..20.0, slices in 1usize..40) {
        let cfg = small_polar(slices);
        let geo = PolarGeometry::new(&cfg, 1.0).unwrap();
        let o = CellIndex::new(0, 0);
        let width = std::f64::consts::TAU / slices as f64;
        for dy in -31i32..=31 {
            for dx in -31i32..=31 {
                let r = ((dx * dx + dy * dy) as f64).sqrt();
                let owners: Vec<(usize, usize)> = (0..slices)
                    .flat_map(|s| (0..3).map(move |b| (s, b)))
                    .filter(|&(s, b)| geo.swath(o, yaw, s, b).unwrap().contains(CellIndex::new(dx, dy)))
                    .collect();
                let in_ring = (dx, dy) != (0, 0) && (3.0..30.0).contains(&r);
                prop_assert_eq!(owners.len(), usize::from(in_ring), "cell ({},{}) owners {:?}", dx, dy, owners);
                if !in_ring {
                    continue;
                }
                let bearing = (dy as f64).atan2(dx as f64);
                // Clockwise angle from the left edge.
                let off = (yaw as f64 - bearing).rem_euclid(std::f64::consts::TAU);
                let frac = off / width;
                if (frac - frac.round()).abs() * width < 1e-4 || slices == 1 {
                    continue;
                }
                let bin = cfg.range_edges.windows(2).position(|e| r >= e[0] as f64 && r < e[1] as f64).unwrap();
                prop_assert_eq!(owners[0], (frac.floor() as usize, bin), "cell ({},{})", dx, dy);
            }
        }
    }

    /// The label rule equals a plain transcription of the reference's `reduce_speed_to_class`.
    #[test]
    fn label_rule_equals_reference(
        seed_cells in prop::collection::vec((0u8..6, 0.0f32..1.0), 64 * 64),
        yaw in -7.0f32..7.0, slice in 0usize..32, bin in 0usize..3,
        observed_only in any::<bool>(), no_label in any::<bool>(),
        rho in 0.05f32..0.6, min_weight in 0.0f32..0.6,
    ) {
        // A 64 × 64 local map centred on the robot; cells beyond it are outside the map.
        const COSTS: [f32; 6] = [0.2, 0.333, 0.5, 2.0, 10.0, f32::INFINITY];
        struct Map(Vec<Option<f32>>);
        impl LocalCostmap for Map {
            fn observation(&self, c: CellIndex) -> Option<CellObservation> {
                if c.x.abs() >= 32 || c.y.abs() >= 32 { return None; }
                Some(match self.0[((c.y + 32) * 64 + c.x + 32) as usize] {
                    Some(v) => CellObservation::Known(v),
                    None => CellObservation::Unknown,
                })
            }
        }
        let map = Map(seed_cells.iter().map(|&(k, u)| (u < 0.6).then(|| COSTS[k as usize])).collect());
        let cfg = FitamConfig {
            polar: small_polar(32),
            label: LabelConfig {
                min_class_fraction: rho,
                min_weight,
                denominator: if observed_only { LabelDenominator::ObservedCells } else { LabelDenominator::AllCells },
                no_winner: if no_label { NoWinnerRule::NoLabel } else { NoWinnerRule::SlowestClass },
            },
            ..FitamConfig::default()
        };
        let geo = PolarGeometry::new(&cfg.polar, 1.0).unwrap();
        let sw = geo.swath(CellIndex::new(0, 0), yaw, slice, bin).unwrap();
        let got = label_bin(&sw, &map, &cfg.classes, &cfg.label).unwrap();

        // Reference: speeds, clip, digitize, walk classes from the fastest.
        let edges = [0.0f64, 1.1, 3.5, 5.0];
        let mut n = 0usize;
        let mut classes = Vec::new();
        for dy in -31..=31 {
            for dx in -31..=31 {
                let c = CellIndex::new(dx, dy);
                if !sw.contains(c) { continue; }
                match map.observation(c) {
                    None => {}
                    Some(CellObservation::Unknown) => n += 1,
                    Some(CellObservation::Known(cost)) => {
                        n += 1;
                        let v = if cost.is_infinite() { 0.0 } else { 1.0 / cost as f64 };
                        let v = v.clamp(edges[0] + 1e-6, edges[3] - 1e-6);
                        classes.push(edges.iter().filter(|&&e| e <= v).count() - 1);
                    }
                }
            }
        }
        let expected = if n == 0 {
            None
        } else {
            let weight = classes.len() as f64 / n as f64;
            if weight < min_weight as f64 || classes.is_empty() {
                None
            } else {
                let denom = if observed_only { classes.len() } else { n } as f64;
                let winner = (0..3).rev().find(|&c| classes.iter().filter(|&&k| k == c).count() as f64 / denom >= rho as f64);
                match (winner, no_label) {
                    (Some(c), _) => Some((c as u8, weight)),
                    (None, false) => Some((0, weight)),
                    (None, true) => None,
                }
            }
        };
        let got = got.map(|l| (l.class, l.weight as f64));
        match (got, expected) {
            (Some((gc, gw)), Some((ec, ew))) => {
                prop_assert_eq!(gc, ec);
                prop_assert!((gw - ew).abs() < 1e-6);
            }
            (g, e) => prop_assert_eq!(g.is_none(), e.is_none(), "got {:?} expected {:?}", g, e),
        }
    }
}
