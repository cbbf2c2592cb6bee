//! A ROS `CameraInfo` ↔ fitam's [`CameraIntrinsics`], and camera images → RGB8.
//!
//! fitam's forward camera is a pinhole with the principal point at the image centre; its
//! columns and rows are independent (`f = (W/2)/tan(fov/2)` across, rows evenly spaced in
//! tangent over `vertical_fov`, the centre row at `tan(pitch)`), so non-square pixels are
//! exact. A real `K = [fx 0 cx; 0 fy cy; 0 0 1]` maps as:
//! - **columns**: the image is cropped to the widest column range symmetric about the principal
//!   point (ROS puts pixel centres on integers, so the principal point is at continuous column
//!   `cx + ½`); the crop's centre is within ¼ px of it. `fov = 2·atan((W_crop/2)/fx)`;
//! - **rows**: all rows are kept. `vertical_fov = 2·atan(H/(2·fy))`, and the shifted-lens
//!   `pitch = atan((cy + ½ − H/2)/fy)`: exact for a camera whose optical axis is level; a
//!   tilted camera's rows are not evenly spaced in tangent, so its tilt is not modelled.
//!
//! Distortion is not undone: record (or import) the rectified image. A panorama has no ROS
//! model; fitam writes it as `distortion_model = "cylindrical"` with `fx = W/2π` px/rad and the
//! same vertical rule, and reads it back as [`CameraModel::Panorama`].

use fitam_core::camera::{CameraIntrinsics, CameraIntrinsicsError, CameraModel};
use serde::{Deserialize, Serialize};

use crate::msgs;

/// `distortion_model` fitam writes for a panorama.
pub const CYLINDRICAL: &str = "cylindrical";

/// Which camera model a `CameraInfo` describes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraKind {
    /// `cylindrical` distortion: a panorama; anything else a pinhole.
    #[default]
    Auto,
    /// A pinhole (forward) camera.
    Pinhole,
    /// A 360° cylindrical panorama.
    Panorama,
}

/// How a bag's images become the drive log's frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMapping {
    /// The frames' intrinsics.
    pub intrinsics: CameraIntrinsics,
    /// First source column kept.
    pub crop_left: u32,
    /// Source image size.
    pub source: (u32, u32),
}

/// Why a `CameraInfo` cannot be mapped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// A K entry or the size is unusable.
    #[error("camera info: {0}")]
    Info(String),
    /// The derived intrinsics are outside fitam's ranges.
    #[error("camera info gives invalid intrinsics")]
    Intrinsics(#[source] CameraIntrinsicsError),
}

/// The mapping of a `CameraInfo` (see the module's documentation).
pub fn from_camera_info(
    info: &msgs::CameraInfo,
    kind: CameraKind,
    camera_height: f32,
) -> Result<CameraMapping, CameraError> {
    let (w, h) = (info.width, info.height);
    let [fx, _, cx, _, fy, cy, ..] = info.k;
    if w == 0 || h == 0 {
        return Err(CameraError::Info(format!("size {w} × {h}")));
    }
    if !(fy.is_finite() && fy > 0.0 && cy.is_finite()) {
        return Err(CameraError::Info(format!("fy = {fy}, cy = {cy}")));
    }
    let panorama = match kind {
        CameraKind::Auto => info.distortion_model == CYLINDRICAL,
        CameraKind::Pinhole => false,
        CameraKind::Panorama => true,
    };
    let vertical_fov = (2.0 * (h as f64 / (2.0 * fy)).atan()) as f32;
    let pitch = ((cy + 0.5 - h as f64 / 2.0) / fy).atan() as f32;
    let (model, crop_left, width) = if panorama {
        (CameraModel::Panorama, 0, w)
    } else {
        if !(fx.is_finite() && fx > 0.0 && cx.is_finite()) {
            return Err(CameraError::Info(format!("fx = {fx}, cx = {cx}")));
        }
        // Twice the principal point in continuous columns, to the nearest half pixel.
        let c2 = (2.0 * (cx + 0.5)).round();
        if !(c2 > 0.0 && c2 < 2.0 * w as f64) {
            return Err(CameraError::Info(format!(
                "principal point cx = {cx} outside the image's {w} columns"
            )));
        }
        let c2 = c2 as i64;
        let (left, width) = if c2 % 2 == 0 {
            let k = c2 / 2; // the centre is a column boundary
            let half = k.min(w as i64 - k);
            (k - half, 2 * half)
        } else {
            let m = (c2 - 1) / 2; // the centre is column m's centre
            let half = m.min(w as i64 - 1 - m);
            (m - half, 2 * half + 1)
        };
        let fov = (2.0 * (width as f64 / 2.0 / fx).atan()) as f32;
        (CameraModel::Forward { fov }, left as u32, width as u32)
    };
    let intrinsics = CameraIntrinsics {
        model,
        width,
        height: h,
        vertical_fov,
        pitch,
        camera_height,
    };
    intrinsics.validate().map_err(CameraError::Intrinsics)?;
    Ok(CameraMapping {
        intrinsics,
        crop_left,
        source: (w, h),
    })
}

/// The `CameraInfo` of fitam's intrinsics (the inverse of [`from_camera_info`]: a centred
/// pinhole with `plumb_bob` and no distortion, or a `cylindrical` panorama).
pub fn to_camera_info(c: &CameraIntrinsics, header: msgs::Header) -> msgs::CameraInfo {
    let (w, h) = (c.width as f64, c.height as f64);
    let fy = h / 2.0 / (c.vertical_fov as f64 / 2.0).tan();
    let cy = h / 2.0 - 0.5 + fy * (c.pitch as f64).tan();
    let cx = w / 2.0 - 0.5;
    let (fx, model) = match c.model {
        CameraModel::Panorama => (w / std::f64::consts::TAU, CYLINDRICAL),
        CameraModel::Forward { fov } => (w / 2.0 / (fov as f64 / 2.0).tan(), "plumb_bob"),
    };
    msgs::CameraInfo {
        header,
        height: c.height,
        width: c.width,
        distortion_model: model.into(),
        d: if model == CYLINDRICAL {
            Vec::new()
        } else {
            vec![0.0; 5]
        },
        k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 0,
        binning_y: 0,
        roi: msgs::RegionOfInterest::default(),
    }
}

/// Why an image message cannot become RGB8.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// `sensor_msgs/Image` encoding not one of rgb8, bgr8, rgba8, bgra8, mono8.
    #[error("unsupported image encoding `{0}` (rgb8, bgr8, rgba8, bgra8, mono8)")]
    Encoding(String),
    /// `CompressedImage` format names neither jpeg nor png.
    #[error("unsupported compressed format `{0}` (jpeg, png)")]
    Format(String),
    /// The pixel buffer is shorter than `step · height` or `step` is below a row.
    #[error("{width} × {height} {encoding} with step {step} needs {need} bytes, got {got}")]
    Size {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Encoding.
        encoding: String,
        /// Row stride.
        step: u32,
        /// Bytes needed.
        need: u64,
        /// Bytes present.
        got: usize,
    },
    /// The compressed bytes do not decode.
    #[error("cannot decode the compressed image")]
    Decode(#[source] image::ImageError),
    /// Larger than the drive log allows (16384 × 4096).
    #[error("image {0} × {1} is larger than 16384 × 4096")]
    TooLarge(u32, u32),
}

/// An RGB8 image.
#[derive(Debug, Clone, PartialEq)]
pub struct Rgb {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Row-major RGB bytes.
    pub data: Vec<u8>,
}

impl Rgb {
    /// Columns `[left, left + width)` of every row.
    pub fn crop_columns(self, left: u32, width: u32) -> Rgb {
        if left == 0 && width == self.width {
            return self;
        }
        let mut data = Vec::with_capacity(width as usize * self.height as usize * 3);
        for row in self.data.chunks_exact(self.width as usize * 3) {
            data.extend_from_slice(&row[left as usize * 3..(left + width) as usize * 3]);
        }
        Rgb {
            width,
            height: self.height,
            data,
        }
    }
}

/// A raw `sensor_msgs/Image` as RGB8.
pub fn raw_to_rgb(img: &msgs::Image) -> Result<Rgb, ImageError> {
    let (w, h) = (img.width, img.height);
    if w > 16384 || h > 4096 {
        return Err(ImageError::TooLarge(w, h));
    }
    let (channels, order): (u64, [usize; 3]) = match img.encoding.as_str() {
        "rgb8" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        "mono8" => (1, [0, 0, 0]),
        other => return Err(ImageError::Encoding(other.into())),
    };
    let row = w as u64 * channels;
    let need = img.step as u64 * h.saturating_sub(1) as u64 + row;
    if (img.step as u64) < row || (img.data.len() as u64) < need {
        return Err(ImageError::Size {
            width: w,
            height: h,
            encoding: img.encoding.clone(),
            step: img.step,
            need,
            got: img.data.len(),
        });
    }
    let mut data = Vec::with_capacity(w as usize * h as usize * 3);
    for r in 0..h as usize {
        let start = r * img.step as usize;
        let src = &img.data[start..start + row as usize];
        for px in src.chunks_exact(channels as usize) {
            data.extend_from_slice(&[px[order[0]], px[order[1]], px[order[2]]]);
        }
    }
    Ok(Rgb {
        width: w,
        height: h,
        data,
    })
}

/// A `CompressedImage` (jpeg or png, image_transport's `ORIG; CODEC compressed …` or a bare
/// codec name) as RGB8.
pub fn compressed_to_rgb(img: &msgs::CompressedImage) -> Result<Rgb, ImageError> {
    let f = img.format.to_ascii_lowercase();
    let format = if f.contains("png") {
        image::ImageFormat::Png
    } else if f.contains("jpeg") || f.contains("jpg") || f.is_empty() {
        // An empty format is jpeg by image_transport's rule.
        image::ImageFormat::Jpeg
    } else {
        return Err(ImageError::Format(img.format.clone()));
    };
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(&img.data), format);
    // Bounded decode: a forged header cannot allocate more than a maximal frame.
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(16384);
    limits.max_image_height = Some(4096);
    limits.max_alloc = Some(16384 * 4096 * 4);
    reader.limits(limits);
    let decoded = reader.decode().map_err(ImageError::Decode)?.into_rgb8();
    let (width, height) = decoded.dimensions();
    Ok(Rgb {
        width,
        height,
        data: decoded.into_raw(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(w: u32, h: u32, fx: f64, cx: f64, fy: f64, cy: f64) -> msgs::CameraInfo {
        let mut i = to_camera_info(
            &CameraIntrinsics {
                model: CameraModel::Forward { fov: 1.0 },
                width: w,
                height: h,
                ..CameraIntrinsics::default()
            },
            msgs::Header::default(),
        );
        i.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0];
        i
    }

    #[test]
    fn an_off_centre_principal_point_is_cropped_symmetric() {
        // Blackfly-like 1440 × 1080 with cx 30 px right of centre: keep 2 · (1440 − 750) cols.
        let m = from_camera_info(
            &info(1440, 1080, 1000.0, 749.5, 1000.0, 539.5),
            CameraKind::Auto,
            1.2,
        )
        .unwrap();
        assert_eq!((m.crop_left, m.intrinsics.width), (60, 1380));
        let CameraModel::Forward { fov } = m.intrinsics.model else {
            panic!()
        };
        assert!((fov as f64 - 2.0 * (690.0f64 / 1000.0).atan()).abs() < 1e-6);
        assert!(m.intrinsics.pitch.abs() < 1e-9);
        assert!((m.intrinsics.vertical_fov as f64 - 2.0 * 0.54f64.atan()).abs() < 1e-6);
        // The principal point on a pixel centre: an odd crop around that pixel.
        let m = from_camera_info(
            &info(100, 50, 80.0, 40.0, 80.0, 24.5),
            CameraKind::Auto,
            1.0,
        )
        .unwrap();
        assert_eq!((m.crop_left, m.intrinsics.width), (0, 81));
        // The horizon 10 rows below the centre: the centre looks up.
        let m = from_camera_info(
            &info(100, 50, 80.0, 49.5, 80.0, 34.5),
            CameraKind::Auto,
            1.0,
        )
        .unwrap();
        assert!((m.intrinsics.pitch as f64 - (10.0f64 / 80.0).atan()).abs() < 1e-7);
        assert!(
            from_camera_info(
                &info(100, 50, 80.0, 120.0, 80.0, 24.5),
                CameraKind::Auto,
                1.0
            )
            .is_err()
        );
        assert!(
            from_camera_info(&info(100, 50, 0.0, 49.5, 80.0, 24.5), CameraKind::Auto, 1.0).is_err()
        );
    }

    #[test]
    fn intrinsics_round_trip_through_camera_info_exactly() {
        for c in [
            CameraIntrinsics::default(),
            CameraIntrinsics {
                model: CameraModel::Forward { fov: 1.3 },
                width: 640,
                height: 48,
                vertical_fov: 0.31,
                pitch: -0.023,
                camera_height: 1.7,
            },
        ] {
            let info = to_camera_info(&c, msgs::Header::default());
            let back = from_camera_info(&info, CameraKind::Auto, c.camera_height).unwrap();
            assert_eq!(back.intrinsics, c);
            assert_eq!(back.crop_left, 0);
        }
    }

    #[test]
    fn raw_encodings_become_rgb() {
        let img = |enc: &str, step: u32, data: Vec<u8>| msgs::Image {
            header: msgs::Header::default(),
            height: 1,
            width: 2,
            encoding: enc.into(),
            is_bigendian: 0,
            step,
            data,
        };
        let rgb = vec![1, 2, 3, 4, 5, 6];
        assert_eq!(raw_to_rgb(&img("rgb8", 6, rgb.clone())).unwrap().data, rgb);
        assert_eq!(
            raw_to_rgb(&img("bgr8", 6, vec![3, 2, 1, 6, 5, 4]))
                .unwrap()
                .data,
            rgb
        );
        assert_eq!(
            raw_to_rgb(&img("bgra8", 8, vec![3, 2, 1, 0, 6, 5, 4, 0]))
                .unwrap()
                .data,
            rgb
        );
        assert_eq!(
            raw_to_rgb(&img("rgba8", 8, vec![1, 2, 3, 9, 4, 5, 6, 9]))
                .unwrap()
                .data,
            rgb
        );
        assert_eq!(
            raw_to_rgb(&img("mono8", 4, vec![7, 8, 0, 0])).unwrap().data,
            vec![7, 7, 7, 8, 8, 8]
        );
        assert!(matches!(
            raw_to_rgb(&img("16UC1", 4, vec![0; 4])),
            Err(ImageError::Encoding(_))
        ));
        assert!(matches!(
            raw_to_rgb(&img("rgb8", 6, vec![0; 5])),
            Err(ImageError::Size { .. })
        ));
    }

    #[test]
    fn jpeg_and_png_decode_and_other_formats_are_refused() {
        let (w, h) = (16u32, 8u32);
        let rgb: Vec<u8> = (0..w * h).flat_map(|_| [200u8, 40, 30]).collect();
        let mut jpeg = Vec::new();
        image::ImageEncoder::write_image(
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95),
            &rgb,
            w,
            h,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
        let msg = |format: &str, data: Vec<u8>| msgs::CompressedImage {
            header: msgs::Header::default(),
            format: format.into(),
            data,
        };
        let img = compressed_to_rgb(&msg("bgr8; jpeg compressed bgr8", jpeg.clone())).unwrap();
        assert_eq!((img.width, img.height), (w, h));
        // Lossy: the colour within a few levels.
        assert!(
            img.data
                .chunks(3)
                .all(|p| p[0].abs_diff(200) < 8 && p[1].abs_diff(40) < 8)
        );
        assert!(matches!(
            compressed_to_rgb(&msg("tiff", jpeg.clone())),
            Err(ImageError::Format(_))
        ));
        assert!(matches!(
            compressed_to_rgb(&msg("png", jpeg)),
            Err(ImageError::Decode(_))
        ));
    }
}
