//! Procedural land-cover worlds: forest stands with clearings, field parcels and grass, lakes
//! and rivers with beaches and marsh on some shores, a connected road network, buildings along
//! the roads, and the reference's obstacles (trees, bushes, rocks, fallen trees) sampled per
//! parent class with the reference densities.
//!
//! # Determinism
//!
//! The world is a pure function of the [`WorldConfig`] (seed included): every noise field is a
//! hash of `(seed, stream, lattice point)`, every random choice comes from a ChaCha8 stream
//! seeded from `(seed, stream)`, and the parallel passes (rayon over rows, over obstacle rules)
//! only compute values that do not depend on how the work is split, so the result is
//! bit-identical for any thread count. Changing [`GENERATOR_VERSION`] is how a change of output
//! for a given config is announced.
//!
//! # Pipeline
//!
//! 1. Noise quantiles on a sample grid fix the thresholds that give the configured fractions.
//! 2. One parallel pass over rows: lakes (low terrain), woodland (forest / young forest, young
//!    at stand edges and in patches, grass clearings), open land as Voronoi parcels of field or
//!    grass; the optional terrain height map (quantised to 1/256 m, so it saves losslessly). The
//!    fBm fields are evaluated on coarse lattices (a quarter of their finest wavelength, ≤ 8
//!    cells; ≤ 4 for the height map) and interpolated bilinearly, which keeps a 5 km world at
//!    about a second.
//! 3. Rivers: meandering polylines from one map edge, 5–14 m wide.
//! 4. Shores: a capped chamfer distance to water; beaches (a few metres) on some shores, marsh
//!    (up to 25 m) on others.
//! 5. Roads: towns (random points) and edge points joined by a minimum spanning tree (so the
//!    network is connected by construction), a few through roads edge to edge, some loops, and
//!    dead-end branches starting on existing roads; every road a curved polyline (midpoint
//!    displacement, vertices clamped into the map, which keeps consecutive segments joined),
//!    painted last over land and water (bridges) with a radius of at least one cell.
//! 6. Buildings: rotated boxes set back from the roads, denser in settlements and near towns,
//!    each with a small grass yard; never on roads or water.
//! 7. Obstacles, reference §4.3: count = ⌊parent area · density⌋, positions uniform over the
//!    parent cells (rejection sampling), from one RNG stream per rule.
//!
//! Obstacles and buildings never overwrite roads, water or buildings, so the road network stays
//! connected.

use std::f32::consts::{FRAC_PI_2, PI, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::world::{ELEVATION_STEP_M, LandCover, MAX_WORLD_SIDE, World, WorldError};

/// Version of the generator's output. Bumped whenever the same config would produce a
/// different world; recorded in `world.json`.
pub const GENERATOR_VERSION: u32 = 1;

/// Terrain relief (the optional `World::elevation`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReliefConfig {
    /// Elevation range, metres: the terrain spans 0 (lake level) … `amplitude_m`. 0 = flat,
    /// `World::elevation` is then None.
    pub amplitude_m: f32,
    /// Wavelength of the largest terrain features, metres. The same field places the lakes
    /// (in its lowest parts), with or without relief.
    pub scale_m: f32,
    /// Octaves of the fBm value noise (each half the wavelength and amplitude of the last).
    pub octaves: u32,
}

impl Default for ReliefConfig {
    fn default() -> Self {
        Self {
            amplitude_m: 0.0,
            scale_m: 600.0,
            octaves: 5,
        }
    }
}

/// Vegetation and open land.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LandConfig {
    /// Fraction of the world (before water, roads, …) covered by forest stands.
    pub woodland_fraction: f32,
    /// Share of the stands that is young forest (at stand edges and in patches).
    pub young_forest_share: f32,
    /// Share of the stands that is grass clearings.
    pub clearing_share: f32,
    /// Share of the open-land parcels that are fields (the others grass).
    pub field_share: f32,
    /// Wavelength of the largest stand features, metres.
    pub stand_scale_m: f32,
    /// Typical parcel size of the open land, metres.
    pub parcel_size_m: f32,
}

impl Default for LandConfig {
    fn default() -> Self {
        Self {
            woodland_fraction: 0.45,
            young_forest_share: 0.35,
            clearing_share: 0.06,
            field_share: 0.55,
            stand_scale_m: 400.0,
            parcel_size_m: 120.0,
        }
    }
}

/// Lakes, rivers and their shores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WaterConfig {
    /// Fraction of the world covered by lakes (the lowest parts of the terrain field).
    pub lake_fraction: f32,
    /// Expected number of rivers per km of the world's mean side length (stochastically
    /// rounded).
    pub rivers_per_km: f32,
    /// River width range, metres.
    pub river_width_m: (f32, f32),
    /// Share of the shore length with a beach.
    pub beach_shore_share: f32,
    /// Beach width range, metres.
    pub beach_width_m: (f32, f32),
    /// Share of the shore length with marsh.
    pub marsh_shore_share: f32,
    /// Largest marsh extent from the water, metres.
    pub marsh_width_m: f32,
}

impl Default for WaterConfig {
    fn default() -> Self {
        Self {
            lake_fraction: 0.03,
            rivers_per_km: 0.5,
            river_width_m: (5.0, 14.0),
            beach_shore_share: 0.3,
            beach_width_m: (2.0, 7.0),
            marsh_shore_share: 0.35,
            marsh_width_m: 25.0,
        }
    }
}

/// The road network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoadConfig {
    /// Towns (network nodes) per km² (at least 2 per world).
    pub towns_per_km2: f32,
    /// Expected through roads (edge to edge) per km of mean side length.
    pub through_roads_per_km: f32,
    /// Expected dead-end branches per km².
    pub branches_per_km2: f32,
    /// Probability that a town gets one extra link (a loop) to a near node.
    pub loop_probability: f32,
    /// Width range of through roads, metres.
    pub main_width_m: (f32, f32),
    /// Width range of the town links, metres.
    pub secondary_width_m: (f32, f32),
    /// Width range of branches, metres.
    pub branch_width_m: (f32, f32),
    /// Length range of branches, metres.
    pub branch_length_m: (f32, f32),
    /// Lateral displacement of the midpoint displacement, as a fraction of the segment length.
    pub curvature: f32,
}

impl Default for RoadConfig {
    fn default() -> Self {
        Self {
            towns_per_km2: 4.0,
            through_roads_per_km: 0.5,
            branches_per_km2: 6.0,
            loop_probability: 0.3,
            main_width_m: (5.0, 6.0),
            secondary_width_m: (4.0, 5.0),
            branch_width_m: (3.0, 3.5),
            branch_length_m: (80.0, 400.0),
            curvature: 0.12,
        }
    }
}

/// Buildings along the roads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BuildingConfig {
    /// Distance between placement attempts along each road, metres.
    pub attempt_spacing_m: f32,
    /// Probability scale of an attempt (× the local settlement intensity 0…1).
    pub density: f32,
    /// Footprint length (along the road) range, metres.
    pub length_m: (f32, f32),
    /// Footprint depth range, metres.
    pub depth_m: (f32, f32),
    /// Gap between the road edge and the building, metres.
    pub setback_m: (f32, f32),
    /// Height range, metres (stored in `object_height`).
    pub height_m: (f32, f32),
    /// Width of the grass yard painted around each building over fields and forest, metres.
    pub yard_m: f32,
}

impl Default for BuildingConfig {
    fn default() -> Self {
        Self {
            attempt_spacing_m: 20.0,
            density: 0.6,
            length_m: (8.0, 20.0),
            depth_m: (6.0, 14.0),
            setback_m: (3.0, 10.0),
            height_m: (5.0, 15.0),
            yard_m: 3.0,
        }
    }
}

/// Kind of obstacle; each maps to an obstacle [`LandCover`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleKind {
    /// Impassable, occluding; a filled disk.
    Tree,
    /// 10 s/m, occluding; a filled disk.
    Bush,
    /// Impassable, occluding; a filled disk; height = diameter unless set.
    Rock,
    /// 10 s/m, occluding; a rotated bar `length_m` long, `diameter_m` wide.
    FallenTree,
}

impl ObstacleKind {
    /// The land-cover class painted for this kind.
    pub fn cover(self) -> LandCover {
        match self {
            ObstacleKind::Tree => LandCover::Tree,
            ObstacleKind::Bush => LandCover::Bush,
            ObstacleKind::Rock => LandCover::Rock,
            ObstacleKind::FallenTree => LandCover::FallenTree,
        }
    }

    /// Painting order: passable obstacles first, so impassable ones win where they overlap.
    fn paint_rank(self) -> u8 {
        match self {
            ObstacleKind::FallenTree => 0,
            ObstacleKind::Bush => 1,
            ObstacleKind::Rock => 2,
            ObstacleKind::Tree => 3,
        }
    }
}

/// Obstacles of one kind on one parent class (reference `env_config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleRule {
    /// Parent land cover; positions are uniform over its cells.
    pub parent: LandCover,
    /// What is placed.
    pub kind: ObstacleKind,
    /// Objects per m² of the parent class; count = ⌊area · density⌋.
    pub density_per_m2: f32,
    /// Diameter range, metres (trunk for trees, bar width for fallen trees).
    pub diameter_m: (f32, f32),
    /// Height range, metres; None = the diameter (rocks).
    pub height_m: Option<(f32, f32)>,
    /// Bar length, metres (fallen trees only).
    #[serde(default)]
    pub length_m: f32,
}

impl ObstacleRule {
    /// The reference's obstacle table (§4.3).
    pub fn reference_rules() -> Vec<ObstacleRule> {
        use LandCover::{Field, Forest, Grass, Marsh, YoungForest};
        use ObstacleKind::{Bush, FallenTree, Rock, Tree};
        let r = |parent, kind, density_per_m2, diameter_m, height_m, length_m| ObstacleRule {
            parent,
            kind,
            density_per_m2,
            diameter_m,
            height_m,
            length_m,
        };
        vec![
            r(YoungForest, Tree, 0.001, (0.7, 1.0), Some((5.0, 15.0)), 0.0),
            r(YoungForest, Bush, 0.0001, (0.9, 2.5), Some((1.0, 2.0)), 0.0),
            r(
                YoungForest,
                FallenTree,
                0.0005,
                (1.0, 1.0),
                Some((1.0, 1.0)),
                10.0,
            ),
            r(Forest, Tree, 0.005, (0.7, 1.0), Some((10.0, 25.0)), 0.0),
            r(Forest, Bush, 0.0005, (0.9, 2.5), Some((1.0, 2.0)), 0.0),
            r(
                Forest,
                FallenTree,
                0.001,
                (1.0, 1.0),
                Some((1.0, 1.0)),
                10.0,
            ),
            r(Grass, Rock, 0.0005, (0.5, 1.5), None, 0.0),
            r(Field, Rock, 0.0005, (0.5, 1.5), None, 0.0),
            r(
                Marsh,
                FallenTree,
                0.0005,
                (1.0, 1.0),
                Some((1.0, 1.0)),
                10.0,
            ),
        ]
    }
}

/// Everything the generator needs. `generate(&cfg)` is a pure function of this value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// Columns (east).
    pub width: usize,
    /// Rows (north).
    pub height: usize,
    /// Cell edge, metres.
    pub resolution: f32,
    /// Seed of every random choice.
    pub seed: u64,
    /// Terrain.
    pub relief: ReliefConfig,
    /// Vegetation and open land.
    pub land: LandConfig,
    /// Lakes, rivers, shores.
    pub water: WaterConfig,
    /// Roads.
    pub roads: RoadConfig,
    /// Buildings.
    pub buildings: BuildingConfig,
    /// Obstacle rules, by default [`ObstacleRule::reference_rules`].
    pub obstacles: Vec<ObstacleRule>,
}

impl Default for WorldConfig {
    /// A flat 1 km × 1 km world at 1 m, seed 0.
    fn default() -> Self {
        Self {
            width: 1000,
            height: 1000,
            resolution: 1.0,
            seed: 0,
            relief: ReliefConfig::default(),
            land: LandConfig::default(),
            water: WaterConfig::default(),
            roads: RoadConfig::default(),
            buildings: BuildingConfig::default(),
            obstacles: ObstacleRule::reference_rules(),
        }
    }
}

impl WorldConfig {
    /// A square world `size_m` metres on a side at 1 m resolution, other settings default.
    pub fn square(size_m: f32, seed: u64) -> Self {
        Self::new(size_m, size_m, 1.0, seed)
    }

    /// A `width_m × height_m` world at `resolution` metres per cell (sizes rounded to whole
    /// cells), other settings default.
    pub fn new(width_m: f32, height_m: f32, resolution: f32, seed: u64) -> Self {
        let cells = |m: f32| {
            if m.is_finite() && resolution.is_finite() && resolution > 0.0 && m > 0.0 {
                (m / resolution).round() as usize
            } else {
                0
            }
        };
        Self {
            width: cells(width_m),
            height: cells(height_m),
            resolution,
            seed,
            ..Self::default()
        }
    }

    /// With terrain relief of `amplitude_m` metres.
    pub fn with_relief(mut self, amplitude_m: f32) -> Self {
        self.relief.amplitude_m = amplitude_m;
        self
    }

    /// World size, metres (width, height).
    pub fn size_m(&self) -> (f32, f32) {
        (
            self.width as f32 * self.resolution,
            self.height as f32 * self.resolution,
        )
    }

    /// Checks every value; the error names the field.
    pub fn validate(&self) -> Result<(), WorldError> {
        fn err(field: &str, reason: impl Into<String>) -> Result<(), WorldError> {
            Err(WorldError::InvalidConfig {
                field: field.to_owned(),
                reason: reason.into(),
            })
        }
        fn frac(field: &str, v: f32) -> Result<(), WorldError> {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                err(field, format!("{v} is not in [0, 1]"))
            }
        }
        fn nonneg(field: &str, v: f32) -> Result<(), WorldError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                err(field, format!("{v} is not finite and ≥ 0"))
            }
        }
        fn pos(field: &str, v: f32) -> Result<(), WorldError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                err(field, format!("{v} is not finite and > 0"))
            }
        }
        fn range(field: &str, r: (f32, f32), allow_zero: bool) -> Result<(), WorldError> {
            let ok_end = |v: f32| v.is_finite() && (v > 0.0 || (allow_zero && v == 0.0));
            if ok_end(r.0) && ok_end(r.1) && r.0 <= r.1 {
                Ok(())
            } else {
                err(
                    field,
                    format!(
                        "({}, {}) is not a range min ≤ max of positive numbers",
                        r.0, r.1
                    ),
                )
            }
        }
        const MIN_SIDE: usize = 16;
        for (f, v) in [("width", self.width), ("height", self.height)] {
            if !(MIN_SIDE..=MAX_WORLD_SIDE).contains(&v) {
                err(
                    f,
                    format!("{v} cells is outside {MIN_SIDE}..={MAX_WORLD_SIDE}"),
                )?;
            }
        }
        if !(self.resolution.is_finite() && self.resolution >= 0.01 && self.resolution <= 100.0) {
            err(
                "resolution",
                format!("{} m is outside [0.01, 100]", self.resolution),
            )?;
        }
        if self.width.saturating_mul(self.height) > 1 << 30 {
            err("width", "more than 2^30 cells")?;
        }
        let r = &self.relief;
        if !(r.amplitude_m.is_finite() && (0.0..=2000.0).contains(&r.amplitude_m)) {
            err(
                "relief.amplitude_m",
                format!("{} is outside [0, 2000]", r.amplitude_m),
            )?;
        }
        pos("relief.scale_m", r.scale_m)?;
        if !(1..=12).contains(&r.octaves) {
            err("relief.octaves", format!("{} is outside 1..=12", r.octaves))?;
        }
        let l = &self.land;
        frac("land.woodland_fraction", l.woodland_fraction)?;
        frac("land.young_forest_share", l.young_forest_share)?;
        frac("land.clearing_share", l.clearing_share)?;
        frac("land.field_share", l.field_share)?;
        pos("land.stand_scale_m", l.stand_scale_m)?;
        pos("land.parcel_size_m", l.parcel_size_m)?;
        let w = &self.water;
        frac("water.lake_fraction", w.lake_fraction)?;
        nonneg("water.rivers_per_km", w.rivers_per_km)?;
        if w.rivers_per_km > 100.0 {
            err("water.rivers_per_km", "more than 100")?;
        }
        range("water.river_width_m", w.river_width_m, false)?;
        frac("water.beach_shore_share", w.beach_shore_share)?;
        range("water.beach_width_m", w.beach_width_m, true)?;
        frac("water.marsh_shore_share", w.marsh_shore_share)?;
        nonneg("water.marsh_width_m", w.marsh_width_m)?;
        let rd = &self.roads;
        for (f, v) in [
            ("roads.towns_per_km2", rd.towns_per_km2),
            ("roads.through_roads_per_km", rd.through_roads_per_km),
            ("roads.branches_per_km2", rd.branches_per_km2),
        ] {
            nonneg(f, v)?;
            if v > 1000.0 {
                err(f, format!("{v} is more than 1000"))?;
            }
        }
        frac("roads.loop_probability", rd.loop_probability)?;
        range("roads.main_width_m", rd.main_width_m, false)?;
        range("roads.secondary_width_m", rd.secondary_width_m, false)?;
        range("roads.branch_width_m", rd.branch_width_m, false)?;
        range("roads.branch_length_m", rd.branch_length_m, false)?;
        if !(rd.curvature.is_finite() && (0.0..=0.5).contains(&rd.curvature)) {
            err(
                "roads.curvature",
                format!("{} is outside [0, 0.5]", rd.curvature),
            )?;
        }
        let b = &self.buildings;
        pos("buildings.attempt_spacing_m", b.attempt_spacing_m)?;
        frac("buildings.density", b.density)?;
        range("buildings.length_m", b.length_m, false)?;
        range("buildings.depth_m", b.depth_m, false)?;
        range("buildings.setback_m", b.setback_m, true)?;
        range("buildings.height_m", b.height_m, false)?;
        if b.height_m.1 > 255.0 {
            err(
                "buildings.height_m",
                "heights are stored as whole metres ≤ 255",
            )?;
        }
        nonneg("buildings.yard_m", b.yard_m)?;
        for (i, o) in self.obstacles.iter().enumerate() {
            let f = |name: &str| format!("obstacles[{i}].{name}");
            if !matches!(
                o.parent,
                LandCover::Field
                    | LandCover::Grass
                    | LandCover::YoungForest
                    | LandCover::Forest
                    | LandCover::Marsh
                    | LandCover::Beach
            ) {
                err(
                    &f("parent"),
                    format!("{} is not a ground class", o.parent.name()),
                )?;
            }
            if !(o.density_per_m2.is_finite() && (0.0..=1.0).contains(&o.density_per_m2)) {
                err(
                    &f("density_per_m2"),
                    format!("{} is outside [0, 1]", o.density_per_m2),
                )?;
            }
            range(&f("diameter_m"), o.diameter_m, false)?;
            if o.diameter_m.1 > 100.0 {
                err(&f("diameter_m"), "more than 100 m")?;
            }
            if let Some(h) = o.height_m {
                range(&f("height_m"), h, false)?;
                if h.1 > 255.0 {
                    err(&f("height_m"), "heights are stored as whole metres ≤ 255")?;
                }
            }
            if o.kind == ObstacleKind::FallenTree
                && !(o.length_m.is_finite() && o.length_m > 0.0 && o.length_m <= 100.0)
            {
                err(
                    &f("length_m"),
                    format!("{} is outside (0, 100]", o.length_m),
                )?;
            }
        }
        Ok(())
    }
}

/// What the generator placed, beside the world itself.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerationReport {
    /// Network nodes (towns and through-road ends).
    pub road_nodes: usize,
    /// Road polylines (links, through roads, branches).
    pub roads: usize,
    /// Summed centreline length of all roads, metres.
    pub road_length_m: f64,
    /// Rivers drawn.
    pub rivers: usize,
    /// Buildings placed.
    pub buildings: usize,
    /// One entry per obstacle rule, in config order.
    pub obstacles: Vec<ObstacleStat>,
}

/// Outcome of one obstacle rule.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleStat {
    /// Parent class.
    pub parent: LandCover,
    /// Kind placed.
    pub kind: ObstacleKind,
    /// Parent cells before obstacles.
    pub parent_cells: usize,
    /// Objects placed: ⌊parent_cells · res² · density⌋.
    pub count: usize,
}

/// Generates the world of `cfg`.
pub fn generate(cfg: &WorldConfig) -> Result<World, WorldError> {
    generate_with_report(cfg).map(|(w, _)| w)
}

/// Generates the world of `cfg` and reports what was placed.
pub fn generate_with_report(cfg: &WorldConfig) -> Result<(World, GenerationReport), WorldError> {
    cfg.validate()?;
    let mut g = Gen::new(cfg);
    g.base_pass();
    let rivers = g.rivers();
    g.shores();
    let (road_nodes, roads) = g.roads();
    let buildings = g.buildings(&roads.roads, &roads.towns);
    let obstacles = g.obstacles();
    let report = GenerationReport {
        road_nodes,
        roads: roads.roads.len(),
        road_length_m: roads
            .roads
            .iter()
            .map(|r| polyline_length(&r.points) as f64 * cfg.resolution as f64)
            .sum(),
        rivers,
        buildings,
        obstacles,
    };
    Ok((g.world, report))
}

// ------------------------------------------------------------------------------------------
// Random streams and noise
// ------------------------------------------------------------------------------------------

/// Stream ids: each independent random decision has its own.
mod stream {
    pub const WOODLAND: u64 = 1;
    pub const YOUNG: u64 = 2;
    pub const CLEARING: u64 = 3;
    pub const TERRAIN: u64 = 4;
    pub const PARCELS: u64 = 5;
    pub const RIVERS: u64 = 6;
    pub const BEACH: u64 = 7;
    pub const MARSH: u64 = 8;
    pub const ROADS: u64 = 9;
    pub const SETTLEMENT: u64 = 10;
    pub const BUILDINGS: u64 = 11;
    pub const OBSTACLES: u64 = 100; // + rule index
}

#[inline]
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn stream_seed(seed: u64, stream: u64) -> u64 {
    splitmix64(seed ^ splitmix64(stream.wrapping_mul(0xD6E8_FEB8_6659_FD93)))
}

fn stream_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(stream_seed(seed, stream))
}

/// Hash of a lattice point.
#[inline]
fn lattice_hash(seed: u64, ix: i32, iy: i32) -> u64 {
    splitmix64(seed ^ ((ix as u32 as u64) | ((iy as u32 as u64) << 32)))
}

/// Lattice value in [-1, 1).
#[inline]
fn lattice_value(seed: u64, ix: i32, iy: i32) -> f32 {
    (lattice_hash(seed, ix, iy) >> 40) as f32 * (2.0 / 16_777_216.0) - 1.0
}

/// Uniform in [0, 1) from a hash.
#[inline]
fn unit(h: u64) -> f32 {
    (h >> 40) as f32 * (1.0 / 16_777_216.0)
}

/// ⌊v⌋ for |v| < 2³¹ without a libm call (the x86-64 baseline has no SSE4.1 `roundss`).
#[inline]
fn fast_floor(v: f32) -> i32 {
    let i = v as i32;
    if (i as f32) > v { i - 1 } else { i }
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

#[derive(Debug, Clone, Copy)]
struct Octave {
    seed: u64,
    /// Lattice units per cell.
    freq: f32,
    ox: f32,
    oy: f32,
    amp: f32,
}

/// Fractal (fBm) value noise over cell coordinates; values roughly in [-1, 1].
///
/// [`Fbm::sample`] and [`Fbm::add_row`] give bit-identical values (same operations in the same
/// order), the latter reusing lattice values along a row.
#[derive(Debug, Clone)]
struct Fbm {
    octaves: Vec<Octave>,
}

impl Fbm {
    fn new(seed: u64, stream: u64, scale_m: f32, octaves: u32, resolution: f32) -> Self {
        let mut rng = stream_rng(seed, stream);
        let mut amp = 1.0f32;
        let mut total = 0.0f32;
        let mut out = Vec::new();
        for k in 0..octaves {
            let scale_cells = (scale_m / resolution) / (1u32 << k) as f32;
            out.push(Octave {
                seed: rng.random(),
                freq: 1.0 / scale_cells.max(1.0),
                ox: rng.random_range(0.0..4096.0),
                oy: rng.random_range(0.0..4096.0),
                amp,
            });
            total += amp;
            amp *= 0.5;
        }
        for o in &mut out {
            o.amp /= total;
        }
        Self { octaves: out }
    }

    #[inline]
    fn sample(&self, x: f32, y: f32) -> f32 {
        let mut acc = 0.0f32;
        for o in &self.octaves {
            let v = y * o.freq + o.oy;
            let iv = fast_floor(v);
            let sv = smooth(v - iv as f32);
            let u = x * o.freq + o.ox;
            let iu = fast_floor(u);
            let su = smooth(u - iu as f32);
            let a = column_value(o.seed, iu, iv, sv);
            let b = column_value(o.seed, iu + 1, iv, sv);
            acc += o.amp * (a + (b - a) * su);
        }
        acc
    }

    /// Adds the noise of row `y` (cells 0..out.len()) to `out`.
    #[cfg(test)]
    fn add_row(&self, y: f32, out: &mut [f32]) {
        self.add_row_strided(y, 1.0, out);
    }

    /// Adds the noise at cells (i · step, y), i = 0..out.len(), to `out`.
    fn add_row_strided(&self, y: f32, step: f32, out: &mut [f32]) {
        for o in &self.octaves {
            let v = y * o.freq + o.oy;
            let iv = fast_floor(v);
            let sv = smooth(v - iv as f32);
            let mut cur = i32::MIN;
            let (mut a, mut b) = (0.0f32, 0.0f32);
            for (x, acc) in out.iter_mut().enumerate() {
                let u = (x as f32 * step) * o.freq + o.ox;
                let iu = fast_floor(u);
                let su = smooth(u - iu as f32);
                if iu != cur {
                    if iu == cur.wrapping_add(1) {
                        a = b;
                    } else {
                        a = column_value(o.seed, iu, iv, sv);
                    }
                    b = column_value(o.seed, iu + 1, iv, sv);
                    cur = iu;
                }
                *acc += o.amp * (a + (b - a) * su);
            }
        }
    }
}

#[inline]
fn column_value(seed: u64, iu: i32, iv: i32, sv: f32) -> f32 {
    let h0 = lattice_value(seed, iu, iv);
    let h1 = lattice_value(seed, iu, iv + 1);
    h0 + (h1 - h0) * sv
}

/// A noise field evaluated every `step` cells in x and y and interpolated bilinearly in between:
/// ~1/step² of the noise cost. The fields it holds have their finest octave ≥ 20 m, smooth at
/// that spacing. Values are a pure function of (field, cell), whatever the row split.
struct Coarse {
    step: usize,
    cw: usize,
    v: Vec<f32>,
    w: usize,
    /// k / step for k in 0..step.
    frac: Vec<f32>,
}

impl Coarse {
    fn new(f: &Fbm, w: usize, h: usize, step: usize) -> Self {
        let cw = (w - 1) / step + 2;
        let ch = (h - 1) / step + 2;
        let mut v = vec![0.0f32; cw * ch];
        v.par_chunks_mut(cw)
            .enumerate()
            .for_each(|(j, row)| f.add_row_strided((j * step) as f32, step as f32, row));
        let frac = (0..step).map(|k| k as f32 / step as f32).collect();
        Self {
            step,
            cw,
            v,
            w,
            frac,
        }
    }

    /// Lattice spacing for a field whose finest octave has wavelength
    /// `scale_m / 2^(octaves−1)`: a quarter of it, 1 ..= `max_step` cells.
    fn step_for(scale_m: f32, octaves: u32, res: f32, max_step: usize) -> usize {
        let finest_cells = scale_m / res / (1u64 << octaves.saturating_sub(1)) as f32;
        ((finest_cells / 4.0).floor() as usize).clamp(1, max_step)
    }

    /// The interpolated value at cell (x, y).
    fn at(&self, x: usize, y: usize) -> f32 {
        let (i, j) = (x / self.step, y / self.step);
        let fx = self.frac[x % self.step];
        let fy = self.frac[y % self.step];
        let r0 = &self.v[j * self.cw..(j + 1) * self.cw];
        let r1 = &self.v[(j + 1) * self.cw..(j + 2) * self.cw];
        let a = r0[i] + (r1[i] - r0[i]) * fy;
        let b = r0[i + 1] + (r1[i + 1] - r0[i + 1]) * fy;
        a + (b - a) * fx
    }

    /// Row `y`, interpolated into `out` (length = world width); same values as [`Coarse::at`].
    fn row(&self, y: usize, out: &mut [f32]) {
        let step = self.step;
        let j = y / step;
        let fy = self.frac[y % step];
        let r0 = &self.v[j * self.cw..(j + 1) * self.cw];
        let r1 = &self.v[(j + 1) * self.cw..(j + 2) * self.cw];
        for (i, chunk) in out[..self.w].chunks_mut(step).enumerate() {
            let a = r0[i] + (r1[i] - r0[i]) * fy;
            let b = r0[i + 1] + (r1[i + 1] - r0[i + 1]) * fy;
            for (o, fx) in chunk.iter_mut().zip(&self.frac) {
                *o = a + (b - a) * fx;
            }
        }
    }
}

/// Threshold below which a fraction `f` of `sorted` lies (−∞ for 0, +∞ for 1).
fn lower_quantile(sorted: &[f32], f: f32) -> f32 {
    if f <= 0.0 || sorted.is_empty() {
        return f32::NEG_INFINITY;
    }
    if f >= 1.0 {
        return f32::INFINITY;
    }
    let k = ((f as f64) * sorted.len() as f64).round() as usize;
    if k == 0 {
        f32::NEG_INFINITY
    } else if k >= sorted.len() {
        f32::INFINITY
    } else {
        sorted[k]
    }
}

fn sorted(mut v: Vec<f32>) -> Vec<f32> {
    v.sort_by(f32::total_cmp);
    v
}

fn normal(rng: &mut ChaCha8Rng) -> f32 {
    // Box–Muller.
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

fn uniform(rng: &mut ChaCha8Rng, r: (f32, f32)) -> f32 {
    if r.1 > r.0 {
        rng.random_range(r.0..r.1)
    } else {
        r.0
    }
}

/// Stochastic rounding: ⌊λ⌋ plus one with probability frac(λ).
fn stochastic_round(rng: &mut ChaCha8Rng, lambda: f32) -> usize {
    let base = lambda.floor();
    let extra = rng.random::<f32>() < lambda - base;
    base as usize + extra as usize
}

fn height_u8(h: f32) -> u8 {
    h.round().clamp(1.0, 255.0) as u8
}

// ------------------------------------------------------------------------------------------
// Geometry helpers (cell units, cell centres at integers)
// ------------------------------------------------------------------------------------------

type P = (f32, f32);

fn polyline_length(p: &[P]) -> f32 {
    p.windows(2)
        .map(|w| ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt())
        .sum()
}

/// Calls `f(x, y)` for every in-grid cell whose centre lies within `r` of segment `a–b`.
fn for_each_in_capsule(w: usize, h: usize, a: P, b: P, r: f32, mut f: impl FnMut(usize, usize)) {
    let x0 = (a.0.min(b.0) - r).floor().max(0.0) as usize;
    let y0 = (a.1.min(b.1) - r).floor().max(0.0) as usize;
    let x1 = (a.0.max(b.0) + r).ceil().min((w - 1) as f32);
    let y1 = (a.1.max(b.1) + r).ceil().min((h - 1) as f32);
    if x1 < 0.0 || y1 < 0.0 {
        return;
    }
    let (x1, y1) = (x1 as usize, y1 as usize);
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let r2 = r * r;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (px, py) = (x as f32 - a.0, y as f32 - a.1);
            let t = if len2 > 0.0 {
                ((px * dx + py * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (ex, ey) = (px - t * dx, py - t * dy);
            if ex * ex + ey * ey <= r2 {
                f(x, y);
            }
        }
    }
}

/// Calls `f(x, y)` for the cells of a 4-connected traversal (Amanatides–Woo, ties stepping x
/// first) of segment `a–b`, clipped to the grid.
fn for_each_on_segment(w: usize, h: usize, a: P, b: P, mut f: impl FnMut(usize, usize)) {
    let mut cx = (a.0 + 0.5).floor() as i64;
    let mut cy = (a.1 + 0.5).floor() as i64;
    let ex = (b.0 + 0.5).floor() as i64;
    let ey = (b.1 + 0.5).floor() as i64;
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let sx: i64 = if dx > 0.0 { 1 } else { -1 };
    let sy: i64 = if dy > 0.0 { 1 } else { -1 };
    let tdx = if dx != 0.0 {
        (1.0 / dx).abs()
    } else {
        f32::INFINITY
    };
    let tdy = if dy != 0.0 {
        (1.0 / dy).abs()
    } else {
        f32::INFINITY
    };
    let bx = if dx > 0.0 {
        cx as f32 + 0.5
    } else {
        cx as f32 - 0.5
    };
    let by = if dy > 0.0 {
        cy as f32 + 0.5
    } else {
        cy as f32 - 0.5
    };
    let mut tx = if dx != 0.0 {
        (bx - a.0) / dx
    } else {
        f32::INFINITY
    };
    let mut ty = if dy != 0.0 {
        (by - a.1) / dy
    } else {
        f32::INFINITY
    };
    let steps = (ex - cx).abs() + (ey - cy).abs();
    for _ in 0..=steps {
        if cx >= 0 && cy >= 0 && (cx as usize) < w && (cy as usize) < h {
            f(cx as usize, cy as usize);
        }
        if cx == ex && cy == ey {
            break;
        }
        if tx <= ty {
            cx += sx;
            tx += tdx;
        } else {
            cy += sy;
            ty += tdy;
        }
    }
}

/// Calls `f(x, y)` for every in-grid cell whose centre lies in the rectangle centred at `c`
/// with half-extents `hu` (along `dir`) and `hv` (across), in cells.
fn for_each_in_rect(
    w: usize,
    h: usize,
    c: P,
    dir: f32,
    hu: f32,
    hv: f32,
    mut f: impl FnMut(usize, usize),
) {
    let (s, co) = dir.sin_cos();
    let ext_x = hu * co.abs() + hv * s.abs();
    let ext_y = hu * s.abs() + hv * co.abs();
    let x0 = (c.0 - ext_x).floor().max(0.0);
    let y0 = (c.1 - ext_y).floor().max(0.0);
    let x1 = (c.0 + ext_x).ceil().min((w - 1) as f32);
    let y1 = (c.1 + ext_y).ceil().min((h - 1) as f32);
    if x1 < x0 || y1 < y0 {
        return;
    }
    for y in y0 as usize..=y1 as usize {
        for x in x0 as usize..=x1 as usize {
            let (px, py) = (x as f32 - c.0, y as f32 - c.1);
            let u = px * co + py * s;
            let v = -px * s + py * co;
            if u.abs() <= hu && v.abs() <= hv {
                f(x, y);
            }
        }
    }
}

/// Whether a rectangle (as in [`for_each_in_rect`]) lies entirely inside the grid.
fn rect_inside(w: usize, h: usize, c: P, dir: f32, hu: f32, hv: f32) -> bool {
    let (s, co) = dir.sin_cos();
    let ext_x = hu * co.abs() + hv * s.abs();
    let ext_y = hu * s.abs() + hv * co.abs();
    c.0 - ext_x >= 0.0
        && c.1 - ext_y >= 0.0
        && c.0 + ext_x <= (w - 1) as f32
        && c.1 + ext_y <= (h - 1) as f32
}

/// A curved polyline from `a` to `b` by midpoint displacement (lateral offsets of
/// `curvature × segment length`, Gaussian), refined until segments are at most `max_seg` long,
/// vertices clamped into `[0, w−1] × [0, h−1]`. Endpoints are kept.
fn curvy(
    rng: &mut ChaCha8Rng,
    a: P,
    b: P,
    curvature: f32,
    max_seg: f32,
    w: usize,
    h: usize,
) -> Vec<P> {
    let mut pts = vec![a, b];
    let clamp = |p: P| {
        (
            p.0.clamp(0.0, (w - 1) as f32),
            p.1.clamp(0.0, (h - 1) as f32),
        )
    };
    for _ in 0..24 {
        let mut next = Vec::with_capacity(pts.len() * 2);
        let mut refined = false;
        for win in pts.windows(2) {
            let (p, q) = (win[0], win[1]);
            next.push(p);
            let (dx, dy) = (q.0 - p.0, q.1 - p.1);
            let len = (dx * dx + dy * dy).sqrt();
            if len > max_seg {
                let off = normal(rng).clamp(-2.5, 2.5) * curvature * len;
                let (nx, ny) = (-dy / len, dx / len);
                next.push(clamp((
                    (p.0 + q.0) * 0.5 + nx * off,
                    (p.1 + q.1) * 0.5 + ny * off,
                )));
                refined = true;
            }
        }
        next.push(*pts.last().expect("non-empty"));
        pts = next;
        if !refined {
            break;
        }
    }
    pts
}

/// Two-pass 3-4 chamfer distance transform in place (0 = source, `u16::MAX` = none), values
/// above `cap` become `u16::MAX`. Each pass first takes the (final) previous row's three
/// neighbours — a vectorisable loop — then scans the row for the in-row neighbour, which is the
/// raster-order algorithm's result.
fn chamfer(d: &mut [u16], w: usize, h: usize, cap: u16) {
    fn from_row(cur: &mut [u16], prev: &[u16]) {
        let w = cur.len();
        let prev = &prev[..w];
        if w == 1 {
            cur[0] = cur[0].min(prev[0].saturating_add(3));
            return;
        }
        cur[0] = cur[0]
            .min(prev[0].saturating_add(3))
            .min(prev[1].saturating_add(4));
        cur[w - 1] = cur[w - 1]
            .min(prev[w - 1].saturating_add(3))
            .min(prev[w - 2].saturating_add(4));
        for (c, p) in cur[1..w - 1].iter_mut().zip(prev.windows(3)) {
            *c = (*c)
                .min(p[1].saturating_add(3))
                .min(p[0].saturating_add(4))
                .min(p[2].saturating_add(4));
        }
    }
    for y in 0..h {
        if y > 0 {
            let (before, rest) = d.split_at_mut(y * w);
            from_row(&mut rest[..w], &before[(y - 1) * w..]);
        }
        let row = &mut d[y * w..(y + 1) * w];
        for x in 1..w {
            row[x] = row[x].min(row[x - 1].saturating_add(3));
        }
    }
    for y in (0..h).rev() {
        if y + 1 < h {
            let (head, after) = d.split_at_mut((y + 1) * w);
            from_row(&mut head[y * w..], &after[..w]);
        }
        let row = &mut d[y * w..(y + 1) * w];
        for x in (0..w - 1).rev() {
            row[x] = row[x].min(row[x + 1].saturating_add(3));
        }
    }
    for v in d.iter_mut() {
        if *v > cap {
            *v = u16::MAX;
        }
    }
}

// ------------------------------------------------------------------------------------------
// The generator
// ------------------------------------------------------------------------------------------

struct Road {
    points: Vec<P>,
    width_m: f32,
}

struct Network {
    roads: Vec<Road>,
    towns: Vec<P>,
}

struct Gen<'a> {
    cfg: &'a WorldConfig,
    w: usize,
    h: usize,
    res: f32,
    world: World,
}

const NATURAL: [LandCover; 4] = [
    LandCover::Field,
    LandCover::Grass,
    LandCover::YoungForest,
    LandCover::Forest,
];

fn is_natural(c: LandCover) -> bool {
    NATURAL.contains(&c)
}

/// Ground an obstacle footprint may cover: natural land, marsh, beach, other obstacles.
fn obstacle_may_cover(c: LandCover) -> bool {
    !matches!(c, LandCover::Road | LandCover::Water | LandCover::Building)
}

impl<'a> Gen<'a> {
    fn new(cfg: &'a WorldConfig) -> Self {
        let world = World {
            width: cfg.width,
            height: cfg.height,
            resolution: cfg.resolution,
            cover: vec![LandCover::Grass; cfg.width * cfg.height],
            object_height: vec![0; cfg.width * cfg.height],
            elevation: None,
        };
        Self {
            cfg,
            w: cfg.width,
            h: cfg.height,
            res: cfg.resolution,
            world,
        }
    }

    /// Cells per metre.
    fn cells(&self, m: f32) -> f32 {
        m / self.res
    }

    /// Positions of the quantile sample grid (≤ 256 × 256).
    fn sample_points(&self) -> Vec<P> {
        let nx = self.w.min(256);
        let ny = self.h.min(256);
        let mut pts = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            let y = ((j as f64 + 0.5) * self.h as f64 / ny as f64).floor() as f32;
            for i in 0..nx {
                let x = ((i as f64 + 0.5) * self.w as f64 / nx as f64).floor() as f32;
                pts.push((x, y));
            }
        }
        pts
    }

    fn base_pass(&mut self) {
        let cfg = self.cfg;
        let (seed, res, w, h) = (cfg.seed, self.res, self.w, self.h);
        let l = &cfg.land;
        let amp = cfg.relief.amplitude_m;
        // The smooth fields are evaluated on coarse lattices and interpolated bilinearly
        // (see `Coarse`); terrain at most 4 cells apart when it becomes the height map.
        let field = |stream: u64, scale_m: f32, octaves: u32, max_step: usize| {
            let fbm = Fbm::new(seed, stream, scale_m, octaves, res);
            Coarse::new(
                &fbm,
                w,
                h,
                Coarse::step_for(scale_m, octaves, res, max_step),
            )
        };
        let terrain_max_step = if amp > 0.0 { 4 } else { 8 };
        let wood = field(stream::WOODLAND, l.stand_scale_m, 5, 8);
        let young = field(stream::YOUNG, l.stand_scale_m * 0.4, 3, 8);
        let clearing = field(stream::CLEARING, 80.0, 3, 8);
        let terrain = field(
            stream::TERRAIN,
            cfg.relief.scale_m,
            cfg.relief.octaves,
            terrain_max_step,
        );
        // Young forest where min(young noise, EDGE_K · (woodland − threshold)) is low: in patches
        // and along stand edges.
        const EDGE_K: f32 = 6.0;

        let pts = self.sample_points();
        let at = |f: &Coarse, p: &P| f.at(p.0 as usize, p.1 as usize);
        let a_s = sorted(pts.iter().map(|p| at(&wood, p)).collect());
        let t_wood = lower_quantile(&a_s, 1.0 - l.woodland_fraction);
        let t_s = sorted(pts.iter().map(|p| at(&terrain, p)).collect());
        let t_lake = lower_quantile(&t_s, cfg.water.lake_fraction);
        let t_base = if t_lake.is_finite() {
            t_lake
        } else {
            lower_quantile(&t_s, 0.005)
        };
        let t_top = lower_quantile(&t_s, 0.995);
        let c_s = sorted(pts.iter().map(|p| at(&clearing, p)).collect());
        let t_clear = lower_quantile(&c_s, 1.0 - l.clearing_share);
        let y_s = sorted(
            pts.iter()
                .filter_map(|p| {
                    let a = at(&wood, p);
                    (a >= t_wood).then(|| at(&young, p).min(EDGE_K * (a - t_wood)))
                })
                .collect(),
        );
        let t_young = lower_quantile(&y_s, l.young_forest_share);

        let parcel = (l.parcel_size_m / res).max(2.0);
        let parcel_seed = stream_seed(seed, stream::PARCELS);
        let field_share = l.field_share;
        let span = (t_top - t_base).max(1e-6);

        let mut elevation = (amp > 0.0).then(|| vec![0.0f32; w * h]);
        let cover = &mut self.world.cover;
        let body = |y: usize, row: &mut [LandCover], erow: Option<&mut [f32]>| {
            let mut a = vec![0.0f32; w];
            let mut t = vec![0.0f32; w];
            let mut b = vec![0.0f32; w];
            let mut c = vec![0.0f32; w];
            wood.row(y, &mut a);
            terrain.row(y, &mut t);
            young.row(y, &mut b);
            clearing.row(y, &mut c);
            let mut parcels = ParcelRow::new(parcel_seed, parcel, y as f32);
            for x in 0..w {
                row[x] = if t[x] < t_lake {
                    LandCover::Water
                } else if a[x] >= t_wood {
                    if c[x] >= t_clear {
                        LandCover::Grass
                    } else if b[x].min(EDGE_K * (a[x] - t_wood)) < t_young {
                        LandCover::YoungForest
                    } else {
                        LandCover::Forest
                    }
                } else if parcels.value(x as f32) < field_share {
                    LandCover::Field
                } else {
                    LandCover::Grass
                };
            }
            if let Some(erow) = erow {
                for x in 0..w {
                    let e = if row[x] == LandCover::Water {
                        0.0
                    } else {
                        amp * ((t[x] - t_base) / span).clamp(0.0, 1.0)
                    };
                    // e ≥ 0: truncation of e/step + ½ rounds to the 1/256 m grid.
                    erow[x] = ((e / ELEVATION_STEP_M + 0.5) as i32) as f32 * ELEVATION_STEP_M;
                }
            }
        };
        match &mut elevation {
            Some(e) => cover
                .par_chunks_mut(w)
                .zip(e.par_chunks_mut(w))
                .enumerate()
                .for_each(|(y, (row, erow))| body(y, row, Some(erow))),
            None => cover
                .par_chunks_mut(w)
                .enumerate()
                .for_each(|(y, row)| body(y, row, None)),
        }
        self.world.elevation = elevation;
    }

    /// Meandering rivers from a map edge; returns how many were drawn.
    fn rivers(&mut self) -> usize {
        let cfg = &self.cfg.water;
        let mut rng = stream_rng(self.cfg.seed, stream::RIVERS);
        let side_km = ((self.w as f32 * self.res) * (self.h as f32 * self.res)).sqrt() / 1000.0;
        let n = stochastic_round(&mut rng, cfg.rivers_per_km * side_km);
        let (w, h) = (self.w, self.h);
        let (wf, hf) = ((w - 1) as f32, (h - 1) as f32);
        let step = self.cells(5.0).max(1.0);
        let max_steps = (4.0 * (wf + hf) / step) as usize + 8;
        for _ in 0..n {
            let edge = rng.random_range(0..4u32);
            let s = rng.random::<f32>();
            let (mut p, base_heading) = match edge {
                0 => ((s * wf, 0.0), FRAC_PI_2),
                1 => ((wf, s * hf), PI),
                2 => ((s * wf, hf), -FRAC_PI_2),
                _ => ((0.0, s * hf), 0.0),
            };
            let target = base_heading + rng.random_range(-0.5..0.5);
            let mut heading = target + rng.random_range(-0.3..0.3);
            let mut curv = 0.0f32;
            let mut width = uniform(&mut rng, cfg.river_width_m);
            for _ in 0..max_steps {
                curv = 0.85 * curv + 0.06 * normal(&mut rng);
                heading += curv + 0.04 * (target - heading);
                let q = (p.0 + step * heading.cos(), p.1 + step * heading.sin());
                width = (width + normal(&mut rng) * 0.3)
                    .clamp(cfg.river_width_m.0, cfg.river_width_m.1);
                let r = self.cells(width * 0.5).max(1.0);
                let cover = &mut self.world.cover;
                for_each_in_capsule(w, h, p, q, r, |x, y| cover[y * w + x] = LandCover::Water);
                p = q;
                if p.0 < -r || p.1 < -r || p.0 > wf + r || p.1 > hf + r {
                    break;
                }
            }
        }
        // Rivers keep the terrain's elevation (they follow its slope; lakes are flat at 0 m).
        n
    }

    /// Beaches and marsh along some shores.
    fn shores(&mut self) {
        let cfg = &self.cfg.water;
        let max_band_m = cfg.beach_width_m.1.max(cfg.marsh_width_m);
        if max_band_m <= 0.0
            || (cfg.beach_shore_share <= 0.0 && cfg.marsh_shore_share <= 0.0)
            || !self.world.cover.contains(&LandCover::Water)
        {
            return;
        }
        let dist = self.water_distance(self.cells(max_band_m).ceil() as u32 + 1);
        let (seed, res) = (self.cfg.seed, self.res);
        let beach = Fbm::new(seed, stream::BEACH, 150.0, 2, res);
        let marsh = Fbm::new(seed, stream::MARSH, 220.0, 2, res);
        let pts = self.sample_points();
        let t_beach = lower_quantile(
            &sorted(pts.iter().map(|&(x, y)| beach.sample(x, y)).collect()),
            1.0 - cfg.beach_shore_share,
        );
        let t_marsh = lower_quantile(
            &sorted(pts.iter().map(|&(x, y)| marsh.sample(x, y)).collect()),
            1.0 - cfg.marsh_shore_share,
        );
        let (bw, mw) = (cfg.beach_width_m, cfg.marsh_width_m);
        let w = self.w;
        self.world
            .cover
            .par_chunks_mut(w)
            .zip(dist.par_chunks(w))
            .enumerate()
            .for_each(|(y, (row, drow))| {
                for x in 0..w {
                    let d = drow[x];
                    if d == 0 || d == u16::MAX || !is_natural(row[x]) {
                        continue;
                    }
                    // Chamfer 3-4 units → metres (distance to the nearest water cell centre).
                    let d_m = d as f32 / 3.0 * res;
                    let (xf, yf) = (x as f32, y as f32);
                    let fb = beach.sample(xf, yf);
                    if fb >= t_beach {
                        let width = bw.0 + (bw.1 - bw.0) * ((fb - t_beach) * 4.0).clamp(0.0, 1.0);
                        if d_m <= width.max(res) {
                            row[x] = LandCover::Beach;
                            continue;
                        }
                    }
                    let fm = marsh.sample(xf, yf);
                    if fm >= t_marsh
                        && d_m <= (mw * ((fm - t_marsh) * 4.0).clamp(0.0, 1.0)).max(res)
                    {
                        row[x] = LandCover::Marsh;
                    }
                }
            });
    }

    /// Chamfer (3-4) distance to the nearest water cell, in thirds of a cell, saturating at
    /// `cap_cells` cells (`u16::MAX` beyond); 0 on water.
    ///
    /// Computed in fixed bands of rows, each with a halo of `cap_cells` rows on both sides and
    /// processed in parallel: a distance ≤ the cap is realised by a path that stays within
    /// `cap_cells` rows, so every band gives the same values as one pass over the whole grid,
    /// for any thread count.
    fn water_distance(&self, cap_cells: u32) -> Vec<u16> {
        const BAND: usize = 512;
        let (w, h) = (self.w, self.h);
        let cap = (cap_cells.saturating_mul(3)).min(u16::MAX as u32 - 8) as u16;
        let halo = cap_cells as usize + 1;
        let cover = &self.world.cover;
        let mut d = vec![u16::MAX; w * h];
        d.par_chunks_mut(BAND * w).enumerate().for_each(|(b, out)| {
            let y0 = (b * BAND).saturating_sub(halo);
            let y1 = ((b + 1) * BAND + halo).min(h);
            let rows = &cover[y0 * w..y1 * w];
            if !rows.contains(&LandCover::Water) {
                return; // all u16::MAX already
            }
            let mut local: Vec<u16> = rows
                .iter()
                .map(|c| if *c == LandCover::Water { 0 } else { u16::MAX })
                .collect();
            chamfer(&mut local, w, y1 - y0, cap);
            let off = (b * BAND - y0) * w;
            out.copy_from_slice(&local[off..off + out.len()]);
        });
        d
    }

    /// The road network; returns (node count, network).
    fn roads(&mut self) -> (usize, Network) {
        let cfg = &self.cfg.roads;
        let mut rng = stream_rng(self.cfg.seed, stream::ROADS);
        let (w, h) = (self.w, self.h);
        let (wf, hf) = ((w - 1) as f32, (h - 1) as f32);
        let area_km2 = (w as f32 * self.res) * (h as f32 * self.res) / 1.0e6;
        let side_km = area_km2.sqrt();
        let max_seg = self.cells(20.0).max(2.0);
        let curvature = cfg.curvature;

        // Towns: uniform inside a margin, avoiding water where possible.
        // At least 2 towns unless the config asks for no towns at all.
        let mut n_towns = stochastic_round(&mut rng, cfg.towns_per_km2 * area_km2);
        if cfg.towns_per_km2 > 0.0 {
            n_towns = n_towns.max(2);
        }
        let margin = (0.05 * wf.min(hf)).min(self.cells(100.0));
        let mut towns = Vec::with_capacity(n_towns);
        for _ in 0..n_towns {
            let mut p = (0.0, 0.0);
            for _ in 0..30 {
                p = (
                    rng.random_range(margin..=wf - margin),
                    rng.random_range(margin..=hf - margin),
                );
                let i = p.1.round() as usize * w + p.0.round() as usize;
                if self.world.cover[i] != LandCover::Water {
                    break;
                }
            }
            towns.push(p);
        }
        // Through roads: pairs of points on two different edges.
        let n_through = stochastic_round(&mut rng, cfg.through_roads_per_km * side_km);
        let edge_point = |rng: &mut ChaCha8Rng, e: u32| -> P {
            let s = rng.random_range(0.1f32..0.9);
            match e {
                0 => (s * wf, 0.0),
                1 => (wf, s * hf),
                2 => (s * wf, hf),
                _ => (0.0, s * hf),
            }
        };
        let mut nodes = towns.clone();
        let mut through = Vec::new();
        for _ in 0..n_through {
            let e1 = rng.random_range(0..4u32);
            let e2 = (e1 + rng.random_range(1..4u32)) % 4;
            let a = edge_point(&mut rng, e1);
            let b = edge_point(&mut rng, e2);
            through.push((nodes.len(), nodes.len() + 1));
            nodes.push(a);
            nodes.push(b);
        }

        // Minimum spanning tree over all nodes (Prim), so every node is linked.
        let n = nodes.len();
        if n == 0 {
            return (
                0,
                Network {
                    roads: Vec::new(),
                    towns,
                },
            );
        }
        let d2 = |i: usize, j: usize| {
            (nodes[i].0 - nodes[j].0).powi(2) + (nodes[i].1 - nodes[j].1).powi(2)
        };
        let mut in_tree = vec![false; n];
        let mut best = vec![(f32::INFINITY, usize::MAX); n];
        let mut links: Vec<(usize, usize)> = Vec::new();
        in_tree[0] = true;
        for (j, b) in best.iter_mut().enumerate().skip(1) {
            *b = (d2(0, j), 0);
        }
        for _ in 1..n {
            let (j, _) = (0..n)
                .filter(|&j| !in_tree[j])
                .map(|j| (j, best[j].0))
                .fold((usize::MAX, f32::INFINITY), |acc, (j, d)| {
                    if d < acc.1 { (j, d) } else { acc }
                });
            in_tree[j] = true;
            links.push((best[j].1, j));
            for k in 0..n {
                if !in_tree[k] {
                    let dk = d2(j, k);
                    if dk < best[k].0 {
                        best[k] = (dk, j);
                    }
                }
            }
        }
        // Loops: a town's link to the nearest of its 3 nearest nodes not yet linked to it.
        let mut linked: std::collections::HashSet<(usize, usize)> =
            links.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
        for i in 0..towns.len() {
            if rng.random::<f32>() >= cfg.loop_probability {
                continue;
            }
            let mut near = [(f32::INFINITY, usize::MAX); 3];
            for j in (0..n).filter(|&j| j != i) {
                let d = d2(i, j);
                if d < near[2].0 {
                    near[2] = (d, j);
                    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                }
            }
            if let Some(&(_, j)) = near
                .iter()
                .find(|&&(_, j)| j != usize::MAX && !linked.contains(&(i.min(j), i.max(j))))
            {
                linked.insert((i.min(j), i.max(j)));
                links.push((i, j));
            }
        }

        let mut roads = Vec::new();
        for &(a, b) in &through {
            let width_m = uniform(&mut rng, cfg.main_width_m);
            let points = curvy(&mut rng, nodes[a], nodes[b], curvature, max_seg, w, h);
            roads.push(Road { points, width_m });
        }
        for &(a, b) in &links {
            let width_m = uniform(&mut rng, cfg.secondary_width_m);
            let points = curvy(&mut rng, nodes[a], nodes[b], curvature, max_seg, w, h);
            roads.push(Road { points, width_m });
        }
        // Branches: dead ends starting on a vertex of an existing road.
        let n_branch = stochastic_round(&mut rng, cfg.branches_per_km2 * area_km2);
        for _ in 0..n_branch {
            if roads.is_empty() {
                break;
            }
            let total: usize = roads.iter().map(|r: &Road| r.points.len()).sum();
            let mut k = rng.random_range(0..total);
            let ri = roads
                .iter()
                .position(|r| {
                    if k < r.points.len() {
                        true
                    } else {
                        k -= r.points.len();
                        false
                    }
                })
                .expect("k < total");
            let pts = &roads[ri].points;
            let start = pts[k];
            let (p, q) = if k + 1 < pts.len() {
                (pts[k], pts[k + 1])
            } else {
                (pts[k - 1], pts[k])
            };
            let tangent = (q.1 - p.1).atan2(q.0 - p.0);
            let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let dir = tangent + side * (FRAC_PI_2 + rng.random_range(-0.5..0.5));
            let len = self.cells(uniform(&mut rng, cfg.branch_length_m));
            let end = (
                (start.0 + len * dir.cos()).clamp(0.0, wf),
                (start.1 + len * dir.sin()).clamp(0.0, hf),
            );
            let width_m = uniform(&mut rng, cfg.branch_width_m);
            if ((end.0 - start.0).powi(2) + (end.1 - start.1).powi(2)).sqrt() < self.cells(10.0) {
                continue;
            }
            let points = curvy(&mut rng, start, end, curvature, max_seg, w, h);
            roads.push(Road { points, width_m });
        }

        // Paint.
        let cover = &mut self.world.cover;
        for r in &roads {
            let rad = (r.width_m / (2.0 * self.res)).max(1.0);
            for seg in r.points.windows(2) {
                for_each_in_capsule(w, h, seg[0], seg[1], rad, |x, y| {
                    cover[y * w + x] = LandCover::Road
                });
            }
        }
        (n, Network { roads, towns })
    }

    /// Buildings along the roads; returns how many were placed.
    fn buildings(&mut self, roads: &[Road], towns: &[P]) -> usize {
        let cfg = &self.cfg.buildings;
        if cfg.density <= 0.0 {
            return 0;
        }
        let mut rng = stream_rng(self.cfg.seed, stream::BUILDINGS);
        let settlement = Fbm::new(self.cfg.seed, stream::SETTLEMENT, 500.0, 2, self.res);
        let (w, h) = (self.w, self.h);
        let spacing = self.cells(cfg.attempt_spacing_m);
        let town_r = self.cells(250.0);
        let yard = self.cells(cfg.yard_m);
        let margin = 1.0f32.max(self.cells(1.0));
        let mut placed = 0;
        let mut cells = Vec::new();
        for road in roads {
            let road_half = (road.width_m / (2.0 * self.res)).max(1.0);
            let mut next = spacing * rng.random_range(0.2..1.0);
            let mut walked = 0.0f32;
            for seg in road.points.windows(2) {
                let (p, q) = (seg[0], seg[1]);
                let len = ((q.0 - p.0).powi(2) + (q.1 - p.1).powi(2)).sqrt();
                if len <= 0.0 {
                    continue;
                }
                let dir = (q.1 - p.1).atan2(q.0 - p.0);
                while next <= walked + len {
                    let t = (next - walked) / len;
                    next += spacing * rng.random_range(0.6..1.4);
                    let at = (p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1));
                    let d_town = towns
                        .iter()
                        .map(|tn| ((tn.0 - at.0).powi(2) + (tn.1 - at.1).powi(2)).sqrt())
                        .fold(f32::INFINITY, f32::min);
                    let s = (1.5 * settlement.sample(at.0, at.1)
                        + (1.0 - d_town / town_r).max(0.0))
                    .clamp(0.0, 1.0);
                    let u: f32 = rng.random();
                    let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
                    let hu = self.cells(uniform(&mut rng, cfg.length_m)) * 0.5;
                    let hv = self.cells(uniform(&mut rng, cfg.depth_m)) * 0.5;
                    let setback = self.cells(uniform(&mut rng, cfg.setback_m));
                    let rot = dir + rng.random_range(-0.1..0.1);
                    let height = height_u8(uniform(&mut rng, cfg.height_m));
                    if u >= cfg.density * s {
                        continue;
                    }
                    let off = road_half + setback + hv + margin;
                    let (nx, ny) = (-dir.sin() * side, dir.cos() * side);
                    let c = (at.0 + nx * off, at.1 + ny * off);
                    if !rect_inside(w, h, c, rot, hu + margin, hv + margin) {
                        continue;
                    }
                    let cover = &self.world.cover;
                    let mut ok = true;
                    for_each_in_rect(w, h, c, rot, hu + margin, hv + margin, |x, y| {
                        ok &= !matches!(
                            cover[y * w + x],
                            LandCover::Road | LandCover::Water | LandCover::Building
                        );
                    });
                    if !ok {
                        continue;
                    }
                    let cover = &mut self.world.cover;
                    for_each_in_rect(w, h, c, rot, hu + yard, hv + yard, |x, y| {
                        let i = y * w + x;
                        if matches!(
                            cover[i],
                            LandCover::Field | LandCover::YoungForest | LandCover::Forest
                        ) {
                            cover[i] = LandCover::Grass;
                        }
                    });
                    cells.clear();
                    for_each_in_rect(w, h, c, rot, hu, hv, |x, y| cells.push(y * w + x));
                    for &i in &cells {
                        cover[i] = LandCover::Building;
                        self.world.object_height[i] = height;
                    }
                    placed += 1;
                }
                walked += len;
            }
        }
        placed
    }

    /// The reference's obstacles (§4.3).
    fn obstacles(&mut self) -> Vec<ObstacleStat> {
        let cfg = self.cfg;
        let (w, h, res) = (self.w, self.h, self.res);
        let mut counts = [0usize; 13];
        for c in &self.world.cover {
            counts[*c as usize] += 1;
        }
        let n = w * h;
        let cover = &self.world.cover;
        // Sampling reads the cover before any obstacle is painted, one RNG stream per rule.
        let sampled: Vec<(ObstacleStat, Vec<Obstacle>)> = cfg
            .obstacles
            .par_iter()
            .enumerate()
            .map(|(ri, rule)| {
                let parent_cells = counts[rule.parent as usize];
                let area = parent_cells as f64 * (res as f64 * res as f64);
                let count = (area * rule.density_per_m2 as f64).floor() as usize;
                let mut rng = stream_rng(cfg.seed, stream::OBSTACLES + ri as u64);
                let mut out = Vec::with_capacity(count);
                while out.len() < count {
                    let i = rng.random_range(0..n);
                    if cover[i] != rule.parent {
                        continue;
                    }
                    let d = uniform(&mut rng, rule.diameter_m);
                    let height = match rule.height_m {
                        Some(r) => uniform(&mut rng, r),
                        None => d,
                    };
                    let angle = if rule.kind == ObstacleKind::FallenTree {
                        rng.random_range(0.0..PI)
                    } else {
                        0.0
                    };
                    out.push(Obstacle {
                        x: (i % w) as i32,
                        y: (i / w) as i32,
                        diameter_m: d,
                        height: height_u8(height),
                        angle,
                    });
                }
                let stat = ObstacleStat {
                    parent: rule.parent,
                    kind: rule.kind,
                    parent_cells,
                    count,
                };
                (stat, out)
            })
            .collect();

        let mut order: Vec<usize> = (0..cfg.obstacles.len()).collect();
        order.sort_by_key(|&i| (cfg.obstacles[i].kind.paint_rank(), i));
        for ri in order {
            let rule = &cfg.obstacles[ri];
            let class = rule.kind.cover();
            for o in &sampled[ri].1 {
                let world = &mut self.world;
                let mut paint = |x: usize, y: usize| {
                    let i = y * w + x;
                    if obstacle_may_cover(world.cover[i]) {
                        world.cover[i] = class;
                        world.object_height[i] = o.height;
                    }
                };
                match rule.kind {
                    ObstacleKind::FallenTree => {
                        // A `length × diameter` bar: a 4-connected traversal of its centre line
                        // (no see-through gaps at 1 m cells) plus the cells within half its width.
                        let half_len = rule.length_m / (2.0 * res);
                        let (s, c) = o.angle.sin_cos();
                        let (cx, cy) = (o.x as f32, o.y as f32);
                        let a = (cx - half_len * c, cy - half_len * s);
                        let b = (cx + half_len * c, cy + half_len * s);
                        for_each_on_segment(w, h, a, b, &mut paint);
                        let half_w = o.diameter_m / (2.0 * res);
                        if half_w > 0.5 {
                            for_each_in_capsule(w, h, a, b, half_w, &mut paint);
                        }
                    }
                    _ => {
                        // Reference bug fix (§4.3): the authors draw a filled circle of radius
                        // `min(1, int(Ø/res))`, i.e. 0 or 1 pixel whatever the size (intended
                        // `max`). We use radius max(1, round(Ø / (2·res))) cells — the object's
                        // radius, at least one cell — so every obstacle covers at least the
                        // 5-cell plus of radius 1 and large objects at fine resolutions grow.
                        let r = ((o.diameter_m / (2.0 * res)).round() as i32).max(1);
                        for dy in -r..=r {
                            for dx in -r..=r {
                                if dx * dx + dy * dy > r * r {
                                    continue;
                                }
                                let (x, y) = (o.x + dx, o.y + dy);
                                if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                                    paint(x as usize, y as usize);
                                }
                            }
                        }
                    }
                }
            }
        }
        sampled.into_iter().map(|(s, _)| s).collect()
    }
}

struct Obstacle {
    x: i32,
    y: i32,
    diameter_m: f32,
    height: u8,
    angle: f32,
}

/// Voronoi parcels along one row: jittered lattice points, each with a uniform value; a cell
/// takes the value of its nearest point. Caches the 3 × 3 neighbourhood while the lattice
/// column is unchanged.
struct ParcelRow {
    seed: u64,
    size: f32,
    y: f32,
    jy: i32,
    cur: i32,
    pts: [(f32, f32, f32); 9],
}

impl ParcelRow {
    fn new(seed: u64, size: f32, y: f32) -> Self {
        Self {
            seed,
            size,
            y,
            jy: fast_floor(y / size),
            cur: i32::MIN,
            pts: [(0.0, 0.0, 0.0); 9],
        }
    }

    fn value(&mut self, x: f32) -> f32 {
        let jx = fast_floor(x / self.size);
        if jx != self.cur {
            self.cur = jx;
            let mut k = 0;
            for dj in -1..=1 {
                for di in -1..=1 {
                    let (i, j) = (jx + di, self.jy + dj);
                    let hsh = lattice_hash(self.seed, i, j);
                    let px = (i as f32 + 0.1 + 0.8 * unit(hsh)) * self.size;
                    let py = (j as f32 + 0.1 + 0.8 * unit(splitmix64(hsh))) * self.size;
                    self.pts[k] = (px, py, unit(splitmix64(hsh ^ 0x5555)));
                    k += 1;
                }
            }
        }
        let mut best = (f32::INFINITY, 0.0);
        for &(px, py, v) in &self.pts {
            let d = (px - x).powi(2) + (py - self.y).powi(2);
            if d < best.0 {
                best = (d, v);
            }
        }
        best.1
    }
}

#[cfg(test)]
mod tests {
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
}
