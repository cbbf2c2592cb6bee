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

use crate::world::{LandCover, World, WorldError};

mod buildings;
mod config;
mod land;
mod noise;
mod obstacles;
mod roads;
mod shapes;
mod water;

pub use config::{
    BuildingConfig, LandConfig, ObstacleKind, ObstacleRule, ReliefConfig, RoadConfig, WaterConfig,
    WorldConfig,
};

use shapes::{P, polyline_length};

/// Version of the generator's output. Bumped whenever the same config would produce a
/// different world; recorded in `world.json`.
pub const GENERATOR_VERSION: u32 = 1;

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

pub(super) mod stream {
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

pub(super) fn height_u8(h: f32) -> u8 {
    h.round().clamp(1.0, 255.0) as u8
}

pub(super) struct Gen<'a> {
    pub(super) cfg: &'a WorldConfig,
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) res: f32,
    pub(super) world: World,
}

pub(super) const NATURAL: [LandCover; 4] = [
    LandCover::Field,
    LandCover::Grass,
    LandCover::YoungForest,
    LandCover::Forest,
];

pub(super) fn is_natural(c: LandCover) -> bool {
    NATURAL.contains(&c)
}

impl<'a> Gen<'a> {
    pub(super) fn new(cfg: &'a WorldConfig) -> Self {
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
    pub(super) fn cells(&self, m: f32) -> f32 {
        m / self.res
    }

    /// Positions of the quantile sample grid (≤ 256 × 256).
    pub(super) fn sample_points(&self) -> Vec<P> {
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
}

#[cfg(test)]
mod tests;
