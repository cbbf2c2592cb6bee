//! Heads trained on cached features of a frozen (random-weight, tiny) DINOv2 ViT: saved, loaded
//! back and predicting the same; a model whose backbone weights file changed is refused.

mod common;

use common::colour_rule_log;

use candle_core::{DType, Tensor};
use fitam_core::config::FitamConfig;
use fitam_learn::{Balancing, Dataset, DatasetConfig, FrozenBackbone, train_frozen};
use fitam_runtime::dinov2::{Dinov2Config, Dinov2Error, Dinov2Feature};
use fitam_runtime::{BackboneKind, FarFieldModel, ModelCard, ModelDirError, TrainConfig};

/// A tiny DINOv2 (D = 32, 2 blocks, 2 heads, 2 × 2 position table, 1 register) with seeded
/// weights, written in f16 as a user's checkpoint might be.
fn write_tiny_dinov2(path: &std::path::Path, seed: u64) {
    let cfg = Dinov2Config {
        hidden_size: 32,
        num_hidden_layers: 2,
        num_attention_heads: 2,
        image_size: 28,
        ..Dinov2Config::vit_s14()
    }
    .with_registers(1);
    let tensors: std::collections::HashMap<String, Tensor> = cfg
        .seeded_tensors(seed)
        .unwrap()
        .into_iter()
        .map(|(k, t)| (k, t.to_dtype(DType::F16).unwrap()))
        .collect();
    candle_core::safetensors::save(&tensors, path).unwrap();
}

#[test]
fn dinov2_heads_train_save_load_and_refuse_another_backbone() {
    let fitam = FitamConfig::default();
    let log = colour_rule_log(6, 0.0, 28);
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
        batch_size: 64,
        max_epochs: 15,
        patience: 5,
        ..TrainConfig::default()
    };
    let dir = std::env::temp_dir().join(format!("fitam-test-dinov2-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let weights = dir.join("dinov2.safetensors");
    write_tiny_dinov2(&weights, 11);

    let backbone = FrozenBackbone::dinov2(&weights, Some(2), Dinov2Feature::ClsMean).unwrap();
    let (model, report) = train_frozen(
        &ds,
        &log,
        &cfg,
        backbone,
        |spec| ModelCard::new(spec, &fitam, 1024),
        false,
    )
    .unwrap();
    assert_eq!(
        model.card().spec.backbone,
        BackboneKind::Dinov2 { features: 64 }
    );
    assert!(report.best_val_loss < report.history[0].val_loss);
    let record = model.card().dinov2.clone().unwrap();
    assert_eq!(record.config.num_register_tokens, 1);
    assert_eq!(record.feature, Dinov2Feature::ClsMean);
    assert_eq!(record.weights, std::fs::canonicalize(&weights).unwrap());
    assert_eq!(record.sha256.len(), 64);

    // The heads tell the two covers apart: forest east, field west, in every bin.
    let frame = &log.frames[0].image;
    let cols = [0u32, 512 - 32];
    let p = model.predict(frame, &cols, None).unwrap();
    let (b, g) = (model.card().spec.bins, model.card().spec.classes);
    for bin in 0..b {
        let east = &p[bin * g..bin * g + g];
        let west = &p[(b + bin) * g..(b + bin) * g + g];
        assert!(east[0] > 0.5, "bin {bin}: east (forest) {east:?}");
        assert!(west[1] > 0.5, "bin {bin}: west (field) {west:?}");
    }

    // Saved (heads only, the card naming the backbone file), loaded back: the same predictions.
    let mdir = dir.join("model");
    model.save(&mdir).unwrap();
    let back = FarFieldModel::load(&mdir).unwrap();
    assert_eq!(back.card().dinov2, model.card().dinov2);
    assert_eq!(back.card().spec, model.card().spec);
    let cols = [0u32, 100, 900];
    assert_eq!(
        back.predict(&log.frames[1].image, &cols, None).unwrap(),
        model.predict(&log.frames[1].image, &cols, None).unwrap()
    );

    // Other weights in the same file: refused by hash.
    write_tiny_dinov2(&weights, 12);
    let err = FarFieldModel::load(&mdir).err().unwrap();
    assert!(
        matches!(
            &err,
            ModelDirError::Dinov2 { source, .. } if matches!(
                &**source,
                Dinov2Error::Hash { expected, found, .. }
                    if expected == &record.sha256 && found != expected
            )
        ),
        "{err:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
