//! The networks' weights on disk: safetensors files in PyTorch layout.

use candle_core::{DType, Device, Tensor};

use super::{BackboneKind, ModelError, ModelSpec, RESNET18_PREFIX, TensorsError, WeightsError};

/// Reads the spec's tensors from a safetensors file, checking names, shapes, dtype and that
/// every value is finite.
pub fn load_weights(
    spec: &ModelSpec,
    path: &std::path::Path,
    device: &Device,
) -> Result<Vec<Tensor>, ModelError> {
    spec.validate()?;
    let file = || path.to_path_buf();
    let mut map =
        candle_core::safetensors::load(path, device).map_err(|source| WeightsError::Read {
            path: file(),
            source,
        })?;
    let shapes = spec.tensor_shapes();
    let mut out = Vec::with_capacity(shapes.len());
    for (name, shape) in &shapes {
        let t = map.remove(name).ok_or_else(|| WeightsError::Missing {
            path: file(),
            name: name.clone(),
        })?;
        if t.dtype() != DType::F32 {
            return Err(WeightsError::DType {
                path: file(),
                name: name.clone(),
                found: t.dtype(),
            }
            .into());
        }
        if t.dims() != shape.as_slice() {
            return Err(WeightsError::Shape {
                path: file(),
                name: name.clone(),
                found: t.dims().to_vec(),
                expected: shape.clone(),
            }
            .into());
        }
        let finite = t
            .flatten_all()?
            .to_vec1::<f32>()?
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err(WeightsError::NonFinite {
                path: file(),
                name: name.clone(),
            }
            .into());
        }
        out.push(t);
    }
    if spec.backbone == BackboneKind::ResNet18 {
        map.retain(|k, _| !k.starts_with(RESNET18_PREFIX));
    }
    if let Some(extra) = map.keys().next() {
        return Err(WeightsError::Unexpected {
            path: file(),
            name: extra.clone(),
        }
        .into());
    }
    Ok(out)
}

/// A frozen ResNet-18 from a safetensors file with torchvision's tensor names (under
/// `prefix`, empty for a plain `torchvision.models.resnet18().state_dict()` saved with
/// `safetensors.torch.save_file`). Returns the network and its tensors, named for saving under
/// [`RESNET18_PREFIX`].
pub fn load_resnet18(
    path: &std::path::Path,
    prefix: &str,
    device: &Device,
) -> Result<(crate::resnet::ResNet18, Vec<(String, Tensor)>), ModelError> {
    let map =
        candle_core::safetensors::load(path, device).map_err(|source| WeightsError::Read {
            path: path.into(),
            source,
        })?;
    let strip = if prefix.is_empty() {
        String::new()
    } else {
        format!("{prefix}.")
    };
    let mut named = Vec::new();
    let mut own = std::collections::HashMap::new();
    for (k, t) in map {
        if let Some(rest) = k.strip_prefix(&strip) {
            if rest.starts_with("fc.") || rest.ends_with("num_batches_tracked") {
                continue;
            }
            let t = t.to_dtype(DType::F32)?;
            named.push((format!("{RESNET18_PREFIX}.{rest}"), t.clone()));
            own.insert(rest.to_string(), t);
        }
    }
    named.sort_by(|a, b| a.0.cmp(&b.0));
    let vb = candle_nn::VarBuilder::from_tensors(own, DType::F32, device);
    let net = crate::resnet::ResNet18::new(vb).map_err(|source| WeightsError::NotResNet18 {
        path: path.into(),
        source,
    })?;
    Ok((net, named))
}

/// Writes tensors named by the spec, plus `extra` named ones (a ResNet-18 backbone), to a
/// safetensors file.
pub fn save_weights(
    spec: &ModelSpec,
    tensors: &[Tensor],
    extra: &[(String, Tensor)],
    path: &std::path::Path,
) -> Result<(), ModelError> {
    let shapes = spec.tensor_shapes();
    if shapes.len() != tensors.len()
        || shapes
            .iter()
            .zip(tensors)
            .any(|((_, s), t)| t.dims() != s.as_slice())
    {
        return Err(TensorsError::Mismatch.into());
    }
    let named: Vec<(String, Tensor)> = shapes
        .into_iter()
        .map(|(n, _)| n)
        .zip(tensors.iter().cloned())
        .chain(extra.iter().cloned())
        .collect();
    candle_core::safetensors::save(
        &named
            .into_iter()
            .collect::<std::collections::HashMap<_, _>>(),
        path,
    )
    .map_err(|source| {
        WeightsError::Write {
            path: path.into(),
            source,
        }
        .into()
    })
}
