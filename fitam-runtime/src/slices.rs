//! Where a forward (pinhole) camera's slices are cut.
//!
//! A pinhole's slices of equal angle Δθ have unequal pixel widths (columns are evenly spaced in
//! the tangent of the angle off the axis, so a 90° camera's edge slices are 1.7× as wide as
//! its centre ones). The model reads slices of one width, so each slice becomes a **crop of
//! fixed width centred on the slice's angular centre**, as wide as the narrowest slice of the
//! core's [`SliceLayout`]. No crop then shows terrain of a neighbouring slice's wedge (the one
//! its labels and swaths describe), and the pixels are the camera's own, not resampled: the
//! same input path as a panorama's slices. The width is rounded down to a multiple of
//! [`CROP_MULTIPLE`] columns, which the backbones' strides divide. The edge slices' crops see the central part of their
//! wedge (56 % of it for a 90° camera of 416 px).
//!
//! Crops are cut for any angular offset (the dataset's sample slices sit between the frame's K
//! slices): the wedge `[a, a + Δθ)` clockwise of the left edge is centred on the column
//! coordinate `u = W/2 − f · tan(fov/2 − a − Δθ/2)`, `f = (W/2) / tan(fov/2)`, the inverse of
//! [`CameraModel::column_offset`](fitam_core::camera::CameraModel::column_offset), evaluated
//! with the core's [`Libm`].

use fitam_core::SliceLayout;
use fitam_core::camera::{Libm, Trig};
use fitam_core::config::{CameraModel, PolarConfig};
use fitam_core::polar::SliceLayoutError;

/// A crop's width is a multiple of this many columns (the default patchify backbone's total
/// stride).
pub const CROP_MULTIPLE: u32 = 8;

/// How far from a whole number of slices a forward camera's FOV may be, in slices.
const WHOLE_SLICES_TOLERANCE: f32 = 1e-3;

/// Why a forward camera's slices cannot be cut.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SliceCutError {
    /// The camera is a panorama (its slices are whole columns, [`SliceLayout::whole_slice_starts`]).
    #[error("the camera is a panorama, not a forward camera")]
    NotForward,
    /// The FOV is not a whole number of slice widths (a last, partial slice would show less
    /// than its wedge).
    #[error(
        "polar.camera.fov = {fov} rad is {slices:.3} slices of polar.slice_width = {slice_width} rad; it must be a whole number"
    )]
    FovNotWhole {
        /// Horizontal FOV, radians.
        fov: f32,
        /// Δθ, radians.
        slice_width: f32,
        /// fov / Δθ.
        slices: f32,
    },
    /// The layout of the image's columns could not be made (fewer columns than slices).
    #[error("slice layout")]
    Layout(#[source] SliceLayoutError),
    /// The narrowest slice is narrower than [`CROP_MULTIPLE`] columns.
    #[error("a {width_px}-px frame's narrowest slice is narrower than {CROP_MULTIPLE} columns")]
    TooNarrow {
        /// Image width, pixels.
        width_px: u32,
    },
}

/// K for a forward camera whose FOV is a whole number of slices.
fn whole_slices(fov: f32, slice_width: f32) -> Result<usize, SliceCutError> {
    let slices = fov / slice_width;
    let k = slices.round();
    if !(k >= 1.0 && (slices - k).abs() <= WHOLE_SLICES_TOLERANCE) {
        return Err(SliceCutError::FovNotWhole {
            fov,
            slice_width,
            slices,
        });
    }
    Ok(k as usize)
}

/// Width of a forward camera's crops, pixels: the narrowest slice of the core's
/// [`SliceLayout`] for frames `width_px` wide, rounded down to a multiple of [`CROP_MULTIPLE`].
pub fn forward_crop_px(
    camera: CameraModel,
    slice_width: f32,
    width_px: u32,
) -> Result<u32, SliceCutError> {
    let CameraModel::Forward { fov } = camera else {
        return Err(SliceCutError::NotForward);
    };
    let k = whole_slices(fov, slice_width)?;
    let polar = PolarConfig {
        slice_width,
        camera,
        ..PolarConfig::default()
    };
    let layout = SliceLayout::new(&polar, width_px).map_err(SliceCutError::Layout)?;
    let narrowest = (0..k)
        .filter_map(|i| layout.slice_columns(i))
        .map(|r| r.len() as u32)
        .min()
        .unwrap_or(0);
    let crop = narrowest / CROP_MULTIPLE * CROP_MULTIPLE;
    if crop == 0 {
        return Err(SliceCutError::TooNarrow { width_px });
    }
    Ok(crop)
}

/// First column of the crop of `crop_px` columns centred on the wedge `[offset, offset + Δθ)`
/// clockwise of a forward camera's left edge (clamped into the image; `fov` its horizontal
/// FOV, `width_px` its width).
pub fn forward_crop_start(
    fov: f32,
    width_px: u32,
    crop_px: u32,
    slice_width: f32,
    offset: f32,
) -> u32 {
    let half_w = width_px as f32 / 2.0;
    let f = half_w / Libm::tan(fov / 2.0);
    let centre = half_w - f * Libm::tan(fov / 2.0 - offset - slice_width / 2.0);
    let start = (centre - crop_px as f32 / 2.0).round();
    let last = width_px.saturating_sub(crop_px) as f32;
    start.clamp(0.0, last) as u32
}

/// First columns of the crops of a forward camera's K = fov / Δθ slices (slice `i` is the
/// wedge `[i·Δθ, (i+1)·Δθ)` clockwise of the left edge, as in
/// [`PolarGeometry`](fitam_core::PolarGeometry)); K is rounded to the nearest whole number.
pub fn forward_frame_columns(fov: f32, slice_width: f32, width_px: u32, crop_px: u32) -> Vec<u32> {
    let k = ((fov / slice_width).round() as usize).max(1);
    (0..k)
        .map(|i| forward_crop_start(fov, width_px, crop_px, slice_width, i as f32 * slice_width))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::{FRAC_PI_2, PI};

    #[test]
    fn crops_sit_in_their_slices_of_the_core_layout() {
        let camera = CameraModel::Forward { fov: FRAC_PI_2 };
        let dt = PI / 20.0;
        let w = 416;
        let crop = forward_crop_px(camera, dt, w).unwrap();
        let polar = PolarConfig {
            slice_width: dt,
            camera,
            ..PolarConfig::default()
        };
        let layout = SliceLayout::new(&polar, w).unwrap();
        let widths: Vec<usize> = (0..10)
            .map(|i| layout.slice_columns(i).unwrap().len())
            .collect();
        let narrowest = *widths.iter().min().unwrap() as u32;
        assert_eq!(crop, narrowest / 8 * 8);
        assert!(crop + 8 > narrowest);
        // The pinhole's edge slices are much wider than its centre ones.
        assert!(widths[0] as f32 > 1.6 * crop as f32, "{widths:?}");
        let starts = forward_frame_columns(FRAC_PI_2, dt, w, crop);
        assert_eq!(starts.len(), 10);
        for (i, &s) in starts.iter().enumerate() {
            let cols = layout.slice_columns(i).unwrap();
            // The crop's middle column is in slice i; the crop spills at most one column.
            assert_eq!(layout.column_slice(s + crop / 2), Some(i));
            assert!(
                s + 1 >= cols.start && s + crop <= cols.end + 1,
                "{i}: {s} {cols:?}"
            );
        }
    }

    #[test]
    fn a_fov_of_partial_slices_is_refused() {
        let camera = CameraModel::Forward { fov: 1.5 };
        assert!(matches!(
            forward_crop_px(camera, PI / 20.0, 416),
            Err(SliceCutError::FovNotWhole { .. })
        ));
        assert_eq!(
            forward_crop_px(CameraModel::Panorama, PI / 16.0, 1024),
            Err(SliceCutError::NotForward)
        );
    }
}
