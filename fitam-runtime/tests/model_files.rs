//! What the model loader and the ensemble refuse (issue 16, found by fuzzing `model_dir`): a
//! card with a key it does not know, at any level, and finite weights whose output overflows.

use candle_core::{Device, Tensor};
use fitam_core::FitamConfig;
use fitam_runtime::{
    BackboneKind, ConvLayer, FarFieldModel, ModelCard, ModelDirError, ModelError, ModelSpec,
    RgbImage,
};

fn spec() -> ModelSpec {
    ModelSpec {
        bins: 3,
        classes: 3,
        members: 2,
        input_height: 4,
        input_width: 4,
        layers: vec![ConvLayer::new(2, 4)],
        backbone: BackboneKind::Patchify,
    }
}

fn saved(name: &str) -> (std::path::PathBuf, FarFieldModel) {
    let dir = std::env::temp_dir().join(format!("fitam-model-files-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let tensors: Vec<Tensor> = spec()
        .init(1, &Device::Cpu)
        .unwrap()
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    let m = FarFieldModel::new(
        ModelCard::new(spec(), &FitamConfig::default(), 128),
        tensors,
    )
    .unwrap();
    m.save(&dir).unwrap();
    (dir, m)
}

#[test]
fn a_card_with_an_unknown_key_at_any_level_is_rejected() {
    let (dir, _) = saved("keys");
    assert!(FarFieldModel::load(&dir).is_ok());
    let path = dir.join("model.json");
    let card: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    for pointer in ["", "/metrics", "/spec"] {
        let mut v = card.clone();
        v.pointer_mut(pointer)
            .unwrap()
            .as_object_mut()
            .unwrap()
            .insert("confiRence".into(), serde_json::json!(1));
        std::fs::write(&path, v.to_string()).unwrap();
        let Err(err) = FarFieldModel::load(&dir) else {
            panic!("{pointer}: a card with an unknown key loaded");
        };
        assert!(
            matches!(err, ModelDirError::CardJson { .. }),
            "{pointer}: {err}"
        );
        assert!(
            format!("{:?}", err).contains("confiRence"),
            "{pointer}: {err:?}"
        );
    }
}

/// The fuzzer's input (`fuzz/corpus/model_dir/nan_output.bin`: the card, behind a 2-byte
/// length, then the weights): finite weights whose output overflowed to NaN probabilities.
#[test]
fn finite_weights_whose_output_overflows_are_an_error_not_nan() {
    let data = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/model_dir_nan_output.bin"),
    )
    .unwrap();
    let n = u16::from_le_bytes([data[0], data[1]]) as usize;
    let dir = std::env::temp_dir().join(format!("fitam-model-files-nan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("model.json"), &data[2..2 + n]).unwrap();
    std::fs::write(dir.join("model.safetensors"), &data[2 + n..]).unwrap();
    // Its card has an unknown metrics key: the loader now refuses that first.
    assert!(matches!(
        FarFieldModel::load(&dir),
        Err(ModelDirError::CardJson { .. })
    ));
    let card = String::from_utf8_lossy(&data[2..2 + n]).replace("confiRence", "confidence");
    std::fs::write(dir.join("model.json"), card).unwrap();
    let model = FarFieldModel::load(&dir).unwrap();
    let (w, h) = (
        model.card().panorama_width,
        model.card().spec.input_height as u32,
    );
    let image = RgbImage::new(w, h, vec![90; (w * h * 3) as usize]).unwrap();
    let columns = model.frame_columns();
    let err = model.predict(&image, &columns[..2], None).unwrap_err();
    assert!(matches!(err, ModelError::NonFiniteOutput { .. }), "{err}");
    // A model with ordinary weights predicts distributions.
    let (_, ok) = saved("ordinary");
    let image = RgbImage::new(128, 4, vec![200; 128 * 4 * 3]).unwrap();
    let p = ok.predict(&image, &ok.frame_columns(), None).unwrap();
    assert!(
        p.chunks(3)
            .all(|d| (d.iter().sum::<f32>() - 1.0).abs() < 1e-4)
    );
}
