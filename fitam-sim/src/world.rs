//! Land-cover worlds: the classes, their true costs, and the world grid.

use fitam_core::CellIndex;
use serde::{Deserialize, Serialize};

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
        (cell.x >= 0
            && cell.y >= 0
            && (cell.x as usize) < self.width
            && (cell.y as usize) < self.height)
            .then(|| cell.y as usize * self.width + cell.x as usize)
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
