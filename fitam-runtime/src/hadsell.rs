//! The spatial-label baseline of Hadsell et al. (paper Table I; reference §7.7,
//! `spatial_label_general.py`, `spatial_label_training.py`, `spatial_label_observation.py`).
//!
//! Instead of learning the cost of polar bins from image slices, the baseline assumes flat
//! ground: the image row where flat ground `d` metres away appears — the *footline* of `d` —
//! is a function of the camera alone, so a small patch on that row is taken to show the
//! ground `d` metres away along its bearing.
//!
//! - **Footlines**: `footlines` ranges log-spaced from `min_range_m` to `max_range_m`
//!   (default 7: 25, 31.5, 39.7, 50, 63, 79.4, 100 m). The row of each comes from the
//!   camera's own model ([`PanoramaCamera::flat_ground_row`]), not from the reference's
//!   128-px numbers.
//! - **Distance-normalised bands**: around each footline a band spanning the apparent height
//!   of a `band_height_m` object at that range (the reference's 10 px at 100 m in its 128-px,
//!   10° panorama is 1.36 m), resampled to `patch_rows` rows, its width scaled alike, and cut
//!   into `patch_rows × patch_cols` patches with evenly spaced centres
//!   (`ceil((W' − cols) / cols)` of them, as the reference).
//! - **Labels** (training, [`label_patches`]): the patch's cell `d` metres along its bearing in
//!   the robot's observed map; obstacle if an impassable (+inf) cell lies within
//!   `dilation_m` (city-block, the reference's 1-iteration cross dilation at 1 m cells), free
//!   otherwise, dropped where the cell was never observed or lies off the map. Classes are
//!   balanced by downsampling the majority (seeded), capped at `max_per_class`.
//! - **Model** ([`SpatialLabelNet`]): Conv 3→16 6 × 6 "same" → max-pool 2 → Conv 16→64 5 × 5
//!   valid → flatten → linear → 2, without activations, as the reference; ImageNet
//!   normalisation; cross-entropy, trained by the ensemble's epoch loop (80/20 split, early
//!   stopping, seeded).
//! - **Map update** ([`SpatialLabelUpdate`]): polar bins of `2π / n` (n = the nearest band's
//!   patch count, the reference's 57) by range bins `[d₀ − 1, d₁ − 1, …, d₆ − 1, d₆ + 1]` m.
//!   Per yaw bin, range bins are walked outward; the first patch of each writes its whole
//!   swath — the unknown cost if free, `obstacle_cost` (2.0 s/m) if obstacle — and an obstacle
//!   ends the walk: nothing is written in its shadow. Cells observed locally are never
//!   written. The simulator fuses the writes most-recent-wins.
//!
//! Only panoramas (the renderer's cylindrical camera: rows evenly spaced in the tangent of
//! elevation) are supported.

use std::f32::consts::TAU;
use std::time::Instant;

use candle_core::{D, Device, Tensor, Var};
use fitam_core::config::{CameraModel, PolarConfig};
use fitam_core::{CellIndex, PolarGeometry};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::Sample;
use crate::drivelog::{DriveLog, ObservedMap, RgbImage};
use crate::model::{IMAGENET_MEAN, IMAGENET_STD, ModelError, seeded_uniform};
use crate::train::{
    ClassWeighting, EpochStats, Labelled, OptimizerConfig, TrainConfig, TrainError, fit, make_plan,
    select_rows,
};

/// Range bins start this far before their footline (the reference's `footline − 1 m`), and
/// the last ends this far beyond the farthest footline.
pub const FOOTLINE_BIN_MARGIN_M: f32 = 1.0;

/// Why the baseline could not be set up, trained or run.
#[derive(Debug, thiserror::Error)]
pub enum HadsellError {
    /// A configuration field is out of range.
    #[error("hadsell configuration: {field}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The camera cannot be used (not a panorama, or a band leaves the image).
    #[error("camera: {0}")]
    Camera(String),
    /// An image or frame does not fit the layout.
    #[error("input: {0}")]
    Input(String),
    /// The drive log gives no usable training set.
    #[error("training data: {0}")]
    Data(String),
    /// The polar geometry of the map update.
    #[error("map update geometry: {0}")]
    Geometry(String),
    /// The network.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Training.
    #[error(transparent)]
    Train(#[from] TrainError),
}

impl From<candle_core::Error> for HadsellError {
    fn from(e: candle_core::Error) -> Self {
        HadsellError::Model(ModelError::Candle(e))
    }
}

/// The vertical model of the renderer's panorama: `width` columns over 360° (column 0 along
/// the frame's left yaw, clockwise), `height` rows evenly spaced in the tangent of elevation
/// over `vertical_fov`, centred at `pitch`, the camera `camera_height` above the ground under
/// it. Row coordinates are continuous: row `r` covers `[r, r + 1)`, 0 at the top.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PanoramaCamera {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Vertical field of view, radians.
    pub vertical_fov: f32,
    /// Elevation of the image's vertical centre, radians.
    pub pitch: f32,
    /// Camera height above the ground, metres.
    pub camera_height: f32,
}

impl PanoramaCamera {
    /// Checks that every field is finite and in range.
    pub fn validate(&self) -> Result<(), HadsellError> {
        let ok = self.width > 0
            && self.height > 0
            && self.vertical_fov.is_finite()
            && self.vertical_fov > 0.0
            && self.vertical_fov < 2.0 * std::f32::consts::FRAC_PI_3
            && self.pitch.is_finite()
            && self.pitch.abs() + self.vertical_fov / 2.0 < 85f32.to_radians()
            && self.camera_height.is_finite()
            && self.camera_height > 0.0;
        if ok {
            Ok(())
        } else {
            Err(HadsellError::Camera(format!(
                "invalid panorama camera {self:?}"
            )))
        }
    }

    fn row_dt(&self) -> f32 {
        2.0 * (self.vertical_fov / 2.0).tan() / self.height as f32
    }

    /// Continuous row coordinate where a ray of slope `t` (tangent of elevation) appears.
    pub fn row_of_slope(&self, t: f32) -> f32 {
        self.height as f32 / 2.0 - (t - self.pitch.tan()) / self.row_dt()
    }

    /// Slope (tangent of elevation) of the ray through continuous row coordinate `y`.
    pub fn slope_of_row(&self, y: f32) -> f32 {
        self.pitch.tan() + (self.height as f32 / 2.0 - y) * self.row_dt()
    }

    /// The footline of `range_m`: the continuous row where flat ground that far away appears.
    pub fn flat_ground_row(&self, range_m: f32) -> Result<f32, HadsellError> {
        if !(range_m.is_finite() && range_m > 0.0) {
            return Err(HadsellError::Config {
                field: "range",
                reason: format!("{range_m} m must be finite and > 0"),
            });
        }
        Ok(self.row_of_slope(-self.camera_height / range_m))
    }

    /// Where a ray through row `y` meets flat ground, metres (None at or above the horizon):
    /// the flat-ground projection the baseline relies on.
    pub fn flat_ground_range(&self, y: f32) -> Option<f32> {
        let t = self.slope_of_row(y);
        (t < 0.0).then(|| self.camera_height / -t)
    }
}

/// The baseline's settings (defaults: the reference's, derived for our camera where they
/// depend on it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HadsellConfig {
    /// Nearest footline, metres.
    pub min_range_m: f32,
    /// Farthest footline, metres.
    pub max_range_m: f32,
    /// Number of footlines, log-spaced.
    pub footlines: usize,
    /// Apparent height of each band at its footline's range, metres.
    pub band_height_m: f32,
    /// Patch height, pixels (even, ≥ 10).
    pub patch_rows: usize,
    /// Patch width, pixels (even, ≥ 10).
    pub patch_cols: usize,
    /// Obstacle dilation, metres (city-block).
    pub dilation_m: f32,
    /// Cost written for an obstacle patch, s/m (the reference's `untraversable_cost_s_per_meter`).
    pub obstacle_cost: f32,
    /// Cap on the training samples of each class after balancing.
    pub max_per_class: usize,
    /// Fraction of the samples held out for early stopping.
    pub validation_fraction: f32,
    /// Samples per batch.
    pub batch_size: usize,
    /// Optimiser.
    pub optimizer: OptimizerConfig,
    /// Epoch limit.
    pub max_epochs: usize,
    /// Epochs without validation improvement before stopping.
    pub patience: usize,
    /// Seed of the balancing, initial weights, split and batch order.
    pub seed: u64,
}

impl Default for HadsellConfig {
    /// The reference's geometry and model; AdamW at 2e-3 for ≤ 12 epochs (patience 6) on at
    /// most 3000 patches per class, instead of its SGD at 1e-3 for ≤ 100 epochs, so that it
    /// trains in seconds on 2 CPU cores (as the ensemble's training deviates).
    fn default() -> Self {
        Self {
            min_range_m: 25.0,
            max_range_m: 100.0,
            footlines: 7,
            band_height_m: 1.364,
            patch_rows: 10,
            patch_cols: 20,
            dilation_m: 1.0,
            obstacle_cost: 2.0,
            max_per_class: 3000,
            validation_fraction: 0.2,
            batch_size: 256,
            optimizer: OptimizerConfig::AdamW {
                lr: 2e-3,
                weight_decay: 1e-4,
            },
            max_epochs: 12,
            patience: 6,
            seed: 17,
        }
    }
}

impl HadsellConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), HadsellError> {
        let bad = |field: &'static str, reason: String| Err(HadsellError::Config { field, reason });
        if !(self.min_range_m.is_finite() && self.min_range_m > FOOTLINE_BIN_MARGIN_M) {
            return bad(
                "min_range_m",
                format!("{} must be > {FOOTLINE_BIN_MARGIN_M} m", self.min_range_m),
            );
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > self.min_range_m) {
            return bad(
                "max_range_m",
                format!("{} must be > min_range_m", self.max_range_m),
            );
        }
        if !(2..=16).contains(&self.footlines) {
            return bad("footlines", format!("{} is outside 2..=16", self.footlines));
        }
        if !(self.band_height_m.is_finite() && self.band_height_m > 0.0) {
            return bad(
                "band_height_m",
                format!("{} must be > 0", self.band_height_m),
            );
        }
        for (field, v) in [
            ("patch_rows", self.patch_rows),
            ("patch_cols", self.patch_cols),
        ] {
            if v < 10 || !v.is_multiple_of(2) || v > 256 {
                return bad(field, format!("{v} must be even and in 10..=256"));
            }
        }
        if !(self.dilation_m.is_finite() && self.dilation_m >= 0.0) {
            return bad("dilation_m", format!("{} must be ≥ 0", self.dilation_m));
        }
        if !(self.obstacle_cost.is_finite() && self.obstacle_cost > 0.0) {
            return bad(
                "obstacle_cost",
                format!("{} must be finite and > 0", self.obstacle_cost),
            );
        }
        if self.max_per_class == 0 {
            return bad("max_per_class", "must be ≥ 1".into());
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 1.0) {
            return bad(
                "validation_fraction",
                format!("{} must be in (0, 1)", self.validation_fraction),
            );
        }
        if self.batch_size == 0 || self.max_epochs == 0 {
            return bad("batch_size", "batch_size and max_epochs must be ≥ 1".into());
        }
        let lr = match self.optimizer {
            OptimizerConfig::Sgd { lr } | OptimizerConfig::AdamW { lr, .. } => lr,
        };
        if !(lr.is_finite() && lr > 0.0) {
            return bad("optimizer.lr", format!("{lr} must be > 0"));
        }
        Ok(())
    }

    /// The footline ranges, metres: `min · (max / min)^(n / (N − 1))`.
    pub fn footline_ranges(&self) -> Vec<f32> {
        let n = self.footlines;
        let ratio = self.max_range_m / self.min_range_m;
        (0..n)
            .map(|i| self.min_range_m * ratio.powf(i as f32 / (n - 1) as f32))
            .collect()
    }

    /// Range-bin edges of the map update: each footline − 1 m, then the last + 1 m.
    pub fn range_edges(&self) -> Vec<f32> {
        let d = self.footline_ranges();
        let mut e: Vec<f32> = d.iter().map(|r| r - FOOTLINE_BIN_MARGIN_M).collect();
        e.push(d[d.len() - 1] + FOOTLINE_BIN_MARGIN_M);
        e
    }
}

/// One distance-normalised band around a footline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// The footline's range, metres.
    pub range_m: f32,
    /// The footline's row (continuous).
    pub footline_row: f32,
    /// Top edge of the band (continuous row).
    pub top: f32,
    /// Height of the band, source rows.
    pub rows: f32,
    /// Width of the band once resampled to `patch_rows` rows, pixels.
    pub width: usize,
    /// Patches cut from it.
    pub patches: usize,
}

/// Where one patch lies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchSite {
    /// Its band (= footline, = range bin of the map update).
    pub band: usize,
    /// Centre column in the source image (continuous).
    pub column: f32,
    /// Clockwise yaw of its centre from the frame's left yaw, radians, in [0, 2π).
    pub yaw_offset: f32,
    /// Yaw bin of the map update.
    pub yaw_bin: usize,
}

/// The bands and patches of every frame of one camera.
#[derive(Debug, Clone, PartialEq)]
pub struct PatchLayout {
    camera: PanoramaCamera,
    rows: usize,
    cols: usize,
    bands: Vec<Band>,
    sites: Vec<PatchSite>,
    yaw_bins: usize,
    /// `first[yaw_bin · bands + band]`: the first site of that polar bin.
    first: Vec<Option<usize>>,
}

impl PatchLayout {
    /// The layout of `cfg`'s footlines on `camera`.
    pub fn new(camera: PanoramaCamera, cfg: &HadsellConfig) -> Result<Self, HadsellError> {
        camera.validate()?;
        cfg.validate()?;
        let (rows, cols) = (cfg.patch_rows, cfg.patch_cols);
        let w = camera.width as f32;
        let mut bands = Vec::new();
        for d in cfg.footline_ranges() {
            let foot = -(camera.camera_height / d).atan();
            let half = (cfg.band_height_m / d).atan() / 2.0;
            let top = camera.row_of_slope((foot + half).tan());
            let bottom = camera.row_of_slope((foot - half).tan());
            if top < 0.0 || bottom > camera.height as f32 {
                return Err(HadsellError::Camera(format!(
                    "the band of the {d:.1} m footline spans rows {top:.1}…{bottom:.1}, outside the {}-row image",
                    camera.height
                )));
            }
            let band_rows = bottom - top;
            let width = ((w * rows as f32 / band_rows).round() as usize).max(cols);
            let patches = (width - cols).div_ceil(cols).max(1);
            bands.push(Band {
                range_m: d,
                footline_row: camera.row_of_slope(-camera.camera_height / d),
                top,
                rows: band_rows,
                width,
                patches,
            });
        }
        let yaw_bins = bands[0].patches;
        let dyaw = TAU / yaw_bins as f32;
        let mut sites = Vec::new();
        for (b, band) in bands.iter().enumerate() {
            let (lo, hi) = (cols as f32 / 2.0, band.width as f32 - cols as f32 / 2.0);
            for i in 0..band.patches {
                let c = if band.patches == 1 {
                    (lo + hi) / 2.0
                } else {
                    lo + (hi - lo) * i as f32 / (band.patches - 1) as f32
                };
                let column = c * w / band.width as f32;
                let yaw_offset = TAU * column / w;
                sites.push(PatchSite {
                    band: b,
                    column,
                    yaw_offset,
                    yaw_bin: ((yaw_offset / dyaw) as usize).min(yaw_bins - 1),
                });
            }
        }
        let nb = bands.len();
        let mut first = vec![None; yaw_bins * nb];
        for (i, s) in sites.iter().enumerate() {
            let slot = &mut first[s.yaw_bin * nb + s.band];
            if slot.is_none() {
                *slot = Some(i);
            }
        }
        Ok(Self {
            camera,
            rows,
            cols,
            bands,
            sites,
            yaw_bins,
            first,
        })
    }

    /// The camera.
    pub fn camera(&self) -> &PanoramaCamera {
        &self.camera
    }

    /// The bands, nearest first.
    pub fn bands(&self) -> &[Band] {
        &self.bands
    }

    /// Every patch, band by band.
    pub fn sites(&self) -> &[PatchSite] {
        &self.sites
    }

    /// Yaw bins of the map update (the nearest band's patch count).
    pub fn yaw_bins(&self) -> usize {
        self.yaw_bins
    }

    /// Patch size (rows, columns).
    pub fn patch_size(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Values per patch (rows · cols · 3).
    pub fn patch_len(&self) -> usize {
        self.rows * self.cols * 3
    }

    /// The first patch of polar bin (`yaw_bin`, `band`), the one the map update reads.
    pub fn first_site(&self, yaw_bin: usize, band: usize) -> Option<usize> {
        if band >= self.bands.len() {
            return None;
        }
        self.first
            .get(yaw_bin * self.bands.len() + band)
            .copied()
            .flatten()
    }

    /// Appends the normalised HWC pixels of patch `site` of `image` (ImageNet normalisation),
    /// resampled from its band: each output pixel averages a grid of bilinear samples over
    /// its footprint (columns wrap around the panorama).
    pub fn extract(
        &self,
        image: &RgbImage,
        site: usize,
        out: &mut Vec<f32>,
    ) -> Result<(), HadsellError> {
        let (w, h) = (image.width as usize, image.height as usize);
        if image.width != self.camera.width || image.height != self.camera.height {
            return Err(HadsellError::Input(format!(
                "image is {w} × {h}, the layout's camera is {} × {}",
                self.camera.width, self.camera.height
            )));
        }
        if image.data.len() != w * h * 3 {
            return Err(HadsellError::Input(format!(
                "image data has {} bytes, {w} × {h} RGB needs {}",
                image.data.len(),
                w * h * 3
            )));
        }
        let s = self
            .sites
            .get(site)
            .ok_or_else(|| HadsellError::Input(format!("patch {site} of {}", self.sites.len())))?;
        let band = &self.bands[s.band];
        let sy = band.rows / self.rows as f32;
        let sx = w as f32 / band.width as f32;
        let (ny, nx) = (sy.ceil().max(1.0) as usize, sx.ceil().max(1.0) as usize);
        let left = s.column - sx * self.cols as f32 / 2.0;
        let scale: [f32; 3] = core::array::from_fn(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
        let shift: [f32; 3] = core::array::from_fn(|c| IMAGENET_MEAN[c] / IMAGENET_STD[c]);
        let px = |x: usize, y: usize| &image.data[(y * w + x) * 3..][..3];
        let norm = 1.0 / (nx * ny) as f32;
        for i in 0..self.rows {
            for j in 0..self.cols {
                let mut acc = [0f32; 3];
                for a in 0..ny {
                    let y = band.top + sy * (i as f32 + (a as f32 + 0.5) / ny as f32);
                    let yc = (y - 0.5).clamp(0.0, (h - 1) as f32);
                    let y0 = yc.floor() as usize;
                    let y1 = (y0 + 1).min(h - 1);
                    let fy = yc - y0 as f32;
                    for b in 0..nx {
                        let x = left + sx * (j as f32 + (b as f32 + 0.5) / nx as f32) - 0.5;
                        let x = x.rem_euclid(w as f32);
                        let x0 = (x.floor() as usize).min(w - 1);
                        let x1 = (x0 + 1) % w;
                        let fx = x - x0 as f32;
                        for (c, v) in acc.iter_mut().enumerate() {
                            let top = px(x0, y0)[c] as f32 * (1.0 - fx) + px(x1, y0)[c] as f32 * fx;
                            let bot = px(x0, y1)[c] as f32 * (1.0 - fx) + px(x1, y1)[c] as f32 * fx;
                            *v += top * (1.0 - fy) + bot * fy;
                        }
                    }
                }
                for c in 0..3 {
                    out.push(acc[c] * norm * scale[c] - shift[c]);
                }
            }
        }
        Ok(())
    }
}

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
            return Err(HadsellError::Data(format!(
                "{} values for {} labels of {rows} × {cols} × 3 patches (labels must be 0 or 1)",
                data.len(),
                labels.len()
            )));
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
        return Err(HadsellError::Data(format!(
            "{} free and {} obstacle patches: both classes are needed",
            labelled.0, labelled.1
        )));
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

/// The reference's patch classifier: Conv 3→16 6 × 6 "same" (PyTorch pads 2 before, 3 after)
/// → max-pool 2 → Conv 16→64 5 × 5 valid → flatten (PyTorch's C, H, W order) → linear → 2,
/// no activations. Tensors (PyTorch layout): `conv1.weight` \[16, 3, 6, 6\], `conv1.bias`,
/// `conv2.weight` \[64, 16, 5, 5\], `conv2.bias`, `fc.weight` \[2, F\], `fc.bias`.
#[derive(Debug, Clone)]
pub struct SpatialLabelNet {
    rows: usize,
    cols: usize,
    tensors: Vec<Tensor>,
}

const C1: usize = 16;
const K1: usize = 6;
const C2: usize = 64;
const K2: usize = 5;

impl SpatialLabelNet {
    /// Tensor names and shapes for `rows × cols` patches.
    pub fn tensor_shapes(rows: usize, cols: usize) -> Vec<(&'static str, Vec<usize>)> {
        let f = C2 * (rows / 2 + 1 - K2) * (cols / 2 + 1 - K2);
        vec![
            ("conv1.weight", vec![C1, 3, K1, K1]),
            ("conv1.bias", vec![C1]),
            ("conv2.weight", vec![C2, C1, K2, K2]),
            ("conv2.bias", vec![C2]),
            ("fc.weight", vec![2, f]),
            ("fc.bias", vec![2]),
        ]
    }

    /// Seeded initial weights (uniform ±1/√fan_in, PyTorch's default scale; zero biases).
    pub fn init(rows: usize, cols: usize, seed: u64) -> Result<Self, HadsellError> {
        if rows < 10 || cols < 10 || !rows.is_multiple_of(2) || !cols.is_multiple_of(2) {
            return Err(HadsellError::Config {
                field: "patch_rows",
                reason: format!("{rows} × {cols} patches: both even and ≥ 10"),
            });
        }
        // PyTorch's default: uniform in ±1/√fan_in.
        let tensors = seeded_uniform(
            Self::tensor_shapes(rows, cols),
            seed,
            &Device::Cpu,
            |_, shape| 1.0 / (shape[1..].iter().product::<usize>() as f32).sqrt(),
        )?
        .into_iter()
        .map(|(_, t)| t)
        .collect();
        Ok(Self {
            rows,
            cols,
            tensors,
        })
    }

    /// A network from its tensors (checked against the shapes).
    pub fn from_tensors(
        rows: usize,
        cols: usize,
        tensors: Vec<Tensor>,
    ) -> Result<Self, HadsellError> {
        let shapes = Self::tensor_shapes(rows, cols);
        if tensors.len() != shapes.len()
            || shapes
                .iter()
                .zip(&tensors)
                .any(|((_, s), t)| t.dims() != s.as_slice())
        {
            return Err(HadsellError::Model(ModelError::Spec(format!(
                "spatial-label net tensors {:?} do not match {shapes:?}",
                tensors
                    .iter()
                    .map(|t| t.dims().to_vec())
                    .collect::<Vec<_>>()
            ))));
        }
        Ok(Self {
            rows,
            cols,
            tensors,
        })
    }

    /// Writes the tensors to a safetensors file under their PyTorch names.
    pub fn save(&self, path: impl AsRef<std::path::Path>) -> Result<(), HadsellError> {
        let named: std::collections::HashMap<String, Tensor> =
            Self::tensor_shapes(self.rows, self.cols)
                .into_iter()
                .zip(&self.tensors)
                .map(|((n, _), t)| (n.to_string(), t.clone()))
                .collect();
        candle_core::safetensors::save(&named, path.as_ref())
            .map_err(|e| HadsellError::Input(format!("writing {}: {e}", path.as_ref().display())))
    }

    /// The tensors, in [`SpatialLabelNet::tensor_shapes`] order.
    pub fn tensors(&self) -> &[Tensor] {
        &self.tensors
    }

    /// Logits \[N, 2\] (free, obstacle) of normalised NHWC patches \[N, rows, cols, 3\].
    pub fn logits(&self, x: &Tensor) -> Result<Tensor, HadsellError> {
        forward(&self.tensors, self.rows, self.cols, x)
    }

    /// P(obstacle) of each of the `data.len() / (rows · cols · 3)` patches in `data`.
    pub fn obstacle_probability(&self, data: &[f32]) -> Result<Vec<f32>, HadsellError> {
        let len = self.rows * self.cols * 3;
        if data.is_empty() || !data.len().is_multiple_of(len) {
            return Err(HadsellError::Input(format!(
                "{} values are not a whole number of {} × {} × 3 patches",
                data.len(),
                self.rows,
                self.cols
            )));
        }
        let n = data.len() / len;
        let x = Tensor::from_slice(data, (n, self.rows, self.cols, 3), &Device::Cpu)?;
        let p = candle_nn::ops::softmax_last_dim(&self.logits(&x)?)?;
        Ok(p.narrow(1, 1, 1)?.flatten_all()?.to_vec1::<f32>()?)
    }
}

/// im2col of a k × k convolution without padding: NHWC \[N, H, W, C\] → \[N·(H−k+1)·(W−k+1),
/// k·k·C\] ordered (ky, kx, c). A candle op of its own: each (output pixel, kernel row) is one
/// contiguous run of k·C values, copied whole, and the backward pass adds the runs back
/// ([`Col2Im`]). Built from candle's ops it was 3–20× slower: k² narrowed copies concatenated
/// along a 3- or 16-wide channel axis, an `index_select` (one index per value), or candle's
/// NCHW `conv2d`, whose backward pass is a transposed convolution.
fn im2col(x: &Tensor, k: usize) -> Result<Tensor, candle_core::Error> {
    x.contiguous()?.apply_op1(Im2Col { k })
}

struct Im2Col {
    k: usize,
}

/// The f32 values of a contiguous layout.
fn contiguous_f32<'a>(
    storage: &'a candle_core::CpuStorage,
    layout: &candle_core::Layout,
    op: &'static str,
) -> Result<&'a [f32], candle_core::Error> {
    let candle_core::CpuStorage::F32(v) = storage else {
        candle_core::bail!("{op}: f32 tensors only");
    };
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => Err(candle_core::Error::RequiresContiguous { op }),
    }
}

impl candle_core::CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col-nhwc"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape), candle_core::Error> {
        let (n, h, w, c) = layout.shape().dims4()?;
        let k = self.k;
        if k == 0 || k > h || k > w {
            candle_core::bail!("im2col: kernel {k} on a {h} × {w} image");
        }
        let src = contiguous_f32(storage, layout, "im2col-nhwc")?;
        let (ho, wo, run) = (h + 1 - k, w + 1 - k, k * c);
        let mut dst = Vec::with_capacity(n * ho * wo * k * run);
        for img in src.chunks_exact(h * w * c) {
            for oy in 0..ho {
                for ox in 0..wo {
                    for ky in 0..k {
                        let at = ((oy + ky) * w + ox) * c;
                        dst.extend_from_slice(&img[at..at + run]);
                    }
                }
            }
        }
        Ok((
            candle_core::CpuStorage::F32(dst),
            (n * ho * wo, k * k * c).into(),
        ))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<Option<Tensor>, candle_core::Error> {
        let (_, h, w, c) = arg.dims4()?;
        let col2im = Col2Im { k: self.k, h, w, c };
        Ok(Some(grad_res.contiguous()?.apply_op1_no_bwd(&col2im)?))
    }
}

/// The adjoint of [`Im2Col`]: \[N·Ho·Wo, k·k·C\] → NHWC \[N, H, W, C\], each run added back
/// where it was taken from.
struct Col2Im {
    k: usize,
    h: usize,
    w: usize,
    c: usize,
}

impl candle_core::CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im-nhwc"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape), candle_core::Error> {
        let Self { k, h, w, c } = *self;
        let (ho, wo, run) = (h + 1 - k, w + 1 - k, k * c);
        let (rows, cols) = layout.shape().dims2()?;
        if cols != k * run || !rows.is_multiple_of(ho * wo) {
            candle_core::bail!("col2im: [{rows}, {cols}] is not im2col of {h} × {w} × {c}, k {k}");
        }
        let src = contiguous_f32(storage, layout, "col2im-nhwc")?;
        let n = rows / (ho * wo);
        let mut dst = vec![0f32; n * h * w * c];
        let mut runs = src.chunks_exact(run);
        for img in dst.chunks_exact_mut(h * w * c) {
            for oy in 0..ho {
                for ox in 0..wo {
                    for ky in 0..k {
                        let at = ((oy + ky) * w + ox) * c;
                        let from = runs.next().expect("sizes checked above");
                        for (d, s) in img[at..at + run].iter_mut().zip(from) {
                            *d += s;
                        }
                    }
                }
            }
        }
        Ok((candle_core::CpuStorage::F32(dst), (n, h, w, c).into()))
    }
}

/// A convolution as one matrix product: PyTorch weight \[C_out, C_in, k, k\].
fn conv(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor, candle_core::Error> {
    let (c_out, c_in, k, _) = w.dims4()?;
    let (n, h, w_in, _) = x.dims4()?;
    let (ho, wo) = (h + 1 - k, w_in + 1 - k);
    let wm = w
        .permute((0, 2, 3, 1))?
        .reshape((c_out, k * k * c_in))?
        .t()?;
    im2col(x, k)?
        .matmul(&wm)?
        .broadcast_add(&b.reshape((1, c_out))?)?
        .reshape((n, ho, wo, c_out))
}

fn forward(t: &[Tensor], rows: usize, cols: usize, x: &Tensor) -> Result<Tensor, HadsellError> {
    let n = x.dims()[0];
    if x.dims() != [n, rows, cols, 3] {
        return Err(HadsellError::Input(format!(
            "batch is {:?}, the net reads [N, {rows}, {cols}, 3]",
            x.dims()
        )));
    }
    // "same" padding of an even kernel: (k − 1) / 2 before, the rest after (PyTorch).
    let (before, after) = ((K1 - 1) / 2, K1 - 1 - (K1 - 1) / 2);
    let xp = x
        .pad_with_zeros(1, before, after)?
        .pad_with_zeros(2, before, after)?;
    let y = conv(&xp, &t[0], &t[1])?;
    let y = y
        .reshape((n, rows / 2, 2, cols / 2, 2, C1))?
        .max(4)?
        .max(2)?;
    let y = conv(&y, &t[2], &t[3])?;
    let f = y.permute((0, 3, 1, 2))?.flatten_from(1)?;
    Ok(f.matmul(&t[4].t()?)?
        .broadcast_add(&t[5].reshape((1, 2))?)?)
}

/// What training the patch classifier did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialLabelReport {
    /// Labelled patches before balancing (free, obstacle).
    pub labelled: (usize, usize),
    /// Samples trained on (both classes, after balancing).
    pub samples: usize,
    /// Per epoch.
    pub history: Vec<EpochStats>,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: f64,
    /// Accuracy on the held-out split with the kept weights.
    pub val_accuracy: f64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Trains the patch classifier on `ds` with cross-entropy (the ensemble's epoch loop with one
/// member: a seeded 80/20 split, early stopping, best weights restored).
pub fn train_net(
    ds: &PatchDataset,
    cfg: &HadsellConfig,
    progress: bool,
) -> Result<(SpatialLabelNet, SpatialLabelReport), HadsellError> {
    cfg.validate()?;
    let started = Instant::now();
    if ds.rows != cfg.patch_rows || ds.cols != cfg.patch_cols {
        return Err(HadsellError::Data(format!(
            "patches are {} × {}, the configuration's {} × {}",
            ds.rows, ds.cols, cfg.patch_rows, cfg.patch_cols
        )));
    }
    let counts = ds.labels.iter().fold([0usize; 2], |mut c, &l| {
        c[l as usize] += 1;
        c
    });
    if counts[0] < 2 || counts[1] < 2 {
        return Err(HadsellError::Data(format!(
            "{} free and {} obstacle patches: need at least 2 of each",
            counts[0], counts[1]
        )));
    }
    let samples: Vec<Sample> = ds
        .labels
        .iter()
        .enumerate()
        .map(|(i, &l)| Sample {
            frame: i as u32,
            column: 0,
            bin: 0,
            label: l,
            weight: 1.0,
        })
        .collect();
    let labelled = Labelled {
        samples: &samples,
        bins: 1,
        classes: 2,
    };
    let tc = TrainConfig {
        members: 1,
        layers: Vec::new(),
        bootstrap_fraction: 1.0 - cfg.validation_fraction,
        batch_size: cfg.batch_size,
        optimizer: cfg.optimizer.clone(),
        max_epochs: cfg.max_epochs,
        patience: cfg.patience,
        seed: cfg.seed,
        class_weighting: ClassWeighting::Balanced,
    };
    let plan = make_plan(&labelled, &tc);
    let device = Device::Cpu;
    let x = Tensor::from_slice(&ds.data, (ds.len(), ds.rows, ds.cols, 3), &device)?;
    let init = SpatialLabelNet::init(ds.rows, ds.cols, cfg.seed)?;
    let vars: Vec<Var> = init
        .tensors
        .iter()
        .map(Var::from_tensor)
        .collect::<Result<_, _>>()?;
    let (rows, cols) = (ds.rows, ds.cols);
    let logits_of = |tensors: &[Tensor], chunk: &[usize]| -> Result<Tensor, TrainError> {
        let xb = select_rows(&x, chunk)?;
        let logits = forward(tensors, rows, cols, &xb).map_err(|e| match e {
            HadsellError::Model(m) => TrainError::Model(m),
            other => TrainError::Data(other.to_string()),
        })?;
        Ok(logits.reshape((chunk.len(), 1, 1, 2))?)
    };
    let fitted = fit(&labelled, &tc, &plan, vars, &logits_of, progress)?;
    let net = SpatialLabelNet::from_tensors(rows, cols, fitted.weights)?;
    // Held-out accuracy of the kept weights.
    let val: Vec<usize> = (0..ds.len()).filter(|&i| !plan.inbag[i]).collect();
    let mut correct = 0usize;
    for chunk in val.chunks(cfg.batch_size) {
        let pred = net
            .logits(&select_rows(&x, chunk)?)?
            .argmax(D::Minus1)?
            .to_vec1::<u32>()?;
        correct += chunk
            .iter()
            .zip(pred)
            .filter(|&(&i, p)| ds.labels[i] as u32 == p)
            .count();
    }
    let report = SpatialLabelReport {
        labelled: ds.labelled,
        samples: ds.len(),
        history: fitted.history,
        best_epoch: fitted.best_epoch,
        best_val_loss: fitted.best_val_loss,
        val_accuracy: correct as f64 / val.len().max(1) as f64,
        seconds: started.elapsed().as_secs_f64(),
    };
    Ok((net, report))
}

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
            range_edges: heapless::Vec::from_slice(&edges).map_err(|_| {
                HadsellError::Geometry(format!("{} range edges exceed the capacity", edges.len()))
            })?,
            slice_width: TAU / layout.yaw_bins as f32,
            camera: CameraModel::Panorama,
        };
        let geometry = PolarGeometry::new(&config, resolution)
            .map_err(|e| HadsellError::Geometry(e.to_string()))?;
        if geometry.slice_count() != layout.yaw_bins || geometry.bin_count() != layout.bands.len() {
            return Err(HadsellError::Geometry(format!(
                "{} × {} polar bins for {} yaw bins × {} bands",
                geometry.slice_count(),
                geometry.bin_count(),
                layout.yaw_bins,
                layout.bands.len()
            )));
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
            return Err(HadsellError::Input(format!(
                "left yaw {left_yaw} and unknown cost {unknown_cost} must be finite"
            )));
        }
        for j in 0..self.yaw_bins {
            let wedge = self
                .geometry
                .slice_wedge(left_yaw, j)
                .map_err(|e| HadsellError::Geometry(e.to_string()))?;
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
                    .map_err(|e| HadsellError::Geometry(e.to_string()))?;
                out.extend(swath.cells().filter(|&c| !is_local(c)).map(|c| (c, cost)));
                if is_obstacle {
                    break;
                }
            }
        }
        Ok(())
    }
}

/// The trained baseline: layout, classifier and map update.
#[derive(Debug, Clone)]
pub struct SpatialLabelBaseline {
    layout: PatchLayout,
    net: SpatialLabelNet,
    update: SpatialLabelUpdate,
    /// Sites the map update reads (the first of each polar bin), in order.
    read_sites: Vec<usize>,
}

impl SpatialLabelBaseline {
    /// Assembles the baseline (the net must read the layout's patch size).
    pub fn new(
        layout: PatchLayout,
        net: SpatialLabelNet,
        update: SpatialLabelUpdate,
    ) -> Result<Self, HadsellError> {
        if (net.rows, net.cols) != layout.patch_size() {
            return Err(HadsellError::Config {
                field: "patch_rows",
                reason: format!(
                    "the net reads {} × {} patches, the layout cuts {:?}",
                    net.rows,
                    net.cols,
                    layout.patch_size()
                ),
            });
        }
        let mut read_sites: Vec<usize> = layout.first.iter().flatten().copied().collect();
        read_sites.sort_unstable();
        Ok(Self {
            layout,
            net,
            update,
            read_sites,
        })
    }

    /// The layout.
    pub fn layout(&self) -> &PatchLayout {
        &self.layout
    }

    /// The classifier.
    pub fn net(&self) -> &SpatialLabelNet {
        &self.net
    }

    /// Classifies the patches the map update reads (the first of each polar bin — the others
    /// never change the map) and returns the frame's writes (see
    /// [`SpatialLabelUpdate::writes`]).
    pub fn frame_writes(
        &self,
        image: &RgbImage,
        robot: CellIndex,
        left_yaw: f32,
        unknown_cost: f32,
        is_local: &dyn Fn(CellIndex) -> bool,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), HadsellError> {
        let mut data = Vec::with_capacity(self.read_sites.len() * self.layout.patch_len());
        for &s in &self.read_sites {
            self.layout.extract(image, s, &mut data)?;
        }
        let p = self.net.obstacle_probability(&data)?;
        let mut verdict = vec![false; self.layout.sites.len()];
        for (&s, &p) in self.read_sites.iter().zip(&p) {
            verdict[s] = p > 0.5;
        }
        let obstacle = |j: usize, b: usize| self.layout.first_site(j, b).map(|s| verdict[s]);
        self.update
            .writes(robot, left_yaw, &obstacle, unknown_cost, is_local, out)
    }
}
