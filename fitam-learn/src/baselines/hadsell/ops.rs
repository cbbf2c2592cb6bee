//! The classifier's convolution as candle ops of its own (im2col / col2im).

use candle_core::Tensor;

use fitam_runtime::model::{ModelError, ModelInputError};

/// im2col of a k × k convolution without padding: NHWC \[N, H, W, C\] → \[N·(H−k+1)·(W−k+1),
/// k·k·C\] ordered (ky, kx, c). A candle op of its own: each (output pixel, kernel row) is one
/// contiguous run of k·C values, copied whole, and the backward pass adds the runs back
/// ([`Col2Im`]). Built from candle's ops it was 3–20× slower: k² narrowed copies concatenated
/// along a 3- or 16-wide channel axis, an `index_select` (one index per value), or candle's
/// NCHW `conv2d`, whose backward pass is a transposed convolution.
use super::net::{C1, K1};

fn im2col(x: &Tensor, k: usize) -> Result<Tensor, candle_core::Error> {
    x.contiguous()?.apply_op1(Im2Col { k })
}

struct Im2Col {
    k: usize,
}

/// The f32 values of a contiguous layout.
fn contiguous_f32<'a>(
    storage: &'a candle_core::CpuStorage,
    layout: &candle_core::Layout,
    op: &'static str,
) -> Result<&'a [f32], candle_core::Error> {
    let candle_core::CpuStorage::F32(v) = storage else {
        candle_core::bail!("{op}: f32 tensors only");
    };
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => Err(candle_core::Error::RequiresContiguous { op }),
    }
}

impl candle_core::CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col-nhwc"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape), candle_core::Error> {
        let (n, h, w, c) = layout.shape().dims4()?;
        let k = self.k;
        if k == 0 || k > h || k > w {
            candle_core::bail!("im2col: kernel {k} on a {h} × {w} image");
        }
        let src = contiguous_f32(storage, layout, "im2col-nhwc")?;
        let (ho, wo, run) = (h + 1 - k, w + 1 - k, k * c);
        let mut dst = Vec::with_capacity(n * ho * wo * k * run);
        for img in src.chunks_exact(h * w * c) {
            for oy in 0..ho {
                for ox in 0..wo {
                    for ky in 0..k {
                        let at = ((oy + ky) * w + ox) * c;
                        dst.extend_from_slice(&img[at..at + run]);
                    }
                }
            }
        }
        Ok((
            candle_core::CpuStorage::F32(dst),
            (n * ho * wo, k * k * c).into(),
        ))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<Option<Tensor>, candle_core::Error> {
        let (_, h, w, c) = arg.dims4()?;
        let col2im = Col2Im { k: self.k, h, w, c };
        Ok(Some(grad_res.contiguous()?.apply_op1_no_bwd(&col2im)?))
    }
}

/// The adjoint of [`Im2Col`]: \[N·Ho·Wo, k·k·C\] → NHWC \[N, H, W, C\], each run added back
/// where it was taken from.
struct Col2Im {
    k: usize,
    h: usize,
    w: usize,
    c: usize,
}

impl candle_core::CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im-nhwc"
    }

    fn cpu_fwd(
        &self,
        storage: &candle_core::CpuStorage,
        layout: &candle_core::Layout,
    ) -> Result<(candle_core::CpuStorage, candle_core::Shape), candle_core::Error> {
        let Self { k, h, w, c } = *self;
        let (ho, wo, run) = (h + 1 - k, w + 1 - k, k * c);
        let (rows, cols) = layout.shape().dims2()?;
        if cols != k * run || !rows.is_multiple_of(ho * wo) {
            candle_core::bail!("col2im: [{rows}, {cols}] is not im2col of {h} × {w} × {c}, k {k}");
        }
        let src = contiguous_f32(storage, layout, "col2im-nhwc")?;
        let n = rows / (ho * wo);
        let mut dst = vec![0f32; n * h * w * c];
        let mut runs = src.chunks_exact(run);
        for img in dst.chunks_exact_mut(h * w * c) {
            for oy in 0..ho {
                for ox in 0..wo {
                    for ky in 0..k {
                        let at = ((oy + ky) * w + ox) * c;
                        let from = runs.next().expect("sizes checked above");
                        for (d, s) in img[at..at + run].iter_mut().zip(from) {
                            *d += s;
                        }
                    }
                }
            }
        }
        Ok((candle_core::CpuStorage::F32(dst), (n, h, w, c).into()))
    }
}

/// A convolution as one matrix product: PyTorch weight \[C_out, C_in, k, k\].
fn conv(x: &Tensor, w: &Tensor, b: &Tensor) -> Result<Tensor, candle_core::Error> {
    let (c_out, c_in, k, _) = w.dims4()?;
    let (n, h, w_in, _) = x.dims4()?;
    let (ho, wo) = (h + 1 - k, w_in + 1 - k);
    let wm = w
        .permute((0, 2, 3, 1))?
        .reshape((c_out, k * k * c_in))?
        .t()?;
    im2col(x, k)?
        .matmul(&wm)?
        .broadcast_add(&b.reshape((1, c_out))?)?
        .reshape((n, ho, wo, c_out))
}

pub(super) fn forward(
    t: &[Tensor],
    rows: usize,
    cols: usize,
    x: &Tensor,
) -> Result<Tensor, ModelError> {
    let n = x.dims()[0];
    if x.dims() != [n, rows, cols, 3] {
        return Err(ModelInputError::Batch {
            found: x.dims().to_vec(),
            height: rows,
            width: cols,
        }
        .into());
    }
    // "same" padding of an even kernel: (k − 1) / 2 before, the rest after (PyTorch).
    let (before, after) = ((K1 - 1) / 2, K1 - 1 - (K1 - 1) / 2);
    let xp = x
        .pad_with_zeros(1, before, after)?
        .pad_with_zeros(2, before, after)?;
    let y = conv(&xp, &t[0], &t[1])?;
    let y = y
        .reshape((n, rows / 2, 2, cols / 2, 2, C1))?
        .max(4)?
        .max(2)?;
    let y = conv(&y, &t[2], &t[3])?;
    let f = y.permute((0, 3, 1, 2))?.flatten_from(1)?;
    Ok(f.matmul(&t[4].t()?)?
        .broadcast_add(&t[5].reshape((1, 2))?)?)
}
