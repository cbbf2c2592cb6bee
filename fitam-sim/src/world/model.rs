//! The land-cover classes with their true costs, and the world grid with its summary.

use std::fmt;

use fitam_core::CellIndex;
use serde::{Deserialize, Serialize};

use super::WorldError;

/// Land-cover classes of the reference (`semantic_class_to_occ_grid_cost`), plus the obstacle
/// classes placed on top of them. Discriminants are the class ids stored in world PNGs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(u8)]
pub enum LandCover {
    /// 0.2 s/m.
    Road = 0,
    /// 0.333 s/m.
    Field = 1,
    /// 0.5 s/m.
    Grass = 2,
    /// 1 s/m.
    YoungForest = 3,
    /// 2 s/m.
    Forest = 4,
    /// 4 s/m.
    Marsh = 5,
    /// 10 s/m.
    Beach = 6,
    /// Impassable, not occluding.
    Water = 7,
    /// Impassable, occluding.
    Building = 8,
    /// Impassable, occluding.
    Tree = 9,
    /// Impassable, occluding.
    Rock = 10,
    /// 10 s/m, occluding.
    Bush = 11,
    /// 10 s/m, occluding.
    FallenTree = 12,
}

impl LandCover {
    /// Every class, in id order.
    pub const ALL: [LandCover; 13] = [
        LandCover::Road,
        LandCover::Field,
        LandCover::Grass,
        LandCover::YoungForest,
        LandCover::Forest,
        LandCover::Marsh,
        LandCover::Beach,
        LandCover::Water,
        LandCover::Building,
        LandCover::Tree,
        LandCover::Rock,
        LandCover::Bush,
        LandCover::FallenTree,
    ];

    /// The class with id `id`.
    pub fn from_id(id: u8) -> Option<Self> {
        Self::ALL.get(id as usize).copied()
    }

    /// True traversal cost, s/m (+inf impassable), as in the reference.
    pub fn cost(self) -> f32 {
        match self {
            LandCover::Road => 0.2,
            LandCover::Field => 0.333,
            LandCover::Grass => 0.5,
            LandCover::YoungForest => 1.0,
            LandCover::Forest => 2.0,
            LandCover::Marsh => 4.0,
            LandCover::Beach | LandCover::Bush | LandCover::FallenTree => 10.0,
            LandCover::Water | LandCover::Building | LandCover::Tree | LandCover::Rock => {
                f32::INFINITY
            }
        }
    }

    /// Blocks the line of sight (reference: structure, buildings, trees, rocks, bushes, fallen
    /// trees; water does not).
    pub fn occludes(self) -> bool {
        matches!(
            self,
            LandCover::Building
                | LandCover::Tree
                | LandCover::Rock
                | LandCover::Bush
                | LandCover::FallenTree
        )
    }

    /// Lower-case name, as used in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            LandCover::Road => "road",
            LandCover::Field => "field",
            LandCover::Grass => "grass",
            LandCover::YoungForest => "young_forest",
            LandCover::Forest => "forest",
            LandCover::Marsh => "marsh",
            LandCover::Beach => "beach",
            LandCover::Water => "water",
            LandCover::Building => "building",
            LandCover::Tree => "tree",
            LandCover::Rock => "rock",
            LandCover::Bush => "bush",
            LandCover::FallenTree => "fallen_tree",
        }
    }
}

/// A world grid (conventions in the crate docs): land cover per cell, the height of the object
/// standing on it (0 for open ground; trees, buildings, rocks, …), and optional terrain.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Columns (east).
    pub width: usize,
    /// Rows (north).
    pub height: usize,
    /// Cell edge, metres.
    pub resolution: f32,
    /// Land cover, row-major.
    pub cover: Vec<LandCover>,
    /// Height of the object on each cell above the ground, metres (0 = none).
    pub object_height: Vec<u8>,
    /// Ground elevation per cell, metres; None for flat ground at 0 m.
    pub elevation: Option<Vec<f32>>,
}

impl World {
    /// Row-major index of `cell`, or None outside the world.
    #[inline]
    pub fn index(&self, cell: CellIndex) -> Option<usize> {
        crate::row_major_index(self.width, self.height, cell)
    }

    /// Land cover at `cell`, or None outside.
    #[inline]
    pub fn cover_at(&self, cell: CellIndex) -> Option<LandCover> {
        self.index(cell).map(|i| self.cover[i])
    }

    /// True cost at `cell` (s/m), or None outside.
    #[inline]
    pub fn cost_at(&self, cell: CellIndex) -> Option<f32> {
        self.cover_at(cell).map(LandCover::cost)
    }

    /// Ground elevation at `cell`, metres (0 on flat worlds and outside).
    #[inline]
    pub fn elevation_at(&self, cell: CellIndex) -> f32 {
        match (&self.elevation, self.index(cell)) {
            (Some(e), Some(i)) => e[i],
            _ => 0.0,
        }
    }

    /// The true cost of every cell, row-major.
    pub fn cost_grid(&self) -> Vec<f32> {
        self.cover.iter().map(|c| c.cost()).collect()
    }
}

impl LandCover {
    /// An obstacle class placed on top of a land-cover class (tree, rock, bush, fallen tree).
    pub fn is_obstacle(self) -> bool {
        matches!(
            self,
            LandCover::Tree | LandCover::Rock | LandCover::Bush | LandCover::FallenTree
        )
    }
}

impl World {
    /// A world of `width × height` cells at `resolution` m, every cell `cover`, no objects, flat.
    pub fn filled(width: usize, height: usize, resolution: f32, cover: LandCover) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            resolution,
            cover: vec![cover; n],
            object_height: vec![0; n],
            elevation: None,
        }
    }

    /// Number of cells.
    #[inline]
    pub fn cell_count(&self) -> usize {
        self.width * self.height
    }

    /// Whether `cell` lies inside the world.
    #[inline]
    pub fn contains(&self, cell: CellIndex) -> bool {
        self.index(cell).is_some()
    }

    /// The cell of row-major index `i` (`i < cell_count()`).
    #[inline]
    pub fn cell_of(&self, i: usize) -> CellIndex {
        CellIndex::new((i % self.width) as i32, (i / self.width) as i32)
    }

    /// Sets the land cover at `cell` (ignored outside); returns whether it was inside.
    pub fn set_cover(&mut self, cell: CellIndex, cover: LandCover) -> bool {
        match self.index(cell) {
            Some(i) => {
                self.cover[i] = cover;
                true
            }
            None => false,
        }
    }

    /// Checks the invariants every consumer relies on: a non-empty grid, a finite positive
    /// resolution, and every per-cell vector of length `width · height`, finite elevations.
    pub fn validate(&self) -> Result<(), WorldError> {
        let bad = |r: String| Err(WorldError::InvalidWorld(r));
        if self.width == 0 || self.height == 0 {
            return bad(format!("empty grid {}×{}", self.width, self.height));
        }
        if self.width > MAX_WORLD_SIDE || self.height > MAX_WORLD_SIDE {
            return bad(format!(
                "grid {}×{} exceeds {MAX_WORLD_SIDE} cells per side",
                self.width, self.height
            ));
        }
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return bad(format!(
                "resolution {} m is not finite and positive",
                self.resolution
            ));
        }
        let n = self.cell_count();
        if self.cover.len() != n {
            return bad(format!(
                "cover has {} cells, expected {n}",
                self.cover.len()
            ));
        }
        if self.object_height.len() != n {
            return bad(format!(
                "object_height has {} cells, expected {n}",
                self.object_height.len()
            ));
        }
        if let Some(e) = &self.elevation {
            if e.len() != n {
                return bad(format!("elevation has {} cells, expected {n}", e.len()));
            }
            if let Some(i) = e.iter().position(|v| !v.is_finite()) {
                let c = self.cell_of(i);
                return bad(format!("elevation at ({}, {}) is {}", c.x, c.y, e[i]));
            }
        }
        Ok(())
    }

    /// Cell counts and fractions per class.
    pub fn summary(&self) -> WorldSummary {
        let mut counts = [0u64; 13];
        for c in &self.cover {
            counts[*c as usize] += 1;
        }
        let elevation_range = self.elevation.as_ref().map(|e| {
            e.iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                    (lo.min(v), hi.max(v))
                })
        });
        WorldSummary {
            width: self.width,
            height: self.height,
            resolution: self.resolution,
            counts,
            elevation_range,
        }
    }
}

/// Largest accepted side of a world, cells (64 Ki; a 5 km world at 1 m is 5000).
pub const MAX_WORLD_SIDE: usize = 1 << 16;

/// Per-class cell counts of a world ([`World::summary`]).
#[derive(Debug, Clone, PartialEq)]
pub struct WorldSummary {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Cell edge, metres.
    pub resolution: f32,
    /// Cells per class, indexed by class id.
    pub counts: [u64; 13],
    /// (min, max) ground elevation, metres, when the world has terrain.
    pub elevation_range: Option<(f32, f32)>,
}

impl WorldSummary {
    /// Fraction of the world's cells in `class` (0 for an empty world).
    pub fn fraction(&self, class: LandCover) -> f64 {
        let n: u64 = self.counts.iter().sum();
        if n == 0 {
            0.0
        } else {
            self.counts[class as usize] as f64 / n as f64
        }
    }

    /// Summed fraction of several classes.
    pub fn fraction_of(&self, classes: &[LandCover]) -> f64 {
        classes.iter().map(|&c| self.fraction(c)).sum()
    }

    /// `(class, fraction)` for every class, in id order.
    pub fn fractions(&self) -> [(LandCover, f64); 13] {
        LandCover::ALL.map(|c| (c, self.fraction(c)))
    }
}

impl fmt::Display for WorldSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}×{} cells at {} m ({:.0} m × {:.0} m)",
            self.width,
            self.height,
            self.resolution,
            self.width as f32 * self.resolution,
            self.height as f32 * self.resolution
        )?;
        for (c, frac) in self.fractions() {
            writeln!(
                f,
                "  {:<12} {:>7.3} %  ({} cells)",
                c.name(),
                100.0 * frac,
                self.counts[c as usize]
            )?;
        }
        if let Some((lo, hi)) = self.elevation_range {
            writeln!(f, "  elevation {lo:.2} … {hi:.2} m")?;
        }
        Ok(())
    }
}
