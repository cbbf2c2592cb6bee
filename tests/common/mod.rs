//! Fixtures shared by the integration tests: a drive log whose labels follow from colour, a
//! decisive untrained model, and per-test scratch folders. Each test crate uses only some.
#![allow(dead_code)]

use std::f32::consts::TAU;
use std::path::PathBuf;

use candle_core::{Device, Tensor};
use fitam_core::CellIndex;
use fitam_core::config::FitamConfig;
use fitam_learn::drivelog::{DriveLog, LoggedFrame, ObservedMap, RgbImage};
use fitam_runtime::{BackboneKind, ConvLayer, FarFieldModel, ModelCard, ModelSpec};

/// A fresh, empty scratch folder for one test of this process.
pub fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fitam-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A 300 × 300 m log, every cell observed: the west half field (0.333 s/m), the east half
/// forest (2 s/m). Its `frames` panoramas (1024 × `height`) stand at the centre, frame i
/// looking `yaw0 + 0.37 i` to the left, and each column is coloured by the half it looks at
/// (yellow west, dark green east), so a model can learn the label from colour.
pub fn colour_rule_log(frames: usize, yaw0: f32, height: u32) -> DriveLog {
    let (w, h) = (300usize, 300usize);
    let mut cost = vec![0.0f32; w * h];
    let mut cover = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let east = x >= w / 2;
            cost[y * w + x] = if east { 2.0 } else { 0.333 };
            cover[y * w + x] = u8::from(east);
        }
    }
    let iw = 1024u32;
    let frames = (0..frames)
        .map(|i| {
            let left_yaw = yaw0 + i as f32 * 0.37;
            let mut data = vec![0u8; (iw * height * 3) as usize];
            for c in 0..iw {
                let yaw = left_yaw - TAU * (c as f32 + 0.5) / iw as f32;
                let rgb = if yaw.cos() > 0.0 {
                    [20, 90, 30]
                } else {
                    [200, 190, 60]
                };
                for r in 0..height {
                    let at = ((r * iw + c) * 3) as usize;
                    data[at..at + 3].copy_from_slice(&rgb);
                }
            }
            LoggedFrame {
                x: 150.0,
                y: 150.0,
                left_yaw,
                time_s: i as f64,
                image: RgbImage::new(iw, height, data).unwrap(),
            }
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
            cover: Some(cover),
            cover_names: vec!["field".into(), "forest".into()],
        },
        camera: None,
    }
}

/// A small untrained model (2 members, 32-px slices of a `width` × `height` panorama) for
/// `fitam`, its heads scaled up so that its predictions are decisive: confident cells
/// appear, so maps have content.
pub fn decisive_model(fitam: &FitamConfig, width: u32, height: u32, seed: u64) -> FarFieldModel {
    let spec = ModelSpec {
        bins: fitam.polar.range_bin_count(),
        classes: fitam.classes.class_count(),
        members: 2,
        input_height: height as usize,
        input_width: 32,
        layers: vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)],
        backbone: BackboneKind::Patchify,
    };
    let tensors: Vec<Tensor> = spec
        .init(seed, &Device::Cpu)
        .unwrap()
        .into_iter()
        .map(|(name, t)| {
            if name == "heads.weight" {
                (t * 40.0).unwrap()
            } else {
                t
            }
        })
        .collect();
    FarFieldModel::new(ModelCard::new(spec, fitam, width), tensors).unwrap()
}
