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
//!   camera's own model ([`CameraRows::flat_ground_row`]), not from the reference's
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

mod config;
mod labels;
mod layout;
mod net;
mod ops;
mod train;
mod update;

pub use config::HadsellConfig;
pub use labels::{PatchDataset, build_dataset, dilated_obstacles, dilation_cells, label_patches};
pub use layout::{Band, PatchLayout, PatchSite};
pub use net::SpatialLabelNet;
pub use train::{SpatialLabelReport, train_net};
pub use update::SpatialLabelUpdate;

#[cfg(doc)]
use fitam_core::camera::CameraRows;
use fitam_core::camera::{CameraIntrinsics, CameraIntrinsicsError, CameraModel};
use fitam_core::{CellIndex, ConfigError, SwathError};

use crate::train::TrainError;
use fitam_runtime::RgbImage;
use fitam_runtime::model::ModelError;

/// Range bins start this far before their footline (the reference's `footline − 1 m`), and
/// the last ends this far beyond the farthest footline.
pub const FOOTLINE_BIN_MARGIN_M: f32 = 1.0;

/// Why the baseline could not be set up, trained or run.
#[derive(Debug, thiserror::Error)]
pub enum HadsellError {
    /// A configuration field is out of range ([`HadsellConfig::validate`], a footline range
    /// [`CameraRows::flat_ground_row`] rejects).
    #[error("hadsell configuration: {field}: {value} must be {expected}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be, in words.
        expected: &'static str,
    },
    /// [`SpatialLabelNet::init`] was asked for patches that are odd or smaller than 10 px.
    #[error("hadsell configuration: patch_rows: {rows} × {cols} patches: both even and ≥ 10")]
    NetPatchSize {
        /// Patch rows.
        rows: usize,
        /// Patch columns.
        cols: usize,
    },
    /// [`SpatialLabelBaseline::new`]: the net reads another patch size than the layout cuts.
    #[error(
        "hadsell configuration: patch_rows: the net reads {} × {} patches, the layout cuts {layout:?}",
        .net.0,
        .net.1
    )]
    PatchMismatch {
        /// The net's (rows, cols).
        net: (usize, usize),
        /// The layout's (rows, cols).
        layout: (usize, usize),
    },
    /// The camera cannot be used.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// An image, a frame or a patch buffer does not fit the layout or the net.
    #[error(transparent)]
    Input(#[from] InputError),
    /// The drive log or the patch dataset gives no usable training set.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The polar geometry of the map update.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// The net's weights file cannot be written ([`SpatialLabelNet::save`]).
    #[error("writing {path}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Cause.
        #[source]
        source: candle_core::Error,
    },
    /// The network.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Training.
    #[error(transparent)]
    Train(#[from] TrainError),
}

/// Why a camera cannot carry the baseline's layout ([`PatchLayout::new`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// A field is zero, NaN or out of range ([`CameraIntrinsics::validate`]).
    #[error("camera: invalid panorama camera {camera:?}")]
    Invalid {
        /// The camera.
        camera: CameraIntrinsics,
        /// The field out of range.
        #[source]
        source: CameraIntrinsicsError,
    },
    /// The baseline reads 360° panoramas only.
    #[error("camera: the baseline reads 360° panoramas, not {0:?}")]
    NotPanorama(CameraModel),
    /// A footline's band reaches above or below the image.
    #[error(
        "camera: the band of the {range_m:.1} m footline spans rows {top:.1}…{bottom:.1}, outside the {rows}-row image"
    )]
    BandOutside {
        /// The footline's range, metres.
        range_m: f32,
        /// The band's top row.
        top: f32,
        /// The band's bottom row.
        bottom: f32,
        /// Image rows.
        rows: u32,
    },
}

/// Why an input does not fit the layout or the net ([`PatchLayout::extract`],
/// [`SpatialLabelNet::obstacle_probability`], [`SpatialLabelUpdate::writes`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// The image is not the layout camera's size.
    #[error(
        "input: image is {width} × {height}, the layout's camera is {camera_width} × {camera_height}"
    )]
    ImageSize {
        /// Image columns.
        width: u32,
        /// Image rows.
        height: u32,
        /// Camera columns.
        camera_width: u32,
        /// Camera rows.
        camera_height: u32,
    },
    /// The image's pixel buffer is not `width · height · 3` bytes.
    #[error("input: {0}")]
    ImageData(fitam_runtime::ImageError),
    /// The patch index is not one of the layout's sites.
    #[error("input: patch {site} of {sites}")]
    NoSuchPatch {
        /// Requested site.
        site: usize,
        /// Sites in the layout.
        sites: usize,
    },
    /// A patch buffer is empty or not a whole number of patches.
    #[error("input: {len} values are not a whole number of {rows} × {cols} × 3 patches")]
    PatchData {
        /// Values given.
        len: usize,
        /// Patch rows.
        rows: usize,
        /// Patch columns.
        cols: usize,
    },
    /// The frame's left yaw or the unknown cost is NaN or infinite.
    #[error("input: left yaw {left_yaw} and unknown cost {unknown_cost} must be finite")]
    NotFinite {
        /// The frame's left yaw.
        left_yaw: f32,
        /// The unknown cost.
        unknown_cost: f32,
    },
}

/// Why there is no usable training set ([`PatchDataset::new`], [`build_dataset`],
/// [`train_net`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DataError {
    /// The pixel buffer does not hold `labels` patches, or a label is not 0 or 1.
    #[error(
        "training data: {values} values for {labels} labels of {rows} × {cols} × 3 patches (labels must be 0 or 1)"
    )]
    Shape {
        /// Values given.
        values: usize,
        /// Labels given.
        labels: usize,
        /// Patch rows.
        rows: usize,
        /// Patch columns.
        cols: usize,
    },
    /// The drive log labels no patch of one of the classes.
    #[error("training data: {free} free and {obstacle} obstacle patches: both classes are needed")]
    MissingClass {
        /// Free patches labelled.
        free: usize,
        /// Obstacle patches labelled.
        obstacle: usize,
    },
    /// The dataset has fewer than 2 patches of a class (one to train, one to validate).
    #[error("training data: {free} free and {obstacle} obstacle patches: need at least 2 of each")]
    TooFewPatches {
        /// Free patches.
        free: usize,
        /// Obstacle patches.
        obstacle: usize,
    },
    /// The dataset's patches are not the configuration's size.
    #[error(
        "training data: patches are {rows} × {cols}, the configuration's {cfg_rows} × {cfg_cols}"
    )]
    PatchSize {
        /// The dataset's patch rows.
        rows: usize,
        /// The dataset's patch columns.
        cols: usize,
        /// `patch_rows`.
        cfg_rows: usize,
        /// `patch_cols`.
        cfg_cols: usize,
    },
}

/// Why the map update's polar geometry cannot be built or used ([`SpatialLabelUpdate`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// More footlines than the polar configuration holds range edges.
    #[error("map update geometry: {0} range edges exceed the capacity")]
    TooManyEdges(usize),
    /// The core rejected the polar configuration.
    #[error("map update geometry: invalid polar configuration")]
    Polar(#[source] ConfigError),
    /// The polar geometry does not have one slice per yaw bin and one range bin per band.
    #[error(
        "map update geometry: {slices} × {bins} polar bins for {yaw_bins} yaw bins × {bands} bands"
    )]
    BinCount {
        /// Slices K.
        slices: usize,
        /// Range bins B.
        bins: usize,
        /// The layout's yaw bins.
        yaw_bins: usize,
        /// The layout's bands.
        bands: usize,
    },
    /// A slice wedge or a bin swath cannot be built.
    #[error("map update geometry: slice swath")]
    Swath(#[source] SwathError),
}

impl From<candle_core::Error> for HadsellError {
    fn from(e: candle_core::Error) -> Self {
        HadsellError::Model(ModelError::Candle(e))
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
            return Err(HadsellError::PatchMismatch {
                net: (net.rows, net.cols),
                layout: layout.patch_size(),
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
