//! A simulated drive exported as a rosbag2 MCAP (`fitam collect --mcap`) and imported back
//! (`fitam import`): the same drive log, bit for bit, through either pose source; and training
//! on the imported log gives the same model weights as on the drive log itself.

use std::path::{Path, PathBuf};

use candle_core::Tensor;
use fitam::experiment::drive_log::{drive_log, write_mcap};
use fitam_bag::import::{ImportConfig, PoseSource};
use fitam_core::CellIndex;
use fitam_core::config::FitamConfig;
use fitam_learn::drivelog::{DriveLog, DriveLogWriter, LoggedFrame, ObservedMap, RgbImage};
use fitam_learn::{Dataset, DatasetConfig, train};
use fitam_runtime::{ConvLayer, TrainConfig};
use fitam_sim::explore::{ExploreConfig, explore};
use fitam_sim::render::{PanoramaConfig, Renderer, Scene};
use fitam_sim::worldgen::{WorldConfig, generate};

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fitam-bag-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The exported drive's topics.
fn exported_topics() -> ImportConfig {
    let mut cfg = ImportConfig::default();
    cfg.camera.image_topic = "/camera/image/compressed".into();
    cfg.costmap.topic = "/local_costmap/grid_map".into();
    cfg
}

/// Imports `bag` into a drive log written to `dir` (as `fitam import` does) and loads it.
fn import_to_disk(bag: &Path, cfg: &ImportConfig, dir: &Path) -> DriveLog {
    let mut writer = DriveLogWriter::create(dir).unwrap();
    let file = std::io::BufReader::new(std::fs::File::open(bag).unwrap());
    let imported = fitam_bag::import(
        file,
        cfg,
        true,
        |f| {
            writer.push(&LoggedFrame {
                x: f.x,
                y: f.y,
                left_yaw: f.left_yaw,
                time_s: f.time_s,
                image: RgbImage::new(f.image.width, f.image.height, f.image.data).unwrap(),
            })
        },
        |_, _| {},
    )
    .unwrap();
    assert!(imported.report.skipped.is_empty(), "{:?}", imported.report);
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
    writer.finish(&map, Some(imported.camera)).unwrap();
    DriveLog::load(dir).unwrap()
}

/// A short exploration of a small world, its drive log (saved and loaded) and its bag.
fn exported_drive(dir: &Path) -> (DriveLog, PathBuf) {
    let world = generate(&WorldConfig::square(300.0, 11)).unwrap();
    let scene = Scene::new(&world).unwrap();
    let renderer = Renderer::new(PanoramaConfig::default()).unwrap();
    let cfg = ExploreConfig {
        duration_s: 900.0,
        ..ExploreConfig::default()
    };
    let exploration = explore(&world, &scene, &renderer, &FitamConfig::default(), &cfg).unwrap();
    let bag = dir.join("drive.mcap");
    write_mcap(&world, &exploration, renderer.config().camera, &bag).unwrap();
    let log = drive_log(&world, exploration, renderer.config().camera);
    log.save(dir.join("direct")).unwrap();
    (DriveLog::load(dir.join("direct")).unwrap(), bag)
}

fn bytes(weights: &[Tensor]) -> Vec<Vec<f32>> {
    weights
        .iter()
        .map(|t| t.flatten_all().unwrap().to_vec1::<f32>().unwrap())
        .collect()
}

#[test]
fn export_then_import_is_the_same_drive_log_and_trains_the_same_model() {
    let dir = tempdir("roundtrip");
    let (direct, bag) = exported_drive(&dir);
    assert!(direct.frames.len() > 20, "{} frames", direct.frames.len());
    assert!(direct.map.observed_fraction() > 0.02);
    // Yaws of every quadrant and drive times that are not whole seconds are in the test.
    assert!(direct.frames.iter().any(|f| f.left_yaw < -1.6));
    assert!(direct.frames.iter().any(|f| f.time_s.fract() != 0.0));

    // Odometry as the pose source.
    let imported = import_to_disk(&bag, &exported_topics(), &dir.join("imported"));
    assert_eq!(imported.frames.len(), direct.frames.len());
    for (i, (a, b)) in imported.frames.iter().zip(&direct.frames).enumerate() {
        assert_eq!(
            (a.x, a.y, a.left_yaw, a.time_s),
            (b.x, b.y, b.left_yaw, b.time_s),
            "frame {i}"
        );
        assert!(a.image == b.image, "frame {i}'s pixels");
    }
    assert_eq!(imported.camera, direct.camera);
    assert_eq!(
        (imported.map.width, imported.map.height, imported.map.origin),
        (direct.map.width, direct.map.height, direct.map.origin)
    );
    // NaN ≠ NaN: compare the bits.
    let bits = |m: &ObservedMap| m.cost.iter().map(|c| c.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&imported.map), bits(&direct.map));
    assert_eq!(imported.map.cover, direct.map.cover);
    assert_eq!(imported.map.cover_names, direct.map.cover_names);

    // The /tf chain as the pose source gives the same log.
    let mut tf = exported_topics();
    tf.pose = PoseSource::Tf {
        base_frame: "base_link".into(),
    };
    tf.world_frame = Some("map".into());
    let via_tf = import_to_disk(&bag, &tf, &dir.join("via-tf"));
    assert_eq!(via_tf.frames, imported.frames);

    // Training, seeded, on either log.
    let fitam = FitamConfig::default();
    let ds_direct = Dataset::build(&direct, &fitam, &DatasetConfig::default()).unwrap();
    let ds_imported = Dataset::build(&imported, &fitam, &DatasetConfig::default()).unwrap();
    let cfg = TrainConfig {
        members: 2,
        layers: vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)],
        batch_size: 64,
        max_epochs: 2,
        patience: 2,
        ..TrainConfig::default()
    };
    let (spec_a, w_a, _) = train(&ds_direct, &direct, &cfg, false).unwrap();
    let (spec_b, w_b, _) = train(&ds_imported, &imported, &cfg, false).unwrap();
    assert_eq!(spec_a, spec_b);
    assert!(!w_a.is_empty());
    assert_eq!(bytes(&w_a), bytes(&w_b));
    let _ = std::fs::remove_dir_all(&dir);
}
