//! Local costmaps (`nav_msgs/OccupancyGrid`, `grid_map_msgs/GridMap`) as s/m cells in their
//! own frame, and the hindsight map they accumulate into: tiles allocated where cells were
//! observed, so memory grows with the area covered, not with the drive's length.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::msgs;
use crate::tf::Rigid;

/// Nav2's byte → s/m mapping for `OccupancyGrid` cells.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OccupancyMapping {
    /// Cost of a free cell (value 0), s/m.
    pub free_cost: f32,
    /// Cost of the highest value below `lethal`, s/m; values between are linear.
    pub max_cost: f32,
    /// Values at or above this are impassable (+inf); Nav2 publishes lethal as 100 and
    /// inscribed as 99.
    pub lethal: i8,
}

impl Default for OccupancyMapping {
    /// 0 → 0.2 s/m (5 m/s, the robot's top speed), 98 → 2 s/m (0.5 m/s), ≥ 99 impassable.
    fn default() -> Self {
        Self {
            free_cost: 0.2,
            max_cost: 2.0,
            lethal: 99,
        }
    }
}

impl OccupancyMapping {
    /// Checks the fields: costs finite, `0 ≤ free_cost ≤ max_cost`, `lethal` in 1..=100.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(self.free_cost.is_finite() && self.free_cost >= 0.0) {
            return Err((
                "occupancy.free_cost",
                format!("{} (must be ≥ 0)", self.free_cost),
            ));
        }
        if !(self.max_cost.is_finite() && self.max_cost >= self.free_cost) {
            return Err((
                "occupancy.max_cost",
                format!("{} (must be finite and ≥ free_cost)", self.max_cost),
            ));
        }
        if !(1..=100).contains(&self.lethal) {
            return Err((
                "occupancy.lethal",
                format!("{} (must be in 1..=100)", self.lethal),
            ));
        }
        Ok(())
    }

    /// The s/m of one cell value (NaN unknown: −1 / 255, or any value outside −1..=100).
    pub fn cost(&self, v: i8) -> f32 {
        if !(0..=100).contains(&v) {
            f32::NAN
        } else if v >= self.lethal {
            f32::INFINITY
        } else {
            let top = (self.lethal - 1).max(1) as f32;
            self.free_cost + (self.max_cost - self.free_cost) * (v as f32 / top).min(1.0)
        }
    }
}

/// Why a local costmap message cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    /// Resolution not finite and > 0, or a size of zero / beyond the limit.
    #[error("grid geometry: {0}")]
    Geometry(String),
    /// The cost layer is not in the GridMap.
    #[error("layer `{layer}` is not among the grid map's layers {layers:?}")]
    MissingLayer {
        /// The layer configured.
        layer: String,
        /// The layers present.
        layers: Vec<String>,
    },
    /// A layer's array does not match the map's size or layout.
    #[error("layer `{layer}`: {what}")]
    Layout {
        /// The layer.
        layer: String,
        /// What was wrong.
        what: String,
    },
}

/// Largest side of one local grid, cells.
const MAX_GRID_SIDE: u64 = 16_384;
/// Most map cells one local grid may cover (a 4 km square at 1 m).
pub const MAX_GRID_CELLS: usize = 1 << 24;

enum Cells {
    /// Row-major from the origin corner, x along a row.
    Occupancy { values: Vec<f32> },
    /// grid_map's buffer: index (0, 0) at the +x/+y corner, row i along x, circular start.
    GridMap {
        cost: Vec<f32>,
        cover: Option<Vec<f32>>,
        column_major: bool,
        start: (usize, usize),
    },
}

/// A local costmap in its own frame.
pub struct LocalGrid {
    /// The frame its pose is given in.
    pub frame: String,
    /// Stamp, ns.
    pub stamp_ns: u64,
    /// The grid's pose (OccupancyGrid: the origin corner; GridMap: the centre) in `frame`.
    pose: Rigid,
    resolution: f64,
    /// Cells along x (OccupancyGrid width, GridMap rows).
    nx: usize,
    /// Cells along y.
    ny: usize,
    cells: Cells,
}

fn check_geometry(resolution: f64, nx: u64, ny: u64) -> Result<(), GridError> {
    if !(resolution.is_finite() && resolution > 0.0) {
        return Err(GridError::Geometry(format!("resolution {resolution}")));
    }
    if nx == 0 || ny == 0 || nx > MAX_GRID_SIDE || ny > MAX_GRID_SIDE {
        return Err(GridError::Geometry(format!(
            "{nx} × {ny} cells (each side 1..={MAX_GRID_SIDE})"
        )));
    }
    Ok(())
}

impl LocalGrid {
    /// An `OccupancyGrid` with its bytes mapped to s/m.
    pub fn occupancy(
        msg: &msgs::OccupancyGrid,
        mapping: &OccupancyMapping,
    ) -> Result<Self, GridError> {
        let (nx, ny) = (msg.info.width as u64, msg.info.height as u64);
        check_geometry(msg.info.resolution as f64, nx, ny)?;
        if msg.data.len() as u64 != nx * ny {
            return Err(GridError::Layout {
                layer: "data".into(),
                what: format!("{} cells for {nx} × {ny}", msg.data.len()),
            });
        }
        Ok(Self {
            frame: msg.header.frame_id.clone(),
            stamp_ns: msg.header.stamp.to_ns(),
            pose: Rigid::from_pose(&msg.info.origin),
            resolution: msg.info.resolution as f64,
            nx: nx as usize,
            ny: ny as usize,
            cells: Cells::Occupancy {
                values: msg.data.iter().map(|&b| mapping.cost(b as i8)).collect(),
            },
        })
    }

    /// A `GridMap`'s `layer` (s/m, NaN unobserved) and optionally its `cover_layer`.
    pub fn grid_map(
        msg: &msgs::GridMap,
        layer: &str,
        cover_layer: Option<&str>,
    ) -> Result<Self, GridError> {
        let res = msg.info.resolution;
        let side = |len: f64| {
            let n = (len / res).round();
            if n.is_finite() && n >= 0.0 {
                n as u64
            } else {
                0
            }
        };
        let (nx, ny) = (side(msg.info.length_x), side(msg.info.length_y));
        check_geometry(res, nx, ny)?;
        if msg.layers.len() != msg.data.len() {
            return Err(GridError::Layout {
                layer: "data".into(),
                what: format!("{} layers but {} arrays", msg.layers.len(), msg.data.len()),
            });
        }
        let get = |name: &str| -> Result<(Vec<f32>, bool), GridError> {
            let i = msg.layers.iter().position(|l| l == name).ok_or_else(|| {
                GridError::MissingLayer {
                    layer: name.into(),
                    layers: msg.layers.clone(),
                }
            })?;
            let a = &msg.data[i];
            let bad = |what: String| GridError::Layout {
                layer: name.into(),
                what,
            };
            let off = a.layout.data_offset as usize;
            let n = (nx * ny) as usize;
            if a.data.len() < off || a.data.len() - off != n {
                return Err(bad(format!(
                    "{} elements after offset {off} for {nx} × {ny}",
                    a.data.len().saturating_sub(off)
                )));
            }
            // grid_map writes dim[0] = the outer index: `column_index` for its column-major
            // (Eigen default) storage.
            let column_major = match a.layout.dim.first().map(|d| d.label.as_str()) {
                Some("column_index") | None => true,
                Some("row_index") => false,
                Some(other) => return Err(bad(format!("unknown outer dimension `{other}`"))),
            };
            if let [outer, inner] = &a.layout.dim[..] {
                let (o, i) = if column_major { (ny, nx) } else { (nx, ny) };
                if outer.size as u64 != o || inner.size as u64 != i {
                    return Err(bad(format!(
                        "dimensions {} × {} for {nx} × {ny}",
                        outer.size, inner.size
                    )));
                }
            }
            Ok((a.data[off..].to_vec(), column_major))
        };
        let (cost, column_major) = get(layer)?;
        let cover = match cover_layer {
            Some(c) if msg.layers.iter().any(|l| l == c) => Some(get(c)?.0),
            _ => None,
        };
        Ok(Self {
            frame: msg.header.frame_id.clone(),
            stamp_ns: msg.header.stamp.to_ns(),
            pose: Rigid::from_pose(&msg.info.pose),
            resolution: res,
            nx: nx as usize,
            ny: ny as usize,
            cells: Cells::GridMap {
                cost,
                cover,
                column_major,
                start: (
                    msg.outer_start_index as usize % nx as usize,
                    msg.inner_start_index as usize % ny as usize,
                ),
            },
        })
    }

    /// Cell edge, metres.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// `(cost, cover)` at point `(x, y)` of the grid's own frame (before its pose), or None
    /// outside.
    fn sample(&self, lx: f64, ly: f64) -> Option<(f32, Option<f32>)> {
        let r = self.resolution;
        match &self.cells {
            Cells::Occupancy { values } => {
                let (c, w) = ((lx / r).floor(), (ly / r).floor());
                if c < 0.0 || w < 0.0 || c >= self.nx as f64 || w >= self.ny as f64 {
                    return None;
                }
                Some((values[w as usize * self.nx + c as usize], None))
            }
            Cells::GridMap {
                cost,
                cover,
                column_major,
                start,
            } => {
                let hx = self.nx as f64 * r / 2.0;
                let hy = self.ny as f64 * r / 2.0;
                let (i, j) = (((hx - lx) / r).floor(), ((hy - ly) / r).floor());
                if i < 0.0 || j < 0.0 || i >= self.nx as f64 || j >= self.ny as f64 {
                    return None;
                }
                let row = (i as usize + start.0) % self.nx;
                let col = (j as usize + start.1) % self.ny;
                let at = if *column_major {
                    col * self.nx + row
                } else {
                    row * self.ny + col
                };
                Some((cost[at], cover.as_ref().map(|c| c[at])))
            }
        }
    }

    /// The grid's corners in its own frame (before its pose).
    fn local_corners(&self) -> [[f64; 2]; 4] {
        let (lx, ly) = (
            self.nx as f64 * self.resolution,
            self.ny as f64 * self.resolution,
        );
        match self.cells {
            Cells::Occupancy { .. } => [[0.0, 0.0], [lx, 0.0], [0.0, ly], [lx, ly]],
            Cells::GridMap { .. } => {
                let (hx, hy) = (lx / 2.0, ly / 2.0);
                [[-hx, -hy], [hx, -hy], [-hx, hy], [hx, hy]]
            }
        }
    }
}

/// A map's fixed extent: its first cell and size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapBounds {
    /// Cell index `[x, y]` of the first cell.
    pub origin: [i32; 2],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

/// Largest hindsight map, cells.
pub const MAX_MAP_CELLS: usize = 1 << 28;

const TILE: i32 = 64;

struct Tile {
    cost: Box<[f32]>,
    cover: Box<[u8]>,
}

/// The hindsight map: every observed cell, the latest observation winning.
pub struct Accumulator {
    resolution: f64,
    bounds: Option<MapBounds>,
    cover_classes: usize,
    tiles: HashMap<(i32, i32), Tile>,
    min: (i32, i32),
    max: (i32, i32),
    /// Observed cells that fell outside fixed bounds.
    pub cells_outside: u64,
}

/// The accumulated map, dense, row-major from `origin` (y north).
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    /// Cell index of element 0.
    pub origin: [i32; 2],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Cell edge, metres.
    pub resolution: f32,
    /// s/m, +inf impassable, NaN never observed.
    pub cost: Vec<f32>,
    /// Cover class per cell (255 unknown), if a cover layer was read.
    pub cover: Option<Vec<u8>>,
}

impl Accumulator {
    /// An empty map of `resolution` metres per cell, optionally of fixed `bounds`, with
    /// `cover_classes` cover classes (0: no cover layer).
    pub fn new(resolution: f64, bounds: Option<MapBounds>, cover_classes: usize) -> Self {
        Self {
            resolution,
            bounds,
            cover_classes,
            tiles: HashMap::new(),
            min: (i32::MAX, i32::MAX),
            max: (i32::MIN, i32::MIN),
            cells_outside: 0,
        }
    }

    /// Cell edge, metres.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    fn set(&mut self, x: i32, y: i32, cost: f32, cover: Option<f32>) {
        if let Some(b) = self.bounds {
            let (dx, dy) = (x as i64 - b.origin[0] as i64, y as i64 - b.origin[1] as i64);
            if dx < 0 || dy < 0 || dx >= b.width as i64 || dy >= b.height as i64 {
                self.cells_outside += 1;
                return;
            }
        }
        let key = (x.div_euclid(TILE), y.div_euclid(TILE));
        let tile = self.tiles.entry(key).or_insert_with(|| Tile {
            cost: vec![f32::NAN; (TILE * TILE) as usize].into(),
            cover: vec![255; (TILE * TILE) as usize].into(),
        });
        let at = (y.rem_euclid(TILE) * TILE + x.rem_euclid(TILE)) as usize;
        tile.cost[at] = cost;
        if let Some(c) = cover {
            let class = if c.fract() == 0.0 && c >= 0.0 && (c as usize) < self.cover_classes {
                c as u8
            } else {
                255
            };
            tile.cover[at] = class;
        }
        self.min = (self.min.0.min(x), self.min.1.min(y));
        self.max = (self.max.0.max(x), self.max.1.max(y));
    }

    /// Writes the grid's observed cells, the grid placed in the map's frame by `to_map`;
    /// returns how many cells were written. A grid covering more than [`MAX_GRID_CELLS`] map
    /// cells is refused.
    pub fn add(&mut self, grid: &LocalGrid, to_map: &Rigid) -> Result<u64, GridError> {
        let placed = to_map.then(&grid.pose);
        let back = placed.inverse();
        let r = self.resolution;
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for [cx, cy] in grid.local_corners() {
            let p = placed
                .then(&Rigid::new([cx, cy, 0.0], [0.0, 0.0, 0.0, 1.0]))
                .t;
            (x0, y0, x1, y1) = (x0.min(p[0]), y0.min(p[1]), x1.max(p[0]), y1.max(p[1]));
        }
        let lim = (i32::MAX / 2) as f64;
        let cell = |v: f64| (v / r + 0.5).floor().clamp(-lim, lim) as i32;
        let (i0, j0, i1, j1) = (cell(x0), cell(y0), cell(x1), cell(y1));
        let span = (i1 as i64 - i0 as i64 + 1) * (j1 as i64 - j0 as i64 + 1);
        if !placed.is_finite() || span > MAX_GRID_CELLS as i64 {
            return Err(GridError::Geometry(format!(
                "the grid covers {span} map cells (at most {MAX_GRID_CELLS}) or its pose is not finite"
            )));
        }
        let use_cover = self.cover_classes > 0;
        let mut written = 0;
        let z = placed.t[2];
        for j in j0..=j1 {
            for i in i0..=i1 {
                let l = back.then(&Rigid::new(
                    [i as f64 * r, j as f64 * r, z],
                    [0.0, 0.0, 0.0, 1.0],
                ));
                let Some((cost, cover)) = grid.sample(l.t[0], l.t[1]) else {
                    continue;
                };
                // Latest observation wins; unknown cells are no observation.
                if cost.is_nan() || cost < 0.0 {
                    continue;
                }
                self.set(i, j, cost, if use_cover { cover } else { None });
                written += 1;
            }
        }
        Ok(written)
    }

    /// The dense map: the fixed bounds, or the bounding box of the observed cells (one NaN
    /// cell at the origin if none was observed).
    pub fn finish(self) -> Result<Map, GridError> {
        let (origin, w, h) = match self.bounds {
            Some(b) => (b.origin, b.width, b.height),
            None if self.tiles.is_empty() => ([0, 0], 1, 1),
            None => (
                [self.min.0, self.min.1],
                (self.max.0 as i64 - self.min.0 as i64 + 1) as usize,
                (self.max.1 as i64 - self.min.1 as i64 + 1) as usize,
            ),
        };
        if w.checked_mul(h).is_none_or(|n| n > MAX_MAP_CELLS) {
            return Err(GridError::Geometry(format!(
                "the observed area is {w} × {h} cells, more than {MAX_MAP_CELLS}"
            )));
        }
        let mut cost = vec![f32::NAN; w * h];
        let mut cover = (self.cover_classes > 0).then(|| vec![255u8; w * h]);
        for (&(tx, ty), tile) in &self.tiles {
            for ly in 0..TILE {
                for lx in 0..TILE {
                    let (x, y) = (
                        tx as i64 * TILE as i64 + lx as i64 - origin[0] as i64,
                        ty as i64 * TILE as i64 + ly as i64 - origin[1] as i64,
                    );
                    if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                        continue;
                    }
                    let at = (ly * TILE + lx) as usize;
                    let to = y as usize * w + x as usize;
                    cost[to] = tile.cost[at];
                    if let Some(c) = &mut cover {
                        c[to] = tile.cover[at];
                    }
                }
            }
        }
        Ok(Map {
            origin,
            width: w,
            height: h,
            resolution: self.resolution as f32,
            cost,
            cover,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn occ(frame: &str, origin: (f64, f64), w: u32, h: u32, data: Vec<u8>) -> msgs::OccupancyGrid {
        msgs::OccupancyGrid {
            header: msgs::Header {
                stamp: msgs::Time::default(),
                frame_id: frame.into(),
            },
            info: msgs::MapMetaData {
                resolution: 1.0,
                width: w,
                height: h,
                origin: msgs::Pose {
                    position: msgs::Vector3 {
                        x: origin.0,
                        y: origin.1,
                        z: 0.0,
                    },
                    ..Default::default()
                },
                ..Default::default()
            },
            data,
        }
    }

    #[test]
    fn occupancy_cells_land_on_their_world_cells_latest_winning() {
        let m = OccupancyMapping::default();
        // 3 × 2 grid with its corner at (9.5, 19.5): cell (c, r) centred on (10 + c, 20 + r).
        let g = occ("odom", (9.5, 19.5), 3, 2, vec![0, 50, 100, 255, 0, 99]);
        let g = LocalGrid::occupancy(&g, &m).unwrap();
        let mut acc = Accumulator::new(1.0, None, 0);
        assert_eq!(acc.add(&g, &Rigid::IDENTITY).unwrap(), 5);
        let later = LocalGrid::occupancy(&occ("odom", (9.5, 19.5), 1, 1, vec![98]), &m).unwrap();
        acc.add(&later, &Rigid::IDENTITY).unwrap();
        let map = acc.finish().unwrap();
        assert_eq!((map.origin, map.width, map.height), ([10, 20], 3, 2));
        assert_eq!(map.cost[0], m.cost(98));
        assert_eq!(map.cost[1], 0.2 + 1.8 * 50.0 / 98.0);
        assert_eq!(map.cost[2], f32::INFINITY);
        assert!(map.cost[3].is_nan());
        assert_eq!(map.cost[4], 0.2);
        assert_eq!(map.cost[5], f32::INFINITY);
    }

    #[test]
    fn a_grid_map_in_a_rotated_frame_is_resampled_into_the_map() {
        // 2 × 1 GridMap (2 rows along x, 1 column) centred at the origin: row 0 is +x.
        let msg = msgs::GridMap {
            info: msgs::GridMapInfo {
                resolution: 1.0,
                length_x: 2.0,
                length_y: 1.0,
                pose: msgs::Pose::default(),
            },
            layers: vec!["cost".into()],
            data: vec![msgs::Float32MultiArray {
                data: vec![7.0, 3.0],
                ..Default::default()
            }],
            ..Default::default()
        };
        let g = LocalGrid::grid_map(&msg, "cost", None).unwrap();
        // The grid's frame sits at (5, 5), turned 90°: its +x is the map's +y.
        let to_map = Rigid::planar(5.0, 5.5, 0.0, std::f64::consts::FRAC_PI_2);
        let mut acc = Accumulator::new(1.0, None, 0);
        assert_eq!(acc.add(&g, &to_map).unwrap(), 2);
        let map = acc.finish().unwrap();
        assert_eq!((map.origin, map.width, map.height), ([5, 5], 1, 2));
        assert_eq!(map.cost, vec![3.0, 7.0]);
        assert!(matches!(
            LocalGrid::grid_map(&msg, "elevation", None),
            Err(GridError::MissingLayer { .. })
        ));
    }

    #[test]
    fn memory_follows_the_area_not_the_time() {
        let g = LocalGrid::occupancy(
            &occ("map", (-0.5, -0.5), 10, 10, vec![0; 100]),
            &OccupancyMapping::default(),
        )
        .unwrap();
        let mut acc = Accumulator::new(1.0, None, 0);
        for _ in 0..1000 {
            acc.add(&g, &Rigid::IDENTITY).unwrap();
        }
        assert_eq!(acc.tiles.len(), 1);
        let mut fixed = Accumulator::new(
            1.0,
            Some(MapBounds {
                origin: [0, 0],
                width: 5,
                height: 5,
            }),
            0,
        );
        fixed.add(&g, &Rigid::IDENTITY).unwrap();
        assert_eq!(fixed.cells_outside, 75);
        assert_eq!(fixed.finish().unwrap().cost.len(), 25);
    }
}
