//! Import of hand-made bags: poses interpolated between odometry samples through the camera's
//! mount, raw and compressed images, an OccupancyGrid in the odometry frame placed in the world
//! by `/tf`, and what is skipped (and named) or fatal.

use std::collections::BTreeMap;
use std::io::Cursor;

use fitam_bag::import::{ImportConfig, ImportError, MessageProblem, PoseSource};
use fitam_bag::msgs::{self, Header, Time};
use fitam_bag::schema::{names, ros2msg_definition};
use fitam_bag::{Frame, Imported};
use fitam_core::camera::CameraModel;

struct Bag {
    w: mcap::Writer<Cursor<Vec<u8>>>,
    channels: BTreeMap<String, u16>,
    seq: u32,
}

impl Bag {
    fn new() -> Self {
        Self::chunked(4096)
    }

    fn chunked(chunk: u64) -> Self {
        Self {
            w: mcap::WriteOptions::new()
                .profile("ros2")
                .chunk_size(Some(chunk))
                .create(Cursor::new(Vec::new()))
                .unwrap(),
            channels: BTreeMap::new(),
            seq: 0,
        }
    }

    fn raw(&mut self, topic: &str, schema: &str, stamp_ns: u64, data: &[u8]) {
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let s = self
                    .w
                    .add_schema(
                        schema,
                        "ros2msg",
                        ros2msg_definition(schema).unwrap().as_bytes(),
                    )
                    .unwrap();
                let id = self
                    .w
                    .add_channel(s, topic, "cdr", &BTreeMap::new())
                    .unwrap();
                self.channels.insert(topic.into(), id);
                id
            }
        };
        self.seq += 1;
        self.w
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: self.seq,
                    log_time: stamp_ns,
                    publish_time: stamp_ns,
                },
                data,
            )
            .unwrap();
    }

    fn put<T: serde::Serialize>(&mut self, topic: &str, schema: &str, stamp_ns: u64, msg: &T) {
        self.raw(topic, schema, stamp_ns, &msgs::encode(msg));
    }

    fn finish(mut self) -> Vec<u8> {
        self.w.finish().unwrap();
        self.w.into_inner().into_inner()
    }
}

fn header(ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_ns(ns),
        frame_id: frame.into(),
    }
}

fn quat_yaw(yaw: f64) -> msgs::Quaternion {
    let (s, c) = (yaw / 2.0).sin_cos();
    msgs::Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

fn odom(ns: u64, x: f64, yaw: f64) -> msgs::Odometry {
    msgs::Odometry {
        header: header(ns, "odom"),
        child_frame_id: "base_link".into(),
        pose: msgs::PoseWithCovariance {
            pose: msgs::Pose {
                position: msgs::Vector3 { x, y: 0.0, z: 0.0 },
                orientation: quat_yaw(yaw),
            },
            ..Default::default()
        },
        ..Default::default()
    }
}

/// 8 × 4 bgr8 image whose pixel (r, c) is (c, r, 7) in RGB.
fn image(ns: u64) -> msgs::Image {
    let (w, h) = (8u32, 4u32);
    let mut data = Vec::new();
    for r in 0..h {
        for c in 0..w {
            data.extend_from_slice(&[7, r as u8, c as u8]);
        }
        data.extend_from_slice(&[0, 0]); // row padding
    }
    msgs::Image {
        header: header(ns, "cam_optical"),
        height: h,
        width: w,
        encoding: "bgr8".into(),
        is_bigendian: 0,
        step: w * 3 + 2,
        data,
    }
}

fn camera_info(ns: u64) -> msgs::CameraInfo {
    let mut i = fitam_bag::camera::to_camera_info(
        &fitam_core::camera::CameraIntrinsics {
            model: CameraModel::Forward { fov: 1.0 },
            width: 8,
            height: 4,
            vertical_fov: 0.3,
            pitch: 0.0,
            camera_height: 1.0,
        },
        header(ns, "cam_optical"),
    );
    // The principal point one column right of centre: columns 2..8 are kept.
    i.k[2] = 4.5;
    i
}

fn mount() -> msgs::TfMessage {
    msgs::TfMessage {
        transforms: vec![
            msgs::TransformStamped {
                header: header(0, "base_link"),
                child_frame_id: "cam_optical".into(),
                transform: msgs::Transform {
                    translation: msgs::Vector3 {
                        x: 0.5,
                        y: 0.0,
                        z: 1.25,
                    },
                    rotation: msgs::Quaternion {
                        x: -0.5,
                        y: 0.5,
                        z: -0.5,
                        w: 0.5,
                    },
                },
            },
            msgs::TransformStamped {
                header: header(0, "map"),
                child_frame_id: "odom".into(),
                transform: msgs::Transform {
                    translation: msgs::Vector3 {
                        x: 100.0,
                        y: 0.0,
                        z: 0.0,
                    },
                    rotation: msgs::Quaternion::default(),
                },
            },
        ],
    }
}

fn costmap(ns: u64) -> msgs::OccupancyGrid {
    msgs::OccupancyGrid {
        header: header(ns, "odom"),
        info: msgs::MapMetaData {
            resolution: 1.0,
            width: 2,
            height: 1,
            origin: msgs::Pose {
                position: msgs::Vector3 {
                    x: -0.5,
                    y: -0.5,
                    z: 0.0,
                },
                ..Default::default()
            },
            ..Default::default()
        },
        data: vec![0, 100],
    }
}

const S: u64 = 1_000_000_000;

fn config() -> ImportConfig {
    ImportConfig {
        world_frame: Some("map".into()),
        max_gap_s: 0.5,
        ..ImportConfig::default()
    }
}

fn run(
    bytes: Vec<u8>,
    cfg: &ImportConfig,
    strict: bool,
) -> Result<(Imported, Vec<Frame>), ImportError> {
    let mut frames = Vec::new();
    let imported = fitam_bag::import(
        Cursor::new(bytes),
        cfg,
        strict,
        |f| {
            frames.push(f);
            Ok::<(), std::io::Error>(())
        },
        |_, _| {},
    )?;
    Ok((imported, frames))
}

/// Odometry at 0, 0.2, 0.4 s; images at 0.1 s (between), 0.3 s (between), 2 s (beyond every
/// pose: skipped); the costmap at 0.2 s.
fn drive() -> Bag {
    drive_in(Bag::new(), true)
}

fn drive_in(mut b: Bag, beyond: bool) -> Bag {
    b.put("/tf_static", names::TF_MESSAGE, 0, &mount());
    b.put(
        "/camera/camera_info",
        names::CAMERA_INFO,
        0,
        &camera_info(0),
    );
    b.put("/odom", names::ODOMETRY, 0, &odom(0, 0.0, 0.0));
    b.put("/camera/image_raw", names::IMAGE, S / 10, &image(S / 10));
    b.put("/odom", names::ODOMETRY, S / 5, &odom(S / 5, 2.0, 0.4));
    b.put(
        "/local_costmap/costmap",
        names::OCCUPANCY_GRID,
        S / 5,
        &costmap(S / 5),
    );
    b.put(
        "/camera/image_raw",
        names::IMAGE,
        3 * S / 10,
        &image(3 * S / 10),
    );
    b.put(
        "/odom",
        names::ODOMETRY,
        2 * S / 5,
        &odom(2 * S / 5, 4.0, 0.4),
    );
    if beyond {
        b.put("/camera/image_raw", names::IMAGE, 2 * S, &image(2 * S));
    }
    b
}

#[test]
fn frames_are_interpolated_cropped_and_placed_through_the_mount() {
    let (imported, frames) = run(drive().finish(), &config(), false).unwrap();
    assert_eq!(frames.len(), 2, "{:?}", imported.report);
    // Halfway between x = 0 and 2 with yaw 0.2: the camera 0.5 m ahead, 100 m east of odom.
    let f = &frames[0];
    let (yaw, fov) = (
        0.2f64,
        match imported.camera.model {
            CameraModel::Forward { fov } => fov,
            m => panic!("{m:?}"),
        },
    );
    assert!(
        (f.x as f64 - (101.0 + 0.5 * yaw.cos())).abs() < 1e-5,
        "{f:?}"
    );
    assert!((f.y as f64 - 0.5 * yaw.sin()).abs() < 1e-5);
    assert!((f.left_yaw as f64 - (yaw + fov as f64 / 2.0)).abs() < 1e-6);
    assert_eq!(f.time_s, 0.0);
    assert!((frames[1].time_s - 0.2).abs() < 1e-12);
    // Principal point at continuous column 5 → columns 2..8 kept; bgr8 → rgb, padding dropped.
    assert_eq!((f.image.width, f.image.height), (6, 4));
    assert_eq!(imported.camera.width, 6);
    assert_eq!(&f.image.data[..3], &[2, 0, 7]);
    assert_eq!(&f.image.data[6 * 3 * 3..6 * 3 * 3 + 3], &[2, 3, 7]);
    assert!((fov as f64 - 2.0 * (3.0 / (4.0 / 0.5f64.tan())).atan()).abs() < 1e-6);
    // Camera height from the mount.
    assert_eq!(imported.camera.camera_height, 1.25);
    // The costmap at odom (0, 0) and (1, 0) is map (100, 0) and (101, 0): free and lethal.
    let m = &imported.map;
    assert_eq!((m.origin, m.width, m.height), ([100, 0], 2, 1));
    assert_eq!(m.cost, vec![0.2, f32::INFINITY]);
    // The image beyond every pose is skipped, counted and named.
    assert_eq!(
        imported.report.skipped.get("no pose within the gap"),
        Some(&1)
    );
    let first = &imported.report.first_errors["no pose within the gap"];
    assert!(
        first.contains("topic `/camera/image_raw`, message 2"),
        "{first}"
    );
    assert_eq!(imported.report.messages["/odom"], 3);
}

#[test]
fn strict_stops_at_the_first_bad_message() {
    let err = run(drive().finish(), &config(), true).unwrap_err();
    let ImportError::Message(e) = err else {
        panic!("{err:?}")
    };
    assert_eq!((e.topic.as_str(), e.index), ("/camera/image_raw", 2));
    assert!(matches!(e.problem, MessageProblem::Lookup(_)));
}

#[test]
fn bad_bytes_are_skipped_and_counted_a_wrong_schema_is_fatal() {
    let mut b = drive();
    b.raw("/camera/image_raw", names::IMAGE, 3 * S, &[0, 1, 0, 0, 9]);
    let mut rgb16 = image(3 * S);
    rgb16.encoding = "rgb16".into();
    b.put("/camera/image_raw", names::IMAGE, 3 * S, &rgb16);
    let (imported, frames) = run(b.finish(), &config(), false).unwrap();
    assert_eq!(frames.len(), 2);
    assert_eq!(imported.report.skipped.get("undecodable CDR"), Some(&1));
    assert_eq!(
        imported.report.skipped.get("unknown image encoding"),
        Some(&1)
    );
    let cdr = &imported.report.first_errors["undecodable CDR"];
    assert!(cdr.contains("message 3"), "{cdr}");

    let mut b = Bag::new();
    b.put("/camera/image_raw", names::ODOMETRY, 0, &odom(0, 0.0, 0.0));
    let err = run(b.finish(), &config(), false).unwrap_err();
    assert!(
        matches!(&err, ImportError::Schema { topic, found, .. } if topic == "/camera/image_raw" && found == names::ODOMETRY),
        "{err:?}"
    );
}

#[test]
fn a_truncated_bag_keeps_what_was_read_unless_strict() {
    let bytes = drive_in(Bag::chunked(64), false).finish();
    // Cut 20 bytes into the last chunk.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let last = summary
        .chunk_indexes
        .iter()
        .map(|c| c.chunk_start_offset)
        .max()
        .unwrap();
    assert!(summary.chunk_indexes.len() > 3);
    let cut = bytes[..last as usize + 20].to_vec();
    let (imported, frames) = run(cut.clone(), &config(), false).unwrap();
    let t = imported.report.truncated.as_deref().unwrap();
    assert!(t.contains("bag unreadable after"), "{t}");
    // The last odometry sample was in the cut chunk: the frame at 0.3 s has no later pose.
    assert_eq!(frames.len(), 1);
    assert_eq!(
        imported.report.skipped.get("no pose within the gap"),
        Some(&1)
    );
    assert!(matches!(
        run(cut, &config(), true),
        Err(ImportError::Mcap { .. })
    ));
}

#[test]
fn pose_stamped_and_compressed_images_import() {
    let mut b = Bag::new();
    b.put("/tf_static", names::TF_MESSAGE, 0, &mount());
    b.put(
        "/camera/camera_info",
        names::CAMERA_INFO,
        0,
        &camera_info(0),
    );
    let mut png = Vec::new();
    let raw = image(0);
    let rgb: Vec<u8> = fitam_bag::camera::raw_to_rgb(&raw).unwrap().data;
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut png),
        &rgb,
        8,
        4,
        image::ExtendedColorType::Rgb8,
    )
    .unwrap();
    for k in 0..3u64 {
        let pose = msgs::PoseStamped {
            header: header(k * S / 10, "odom"),
            pose: msgs::Pose {
                position: msgs::Vector3 {
                    x: k as f64,
                    y: 0.0,
                    z: 0.0,
                },
                orientation: quat_yaw(0.0),
            },
        };
        b.put("/pose", names::POSE_STAMPED, k * S / 10, &pose);
        b.put(
            "/local_costmap/costmap",
            names::OCCUPANCY_GRID,
            k * S / 10,
            &costmap(k * S / 10),
        );
        let img = msgs::CompressedImage {
            header: header(k * S / 10, "cam_optical"),
            format: "bgr8; png compressed rgb8".into(),
            data: png.clone(),
        };
        b.put(
            "/camera/image/compressed",
            names::COMPRESSED_IMAGE,
            k * S / 10,
            &img,
        );
    }
    let mut cfg = config();
    cfg.camera.image_topic = "/camera/image/compressed".into();
    cfg.pose = PoseSource::PoseStamped {
        topic: "/pose".into(),
        base_frame: "base_link".into(),
    };
    let (imported, frames) = run(b.finish(), &cfg, true).unwrap();
    assert_eq!(frames.len(), 3);
    assert_eq!(frames[2].x, 102.5);
    assert_eq!(&frames[0].image.data[..3], &[2, 0, 7]);
    assert_eq!(imported.report.costmaps, 3);
}

#[test]
fn a_forged_record_length_is_an_error_not_an_allocation() {
    // Found by the mcap_import fuzz target: a record header declaring ~7.6 EB.
    let bytes = include_bytes!("data/forged-record-length.mcap").to_vec();
    let (topics, err) = fitam_bag::list(Cursor::new(bytes.clone()));
    assert!(err.is_some(), "{topics:?}");
    assert!(run(bytes, &ImportConfig::default(), true).is_err());
}

#[test]
fn a_chunk_record_longer_than_its_chunk_is_an_error_not_a_panic() {
    // Found by the mcap_import fuzz target: mcap 0.26 subtracts the record's length from the
    // chunk's remaining bytes unchecked; fitam-bag turns the overflow panic into a read error.
    let bytes = include_bytes!("data/chunk-record-overflow.mcap").to_vec();
    let (_, err) = fitam_bag::list(Cursor::new(bytes.clone()));
    assert!(err.is_some());
    let _ = run(bytes, &ImportConfig::default(), false);
}
