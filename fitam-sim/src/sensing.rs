//! Local sensing: the cells a robot observes around itself (its lidar / local costmap), with
//! their true cost.
//!
//! A disk of radius `R` holds the cells whose centre offset `(dx, dy)` from the robot cell
//! satisfies `res · √(dx² + dy²) ≤ R` (the reference's inclusive rule). Cells outside the world
//! are skipped. Three models ([`OcclusionModel`]):
//!
//! - **Line of sight** (default). A cell is seen when the segment from the robot cell's centre to
//!   its centre meets no occluding cell ([`LandCover::occludes`]) strictly between the two: the
//!   robot's own cell never occludes, and the first occluder on a ray is itself seen. "Meets"
//!   means the segment passes through the cell's **interior** (an exact integer traversal,
//!   Amanatides–Woo with exact tie handling): where the segment passes exactly through a grid
//!   corner it steps diagonally and touches neither side cell, so the rule is symmetric
//!   (A sees B ⇔ B sees A) and a ray along a diagonal is only blocked by cells on the diagonal.
//!   Water does not occlude; terrain relief and object heights are ignored (a 2-D rule, as the
//!   reference's).
//! - **Wedge**: the reference's model (`local_observe_occlusions`, reference §6): 45 overlapping
//!   wedges with start angles a = k·2π/45, each the disk cells with yaw in
//!   [a − 0.05, a + 2π/45 + 0.05] (wrapping around 0, as the reference's mirrored masks do),
//!   sorted by distance (ties by yaw, then offset); cells outside the world are dropped from the
//!   wedge (the reference's `_shift_swath`); if the k-th remaining cell is the first occluder,
//!   the first min(n, k + 4) cells are visible, else all. A cell is seen if it is visible in any
//!   wedge; the robot cell is always seen and belongs to no wedge (as in the reference, whose
//!   wedge masks never contain the centre).
//! - **None**: the whole disk (perfect vision).
//!
//! Build a [`LocalSensor`] once per (radius, resolution, model) — it precomputes the disk, the
//! ray of every disk cell and the wedge tables — and call [`LocalSensor::observe_into`] every
//! replanning step; [`observe_local`] and [`perfect_vision`] are one-shot conveniences.

use std::f64::consts::TAU;

use fitam_core::CellIndex;
use serde::{Deserialize, Serialize};

use crate::world::{LandCover, World};

/// Radius of the local observation, metres (reference `observation_radius`).
pub const LOCAL_RADIUS_M: f32 = 25.0;
/// Default radius of [`perfect_vision`], metres.
pub const PERFECT_VISION_RADIUS_M: f32 = 100.0;
/// Wedges of the reference model.
pub const WEDGE_COUNT: usize = 45;
/// Angular overlap added on each side of a wedge, radians.
pub const WEDGE_OVERLAP_RAD: f64 = 0.05;
/// Cells after the first occluder still visible in a wedge.
pub const WEDGE_EXTRA_CELLS: usize = 3;
/// Largest disk radius a sensor accepts, cells.
pub const MAX_RADIUS_CELLS: f32 = 1000.0;

/// How occlusion is decided (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OcclusionModel {
    /// Exact ray casting on the grid (default).
    #[default]
    LineOfSight,
    /// The reference's 45 wedges cut after the first occluder + 3 cells.
    Wedge,
    /// No occlusion: the full disk.
    None,
}

/// Invalid sensor parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    /// Radius not finite, negative, or more than [`MAX_RADIUS_CELLS`] cells.
    #[error(
        "sensor radius {radius_m} m at {resolution} m/cell is not in [0, {MAX_RADIUS_CELLS}] cells"
    )]
    Radius {
        /// Requested radius, metres.
        radius_m: f32,
        /// Resolution, metres per cell.
        resolution: f32,
    },
    /// Resolution not finite and positive.
    #[error("resolution {0} m is not finite and positive")]
    Resolution(f32),
}

/// A precomputed local sensor.
#[derive(Debug, Clone)]
pub struct LocalSensor {
    radius_m: f32,
    resolution: f32,
    model: OcclusionModel,
    /// Disk offsets sorted by (distance², yaw); `disk[0]` is (0, 0).
    disk: Vec<(i16, i16)>,
    /// Line of sight, as shadows: blocker `b` (an offset some ray passes through) hides the
    /// disk cells `shadow[shadow_start[b]..shadow_start[b + 1]]` when it occludes — exactly
    /// the targets whose ray from the robot passes through its interior. An observation scans
    /// the blockers and marks the shadows of the occluding ones, so its cost is one lookup per
    /// disk cell plus the shadows of the occluders actually present.
    blockers: Vec<(i16, i16)>,
    shadow_start: Vec<u32>,
    shadow: Vec<u32>,
    /// Wedge model: per wedge, indices into `disk`, sorted by distance.
    wedges: Vec<Vec<u32>>,
    /// Radius in whole cells (bounding half-width of the disk).
    reach: i32,
}

impl LocalSensor {
    /// A sensor of radius `radius_m` for worlds of `resolution` m/cell.
    pub fn new(radius_m: f32, resolution: f32, model: OcclusionModel) -> Result<Self, SensorError> {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(SensorError::Resolution(resolution));
        }
        let r_cells = radius_m / resolution;
        if !(radius_m.is_finite() && radius_m >= 0.0 && r_cells <= MAX_RADIUS_CELLS) {
            return Err(SensorError::Radius {
                radius_m,
                resolution,
            });
        }
        let reach = r_cells.floor() as i32 + 1;
        let (r, res) = (radius_m as f64, resolution as f64);
        let mut disk: Vec<(i16, i16)> = Vec::new();
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let d2 = (dx * dx + dy * dy) as f64;
                if d2 * res * res <= r * r {
                    disk.push((dx as i16, dy as i16));
                }
            }
        }
        disk.sort_by(|a, b| {
            let (da, db) = (dist2(*a), dist2(*b));
            da.cmp(&db).then(yaw(*a).total_cmp(&yaw(*b))).then(a.cmp(b))
        });
        let reach = disk
            .iter()
            .map(|&(x, y)| (x as i32).abs().max((y as i32).abs()))
            .max()
            .unwrap_or(0);

        let (mut blockers, mut shadow_start, mut shadow) = (Vec::new(), Vec::new(), Vec::new());
        if model == OcclusionModel::LineOfSight {
            // (blocker offset, target disk index) for every cell of every ray, grouped by
            // blocker (in order of distance), targets in disk order.
            let side = 2 * reach as usize + 1;
            let sq = |x: i32, y: i32| (y + reach) as usize * side + (x + reach) as usize;
            let mut per_cell: Vec<Vec<u32>> = vec![Vec::new(); side * side];
            for (t, &(dx, dy)) in disk.iter().enumerate() {
                traverse_between(dx as i32, dy as i32, |x, y| {
                    per_cell[sq(x, y)].push(t as u32)
                });
            }
            let mut order: Vec<(i16, i16)> = Vec::new();
            for y in -reach..=reach {
                for x in -reach..=reach {
                    if !per_cell[sq(x, y)].is_empty() {
                        order.push((x as i16, y as i16));
                    }
                }
            }
            order.sort_by(|a, b| {
                dist2(*a)
                    .cmp(&dist2(*b))
                    .then(yaw(*a).total_cmp(&yaw(*b)))
                    .then(a.cmp(b))
            });
            for (x, y) in order {
                shadow_start.push(shadow.len() as u32);
                shadow.extend_from_slice(&per_cell[sq(x as i32, y as i32)]);
                blockers.push((x, y));
            }
            shadow_start.push(shadow.len() as u32);
        }

        let mut wedges = Vec::new();
        if model == OcclusionModel::Wedge {
            let width = TAU / WEDGE_COUNT as f64;
            let half = width / 2.0 + WEDGE_OVERLAP_RAD;
            for k in 0..WEDGE_COUNT {
                let centre = k as f64 * width + width / 2.0;
                let cells: Vec<u32> = disk
                    .iter()
                    .enumerate()
                    .skip(1) // the robot cell belongs to no wedge
                    .filter(|(_, off)| {
                        let d = (yaw(**off) - centre).rem_euclid(TAU);
                        d.min(TAU - d) <= half + 1e-12
                    })
                    .map(|(i, _)| i as u32)
                    .collect();
                wedges.push(cells); // `disk` order = distance order
            }
        }

        Ok(Self {
            radius_m,
            resolution,
            model,
            disk,
            blockers,
            shadow_start,
            shadow,
            wedges,
            reach,
        })
    }

    /// The reference's default: 25 m, line of sight.
    pub fn local(resolution: f32) -> Result<Self, SensorError> {
        Self::new(LOCAL_RADIUS_M, resolution, OcclusionModel::LineOfSight)
    }

    /// Radius, metres.
    pub fn radius_m(&self) -> f32 {
        self.radius_m
    }

    /// Resolution the sensor was built for, m/cell.
    pub fn resolution(&self) -> f32 {
        self.resolution
    }

    /// Occlusion model.
    pub fn model(&self) -> OcclusionModel {
        self.model
    }

    /// The disk's cell offsets `(dx, dy)`, sorted by distance; the first is `(0, 0)`.
    pub fn disk_offsets(&self) -> &[(i16, i16)] {
        &self.disk
    }

    /// The cells observed from `robot`, with their true cost, in order of distance.
    pub fn observe(&self, world: &World, robot: CellIndex) -> Vec<(CellIndex, f32)> {
        let mut out = Vec::with_capacity(self.disk.len());
        self.observe_into(world, robot, &mut out);
        out
    }

    /// Like [`LocalSensor::observe`], into `out` (cleared first) so a loop can reuse one buffer.
    ///
    /// # Panics
    /// If the world's resolution differs from the sensor's.
    pub fn observe_into(&self, world: &World, robot: CellIndex, out: &mut Vec<(CellIndex, f32)>) {
        out.clear();
        self.visit(world, robot, |cell, i| {
            out.push((cell, world.cover[i].cost()))
        });
    }

    /// The observed cells only (no costs), into `out` (cleared first).
    pub fn visible_cells_into(&self, world: &World, robot: CellIndex, out: &mut Vec<CellIndex>) {
        out.clear();
        self.visit(world, robot, |cell, _| out.push(cell));
    }

    /// Calls `f(cell, row-major index)` for every observed cell, in order of distance.
    fn visit(&self, world: &World, robot: CellIndex, mut f: impl FnMut(CellIndex, usize)) {
        assert!(
            (world.resolution - self.resolution).abs() <= 1e-6 * self.resolution,
            "LocalSensor built for {} m cells used on a {} m world",
            self.resolution,
            world.resolution
        );
        let (w, h) = (world.width as i64, world.height as i64);
        let (rx, ry) = (robot.x as i64, robot.y as i64);
        let reach = self.reach as i64;
        let inside_all = rx - reach >= 0 && ry - reach >= 0 && rx + reach < w && ry + reach < h;
        let index = |dx: i16, dy: i16| -> Option<usize> {
            let (x, y) = (rx + dx as i64, ry + dy as i64);
            (inside_all || (x >= 0 && y >= 0 && x < w && y < h)).then(|| (y * w + x) as usize)
        };
        let cell = |dx: i16, dy: i16| CellIndex::new(robot.x + dx as i32, robot.y + dy as i32);
        let cover = &world.cover;
        match self.model {
            OcclusionModel::None => {
                for &(dx, dy) in &self.disk {
                    if let Some(i) = index(dx, dy) {
                        f(cell(dx, dy), i);
                    }
                }
            }
            OcclusionModel::LineOfSight => {
                // Cells outside the world never occlude (only matters for a robot outside it:
                // the world is convex, so a ray between in-world cells stays inside).
                let mut hidden = vec![0u64; self.disk.len().div_ceil(64)];
                for (b, &(dx, dy)) in self.blockers.iter().enumerate() {
                    if index(dx, dy).is_some_and(|i| cover[i].occludes()) {
                        let shadow = &self.shadow
                            [self.shadow_start[b] as usize..self.shadow_start[b + 1] as usize];
                        for &t in shadow {
                            hidden[t as usize / 64] |= 1 << (t % 64);
                        }
                    }
                }
                for (k, &(dx, dy)) in self.disk.iter().enumerate() {
                    if hidden[k / 64] >> (k % 64) & 1 == 0
                        && let Some(i) = index(dx, dy)
                    {
                        f(cell(dx, dy), i);
                    }
                }
            }
            OcclusionModel::Wedge => {
                let mut seen = vec![0u64; self.disk.len().div_ceil(64)];
                for wedge in &self.wedges {
                    let mut remaining: Option<usize> = None;
                    for &di in wedge {
                        let (dx, dy) = self.disk[di as usize];
                        let Some(i) = index(dx, dy) else { continue };
                        seen[di as usize / 64] |= 1 << (di % 64);
                        match remaining.as_mut() {
                            Some(r) => {
                                *r -= 1;
                                if *r == 0 {
                                    break;
                                }
                            }
                            None if cover[i].occludes() => {
                                if WEDGE_EXTRA_CELLS == 0 {
                                    break;
                                }
                                remaining = Some(WEDGE_EXTRA_CELLS);
                            }
                            None => {}
                        }
                    }
                }
                seen[0] |= 1; // the robot cell
                for (di, &(dx, dy)) in self.disk.iter().enumerate() {
                    if seen[di / 64] >> (di % 64) & 1 == 1
                        && let Some(i) = index(dx, dy)
                    {
                        f(cell(dx, dy), i);
                    }
                }
            }
        }
    }
}

fn dist2(o: (i16, i16)) -> i32 {
    o.0 as i32 * o.0 as i32 + o.1 as i32 * o.1 as i32
}

/// Yaw of an offset in [0, 2π) (0 along +x, counter-clockwise; the reference's
/// `atan2(−di, dj) mod 2π` with rows growing south).
fn yaw(o: (i16, i16)) -> f64 {
    (o.1 as f64).atan2(o.0 as f64).rem_euclid(TAU)
}

/// Calls `f(x, y)` for the cells whose interior the segment from the centre of cell (0, 0) to
/// the centre of cell (dx, dy) passes through, strictly between the two, in order. Exact
/// integer arithmetic: the segment crosses the vertical boundary x = ±(i + ½) at parameter
/// (2i + 1)/(2|dx|) and the horizontal y = ±(j + ½) at (2j + 1)/(2|dy|); equal parameters are a
/// corner, stepped diagonally.
pub fn traverse_between(dx: i32, dy: i32, mut f: impl FnMut(i32, i32)) {
    let (sx, sy) = (dx.signum(), dy.signum());
    let (ax, ay) = (dx.unsigned_abs() as i64, dy.unsigned_abs() as i64);
    let (mut x, mut y) = (0i32, 0i32);
    let (mut i, mut j) = (0i64, 0i64); // crossings done in x, in y
    while (x, y) != (dx, dy) {
        let step_x = i < ax;
        let step_y = j < ay;
        match (step_x, step_y) {
            (true, false) => {
                x += sx;
                i += 1;
            }
            (false, true) => {
                y += sy;
                j += 1;
            }
            _ => {
                let tx = (2 * i + 1) * ay; // ∝ parameter of the next x crossing
                let ty = (2 * j + 1) * ax; // ∝ parameter of the next y crossing
                if tx < ty {
                    x += sx;
                    i += 1;
                } else if ty < tx {
                    y += sy;
                    j += 1;
                } else {
                    x += sx;
                    y += sy;
                    i += 1;
                    j += 1;
                }
            }
        }
        if (x, y) != (dx, dy) {
            f(x, y);
        }
    }
}

/// Whether `to` is visible from `from` under the line-of-sight rule (no occluder strictly
/// between; cells outside the world never occlude). For tests and one-off queries.
pub fn line_of_sight(world: &World, from: CellIndex, to: CellIndex) -> bool {
    let mut clear = true;
    traverse_between(to.x - from.x, to.y - from.y, |x, y| {
        if world
            .cover_at(from.offset(x, y))
            .is_some_and(LandCover::occludes)
        {
            clear = false;
        }
    });
    clear
}

/// One-shot local observation: the cells within `radius_m` of `robot` visible under `model`,
/// with their true cost, in order of distance. Builds a [`LocalSensor`] per call; loops should
/// build one and reuse it.
///
/// # Panics
/// On a radius or world resolution a [`LocalSensor`] rejects.
pub fn observe_local(
    world: &World,
    robot: CellIndex,
    radius_m: f32,
    model: OcclusionModel,
) -> Vec<(CellIndex, f32)> {
    LocalSensor::new(radius_m, world.resolution, model)
        .expect("valid sensor radius")
        .observe(world, robot)
}

/// Perfect vision: every in-world cell within `radius_m` ([`PERFECT_VISION_RADIUS_M`] in the
/// reference's "Perfect Vision" policy) of `robot`, no occlusion, with its true cost.
///
/// # Panics
/// On a radius or world resolution a [`LocalSensor`] rejects.
pub fn perfect_vision(world: &World, robot: CellIndex, radius_m: f32) -> Vec<(CellIndex, f32)> {
    observe_local(world, robot, radius_m, OcclusionModel::None)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(dx: i32, dy: i32) -> Vec<(i32, i32)> {
        let mut v = Vec::new();
        traverse_between(dx, dy, |x, y| v.push((x, y)));
        v
    }

    /// Brute force: cells whose open interior the segment meets (dense sampling, skipping
    /// samples within ε of a grid line).
    fn ray_brute(dx: i32, dy: i32) -> Vec<(i32, i32)> {
        let mut v: Vec<(i32, i32)> = Vec::new();
        let n = 20000;
        for s in 0..=n {
            let t = s as f64 / n as f64;
            let (px, py) = (t * dx as f64, t * dy as f64);
            let fx = px + 0.5 - (px + 0.5).floor();
            let fy = py + 0.5 - (py + 0.5).floor();
            let eps = 1e-9;
            if fx < eps || fx > 1.0 - eps || fy < eps || fy > 1.0 - eps {
                continue;
            }
            let c = ((px + 0.5).floor() as i32, (py + 0.5).floor() as i32);
            if c != (0, 0) && c != (dx, dy) && v.last() != Some(&c) {
                v.push(c);
            }
        }
        v
    }

    #[test]
    fn traversal_matches_brute_force_and_is_symmetric() {
        for dy in -9..=9 {
            for dx in -9..=9 {
                let r = ray(dx, dy);
                assert_eq!(r, ray_brute(dx, dy), "ray to ({dx}, {dy})");
                // Reverse ray, shifted back into this ray's frame, visits the same cells.
                let mut back: Vec<(i32, i32)> = ray(-dx, -dy)
                    .into_iter()
                    .map(|(x, y)| (x + dx, y + dy))
                    .collect();
                back.reverse();
                assert_eq!(r, back, "symmetry for ({dx}, {dy})");
            }
        }
        assert_eq!(ray(3, 3), vec![(1, 1), (2, 2)]);
        assert_eq!(ray(4, 0), vec![(1, 0), (2, 0), (3, 0)]);
        assert_eq!(ray(1, 0), vec![]);
        assert_eq!(ray(2, 1), vec![(1, 0), (1, 1)]);
    }

    #[test]
    fn disk_is_the_inclusive_circle() {
        let s = LocalSensor::new(25.0, 1.0, OcclusionModel::None).unwrap();
        let brute = (-26i32..=26)
            .flat_map(|y| (-26i32..=26).map(move |x| (x, y)))
            .filter(|&(x, y)| x * x + y * y <= 625)
            .count();
        assert_eq!(s.disk_offsets().len(), brute);
        assert_eq!(s.disk_offsets()[0], (0, 0));
        assert!(
            s.disk_offsets().contains(&(7, 24)),
            "r = 25 exactly is inside"
        );
        assert!(!s.disk_offsets().contains(&(18, 18)));
        // Half-resolution world: same metric disk, 4× the cells.
        let s2 = LocalSensor::new(25.0, 0.5, OcclusionModel::None).unwrap();
        assert!(s2.disk_offsets().contains(&(14, 48)));
        assert!(!s2.disk_offsets().contains(&(0, 51)));
    }

    #[test]
    fn invalid_parameters() {
        assert!(matches!(
            LocalSensor::new(-1.0, 1.0, OcclusionModel::Wedge),
            Err(SensorError::Radius { .. })
        ));
        assert!(matches!(
            LocalSensor::new(f32::NAN, 1.0, OcclusionModel::Wedge),
            Err(SensorError::Radius { .. })
        ));
        assert!(matches!(
            LocalSensor::new(5000.0, 1.0, OcclusionModel::None),
            Err(SensorError::Radius { .. })
        ));
        assert!(matches!(
            LocalSensor::new(25.0, 0.0, OcclusionModel::None),
            Err(SensorError::Resolution(_))
        ));
        let s = LocalSensor::new(0.0, 1.0, OcclusionModel::LineOfSight).unwrap();
        let w = World::filled(10, 10, 1.0, LandCover::Grass);
        assert_eq!(
            s.observe(&w, CellIndex::new(4, 4)),
            vec![(CellIndex::new(4, 4), 0.5)]
        );
    }

    #[test]
    fn wedges_cover_every_cell_and_overlap() {
        let s = LocalSensor::new(25.0, 1.0, OcclusionModel::Wedge).unwrap();
        let mut hits = vec![0u32; s.disk.len()];
        for w in &s.wedges {
            for &i in w {
                hits[i as usize] += 1;
            }
        }
        assert_eq!(hits[0], 0, "robot cell in a wedge");
        assert!(hits[1..].iter().all(|&h| h >= 1), "a cell in no wedge");
        assert!(hits.iter().any(|&h| h >= 2), "wedges do not overlap");
        // ≈ 13.7° of 360° per wedge.
        let mean = s.wedges.iter().map(Vec::len).sum::<usize>() as f64 / 45.0;
        let expected = (s.disk.len() - 1) as f64 * (TAU / 45.0 + 0.1) / TAU;
        assert!(
            (mean - expected).abs() < 0.1 * expected,
            "{mean} vs {expected}"
        );
    }

    #[test]
    #[should_panic(expected = "LocalSensor built for")]
    fn resolution_mismatch_panics() {
        let s = LocalSensor::local(1.0).unwrap();
        let w = World::filled(50, 50, 0.5, LandCover::Grass);
        let _ = s.observe(&w, CellIndex::new(25, 25));
    }

    #[test]
    fn robot_on_an_occluder_still_sees() {
        let mut w = World::filled(60, 60, 1.0, LandCover::Field);
        w.set_cover(CellIndex::new(30, 30), LandCover::Bush);
        for model in [OcclusionModel::LineOfSight, OcclusionModel::Wedge] {
            let s = LocalSensor::new(10.0, 1.0, model).unwrap();
            let n = s.observe(&w, CellIndex::new(30, 30)).len();
            assert_eq!(n, s.disk_offsets().len(), "{model:?}");
        }
    }

    #[test]
    fn robot_outside_the_world_sees_only_world_cells() {
        let w = World::filled(20, 20, 1.0, LandCover::Grass);
        let s = LocalSensor::local(1.0).unwrap();
        let obs = s.observe(&w, CellIndex::new(-10, 5));
        assert!(!obs.is_empty());
        assert!(obs.iter().all(|(c, _)| w.contains(*c)));
    }
}
