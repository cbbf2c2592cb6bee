//! Wall time of a frozen DINOv2 ViT on one forward-camera frame: a ~90° horizontal field of
//! view cut into Δθ = π/20 slices is K = 10 slices, each H × W px, through ViT-S/14 or
//! ViT-B/14 (CLS feature) and the paper's real-robot heads (B = 4 bins, M = 15 members,
//! G = 2 classes), softmax and mean over members — what `FarFieldModel::predict` runs for a
//! DINOv2 model, from the frame's pixels on. Three slice sizes side by side: 224 × 112
//! (16 × 8 = 128 patches), 168 × 84 (72) and 112 × 56 (32). Weights are seeded (latency does
//! not depend on their values). candle runs on 2 threads: run with `RAYON_NUM_THREADS=2` (set
//! here if unset).

use std::hint::black_box;
use std::time::Duration;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use fitam_runtime::RgbImage;
use fitam_runtime::dinov2::{Dinov2, Dinov2Config, Dinov2Feature};
use fitam_runtime::model::{BackboneKind, ModelSpec, Network, slices_tensor};

/// Slices per frame: 90° / (180° / 20).
const K: u32 = 10;

fn backbone(cfg: &Dinov2Config) -> Dinov2 {
    let tensors: std::collections::HashMap<String, Tensor> =
        cfg.seeded_tensors(7).unwrap().into_iter().collect();
    let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
    Dinov2::new(cfg.clone(), Dinov2Feature::Cls, vb).unwrap()
}

fn frame(c: &mut Criterion) {
    let mut group = c.benchmark_group("dinov2_frame");
    // Seconds per iteration: the same few iterations per sample, not criterion's linear ramp.
    group.sampling_mode(SamplingMode::Flat);
    for (name, cfg) in [
        ("vits14", Dinov2Config::vit_s14()),
        ("vitb14", Dinov2Config::vit_b14()),
    ] {
        let net = backbone(&cfg);
        for (h, w) in [(224u32, 112u32), (168, 84), (112, 56)] {
            let spec = ModelSpec {
                bins: 4,
                classes: 2,
                members: 15,
                input_height: h as usize,
                input_width: w as usize,
                layers: Vec::new(),
                backbone: BackboneKind::Dinov2 {
                    features: net.feature_dim(),
                },
            };
            let heads: Vec<Tensor> = spec
                .init(1, &Device::Cpu)
                .unwrap()
                .into_iter()
                .map(|(_, t)| t)
                .collect();
            let image = RgbImage::new(
                K * w,
                h,
                (0..K * w * h * 3)
                    .map(|i| ((i * 131) % 251) as u8)
                    .collect(),
            )
            .unwrap();
            let columns: Vec<u32> = (0..K).map(|k| k * w).collect();
            let network = Network::with_dinov2(&spec, &heads, &net).unwrap();
            group.bench_function(format!("{name}_{K}x{h}x{w}_B4_M15"), |b| {
                b.iter(|| {
                    let x = slices_tensor(&image, &columns, w, &Device::Cpu).unwrap();
                    black_box(network.probabilities(&x).unwrap())
                })
            });
        }
    }
    group.finish();
}

fn config() -> Criterion {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: set before any other thread exists (criterion's main calls this first).
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "2") };
    }
    Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5))
}

criterion_group! {
    name = benches;
    config = config();
    targets = frame
}
criterion_main!(benches);
