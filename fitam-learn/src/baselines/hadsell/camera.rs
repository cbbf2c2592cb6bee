//! The panorama camera's vertical model: the flat-ground row of a range and back.

use serde::{Deserialize, Serialize};

use super::{CameraError, HadsellError};

/// The vertical model of the renderer's panorama: `width` columns over 360° (column 0 along
/// the frame's left yaw, clockwise), `height` rows evenly spaced in the tangent of elevation
/// over `vertical_fov`, centred at `pitch`, the camera `camera_height` above the ground under
/// it. Row coordinates are continuous: row `r` covers `[r, r + 1)`, 0 at the top.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PanoramaCamera {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Vertical field of view, radians.
    pub vertical_fov: f32,
    /// Elevation of the image's vertical centre, radians.
    pub pitch: f32,
    /// Camera height above the ground, metres.
    pub camera_height: f32,
}

impl PanoramaCamera {
    /// Checks that every field is finite and in range.
    pub fn validate(&self) -> Result<(), HadsellError> {
        let ok = self.width > 0
            && self.height > 0
            && self.vertical_fov.is_finite()
            && self.vertical_fov > 0.0
            && self.vertical_fov < 2.0 * std::f32::consts::FRAC_PI_3
            && self.pitch.is_finite()
            && self.pitch.abs() + self.vertical_fov / 2.0 < 85f32.to_radians()
            && self.camera_height.is_finite()
            && self.camera_height > 0.0;
        if ok {
            Ok(())
        } else {
            Err(CameraError::Invalid(*self).into())
        }
    }

    fn row_dt(&self) -> f32 {
        2.0 * (self.vertical_fov / 2.0).tan() / self.height as f32
    }

    /// Continuous row coordinate where a ray of slope `t` (tangent of elevation) appears.
    pub fn row_of_slope(&self, t: f32) -> f32 {
        self.height as f32 / 2.0 - (t - self.pitch.tan()) / self.row_dt()
    }

    /// Slope (tangent of elevation) of the ray through continuous row coordinate `y`.
    pub fn slope_of_row(&self, y: f32) -> f32 {
        self.pitch.tan() + (self.height as f32 / 2.0 - y) * self.row_dt()
    }

    /// The footline of `range_m`: the continuous row where flat ground that far away appears.
    pub fn flat_ground_row(&self, range_m: f32) -> Result<f32, HadsellError> {
        if !(range_m.is_finite() && range_m > 0.0) {
            return Err(HadsellError::Config {
                field: "range",
                value: range_m.into(),
                expected: "finite and > 0 m",
            });
        }
        Ok(self.row_of_slope(-self.camera_height / range_m))
    }

    /// Where a ray through row `y` meets flat ground, metres (None at or above the horizon):
    /// the flat-ground projection the baseline relies on.
    pub fn flat_ground_range(&self, y: f32) -> Option<f32> {
        let t = self.slope_of_row(y);
        (t < 0.0).then(|| self.camera_height / -t)
    }
}
