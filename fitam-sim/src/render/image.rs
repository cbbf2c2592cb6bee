//! The rendered frame: packed 8-bit RGB, rows top to bottom.

use std::ops::Range;
use std::path::Path;

use image::error::{ParameterError, ParameterErrorKind};
use image::{ExtendedColorType, ImageError, ImageFormat};

/// An 8-bit RGB image, row-major, row 0 at the top; pixel (x, y) starts at byte
/// `3 · (y · width + x)`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Image {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `3 · width · height` bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            rgb: vec![0; 3 * width as usize * height as usize],
        }
    }

    /// Makes the image `width × height`, reusing its buffer (no allocation when the size is
    /// unchanged). Pixel contents are unspecified afterwards.
    pub fn resize(&mut self, width: u32, height: u32) {
        self.width = width;
        self.height = height;
        self.rgb.resize(3 * width as usize * height as usize, 0);
    }

    /// Pixel (x, y). Panics outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside the image"
        );
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// A copy of columns `columns` (e.g. one slice's, from
    /// [`SliceLayout::slice_columns`](fitam_core::SliceLayout::slice_columns)), clipped to the
    /// image.
    pub fn crop_columns(&self, columns: Range<u32>) -> Image {
        let start = columns.start.min(self.width);
        let end = columns.end.clamp(start, self.width);
        let w = end - start;
        let mut rgb = Vec::with_capacity(3 * w as usize * self.height as usize);
        for y in 0..self.height as usize {
            let row = 3 * y * self.width as usize;
            rgb.extend_from_slice(&self.rgb[row + 3 * start as usize..row + 3 * end as usize]);
        }
        Image {
            width: w,
            height: self.height,
            rgb,
        }
    }

    /// Writes the image as an 8-bit RGB PNG. Fails on an I/O error or when `rgb` does not
    /// hold `3 · width · height` bytes.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), ImageError> {
        if self.rgb.len() != 3 * self.width as usize * self.height as usize {
            return Err(ImageError::Parameter(ParameterError::from_kind(
                ParameterErrorKind::DimensionMismatch,
            )));
        }
        image::save_buffer_with_format(
            path,
            &self.rgb,
            self.width,
            self.height,
            ExtendedColorType::Rgb8,
            ImageFormat::Png,
        )
    }
}
