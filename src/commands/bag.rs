//! `fitam import`: a robot's recorded drive (rosbag2 MCAP) into a drive log, or `--list` its
//! topics.

use std::io::BufReader;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use fitam_bag::import::{ImportConfig, PoseSource};
use fitam_core::CellIndex;
use fitam_learn::drivelog::{DriveLogWriter, LoggedFrame, ObservedMap, RgbImage};

use super::config::read_json;

#[derive(clap::Args)]
pub struct ImportArgs {
    /// The bag: a rosbag2 MCAP file (`ros2 bag record -s mcap`, the default since Iron).
    pub bag: PathBuf,
    /// Print the bag's topics (types, message counts, durations) and stop.
    #[arg(long)]
    pub list: bool,
    /// Output drive-log folder.
    #[arg(long, default_value = "out/imported")]
    pub out: PathBuf,
    /// Import configuration (JSON, see `fitam import-config`); the options below override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Image topic (sensor_msgs/Image or sensor_msgs/CompressedImage).
    #[arg(long)]
    pub image_topic: Option<String>,
    /// CameraInfo topic.
    #[arg(long)]
    pub camera_info_topic: Option<String>,
    /// Pose from this nav_msgs/Odometry topic.
    #[arg(long, conflicts_with_all = ["pose_topic", "tf_base_frame"])]
    pub odom_topic: Option<String>,
    /// Pose from this geometry_msgs/PoseStamped topic (placing `--base-frame`).
    #[arg(long, requires = "base_frame", conflicts_with = "tf_base_frame")]
    pub pose_topic: Option<String>,
    /// The frame a PoseStamped places.
    #[arg(long)]
    pub base_frame: Option<String>,
    /// Pose from the /tf chain: world frame (`--world-frame`) → this base frame → camera.
    #[arg(long)]
    pub tf_base_frame: Option<String>,
    /// World frame (default: the pose topic's header frame).
    #[arg(long)]
    pub world_frame: Option<String>,
    /// Local costmap topic (nav_msgs/OccupancyGrid or grid_map_msgs/GridMap).
    #[arg(long)]
    pub costmap_topic: Option<String>,
    /// Largest gap between poses a frame's stamp is interpolated across, seconds.
    #[arg(long)]
    pub max_gap: Option<f64>,
    /// Stop at the first bad message instead of skipping and counting it.
    #[arg(long)]
    pub strict: bool,
}

/// `fitam import-config`.
pub fn import_config() -> Result<()> {
    println!(
        "{}",
        serde_json::to_string_pretty(&ImportConfig::default())?
    );
    Ok(())
}

/// Reads and validates an import configuration (before any bag is opened).
pub fn load_import_config(path: &Path) -> Result<ImportConfig> {
    let cfg: ImportConfig = read_json(path, "import config")?;
    cfg.validate()
        .with_context(|| format!("invalid import config in {}", path.display()))?;
    Ok(cfg)
}

fn list(bag: &Path) -> Result<()> {
    let file =
        std::fs::File::open(bag).with_context(|| format!("cannot open {}", bag.display()))?;
    let (topics, err) = fitam_bag::list(BufReader::new(file));
    println!(
        "{:<32} {:<36} {:>8} {:>10} {:>8}",
        "topic", "type", "messages", "duration s", "rate Hz"
    );
    for t in &topics {
        let span = t.last_ns.saturating_sub(t.first_ns) as f64 * 1e-9;
        let rate = if span > 0.0 {
            (t.count - 1) as f64 / span
        } else {
            0.0
        };
        println!(
            "{:<32} {:<36} {:>8} {:>10.3} {:>8.2}",
            t.topic,
            format!("{} ({})", t.schema, t.encoding),
            t.count,
            span,
            rate
        );
    }
    if let (Some(first), Some(last)) = (
        topics.iter().map(|t| t.first_ns).min(),
        topics.iter().map(|t| t.last_ns).max(),
    ) {
        println!(
            "{} topics, {} messages over {:.3} s",
            topics.len(),
            topics.iter().map(|t| t.count).sum::<u64>(),
            last.saturating_sub(first) as f64 * 1e-9
        );
    }
    if let Some(e) = err {
        bail!(
            "{}: the bag ends in error after these messages: {e}",
            bag.display()
        );
    }
    Ok(())
}

/// `fitam import`.
pub fn import(args: ImportArgs) -> Result<()> {
    if args.list {
        return list(&args.bag);
    }
    let mut cfg = match &args.config {
        Some(p) => load_import_config(p)?,
        None => ImportConfig::default(),
    };
    if let Some(t) = args.image_topic {
        cfg.camera.image_topic = t;
    }
    if let Some(t) = args.camera_info_topic {
        cfg.camera.info_topic = t;
    }
    if let Some(topic) = args.odom_topic {
        cfg.pose = PoseSource::Odometry { topic };
    }
    if let (Some(topic), Some(base_frame)) = (args.pose_topic, args.base_frame.clone()) {
        cfg.pose = PoseSource::PoseStamped { topic, base_frame };
    }
    if let Some(base_frame) = args.tf_base_frame {
        cfg.pose = PoseSource::Tf { base_frame };
    }
    if let Some(w) = args.world_frame {
        cfg.world_frame = Some(w);
    }
    if let Some(t) = args.costmap_topic {
        cfg.costmap.topic = t;
    }
    if let Some(g) = args.max_gap {
        cfg.max_gap_s = g;
    }
    cfg.validate().context("invalid import options")?;

    let bag = &args.bag;
    let file =
        std::fs::File::open(bag).with_context(|| format!("cannot open {}", bag.display()))?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let bar = indicatif::ProgressBar::new(size);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "importing {bar:30} {bytes}/{total_bytes} {msg} ({elapsed})",
        )
        .expect("valid template"),
    );
    let mut writer = DriveLogWriter::create(&args.out)?;
    let imported = fitam_bag::import(
        BufReader::with_capacity(1 << 20, file),
        &cfg,
        args.strict,
        |f| {
            writer.push(&LoggedFrame {
                x: f.x,
                y: f.y,
                left_yaw: f.left_yaw,
                time_s: f.time_s,
                image: RgbImage {
                    width: f.image.width,
                    height: f.image.height,
                    data: f.image.data,
                },
            })
        },
        |messages, bytes| {
            if messages % 64 == 0 {
                bar.set_position(bytes);
                bar.set_message(format!("{messages} messages"));
            }
        },
    );
    bar.finish_and_clear();
    let imported = imported.with_context(|| format!("cannot import {}", bag.display()))?;
    let m = imported.map;
    let map = ObservedMap {
        width: m.width,
        height: m.height,
        resolution: m.resolution,
        origin: CellIndex::new(m.origin[0], m.origin[1]),
        cost: m.cost,
        cover: m.cover,
        cover_names: imported.cover_names,
    };
    let frames = writer.len();
    writer.finish(&map, Some(imported.camera))?;
    let r = &imported.report;
    for (topic, n) in &r.messages {
        log::debug!("{topic}: {n} messages");
    }
    println!(
        "{frames} frames ({} × {}, {:?}), {} costmaps into a {} × {} map of {} m cells ({:.1} % observed); drive log in {}",
        imported.camera.width,
        imported.camera.height,
        imported.camera.model,
        r.costmaps,
        map.width,
        map.height,
        map.resolution,
        100.0 * map.observed_fraction(),
        args.out.display()
    );
    for (kind, n) in &r.skipped {
        println!(
            "skipped {n} × {kind}; first: {}",
            r.first_errors.get(kind).map_or("", String::as_str)
        );
    }
    if r.cells_outside > 0 {
        println!(
            "{} observed cells fell outside the map's bounds",
            r.cells_outside
        );
    }
    if let Some(t) = &r.truncated {
        println!("the bag ended early: {t}");
    }
    Ok(())
}
