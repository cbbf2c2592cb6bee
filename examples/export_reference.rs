//! Writes a seeded default-shaped model (`model/`), a panorama's slice columns and the Rust
//! ensemble's output for them into a folder, so that `tests/python/check_model_numpy.py` can
//! check that the weights file and the model card are enough to reproduce the model outside
//! Rust (the PyTorch layout and the feature order documented in the README).
//!
//! `cargo run --example export_reference -- <dir>`

use candle_core::Device;
use fitam_core::config::FitamConfig;
use fitam_runtime::RgbImage;
use fitam_runtime::model::{BackboneKind, ModelSpec};
use fitam_runtime::{FarFieldModel, ModelCard, TrainConfig};

fn main() -> anyhow::Result<()> {
    let dir = std::path::PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or_else(|| anyhow::anyhow!("usage: export_reference <dir>"))?,
    );
    let spec = ModelSpec {
        bins: 3,
        classes: 3,
        members: 15,
        input_height: 64,
        input_width: 32,
        layers: TrainConfig::default().layers,
        backbone: BackboneKind::Patchify,
    };
    // Seeded weights with non-zero biases, so every term of the forward pass matters.
    let tensors = spec
        .init(11, &Device::Cpu)?
        .into_iter()
        .map(|(n, t)| {
            if n.ends_with("bias") {
                (t + 0.05).map_err(Into::into)
            } else {
                Ok(t)
            }
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let model = FarFieldModel::new(ModelCard::new(spec, &FitamConfig::default(), 1024), tensors)?;
    model.save(dir.join("model"))?;
    let data: Vec<u8> = (0..1024 * 64 * 3)
        .map(|i| ((i * 131 + i / 7) % 251) as u8)
        .collect();
    let image = RgbImage::new(1024, 64, data)?;
    let columns = [0u32, 100, 512, 992];
    let p = model.predict(&image, &columns, None)?;
    let out = serde_json::json!({
        "width": image.width,
        "height": image.height,
        "rgb": image.data,
        "columns": columns,
        "probabilities": p,
    });
    std::fs::write(dir.join("reference.json"), serde_json::to_vec(&out)?)?;
    println!("wrote {}", dir.display());
    Ok(())
}
