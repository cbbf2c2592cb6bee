//! Camera images as the models read them.

/// Why an image was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    /// The pixel buffer's length is not `width · height · 3`.
    #[error("image data has {len} bytes, {width} × {height} RGB needs {expected}")]
    Size {
        /// Bytes given.
        len: usize,
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Bytes needed.
        expected: usize,
    },
}

/// An RGB8 image, row-major, row 0 at the top.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RgbImage {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `width · height · 3` bytes.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// Wraps `data`, checking its length.
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self, ImageError> {
        RgbView {
            width,
            height,
            data: &data,
        }
        .check()?;
        Ok(Self {
            width,
            height,
            data,
        })
    }
}

/// A borrowed RGB8 image: an [`RgbImage`] or pixels still in a shared-memory camera sample,
/// read by the model without a copy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RgbView<'a> {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// At least `width · height · 3` bytes, row-major; the model reads the first that many.
    pub data: &'a [u8],
}

impl RgbView<'_> {
    /// Checks that the pixels are exactly `width · height · 3` bytes: the one size rule of an
    /// image, for every reader.
    pub fn check(&self) -> Result<(), ImageError> {
        let expected = self.width as usize * self.height as usize * 3;
        if self.data.len() == expected {
            Ok(())
        } else {
            Err(ImageError::Size {
                len: self.data.len(),
                width: self.width,
                height: self.height,
                expected,
            })
        }
    }
}

impl<'a> From<&'a RgbImage> for RgbView<'a> {
    fn from(image: &'a RgbImage) -> Self {
        Self {
            width: image.width,
            height: image.height,
            data: &image.data,
        }
    }
}
