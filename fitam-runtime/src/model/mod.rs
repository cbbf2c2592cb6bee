//! The far-field ensemble (paper §IV-C; reference §3): a convolutional backbone shared by an
//! ensemble of M linear heads per range bin. The output for a batch of slices is
//! `P[N][B][G]`, the mean over members of each head's softmax.
//!
//! # Backbone
//! Convolutions whose kernel equals their stride (k × k, stride k, no padding — a patchify
//! CNN), each with ReLU, `layers[i].channels` filters. Because the windows do not overlap,
//! each layer is one reshape and one matrix product over the whole batch, forward and
//! backward, which is what candle does fast on a CPU (its general convolution, backward
//! especially, is several times slower per multiply-add). The last feature map is averaged
//! over its columns only, keeping its rows: a slice's rows are distances (the 25–100 m ground
//! band lies a few rows below the horizon), so the heads of the near and far bins can read
//! different rows. Features F = `layers.last().channels · rows_out`. In PyTorch each layer is
//! `nn.Conv2d(c_in, c_out, k, stride=k)` + ReLU on NCHW input, with the same weights.
//!
//! # Tensors (safetensors, PyTorch layout)
//! `backbone.conv{i}.weight` \[C_out, C_in, 3, 3\], `backbone.conv{i}.bias` \[C_out\],
//! `heads.weight` \[B, M, G, F\], `heads.bias` \[B, M, G\], all f32. Inputs are RGB in \[0, 1\],
//! normalised with the ImageNet mean and std (as the reference), NCHW.

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::image::RgbView;

mod error;
mod weights;

pub use error::{ModelError, ModelInputError, SpecError, TensorsError, WeightsError};
pub use weights::{load_resnet18, load_weights, save_weights};

/// ImageNet channel means (reference `preprocessing_transforms.py`).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Shape of a model.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Range bins B.
    pub bins: usize,
    /// Cost classes G.
    pub classes: usize,
    /// Ensemble members M per bin.
    pub members: usize,
    /// Slice height, pixels.
    pub input_height: usize,
    /// Slice width, pixels.
    pub input_width: usize,
    /// The convolutions, first to last (the patchify backbone; empty for ResNet-18).
    pub layers: Vec<ConvLayer>,
    /// Which backbone computes the features.
    #[serde(default)]
    pub backbone: BackboneKind,
}

/// The feature extractor in front of the heads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackboneKind {
    /// The patchify CNN of `layers`, trained jointly with the heads or frozen.
    #[default]
    Patchify,
    /// A frozen torchvision ResNet-18 without its classifier (512 features after global
    /// average pooling), loaded from a safetensors state dict; its tensors are stored under
    /// `backbone.resnet18.` with torchvision's names.
    ResNet18,
    /// A frozen DINOv2 ViT ([`crate::dinov2`]) whose weights file the model card names
    /// ([`crate::ModelCard::dinov2`]); the model's own weights file holds only the heads.
    Dinov2 {
        /// Feature length F (D for the CLS token, 2 · D for CLS ⊕ mean patch token).
        features: usize,
    },
}

/// Prefix of a ResNet-18 backbone's tensors in a model's weights file.
pub const RESNET18_PREFIX: &str = "backbone.resnet18";

/// One k × k, stride-k convolution with ReLU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvLayer {
    /// Kernel size and stride.
    pub kernel: usize,
    /// Filters.
    pub channels: usize,
}

impl ConvLayer {
    /// A layer.
    pub const fn new(kernel: usize, channels: usize) -> Self {
        Self { kernel, channels }
    }
}

impl ModelSpec {
    /// Checks sizes.
    pub fn validate(&self) -> Result<(), SpecError> {
        if self.bins == 0 || self.classes < 2 || self.members == 0 {
            return Err(SpecError::Counts {
                bins: self.bins,
                classes: self.classes,
                members: self.members,
            });
        }
        if self.backbone == BackboneKind::ResNet18 {
            if self.input_height < 32 || self.input_width < 32 {
                return Err(SpecError::ResNetInput {
                    height: self.input_height,
                    width: self.input_width,
                });
            }
            return Ok(());
        }
        if let BackboneKind::Dinov2 { features } = self.backbone {
            if self.input_height < 14 || self.input_width < 14 || features == 0 {
                return Err(SpecError::Dinov2Input {
                    height: self.input_height,
                    width: self.input_width,
                    features,
                });
            }
            return Ok(());
        }
        if self.layers.is_empty() || self.layers.iter().any(|l| l.kernel == 0 || l.channels == 0) {
            return Err(SpecError::Layers {
                layers: self.layers.clone(),
            });
        }
        let stride: usize = self.layers.iter().map(|l| l.kernel).product();
        if self.input_height == 0
            || self.input_width == 0
            || !self.input_height.is_multiple_of(stride)
            || !self.input_width.is_multiple_of(stride)
        {
            return Err(SpecError::Stride {
                height: self.input_height,
                width: self.input_width,
                stride,
            });
        }
        Ok(())
    }

    /// Rows and columns of the last feature map.
    pub fn output_hw(&self) -> (usize, usize) {
        let stride: usize = self
            .layers
            .iter()
            .map(|l| l.kernel)
            .product::<usize>()
            .max(1);
        (self.input_height / stride, self.input_width / stride)
    }

    /// Feature length F.
    pub fn feature_dim(&self) -> usize {
        if self.backbone == BackboneKind::ResNet18 {
            return 512;
        }
        if let BackboneKind::Dinov2 { features } = self.backbone {
            return features;
        }
        self.layers.last().map_or(0, |l| l.channels) * self.output_hw().0
    }

    /// Every tensor's name and shape, in a fixed order.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut out = Vec::new();
        let mut c_in = 3;
        let layers: &[ConvLayer] = match self.backbone {
            BackboneKind::Patchify => &self.layers,
            BackboneKind::ResNet18 | BackboneKind::Dinov2 { .. } => &[],
        };
        for (i, l) in layers.iter().enumerate() {
            let (c, k) = (l.channels, l.kernel);
            out.push((format!("backbone.conv{i}.weight"), vec![c, c_in, k, k]));
            out.push((format!("backbone.conv{i}.bias"), vec![c]));
            c_in = c;
        }
        let (b, m, g) = (self.bins, self.members, self.classes);
        out.push(("heads.weight".into(), vec![b, m, g, self.feature_dim()]));
        out.push(("heads.bias".into(), vec![b, m, g]));
        out
    }

    /// Parameters in total.
    pub fn parameter_count(&self) -> usize {
        self.tensor_shapes()
            .iter()
            .map(|(_, s)| s.iter().product::<usize>())
            .sum()
    }

    /// Multiply-accumulates of one slice through the backbone and heads.
    pub fn macs_per_slice(&self) -> usize {
        let (mut h, mut w, mut c_in) = (self.input_height, self.input_width, 3);
        let mut macs = 0;
        for l in &self.layers {
            h /= l.kernel;
            w /= l.kernel;
            macs += h * w * l.channels * c_in * l.kernel * l.kernel;
            c_in = l.channels;
        }
        macs + self.bins * self.members * self.classes * self.feature_dim()
    }

    /// Seeded initial weights: He-uniform for the convolutions, small uniform heads, zero
    /// biases (candle's CPU generator cannot be seeded, so initialisation is done here).
    pub fn init(&self, seed: u64, device: &Device) -> Result<Vec<(String, Tensor)>, ModelError> {
        self.validate()?;
        let feature_dim = self.feature_dim();
        Ok(seeded_uniform(
            self.tensor_shapes(),
            seed,
            device,
            |name, shape| {
                // The heads see the feature vector; the backbone's He-uniform gain is √6.
                if name == "heads.weight" {
                    1.0 / (feature_dim as f32).sqrt()
                } else {
                    6f32.sqrt() / (shape[1..].iter().product::<usize>() as f32).sqrt()
                }
            },
        )?)
    }
}

/// Seeded initial tensors in `shapes` order, drawn from one ChaCha8 stream: biases zero, every
/// other tensor uniform in ±`bound(name, shape)`.
pub fn seeded_uniform<N: Into<String>>(
    shapes: Vec<(N, Vec<usize>)>,
    seed: u64,
    device: &Device,
    bound: impl Fn(&str, &[usize]) -> f32,
) -> Result<Vec<(String, Tensor)>, candle_core::Error> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    shapes
        .into_iter()
        .map(|(name, shape)| {
            let name: String = name.into();
            let n: usize = shape.iter().product();
            let data: Vec<f32> = if name.ends_with(".bias") {
                vec![0.0; n]
            } else {
                let a = bound(&name, &shape);
                (0..n).map(|_| rng.random_range(-a..a)).collect()
            };
            let t = Tensor::from_vec(data, shape, device)?;
            Ok((name, t))
        })
        .collect()
}

/// The network's tensors, in [`ModelSpec::tensor_shapes`] order, borrowed for a forward pass.
pub struct Network<'a> {
    spec: &'a ModelSpec,
    tensors: &'a [Tensor],
    resnet: Option<&'a crate::resnet::ResNet18>,
    dinov2: Option<&'a crate::dinov2::Dinov2>,
}

/// Checks each tensor's shape against `shapes` (name, dims), in order.
fn check_shapes(shapes: &[(String, Vec<usize>)], tensors: &[Tensor]) -> Result<(), TensorsError> {
    for ((name, shape), t) in shapes.iter().zip(tensors) {
        if t.dims() != shape.as_slice() {
            return Err(TensorsError::Shape {
                name: name.clone(),
                found: t.dims().to_vec(),
                expected: shape.clone(),
            });
        }
    }
    Ok(())
}

impl<'a> Network<'a> {
    /// Views `tensors` (from [`ModelSpec::init`], trainable vars or a weights file) as the net.
    pub fn new(spec: &'a ModelSpec, tensors: &'a [Tensor]) -> Result<Self, ModelError> {
        let shapes = spec.tensor_shapes();
        if shapes.len() != tensors.len() {
            return Err(TensorsError::Count {
                given: tensors.len(),
                expected: shapes.len(),
            }
            .into());
        }
        check_shapes(&shapes, tensors)?;
        if spec.backbone == BackboneKind::ResNet18 {
            return Err(TensorsError::NeedsResNet.into());
        }
        if matches!(spec.backbone, BackboneKind::Dinov2 { .. }) {
            return Err(TensorsError::NeedsDinov2.into());
        }
        Ok(Self {
            spec,
            tensors,
            resnet: None,
            dinov2: None,
        })
    }

    /// A ResNet-18 network: `heads` are the two head tensors, `resnet` the frozen backbone.
    pub fn with_resnet(
        spec: &'a ModelSpec,
        heads: &'a [Tensor],
        resnet: &'a crate::resnet::ResNet18,
    ) -> Result<Self, ModelError> {
        let shapes = spec.tensor_shapes();
        if spec.backbone != BackboneKind::ResNet18 || heads.len() != 2 {
            return Err(TensorsError::NotResNetHeads.into());
        }
        check_shapes(&shapes, heads)?;
        Ok(Self {
            spec,
            tensors: heads,
            resnet: Some(resnet),
            dinov2: None,
        })
    }

    /// A DINOv2 network: `heads` are the two head tensors, `dinov2` the frozen backbone, whose
    /// feature length must be the spec's.
    pub fn with_dinov2(
        spec: &'a ModelSpec,
        heads: &'a [Tensor],
        dinov2: &'a crate::dinov2::Dinov2,
    ) -> Result<Self, ModelError> {
        let fits = spec.backbone
            == BackboneKind::Dinov2 {
                features: dinov2.feature_dim(),
            };
        if !fits || heads.len() != 2 {
            return Err(TensorsError::NotDinov2Heads.into());
        }
        check_shapes(&spec.tensor_shapes(), heads)?;
        Ok(Self {
            spec,
            tensors: heads,
            resnet: None,
            dinov2: Some(dinov2),
        })
    }

    /// Backbone features \[N, F\] of normalised slices, NHWC \[N, H, W, 3\] (see
    /// [`slices_tensor`]).
    pub fn features(&self, x: &Tensor) -> Result<Tensor, ModelError> {
        let n = x.dims()[0];
        let (mut h, mut w, mut c) = (self.spec.input_height, self.spec.input_width, 3);
        if x.dims() != [n, h, w, c] {
            return Err(ModelInputError::Batch {
                found: x.dims().to_vec(),
                height: h,
                width: w,
            }
            .into());
        }
        if let Some(net) = self.dinov2 {
            return Ok(net.forward_nhwc(x)?);
        }
        if let Some(resnet) = self.resnet {
            let nchw = x.permute((0, 3, 1, 2))?.contiguous()?;
            return Ok(candle_nn::Module::forward(resnet, &nchw)?);
        }
        let mut x = x.clone();
        for (i, l) in self.spec.layers.iter().enumerate() {
            let (wt, b) = (&self.tensors[2 * i], &self.tensors[2 * i + 1]);
            let k = l.kernel;
            let (h2, w2) = (h / k, w / k);
            // Non-overlapping k × k windows as rows of (ky, kx, c): one matrix product.
            let patches = if k == 1 {
                x.reshape((n * h * w, c))?
            } else {
                x.reshape((n, h2, k, w2, k, c))?
                    .permute((0, 1, 3, 2, 4, 5))?
                    .contiguous()?
                    .reshape((n * h2 * w2, k * k * c))?
            };
            // PyTorch's [C_out, C_in, k, k] as [(ky, kx, c_in), C_out].
            let wm = wt
                .permute((0, 2, 3, 1))?
                .reshape((l.channels, k * k * c))?
                .t()?;
            x = patches
                .matmul(&wm)?
                .broadcast_add(&b.reshape((1, l.channels))?)?
                .relu()?
                .reshape((n, h2, w2, l.channels))?;
            (h, w, c) = (h2, w2, l.channels);
        }
        // Mean over columns, keep rows: [N, H', C] flattened row-major (row, channel).
        Ok(x.mean(2)?.reshape((n, self.spec.feature_dim()))?)
    }

    /// Logits \[N, B, M, G\] from features \[N, F\].
    pub fn head_logits(&self, features: &Tensor) -> Result<Tensor, ModelError> {
        let k = self.tensors.len();
        head_logits(
            self.spec,
            &self.tensors[k - 2],
            &self.tensors[k - 1],
            features,
        )
    }

    /// Ensemble class distribution \[N, B, G\]: the mean of the members' softmaxes.
    pub fn probabilities(&self, x: &Tensor) -> Result<Tensor, ModelError> {
        let logits = self.head_logits(&self.features(x)?)?;
        Ok(candle_nn::ops::softmax_last_dim(&logits)?.mean(2)?)
    }

    /// Like [`Network::probabilities`] but from the first `m` members only (the
    /// out-of-distribution check compares M = 15 with M = 1).
    pub fn probabilities_of_members(&self, x: &Tensor, m: usize) -> Result<Tensor, ModelError> {
        let m = m.clamp(1, self.spec.members);
        let logits = self
            .head_logits(&self.features(x)?)?
            .narrow(2, 0, m)?
            .contiguous()?;
        Ok(candle_nn::ops::softmax_last_dim(&logits)?.mean(2)?)
    }
}

/// Logits \[N, B, M, G\] of the heads `w` \[B, M, G, F\] and `b` \[B, M, G\] on features
/// \[N, F\].
pub fn head_logits(
    spec: &ModelSpec,
    w: &Tensor,
    b: &Tensor,
    features: &Tensor,
) -> Result<Tensor, ModelError> {
    let rows = spec.bins * spec.members * spec.classes;
    let n = features.dims()[0];
    let logits = features
        .matmul(&w.reshape((rows, spec.feature_dim()))?.t()?)?
        .broadcast_add(&b.reshape((1, rows))?)?;
    Ok(logits.reshape((n, spec.bins, spec.members, spec.classes))?)
}

/// Normalised NHWC input \[N, H, W, 3\] for the slices of `image` starting at `columns`,
/// each `width` px wide.
pub fn slices_tensor<'a>(
    image: impl Into<RgbView<'a>>,
    columns: &[u32],
    width: u32,
    device: &Device,
) -> Result<Tensor, ModelError> {
    let image = image.into();
    let mut data = Vec::new();
    append_slices(image, columns, width, &mut data)?;
    Ok(Tensor::from_vec(
        data,
        (columns.len(), image.height as usize, width as usize, 3),
        device,
    )?)
}

/// Appends the normalised HWC data of each slice to `out`.
pub fn append_slices<'a>(
    image: impl Into<RgbView<'a>>,
    columns: &[u32],
    width: u32,
    out: &mut Vec<f32>,
) -> Result<(), ModelError> {
    let image = image.into();
    image.check().map_err(ModelInputError::ImageData)?;
    let (w, h) = (image.width as usize, image.height as usize);
    let scale: [f32; 3] = core::array::from_fn(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
    let shift: [f32; 3] = core::array::from_fn(|c| IMAGENET_MEAN[c] / IMAGENET_STD[c]);
    for &col in columns {
        if col as usize + width as usize > w {
            return Err(ModelInputError::SliceOutside {
                column: col,
                width,
                image_width: w,
            }
            .into());
        }
        for r in 0..h {
            let row = &image.data[(r * w + col as usize) * 3..][..width as usize * 3];
            out.extend(
                row.iter()
                    .enumerate()
                    .map(|(i, &v)| v as f32 * scale[i % 3] - shift[i % 3]),
            );
        }
    }
    Ok(())
}
