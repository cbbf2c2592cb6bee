//! The reference's patch classifier.

use candle_core::{Device, Tensor};

use fitam_runtime::model::{ModelError, TensorsError, seeded_uniform};

use super::{HadsellError, InputError};

use super::ops::forward;

/// The reference's patch classifier: Conv 3→16 6 × 6 "same" (PyTorch pads 2 before, 3 after)
/// → max-pool 2 → Conv 16→64 5 × 5 valid → flatten (PyTorch's C, H, W order) → linear → 2,
/// no activations. Tensors (PyTorch layout): `conv1.weight` \[16, 3, 6, 6\], `conv1.bias`,
/// `conv2.weight` \[64, 16, 5, 5\], `conv2.bias`, `fc.weight` \[2, F\], `fc.bias`.
#[derive(Debug, Clone)]
pub struct SpatialLabelNet {
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) tensors: Vec<Tensor>,
}

pub(super) const C1: usize = 16;
pub(super) const K1: usize = 6;
pub(super) const C2: usize = 64;
pub(super) const K2: usize = 5;

impl SpatialLabelNet {
    /// Tensor names and shapes for `rows × cols` patches.
    pub fn tensor_shapes(rows: usize, cols: usize) -> Vec<(&'static str, Vec<usize>)> {
        let f = C2 * (rows / 2 + 1 - K2) * (cols / 2 + 1 - K2);
        vec![
            ("conv1.weight", vec![C1, 3, K1, K1]),
            ("conv1.bias", vec![C1]),
            ("conv2.weight", vec![C2, C1, K2, K2]),
            ("conv2.bias", vec![C2]),
            ("fc.weight", vec![2, f]),
            ("fc.bias", vec![2]),
        ]
    }

    /// Seeded initial weights (uniform ±1/√fan_in, PyTorch's default scale; zero biases).
    pub fn init(rows: usize, cols: usize, seed: u64) -> Result<Self, HadsellError> {
        if rows < 10 || cols < 10 || !rows.is_multiple_of(2) || !cols.is_multiple_of(2) {
            return Err(HadsellError::NetPatchSize { rows, cols });
        }
        // PyTorch's default: uniform in ±1/√fan_in.
        let tensors = seeded_uniform(
            Self::tensor_shapes(rows, cols),
            seed,
            &Device::Cpu,
            |_, shape| 1.0 / (shape[1..].iter().product::<usize>() as f32).sqrt(),
        )?
        .into_iter()
        .map(|(_, t)| t)
        .collect();
        Ok(Self {
            rows,
            cols,
            tensors,
        })
    }

    /// A network from its tensors (checked against the shapes).
    pub fn from_tensors(
        rows: usize,
        cols: usize,
        tensors: Vec<Tensor>,
    ) -> Result<Self, HadsellError> {
        let shapes = Self::tensor_shapes(rows, cols);
        if tensors.len() != shapes.len()
            || shapes
                .iter()
                .zip(&tensors)
                .any(|((_, s), t)| t.dims() != s.as_slice())
        {
            let mismatch = shapes
                .iter()
                .zip(&tensors)
                .find(|((_, s), t)| t.dims() != s.as_slice());
            let error = match mismatch {
                Some(((name, shape), t)) => TensorsError::Shape {
                    name: (*name).to_owned(),
                    found: t.dims().to_vec(),
                    expected: shape.clone(),
                },
                None => TensorsError::Count {
                    given: tensors.len(),
                    expected: shapes.len(),
                },
            };
            return Err(ModelError::from(error).into());
        }
        Ok(Self {
            rows,
            cols,
            tensors,
        })
    }

    /// Writes the tensors to a safetensors file under their PyTorch names.
    pub fn save(&self, path: impl AsRef<std::path::Path>) -> Result<(), HadsellError> {
        let named: std::collections::HashMap<String, Tensor> =
            Self::tensor_shapes(self.rows, self.cols)
                .into_iter()
                .zip(&self.tensors)
                .map(|((n, _), t)| (n.to_string(), t.clone()))
                .collect();
        candle_core::safetensors::save(&named, path.as_ref()).map_err(|source| {
            HadsellError::Write {
                path: path.as_ref().into(),
                source,
            }
        })
    }

    /// The tensors, in [`SpatialLabelNet::tensor_shapes`] order.
    pub fn tensors(&self) -> &[Tensor] {
        &self.tensors
    }

    /// Logits \[N, 2\] (free, obstacle) of normalised NHWC patches \[N, rows, cols, 3\].
    pub fn logits(&self, x: &Tensor) -> Result<Tensor, HadsellError> {
        Ok(forward(&self.tensors, self.rows, self.cols, x)?)
    }

    /// P(obstacle) of each of the `data.len() / (rows · cols · 3)` patches in `data`.
    pub fn obstacle_probability(&self, data: &[f32]) -> Result<Vec<f32>, HadsellError> {
        let len = self.rows * self.cols * 3;
        if data.is_empty() || !data.len().is_multiple_of(len) {
            return Err(InputError::PatchData {
                len: data.len(),
                rows: self.rows,
                cols: self.cols,
            }
            .into());
        }
        let n = data.len() / len;
        let x = Tensor::from_slice(data, (n, self.rows, self.cols, 3), &Device::Cpu)?;
        let p = candle_nn::ops::softmax_last_dim(&self.logits(&x)?)?;
        Ok(p.narrow(1, 1, 1)?.flatten_all()?.to_vec1::<f32>()?)
    }
}
