//! The DINOv2 backbone against Hugging Face transformers' `Dinov2Model` and
//! `Dinov2WithRegistersModel`: outputs on the committed fixture (random weights, inputs and
//! expected features written by `tests/fixtures/dinov2/make_fixture.py`), and the tensor
//! layout of the real ViT-S/14 and ViT-B/14 checkpoints.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::VarBuilder;
use fitam_runtime::dinov2::{Dinov2, Dinov2Config, Dinov2Error, Dinov2Feature};
use serde_json::Value;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/dinov2")
}

fn manifest() -> Value {
    serde_json::from_slice(&std::fs::read(fixture().join("manifest.json")).unwrap()).unwrap()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    assert_eq!(a.dims(), b.dims());
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}

/// Every fixture model and input, both features, batches of 1 and 2, square and non-square
/// grids (upsampled, downsampled, equal to the table, and one input that is not a multiple of
/// the patch size): within 1e-4 of transformers.
#[test]
fn matches_transformers_on_the_fixture() {
    let manifest = manifest();
    let models = manifest["models"].as_object().unwrap();
    assert_eq!(models.len(), 3);
    let mut checked = 0;
    for (name, m) in models {
        let dir = fixture().join(name);
        let heads = m["config"]["num_attention_heads"].as_u64().unwrap() as usize;
        let cases =
            candle_core::safetensors::load(dir.join("cases.safetensors"), &Device::Cpu).unwrap();
        for feature in [Dinov2Feature::Cls, Dinov2Feature::ClsMean] {
            let net = Dinov2::load(&dir.join("model.safetensors"), Some(heads), feature).unwrap();
            let c = net.config();
            assert_eq!(
                c.hidden_size as u64,
                m["config"]["hidden_size"].as_u64().unwrap()
            );
            assert_eq!(c.num_hidden_layers, 2);
            assert_eq!(
                c.num_register_tokens as u64,
                m["config"]["num_register_tokens"].as_u64().unwrap_or(0)
            );
            let key = match feature {
                Dinov2Feature::Cls => "cls",
                Dinov2Feature::ClsMean => "cls_mean",
            };
            let inputs = m["inputs"].as_array().unwrap();
            for k in 0..inputs.len() {
                let x = &cases[&format!("input.{k}")];
                let expected = &cases[&format!("{key}.{k}")];
                let got = net.forward(x).unwrap();
                let diff = max_abs_diff(&got, expected);
                let scale = expected
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap();
                println!(
                    "{name} {key} input {:?}: max |Δ| = {diff:.2e} (max |y| = {})",
                    x.dims(),
                    scale
                );
                assert!(diff <= 1e-4, "{name} {key} input {k}: max |Δ| = {diff}");
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 2 * (3 + 3 + 2));
}

/// The fixture discriminates: the same weights read with a wrong head count miss by far more
/// than 1e-4.
#[test]
fn fixture_catches_a_wrong_head_count() {
    let dir = fixture().join("small");
    let cases =
        candle_core::safetensors::load(dir.join("cases.safetensors"), &Device::Cpu).unwrap();
    let net = Dinov2::load(&dir.join("model.safetensors"), Some(2), Dinov2Feature::Cls).unwrap();
    let diff = max_abs_diff(&net.forward(&cases["input.0"]).unwrap(), &cases["cls.0"]);
    assert!(diff > 1e-2, "{diff}");
}

fn layouts() -> BTreeMap<String, Value> {
    serde_json::from_slice(&std::fs::read(fixture().join("layouts.json")).unwrap()).unwrap()
}

fn shapes_of(v: &Value) -> BTreeMap<String, Vec<usize>> {
    v["tensors"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, s)| {
            let dims = s
                .as_array()
                .unwrap()
                .iter()
                .map(|d| d.as_u64().unwrap() as usize)
                .collect();
            (k.clone(), dims)
        })
        .collect()
}

/// The full ViT-S/14 and ViT-B/14, with and without registers, built from their configs,
/// read exactly the tensors (names and shapes) of the real checkpoints, as transformers'
/// `save_pretrained` writes them (image_size 518: position_embeddings [1, 1370, D]).
#[test]
fn reads_the_real_checkpoints_layout() {
    let layouts = layouts();
    let configs = [
        ("vits14", Dinov2Config::vit_s14()),
        ("vitb14", Dinov2Config::vit_b14()),
        ("vits14_reg4", Dinov2Config::vit_s14().with_registers(4)),
        ("vitb14_reg4", Dinov2Config::vit_b14().with_registers(4)),
    ];
    assert_eq!(layouts.len(), configs.len());
    for (name, cfg) in configs {
        let expected = shapes_of(&layouts[name]);
        let d = cfg.hidden_size;
        assert_eq!(expected["embeddings.position_embeddings"], [1, 1370, d]);
        let listed: BTreeMap<String, Vec<usize>> = cfg.tensor_shapes().into_iter().collect();
        assert_eq!(listed, expected, "{name}: tensor_shapes");
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = Dinov2::new(cfg.clone(), Dinov2Feature::ClsMean, vb).unwrap();
        let read: BTreeMap<String, Vec<usize>> = varmap
            .data()
            .lock()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().dims().to_vec()))
            .collect();
        assert_eq!(read, expected, "{name}: tensors read");
        let params: usize = read.values().map(|s| s.iter().product::<usize>()).sum();
        println!("{name}: {} tensors, {params} parameters", read.len());
        // Batch 2 of a non-square slice.
        let x = Tensor::zeros((2, 42, 28, 3), DType::F32, &Device::Cpu).unwrap();
        assert_eq!(net.forward_nhwc(&x).unwrap().dims(), [2, 2 * d]);
    }
}

/// A file with a tensor too many, too few, or of the wrong shape is refused, naming it.
#[test]
fn refuses_files_not_in_the_layout() {
    let dir = std::env::temp_dir().join(format!("fitam-dinov2-layout-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = fixture().join("small/model.safetensors");
    let base: HashMap<String, Tensor> = candle_core::safetensors::load(&src, &Device::Cpu).unwrap();
    let write = |m: &HashMap<String, Tensor>, f: &str| {
        let p = dir.join(f);
        candle_core::safetensors::save(m, &p).unwrap();
        p
    };
    let mut extra = base.clone();
    extra.insert(
        "classifier.weight".into(),
        Tensor::zeros((2, 2), DType::F32, &Device::Cpu).unwrap(),
    );
    let p = write(&extra, "extra.safetensors");
    let e = Dinov2::load(&p, Some(4), Dinov2Feature::Cls).err().unwrap();
    assert!(
        matches!(&e, Dinov2Error::Unexpected { name, .. } if name == "classifier.weight"),
        "{e}"
    );
    let mut missing = base.clone();
    missing.remove("encoder.layer.1.mlp.fc2.bias");
    let p = write(&missing, "missing.safetensors");
    let e = Dinov2::load(&p, Some(4), Dinov2Feature::Cls).err().unwrap();
    assert!(
        matches!(&e, Dinov2Error::Missing { name, .. } if name == "encoder.layer.1.mlp.fc2.bias"),
        "{e}"
    );
    let mut shape = base.clone();
    shape.insert(
        "encoder.layer.0.norm2.bias".into(),
        Tensor::zeros(3, DType::F32, &Device::Cpu).unwrap(),
    );
    let p = write(&shape, "shape.safetensors");
    let e = Dinov2::load(&p, Some(4), Dinov2Feature::Cls).err().unwrap();
    assert!(
        matches!(&e, Dinov2Error::Shape { name, found, .. } if name == "encoder.layer.0.norm2.bias" && found == &[3]),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A bf16 file reads as the f32 file of the same (bf16-rounded) values.
#[test]
fn reads_bf16_weights_as_f32() {
    let dir = std::env::temp_dir().join(format!("fitam-dinov2-bf16-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = fixture().join("small/model.safetensors");
    let base = candle_core::safetensors::load(&src, &Device::Cpu).unwrap();
    let bf16: HashMap<String, Tensor> = base
        .iter()
        .map(|(k, t)| (k.clone(), t.to_dtype(DType::BF16).unwrap()))
        .collect();
    let rounded: HashMap<String, Tensor> = bf16
        .iter()
        .map(|(k, t)| (k.clone(), t.to_dtype(DType::F32).unwrap()))
        .collect();
    let (pb, pf) = (dir.join("bf16.safetensors"), dir.join("f32.safetensors"));
    candle_core::safetensors::save(&bf16, &pb).unwrap();
    candle_core::safetensors::save(&rounded, &pf).unwrap();
    let x = Tensor::ones((2, 3, 42, 28), DType::F32, &Device::Cpu).unwrap();
    let yb = Dinov2::load(&pb, Some(4), Dinov2Feature::ClsMean)
        .unwrap()
        .forward(&x)
        .unwrap();
    let yf = Dinov2::load(&pf, Some(4), Dinov2Feature::ClsMean)
        .unwrap()
        .forward(&x)
        .unwrap();
    assert_eq!(max_abs_diff(&yb, &yf), 0.0);
    std::fs::remove_dir_all(&dir).unwrap();
}
