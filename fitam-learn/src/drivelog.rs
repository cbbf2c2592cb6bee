//! Drive logs: what a robot's recorder keeps of a drive, and what training reads.
//!
//! A log holds the camera frames with their poses and the robot's accumulated local costmap:
//! every cell it ever observed with its cost (the hindsight map the labels come from, as in the
//! authors' pipeline) and, where the recorder knows it, the cell's land-cover class (used only
//! for the reference's land-cover class balancing). The simulator writes these exactly as a
//! robot's recorder would.
//!
//! # On disk
//! A directory with
//! - `drivelog.json`: `{ "format": "fitam-drivelog-1", "map": { "width", "height",
//!   "resolution", "origin": [x, y] }, "cover_names": [..], "camera": { "width", "height",
//!   "intrinsics"? }, "frames": [ { "file", "x", "y", "left_yaw", "time_s" } ] }` — `origin` is
//!   the cell index of the map's first cell (row-major, y north), `left_yaw` the yaw of the
//!   frame's column 0, `intrinsics` (optional: logs of earlier versions have none) the core's
//!   [`CameraIntrinsics`] of every frame;
//! - `map.safetensors`: `cost` (f32 \[height, width\], s/m, +inf impassable, NaN never
//!   observed) and optionally `cover` (u8 \[height, width\], index into `cover_names`, 255
//!   unknown);
//! - `frames/NNNNNN.png`: RGB8 frames.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use fitam_core::CellIndex;
use fitam_core::camera::{CameraIntrinsics, CameraIntrinsicsError};
use fitam_core::label::{CellObservation, LocalCostmap};
pub use fitam_runtime::RgbImage;
use serde::{Deserialize, Serialize};

/// Format tag in `drivelog.json`.
pub const FORMAT: &str = "fitam-drivelog-1";
/// Cover value of a cell whose class is unknown.
pub const COVER_UNKNOWN: u8 = 255;

/// One logged camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedFrame {
    /// Camera position, metres (east, north).
    pub x: f32,
    /// North, metres.
    pub y: f32,
    /// Yaw of the frame's column 0 (a panorama's columns run clockwise from it).
    pub left_yaw: f32,
    /// Drive time when it was taken, seconds.
    pub time_s: f64,
    /// The image.
    pub image: RgbImage,
}

/// The robot's accumulated local costmap over the drive.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedMap {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Cell edge, metres.
    pub resolution: f32,
    /// Cell index of element 0.
    pub origin: CellIndex,
    /// Cost per cell, s/m (+inf impassable, NaN never observed).
    pub cost: Vec<f32>,
    /// Land-cover class per cell ([`COVER_UNKNOWN`] where unknown), if recorded.
    pub cover: Option<Vec<u8>>,
    /// Names of the cover classes.
    pub cover_names: Vec<String>,
}

impl ObservedMap {
    /// Row-major index of `cell`, or None outside the map.
    pub fn index(&self, cell: CellIndex) -> Option<usize> {
        // Checked: a cell and an origin far apart (from a file) must not overflow.
        let (dx, dy) = (
            cell.x.checked_sub(self.origin.x)?,
            cell.y.checked_sub(self.origin.y)?,
        );
        (dx >= 0 && dy >= 0 && (dx as usize) < self.width && (dy as usize) < self.height)
            .then(|| dy as usize * self.width + dx as usize)
    }

    /// Fraction of cells observed.
    pub fn observed_fraction(&self) -> f64 {
        let n = self.cost.iter().filter(|c| !c.is_nan()).count();
        n as f64 / self.cost.len().max(1) as f64
    }
}

impl LocalCostmap for ObservedMap {
    fn observation(&self, cell: CellIndex) -> Option<CellObservation> {
        let c = self.cost[self.index(cell)?];
        Some(if c.is_nan() {
            CellObservation::Unknown
        } else {
            CellObservation::Known(c)
        })
    }
}

/// A drive: frames and the hindsight local costmap.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveLog {
    /// Frames in time order; all the same size.
    pub frames: Vec<LoggedFrame>,
    /// What the robot observed locally over the whole drive.
    pub map: ObservedMap,
    /// The camera every frame was taken with, where the recorder knows it (its size is the
    /// frames' size). Training checks it against the far-field configuration's camera.
    pub camera: Option<CameraIntrinsics>,
}

/// Why a drive log could not be read ([`DriveLog::load`]), written ([`DriveLog::save`]) or
/// used ([`DriveLog::validate`]).
#[derive(Debug, thiserror::Error)]
pub enum DriveLogError {
    /// A file or directory cannot be read, written or created.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause (in the message, not a chained source, so it prints once).
        error: std::io::Error,
    },
    /// `drivelog.json` is not JSON of the format's shape.
    #[error("{path}: not a drive log's metadata")]
    Json {
        /// The file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: serde_json::Error,
    },
    /// `drivelog.json`'s format tag is not [`FORMAT`].
    #[error("{path}: format is `{found}`, expected `{FORMAT}`")]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
        /// The tag found.
        found: String,
    },
    /// `map.safetensors` cannot be parsed or written.
    #[error("{path}: cannot {} the safetensors map", if *.writing { "write" } else { "read" })]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// Whether it was being written (else read).
        writing: bool,
        /// Cause.
        #[source]
        source: safetensors::SafeTensorError,
    },
    /// `map.safetensors` has no `cost` tensor.
    #[error("{path}: tensor `cost` is missing")]
    MissingCost {
        /// The file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: safetensors::SafeTensorError,
    },
    /// A map tensor is not of the dtype or the `[height, width]` shape `drivelog.json` gives.
    #[error(
        "{path}: tensor `{name}` is {dtype:?} {shape:?}, expected {expected:?} [{height}, {width}]"
    )]
    MapTensor {
        /// The file.
        path: PathBuf,
        /// `cost` or `cover`.
        name: &'static str,
        /// Its dtype.
        dtype: safetensors::Dtype,
        /// Its shape.
        shape: Vec<usize>,
        /// The dtype expected.
        expected: safetensors::Dtype,
        /// Map rows in `drivelog.json`.
        height: usize,
        /// Map columns in `drivelog.json`.
        width: usize,
    },
    /// A frame's file name in `drivelog.json` is absolute or leaves the log's folder (`..`):
    /// only paths inside the log are read.
    #[error("{path}: frame {index}: file `{}` must be a relative path inside the log", file.display())]
    FramePath {
        /// `drivelog.json`.
        path: PathBuf,
        /// Frame index.
        index: usize,
        /// The file name as written.
        file: PathBuf,
    },
    /// A frame's image cannot be decoded or encoded.
    #[error("{path}: cannot {} the image", if *.writing { "write" } else { "read" })]
    FrameImage {
        /// The file.
        path: PathBuf,
        /// Whether it was being written (else read).
        writing: bool,
        /// Cause.
        #[source]
        source: image::ImageError,
    },
    /// A frame's image on disk is not the size of the log's camera.
    #[error(
        "{path}: image is {width} × {height}, the log's camera is {camera_width} × {camera_height}"
    )]
    FrameFileSize {
        /// The file.
        path: PathBuf,
        /// Image columns.
        width: u32,
        /// Image rows.
        height: u32,
        /// Camera columns in `drivelog.json`.
        camera_width: u32,
        /// Camera rows in `drivelog.json`.
        camera_height: u32,
    },
    /// A decoded frame's pixels do not match its size.
    #[error("{path}: pixels do not match the image size")]
    FramePixels {
        /// The file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: fitam_runtime::ImageError,
    },
    /// The map has no cells or a resolution that is not finite and > 0.
    #[error("invalid drive log: map is {width} × {height} cells of {resolution} m")]
    MapSize {
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
        /// Cell edge, metres.
        resolution: f32,
    },
    /// The cost layer's length is not `width · height`.
    #[error("invalid drive log: map cost has {len} cells, {width} × {height} expected")]
    CostLength {
        /// Cells in the cost layer.
        len: usize,
        /// Map columns.
        width: usize,
        /// Map rows.
        height: usize,
    },
    /// A cost is negative.
    #[error("invalid drive log: map cost at element {index} is negative ({cost})")]
    NegativeCost {
        /// Row-major element.
        index: usize,
        /// Its cost.
        cost: f32,
    },
    /// The cover layer's length is not the cost layer's.
    #[error("invalid drive log: map cover has {len} cells, {expected} expected")]
    CoverLength {
        /// Cells in the cover layer.
        len: usize,
        /// Cells in the cost layer.
        expected: usize,
    },
    /// A cover value is neither [`COVER_UNKNOWN`] nor the index of a cover name.
    #[error(
        "invalid drive log: map cover at element {index} is class {class} but only {names} names are given"
    )]
    CoverClass {
        /// Row-major element.
        index: usize,
        /// Its cover value.
        class: u8,
        /// Cover names given.
        names: usize,
    },
    /// A frame's position or left yaw is NaN or infinite.
    #[error("invalid drive log: frame {index}: pose ({x}, {y}, left yaw {left_yaw}) is not finite")]
    FramePose {
        /// Frame index.
        index: usize,
        /// East, metres.
        x: f32,
        /// North, metres.
        y: f32,
        /// Left yaw, radians.
        left_yaw: f32,
    },
    /// The log's camera intrinsics are invalid.
    #[error("invalid drive log: camera intrinsics")]
    CameraIntrinsics(#[source] CameraIntrinsicsError),
    /// The log's camera intrinsics give another image size than the frames have.
    #[error(
        "invalid drive log: frame {index}: image {width} × {height} differs from the camera intrinsics' {camera_width} × {camera_height}"
    )]
    CameraSize {
        /// Frame index.
        index: usize,
        /// Its columns.
        width: u32,
        /// Its rows.
        height: u32,
        /// The intrinsics' columns.
        camera_width: u32,
        /// The intrinsics' rows.
        camera_height: u32,
    },
    /// `drivelog.json`'s camera size differs from its intrinsics' size.
    #[error(
        "{path}: camera is {width} × {height} but its intrinsics are {camera_width} × {camera_height}"
    )]
    CameraMeta {
        /// The file.
        path: PathBuf,
        /// `camera.width`.
        width: u32,
        /// `camera.height`.
        height: u32,
        /// `camera.intrinsics.width`.
        camera_width: u32,
        /// `camera.intrinsics.height`.
        camera_height: u32,
    },
    /// A frame's image is not frame 0's size, or its pixel buffer does not match its size.
    #[error(
        "invalid drive log: frame {index}: image {width} × {height} ({len} bytes) differs from frame 0's {first_width} × {first_height}"
    )]
    FrameSize {
        /// Frame index.
        index: usize,
        /// Its columns.
        width: u32,
        /// Its rows.
        height: u32,
        /// Its pixel bytes.
        len: usize,
        /// Frame 0's columns.
        first_width: u32,
        /// Frame 0's rows.
        first_height: u32,
    },
}

#[derive(Serialize, Deserialize)]
struct MapMeta {
    width: usize,
    height: usize,
    resolution: f32,
    origin: [i32; 2],
}

#[derive(Serialize, Deserialize)]
struct CameraMeta {
    width: u32,
    height: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    intrinsics: Option<CameraIntrinsics>,
}

#[derive(Debug, Serialize, Deserialize)]
struct FrameMeta {
    file: String,
    x: f32,
    y: f32,
    left_yaw: f32,
    time_s: f64,
}

#[derive(Serialize, Deserialize)]
struct Meta {
    format: String,
    map: MapMeta,
    cover_names: Vec<String>,
    camera: CameraMeta,
    frames: Vec<FrameMeta>,
}

impl DriveLog {
    /// Checks sizes and values: one image size, finite poses, map arrays of the right length,
    /// costs ≥ 0 or NaN, cover ids in range.
    pub fn validate(&self) -> Result<(), DriveLogError> {
        let m = &self.map;
        if m.width == 0 || m.height == 0 || !(m.resolution.is_finite() && m.resolution > 0.0) {
            return Err(DriveLogError::MapSize {
                width: m.width,
                height: m.height,
                resolution: m.resolution,
            });
        }
        if m.cost.len() != m.width * m.height {
            return Err(DriveLogError::CostLength {
                len: m.cost.len(),
                width: m.width,
                height: m.height,
            });
        }
        if let Some(i) = m.cost.iter().position(|&c| c < 0.0) {
            return Err(DriveLogError::NegativeCost {
                index: i,
                cost: m.cost[i],
            });
        }
        if let Some(cover) = &m.cover {
            if cover.len() != m.cost.len() {
                return Err(DriveLogError::CoverLength {
                    len: cover.len(),
                    expected: m.cost.len(),
                });
            }
            if let Some(i) = cover
                .iter()
                .position(|&c| c != COVER_UNKNOWN && c as usize >= m.cover_names.len())
            {
                return Err(DriveLogError::CoverClass {
                    index: i,
                    class: cover[i],
                    names: m.cover_names.len(),
                });
            }
        }
        if let Some(camera) = &self.camera {
            camera.validate().map_err(DriveLogError::CameraIntrinsics)?;
        }
        let Some(first) = self.frames.first() else {
            return Ok(());
        };
        for (i, f) in self.frames.iter().enumerate() {
            if !(f.x.is_finite() && f.y.is_finite() && f.left_yaw.is_finite()) {
                return Err(DriveLogError::FramePose {
                    index: i,
                    x: f.x,
                    y: f.y,
                    left_yaw: f.left_yaw,
                });
            }
            if (f.image.width, f.image.height) != (first.image.width, first.image.height)
                || f.image.data.len() != f.image.width as usize * f.image.height as usize * 3
            {
                return Err(DriveLogError::FrameSize {
                    index: i,
                    width: f.image.width,
                    height: f.image.height,
                    len: f.image.data.len(),
                    first_width: first.image.width,
                    first_height: first.image.height,
                });
            }
            if let Some(camera) = &self.camera
                && (f.image.width, f.image.height) != (camera.width, camera.height)
            {
                return Err(DriveLogError::CameraSize {
                    index: i,
                    width: f.image.width,
                    height: f.image.height,
                    camera_width: camera.width,
                    camera_height: camera.height,
                });
            }
        }
        Ok(())
    }

    /// Writes the log into `dir` (created if needed).
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<(), DriveLogError> {
        self.validate()?;
        let dir = dir.as_ref();
        let frames_dir = dir.join("frames");
        std::fs::create_dir_all(&frames_dir).map_err(io(&frames_dir))?;
        let mut metas = Vec::with_capacity(self.frames.len());
        for (i, f) in self.frames.iter().enumerate() {
            let file = format!("frames/{i:06}.png");
            let path = dir.join(&file);
            image::save_buffer(
                &path,
                &f.image.data,
                f.image.width,
                f.image.height,
                image::ColorType::Rgb8,
            )
            .map_err(|source| DriveLogError::FrameImage {
                path: path.clone(),
                writing: true,
                source,
            })?;
            metas.push(FrameMeta {
                file,
                x: f.x,
                y: f.y,
                left_yaw: f.left_yaw,
                time_s: f.time_s,
            });
        }
        let (w, h) = self
            .frames
            .first()
            .map_or((0, 0), |f| (f.image.width, f.image.height));
        write_meta_and_map(dir, metas, &self.map, (w, h), self.camera)
    }

    /// Reads a log written by [`DriveLog::save`] (or by any recorder following the format).
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, DriveLogError> {
        let dir = dir.as_ref();
        let path = dir.join("drivelog.json");
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        let meta: Meta = serde_json::from_slice(&bytes).map_err(|source| DriveLogError::Json {
            path: path.clone(),
            source,
        })?;
        if meta.format != FORMAT {
            return Err(DriveLogError::UnsupportedFormat {
                path,
                found: meta.format,
            });
        }
        // The camera is checked before any frame is opened.
        if let Some(camera) = &meta.camera.intrinsics {
            camera.validate().map_err(DriveLogError::CameraIntrinsics)?;
            if (camera.width, camera.height) != (meta.camera.width, meta.camera.height) {
                return Err(DriveLogError::CameraMeta {
                    path,
                    width: meta.camera.width,
                    height: meta.camera.height,
                    camera_width: camera.width,
                    camera_height: camera.height,
                });
            }
        }
        let path = dir.join("map.safetensors");
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|source| {
            DriveLogError::Safetensors {
                path: path.clone(),
                writing: false,
                source,
            }
        })?;
        let (w, h) = (meta.map.width, meta.map.height);
        let check = |name, t: &safetensors::tensor::TensorView<'_>, expected| {
            if t.dtype() != expected || t.shape() != [h, w] {
                return Err(DriveLogError::MapTensor {
                    path: path.clone(),
                    name,
                    dtype: t.dtype(),
                    shape: t.shape().to_vec(),
                    expected,
                    height: h,
                    width: w,
                });
            }
            Ok(())
        };
        let cost = st
            .tensor("cost")
            .map_err(|source| DriveLogError::MissingCost {
                path: path.clone(),
                source,
            })?;
        check("cost", &cost, safetensors::Dtype::F32)?;
        let cost: Vec<f32> = cost
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let cover = match st.tensor("cover") {
            Ok(t) => {
                check("cover", &t, safetensors::Dtype::U8)?;
                Some(t.data().to_vec())
            }
            Err(_) => None,
        };
        // Every frame's path is checked before any is opened.
        for (index, f) in meta.frames.iter().enumerate() {
            let inside = std::path::Path::new(&f.file)
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_)));
            if !inside || f.file.is_empty() {
                return Err(DriveLogError::FramePath {
                    path: dir.join("drivelog.json"),
                    index,
                    file: f.file.clone().into(),
                });
            }
        }
        let mut frames = Vec::with_capacity(meta.frames.len());
        for f in &meta.frames {
            let path = dir.join(&f.file);
            let img = image::open(&path)
                .map_err(|source| DriveLogError::FrameImage {
                    path: path.clone(),
                    writing: false,
                    source,
                })?
                .into_rgb8();
            let (iw, ih) = img.dimensions();
            if (iw, ih) != (meta.camera.width, meta.camera.height) {
                return Err(DriveLogError::FrameFileSize {
                    path,
                    width: iw,
                    height: ih,
                    camera_width: meta.camera.width,
                    camera_height: meta.camera.height,
                });
            }
            let image = RgbImage::new(iw, ih, img.into_raw())
                .map_err(|source| DriveLogError::FramePixels { path, source })?;
            frames.push(LoggedFrame {
                x: f.x,
                y: f.y,
                left_yaw: f.left_yaw,
                time_s: f.time_s,
                image,
            });
        }
        let log = DriveLog {
            frames,
            map: ObservedMap {
                width: w,
                height: h,
                resolution: meta.map.resolution,
                origin: CellIndex::new(meta.map.origin[0], meta.map.origin[1]),
                cost,
                cover,
                cover_names: meta.cover_names,
            },
            camera: meta.camera.intrinsics,
        };
        log.validate()?;
        Ok(log)
    }
}

/// `drivelog.json` and `map.safetensors` of a log whose frames are written.
fn write_meta_and_map(
    dir: &Path,
    metas: Vec<FrameMeta>,
    m: &ObservedMap,
    (w, h): (u32, u32),
    camera: Option<CameraIntrinsics>,
) -> Result<(), DriveLogError> {
    let meta = Meta {
        format: FORMAT.into(),
        map: MapMeta {
            width: m.width,
            height: m.height,
            resolution: m.resolution,
            origin: [m.origin.x, m.origin.y],
        },
        cover_names: m.cover_names.clone(),
        camera: CameraMeta {
            width: w,
            height: h,
            intrinsics: camera,
        },
        frames: metas,
    };
    let path = dir.join("drivelog.json");
    let json = serde_json::to_vec_pretty(&meta).expect("metadata serialises");
    std::fs::write(&path, json).map_err(io(&path))?;

    let cost_bytes: Vec<u8> = m.cost.iter().flat_map(|c| c.to_le_bytes()).collect();
    let shape = vec![m.height, m.width];
    let mut tensors: HashMap<String, safetensors::tensor::TensorView<'_>> = HashMap::new();
    tensors.insert(
        "cost".into(),
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), &cost_bytes)
            .expect("shape matches the data"),
    );
    if let Some(cover) = &m.cover {
        tensors.insert(
            "cover".into(),
            safetensors::tensor::TensorView::new(safetensors::Dtype::U8, shape, cover)
                .expect("shape matches the data"),
        );
    }
    let path = dir.join("map.safetensors");
    safetensors::serialize_to_file(tensors, None, &path).map_err(|source| {
        DriveLogError::Safetensors {
            path: path.clone(),
            writing: true,
            source,
        }
    })
}

/// Writes a drive log frame by frame, each PNG as it comes (a recorder or an importer that
/// streams keeps no frame in memory), then the map and `drivelog.json`: the same files
/// [`DriveLog::save`] writes.
#[derive(Debug)]
pub struct DriveLogWriter {
    dir: PathBuf,
    frames: Vec<FrameMeta>,
    size: Option<(u32, u32)>,
}

impl DriveLogWriter {
    /// Creates `dir` and `dir/frames`.
    pub fn create(dir: impl AsRef<Path>) -> Result<Self, DriveLogError> {
        let dir = dir.as_ref().to_path_buf();
        let frames_dir = dir.join("frames");
        std::fs::create_dir_all(&frames_dir).map_err(io(&frames_dir))?;
        Ok(Self {
            dir,
            frames: Vec::new(),
            size: None,
        })
    }

    /// Frames written so far.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether no frame was written yet.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Writes the next frame (checked as [`DriveLog::validate`] checks frames).
    pub fn push(&mut self, f: &LoggedFrame) -> Result<(), DriveLogError> {
        let index = self.frames.len();
        if !(f.x.is_finite() && f.y.is_finite() && f.left_yaw.is_finite()) {
            return Err(DriveLogError::FramePose {
                index,
                x: f.x,
                y: f.y,
                left_yaw: f.left_yaw,
            });
        }
        let (fw, fh) = self.size.unwrap_or((f.image.width, f.image.height));
        if (f.image.width, f.image.height) != (fw, fh)
            || f.image.data.len() != f.image.width as usize * f.image.height as usize * 3
        {
            return Err(DriveLogError::FrameSize {
                index,
                width: f.image.width,
                height: f.image.height,
                len: f.image.data.len(),
                first_width: fw,
                first_height: fh,
            });
        }
        self.size = Some((fw, fh));
        let file = format!("frames/{index:06}.png");
        let path = self.dir.join(&file);
        image::save_buffer(
            &path,
            &f.image.data,
            f.image.width,
            f.image.height,
            image::ColorType::Rgb8,
        )
        .map_err(|source| DriveLogError::FrameImage {
            path: path.clone(),
            writing: true,
            source,
        })?;
        self.frames.push(FrameMeta {
            file,
            x: f.x,
            y: f.y,
            left_yaw: f.left_yaw,
            time_s: f.time_s,
        });
        Ok(())
    }

    /// Writes the map and the metadata; the log then loads as a [`DriveLog`]. The map and
    /// camera are checked as [`DriveLog::validate`] checks them.
    pub fn finish(
        self,
        map: &ObservedMap,
        camera: Option<CameraIntrinsics>,
    ) -> Result<(), DriveLogError> {
        DriveLog {
            frames: Vec::new(),
            map: map.clone(),
            camera,
        }
        .validate()?;
        let (w, h) = self.size.unwrap_or((0, 0));
        if let (Some(c), Some(_)) = (&camera, self.size)
            && (c.width, c.height) != (w, h)
        {
            return Err(DriveLogError::CameraSize {
                index: 0,
                width: w,
                height: h,
                camera_width: c.width,
                camera_height: c.height,
            });
        }
        write_meta_and_map(&self.dir, self.frames, map, (w, h), camera)
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> DriveLogError + '_ {
    move |source| DriveLogError::Io {
        path: path.to_path_buf(),
        error: source,
    }
}
