//! The learning path: drive logs on disk, datasets by the core's label rule, the ensemble's
//! layers against candle's reference convolution, weight-file checks, and training that learns.

mod common;

use common::{colour_rule_log, tempdir};
use std::f32::consts::TAU;

use candle_core::{Device, Tensor};
use fitam_core::config::FitamConfig;
use fitam_core::label::label_bin;
use fitam_core::{CellIndex, PolarGeometry};
use fitam_learn::dataset::sample_columns;
use fitam_learn::drivelog::{DriveLog, ObservedMap, RgbImage};
use fitam_learn::{Balancing, Dataset, DatasetConfig, FrozenBackbone, train, train_frozen};
use fitam_runtime::model::{
    ConvLayer, ModelSpec, Network, load_weights, save_weights, slices_tensor,
};
use fitam_runtime::{BackboneKind, ClassWeighting, FarFieldModel, ModelCard, TrainConfig};

#[test]
fn drive_log_round_trips_through_disk_and_rejects_bad_poses() {
    let mut log = colour_rule_log(3, 0.0, 16);
    log.map.cost[5] = f32::NAN; // never observed
    log.map.cost[6] = f32::INFINITY; // impassable
    let dir = tempdir("drivelog");
    log.save(&dir).unwrap();
    let back = DriveLog::load(&dir).unwrap();
    assert_eq!(back.frames, log.frames);
    assert!(back.map.cost[5].is_nan());
    assert_eq!(back.map.cost[6], f32::INFINITY);
    assert_eq!(back.map.cover, log.map.cover);

    log.frames[1].x = f32::NAN;
    let err = log.save(&dir).unwrap_err().to_string();
    assert!(
        err.contains("frame 1") && err.contains("not finite"),
        "{err}"
    );
}

#[test]
fn dataset_labels_follow_the_core_rule_and_round_trip() {
    let log = colour_rule_log(4, 0.0, 16);
    let fitam = FitamConfig::default();
    let cfg = DatasetConfig {
        balancing: Balancing::None,
        ..DatasetConfig::default()
    };
    let ds = Dataset::build(&log, &fitam, &cfg).unwrap();
    assert_eq!(ds.slice_px, 32);
    let cols = sample_columns(1024, 32, 32, 1.5);
    assert_eq!(cols.len(), 48);
    // Every (frame, slice, bin) is fully observed, so every one is labelled.
    assert_eq!(ds.samples.len(), 4 * 48 * 3);
    let geometry = PolarGeometry::new(&fitam.polar, 1.0).unwrap();
    for s in ds.samples.iter().step_by(17) {
        let f = &log.frames[s.frame as usize];
        let left = f.left_yaw - s.column as f32 * TAU / 1024.0;
        let wedge = geometry.slice_wedge(left, 0).unwrap();
        let swath = geometry
            .swath_in_wedge(CellIndex::new(150, 150), wedge, s.bin as usize)
            .unwrap();
        let l = label_bin(&swath, &log.map, &fitam.classes, &fitam.label)
            .unwrap()
            .unwrap();
        assert_eq!((s.label, s.weight), (l.class, l.weight));
    }
    // Both classes occur: field (class 1) looking west, forest (class 0) looking east.
    let s0 = &ds.summary[0];
    assert!(s0.labelled_per_class[0] > 0 && s0.labelled_per_class[1] > 0);

    let dir = tempdir("dataset");
    ds.save(&dir).unwrap();
    assert_eq!(Dataset::load(&dir).unwrap(), ds);

    // Land-cover balancing keeps the same number of each dominant cover per bin.
    let lc = Dataset::build(
        &log,
        &fitam,
        &DatasetConfig {
            balancing: Balancing::LandCover {
                classes: vec!["field".into(), "forest".into()],
                min_weight: 0.5,
                min_dominance: 0.5,
                max_imbalance_ratio: 1.0,
                min_class_samples: 0,
            },
            ..DatasetConfig::default()
        },
    )
    .unwrap();
    for s in &lc.summary {
        let counts: Vec<usize> = s.kept_per_cover.values().copied().collect();
        assert_eq!(counts.len(), 2);
        assert_eq!(counts[0], counts[1]);
    }
    // A cover class the log does not know is a configuration error naming it.
    let err = Dataset::build(
        &log,
        &fitam,
        &DatasetConfig {
            balancing: Balancing::reference_land_cover(),
            ..DatasetConfig::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("young_forest"), "{err}");
}

#[test]
fn patchify_layers_equal_candles_strided_convolution() {
    // The layers run as reshape + matmul; they must equal nn.Conv2d(k, stride = k) on NCHW.
    let spec = ModelSpec {
        bins: 2,
        classes: 3,
        members: 2,
        input_height: 16,
        input_width: 8,
        layers: vec![
            ConvLayer::new(4, 5),
            ConvLayer::new(2, 6),
            ConvLayer::new(1, 4),
        ],
        backbone: BackboneKind::Patchify,
    };
    let dev = Device::Cpu;
    let tensors: Vec<Tensor> = spec
        .init(3, &dev)
        .unwrap()
        .into_iter()
        .map(|(n, t)| {
            if n.ends_with("bias") {
                // Non-zero biases so they are checked too.
                (t + 0.1).unwrap()
            } else {
                t
            }
        })
        .collect();
    let net = Network::new(&spec, &tensors).unwrap();
    let img = RgbImage::new(
        40,
        16,
        (0..40 * 16 * 3).map(|i| ((i * 37) % 251) as u8).collect(),
    )
    .unwrap();
    let nhwc = slices_tensor(&img, &[0, 13, 32], 8, &dev).unwrap();
    let ours = net.features(&nhwc).unwrap();

    let mut x = nhwc.permute((0, 3, 1, 2)).unwrap().contiguous().unwrap();
    for (i, l) in spec.layers.iter().enumerate() {
        let (w, b) = (&tensors[2 * i], &tensors[2 * i + 1]);
        x = x
            .conv2d(w, 0, l.kernel, 1, 1)
            .unwrap()
            .broadcast_add(&b.reshape((1, l.channels, 1, 1)).unwrap())
            .unwrap()
            .relu()
            .unwrap();
    }
    // NCHW [N, C, H', W'] → mean over W' → [N, H', C] row-major.
    let reference = x
        .mean(3)
        .unwrap()
        .permute((0, 2, 1))
        .unwrap()
        .contiguous()
        .unwrap()
        .reshape((3, spec.feature_dim()))
        .unwrap();
    let diff = (ours - reference)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(diff < 1e-5, "max difference {diff}");
}

#[test]
fn weight_files_are_checked_against_the_card() {
    let spec = ModelSpec {
        bins: 3,
        classes: 3,
        members: 2,
        input_height: 16,
        input_width: 32,
        layers: vec![ConvLayer::new(4, 4), ConvLayer::new(2, 4)],
        backbone: BackboneKind::Patchify,
    };
    let dev = Device::Cpu;
    let tensors: Vec<Tensor> = spec
        .init(1, &dev)
        .unwrap()
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    let dir = tempdir("weights");
    let path = dir.join("w.safetensors");
    save_weights(&spec, &tensors, &[], &path).unwrap();
    let back = load_weights(&spec, &path, &dev).unwrap();
    assert_eq!(back.len(), tensors.len());

    // A model with other layers does not load these weights.
    let other = ModelSpec {
        layers: vec![ConvLayer::new(4, 8), ConvLayer::new(2, 4)],
        ..spec.clone()
    };
    let err = load_weights(&other, &path, &dev).unwrap_err().to_string();
    assert!(err.contains("backbone.conv0.weight"), "{err}");
    // NaN weights are refused.
    let mut bad = tensors.clone();
    bad[0] = (&bad[0] * f64::NAN).unwrap();
    save_weights(&spec, &bad, &[], &path).unwrap();
    let err = load_weights(&spec, &path, &dev).unwrap_err().to_string();
    assert!(err.contains("NaN"), "{err}");
    // A truncated file is refused with its path.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = load_weights(&spec, &path, &dev).unwrap_err().to_string();
    assert!(err.contains("w.safetensors"), "{err}");
}

/// The synthetic log of `frames` frames and its dataset, classes balanced 1 : 1.
fn colour_dataset(frames: usize) -> (DriveLog, Dataset) {
    let log = colour_rule_log(frames, 0.0, 16);
    let ds = Dataset::build(
        &log,
        &FitamConfig::default(),
        &DatasetConfig {
            balancing: Balancing::CostClass {
                max_imbalance_ratio: 1.0,
            },
            ..DatasetConfig::default()
        },
    )
    .unwrap();
    (log, ds)
}

#[test]
fn training_learns_the_colour_rule_deterministically() {
    let (log, ds) = colour_dataset(12);
    let fitam = FitamConfig::default();
    let cfg = TrainConfig {
        members: 3,
        layers: vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)],
        batch_size: 64,
        max_epochs: 8,
        patience: 3,
        class_weighting: ClassWeighting::Balanced,
        ..TrainConfig::default()
    };
    let (spec, weights, report) = train(&ds, &log, &cfg, false).unwrap();
    let first = report.history[0].val_loss;
    assert!(
        report.best_val_loss < 0.5 * first,
        "validation loss {first} → {}",
        report.best_val_loss
    );
    let (_, again, report2) = train(&ds, &log, &cfg, false).unwrap();
    assert_eq!(
        report.history,
        report2
            .history
            .iter()
            .map(|e| {
                let mut e = e.clone();
                e.seconds = report.history[e.epoch - 1].seconds;
                e
            })
            .collect::<Vec<_>>()
    );
    for (a, b) in weights.iter().zip(&again) {
        let d = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert_eq!(d, 0.0, "same seed, same weights");
    }

    // The saved model predicts the rule: a slice looking due west is field, due east forest.
    let model = FarFieldModel::new(ModelCard::new(spec, &fitam, 1024), weights).unwrap();
    let dir = tempdir("model");
    model.save(&dir).unwrap();
    let model = FarFieldModel::load(&dir).unwrap();
    assert_learned_the_rule(&model, &log);
    // A frame of the wrong size is refused.
    let small = RgbImage::new(512, 16, vec![0; 512 * 16 * 3]).unwrap();
    assert!(model.predict(&small, &[0], None).is_err());
}

/// East (forest) and west (field) slices of frame 0 must be told apart by every bin's ensemble.
fn assert_learned_the_rule(model: &FarFieldModel, log: &DriveLog) {
    let frame = &log.frames[0].image; // left yaw 0: column c looks along −2π(c + ½)/W
    let p = model.predict(frame, &[0, 512 - 16], None).unwrap();
    let (b, g) = (3, 3);
    for bin in 0..b {
        let east = &p[bin * g..bin * g + g];
        let west = &p[(b + bin) * g..(b + bin) * g + g];
        assert!(east[0] > 0.5, "bin {bin}: east (forest) {east:?}");
        assert!(west[1] > 0.5, "bin {bin}: west (field) {west:?}");
    }
}

#[test]
fn frozen_backbones_train_heads_on_cached_features() {
    let fitam = FitamConfig::default();
    let log = colour_rule_log(6, 0.0, 32);
    let ds = Dataset::build(
        &log,
        &fitam,
        &DatasetConfig {
            balancing: Balancing::CostClass {
                max_imbalance_ratio: 1.0,
            },
            ..DatasetConfig::default()
        },
    )
    .unwrap();
    let cfg = TrainConfig {
        members: 3,
        layers: vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)],
        batch_size: 64,
        max_epochs: 15,
        patience: 5,
        ..TrainConfig::default()
    };

    // 1. A torchvision-layout ResNet-18 state dict the test generates (seeded He weights,
    //    identity batch norms), as a user would export `resnet18().state_dict()`.
    let dev = Device::Cpu;
    let varmap = candle_nn::VarMap::new();
    let vb = candle_nn::VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &dev);
    fitam_runtime::resnet::ResNet18::new(vb).unwrap();
    let mut named: Vec<(String, Tensor)> = varmap
        .data()
        .lock()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let state: std::collections::HashMap<String, Tensor> = named
        .into_iter()
        .map(|(k, t)| {
            let dims = t.dims().to_vec();
            let n: usize = dims.iter().product();
            let data: Vec<f32> = if k.ends_with("running_var")
                || (k.contains("bn") || k.contains("downsample.1")) && k.ends_with("weight")
            {
                vec![1.0; n]
            } else if dims.len() == 4 {
                let a = (6.0f32 / (dims[1] * dims[2] * dims[3]) as f32).sqrt();
                (0..n).map(|_| rng.random_range(-a..a)).collect()
            } else {
                vec![0.0; n]
            };
            (k, Tensor::from_vec(data, dims, &dev).unwrap())
        })
        .collect();
    let dir = tempdir("resnet");
    let path = dir.join("resnet18.safetensors");
    candle_core::safetensors::save(&state, &path).unwrap();

    let backbone = FrozenBackbone::resnet18(&path, "").unwrap();
    let (model, report) = train_frozen(
        &ds,
        &log,
        &cfg,
        backbone,
        |spec| ModelCard::new(spec, &fitam, 1024),
        false,
    )
    .unwrap();
    assert_eq!(model.card().spec.backbone, BackboneKind::ResNet18);
    assert!(report.best_val_loss < report.history[0].val_loss);
    assert_learned_the_rule(&model, &log);
    // Saved with its backbone, it loads and predicts the same.
    let mdir = dir.join("model");
    model.save(&mdir).unwrap();
    let back = FarFieldModel::load(&mdir).unwrap();
    let cols = [0u32, 100, 900];
    assert_eq!(
        back.predict(&log.frames[1].image, &cols, None).unwrap(),
        model.predict(&log.frames[1].image, &cols, None).unwrap()
    );
    // A file that is not a ResNet-18 is refused with a clear error.
    let err = FrozenBackbone::resnet18(&mdir.join("model.safetensors"), "nope")
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("not a ResNet-18"), "{err}");

    // 2. The backbone of a jointly trained patchify model, frozen, with new heads.
    let (spec, weights, _) = train(&ds, &log, &cfg, false).unwrap();
    let joint = FarFieldModel::new(ModelCard::new(spec, &fitam, 1024), weights).unwrap();
    let frozen = FrozenBackbone::from_model(&joint).unwrap();
    let (model, _) = train_frozen(
        &ds,
        &log,
        &TrainConfig {
            seed: 9,
            ..cfg.clone()
        },
        frozen,
        |spec| ModelCard::new(spec, &fitam, 1024),
        false,
    )
    .unwrap();
    let same = (&model.tensors()[0] - &joint.tensors()[0])
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert_eq!(same, 0.0, "the frozen backbone is unchanged");
    assert_learned_the_rule(&model, &log);
}

/// A cell far from the map's origin is outside the map, never an `i32` overflow (issue 16:
/// `ObservedMap::index` subtracted unchecked, and its origin comes from `drivelog.json`).
#[test]
fn observed_map_index_never_overflows() {
    let map = ObservedMap {
        width: 4,
        height: 4,
        resolution: 1.0,
        origin: CellIndex::new(1, -3),
        cost: vec![0.5; 16],
        cover: None,
        cover_names: Vec::new(),
    };
    assert_eq!(map.index(CellIndex::new(2, -2)), Some(5));
    assert_eq!(map.index(CellIndex::new(i32::MIN, 0)), None);
    assert_eq!(map.index(CellIndex::new(0, i32::MAX)), None);
    let far = ObservedMap {
        origin: CellIndex::new(i32::MIN + 1, i32::MAX - 1),
        ..map
    };
    assert_eq!(far.index(CellIndex::new(i32::MAX, 0)), None);
}

/// A drive log's frame files must lie inside the log: an absolute path or one through `..` is
/// rejected before any frame is opened, naming the frame (issue 16: `/etc/passwd` was opened and
/// failed only at image decoding).
#[test]
fn drive_log_frame_paths_stay_inside_the_log() {
    let log = colour_rule_log(3, 0.0, 16);
    for (name, file) in [
        ("absolute", "/etc/passwd"),
        ("parent", "../outside.png"),
        ("inner-parent", "frames/../../outside.png"),
        ("empty", ""),
    ] {
        let dir = tempdir(&format!("frame-path-{name}"));
        log.save(&dir).unwrap();
        let meta = dir.join("drivelog.json");
        let mut v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&meta).unwrap()).unwrap();
        v["frames"][2]["file"] = serde_json::json!(file);
        std::fs::write(&meta, v.to_string()).unwrap();
        let err = DriveLog::load(&dir).unwrap_err();
        assert!(
            matches!(&err, fitam_learn::DriveLogError::FramePath { index: 2, .. }),
            "{name}: {err}"
        );
        assert!(err.to_string().contains("frame 2"), "{err}");
    }
}

/// A log's camera intrinsics are kept on disk; intrinsics of another size than the frames are
/// rejected on save, and on load before any frame is opened.
#[test]
fn drive_log_keeps_its_camera_intrinsics_and_checks_their_size() {
    use fitam_core::camera::CameraIntrinsics;
    let mut log = colour_rule_log(2, 0.0, 16);
    let (w, h) = (log.frames[0].image.width, log.frames[0].image.height);
    let camera = CameraIntrinsics {
        model: fitam_core::config::CameraModel::Forward { fov: 1.5 },
        width: w,
        height: h,
        ..CameraIntrinsics::default()
    };
    log.camera = Some(camera);
    let dir = tempdir("drivelog-camera");
    log.save(&dir).unwrap();
    assert_eq!(DriveLog::load(&dir).unwrap(), log);

    let mut wrong = log.clone();
    wrong.camera = Some(CameraIntrinsics {
        width: w + 2,
        ..camera
    });
    let err = wrong.save(tempdir("drivelog-camera-wrong")).unwrap_err();
    assert!(
        matches!(err, fitam_learn::DriveLogError::CameraSize { index: 0, .. }),
        "{err}"
    );

    let meta = dir.join("drivelog.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta).unwrap()).unwrap();
    v["camera"]["intrinsics"]["width"] = serde_json::json!(w + 2);
    // The frames are removed: the error must come before any of them is opened.
    std::fs::remove_dir_all(dir.join("frames")).unwrap();
    std::fs::write(&meta, v.to_string()).unwrap();
    let err = DriveLog::load(&dir).unwrap_err();
    assert!(
        matches!(err, fitam_learn::DriveLogError::CameraMeta { .. }),
        "{err}"
    );
}

/// Early stopping (issue 16: untested): training stops `patience` epochs after the best
/// validation loss, and the weights it returns are that epoch's, bit for bit the weights of a
/// run that ends there. The plain-SGD path trains too.
#[test]
fn early_stopping_restores_the_best_epoch_and_sgd_trains() {
    use fitam_runtime::OptimizerConfig;
    let (log, ds) = colour_dataset(8);
    let cfg = TrainConfig {
        members: 2,
        layers: vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)],
        batch_size: 64,
        max_epochs: 10,
        patience: 1,
        // A large step, so that the validation loss turns and stops the run early.
        optimizer: OptimizerConfig::AdamW {
            lr: 0.05,
            weight_decay: 0.0,
        },
        ..TrainConfig::default()
    };
    let (_, weights, report) = train(&ds, &log, &cfg, false).unwrap();
    let losses: Vec<f64> = report.history.iter().map(|e| e.val_loss).collect();
    let best = report.best_epoch;
    // The best epoch is the first with the lowest validation loss.
    let argmin = (0..losses.len()).fold(0, |b, i| if losses[i] < losses[b] { i } else { b });
    assert_eq!(best, argmin + 1, "{losses:?}");
    assert_eq!(report.best_val_loss, losses[argmin]);
    // It stopped exactly `patience` epochs after the best, or ran to the limit.
    assert!(
        losses.len() == cfg.max_epochs || losses.len() == best + cfg.patience,
        "best {best}, ran {} epochs: {losses:?}",
        losses.len()
    );
    // The returned weights are the best epoch's: a run that ends there gives the same bits.
    let (_, at_best, _) = train(
        &ds,
        &log,
        &TrainConfig {
            max_epochs: best,
            patience: usize::MAX / 2,
            ..cfg.clone()
        },
        false,
    )
    .unwrap();
    for (a, b) in weights.iter().zip(&at_best) {
        let d = (a - b).unwrap().abs().unwrap().max_all().unwrap();
        assert_eq!(d.to_scalar::<f32>().unwrap(), 0.0, "restored weights");
    }

    let sgd = TrainConfig {
        max_epochs: 4,
        patience: 4,
        optimizer: OptimizerConfig::Sgd { lr: 0.05 },
        ..cfg
    };
    let (_, _, r) = train(&ds, &log, &sgd, false).unwrap();
    assert!(
        r.best_val_loss < r.history[0].val_loss,
        "SGD does not learn: {:?}",
        r.history.iter().map(|e| e.val_loss).collect::<Vec<_>>()
    );
}
