//! Self-supervised datasets from a drive log (paper §IV-B; reference §2.2–2.4).
//!
//! Each panorama is cut into `ceil(K · sample_density)` slices of one bin width, evenly spaced
//! from its left edge (reference: 1.5 per bin width, 48 for K = 32); a forward camera's frame
//! into as many wedges of Δθ across its FOV, each a crop of fixed width centred on its wedge
//! ([`fitam_runtime::slices`], [`sample_slices`]); every (slice, range bin)
//! is labelled from the log's hindsight costmap by the core's label rule, giving a label and a
//! weight (the observed fraction). A sample trains exactly one range bin; the dataset of bin k
//! is its samples with `bin == k`. Then the classes are balanced per bin:
//! - [`Balancing::LandCover`] (default, the reference code): samples whose bin is mostly
//!   observed (weight > `min_weight`) and dominated (≥ `min_dominance` of its cells) by one
//!   land-cover class of a listed set are kept, and every dominant class is downsampled to the
//!   rarest one's count × `max_imbalance_ratio`;
//! - [`Balancing::CostClass`] (the paper's text): every cost class is downsampled to the
//!   rarest class's count × `max_imbalance_ratio`;
//! - [`Balancing::None`].
//!
//! # On disk
//! A directory with `dataset.json` (format tag, geometry, config, summary) and `samples.csv`
//! (`frame,column,bin,label,weight`: frame index in the drive log, first image column of the
//! slice, range bin, cost class, weight).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use fitam_core::config::{CameraModel, FitamConfig};
use fitam_core::label::LabelError;
use fitam_core::label::{FrameLabelError, label_frame};
use fitam_core::polar::SliceLayoutError;
use fitam_core::{CellIndex, ConfigError, PolarGeometry, PoseError, SliceLayout, SwathError};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use fitam_runtime::slices::{SliceCutError, forward_crop_px, forward_crop_start};

use crate::drivelog::{COVER_UNKNOWN, DriveLog, DriveLogError};

/// Which balancing group a labelled sample (with its dominant cover) belongs to.
type GroupKey = Box<dyn Fn(&(Sample, Option<u8>)) -> usize>;

/// Format tag in `dataset.json`.
pub const FORMAT: &str = "fitam-dataset-1";

/// How classes are balanced per bin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Balancing {
    /// Keep every labelled sample.
    None,
    /// The reference: balance dominant land-cover classes.
    LandCover {
        /// Cover classes that can dominate a sample (reference: young_forest, forest, grass,
        /// field, road, marsh, beach, water).
        classes: Vec<String>,
        /// A sample needs a weight above this (reference 0.5).
        min_weight: f32,
        /// Its dominant class must cover at least this fraction of the bin (reference 0.5).
        min_dominance: f32,
        /// Each class keeps at most the rarest class's count × this (reference 1.0).
        max_imbalance_ratio: f32,
        /// Classes with fewer samples than this neither set the target nor are kept
        /// (0 = the reference: the rarest class sets it, however rare; the default 150 keeps
        /// a class seen a handful of times in a short drive from capping all the others).
        min_class_samples: usize,
    },
    /// The paper's text: balance cost classes.
    CostClass {
        /// Each class keeps at most the rarest class's count × this.
        max_imbalance_ratio: f32,
    },
}

impl Balancing {
    /// The reference's land-cover balancing, except that classes with fewer than 150
    /// samples do not set the cap (see `min_class_samples`).
    pub fn reference_land_cover() -> Self {
        Balancing::LandCover {
            classes: [
                "young_forest",
                "forest",
                "grass",
                "field",
                "road",
                "marsh",
                "beach",
                "water",
            ]
            .map(String::from)
            .to_vec(),
            min_weight: 0.5,
            min_dominance: 0.5,
            max_imbalance_ratio: 1.0,
            min_class_samples: 150,
        }
    }
}

/// How a dataset is built.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// Sample slices per bin width around the panorama (reference 1.5).
    pub sample_density: f32,
    /// Class balancing.
    pub balancing: Balancing,
    /// Seed of the downsampling.
    pub seed: u64,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            sample_density: 1.5,
            balancing: Balancing::reference_land_cover(),
            seed: 42,
        }
    }
}

impl DatasetConfig {
    /// Checks every field that does not depend on a drive log (the cover classes are checked
    /// against the log's in [`Dataset::build`]).
    pub fn validate(&self) -> Result<(), DatasetError> {
        if !(self.sample_density.is_finite() && self.sample_density > 0.0) {
            return Err(DatasetError::SampleDensity(self.sample_density));
        }
        let fraction = |field, v: f32| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(DatasetError::Fraction { field, value: v })
            }
        };
        match &self.balancing {
            Balancing::None => {}
            Balancing::LandCover {
                classes,
                min_weight,
                min_dominance,
                max_imbalance_ratio,
                ..
            } => {
                if classes.is_empty() {
                    return Err(DatasetError::NoCoverClasses);
                }
                fraction("balancing.min_weight", *min_weight)?;
                fraction("balancing.min_dominance", *min_dominance)?;
                // +inf is allowed: no cap.
                if max_imbalance_ratio.is_nan() || *max_imbalance_ratio <= 0.0 {
                    return Err(DatasetError::ImbalanceRatio(*max_imbalance_ratio));
                }
            }
            Balancing::CostClass {
                max_imbalance_ratio,
            } => {
                if max_imbalance_ratio.is_nan() || *max_imbalance_ratio <= 0.0 {
                    return Err(DatasetError::ImbalanceRatio(*max_imbalance_ratio));
                }
            }
        }
        Ok(())
    }
}

/// One training sample: a slice of a frame and the label of one of its range bins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Frame index in the drive log.
    pub frame: u32,
    /// First image column of the slice.
    pub column: u32,
    /// Range bin.
    pub bin: u8,
    /// Cost class.
    pub label: u8,
    /// Observed fraction of the bin (the loss weight).
    pub weight: f32,
}

/// Class counts of one bin.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BinSummary {
    /// Labelled (slice, bin) pairs before balancing, per cost class.
    pub labelled_per_class: Vec<usize>,
    /// Kept samples per cost class.
    pub kept_per_class: Vec<usize>,
    /// Kept samples per dominant land-cover class (land-cover balancing only).
    pub kept_per_cover: BTreeMap<String, usize>,
}

/// A built dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    /// Slice width, pixels.
    pub slice_px: u32,
    /// Image height, pixels.
    pub image_height: u32,
    /// Range bins B.
    pub bins: usize,
    /// Cost classes G.
    pub classes: usize,
    /// How it was built.
    pub config: DatasetConfig,
    /// Per-bin counts.
    pub summary: Vec<BinSummary>,
    /// The samples (not in `dataset.json`; in `samples.csv`).
    #[serde(skip)]
    pub samples: Vec<Sample>,
}

/// Why a dataset could not be built ([`Dataset::build`], [`slice_px`]), read
/// ([`Dataset::load`]) or written ([`Dataset::save`]).
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The FITAM configuration is invalid, or its polar geometry cannot be built.
    #[error(transparent)]
    Fitam(#[from] ConfigError),
    /// The drive log's camera is not the far-field configuration's `polar.camera`.
    #[error("drive log: the camera is {log:?} but polar.camera is {config:?}")]
    CameraMismatch {
        /// The log's camera model.
        log: CameraModel,
        /// The configuration's.
        config: CameraModel,
    },
    /// A forward camera's slices cannot be cut from frames of this width.
    #[error("dataset configuration: forward camera slices of {width_px}-px frames")]
    ForwardSlices {
        /// Frame width, pixels.
        width_px: u32,
        /// Cause.
        #[source]
        source: SliceCutError,
    },
    /// A bin width is not a whole number of panorama columns.
    #[error(
        "dataset configuration: polar.slice_width spans {exact:.3} columns of a {width_px}-px panorama; it must be a whole number"
    )]
    SliceWidth {
        /// Columns one bin width spans.
        exact: f32,
        /// Panorama width, pixels.
        width_px: u32,
    },
    /// The panorama has fewer columns than slices.
    #[error("dataset configuration")]
    Layout(#[from] SliceLayoutError),
    /// `sample_density` is not finite and > 0.
    #[error("dataset configuration: sample_density must be > 0, got {0}")]
    SampleDensity(f32),
    /// The configuration's map resolution is not the drive log's.
    #[error(
        "dataset configuration: map.resolution is {config} m but the drive log's map has {log} m cells"
    )]
    Resolution {
        /// `map.resolution` of the configuration.
        config: f32,
        /// The log's cell edge.
        log: f32,
    },
    /// A class listed for land-cover balancing is not one of the log's cover classes.
    #[error(
        "dataset configuration: balancing.classes: `{class}` is not a cover class of the log ({names:?})"
    )]
    UnknownCoverClass {
        /// The listed class.
        class: String,
        /// The log's cover names.
        names: Vec<String>,
    },
    /// A fraction of the balancing rule is outside [0, 1] (or NaN).
    #[error("dataset configuration: {field} must be in [0, 1], got {value}")]
    Fraction {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f32,
    },
    /// Land-cover balancing lists no cover class.
    #[error(
        "dataset configuration: balancing.classes is empty (use cost_class balancing, or none)"
    )]
    NoCoverClasses,
    /// `balancing.max_imbalance_ratio` is NaN or not > 0.
    #[error("dataset configuration: balancing.max_imbalance_ratio must be > 0, got {0}")]
    ImbalanceRatio(f32),
    /// The drive log is invalid ([`DriveLog::validate`]).
    #[error(transparent)]
    InvalidLog(#[from] DriveLogError),
    /// The drive log has no frames.
    #[error("drive log: no frames")]
    NoFrames,
    /// Land-cover balancing was asked for a log without a cover layer.
    #[error(
        "drive log: land-cover balancing needs the log's cover layer; use cost_class balancing for logs without one"
    )]
    NoCoverLayer,
    /// A frame's position has no grid cell at the map's resolution.
    #[error("drive log: frame {frame}: position has no grid cell")]
    FramePosition {
        /// Frame index.
        frame: usize,
        /// Cause.
        #[source]
        source: PoseError,
    },
    /// A frame's slice wedge or bin swath cannot be built.
    #[error("drive log: frame {frame}: slice geometry")]
    FrameSwath {
        /// Frame index.
        frame: usize,
        /// Cause.
        #[source]
        source: SwathError,
    },
    /// The label rule rejected a bin of a frame (an invalid cost in the log's map).
    #[error("drive log: frame {frame}: cannot label a bin")]
    FrameLabel {
        /// Frame index.
        frame: usize,
        /// Cause.
        #[source]
        source: LabelError,
    },
    /// A file or directory cannot be read, written or created.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause (in the message, not a chained source, so it prints once).
        error: std::io::Error,
    },
    /// `dataset.json` is not JSON of a dataset's shape.
    #[error("{path}: not a dataset's metadata")]
    Json {
        /// The file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: serde_json::Error,
    },
    /// `dataset.json`'s format tag is not [`FORMAT`].
    #[error("{path}: format is {found}, expected `{FORMAT}`")]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
        /// The `format` value found (JSON).
        found: serde_json::Value,
    },
    /// A row of `samples.csv` has the wrong field count, a field that does not parse, or a
    /// value out of range.
    #[error("{path}: line {line}: {what}: `{row}`")]
    BadRow {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// What is wrong: `expected 5 fields`, the field that does not parse, `bin or label
        /// out of range`, `weight must be in [0, 1]`.
        what: &'static str,
        /// The row.
        row: String,
    },
}

/// Slice width in pixels for frames `width_px` wide. A panorama's bin width must be a whole
/// number of columns, so that every slice image has one size
/// ([`SliceLayout::whole_panorama_columns`]); a forward camera's slices are crops as wide as
/// its narrowest slice ([`forward_crop_px`], why in [`fitam_runtime::slices`]).
pub fn slice_px(fitam: &FitamConfig, width_px: u32) -> Result<u32, DatasetError> {
    match fitam.polar.camera {
        CameraModel::Panorama => {
            SliceLayout::whole_panorama_columns(fitam.polar.slice_width, width_px)
                .map_err(|exact| DatasetError::SliceWidth { exact, width_px })
        }
        camera => forward_crop_px(camera, fitam.polar.slice_width, width_px)
            .map_err(|source| DatasetError::ForwardSlices { width_px, source }),
    }
}

/// The sample slices of one frame: (first column, clockwise angle of the slice's left edge
/// from the frame's left edge). A panorama's start at [`sample_columns`], their angle the
/// column's left edge in the core's [`SliceLayout`]; a forward camera's are `ceil(K · density)`
/// wedges of Δθ evenly spaced from 0 to `fov − Δθ` (density 1: its K slices), each the crop
/// centred on its wedge ([`forward_crop_start`]).
pub fn sample_slices(
    fitam: &FitamConfig,
    width_px: u32,
    slice_px: u32,
    density: f32,
) -> Result<Vec<(u32, f32)>, DatasetError> {
    let layout = SliceLayout::new(&fitam.polar, width_px)?;
    let k = layout.slice_count();
    let dt = fitam.polar.slice_width;
    Ok(match fitam.polar.camera {
        CameraModel::Panorama => sample_columns(width_px, slice_px, k, density)
            .into_iter()
            .map(|c| (c, layout.edge_offset(c)))
            .collect(),
        CameraModel::Forward { fov } => {
            let n = ((k as f32 * density).ceil() as usize).max(1);
            let span = (fov - dt).max(0.0);
            (0..n)
                .map(|j| {
                    let a = if n == 1 {
                        0.0
                    } else {
                        span * j as f32 / (n - 1) as f32
                    };
                    (forward_crop_start(fov, width_px, slice_px, dt, a), a)
                })
                .collect()
        }
    })
}

/// First columns of the sample slices of one panorama: `ceil(K · density)` evenly spaced from
/// 0 to `W − slice_px` (reference: left yaws from 0 to −(2π − Δθ)).
pub fn sample_columns(width_px: u32, slice_px: u32, slice_count: usize, density: f32) -> Vec<u32> {
    let n = ((slice_count as f32 * density).ceil() as usize).max(1);
    let last = (width_px - slice_px) as f64;
    (0..n)
        .map(|j| {
            if n == 1 {
                0
            } else {
                (last * j as f64 / (n - 1) as f64).round() as u32
            }
        })
        .collect()
}

impl Dataset {
    /// Labels every sample slice of every frame of `log` and balances the classes.
    pub fn build(
        log: &DriveLog,
        fitam: &FitamConfig,
        cfg: &DatasetConfig,
    ) -> Result<Self, DatasetError> {
        fitam.validate()?;
        log.validate()?;
        cfg.validate()?;
        let first = log.frames.first().ok_or(DatasetError::NoFrames)?;
        let (width, height) = (first.image.width, first.image.height);
        if let Some(camera) = &log.camera {
            let same = match (camera.model, fitam.polar.camera) {
                (CameraModel::Panorama, CameraModel::Panorama) => true,
                (CameraModel::Forward { fov: a }, CameraModel::Forward { fov: b }) => {
                    (a - b).abs() <= 1e-5
                }
                _ => false,
            };
            if !same {
                return Err(DatasetError::CameraMismatch {
                    log: camera.model,
                    config: fitam.polar.camera,
                });
            }
        }
        let spx = slice_px(fitam, width)?;
        let res = log.map.resolution;
        if (res - fitam.map.resolution).abs() > 1e-6 {
            return Err(DatasetError::Resolution {
                config: fitam.map.resolution,
                log: res,
            });
        }
        let geometry = PolarGeometry::new(&fitam.polar, res)?;
        let b = geometry.bin_count();
        let g = fitam.classes.class_count();
        let slices = sample_slices(fitam, width, spx, cfg.sample_density)?;

        // Label every (frame, slice, bin); remember the dominant cover for land-cover balancing.
        let cover_filter: Option<(Vec<bool>, f32, f32)> = match &cfg.balancing {
            Balancing::LandCover {
                classes,
                min_weight,
                min_dominance,
                ..
            } => {
                let names = &log.map.cover_names;
                if log.map.cover.is_none() {
                    return Err(DatasetError::NoCoverLayer);
                }
                let mut keep = vec![false; names.len()];
                for c in classes {
                    let i = names.iter().position(|n| n == c).ok_or_else(|| {
                        DatasetError::UnknownCoverClass {
                            class: c.clone(),
                            names: names.clone(),
                        }
                    })?;
                    keep[i] = true;
                }
                Some((keep, *min_weight, *min_dominance))
            }
            _ => None,
        };
        let mut labelled: Vec<(Sample, Option<u8>)> = Vec::new();
        let mut cover_counts = vec![0u32; log.map.cover_names.len()];
        for (fi, frame) in log.frames.iter().enumerate() {
            let robot = CellIndex::containing(frame.x, frame.y, res)
                .map_err(|source| DatasetError::FramePosition { frame: fi, source })?;
            for &(col, offset) in &slices {
                // The sample slice is slice 0 of a frame whose left edge is `offset`
                // clockwise of this frame's.
                let left = frame.left_yaw - offset;
                label_frame(
                    &geometry,
                    robot,
                    left,
                    0..1,
                    &log.map,
                    &fitam.classes,
                    &fitam.label,
                    |fb| {
                        let Some(label) = fb.label else {
                            return Ok(());
                        };
                        let sample = Sample {
                            frame: fi as u32,
                            column: col,
                            bin: fb.bin as u8,
                            label: label.class,
                            weight: label.weight,
                        };
                        let dominant = match (&cover_filter, &log.map.cover) {
                            (Some((keep, min_w, min_d)), Some(cover)) => {
                                if label.weight <= *min_w {
                                    return Ok(());
                                }
                                cover_counts.iter_mut().for_each(|c| *c = 0);
                                let mut total = 0u32;
                                for cell in fb.swath.cells() {
                                    if let Some(i) = log.map.index(cell) {
                                        total += 1;
                                        let c = cover[i];
                                        if c != COVER_UNKNOWN {
                                            cover_counts[c as usize] += 1;
                                        }
                                    }
                                }
                                let best = (0..cover_counts.len())
                                    .filter(|&c| keep[c])
                                    .max_by_key(|&c| (cover_counts[c], std::cmp::Reverse(c)));
                                match best {
                                    Some(c)
                                        if total > 0
                                            && cover_counts[c] as f32 / total as f32 >= *min_d =>
                                    {
                                        Some(c as u8)
                                    }
                                    _ => return Ok(()),
                                }
                            }
                            _ => None,
                        };
                        labelled.push((sample, dominant));
                        Ok::<(), std::convert::Infallible>(())
                    },
                )
                .map_err(|e| match e {
                    FrameLabelError::Swath(source) => {
                        DatasetError::FrameSwath { frame: fi, source }
                    }
                    FrameLabelError::Label(source) => {
                        DatasetError::FrameLabel { frame: fi, source }
                    }
                    FrameLabelError::Visit(never) => match never {},
                })?;
            }
        }

        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut samples = Vec::new();
        let mut summary = vec![
            BinSummary {
                labelled_per_class: vec![0; g],
                kept_per_class: vec![0; g],
                kept_per_cover: BTreeMap::new(),
            };
            b
        ];
        for (bin, s) in summary.iter_mut().enumerate() {
            let rows: Vec<&(Sample, Option<u8>)> = labelled
                .iter()
                .filter(|(x, _)| x.bin as usize == bin)
                .collect();
            for (x, _) in &rows {
                s.labelled_per_class[x.label as usize] += 1;
            }
            // Group key: dominant cover (land cover) or cost class.
            let (key_of, ratio, min_n): (GroupKey, f32, usize) = match &cfg.balancing {
                Balancing::None => (Box::new(|_| 0), f32::INFINITY, 0),
                Balancing::LandCover {
                    max_imbalance_ratio,
                    min_class_samples,
                    ..
                } => (
                    Box::new(|r| r.1.map_or(0, usize::from)),
                    *max_imbalance_ratio,
                    *min_class_samples,
                ),
                Balancing::CostClass {
                    max_imbalance_ratio,
                } => (Box::new(|r| r.0.label as usize), *max_imbalance_ratio, 0),
            };
            let mut groups: BTreeMap<usize, Vec<Sample>> = BTreeMap::new();
            for r in &rows {
                groups.entry(key_of(r)).or_default().push(r.0);
            }
            groups.retain(|_, v| v.len() >= min_n.max(1));
            let rarest = groups.values().map(Vec::len).min().unwrap_or(0);
            let cap = if ratio.is_infinite() {
                usize::MAX
            } else {
                ((rarest as f32 * ratio).floor() as usize).max(rarest)
            };
            for (key, mut v) in groups {
                if v.len() > cap {
                    v.shuffle(&mut rng);
                    v.truncate(cap);
                    v.sort_by_key(|x| (x.frame, x.column));
                }
                if matches!(cfg.balancing, Balancing::LandCover { .. }) {
                    s.kept_per_cover
                        .insert(log.map.cover_names[key].clone(), v.len());
                }
                for x in &v {
                    s.kept_per_class[x.label as usize] += 1;
                }
                samples.extend(v);
            }
        }
        samples.sort_by_key(|x| (x.bin, x.frame, x.column));
        Ok(Self {
            slice_px: spx,
            image_height: height,
            bins: b,
            classes: g,
            config: cfg.clone(),
            summary,
            samples,
        })
    }

    /// The samples of bin `k`.
    pub fn bin_samples(&self, k: usize) -> impl Iterator<Item = &Sample> {
        self.samples.iter().filter(move |s| s.bin as usize == k)
    }

    /// A table of class counts per bin.
    pub fn summary_table(&self) -> String {
        let mut out = String::from("bin | labelled per class | kept per class | kept per cover\n");
        for (k, s) in self.summary.iter().enumerate() {
            let cover: Vec<String> = s
                .kept_per_cover
                .iter()
                .map(|(n, c)| format!("{n} {c}"))
                .collect();
            out += &format!(
                "{k} | {:?} | {:?} | {}\n",
                s.labelled_per_class,
                s.kept_per_class,
                cover.join(", ")
            );
        }
        out
    }

    /// Writes `dataset.json` and `samples.csv` into `dir`.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<(), DatasetError> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| DatasetError::Io {
            path: dir.into(),
            error: source,
        })?;
        let mut meta = serde_json::to_value(self).expect("dataset metadata serialises");
        meta["format"] = FORMAT.into();
        let path = dir.join("dataset.json");
        std::fs::write(&path, serde_json::to_vec_pretty(&meta).expect("json")).map_err(
            |source| DatasetError::Io {
                path,
                error: source,
            },
        )?;
        let mut csv = String::from("frame,column,bin,label,weight\n");
        for s in &self.samples {
            csv += &format!(
                "{},{},{},{},{}\n",
                s.frame, s.column, s.bin, s.label, s.weight
            );
        }
        let path = dir.join("samples.csv");
        std::fs::write(&path, csv).map_err(|source| DatasetError::Io {
            path,
            error: source,
        })
    }

    /// Reads a dataset written by [`Dataset::save`], checking every row.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, DatasetError> {
        let dir = dir.as_ref();
        let path = dir.join("dataset.json");
        let bytes = std::fs::read(&path).map_err(|source| DatasetError::Io {
            path: path.clone(),
            error: source,
        })?;
        let value: serde_json::Value =
            serde_json::from_slice(&bytes).map_err(|source| DatasetError::Json {
                path: path.clone(),
                source,
            })?;
        if value["format"] != FORMAT {
            return Err(DatasetError::UnsupportedFormat {
                path,
                found: value["format"].clone(),
            });
        }
        let mut value = value;
        value.as_object_mut().expect("object").remove("format");
        let mut ds: Dataset =
            serde_json::from_value(value).map_err(|source| DatasetError::Json {
                path: path.clone(),
                source,
            })?;
        let path = dir.join("samples.csv");
        let text = std::fs::read_to_string(&path).map_err(|source| DatasetError::Io {
            path: path.clone(),
            error: source,
        })?;
        for (n, line) in text.lines().enumerate().skip(1) {
            let bad = |what| DatasetError::BadRow {
                path: path.clone(),
                line: n + 1,
                what,
                row: line.to_owned(),
            };
            let f: Vec<&str> = line.split(',').collect();
            if f.len() != 5 {
                return Err(bad("expected 5 fields"));
            }
            let s = Sample {
                frame: f[0].parse().map_err(|_| bad("frame"))?,
                column: f[1].parse().map_err(|_| bad("column"))?,
                bin: f[2].parse().map_err(|_| bad("bin"))?,
                label: f[3].parse().map_err(|_| bad("label"))?,
                weight: f[4].parse().map_err(|_| bad("weight"))?,
            };
            if s.bin as usize >= ds.bins || s.label as usize >= ds.classes {
                return Err(bad("bin or label out of range"));
            }
            if !(s.weight.is_finite() && (0.0..=1.0).contains(&s.weight)) {
                return Err(bad("weight must be in [0, 1]"));
            }
            ds.samples.push(s);
        }
        Ok(ds)
    }
}
