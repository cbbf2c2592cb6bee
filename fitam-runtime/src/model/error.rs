//! Why a model could not be made, loaded or run: one error enum per step.

use candle_core::DType;

use super::ConvLayer;
// Only what the docs link to.
#[cfg(doc)]
use super::{ModelSpec, Network, append_slices, load_resnet18, load_weights, save_weights};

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
    /// The DINOv2 backbone.
    #[error(transparent)]
    Dinov2(Box<crate::dinov2::Dinov2Error>),
    /// The network's class distribution is not finite: finite weights that overflow on this
    /// input (found by fuzzing the model loader).
    #[error(
        "the model's output is not finite at element {index} ({value}): its weights overflow on this input"
    )]
    NonFiniteOutput {
        /// Element of the flattened `P[N][B][G]`.
        index: usize,
        /// The value.
        value: f32,
    },
}

impl From<crate::dinov2::Dinov2Error> for ModelError {
    fn from(e: crate::dinov2::Dinov2Error) -> Self {
        ModelError::Dinov2(Box::new(e))
    }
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
    /// A DINOv2 spec's input is smaller than a patch or its feature length is 0.
    #[error(
        "model spec: DINOv2 needs inputs of at least 14 × 14 px and features > 0, got {height} × {width}, {features}"
    )]
    Dinov2Input {
        /// Slice height.
        height: usize,
        /// Slice width.
        width: usize,
        /// Feature length.
        features: usize,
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
    /// A DINOv2 spec was given to [`Network::new`].
    #[error("model spec: a DINOv2 model needs its backbone: use Network::with_dinov2")]
    NeedsDinov2,
    /// [`Network::with_dinov2`] was given another spec, heads, or a backbone of another
    /// feature length.
    #[error(
        "model spec: with_dinov2 takes a DINOv2 spec of the backbone's feature length and its two head tensors"
    )]
    NotDinov2Heads,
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
    #[error("input: {0}")]
    ImageData(crate::image::ImageError),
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
