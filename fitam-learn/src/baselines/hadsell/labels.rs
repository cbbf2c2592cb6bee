//! Training labels from the robot's observed map and the balanced patch dataset.

use fitam_core::CellIndex;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::drivelog::{DriveLog, ObservedMap};

use super::{DataError, HadsellConfig, HadsellError, PatchLayout};

/// Obstacle mask of `map` dilated by `radius` cells (city-block: a cross element iterated
/// `radius` times); +inf cost is an obstacle, unobserved cells are not.
pub fn dilated_obstacles(map: &ObservedMap, radius: usize) -> Vec<bool> {
    let (w, h) = (map.width, map.height);
    let mut mask: Vec<bool> = map.cost.iter().map(|c| *c == f32::INFINITY).collect();
    for _ in 0..radius {
        let prev = mask.clone();
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                mask[i] = prev[i]
                    || (x > 0 && prev[i - 1])
                    || (x + 1 < w && prev[i + 1])
                    || (y > 0 && prev[i - w])
                    || (y + 1 < h && prev[i + w]);
            }
        }
    }
    mask
}

/// Dilation radius in cells for `dilation_m` at `resolution`.
pub fn dilation_cells(dilation_m: f32, resolution: f32) -> usize {
    (dilation_m / resolution).round() as usize
}

/// The label of every patch of a frame taken at (`x`, `y`) with left yaw `left_yaw`:
/// `Some(true)` obstacle, `Some(false)` free, None where the patch's cell (its footline's
/// range along its bearing, the flat-ground projection) is off the map or never observed.
/// `obstacles` is [`dilated_obstacles`] of `map`.
pub fn label_patches(
    layout: &PatchLayout,
    map: &ObservedMap,
    obstacles: &[bool],
    x: f32,
    y: f32,
    left_yaw: f32,
) -> Vec<Option<bool>> {
    layout
        .sites
        .iter()
        .map(|s| {
            let d = layout.bands[s.band].range_m;
            let yaw = left_yaw - s.yaw_offset;
            let cell =
                CellIndex::containing(x + d * yaw.cos(), y + d * yaw.sin(), map.resolution).ok()?;
            let i = map.index(cell)?;
            (!map.cost[i].is_nan()).then(|| obstacles[i])
        })
        .collect()
}

/// A balanced set of labelled patches.
#[derive(Debug, Clone, PartialEq)]
pub struct PatchDataset {
    /// Patch height, pixels.
    pub rows: usize,
    /// Patch width, pixels.
    pub cols: usize,
    /// Normalised NHWC pixels, `labels.len() · rows · cols · 3`.
    pub data: Vec<f32>,
    /// 1 obstacle, 0 free.
    pub labels: Vec<u8>,
    /// Labelled patches before balancing: (free, obstacle).
    pub labelled: (usize, usize),
}

impl PatchDataset {
    /// Builds a dataset from raw parts, checking their sizes.
    pub fn new(
        rows: usize,
        cols: usize,
        data: Vec<f32>,
        labels: Vec<u8>,
    ) -> Result<Self, HadsellError> {
        if data.len() != labels.len() * rows * cols * 3 || labels.iter().any(|&l| l > 1) {
            return Err(DataError::Shape {
                values: data.len(),
                labels: labels.len(),
                rows,
                cols,
            }
            .into());
        }
        let obst = labels.iter().filter(|&&l| l == 1).count();
        Ok(Self {
            rows,
            cols,
            data,
            labelled: (labels.len() - obst, obst),
            labels,
        })
    }

    /// Samples.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether it is empty.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }
}

/// Labels every patch of every frame of `log` from its observed map, balances the classes by
/// downsampling the majority (seeded, capped at `max_per_class`) and extracts the pixels.
pub fn build_dataset(
    log: &DriveLog,
    layout: &PatchLayout,
    cfg: &HadsellConfig,
) -> Result<PatchDataset, HadsellError> {
    cfg.validate()?;
    let obstacles = dilated_obstacles(&log.map, dilation_cells(cfg.dilation_m, log.map.resolution));
    let mut by_class: [Vec<(u32, u32)>; 2] = [Vec::new(), Vec::new()];
    for (f, frame) in log.frames.iter().enumerate() {
        let labels = label_patches(
            layout,
            &log.map,
            &obstacles,
            frame.x,
            frame.y,
            frame.left_yaw,
        );
        for (s, l) in labels.into_iter().enumerate() {
            if let Some(l) = l {
                by_class[l as usize].push((f as u32, s as u32));
            }
        }
    }
    let labelled = (by_class[0].len(), by_class[1].len());
    let keep = labelled.0.min(labelled.1).min(cfg.max_per_class);
    if keep == 0 {
        return Err(DataError::MissingClass {
            free: labelled.0,
            obstacle: labelled.1,
        }
        .into());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xba1a);
    let mut chosen: Vec<(u32, u32, u8)> = Vec::with_capacity(2 * keep);
    for (class, list) in by_class.iter_mut().enumerate() {
        list.shuffle(&mut rng);
        chosen.extend(list[..keep].iter().map(|&(f, s)| (f, s, class as u8)));
    }
    chosen.sort_unstable();
    let mut data = Vec::with_capacity(chosen.len() * layout.patch_len());
    for &(f, s, _) in &chosen {
        layout.extract(&log.frames[f as usize].image, s as usize, &mut data)?;
    }
    let mut ds = PatchDataset::new(
        layout.rows,
        layout.cols,
        data,
        chosen.iter().map(|c| c.2).collect(),
    )?;
    ds.labelled = labelled;
    Ok(ds)
}
