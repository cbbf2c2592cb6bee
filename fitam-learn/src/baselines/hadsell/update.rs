//! The baseline's map update: polar bins of the footlines, the shadow rule, the costs.

use std::f32::consts::TAU;

use fitam_core::config::{CameraModel, PolarConfig};
use fitam_core::{CellIndex, PolarGeometry};

use super::{GeometryError, HadsellConfig, HadsellError, InputError, PatchLayout};

/// The baseline's map update: polar bins of the footlines, the shadow rule, the costs.
#[derive(Debug, Clone)]
pub struct SpatialLabelUpdate {
    geometry: PolarGeometry,
    yaw_bins: usize,
    bands: usize,
    obstacle_cost: f32,
}

impl SpatialLabelUpdate {
    /// The update for `layout`'s polar bins on cells of `resolution` metres.
    pub fn new(
        layout: &PatchLayout,
        cfg: &HadsellConfig,
        resolution: f32,
    ) -> Result<Self, HadsellError> {
        cfg.validate()?;
        let edges = cfg.range_edges();
        let config = PolarConfig {
            range_edges: heapless::Vec::from_slice(&edges)
                .map_err(|_| GeometryError::TooManyEdges(edges.len()))?,
            slice_width: TAU / layout.yaw_bins as f32,
            camera: CameraModel::Panorama,
        };
        let geometry = PolarGeometry::new(&config, resolution).map_err(GeometryError::Polar)?;
        if geometry.slice_count() != layout.yaw_bins || geometry.bin_count() != layout.bands.len() {
            return Err(GeometryError::BinCount {
                slices: geometry.slice_count(),
                bins: geometry.bin_count(),
                yaw_bins: layout.yaw_bins,
                bands: layout.bands.len(),
            }
            .into());
        }
        Ok(Self {
            geometry,
            yaw_bins: layout.yaw_bins,
            bands: layout.bands.len(),
            obstacle_cost: cfg.obstacle_cost,
        })
    }

    /// The polar geometry (yaw bins as slices from the frame's left yaw, footline range bins).
    pub fn geometry(&self) -> &PolarGeometry {
        &self.geometry
    }

    /// The writes of one frame taken at `robot` with left yaw `left_yaw`: `obstacle(yaw_bin,
    /// band)` is the verdict of the polar bin's first patch (None: no patch, nothing written,
    /// the walk goes on). Per yaw bin, bands outward: a free bin writes `unknown_cost` over its
    /// swath, an obstacle bin `obstacle_cost` and ends the walk. Cells where `is_local` holds
    /// are never written. `out` is cleared first.
    pub fn writes(
        &self,
        robot: CellIndex,
        left_yaw: f32,
        obstacle: &dyn Fn(usize, usize) -> Option<bool>,
        unknown_cost: f32,
        is_local: &dyn Fn(CellIndex) -> bool,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), HadsellError> {
        out.clear();
        if !left_yaw.is_finite() || !unknown_cost.is_finite() {
            return Err(InputError::NotFinite {
                left_yaw,
                unknown_cost,
            }
            .into());
        }
        for j in 0..self.yaw_bins {
            let wedge = self
                .geometry
                .slice_wedge(left_yaw, j)
                .map_err(GeometryError::Swath)?;
            for b in 0..self.bands {
                let Some(is_obstacle) = obstacle(j, b) else {
                    continue;
                };
                let cost = if is_obstacle {
                    self.obstacle_cost
                } else {
                    unknown_cost
                };
                let swath = self
                    .geometry
                    .swath_in_wedge(robot, wedge, b)
                    .map_err(GeometryError::Swath)?;
                out.extend(swath.cells().filter(|&c| !is_local(c)).map(|c| (c, cost)));
                if is_obstacle {
                    break;
                }
            }
        }
        Ok(())
    }
}
