//! Arbitrary bytes as the perception node's inputs: a sequence of poses, camera frames and
//! local costmaps with arbitrary headers and payloads, fed to `Perception` as the node does.
//! Nothing panics; every message is counted once, accepted or rejected; every cell's estimate
//! stays a cost (finite and ≥ 0, or +inf) with a finite variance ≥ 0; the map is written.
#![no_main]

use std::sync::OnceLock;

use candle_core::Device;
use fitam_core::FitamConfig;
use fitam_core::camera::CameraIntrinsics;
use fitam_core::message::FusedMap;
use fitam_ipc::{FrameHeader, LOCAL_SIDE, LocalHeader, MAP_WINDOW, PoseMsg};
use fitam_runtime::perception::{Perception, PerceptionConfig};
use fitam_runtime::{BackboneKind, ConvLayer, FarFieldModel, ModelCard, ModelSpec};
use libfuzzer_sys::fuzz_target;

const W: u32 = 64;
const H: u32 = 8;

fn model() -> &'static (ModelSpec, Vec<candle_core::Tensor>) {
    static MODEL: OnceLock<(ModelSpec, Vec<candle_core::Tensor>)> = OnceLock::new();
    MODEL.get_or_init(|| {
        let fitam = FitamConfig::default();
        let spec = ModelSpec {
            bins: fitam.polar.range_bin_count(),
            classes: fitam.classes.class_count(),
            members: 2,
            input_height: H as usize,
            input_width: 2,
            layers: vec![ConvLayer::new(2, 4)],
            backbone: BackboneKind::Patchify,
        };
        let t = spec
            .init(3, &Device::Cpu)
            .unwrap()
            .into_iter()
            .map(|(_, t)| t)
            .collect();
        (spec, t)
    })
}

/// Reads fixed-size values off the front of the input, zeros once it runs out.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = N.min(self.0.len());
        out[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
}

fuzz_target!(|data: &[u8]| {
    let fitam = FitamConfig::default();
    let (spec, tensors) = model();
    let model = FarFieldModel::new(ModelCard::new(spec.clone(), &fitam, W), tensors.clone())
        .expect("the fuzz model is valid");
    let mut p = Perception::new(
        model,
        PerceptionConfig {
            fitam: fitam.clone(),
            min_variance: 0.0,
            max_pose_age_ns: 200_000_000,
            model_id: 1,
            byte_max_cost: 10.0,
        },
    )
    .expect("the fuzz perception is valid");
    let mut b = Bytes(data);
    let (mut poses, mut frames, mut locals) = (0u64, 0u64, 0u64);
    let pixels = vec![77u8; (W * H * 3) as usize];
    let mut cost = vec![0f32; LOCAL_SIDE * LOCAL_SIDE];
    for _ in 0..64 {
        if b.0.is_empty() {
            break;
        }
        match b.u8() % 3 {
            0 => {
                poses += 1;
                let _ = p.on_pose(&PoseMsg {
                    seq: b.u64(),
                    stamp_ns: b.u64() >> b.u8().min(63),
                    x_m: b.f64(),
                    y_m: b.f64(),
                    yaw_rad: b.f32(),
                    map_epoch: b.u32() % 3,
                });
            }
            1 => {
                frames += 1;
                let valid = b.u8() < 200;
                let header = FrameHeader {
                    seq: b.u64(),
                    stamp_ns: b.u64() >> b.u8().min(63),
                    left_yaw_rad: b.f32(),
                    ..FrameHeader::default()
                };
                let header = if valid {
                    header.with_camera(&CameraIntrinsics {
                        width: W,
                        height: H,
                        ..CameraIntrinsics::default()
                    })
                } else {
                    FrameHeader {
                        width: b.u32(),
                        height: b.u32(),
                        channels: b.u32(),
                        camera_model: b.u32(),
                        horizontal_fov_rad: b.f32(),
                        vertical_fov_rad: b.f32(),
                        pitch_rad: b.f32(),
                        camera_height_m: b.f32(),
                        ..header
                    }
                };
                let _ = p.on_frame(&header, &pixels);
            }
            _ => {
                locals += 1;
                let header = LocalHeader {
                    seq: b.u64(),
                    stamp_ns: b.u64(),
                    origin_cell_x: b.u32() as i32,
                    origin_cell_y: b.u32() as i32,
                    width: b.u32() % (LOCAL_SIDE as u32 + 2),
                    height: b.u32() % (LOCAL_SIDE as u32 + 2),
                    resolution_m: if b.u8() < 200 {
                        fitam.map.resolution
                    } else {
                        b.f32()
                    },
                    map_epoch: b.u32() % 3,
                };
                for c in cost.iter_mut().take(64) {
                    *c = b.f32();
                }
                let _ = p.on_local(&header, &cost);
            }
        }
    }
    let s = p.stats();
    assert_eq!(s.poses + s.poses_rejected, poses);
    assert_eq!(s.frames_fused + s.frames_rejected, frames);
    assert_eq!(s.local_maps + s.local_rejected, locals);
    if let Some(grid) = p.grid() {
        grid.for_each_cell(|c, e| {
            let cost_ok = (e.mean.is_finite() && e.mean >= 0.0) || e.mean == f32::INFINITY;
            assert!(
                cost_ok && e.variance.is_finite() && e.variance >= 0.0,
                "{c:?}: {e:?}"
            );
        });
        let mut slot = Box::<FusedMap<MAP_WINDOW, MAP_WINDOW>>::new_uninit();
        assert!(p.init_map(&mut slot, 1).is_some());
    }
});
