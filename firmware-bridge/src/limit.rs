//! The speed limit a map allows at a pose: the slowest cell under the vehicle's footprint,
//! and cells of a short lookahead ahead of it relaxed by the braking distance, clamped to the
//! vehicle maximum. no_std, no alloc.
//!
//! A cell of cost `c` s/m allows `v = 1 / c` m/s. A cell `d` metres ahead of the footprint's
//! front edge allows `√(v² + 2·a·d)`: the speed from which the vehicle still brakes to `v` at
//! deceleration `a` before it gets there. The limit is the minimum over every cell whose
//! square overlaps the footprint-plus-lookahead rectangle (an exact overlap test, so a cell
//! the vehicle only clips with a corner counts), with `d` measured conservatively from the
//! cell's nearest extent. Impassable or invalid costs allow 0.

use core::fmt;

use fitam_core::cost::nav2;
use fitam_core::message::FusedMap;
use fitam_core::{CellIndex, KalmanGrid, Pose};

use crate::protocol::LimitReasons;

/// A cell's planning cost as the limit sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellCost {
    /// Seconds per metre; `+inf` impassable.
    pub cost: f32,
    /// Whether it comes from an observation (local or confident far-field) rather than the
    /// unknown-cost default.
    pub known: bool,
}

/// A map the speed limit can be computed from: world cells on a square grid whose centres lie
/// on multiples of the resolution (the core's convention).
pub trait CostView {
    /// Cell edge, metres.
    fn resolution_m(&self) -> f32;
    /// The cost of a world cell, None outside the map.
    fn cell_cost(&self, cell: CellIndex) -> Option<CellCost>;
    /// The cost assumed outside the map, s/m.
    fn unknown_cost(&self) -> f32;
}

impl<const W: usize, const H: usize> CostView for FusedMap<W, H> {
    fn resolution_m(&self) -> f32 {
        self.header.resolution_m
    }

    fn cell_cost(&self, cell: CellIndex) -> Option<CellCost> {
        let col = usize::try_from(i64::from(cell.x) - i64::from(self.header.origin_cell_x)).ok()?;
        let row = usize::try_from(i64::from(cell.y) - i64::from(self.header.origin_cell_y)).ok()?;
        let cost = *self.cost.get(row)?.get(col)?;
        Some(CellCost {
            cost,
            known: self.costmap[row][col] != nav2::UNKNOWN,
        })
    }

    fn unknown_cost(&self) -> f32 {
        self.header.unknown_cost
    }
}

/// A Kalman grid read directly (for a sender in the same process as the fusion).
pub struct GridView<'a, const W: usize, const H: usize> {
    /// The grid.
    pub grid: &'a KalmanGrid<W, H>,
    /// Its resolution, metres.
    pub resolution_m: f32,
}

impl<const W: usize, const H: usize> CostView for GridView<'_, W, H> {
    fn resolution_m(&self) -> f32 {
        self.resolution_m
    }

    fn cell_cost(&self, cell: CellIndex) -> Option<CellCost> {
        let e = self.grid.estimate(cell)?;
        Some(CellCost {
            cost: self.grid.planning_cost_of(&e),
            known: self.grid.is_confident(&e),
        })
    }

    fn unknown_cost(&self) -> f32 {
        self.grid.fusion().unknown_cost
    }
}

/// Vehicle geometry and dynamics for the limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitConfig {
    /// Top speed the vehicle may ever be commanded, m/s (design default 5).
    pub vehicle_max_mps: f32,
    /// Footprint length along the heading, metres, centred on the pose.
    pub footprint_length_m: f32,
    /// Footprint width, metres.
    pub footprint_width_m: f32,
    /// How far ahead of the footprint's front edge cells are considered, metres (≥ 0).
    pub lookahead_m: f32,
    /// Braking deceleration assumed for the lookahead, m/s² (> 0).
    pub decel_mps2: f32,
}

impl Default for LimitConfig {
    fn default() -> Self {
        Self {
            vehicle_max_mps: 5.0,
            footprint_length_m: 1.2,
            footprint_width_m: 0.8,
            lookahead_m: 5.0,
            decel_mps2: 1.0,
        }
    }
}

/// Why a [`LimitConfig`] (or the view it is used with) is unusable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LimitConfigError {
    /// A field is NaN, infinite or outside its range.
    InvalidField {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f32,
    },
    /// The area would cover more than [`MAX_CELLS`] cells at the map's resolution.
    TooManyCells {
        /// Cells the bounding box would visit.
        cells: u64,
    },
}

impl fmt::Display for LimitConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            LimitConfigError::InvalidField { field, value } => {
                write!(f, "speed-limit setting {field} = {value} is out of range")
            }
            LimitConfigError::TooManyCells { cells } => write!(
                f,
                "footprint and lookahead cover {cells} cells, more than {MAX_CELLS}: check the map resolution"
            ),
        }
    }
}

impl core::error::Error for LimitConfigError {}

/// Bound on the cells visited per limit, so one call's cost is bounded.
pub const MAX_CELLS: u64 = 1 << 16;

impl LimitConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), LimitConfigError> {
        let positive = |field, value: f32| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(LimitConfigError::InvalidField { field, value })
            }
        };
        positive("vehicle_max_mps", self.vehicle_max_mps)?;
        positive("footprint_length_m", self.footprint_length_m)?;
        positive("footprint_width_m", self.footprint_width_m)?;
        positive("decel_mps2", self.decel_mps2)?;
        if !(self.lookahead_m.is_finite() && self.lookahead_m >= 0.0) {
            return Err(LimitConfigError::InvalidField {
                field: "lookahead_m",
                value: self.lookahead_m,
            });
        }
        if self.vehicle_max_mps > 60.0 {
            return Err(LimitConfigError::InvalidField {
                field: "vehicle_max_mps",
                value: self.vehicle_max_mps,
            });
        }
        Ok(())
    }
}

/// Why no limit could be computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LimitError {
    /// The configuration or the map's resolution is unusable.
    Config(LimitConfigError),
    /// The pose has a NaN or infinite component.
    PoseNotFinite,
}

impl fmt::Display for LimitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LimitError::Config(e) => e.fmt(f),
            LimitError::PoseNotFinite => f.write_str("pose has a NaN or infinite component"),
        }
    }
}

impl core::error::Error for LimitError {}

/// A computed limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitDecision {
    /// Allowed speed, m/s, in `[0, vehicle_max_mps]`.
    pub limit_mps: f32,
    /// What bound it and what was seen.
    pub reasons: LimitReasons,
    /// The cell that bound it (None when the vehicle maximum did).
    pub binding_cell: Option<CellIndex>,
}

/// The speed limit `map` allows at `pose`.
pub fn speed_limit(
    map: &impl CostView,
    pose: &Pose,
    cfg: &LimitConfig,
) -> Result<LimitDecision, LimitError> {
    cfg.validate().map_err(LimitError::Config)?;
    pose.validate().map_err(|_| LimitError::PoseNotFinite)?;
    let res = map.resolution_m();
    if !(res.is_finite() && res > 0.0) {
        return Err(LimitError::Config(LimitConfigError::InvalidField {
            field: "map resolution_m",
            value: res,
        }));
    }
    let (sin, cos) = libm::sincosf(pose.yaw);
    let (ac, as_) = (cos.abs(), sin.abs());
    // The rectangle in the body frame: s along the heading, t to the left.
    let half_len = cfg.footprint_length_m / 2.0;
    let s_min = -half_len;
    let s_max = half_len + cfg.lookahead_m;
    let half_w = cfg.footprint_width_m / 2.0;
    let s_mid = (s_min + s_max) / 2.0;
    let s_half = (s_max - s_min) / 2.0;
    // Rectangle centre and half extents along world x and y.
    let (rcx, rcy) = (pose.x + cos * s_mid, pose.y + sin * s_mid);
    let ex = s_half * ac + half_w * as_;
    let ey = s_half * as_ + half_w * ac;
    let cell_half = res / 2.0;
    // The square's half extent along either body axis.
    let sq_proj = cell_half * (ac + as_);

    let lo_x = libm::floorf((rcx - ex) / res + 0.5);
    let hi_x = libm::floorf((rcx + ex) / res + 0.5);
    let lo_y = libm::floorf((rcy - ey) / res + 0.5);
    let hi_y = libm::floorf((rcy + ey) / res + 0.5);
    let cells = (hi_x - lo_x + 1.0) as f64 * (hi_y - lo_y + 1.0) as f64;
    let lim = fitam_core::geometry::MAX_CELL_INDEX as f32;
    if cells.is_nan()
        || cells > MAX_CELLS as f64
        || lo_x.abs() > lim
        || hi_x.abs() > lim
        || lo_y.abs() > lim
        || hi_y.abs() > lim
    {
        return Err(LimitError::Config(LimitConfigError::TooManyCells {
            cells: cells.min(u64::MAX as f64) as u64,
        }));
    }

    let mut best = LimitDecision {
        limit_mps: cfg.vehicle_max_mps,
        reasons: LimitReasons::NONE,
        binding_cell: None,
    };
    let mut seen = LimitReasons::NONE;
    let mut bound_by = LimitReasons::VEHICLE_MAX;
    for j in lo_y as i32..=hi_y as i32 {
        for i in lo_x as i32..=hi_x as i32 {
            let cell = CellIndex::new(i, j);
            let (cx, cy) = (i as f32 * res, j as f32 * res);
            // Separating axes: world x/y (the square's) and the rectangle's two axes.
            if (cx - rcx).abs() > ex + cell_half || (cy - rcy).abs() > ey + cell_half {
                continue;
            }
            let (dx, dy) = (cx - pose.x, cy - pose.y);
            let s = dx * cos + dy * sin;
            let t = -dx * sin + dy * cos;
            if (s - s_mid).abs() > s_half + sq_proj || t.abs() > half_w + sq_proj {
                continue;
            }
            let (cost, known) = match map.cell_cost(cell) {
                Some(c) => (c.cost, c.known),
                None => {
                    seen.insert(LimitReasons::OUTSIDE_MAP);
                    (map.unknown_cost(), false)
                }
            };
            if !known {
                seen.insert(LimitReasons::UNKNOWN_TERRAIN);
            }
            let v_cell = if cost.is_nan() || cost == f32::INFINITY || cost < 0.0 {
                seen.insert(LimitReasons::IMPASSABLE);
                0.0
            } else {
                1.0 / cost // cost 0 gives +inf: bound by the vehicle maximum
            };
            let ahead = (s - sq_proj - half_len).max(0.0);
            let allowed = if ahead > 0.0 {
                libm::sqrtf(v_cell * v_cell + 2.0 * cfg.decel_mps2 * ahead)
            } else {
                v_cell
            };
            if allowed < best.limit_mps {
                best.limit_mps = allowed;
                best.binding_cell = Some(cell);
                bound_by = if ahead > 0.0 {
                    LimitReasons::LOOKAHEAD
                } else {
                    LimitReasons::FOOTPRINT
                };
            }
        }
    }
    best.reasons = seen | bound_by;
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A uniform map with a few overridden cells.
    struct TestMap {
        res: f32,
        base: f32,
        cells: [(CellIndex, f32, bool); 4],
        n: usize,
        half_extent: i32,
    }

    impl TestMap {
        fn uniform(cost: f32) -> Self {
            Self {
                res: 1.0,
                base: cost,
                cells: [(CellIndex::new(0, 0), 0.0, true); 4],
                n: 0,
                half_extent: 100,
            }
        }
        fn with(mut self, cell: CellIndex, cost: f32, known: bool) -> Self {
            self.cells[self.n] = (cell, cost, known);
            self.n += 1;
            self
        }
    }

    impl CostView for TestMap {
        fn resolution_m(&self) -> f32 {
            self.res
        }
        fn cell_cost(&self, cell: CellIndex) -> Option<CellCost> {
            if cell.x.abs() > self.half_extent || cell.y.abs() > self.half_extent {
                return None;
            }
            for &(c, cost, known) in &self.cells[..self.n] {
                if c == cell {
                    return Some(CellCost { cost, known });
                }
            }
            Some(CellCost {
                cost: self.base,
                known: true,
            })
        }
        fn unknown_cost(&self) -> f32 {
            1.0
        }
    }

    const CFG: LimitConfig = LimitConfig {
        vehicle_max_mps: 5.0,
        footprint_length_m: 1.2,
        footprint_width_m: 0.8,
        lookahead_m: 5.0,
        decel_mps2: 1.0,
    };

    #[test]
    fn uniform_terrain_gives_its_speed() {
        let d = speed_limit(&TestMap::uniform(0.5), &Pose::new(0.0, 0.0, 0.0), &CFG).unwrap();
        assert!((d.limit_mps - 2.0).abs() < 1e-6);
        assert_eq!(d.reasons, LimitReasons::FOOTPRINT);
    }

    #[test]
    fn fast_terrain_is_clamped_to_the_vehicle_maximum() {
        let d = speed_limit(&TestMap::uniform(0.1), &Pose::new(0.0, 0.0, 1.0), &CFG).unwrap();
        assert_eq!(d.limit_mps, 5.0);
        assert_eq!(d.reasons, LimitReasons::VEHICLE_MAX);
        assert_eq!(d.binding_cell, None);
        let d = speed_limit(&TestMap::uniform(0.0), &Pose::new(0.0, 0.0, 1.0), &CFG).unwrap();
        assert_eq!(d.limit_mps, 5.0);
    }

    #[test]
    fn slow_cell_ahead_allows_braking_distance() {
        // Cell (4, 0) spans x ∈ [3.5, 4.5); the footprint's front edge is at 0.6 m, so the
        // cell is 2.9 m ahead: √(0.5² + 2·1·2.9).
        let map = TestMap::uniform(0.25).with(CellIndex::new(4, 0), 2.0, true);
        let d = speed_limit(&map, &Pose::new(0.0, 0.0, 0.0), &CFG).unwrap();
        let want = libm::sqrtf(0.25 + 2.0 * 2.9);
        assert!(
            (d.limit_mps - want).abs() < 1e-5,
            "{} vs {want}",
            d.limit_mps
        );
        assert_eq!(d.reasons, LimitReasons::LOOKAHEAD);
        assert_eq!(d.binding_cell, Some(CellIndex::new(4, 0)));
        // Beyond the lookahead, or behind the vehicle, it does not count.
        let far = TestMap::uniform(0.25)
            .with(CellIndex::new(7, 0), 2.0, true)
            .with(CellIndex::new(-2, 0), 2.0, true);
        assert_eq!(
            speed_limit(&far, &Pose::new(0.0, 0.0, 0.0), &CFG)
                .unwrap()
                .limit_mps,
            4.0
        );
        // Turned around, the cell behind is now ahead.
        let d = speed_limit(&far, &Pose::new(0.0, 0.0, core::f32::consts::PI), &CFG).unwrap();
        assert!(d.limit_mps < 4.0);
        assert_eq!(d.binding_cell, Some(CellIndex::new(-2, 0)));
    }

    #[test]
    fn slow_cell_under_the_footprint_binds_directly() {
        // The footprint at (0.4, 0.3) overlaps cell (1, 0) (x ∈ [0.5, 1.5)) by its front.
        let map = TestMap::uniform(0.25).with(CellIndex::new(1, 0), 2.0, true);
        let d = speed_limit(&map, &Pose::new(0.4, 0.3, 0.0), &CFG).unwrap();
        assert_eq!(d.limit_mps, 0.5);
        assert_eq!(d.reasons, LimitReasons::FOOTPRINT);
    }

    #[test]
    fn impassable_unknown_and_outside() {
        let map = TestMap::uniform(0.25).with(CellIndex::new(0, 0), f32::INFINITY, true);
        let d = speed_limit(&map, &Pose::new(0.0, 0.0, 0.0), &CFG).unwrap();
        assert_eq!(d.limit_mps, 0.0);
        assert!(
            d.reasons
                .contains(LimitReasons::IMPASSABLE | LimitReasons::FOOTPRINT)
        );
        let map = TestMap::uniform(0.25).with(CellIndex::new(3, 0), f32::NAN, true);
        assert!(
            speed_limit(&map, &Pose::new(0.0, 0.0, 0.0), &CFG)
                .unwrap()
                .reasons
                .contains(LimitReasons::IMPASSABLE)
        );
        let map = TestMap::uniform(0.25).with(CellIndex::new(2, 0), 1.0, false);
        assert!(
            speed_limit(&map, &Pose::new(0.0, 0.0, 0.0), &CFG)
                .unwrap()
                .reasons
                .contains(LimitReasons::UNKNOWN_TERRAIN)
        );
        let edge = TestMap {
            half_extent: 3,
            ..TestMap::uniform(0.25)
        };
        let d = speed_limit(&edge, &Pose::new(0.0, 0.0, 0.0), &CFG).unwrap();
        assert!(
            d.reasons
                .contains(LimitReasons::OUTSIDE_MAP | LimitReasons::UNKNOWN_TERRAIN)
        );
    }

    #[test]
    fn rejects_bad_inputs() {
        let m = TestMap::uniform(0.5);
        assert_eq!(
            speed_limit(&m, &Pose::new(f32::NAN, 0.0, 0.0), &CFG),
            Err(LimitError::PoseNotFinite)
        );
        let bad = LimitConfig {
            decel_mps2: 0.0,
            ..CFG
        };
        assert!(matches!(
            speed_limit(&m, &Pose::new(0.0, 0.0, 0.0), &bad),
            Err(LimitError::Config(LimitConfigError::InvalidField {
                field: "decel_mps2",
                ..
            }))
        ));
        let fine = TestMap {
            res: 1e-3,
            ..TestMap::uniform(0.5)
        };
        assert!(matches!(
            speed_limit(&fine, &Pose::new(0.0, 0.0, 0.0), &CFG),
            Err(LimitError::Config(LimitConfigError::TooManyCells { .. }))
        ));
    }
}
