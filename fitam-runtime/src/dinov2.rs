//! A frozen DINOv2 vision transformer (ViT-S/14, ViT-B/14, optionally with register tokens), in
//! inference mode, reading the Hugging Face `Dinov2Model` / `Dinov2WithRegistersModel`
//! safetensors layout (`model.safetensors` of `facebook/dinov2-small`, `-base`,
//! `facebook/dinov2-with-registers-small`, …). Written on candle-nn because
//! candle-transformers' DINOv2 breaks on batches > 1, resizes the positional embeddings
//! nearest-neighbour and uses another LayerNorm epsilon.
//!
//! # What it computes (checked against transformers 5.27.1, see `tests/dinov2.rs`)
//! - Patch embedding: a `p × p` stride-`p` convolution (p = 14); rows and columns past the last
//!   whole patch are dropped, as the convolution does.
//! - Tokens: CLS, then (with registers) the register tokens, then the patches; positional
//!   embeddings are added to CLS and patches before the registers are inserted.
//! - Positional embeddings: the square table of the checkpoint (37 × 37 for `image_size` 518)
//!   is resized to the input's patch grid (gh × gw, non-square for slices) with PyTorch's
//!   `interpolate(mode="bicubic", align_corners=False, size=(gh, gw))`: for `Dinov2Model`
//!   without antialiasing (Keys cubic a = −0.75, edge samples repeated), for
//!   `Dinov2WithRegistersModel` with `antialias=True` (a = −0.5, kernel widened by the
//!   downscale factor, weights renormalised at the edges). A grid equal to the table is used
//!   unchanged.
//! - Blocks: pre-norm attention and MLP (exact GELU, hidden = 4 · D), each scaled by its layer
//!   scale and added to the residual; LayerNorm ε = 1e-6; a final LayerNorm.
//! - Feature: the CLS token after the final LayerNorm (HF's `pooler_output`), or CLS ⊕ the
//!   mean of the patch tokens (registers excluded), as DINOv2's linear evaluation uses.
//!
//! # Input
//! NHWC (or NCHW through [`candle_core::Module`]) RGB in \[0, 1\] normalised with the ImageNet
//! mean and std, as HF's `BitImageProcessor` for DINOv2 does after its resize and crop; here
//! slices are fed at their own size (no resize, no crop), so H and W should be multiples of 14.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{D, DType, Device, IndexOp, Module, Tensor};
use candle_nn::{LayerNorm, Linear, VarBuilder};
use serde::{Deserialize, Serialize};

/// Head width of every DINOv2 ViT (S: 384 / 6, B: 768 / 12, L: 1024 / 16, g: 1536 / 24): the
/// head count a weights file cannot tell.
pub const DINOV2_HEAD_DIM: usize = 64;

/// Shape of a DINOv2 ViT (the fields of HF's `Dinov2Config` that change the tensors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dinov2Config {
    /// Token width D.
    pub hidden_size: usize,
    /// Transformer blocks.
    pub num_hidden_layers: usize,
    /// Attention heads (D must be a multiple).
    pub num_attention_heads: usize,
    /// Patch side p, pixels.
    pub patch_size: usize,
    /// MLP hidden width over D.
    pub mlp_ratio: usize,
    /// Side of the square image the positional table was trained for (518 → 37 × 37).
    pub image_size: usize,
    /// Register tokens (0: `Dinov2Model`; 4: `Dinov2WithRegistersModel`).
    pub num_register_tokens: usize,
    /// LayerNorm epsilon.
    pub layer_norm_eps: f64,
}

impl Dinov2Config {
    /// ViT-S/14 as `facebook/dinov2-small`.
    pub fn vit_s14() -> Self {
        Self {
            hidden_size: 384,
            num_hidden_layers: 12,
            num_attention_heads: 6,
            patch_size: 14,
            mlp_ratio: 4,
            image_size: 518,
            num_register_tokens: 0,
            layer_norm_eps: 1e-6,
        }
    }

    /// ViT-B/14 as `facebook/dinov2-base`.
    pub fn vit_b14() -> Self {
        Self {
            hidden_size: 768,
            num_attention_heads: 12,
            ..Self::vit_s14()
        }
    }

    /// The same network with `n` register tokens (`facebook/dinov2-with-registers-*`: 4).
    pub fn with_registers(self, n: usize) -> Self {
        Self {
            num_register_tokens: n,
            ..self
        }
    }

    /// Patches per side of the positional table.
    pub fn table_side(&self) -> usize {
        self.image_size / self.patch_size.max(1)
    }

    /// Whether the positional table is resized with antialiasing (as
    /// `Dinov2WithRegistersModel` does; `Dinov2Model` does not).
    pub fn antialias(&self) -> bool {
        self.num_register_tokens > 0
    }

    /// Checks sizes.
    pub fn validate(&self) -> Result<(), Dinov2ConfigError> {
        let bad = |field: &'static str, value: usize| Dinov2ConfigError::Field { field, value };
        if self.hidden_size == 0 {
            return Err(bad("hidden_size", 0));
        }
        if self.num_hidden_layers == 0 {
            return Err(bad("num_hidden_layers", 0));
        }
        if self.num_attention_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_attention_heads)
        {
            return Err(bad("num_attention_heads", self.num_attention_heads));
        }
        if self.patch_size == 0 {
            return Err(bad("patch_size", 0));
        }
        if self.mlp_ratio == 0 {
            return Err(bad("mlp_ratio", 0));
        }
        if self.image_size < self.patch_size {
            return Err(bad("image_size", self.image_size));
        }
        if !(self.layer_norm_eps > 0.0 && self.layer_norm_eps.is_finite()) {
            return Err(Dinov2ConfigError::Eps(self.layer_norm_eps));
        }
        Ok(())
    }

    /// Every tensor of the Hugging Face checkpoint, name and shape, in a fixed order.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let (d, p, g) = (self.hidden_size, self.patch_size, self.table_side());
        let mut out: Vec<(String, Vec<usize>)> = vec![
            ("embeddings.cls_token".into(), vec![1, 1, d]),
            ("embeddings.mask_token".into(), vec![1, d]),
            (
                "embeddings.position_embeddings".into(),
                vec![1, g * g + 1, d],
            ),
            (
                "embeddings.patch_embeddings.projection.weight".into(),
                vec![d, 3, p, p],
            ),
            (
                "embeddings.patch_embeddings.projection.bias".into(),
                vec![d],
            ),
        ];
        if self.num_register_tokens > 0 {
            out.push((
                "embeddings.register_tokens".into(),
                vec![1, self.num_register_tokens, d],
            ));
        }
        let h = d * self.mlp_ratio;
        for i in 0..self.num_hidden_layers {
            let l = format!("encoder.layer.{i}");
            let mut push = |n: &str, s: Vec<usize>| out.push((format!("{l}.{n}"), s));
            for norm in ["norm1", "norm2"] {
                push(&format!("{norm}.weight"), vec![d]);
                push(&format!("{norm}.bias"), vec![d]);
            }
            for lin in [
                "attention.attention.query",
                "attention.attention.key",
                "attention.attention.value",
                "attention.output.dense",
            ] {
                push(&format!("{lin}.weight"), vec![d, d]);
                push(&format!("{lin}.bias"), vec![d]);
            }
            push("layer_scale1.lambda1", vec![d]);
            push("layer_scale2.lambda1", vec![d]);
            push("mlp.fc1.weight", vec![h, d]);
            push("mlp.fc1.bias", vec![h]);
            push("mlp.fc2.weight", vec![d, h]);
            push("mlp.fc2.bias", vec![d]);
        }
        out.push(("layernorm.weight".into(), vec![d]));
        out.push(("layernorm.bias".into(), vec![d]));
        out
    }

    /// The configuration a checkpoint's tensors describe. The head count is `heads`, or
    /// D / [`DINOV2_HEAD_DIM`] (every released DINOv2); ε is 1e-6.
    pub fn infer(
        tensors: &HashMap<String, Tensor>,
        heads: Option<usize>,
        path: &Path,
    ) -> Result<Self, Dinov2Error> {
        let missing = |name: &str| Dinov2Error::Missing {
            path: path.into(),
            name: name.into(),
        };
        let dims = |name: &str| -> Result<Vec<usize>, Dinov2Error> {
            tensors
                .get(name)
                .map(|t| t.dims().to_vec())
                .ok_or_else(|| missing(name))
        };
        let proj = dims("embeddings.patch_embeddings.projection.weight")?;
        let pos = dims("embeddings.position_embeddings")?;
        let fc1 = dims("encoder.layer.0.mlp.fc1.weight")?;
        let (Some(&d), Some(&p), Some(&n_pos), Some(&h)) =
            (proj.first(), proj.last(), pos.get(1), fc1.first())
        else {
            return Err(missing("embeddings.patch_embeddings.projection.weight"));
        };
        let side = (1..=n_pos).find(|s| s * s + 1 >= n_pos).unwrap_or(0);
        let layers = (0..)
            .take_while(|i| tensors.contains_key(&format!("encoder.layer.{i}.norm1.weight")))
            .count();
        let registers = tensors
            .get("embeddings.register_tokens")
            .map_or(0, |t| t.dims().get(1).copied().unwrap_or(0));
        Ok(Self {
            hidden_size: d,
            num_hidden_layers: layers,
            num_attention_heads: heads.unwrap_or(d / DINOV2_HEAD_DIM),
            patch_size: p,
            mlp_ratio: h.checked_div(d).unwrap_or(0),
            image_size: side * p,
            num_register_tokens: registers,
            layer_norm_eps: 1e-6,
        })
    }

    /// Seeded random tensors of this shape (for tests and benchmarks): weights uniform in
    /// ±1/√fan-in, tables, scales and norms in ±1, biases zero.
    pub fn seeded_tensors(&self, seed: u64) -> Result<Vec<(String, Tensor)>, candle_core::Error> {
        crate::model::seeded_uniform(self.tensor_shapes(), seed, &Device::Cpu, |name, shape| {
            if name.ends_with(".weight") && shape.len() >= 2 {
                1.0 / (shape[1..].iter().product::<usize>() as f32).sqrt()
            } else {
                1.0
            }
        })
    }
}

/// A bad [`Dinov2Config`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Dinov2ConfigError {
    /// A size is zero or inconsistent.
    #[error(
        "dinov2 config: {field} = {value} is invalid (sizes > 0, hidden_size a multiple of num_attention_heads, image_size ≥ patch_size)"
    )]
    Field {
        /// The field.
        field: &'static str,
        /// Its value.
        value: usize,
    },
    /// `layer_norm_eps` is not finite and > 0.
    #[error("dinov2 config: layer_norm_eps must be > 0, got {0}")]
    Eps(f64),
}

/// What the backbone hands the heads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dinov2Feature {
    /// The CLS token after the final LayerNorm (D features).
    #[default]
    Cls,
    /// CLS ⊕ the mean patch token (2 · D features).
    ClsMean,
}

/// Why a DINOv2 backbone could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum Dinov2Error {
    /// File system.
    #[error("dinov2 weights `{path}`: cannot read")]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// Not a safetensors file.
    #[error("dinov2 weights `{path}`: not a safetensors file")]
    Read {
        /// The file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: candle_core::Error,
    },
    /// The file's tensors describe no valid configuration.
    #[error("dinov2 weights `{path}`: the tensors describe an unusable configuration")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        #[source]
        source: Dinov2ConfigError,
    },
    /// A tensor the layout needs is absent.
    #[error("dinov2 weights `{path}`: tensor `{name}` is missing")]
    Missing {
        /// The file.
        path: PathBuf,
        /// Its name.
        name: String,
    },
    /// A tensor of the file has another shape than the configuration's.
    #[error("dinov2 weights `{path}`: tensor `{name}` is {found:?}, expected {expected:?}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// Its name.
        name: String,
        /// Its shape.
        found: Vec<usize>,
        /// The configuration's.
        expected: Vec<usize>,
    },
    /// A tensor of the file is not part of the layout (another model, a classifier head).
    #[error("dinov2 weights `{path}`: unexpected tensor `{name}` (not a Dinov2Model layout)")]
    Unexpected {
        /// The file.
        path: PathBuf,
        /// Its name.
        name: String,
    },
    /// The file is not the one the model card names.
    #[error(
        "dinov2 weights `{path}`: SHA-256 is {found}, but the model was trained on a file with {expected}"
    )]
    Hash {
        /// The file.
        path: PathBuf,
        /// The card's hash.
        expected: String,
        /// The file's hash.
        found: String,
    },
    /// The file's configuration is not the one the model card records.
    #[error("dinov2 weights `{path}`: configuration {found:?} differs from the model card's")]
    ConfigMismatch {
        /// The file.
        path: PathBuf,
        /// The file's configuration.
        found: Box<Dinov2Config>,
    },
    /// The input is smaller than one patch or not \[N, H, W, 3\].
    #[error("dinov2 input: {dims:?} is not [N, H, W, 3] with H, W ≥ patch size {patch}")]
    Input {
        /// The input's shape.
        dims: Vec<usize>,
        /// Patch size.
        patch: usize,
    },
    /// Tensor arithmetic.
    #[error("dinov2: candle")]
    Candle(#[from] candle_core::Error),
}

/// One pre-norm transformer block.
struct Block {
    norm1: LayerNorm,
    query: Linear,
    key: Linear,
    value: Linear,
    dense: Linear,
    scale1: Tensor,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
    scale2: Tensor,
}

impl Block {
    fn new(cfg: &Dinov2Config, vb: VarBuilder) -> candle_core::Result<Self> {
        let (d, h) = (cfg.hidden_size, cfg.hidden_size * cfg.mlp_ratio);
        let ln = |name: &str| candle_nn::layer_norm(d, cfg.layer_norm_eps, vb.pp(name));
        let att = vb.pp("attention");
        Ok(Self {
            norm1: ln("norm1")?,
            query: candle_nn::linear(d, d, att.pp("attention.query"))?,
            key: candle_nn::linear(d, d, att.pp("attention.key"))?,
            value: candle_nn::linear(d, d, att.pp("attention.value"))?,
            dense: candle_nn::linear(d, d, att.pp("output.dense"))?,
            scale1: vb.get(d, "layer_scale1.lambda1")?,
            norm2: ln("norm2")?,
            fc1: candle_nn::linear(d, h, vb.pp("mlp.fc1"))?,
            fc2: candle_nn::linear(h, d, vb.pp("mlp.fc2"))?,
            scale2: vb.get(d, "layer_scale2.lambda1")?,
        })
    }

    /// `x` is \[N · T, D\] (tokens of N images, T each): one matrix product per linear layer.
    fn forward(&self, x: &Tensor, n: usize, heads: usize) -> candle_core::Result<Tensor> {
        let (rows, d) = x.dims2()?;
        let (t, hd) = (rows / n, d / heads);
        let y = self.norm1.forward(x)?;
        let split = |l: &Linear| -> candle_core::Result<Tensor> {
            l.forward(&y)?
                .reshape((n, t, heads, hd))?
                .transpose(1, 2)?
                .contiguous()
        };
        let (q, k, v) = (split(&self.query)?, split(&self.key)?, split(&self.value)?);
        let scores = (q.matmul(&k.t()?)? * (hd as f64).powf(-0.5))?;
        let att = candle_nn::ops::softmax_last_dim(&scores)?
            .matmul(&v)?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((rows, d))?;
        let x = (x + self.dense.forward(&att)?.broadcast_mul(&self.scale1)?)?;
        let m = self
            .fc2
            .forward(&self.fc1.forward(&self.norm2.forward(&x)?)?.gelu_erf()?)?;
        x + m.broadcast_mul(&self.scale2)?
    }
}

/// The DINOv2 backbone: normalised images → \[N, F\] features (see the module docs).
pub struct Dinov2 {
    config: Dinov2Config,
    feature: Dinov2Feature,
    cls_token: Tensor,
    registers: Option<Tensor>,
    pos_cls: Tensor,
    /// The positional table's patch part as \[side, side · D\].
    pos_table: Tensor,
    /// The patch convolution as a \[(ky, kx, c), D\] matrix for NHWC patches.
    patch_weight: Tensor,
    patch_bias: Tensor,
    blocks: Vec<Block>,
    norm: LayerNorm,
}

impl Dinov2 {
    /// The network on the tensors of `vb` (HF names, see [`Dinov2Config::tensor_shapes`]).
    pub fn new(
        config: Dinov2Config,
        feature: Dinov2Feature,
        vb: VarBuilder,
    ) -> Result<Self, Dinov2Error> {
        config.validate().map_err(|source| Dinov2Error::Config {
            path: PathBuf::new(),
            source,
        })?;
        let (d, p, g) = (config.hidden_size, config.patch_size, config.table_side());
        let e = vb.pp("embeddings");
        let cls_token = e.get((1, 1, d), "cls_token")?;
        // Read so that a checkpoint's layout is matched whole; unused in inference.
        e.get((1, d), "mask_token")?;
        let pos = e.get((1, g * g + 1, d), "position_embeddings")?;
        let registers = match config.num_register_tokens {
            0 => None,
            r => Some(e.get((1, r, d), "register_tokens")?),
        };
        let pe = e.pp("patch_embeddings.projection");
        let w = pe.get((d, 3, p, p), "weight")?;
        let patch_weight = w
            .permute((0, 2, 3, 1))?
            .reshape((d, p * p * 3))?
            .t()?
            .contiguous()?;
        let patch_bias = pe.get(d, "bias")?.reshape((1, d))?;
        let blocks = (0..config.num_hidden_layers)
            .map(|i| Block::new(&config, vb.pp(format!("encoder.layer.{i}"))))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let norm = candle_nn::layer_norm(d, config.layer_norm_eps, vb.pp("layernorm"))?;
        Ok(Self {
            pos_cls: pos.narrow(1, 0, 1)?,
            pos_table: pos.narrow(1, 1, g * g)?.reshape((g, g * d))?,
            config,
            feature,
            cls_token,
            registers,
            patch_weight,
            patch_bias,
            blocks,
            norm,
        })
    }

    /// A backbone from a safetensors file in the HF layout (f32, f16 or bf16; converted to
    /// f32). The configuration is read from the tensors' shapes (`heads` as in
    /// [`Dinov2Config::infer`]); every tensor must be the layout's, with its shape.
    pub fn load(
        path: &Path,
        heads: Option<usize>,
        feature: Dinov2Feature,
    ) -> Result<Self, Dinov2Error> {
        let map = candle_core::safetensors::load(path, &Device::Cpu).map_err(|source| {
            Dinov2Error::Read {
                path: path.into(),
                source,
            }
        })?;
        // transformers ≥ 5 names the attention projections q/k/v/o_proj in memory; a file
        // saved from its state dict is read as the Hub layout.
        let map: HashMap<String, Tensor> = map
            .into_iter()
            .map(|(k, t)| {
                let k = k
                    .replace(".attention.q_proj.", ".attention.attention.query.")
                    .replace(".attention.k_proj.", ".attention.attention.key.")
                    .replace(".attention.v_proj.", ".attention.attention.value.")
                    .replace(".attention.o_proj.", ".attention.output.dense.");
                (k, t)
            })
            .collect();
        let config = Dinov2Config::infer(&map, heads, path)?;
        config.validate().map_err(|source| Dinov2Error::Config {
            path: path.into(),
            source,
        })?;
        let mut own = HashMap::with_capacity(map.len());
        let mut map = map;
        for (name, shape) in config.tensor_shapes() {
            let t = map.remove(&name).ok_or_else(|| Dinov2Error::Missing {
                path: path.into(),
                name: name.clone(),
            })?;
            if t.dims() != shape.as_slice() {
                return Err(Dinov2Error::Shape {
                    path: path.into(),
                    name,
                    found: t.dims().to_vec(),
                    expected: shape,
                });
            }
            own.insert(name, t.to_dtype(DType::F32)?);
        }
        if let Some(name) = map.keys().min() {
            return Err(Dinov2Error::Unexpected {
                path: path.into(),
                name: name.clone(),
            });
        }
        let vb = VarBuilder::from_tensors(own, DType::F32, &Device::Cpu);
        Self::new(config, feature, vb)
    }

    /// The configuration.
    pub fn config(&self) -> &Dinov2Config {
        &self.config
    }

    /// The feature choice.
    pub fn feature(&self) -> Dinov2Feature {
        self.feature
    }

    /// Feature length F (D, or 2 · D for CLS ⊕ mean).
    pub fn feature_dim(&self) -> usize {
        match self.feature {
            Dinov2Feature::Cls => self.config.hidden_size,
            Dinov2Feature::ClsMean => 2 * self.config.hidden_size,
        }
    }

    /// The positional embeddings of a gh × gw patch grid, \[gh · gw, D\].
    fn positions(&self, gh: usize, gw: usize) -> candle_core::Result<Tensor> {
        let (g, d) = (self.config.table_side(), self.config.hidden_size);
        if gh == g && gw == g {
            return self.pos_table.reshape((g * g, d));
        }
        let aa = self.config.antialias();
        let dev = self.pos_table.device();
        let wh = Tensor::from_vec(resize_weights(g, gh, aa), (gh, g), dev)?;
        let ww = Tensor::from_vec(resize_weights(g, gw, aa), (1, gw, g), dev)?;
        let rows = wh.matmul(&self.pos_table)?.reshape((gh, g, d))?;
        ww.broadcast_as((gh, gw, g))?
            .contiguous()?
            .matmul(&rows)?
            .reshape((gh * gw, d))
    }

    /// Features \[N, F\] of normalised NHWC images \[N, H, W, 3\].
    pub fn forward_nhwc(&self, x: &Tensor) -> Result<Tensor, Dinov2Error> {
        let p = self.config.patch_size;
        let bad = || Dinov2Error::Input {
            dims: x.dims().to_vec(),
            patch: p,
        };
        let &[n, h, w, 3] = x.dims() else {
            return Err(bad());
        };
        let (gh, gw, d) = (h / p, w / p, self.config.hidden_size);
        if n == 0 || gh == 0 || gw == 0 {
            return Err(bad());
        }
        let patches = x
            .narrow(1, 0, gh * p)?
            .narrow(2, 0, gw * p)?
            .reshape((n, gh, p, gw, p, 3))?
            .permute((0, 1, 3, 2, 4, 5))?
            .contiguous()?
            .reshape((n * gh * gw, p * p * 3))?
            .matmul(&self.patch_weight)?
            .broadcast_add(&self.patch_bias)?
            .reshape((n, gh * gw, d))?
            .broadcast_add(&self.positions(gh, gw)?.unsqueeze(0)?)?;
        let cls = (&self.cls_token + &self.pos_cls)?.broadcast_as((n, 1, d))?;
        let r = self.config.num_register_tokens;
        let mut parts = vec![cls];
        if let Some(reg) = &self.registers {
            parts.push(reg.broadcast_as((n, r, d))?);
        }
        parts.push(patches);
        let t = 1 + r + gh * gw;
        let mut tokens = Tensor::cat(&parts, 1)?.reshape((n * t, d))?;
        for b in &self.blocks {
            tokens = b.forward(&tokens, n, self.config.num_attention_heads)?;
        }
        let out = self.norm.forward(&tokens)?.reshape((n, t, d))?;
        let cls = out.i((.., 0))?;
        Ok(match self.feature {
            Dinov2Feature::Cls => cls.contiguous()?,
            Dinov2Feature::ClsMean => {
                let mean = out.narrow(1, 1 + r, gh * gw)?.mean(1)?;
                Tensor::cat(&[cls, mean], D::Minus1)?
            }
        })
    }
}

impl Module for Dinov2 {
    /// Features \[N, F\] of normalised NCHW images (HF's `pixel_values`).
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let nhwc = x.permute((0, 2, 3, 1))?;
        self.forward_nhwc(&nhwc).map_err(candle_core::Error::wrap)
    }
}

/// Row-major \[out, in\] weights of PyTorch's 1-D bicubic resize (`align_corners=False`, the
/// scale in / out that `size=` gives), with or without `antialias`.
fn resize_weights(input: usize, output: usize, antialias: bool) -> Vec<f32> {
    let scale = input as f64 / output as f64;
    let mut out = vec![0f32; output * input];
    for (i, row) in out.chunks_mut(input).enumerate() {
        if antialias {
            // aten's `_compute_index_ranges_weights` with the PIL-style cubic (a = −0.5).
            let support = if scale >= 1.0 { 2.0 * scale } else { 2.0 };
            let invscale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
            let center = scale * (i as f64 + 0.5);
            let lo = ((center - support + 0.5) as i64).max(0) as usize;
            let hi = ((center + support + 0.5) as i64).min(input as i64) as usize;
            let ws: Vec<f64> = (lo..hi)
                .map(|j| cubic((j as f64 - center + 0.5) * invscale, -0.5))
                .collect();
            let total: f64 = ws.iter().sum();
            for (j, w) in (lo..hi).zip(ws) {
                row[j] += if total != 0.0 { w / total } else { w } as f32;
            }
        } else {
            // `upsample_bicubic2d`: Keys cubic a = −0.75 on the 4 nearest samples, indices
            // clamped to the edge.
            let x = scale * (i as f64 + 0.5) - 0.5;
            let x0 = x.floor();
            let t = x - x0;
            for (k, dx) in [-1i64, 0, 1, 2].into_iter().enumerate() {
                let j = (x0 as i64 + dx).clamp(0, input as i64 - 1) as usize;
                let dist = [t + 1.0, t, 1.0 - t, 2.0 - t][k];
                row[j] += cubic(dist, -0.75) as f32;
            }
        }
    }
    out
}

/// Keys' cubic convolution kernel with parameter `a`.
fn cubic(x: f64, a: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 {
        ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
    } else {
        0.0
    }
}

/// SHA-256 of a file, lower-case hex.
pub fn sha256_file(path: &Path) -> Result<String, Dinov2Error> {
    use sha2::Digest;
    use std::io::Read;
    let io = |source| Dinov2Error::Io {
        path: path.into(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut hasher = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// The model card's record of a DINOv2 backbone: enough to rebuild it and to refuse another
/// weights file. The model directory refers to the weights instead of copying them (ViT-B is
/// 346 MB, a public file identified by its hash).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dinov2Backbone {
    /// The network's shape.
    pub config: Dinov2Config,
    /// The feature the heads read.
    pub feature: Dinov2Feature,
    /// The weights file (absolute when recorded by training; a relative path is taken from
    /// the model directory).
    pub weights: PathBuf,
    /// SHA-256 of the weights file, lower-case hex.
    pub sha256: String,
}

impl Dinov2Backbone {
    /// Loads `path` and records it (absolute path, hash).
    pub fn load(
        path: &Path,
        heads: Option<usize>,
        feature: Dinov2Feature,
    ) -> Result<(Self, Dinov2), Dinov2Error> {
        let sha256 = sha256_file(path)?;
        let net = Dinov2::load(path, heads, feature)?;
        let weights = std::fs::canonicalize(path).map_err(|source| Dinov2Error::Io {
            path: path.into(),
            source,
        })?;
        Ok((
            Self {
                config: net.config().clone(),
                feature,
                weights,
                sha256,
            },
            net,
        ))
    }

    /// Rebuilds the recorded backbone, refusing a file whose hash or configuration differs.
    /// `base` is the model directory, for a relative `weights`.
    pub fn rebuild(&self, base: &Path) -> Result<Dinov2, Dinov2Error> {
        let path = base.join(&self.weights);
        self.config
            .validate()
            .map_err(|source| Dinov2Error::Config {
                path: path.clone(),
                source,
            })?;
        let found = sha256_file(&path)?;
        if found != self.sha256 {
            return Err(Dinov2Error::Hash {
                path,
                expected: self.sha256.clone(),
                found,
            });
        }
        let net = Dinov2::load(&path, Some(self.config.num_attention_heads), self.feature)?;
        if net.config() != &self.config {
            return Err(Dinov2Error::ConfigMismatch {
                path,
                found: Box::new(net.config().clone()),
            });
        }
        Ok(net)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each row of a resize matrix sums to 1 (a constant table stays constant), and a grid
    /// equal to the table is the identity.
    #[test]
    fn resize_rows_sum_to_one_and_identity_at_scale_one() {
        for aa in [false, true] {
            for (i, o) in [(37, 8), (37, 4), (16, 9), (7, 9), (5, 5)] {
                let w = resize_weights(i, o, aa);
                for row in w.chunks(i) {
                    let s: f32 = row.iter().sum();
                    assert!((s - 1.0).abs() < 1e-5, "{i}→{o} aa {aa}: {s}");
                }
            }
            let w = resize_weights(6, 6, aa);
            for (k, v) in w.iter().enumerate() {
                let expected = if k / 6 == k % 6 { 1.0 } else { 0.0 };
                assert!((v - expected).abs() < 1e-6, "aa {aa} [{k}] = {v}");
            }
        }
    }

    #[test]
    fn config_rejects_bad_heads() {
        let mut c = Dinov2Config::vit_s14();
        assert!(c.validate().is_ok());
        c.num_attention_heads = 5;
        assert!(matches!(
            c.validate(),
            Err(Dinov2ConfigError::Field {
                field: "num_attention_heads",
                ..
            })
        ));
    }
}
