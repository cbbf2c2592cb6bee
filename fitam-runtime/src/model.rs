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

use candle_core::{DType, Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::image::RgbView;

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

/// Why a model could not be made, loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The spec is unusable ([`ModelSpec::validate`]).
    #[error(transparent)]
    Spec(#[from] SpecError),
    /// Tensors handed to a network or to [`save_weights`] do not fit the spec.
    #[error(transparent)]
    Tensors(#[from] TensorsError),
    /// A weights file cannot be read or written, or does not match the spec (boxed: it is
    /// the largest and the rarest).
    #[error(transparent)]
    Weights(Box<WeightsError>),
    /// An input does not fit the model.
    #[error(transparent)]
    Input(#[from] ModelInputError),
    /// candle failed.
    #[error("candle")]
    Candle(#[from] candle_core::Error),
}

impl From<WeightsError> for ModelError {
    fn from(e: WeightsError) -> Self {
        ModelError::Weights(Box::new(e))
    }
}

/// Why a [`ModelSpec`] is unusable ([`ModelSpec::validate`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// `bins` or `members` is 0, or `classes` is below 2.
    #[error("model spec: bins {bins}, classes {classes}, members {members}: need ≥ 1, ≥ 2, ≥ 1")]
    Counts {
        /// Range bins B.
        bins: usize,
        /// Classes G.
        classes: usize,
        /// Members M.
        members: usize,
    },
    /// A ResNet-18 spec reads slices smaller than 32 × 32 px.
    #[error("model spec: ResNet-18 needs inputs of at least 32 × 32 px, got {height} × {width}")]
    ResNetInput {
        /// Input rows.
        height: usize,
        /// Input columns.
        width: usize,
    },
    /// A patchify spec has no layers, or a layer with a zero kernel or no channels.
    #[error("model spec: layers {layers:?} must be non-empty with kernels and channels > 0")]
    Layers {
        /// The spec's layers.
        layers: Vec<ConvLayer>,
    },
    /// A patchify spec's input is empty or not a multiple of the layers' total stride.
    #[error(
        "model spec: input {height} × {width} px must be a non-zero multiple of the layers' total stride {stride}"
    )]
    Stride {
        /// Input rows.
        height: usize,
        /// Input columns.
        width: usize,
        /// Product of the layers' kernels.
        stride: usize,
    },
}

/// Why tensors do not fit a spec ([`Network::new`], [`Network::with_resnet`],
/// [`save_weights`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TensorsError {
    /// More or fewer tensors than the spec names.
    #[error("model spec: {given} tensors given, the spec has {expected}")]
    Count {
        /// Tensors given.
        given: usize,
        /// Tensors the spec names.
        expected: usize,
    },
    /// A tensor's shape is not the spec's.
    #[error("model spec: tensor `{name}` is {found:?}, the spec needs {expected:?}")]
    Shape {
        /// Tensor name.
        name: String,
        /// Its shape.
        found: Vec<usize>,
        /// The spec's shape.
        expected: Vec<usize>,
    },
    /// [`Network::new`] was given a ResNet-18 spec.
    #[error("model spec: a ResNet-18 model needs its backbone: use Network::with_resnet")]
    NeedsResNet,
    /// [`Network::with_resnet`] was given a patchify spec or not exactly two head tensors.
    #[error("model spec: with_resnet takes a ResNet-18 spec and its two head tensors")]
    NotResNetHeads,
    /// [`save_weights`] was given tensors whose count or shapes differ from the spec's.
    #[error("model spec: the tensors do not match the spec's names and shapes")]
    Mismatch,
}

/// Why a weights file could not be read or written, or does not match the spec
/// ([`load_weights`], [`load_resnet18`], [`save_weights`]).
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file cannot be read as safetensors (missing, unreadable, corrupt).
    #[error("weights `{path}`: cannot read a safetensors file")]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// Cause.
        #[source]
        source: candle_core::Error,
    },
    /// The file cannot be written.
    #[error("weights `{path}`: cannot write")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Cause.
        #[source]
        source: candle_core::Error,
    },
    /// A tensor the spec names is not in the file.
    #[error("weights `{path}`: tensor `{name}` is missing")]
    Missing {
        /// The file.
        path: std::path::PathBuf,
        /// Tensor name.
        name: String,
    },
    /// A tensor is not f32.
    #[error("weights `{path}`: tensor `{name}` is {found:?}, expected F32")]
    DType {
        /// The file.
        path: std::path::PathBuf,
        /// Tensor name.
        name: String,
        /// Its dtype.
        found: DType,
    },
    /// A tensor's shape is not the model card's.
    #[error("weights `{path}`: tensor `{name}` is {found:?}, the model card says {expected:?}")]
    Shape {
        /// The file.
        path: std::path::PathBuf,
        /// Tensor name.
        name: String,
        /// Its shape.
        found: Vec<usize>,
        /// The spec's shape.
        expected: Vec<usize>,
    },
    /// A tensor holds NaN or infinite values.
    #[error("weights `{path}`: tensor `{name}` holds NaN or infinite values")]
    NonFinite {
        /// The file.
        path: std::path::PathBuf,
        /// Tensor name.
        name: String,
    },
    /// The file holds a tensor the spec does not name.
    #[error("weights `{path}`: unexpected tensor `{name}`")]
    Unexpected {
        /// The file.
        path: std::path::PathBuf,
        /// Tensor name.
        name: String,
    },
    /// The tensors under the prefix do not build a ResNet-18 (missing or misshapen).
    #[error("weights `{path}`: not a ResNet-18 state dict")]
    NotResNet18 {
        /// The file.
        path: std::path::PathBuf,
        /// Cause.
        #[source]
        source: candle_core::Error,
    },
}

/// Why an input does not fit the model ([`Network::features`], [`append_slices`],
/// [`crate::FarFieldModel::predict`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelInputError {
    /// A batch is not NHWC `[N, input_height, input_width, 3]`.
    #[error("input: batch is {found:?}, the model reads [N, {height}, {width}, 3]")]
    Batch {
        /// The batch's shape.
        found: Vec<usize>,
        /// Rows the model reads.
        height: usize,
        /// Columns the model reads.
        width: usize,
    },
    /// An image's pixel buffer is not `width · height · 3` bytes.
    #[error("input: image data has {len} bytes, {width} × {height} RGB needs {expected}")]
    ImageData {
        /// Bytes given.
        len: usize,
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
        /// Bytes needed.
        expected: usize,
    },
    /// A slice reaches past the image's right edge.
    #[error("input: slice at column {column}, {width} px wide, leaves the {image_width}-px image")]
    SliceOutside {
        /// First column of the slice.
        column: u32,
        /// Slice width.
        width: u32,
        /// Image width.
        image_width: usize,
    },
    /// A frame's height is not the model's input height.
    #[error("input: frame is {height} px high, the model reads {expected} px")]
    FrameHeight {
        /// The frame's rows.
        height: u32,
        /// The model's input rows.
        expected: usize,
    },
    /// A frame's width is not the panorama width the model was trained on.
    #[error("input: frame is {width} px wide, the model was trained on {expected}-px panoramas")]
    FrameWidth {
        /// The frame's columns.
        width: u32,
        /// The card's panorama width.
        expected: u32,
    },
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
        self.layers.last().map_or(0, |l| l.channels) * self.output_hw().0
    }

    /// Every tensor's name and shape, in a fixed order.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut out = Vec::new();
        let mut c_in = 3;
        let layers: &[ConvLayer] = match self.backbone {
            BackboneKind::Patchify => &self.layers,
            BackboneKind::ResNet18 => &[],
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
        for ((name, shape), t) in shapes.iter().zip(tensors) {
            if t.dims() != shape.as_slice() {
                return Err(TensorsError::Shape {
                    name: name.clone(),
                    found: t.dims().to_vec(),
                    expected: shape.clone(),
                }
                .into());
            }
        }
        if spec.backbone == BackboneKind::ResNet18 {
            return Err(TensorsError::NeedsResNet.into());
        }
        Ok(Self {
            spec,
            tensors,
            resnet: None,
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
        for ((name, shape), t) in shapes.iter().zip(heads) {
            if t.dims() != shape.as_slice() {
                return Err(TensorsError::Shape {
                    name: name.clone(),
                    found: t.dims().to_vec(),
                    expected: shape.clone(),
                }
                .into());
            }
        }
        Ok(Self {
            spec,
            tensors: heads,
            resnet: Some(resnet),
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
    let (w, h) = (image.width as usize, image.height as usize);
    if image.data.len() != w * h * 3 {
        return Err(ModelInputError::ImageData {
            len: image.data.len(),
            width: w,
            height: h,
            expected: w * h * 3,
        }
        .into());
    }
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
