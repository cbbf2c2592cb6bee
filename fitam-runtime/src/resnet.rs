//! ResNet-18 without its classifier, in inference mode, reading torchvision's tensor names
//! (`conv1`, `bn1`, `layer{1..4}.{0,1}.{conv,bn}{1,2}`, `layer{2..4}.0.downsample.{0,1}`): the
//! frozen backbone the reference code offers. Written here on candle-nn's layers rather than
//! taken from candle-transformers, whose hundred model families would be compiled for this
//! one network.

use candle_core::{D, Module, ModuleT, Result, Tensor};
use candle_nn::{BatchNorm, Conv2d, Conv2dConfig, VarBuilder, batch_norm, conv2d_no_bias};

/// Batch-norm epsilon of torchvision's ResNets.
const BN_EPS: f64 = 1e-5;

fn conv(
    c_in: usize,
    c_out: usize,
    k: usize,
    padding: usize,
    stride: usize,
    vb: VarBuilder,
) -> Result<Conv2d> {
    let cfg = Conv2dConfig {
        stride,
        padding,
        ..Default::default()
    };
    conv2d_no_bias(c_in, c_out, k, cfg, vb)
}

/// Two 3 × 3 convolutions with batch norm, plus the shortcut (a strided 1 × 1 convolution
/// where the shape changes).
#[derive(Clone)]
struct BasicBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    downsample: Option<(Conv2d, BatchNorm)>,
}

impl BasicBlock {
    fn new(c_in: usize, c_out: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let downsample = if stride != 1 || c_in != c_out {
            let d = vb.pp("downsample");
            Some((
                conv(c_in, c_out, 1, 0, stride, d.pp(0))?,
                batch_norm(c_out, BN_EPS, d.pp(1))?,
            ))
        } else {
            None
        };
        Ok(Self {
            conv1: conv(c_in, c_out, 3, 1, stride, vb.pp("conv1"))?,
            bn1: batch_norm(c_out, BN_EPS, vb.pp("bn1"))?,
            conv2: conv(c_out, c_out, 3, 1, 1, vb.pp("conv2"))?,
            bn2: batch_norm(c_out, BN_EPS, vb.pp("bn2"))?,
            downsample,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.bn2.forward_t(
            &self
                .bn1
                .forward_t(&self.conv1.forward(x)?, false)?
                .relu()?
                .apply(&self.conv2)?,
            false,
        )?;
        let shortcut = match &self.downsample {
            Some((c, bn)) => bn.forward_t(&c.forward(x)?, false)?,
            None => x.clone(),
        };
        (shortcut + y)?.relu()
    }
}

/// ResNet-18 up to the global average pool: NCHW images → \[N, 512\] features.
#[derive(Clone)]
pub struct ResNet18 {
    conv1: Conv2d,
    bn1: BatchNorm,
    blocks: Vec<BasicBlock>,
}

impl ResNet18 {
    /// The network on the tensors of `vb` (torchvision names; `fc.*` is not read).
    pub fn new(vb: VarBuilder) -> Result<Self> {
        let mut blocks = Vec::with_capacity(8);
        let mut c_in = 64;
        for (layer, c_out) in [64usize, 128, 256, 512].into_iter().enumerate() {
            let lv = vb.pp(format!("layer{}", layer + 1));
            for index in 0..2 {
                let stride = if index == 0 && layer > 0 { 2 } else { 1 };
                blocks.push(BasicBlock::new(c_in, c_out, stride, lv.pp(index))?);
                c_in = c_out;
            }
        }
        Ok(Self {
            conv1: conv(3, 64, 7, 3, 2, vb.pp("conv1"))?,
            bn1: batch_norm(64, BN_EPS, vb.pp("bn1"))?,
            blocks,
        })
    }
}

impl Module for ResNet18 {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        // torchvision's 3 × 3 stride-2 max pool pads with −∞; after the ReLU every value is
        // ≥ 0, so repeating the edge gives the same maxima.
        let mut x = self
            .bn1
            .forward_t(&self.conv1.forward(x)?, false)?
            .relu()?
            .pad_with_same(D::Minus1, 1, 1)?
            .pad_with_same(D::Minus2, 1, 1)?
            .max_pool2d_with_stride(3, 2)?;
        for b in &self.blocks {
            x = b.forward(&x)?;
        }
        x.mean(D::Minus1)?.mean(D::Minus1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    /// The tensors read are exactly torchvision's `resnet18().state_dict()` without `fc.*` and
    /// `num_batches_tracked`: 100 tensors, 11,176,512 parameters plus 9,600 running statistics.
    #[test]
    fn reads_torchvisions_resnet18_tensors() {
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = ResNet18::new(vb).unwrap();
        let data = varmap.data().lock().unwrap();
        let count = |f: &dyn Fn(&str) -> bool| -> usize {
            data.iter()
                .filter(|(k, _)| f(k))
                .map(|(_, v)| v.as_tensor().elem_count())
                .sum()
        };
        assert_eq!(data.len(), 100);
        assert_eq!(count(&|k| !k.contains("running_")), 11_176_512);
        assert_eq!(count(&|k| k.contains("running_")), 9_600);
        for (name, dims) in [
            ("conv1.weight", vec![64, 3, 7, 7]),
            ("layer1.1.conv2.weight", vec![64, 64, 3, 3]),
            ("layer2.0.conv1.weight", vec![128, 64, 3, 3]),
            ("layer2.0.downsample.0.weight", vec![128, 64, 1, 1]),
            ("layer3.0.downsample.1.running_var", vec![256]),
            ("layer4.1.bn2.bias", vec![512]),
        ] {
            assert_eq!(data[name].as_tensor().dims(), dims, "{name}");
        }
        assert!(!data.contains_key("layer1.0.downsample.0.weight"));
        drop(data);
        let x = Tensor::zeros((2, 3, 64, 32), DType::F32, &Device::Cpu).unwrap();
        assert_eq!(net.forward(&x).unwrap().dims(), [2, 512]);
    }
}
