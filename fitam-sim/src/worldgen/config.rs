//! The generator's configuration: what the world holds and how much of it, validated field by
//! field.

use serde::{Deserialize, Serialize};

use crate::world::{LandCover, MAX_WORLD_SIDE, WorldError};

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
    pub(super) fn paint_rank(self) -> u8 {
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
