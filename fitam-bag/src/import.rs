//! `fitam import`: a rosbag2 MCAP streamed into a drive log's frames and hindsight map.
//!
//! One pass over the bag in file order. `/tf_static`, `/tf` and the pose topic feed a
//! transform tree ([`TfTree`]: stamped edges kept for `tf_window_s`). Each image is decoded,
//! cropped to the camera mapping ([`crate::camera`]) and queued with its stamp; each local
//! costmap is queued likewise. The queue's head is resolved as soon as the transforms at its
//! stamp are known — the camera's pose in the world frame interpolated within `max_gap_s`
//! (linear position, shortest-arc rotation) — and handed on (a frame to the sink, written as it
//! streams; a grid into the [`Accumulator`]). An item is given up (skipped and counted) once
//! the bag's stamps have moved more than `max_gap_s` past it without the transforms it needs,
//! or when `max_pending` items wait. Memory: the queue, the transform window and the map's
//! observed tiles; never the bag.
//!
//! Drive time: `time_s` of a frame is its stamp minus the first image's stamp on the camera
//! topic, in whole nanoseconds, divided by 1e9.

use std::collections::BTreeMap;
use std::collections::VecDeque;
use std::io::Read;

use fitam_core::camera::CameraIntrinsics;
use serde::{Deserialize, Serialize};

use crate::camera::{self, CameraError, CameraKind, CameraMapping, ImageError, Rgb};
use crate::grid::{Accumulator, GridError, LocalGrid, Map, MapBounds, OccupancyMapping};
use crate::msgs::{self, CdrError};
use crate::schema::names;
use crate::tf::{Lookup, LookupError, Rigid, TfTree};

/// Channel metadata keys fitam's exporter writes on the costmap channel (read when the
/// configuration leaves them out).
pub mod metadata {
    /// JSON list of cover class names of the `cover` layer.
    pub const COVER_NAMES: &str = "fitam.cover_names";
    /// Name of the GridMap layer with cover class ids.
    pub const COVER_LAYER: &str = "fitam.cover_layer";
    /// JSON [`MapBounds`](crate::grid::MapBounds) of the drive's map.
    pub const MAP_BOUNDS: &str = "fitam.map_bounds";
}

/// Where the robot's pose comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum PoseSource {
    /// `nav_msgs/Odometry`: `child_frame_id` placed in `header.frame_id` (the world frame
    /// unless `world_frame` says otherwise).
    Odometry {
        /// Topic.
        topic: String,
    },
    /// `geometry_msgs/PoseStamped`: `base_frame` placed in `header.frame_id`.
    PoseStamped {
        /// Topic.
        topic: String,
        /// The frame the pose places.
        base_frame: String,
    },
    /// The `/tf` chain alone from `world_frame` down to `base_frame` (and on to the camera).
    Tf {
        /// The robot's base frame.
        base_frame: String,
    },
}

/// The camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// `sensor_msgs/Image` or `sensor_msgs/CompressedImage` topic.
    pub image_topic: String,
    /// `sensor_msgs/CameraInfo` topic (unused when `intrinsics` is given).
    pub info_topic: String,
    /// Which model the CameraInfo describes.
    pub model: CameraKind,
    /// Intrinsics to use instead of the CameraInfo (then frames are not cropped; the images
    /// must be this size).
    pub intrinsics: Option<CameraIntrinsics>,
    /// The camera's frame, instead of the images' `header.frame_id`.
    pub frame: Option<String>,
    /// The camera frame's viewing axis: `z` (a ROS optical frame: z forward, x right, y
    /// down, as sensor_msgs/Image prescribes) or `x` (a body frame).
    pub axis: CameraAxis,
    /// Camera height above the ground, metres; default: the camera frame's height above the
    /// base frame (`/tf_static`).
    pub camera_height: Option<f32>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            image_topic: "/camera/image_raw".into(),
            info_topic: "/camera/camera_info".into(),
            model: CameraKind::Auto,
            intrinsics: None,
            frame: None,
            axis: CameraAxis::Z,
            camera_height: None,
        }
    }
}

/// A camera frame's viewing axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraAxis {
    /// +z (ROS optical frames).
    Z,
    /// +x (ROS body frames).
    X,
}

/// The local costmap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CostmapConfig {
    /// `nav_msgs/OccupancyGrid` or `grid_map_msgs/GridMap` topic.
    pub topic: String,
    /// Nav2 byte → s/m mapping (OccupancyGrid).
    pub occupancy: OccupancyMapping,
    /// GridMap layer with the cost in s/m (NaN unobserved).
    pub layer: String,
    /// GridMap layer with cover class ids, and the classes' names (default: from the channel's
    /// fitam metadata, else none).
    pub cover_layer: Option<String>,
    /// Names of the cover classes (ids index this list).
    pub cover_names: Option<Vec<String>>,
    /// Map cell edge, metres (default: the first costmap's resolution).
    pub resolution: Option<f32>,
    /// Fixed map extent (default: the channel's fitam metadata, else the observed cells'
    /// bounding box).
    pub bounds: Option<MapBounds>,
}

impl Default for CostmapConfig {
    fn default() -> Self {
        Self {
            topic: "/local_costmap/costmap".into(),
            occupancy: OccupancyMapping::default(),
            layer: "cost".into(),
            cover_layer: None,
            cover_names: None,
            resolution: None,
            bounds: None,
        }
    }
}

/// What `fitam import` reads from a bag, and how (`fitam check-config --kind import`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImportConfig {
    /// The camera.
    pub camera: CameraConfig,
    /// The pose.
    pub pose: PoseSource,
    /// The world frame (default: the pose topic's `header.frame_id`; required for `tf`).
    pub world_frame: Option<String>,
    /// `tf2_msgs/TFMessage` topic of stamped transforms.
    pub tf_topic: String,
    /// `tf2_msgs/TFMessage` topic of fixed transforms.
    pub tf_static_topic: String,
    /// The local costmap.
    pub costmap: CostmapConfig,
    /// Largest gap between two transforms a stamp is interpolated across, seconds.
    pub max_gap_s: f64,
    /// How long stamped transforms are kept behind the newest, seconds (≥ `max_gap_s`).
    pub tf_window_s: f64,
    /// Most images and costmaps waiting for their transforms (bounds memory).
    pub max_pending: usize,
}

impl Default for ImportConfig {
    fn default() -> Self {
        Self {
            camera: CameraConfig::default(),
            pose: PoseSource::Odometry {
                topic: "/odom".into(),
            },
            world_frame: None,
            tf_topic: "/tf".into(),
            tf_static_topic: "/tf_static".into(),
            costmap: CostmapConfig::default(),
            max_gap_s: 0.2,
            tf_window_s: 10.0,
            max_pending: 64,
        }
    }
}

/// An [`ImportConfig`] field outside its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("import config: {field} = {value}")]
pub struct ImportConfigError {
    /// The field, e.g. `max_gap_s`.
    pub field: &'static str,
    /// Its value and what it must be.
    pub value: String,
}

impl ImportConfig {
    /// Checks every field; names the first bad one.
    pub fn validate(&self) -> Result<(), ImportConfigError> {
        let bad = |field, value: String| Err(ImportConfigError { field, value });
        let topic = |field, t: &str| {
            if t.is_empty() {
                bad(field, "\"\" (a topic is needed)".into())
            } else {
                Ok(())
            }
        };
        topic("camera.image_topic", &self.camera.image_topic)?;
        topic("tf_topic", &self.tf_topic)?;
        topic("tf_static_topic", &self.tf_static_topic)?;
        topic("costmap.topic", &self.costmap.topic)?;
        if self.camera.intrinsics.is_none() {
            topic("camera.info_topic", &self.camera.info_topic)?;
        }
        if let Some(c) = &self.camera.intrinsics {
            c.validate().map_err(|e| ImportConfigError {
                field: "camera.intrinsics",
                value: e.to_string(),
            })?;
        }
        if let Some(h) = self.camera.camera_height
            && !(h > 0.0 && h <= 100.0)
        {
            return bad(
                "camera.camera_height",
                format!("{h} (must be in (0, 100] m)"),
            );
        }
        match &self.pose {
            PoseSource::Odometry { topic: t } => topic("pose.odometry.topic", t)?,
            PoseSource::PoseStamped {
                topic: t,
                base_frame,
            } => {
                topic("pose.pose_stamped.topic", t)?;
                if base_frame.is_empty() {
                    return bad("pose.pose_stamped.base_frame", "\"\"".into());
                }
            }
            PoseSource::Tf { base_frame } => {
                if base_frame.is_empty() {
                    return bad("pose.tf.base_frame", "\"\"".into());
                }
                if self.world_frame.as_deref().is_none_or(str::is_empty) {
                    return bad(
                        "world_frame",
                        "none (required with the tf pose source)".into(),
                    );
                }
            }
        }
        self.costmap
            .occupancy
            .validate()
            .map_err(|(field, value)| ImportConfigError { field, value })?;
        if self.costmap.layer.is_empty() {
            return bad("costmap.layer", "\"\"".into());
        }
        if let Some(r) = self.costmap.resolution
            && !(r.is_finite() && r > 0.0)
        {
            return bad("costmap.resolution", format!("{r} (must be > 0)"));
        }
        if let Some(b) = &self.costmap.bounds
            && (b.width == 0
                || b.height == 0
                || b.width
                    .checked_mul(b.height)
                    .is_none_or(|n| n > crate::grid::MAX_MAP_CELLS))
        {
            return bad(
                "costmap.bounds",
                format!(
                    "{} × {} cells (1..={} in all)",
                    b.width,
                    b.height,
                    crate::grid::MAX_MAP_CELLS
                ),
            );
        }
        if let Some(n) = &self.costmap.cover_names
            && n.len() > 255
        {
            return bad(
                "costmap.cover_names",
                format!("{} names (at most 255)", n.len()),
            );
        }
        if !(self.max_gap_s.is_finite() && self.max_gap_s > 0.0 && self.max_gap_s <= 3600.0) {
            return bad(
                "max_gap_s",
                format!("{} (must be in (0, 3600] s)", self.max_gap_s),
            );
        }
        if !(self.tf_window_s.is_finite()
            && self.tf_window_s >= self.max_gap_s
            && self.tf_window_s <= 36_000.0)
        {
            return bad(
                "tf_window_s",
                format!("{} (must be in [max_gap_s, 36000] s)", self.tf_window_s),
            );
        }
        if !(1..=100_000).contains(&self.max_pending) {
            return bad(
                "max_pending",
                format!("{} (must be in 1..=100000)", self.max_pending),
            );
        }
        Ok(())
    }

    fn pose_topic(&self) -> Option<&str> {
        match &self.pose {
            PoseSource::Odometry { topic } | PoseSource::PoseStamped { topic, .. } => Some(topic),
            PoseSource::Tf { .. } => None,
        }
    }
}

/// What was wrong with one message.
#[derive(Debug, thiserror::Error)]
pub enum MessageProblem {
    /// The bytes are not the schema's CDR.
    #[error("undecodable CDR")]
    Cdr(#[source] CdrError),
    /// An image that does not become RGB8.
    #[error("image")]
    Image(#[source] ImageError),
    /// The CameraInfo cannot be mapped to fitam's camera.
    #[error("camera info")]
    Camera(#[source] CameraError),
    /// An image before any CameraInfo (and no intrinsics configured).
    #[error("no CameraInfo on `{0}` yet (or configure camera.intrinsics)")]
    NoCameraInfo(String),
    /// The image is not the size the camera mapping expects.
    #[error("image is {0} × {1}, the camera is {2} × {3}")]
    ImageSize(u32, u32, u32, u32),
    /// The transforms at the stamp are not known.
    #[error("pose")]
    Lookup(#[source] LookupError),
    /// A local costmap that cannot be used.
    #[error("costmap")]
    Grid(#[source] GridError),
    /// No world frame is known yet (no pose message so far).
    #[error("no world frame yet (no message on the pose topic before this one)")]
    NoWorldFrame,
    /// The camera's height above the base cannot be found.
    #[error("camera height: no `{base}` → `{camera}` transform (configure camera.camera_height)")]
    CameraHeight {
        /// Base frame.
        base: String,
        /// Camera frame.
        camera: String,
    },
    /// A position too far out for `f32` metres, or not finite.
    #[error("pose ({0}, {1}) is not finite")]
    Pose(f64, f64),
}

impl MessageProblem {
    /// A short tag counting problems of the same kind.
    pub fn kind(&self) -> &'static str {
        match self {
            MessageProblem::Cdr(_) => "undecodable CDR",
            MessageProblem::Image(ImageError::Encoding(_) | ImageError::Format(_)) => {
                "unknown image encoding"
            }
            MessageProblem::Image(_) => "bad image",
            MessageProblem::Camera(_) => "unusable camera info",
            MessageProblem::NoCameraInfo(_) => "no camera info yet",
            MessageProblem::ImageSize(..) => "image size differs from the camera",
            MessageProblem::Lookup(LookupError::NoPoseWithinGap { .. }) => "no pose within the gap",
            MessageProblem::Lookup(LookupError::MissingFrame { .. }) => "missing frame in /tf",
            MessageProblem::Lookup(_) => "transform tree",
            MessageProblem::Grid(_) => "unusable costmap",
            MessageProblem::NoWorldFrame => "no world frame yet",
            MessageProblem::CameraHeight { .. } => "camera height unknown",
            MessageProblem::Pose(..) => "pose not finite",
        }
    }
}

/// One bad message: which topic, which of its messages, what was wrong.
#[derive(Debug, thiserror::Error)]
#[error("topic `{topic}`, message {index} (stamp {stamp_ns} ns)")]
pub struct MessageError {
    /// Topic.
    pub topic: String,
    /// Index of the message among the topic's messages (0-based, file order).
    pub index: u64,
    /// Its header stamp (0 when it did not decode).
    pub stamp_ns: u64,
    /// What was wrong.
    #[source]
    pub problem: MessageProblem,
}

/// Why an import stopped.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] ImportConfigError),
    /// The bag's bytes are not a readable MCAP (bad magic, a truncated chunk or record, a bad
    /// CRC, a decompression failure), at the given message.
    #[error("bag unreadable after {messages} messages")]
    Mcap {
        /// Messages read before.
        messages: u64,
        /// Cause.
        #[source]
        source: mcap::McapError,
    },
    /// A configured topic's schema is not the message fitam reads there.
    #[error(
        "topic `{topic}` has schema `{found}` (encoding `{schema_encoding}`), expected {expected}"
    )]
    Schema {
        /// Topic.
        topic: String,
        /// Its schema name.
        found: String,
        /// Its schema encoding.
        schema_encoding: String,
        /// What fitam reads there.
        expected: String,
    },
    /// A configured topic's messages are not CDR.
    #[error("topic `{topic}` has message encoding `{found}`, expected `cdr`")]
    Encoding {
        /// Topic.
        topic: String,
        /// Its message encoding.
        found: String,
    },
    /// A bad message, with `--strict`.
    #[error("bad message (strict)")]
    Message(#[source] Box<MessageError>),
    /// The frame sink failed (e.g. writing a PNG).
    #[error("writing frame {frame}")]
    Sink {
        /// Frame index.
        frame: usize,
        /// Cause.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The accumulated map cannot be built.
    #[error("map")]
    Map(#[source] GridError),
    /// No image of the camera topic could be imported.
    #[error("no frame imported from `{0}`")]
    NoFrames(String),
    /// The configured topics are not in the bag.
    #[error("topic `{0}` is not in the bag")]
    MissingTopic(String),
}

/// One imported frame, in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Camera position, metres east.
    pub x: f32,
    /// Metres north.
    pub y: f32,
    /// Yaw of column 0.
    pub left_yaw: f32,
    /// Drive time, seconds.
    pub time_s: f64,
    /// The (cropped) image.
    pub image: Rgb,
}

/// What an import read, used and skipped.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImportReport {
    /// Messages read per topic.
    pub messages: BTreeMap<String, u64>,
    /// Frames handed to the sink.
    pub frames: usize,
    /// Costmaps accumulated.
    pub costmaps: usize,
    /// Observed cells written (counting rewrites).
    pub cells_written: u64,
    /// Observed cells outside fixed bounds.
    pub cells_outside: u64,
    /// Skipped messages per problem kind.
    pub skipped: BTreeMap<&'static str, u64>,
    /// The first error of each kind, in full.
    pub first_errors: BTreeMap<&'static str, String>,
    /// The read error that ended the bag early, if any (not `--strict`).
    pub truncated: Option<String>,
}

/// The result of an import (frames went to the sink).
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// The hindsight map.
    pub map: Map,
    /// Cover class names of `map.cover`.
    pub cover_names: Vec<String>,
    /// The frames' camera.
    pub camera: CameraIntrinsics,
    /// What happened.
    pub report: ImportReport,
}

enum ItemKind {
    Frame {
        image: Rgb,
        camera_frame: String,
        intrinsics: CameraIntrinsics,
    },
    Grid(LocalGrid),
}

struct Item {
    topic: String,
    index: u64,
    stamp_ns: u64,
    kind: ItemKind,
}

/// Counts bytes read, for progress.
struct Counting<R> {
    inner: R,
    bytes: std::rc::Rc<std::cell::Cell<u64>>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.bytes.set(self.bytes.get() + n as u64);
        Ok(n)
    }
}

/// Which role a topic plays.
#[derive(Clone, Copy, PartialEq)]
enum Role {
    Image,
    CompressedImage,
    CameraInfo,
    Odometry,
    PoseStamped,
    Tf,
    TfStatic,
    Occupancy,
    GridMap,
    Other,
}

struct Importer<'a> {
    cfg: &'a ImportConfig,
    strict: bool,
    tf: TfTree,
    max_gap_ns: u64,
    world: Option<String>,
    base: Option<String>,
    mapping: Option<CameraMapping>,
    camera: Option<CameraIntrinsics>,
    first_image_ns: Option<u64>,
    pending: VecDeque<Item>,
    newest_item_ns: u64,
    acc: Option<Accumulator>,
    cover_layer: Option<String>,
    cover_names: Vec<String>,
    bounds: Option<MapBounds>,
    report: ImportReport,
    roles: BTreeMap<u16, Role>,
}

/// Imports a bag from `reader` (streamed in file order): frames go to `sink` as they are
/// resolved, `progress(messages, bytes)` is called after every message.
pub fn import<R: Read, E: Into<Box<dyn std::error::Error + Send + Sync>>>(
    reader: R,
    cfg: &ImportConfig,
    strict: bool,
    mut sink: impl FnMut(Frame) -> Result<(), E>,
    mut progress: impl FnMut(u64, u64),
) -> Result<Imported, ImportError> {
    cfg.validate()?;
    let bytes = std::rc::Rc::new(std::cell::Cell::new(0u64));
    let mut counting = Counting {
        inner: reader,
        bytes: bytes.clone(),
    };
    let mut me = Importer {
        cfg,
        strict,
        tf: TfTree::new((cfg.max_gap_s * 1e9) as u64, (cfg.tf_window_s * 1e9) as u64),
        max_gap_ns: (cfg.max_gap_s * 1e9) as u64,
        world: cfg.world_frame.clone(),
        base: match &cfg.pose {
            PoseSource::Odometry { .. } => None,
            PoseSource::PoseStamped { base_frame, .. } | PoseSource::Tf { base_frame } => {
                Some(base_frame.clone())
            }
        },
        mapping: None,
        camera: None,
        first_image_ns: None,
        pending: VecDeque::new(),
        newest_item_ns: 0,
        acc: None,
        cover_layer: cfg.costmap.cover_layer.clone(),
        cover_names: cfg.costmap.cover_names.clone().unwrap_or_default(),
        bounds: cfg.costmap.bounds,
        report: ImportReport::default(),
        roles: BTreeMap::new(),
    };
    let mut total = 0u64;
    let mut stream = crate::message_reader(&mut counting);
    loop {
        let Some(next) = crate::next_message(&mut stream) else {
            break;
        };
        let msg = match next {
            Ok(m) => m,
            Err(source) => {
                let e = ImportError::Mcap {
                    messages: total,
                    source,
                };
                if strict {
                    return Err(e);
                }
                me.report.truncated = Some(anyhow_like(&e));
                break;
            }
        };
        total += 1;
        me.message(&msg)?;
        me.drain(false, &mut sink)?;
        progress(total, bytes.get());
    }
    me.drain(true, &mut sink)?;
    for t in [cfg.camera.image_topic.as_str(), cfg.costmap.topic.as_str()] {
        if !me.report.messages.contains_key(t) {
            return Err(ImportError::MissingTopic(t.into()));
        }
    }
    if let Some(t) = cfg.pose_topic()
        && !me.report.messages.contains_key(t)
    {
        return Err(ImportError::MissingTopic(t.into()));
    }
    let camera = match me.camera {
        Some(c) if me.report.frames > 0 => c,
        _ => return Err(ImportError::NoFrames(cfg.camera.image_topic.clone())),
    };
    let acc = me.acc.take().unwrap_or_else(|| {
        Accumulator::new(cfg.costmap.resolution.unwrap_or(1.0) as f64, me.bounds, 0)
    });
    me.report.cells_outside = acc.cells_outside;
    let map = acc.finish().map_err(ImportError::Map)?;
    let cover_names = if map.cover.is_some() {
        me.cover_names.clone()
    } else {
        Vec::new()
    };
    Ok(Imported {
        map,
        cover_names,
        camera,
        report: me.report,
    })
}

fn anyhow_like(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

impl Importer<'_> {
    fn role(&mut self, channel: &mcap::Channel<'_>) -> Result<Role, ImportError> {
        if let Some(&r) = self.roles.get(&channel.id) {
            return Ok(r);
        }
        let cfg = self.cfg;
        let topic = channel.topic.as_str();
        let expect: &[(&str, Role)] = if topic == cfg.camera.image_topic {
            &[
                (names::IMAGE, Role::Image),
                (names::COMPRESSED_IMAGE, Role::CompressedImage),
            ]
        } else if topic == cfg.camera.info_topic && cfg.camera.intrinsics.is_none() {
            &[(names::CAMERA_INFO, Role::CameraInfo)]
        } else if Some(topic) == cfg.pose_topic() {
            match cfg.pose {
                PoseSource::Odometry { .. } => &[(names::ODOMETRY, Role::Odometry)],
                _ => &[(names::POSE_STAMPED, Role::PoseStamped)],
            }
        } else if topic == cfg.tf_topic {
            &[(names::TF_MESSAGE, Role::Tf)]
        } else if topic == cfg.tf_static_topic {
            &[(names::TF_MESSAGE, Role::TfStatic)]
        } else if topic == cfg.costmap.topic {
            &[
                (names::OCCUPANCY_GRID, Role::Occupancy),
                (names::GRID_MAP, Role::GridMap),
            ]
        } else {
            &[]
        };
        let role = if expect.is_empty() {
            Role::Other
        } else {
            let (name, enc) = channel
                .schema
                .as_ref()
                .map_or(("", ""), |s| (s.name.as_str(), s.encoding.as_str()));
            let Some(&(_, role)) = expect
                .iter()
                .find(|(n, _)| crate::schema::short_name(n) == crate::schema::short_name(name))
            else {
                return Err(ImportError::Schema {
                    topic: topic.into(),
                    found: name.into(),
                    schema_encoding: enc.into(),
                    expected: expect
                        .iter()
                        .map(|(n, _)| *n)
                        .collect::<Vec<_>>()
                        .join(" or "),
                });
            };
            if channel.message_encoding != "cdr" {
                return Err(ImportError::Encoding {
                    topic: topic.into(),
                    found: channel.message_encoding.clone(),
                });
            }
            if matches!(role, Role::Occupancy | Role::GridMap) {
                let md = &channel.metadata;
                if self.cover_layer.is_none() {
                    self.cover_layer = md.get(metadata::COVER_LAYER).cloned();
                }
                if cfg.costmap.cover_names.is_none()
                    && let Some(n) = md.get(metadata::COVER_NAMES)
                {
                    self.cover_names = serde_json::from_str::<Vec<String>>(n)
                        .unwrap_or_default()
                        .into_iter()
                        .take(255)
                        .collect();
                }
                if self.bounds.is_none()
                    && let Some(b) = md.get(metadata::MAP_BOUNDS)
                {
                    self.bounds = serde_json::from_str::<MapBounds>(b).ok().filter(|b| {
                        b.width > 0
                            && b.height > 0
                            && b.width
                                .checked_mul(b.height)
                                .is_some_and(|n| n <= crate::grid::MAX_MAP_CELLS)
                    });
                }
            }
            role
        };
        self.roles.insert(channel.id, role);
        Ok(role)
    }

    fn skip(&mut self, e: MessageError) -> Result<(), ImportError> {
        if self.strict {
            return Err(ImportError::Message(Box::new(e)));
        }
        let kind = e.problem.kind();
        *self.report.skipped.entry(kind).or_default() += 1;
        self.report
            .first_errors
            .entry(kind)
            .or_insert_with(|| anyhow_like(&e));
        Ok(())
    }

    fn message(&mut self, msg: &mcap::Message<'_>) -> Result<(), ImportError> {
        let role = self.role(&msg.channel)?;
        let topic = msg.channel.topic.clone();
        let index = {
            let n = self.report.messages.entry(topic.clone()).or_default();
            *n += 1;
            *n - 1
        };
        if role == Role::Other {
            return Ok(());
        }
        match self.decode(role, &msg.data, &topic, index) {
            Ok(()) => Ok(()),
            Err((stamp_ns, problem)) => self.skip(MessageError {
                topic,
                index,
                stamp_ns,
                problem,
            }),
        }
    }

    fn decode(
        &mut self,
        role: Role,
        data: &[u8],
        topic: &str,
        index: u64,
    ) -> Result<(), (u64, MessageProblem)> {
        let cdr = |e| (0, MessageProblem::Cdr(e));
        match role {
            Role::Tf | Role::TfStatic => {
                let m: msgs::TfMessage = msgs::decode(data).map_err(cdr)?;
                let own = match (&self.cfg.pose, &self.base) {
                    (PoseSource::Tf { .. }, _) => None,
                    (_, b) => b.clone(),
                };
                for t in &m.transforms {
                    let r = Rigid::from_msg(&t.transform);
                    if !r.is_finite() {
                        continue;
                    }
                    if role == Role::TfStatic {
                        self.tf.set_static(&t.header.frame_id, &t.child_frame_id, r);
                    } else if own.as_deref() != Some(t.child_frame_id.as_str()) {
                        // The pose topic is authoritative for the base frame's edge.
                        self.tf.add(
                            &t.header.frame_id,
                            &t.child_frame_id,
                            t.header.stamp.to_ns(),
                            r,
                        );
                    }
                }
            }
            Role::Odometry => {
                let m: msgs::Odometry = msgs::decode(data).map_err(cdr)?;
                self.pose_sample(&m.header, &m.child_frame_id, &m.pose.pose);
            }
            Role::PoseStamped => {
                let m: msgs::PoseStamped = msgs::decode(data).map_err(cdr)?;
                let base = self.base.clone().unwrap_or_default();
                self.pose_sample(&m.header, &base, &m.pose);
            }
            Role::CameraInfo => {
                let m: msgs::CameraInfo = msgs::decode(data).map_err(cdr)?;
                if self.mapping.is_none() {
                    // The height is settled at the first frame; 1 m stands in until then.
                    let mapping = camera::from_camera_info(&m, self.cfg.camera.model, 1.0)
                        .map_err(|e| (m.header.stamp.to_ns(), MessageProblem::Camera(e)))?;
                    self.mapping = Some(mapping);
                }
            }
            Role::Image | Role::CompressedImage => {
                let (header, rgb) = if role == Role::Image {
                    let m: msgs::Image = msgs::decode(data).map_err(cdr)?;
                    let rgb = camera::raw_to_rgb(&m);
                    (m.header, rgb)
                } else {
                    let m: msgs::CompressedImage = msgs::decode(data).map_err(cdr)?;
                    let rgb = camera::compressed_to_rgb(&m);
                    (m.header, rgb)
                };
                let stamp = header.stamp.to_ns();
                self.first_image_ns.get_or_insert(stamp);
                let rgb = rgb.map_err(|e| (stamp, MessageProblem::Image(e)))?;
                let mapping = match (&self.cfg.camera.intrinsics, &self.mapping) {
                    (Some(c), _) => CameraMapping {
                        intrinsics: *c,
                        crop_left: 0,
                        source: (c.width, c.height),
                    },
                    (None, Some(m)) => *m,
                    (None, None) => {
                        return Err((
                            stamp,
                            MessageProblem::NoCameraInfo(self.cfg.camera.info_topic.clone()),
                        ));
                    }
                };
                if (rgb.width, rgb.height) != mapping.source {
                    return Err((
                        stamp,
                        MessageProblem::ImageSize(
                            rgb.width,
                            rgb.height,
                            mapping.source.0,
                            mapping.source.1,
                        ),
                    ));
                }
                let image = rgb.crop_columns(mapping.crop_left, mapping.intrinsics.width);
                let camera_frame = self.cfg.camera.frame.clone().unwrap_or(header.frame_id);
                self.push(Item {
                    topic: topic.into(),
                    index,
                    stamp_ns: stamp,
                    kind: ItemKind::Frame {
                        image,
                        camera_frame,
                        intrinsics: mapping.intrinsics,
                    },
                });
            }
            Role::Occupancy | Role::GridMap => {
                let grid = if role == Role::Occupancy {
                    let m: msgs::OccupancyGrid = msgs::decode(data).map_err(cdr)?;
                    LocalGrid::occupancy(&m, &self.cfg.costmap.occupancy)
                        .map_err(|e| (m.header.stamp.to_ns(), MessageProblem::Grid(e)))?
                } else {
                    let m: msgs::GridMap = msgs::decode(data).map_err(cdr)?;
                    LocalGrid::grid_map(&m, &self.cfg.costmap.layer, self.cover_layer.as_deref())
                        .map_err(|e| (m.header.stamp.to_ns(), MessageProblem::Grid(e)))?
                };
                if self.acc.is_none() {
                    let res = self
                        .cfg
                        .costmap
                        .resolution
                        .map_or(grid.resolution(), |r| r as f64);
                    let classes = if self.cover_layer.is_some() {
                        self.cover_names.len()
                    } else {
                        0
                    };
                    self.acc = Some(Accumulator::new(res, self.bounds, classes));
                }
                self.push(Item {
                    topic: topic.into(),
                    index,
                    stamp_ns: grid.stamp_ns,
                    kind: ItemKind::Grid(grid),
                });
            }
            Role::Other => {}
        }
        Ok(())
    }

    fn pose_sample(&mut self, header: &msgs::Header, child: &str, pose: &msgs::Pose) {
        if self.world.is_none() {
            self.world = Some(header.frame_id.clone());
        }
        if self.base.is_none() {
            self.base = Some(child.to_string());
        }
        let r = Rigid::from_pose(pose);
        if r.is_finite() {
            self.tf
                .add(&header.frame_id, child, header.stamp.to_ns(), r);
        }
    }

    fn push(&mut self, item: Item) {
        self.newest_item_ns = self.newest_item_ns.max(item.stamp_ns);
        self.pending.push_back(item);
    }

    /// Resolves queued items in order while their transforms are known (all of them, given up
    /// where unknown, when `end`).
    fn drain<E: Into<Box<dyn std::error::Error + Send + Sync>>>(
        &mut self,
        end: bool,
        sink: &mut impl FnMut(Frame) -> Result<(), E>,
    ) -> Result<(), ImportError> {
        while let Some(head) = self.pending.front() {
            let newest = self.tf.newest_ns().max(self.newest_item_ns);
            let give_up = end
                || self.pending.len() > self.cfg.max_pending
                || newest > head.stamp_ns.saturating_add(self.max_gap_ns);
            let target = match &head.kind {
                ItemKind::Frame { camera_frame, .. } => camera_frame.as_str(),
                ItemKind::Grid(g) => g.frame.as_str(),
            };
            let found = match &self.world {
                None if give_up => Err(MessageProblem::NoWorldFrame),
                None => return Ok(()),
                Some(world) => match self.tf.lookup(world, target, head.stamp_ns) {
                    Lookup::Found(t) => Ok(t),
                    Lookup::Pending(e) if give_up => Err(MessageProblem::Lookup(e)),
                    Lookup::Pending(_) => return Ok(()),
                    Lookup::Failed(e) => Err(MessageProblem::Lookup(e)),
                },
            };
            let item = self.pending.pop_front().expect("the head exists");
            let (topic, index, stamp_ns) = (item.topic, item.index, item.stamp_ns);
            match found.and_then(|t| self.resolve(stamp_ns, item.kind, t)) {
                Ok(Some(frame)) => {
                    sink(frame).map_err(|e| ImportError::Sink {
                        frame: self.report.frames,
                        source: e.into(),
                    })?;
                    self.report.frames += 1;
                }
                Ok(None) => {}
                Err(problem) => self.skip(MessageError {
                    topic,
                    index,
                    stamp_ns,
                    problem,
                })?,
            }
        }
        Ok(())
    }

    /// A frame with its pose, or a grid accumulated (None).
    fn resolve(
        &mut self,
        stamp_ns: u64,
        kind: ItemKind,
        t: Rigid,
    ) -> Result<Option<Frame>, MessageProblem> {
        match kind {
            ItemKind::Grid(grid) => {
                let acc = self.acc.as_mut().expect("created with the first grid");
                let n = acc.add(&grid, &t).map_err(MessageProblem::Grid)?;
                self.report.cells_written += n;
                self.report.costmaps += 1;
                Ok(None)
            }
            ItemKind::Frame {
                image,
                camera_frame,
                intrinsics,
            } => {
                let camera = match self.camera {
                    Some(c) => c,
                    None => {
                        let mut c = intrinsics;
                        if let Some(h) = self.cfg.camera.camera_height {
                            c.camera_height = h;
                        } else if self.cfg.camera.intrinsics.is_none() {
                            let base = self.base.clone().unwrap_or_default();
                            let mount = match self.tf.lookup(&base, &camera_frame, stamp_ns) {
                                Lookup::Found(m) => m,
                                _ => {
                                    return Err(MessageProblem::CameraHeight {
                                        base,
                                        camera: camera_frame,
                                    });
                                }
                            };
                            c.camera_height = mount.t[2] as f32;
                        }
                        c.validate()
                            .map_err(|e| MessageProblem::Camera(CameraError::Intrinsics(e)))?;
                        self.camera = Some(c);
                        c
                    }
                };
                let (x, y) = (t.t[0], t.t[1]);
                let (xf, yf) = (x as f32, y as f32);
                if !(xf.is_finite() && yf.is_finite()) {
                    return Err(MessageProblem::Pose(x, y));
                }
                let axis = match self.cfg.camera.axis {
                    CameraAxis::Z => 2,
                    CameraAxis::X => 0,
                };
                let yaw = t.axis_yaw(axis) as f32;
                let first = self.first_image_ns.unwrap_or(stamp_ns);
                Ok(Some(Frame {
                    x: xf,
                    y: yf,
                    left_yaw: camera.left_yaw(yaw),
                    time_s: (stamp_ns as i128 - first as i128) as f64 / 1e9,
                    image,
                }))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_is_validated_whole_naming_the_bad_field() {
        let cfg = ImportConfig::default();
        cfg.validate().unwrap();
        let json = serde_json::to_string(&cfg).unwrap();
        assert_eq!(serde_json::from_str::<ImportConfig>(&json).unwrap(), cfg);
        let unknown = r#"{"costmap": {"topic": "/c", "lyer": "cost"}}"#;
        assert!(serde_json::from_str::<ImportConfig>(unknown).is_err());
        let bad = ImportConfig {
            max_gap_s: -1.0,
            ..ImportConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field, "max_gap_s");
        let tf = ImportConfig {
            pose: PoseSource::Tf {
                base_frame: "base_link".into(),
            },
            ..ImportConfig::default()
        };
        assert_eq!(tf.validate().unwrap_err().field, "world_frame");
        let mut occ = ImportConfig::default();
        occ.costmap.occupancy.max_cost = 0.1;
        assert_eq!(occ.validate().unwrap_err().field, "occupancy.max_cost");
    }
}
