//! A forward (pinhole) camera end to end: dataset slices at the core layout's yaws, models
//! that refuse another camera's frames, the node's check of the frame header's intrinsics, and
//! a tiny `fitam demo --camera forward`.

use candle_core::{Device, Tensor};
use fitam::experiment::demo::{DemoConfig, ForwardDemo, run};
use fitam::experiment::predictors::FitamFarField;
use fitam_core::camera::CameraIntrinsics;
use fitam_core::config::{CameraModel, FitamConfig};
use fitam_core::label::label_bin;
use fitam_core::{CellIndex, PolarGeometry, SliceLayout};
use fitam_ipc::{FrameHeader, PoseMsg};
use fitam_learn::drivelog::{DriveLog, LoggedFrame, ObservedMap, RgbImage};
use fitam_learn::{Balancing, Dataset, DatasetConfig, DatasetError};
use fitam_runtime::perception::{InputError, Perception, PerceptionConfig};
use fitam_runtime::slices::forward_crop_px;
use fitam_runtime::{BackboneKind, ConvLayer, FarFieldModel, ModelCard, ModelSpec};
use fitam_sim::render::PanoramaConfig;

/// The demo's forward configuration and camera (416 × 64, 90°, 10 slices of π/20).
fn forward() -> (FitamConfig, CameraIntrinsics) {
    let fw = ForwardDemo::default();
    (fw.fitam, fw.camera)
}

/// A 300 × 300 m log, every cell observed: cost 2 s/m (slow) north of y = 150 + (x − 150)·0.3
/// and 0.333 s/m (fast) south of it, so the label of a bin changes with its bearing; frames at
/// the centre looking in several directions, with plain grey pixels.
fn forward_log(camera: CameraIntrinsics) -> DriveLog {
    let (w, h) = (300usize, 300usize);
    let mut cost = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let north = y as f32 > 150.0 + (x as f32 - 150.0) * 0.3;
            cost[y * w + x] = if north { 2.0 } else { 0.333 };
        }
    }
    let (iw, ih) = (camera.width, camera.height);
    let frames = [0.3f32, 1.2, 2.9, 4.4]
        .iter()
        .enumerate()
        .map(|(i, &heading)| LoggedFrame {
            x: 150.0,
            y: 150.0,
            left_yaw: camera.left_yaw(heading),
            time_s: i as f64,
            image: RgbImage::new(iw, ih, vec![120; (iw * ih * 3) as usize]).unwrap(),
        })
        .collect();
    DriveLog {
        frames,
        map: ObservedMap {
            width: w,
            height: h,
            resolution: 1.0,
            origin: CellIndex::new(0, 0),
            cost,
            cover: None,
            cover_names: vec![],
        },
        camera: Some(camera),
    }
}

/// An untrained model of `fitam`'s bins and classes reading `camera`'s frames.
fn model(fitam: &FitamConfig, camera: &CameraIntrinsics, input_width: usize) -> FarFieldModel {
    let spec = ModelSpec {
        bins: fitam.polar.range_bin_count(),
        classes: fitam.classes.class_count(),
        members: 2,
        input_height: camera.height as usize,
        input_width,
        layers: vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)],
        backbone: BackboneKind::Patchify,
    };
    let tensors: Vec<Tensor> = spec
        .init(5, &Device::Cpu)
        .unwrap()
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    let mut card = ModelCard::new(spec, fitam, camera.width);
    card.intrinsics = Some(*camera);
    FarFieldModel::new(card, tensors).unwrap()
}

#[test]
fn forward_dataset_slices_sit_at_the_core_layouts_yaws() {
    let (fitam, camera) = forward();
    let log = forward_log(camera);
    let cfg = DatasetConfig {
        sample_density: 1.0,
        balancing: Balancing::None,
        ..DatasetConfig::default()
    };
    let ds = Dataset::build(&log, &fitam, &cfg).unwrap();
    let crop = forward_crop_px(fitam.polar.camera, fitam.polar.slice_width, 416).unwrap();
    assert_eq!(ds.slice_px, crop);
    // The crops are the model's frame columns: the K = 10 slices of the FOV, no more.
    let m = model(&fitam, &camera, crop as usize);
    let columns = m.frame_columns();
    assert_eq!(columns.len(), 10);
    let layout = SliceLayout::new(&fitam.polar, 416).unwrap();
    let geometry = PolarGeometry::new(&fitam.polar, 1.0).unwrap();
    let b = geometry.bin_count();
    // Every (frame, slice, bin) is observed, so each is labelled.
    assert_eq!(ds.samples.len(), 4 * 10 * b);
    let mut classes = [0usize; 2];
    for s in &ds.samples {
        let i = columns.iter().position(|&c| c == s.column).unwrap();
        // The crop's middle column is in slice i of the core's layout …
        assert_eq!(layout.column_slice(s.column + crop / 2), Some(i));
        // … and its label is the core's label of slice i of the frame.
        let f = &log.frames[s.frame as usize];
        let swath = geometry
            .swath(CellIndex::new(150, 150), f.left_yaw, i, s.bin as usize)
            .unwrap();
        let l = label_bin(&swath, &log.map, &fitam.classes, &fitam.label)
            .unwrap()
            .unwrap();
        assert_eq!((s.label, s.weight), (l.class, l.weight), "{s:?}");
        classes[s.label as usize] += 1;
    }
    // The map's boundary crosses the FOV: both classes occur.
    assert!(classes[0] > 0 && classes[1] > 0, "{classes:?}");

    // A log recorded by another camera than the configuration's is refused.
    let mut panoramic = log.clone();
    panoramic.camera = Some(CameraIntrinsics {
        width: 416,
        ..CameraIntrinsics::default()
    });
    let err = Dataset::build(&panoramic, &fitam, &cfg).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::CameraMismatch {
                log: CameraModel::Panorama,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn a_forward_model_refuses_panorama_frames_and_vice_versa() {
    let (fitam, camera) = forward();
    let fwd = model(&fitam, &camera, 32);
    let panorama = CameraIntrinsics::default();
    let pano = model(&FitamConfig::default(), &panorama, 32);
    assert_eq!(fwd.check_camera(&panorama).unwrap_err().field, "model");
    assert_eq!(pano.check_camera(&camera).unwrap_err().field, "model");
    // Same model and size but a tilted camera.
    let tilted = CameraIntrinsics {
        pitch: -0.1,
        ..camera
    };
    assert_eq!(fwd.check_camera(&tilted).unwrap_err().field, "pitch");
    assert!(fwd.check_camera(&camera).is_ok() && pano.check_camera(&panorama).is_ok());
    // Another FOV is another camera.
    let wide = CameraIntrinsics {
        model: CameraModel::Forward { fov: 1.7 },
        ..camera
    };
    assert_eq!(fwd.check_camera(&wide).unwrap_err().field, "model");
    // The simulator's predictor refuses a renderer of the other camera.
    let fwd = std::sync::Arc::new(fwd);
    assert!(FitamFarField::new(fwd.clone(), PanoramaConfig::default(), &fitam).is_err());
    let forward_renderer = PanoramaConfig {
        camera,
        ..PanoramaConfig::default()
    };
    assert!(FitamFarField::new(fwd, forward_renderer, &fitam).is_ok());
    let pano = std::sync::Arc::new(pano);
    assert!(FitamFarField::new(pano, forward_renderer, &FitamConfig::default()).is_err());
}

#[test]
fn the_node_checks_the_frame_headers_intrinsics() {
    let (fitam, camera) = forward();
    let mut p = Perception::new(
        model(&fitam, &camera, 32),
        PerceptionConfig {
            fitam: fitam.clone(),
            min_variance: 0.0,
            max_pose_age_ns: 150_000_000,
            model_id: 1,
            byte_max_cost: 10.0,
        },
    )
    .unwrap();
    p.on_pose(&PoseMsg {
        seq: 1,
        stamp_ns: 1_000,
        x_m: 300.0,
        y_m: 300.0,
        yaw_rad: 0.5,
        map_epoch: 1,
    })
    .unwrap();
    let pixels = vec![90u8; (camera.width * camera.height * 3) as usize];
    let header = |seq, c: &CameraIntrinsics| {
        FrameHeader {
            seq,
            stamp_ns: 2_000,
            left_yaw_rad: c.left_yaw(0.5),
            ..FrameHeader::default()
        }
        .with_camera(c)
    };
    p.on_frame(&header(1, &camera), &pixels).unwrap();
    // A panorama header of the same size, a tilted camera, an unknown camera model.
    let panorama = CameraIntrinsics {
        model: CameraModel::Panorama,
        ..camera
    };
    let err = p.on_frame(&header(2, &panorama), &pixels).unwrap_err();
    assert!(
        matches!(&err, InputError::CameraMismatch { seq: 2, source } if source.field == "model"),
        "{err}"
    );
    let tilted = CameraIntrinsics {
        camera_height: 2.0,
        ..camera
    };
    let err = p.on_frame(&header(3, &tilted), &pixels).unwrap_err();
    assert!(
        matches!(&err, InputError::CameraMismatch { source, .. } if source.field == "camera_height"),
        "{err}"
    );
    let unknown = FrameHeader {
        camera_model: 9,
        ..header(4, &camera)
    };
    let err = p.on_frame(&unknown, &pixels).unwrap_err();
    assert!(
        matches!(err, InputError::FrameCamera { seq: 4, .. }),
        "{err}"
    );
    let s = p.stats();
    assert_eq!(
        (s.frames_fused, s.frames_rejected, s.frames_camera_mismatch),
        (1, 3, 3)
    );
}

#[test]
fn tiny_forward_demo_evaluates_both_cameras_on_the_same_trials() {
    let mut cfg = DemoConfig {
        train_world: fitam_sim::worldgen::WorldConfig::square(400.0, 99),
        ..DemoConfig::forward()
    };
    cfg.explore.duration_s = 150.0;
    cfg.train.members = 2;
    cfg.train.layers = vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)];
    cfg.train.max_epochs = 1;
    cfg.dataset.balancing = Balancing::CostClass {
        max_imbalance_ratio: 2.0,
    };
    let fw = cfg.forward.as_mut().unwrap();
    fw.train = cfg.train.clone();
    fw.dataset = cfg.dataset.clone();
    cfg.eval.worlds = 1;
    cfg.eval.world = fitam_sim::worldgen::WorldConfig::square(400.0, 0);
    cfg.eval.queries.count = 2;
    cfg.eval.queries.min_distance_m = 150.0;
    cfg.heldout_poses = 2;
    cfg.hadsell.max_per_class = 100;
    cfg.hadsell.max_epochs = 1;
    let out = std::env::temp_dir().join(format!("fitam-forward-smoke-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let result = run(&cfg, Some(&out), false).unwrap();

    // Each policy ran the same two queries.
    for p in ["No FF", "FITAM", "FITAM forward", "GT FF", "Perfect Vision"] {
        let queries: Vec<_> = result
            .records
            .iter()
            .filter(|r| r.policy == p)
            .map(|r| (r.world, r.query))
            .collect();
        assert_eq!(queries.len(), 2, "{p}");
        assert_eq!(
            queries,
            result
                .records
                .iter()
                .filter(|r| r.policy == "No FF")
                .map(|r| (r.world, r.query))
                .collect::<Vec<_>>()
        );
    }
    assert!(
        result.table.contains("| FITAM forward |") && result.table.contains("| FITAM |"),
        "{}",
        result.table
    );
    let fwd = result.forward_model.as_ref().unwrap();
    let card = fwd.card();
    assert_eq!(
        card.camera,
        cfg.forward.as_ref().unwrap().fitam.polar.camera
    );
    assert_eq!(card.intrinsics, Some(cfg.forward.as_ref().unwrap().camera));
    assert_eq!((card.spec.bins, card.spec.classes), (4, 2));
    assert_eq!(fwd.frame_columns().len(), 10);
    assert_eq!(card.metrics.auc_per_bin.len(), 4);
    let back = FarFieldModel::load(out.join("forward/model")).unwrap();
    // (f64 metrics may lose their last bit in JSON; the camera and the shape may not.)
    assert_eq!(
        (
            back.card().camera,
            back.card().intrinsics,
            &back.card().spec
        ),
        (card.camera, card.intrinsics, &card.spec)
    );
    assert_eq!(back.frame_columns(), fwd.frame_columns());
    assert!(out.join("forward/dataset/samples.csv").is_file());
}
