//! Wall time of the far-field ensemble on one frame: the K = 32 slices of a default 1024 × 64
//! panorama through the backbone and all B · M = 45 heads in one batch, softmax and mean over
//! members (`FarFieldModel::predict`), for the default model and a heavier backbone, and the
//! same frame through candle's general 3 × 3 stride-2 convolution stack the first version
//! used. Weights are seeded (latency does not depend on their values). candle runs on 2
//! threads: run with `RAYON_NUM_THREADS=2` (set here if unset). `node/frame_to_published_map`
//! adds what the perception node does around it, up to the finished map. `hadsell/*`: the
//! Hadsell baseline's patch CNN on one frame's 175 patches, and one training step (forward and
//! backward) of a 256-patch batch.

use std::hint::black_box;
use std::time::Duration;

use candle_core::{Device, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use fitam_core::config::FitamConfig;
use fitam_runtime::RgbImage;
use fitam_runtime::model::{BackboneKind, ConvLayer, ModelSpec};
use fitam_runtime::{FarFieldModel, ModelCard};

fn model(layers: Vec<ConvLayer>) -> FarFieldModel {
    let spec = ModelSpec {
        bins: 3,
        classes: 3,
        members: 15,
        input_height: 64,
        input_width: 32,
        layers,
        backbone: BackboneKind::Patchify,
    };
    let tensors = spec
        .init(1, &Device::Cpu)
        .unwrap()
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    FarFieldModel::new(ModelCard::new(spec, &FitamConfig::default(), 1024), tensors).unwrap()
}

fn frame(c: &mut Criterion) {
    let image = RgbImage::new(
        1024,
        64,
        (0..1024 * 64 * 3)
            .map(|i| ((i * 131) % 251) as u8)
            .collect(),
    )
    .unwrap();
    let mut group = c.benchmark_group("ensemble_frame");
    let default = model(fitam_runtime::TrainConfig::default().layers);
    let columns = default.frame_columns();
    group.bench_function("default_32x64x32_M15", |b| {
        b.iter(|| black_box(default.predict(&image, &columns, None).unwrap()))
    });
    let heavy = model(vec![
        ConvLayer::new(2, 32),
        ConvLayer::new(2, 64),
        ConvLayer::new(2, 128),
        ConvLayer::new(1, 128),
    ]);
    group.bench_function("heavy_32x64x32_M15", |b| {
        b.iter(|| black_box(heavy.predict(&image, &columns, None).unwrap()))
    });
    // candle's general convolution (3 × 3, stride 2, padding 1; 16/32/64/64 filters) on the
    // same batch, forward only: the backbone this project started with.
    let dev = Device::Cpu;
    let x = Tensor::zeros((32, 3, 64, 32), candle_core::DType::F32, &dev).unwrap();
    let mut c_in = 3;
    let convs: Vec<Tensor> = [16, 32, 64, 64]
        .iter()
        .map(|&c| {
            let w = Tensor::ones((c, c_in, 3, 3), candle_core::DType::F32, &dev).unwrap();
            c_in = c;
            (w * 0.01).unwrap()
        })
        .collect();
    group.bench_function("candle_conv3x3_stack_backbone_only", |b| {
        b.iter(|| {
            let mut y = x.clone();
            for w in &convs {
                y = y.conv2d(w, 1, 2, 1, 1).unwrap().relu().unwrap();
            }
            black_box(y)
        })
    });
    group.finish();
}

/// The perception node's work between receiving a frame and sending its map: the ensemble,
/// decoding, fusion into the 512 × 512 window, process noise, and writing the whole map (cost,
/// variance, Nav2 bytes) into a map buffer as it would into a loaned shared-memory sample.
fn frame_to_map(c: &mut Criterion) {
    use fitam_ipc::{FrameHeader, PoseMsg};
    use fitam_runtime::perception::{Perception, PerceptionConfig};
    let fitam = FitamConfig::default();
    let mut node = Perception::new(
        model(fitam_runtime::TrainConfig::default().layers),
        PerceptionConfig {
            fitam,
            min_variance: 0.0,
            max_pose_age_ns: u64::MAX,
            model_id: 1,
            byte_max_cost: 10.0,
        },
    )
    .unwrap();
    node.on_pose(&PoseMsg {
        seq: 0,
        stamp_ns: 0,
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
        map_epoch: 1,
    })
    .unwrap();
    let pixels: Vec<u8> = (0..1024 * 64 * 3)
        .map(|i| ((i * 131) % 251) as u8)
        .collect();
    let mut map = Box::new(fitam_core::message::FusedMap::<512, 512>::zeroed());
    let mut seq = 0;
    c.bench_function("node/frame_to_published_map", |b| {
        b.iter(|| {
            seq += 1;
            let h = FrameHeader {
                seq,
                stamp_ns: seq,
                left_yaw_rad: (seq % 64) as f32 * 0.1,
                ..FrameHeader::default()
            }
            .with_camera(&fitam_core::CameraIntrinsics::default());
            node.on_frame(&h, &pixels).unwrap();
            black_box(node.write_map(&mut map, seq))
        })
    });
}

fn hadsell(c: &mut Criterion) {
    use fitam_learn::baselines::hadsell::SpatialLabelNet;
    let (rows, cols) = (10, 20);
    let net = SpatialLabelNet::init(rows, cols, 1).unwrap();
    let patches = |n: usize| -> Vec<f32> {
        (0..n * rows * cols * 3)
            .map(|i| ((i * 37) % 101) as f32 / 50.0 - 1.0)
            .collect()
    };
    let frame = patches(175);
    c.bench_function("hadsell/classify_175_patches", |b| {
        b.iter(|| black_box(net.obstacle_probability(&frame).unwrap()))
    });
    let vars: Vec<candle_core::Var> = net
        .tensors()
        .iter()
        .map(|t| candle_core::Var::from_tensor(t).unwrap())
        .collect();
    let tracked = SpatialLabelNet::from_tensors(
        rows,
        cols,
        vars.iter().map(|v| v.as_tensor().clone()).collect(),
    )
    .unwrap();
    let x = Tensor::from_vec(patches(256), (256, rows, cols, 3), &Device::Cpu).unwrap();
    let labels = Tensor::from_vec(
        (0..256u32).map(|i| i % 2).collect::<Vec<_>>(),
        256,
        &Device::Cpu,
    )
    .unwrap();
    c.bench_function("hadsell/train_step_256_patches", |b| {
        b.iter(|| {
            let logits = tracked.logits(&x).unwrap();
            let loss = candle_nn::loss::cross_entropy(&logits, &labels).unwrap();
            black_box(loss.backward().unwrap())
        })
    });
}

fn config() -> Criterion {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: set before any other thread exists (criterion's main calls this first).
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "2") };
    }
    Criterion::default()
        .sample_size(30)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4))
}

criterion_group! {
    name = benches;
    config = config();
    targets = frame, frame_to_map, hadsell
}
criterion_main!(benches);
