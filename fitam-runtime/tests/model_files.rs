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

fn saved(name: &str, scale_heads: f64) -> (std::path::PathBuf, FarFieldModel) {
    let dir = std::env::temp_dir().join(format!("fitam-model-files-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let tensors: Vec<Tensor> = spec()
        .init(1, &Device::Cpu)
        .unwrap()
        .into_iter()
        .map(|(n, t)| if n == "heads.weight" { (t * scale_heads).unwrap() } else { t })
        .collect();
    let m = FarFieldModel::new(ModelCard::new(spec(), &FitamConfig::default(), 128), tensors)
        .unwrap();
    m.save(&dir).unwrap();
    (dir, m)
}

#[test]
fn a_card_with_an_unknown_key_at_any_level_is_rejected() {
    let (dir, _) = saved("keys", 1.0);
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
        assert!(matches!(err, ModelDirError::CardJson { .. }), "{pointer}: {err}");
        assert!(format!("{:?}", err).contains("confiRence"), "{pointer}: {err:?}");
    }
}

#[test]
fn finite_weights_whose_output_overflows_are_an_error_not_nan() {
    let (dir, _) = saved("overflow", 1e37);
    let model = FarFieldModel::load(&dir).unwrap();
    let image = RgbImage::new(128, 4, vec![200; 128 * 4 * 3]).unwrap();
    let columns = model.frame_columns();
    let err = model.predict(&image, &columns, None).unwrap_err();
    assert!(matches!(err, ModelError::NonFiniteOutput { .. }), "{err}");
    // The same model with ordinary weights predicts distributions.
    let (_, ok) = saved("ordinary", 1.0);
    let p = ok.predict(&image, &columns, None).unwrap();
    assert!(p.chunks(3).all(|d| (d.iter().sum::<f32>() - 1.0).abs() < 1e-4));
}
