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

mod camera;
mod config;
mod labels;
mod layout;
mod net;
mod ops;
mod train;
mod update;

pub use camera::PanoramaCamera;
pub use config::HadsellConfig;
pub use labels::{PatchDataset, build_dataset, dilated_obstacles, dilation_cells, label_patches};
pub use layout::{Band, PatchLayout, PatchSite};
pub use net::SpatialLabelNet;
pub use train::{SpatialLabelReport, train_net};
pub use update::SpatialLabelUpdate;

use fitam_core::CellIndex;

use crate::train::TrainError;
use fitam_runtime::RgbImage;
use fitam_runtime::model::ModelError;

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
