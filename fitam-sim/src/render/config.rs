//! Camera and atmosphere settings of the renderer.

use fitam_core::camera::{CameraIntrinsics, CameraIntrinsicsError};

/// Camera, image and atmosphere settings of a [`Renderer`](super::Renderer).
///
/// The camera is fitam-core's [`CameraIntrinsics`] (rows evenly spaced in the tangent of
/// elevation, `pitch` a shifted lens; see there). For the small fields of view used here the
/// rows are also within 0.5 % of evenly spaced in angle, like the authors' equirectangular VTK
/// panorama.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoramaConfig {
    /// Camera model, image size and vertical model; its maths are evaluated with std's
    /// `f32::tan`/`atan` ([`StdTrig`](fitam_core::camera::StdTrig)).
    pub camera: CameraIntrinsics,
    /// Rays stop after this horizontal distance, metres, in (0, 10 000]. Below the horizon the
    /// rest of the column shows hazy distant land.
    pub max_range: f32,
    /// Distance haze: a surface `d` metres away is blended towards the horizon sky colour by
    /// `1 − exp(−d / haze_range)`. `f32::INFINITY` turns haze off. Must be > 0.
    pub haze_range: f32,
    /// Amplitude of the seeded per-frame brightness and colour jitter, in [0, 0.5]; 0 (the
    /// default) renders every frame of the same scene and pose identically whatever its seed.
    pub jitter: f32,
}

impl Default for PanoramaConfig {
    /// The default camera ([`CameraIntrinsics::default`]: 1024 × 64 panorama, 10° vertical FOV
    /// centred 1° below the horizon, camera 1.5 m high), 400 m rays, 700 m haze, no jitter.
    /// With the default 32 slices of 11.25° each slice is 32 × 64 px; the 25–100 m ground band
    /// (0.86°–3.43° below the horizon) covers rows 31–47, the horizon lies 25.6 rows below the
    /// top edge, the bottom row sees the ground 14 m away.
    fn default() -> Self {
        Self {
            camera: CameraIntrinsics::default(),
            max_range: 400.0,
            haze_range: 700.0,
            jitter: 0.0,
        }
    }
}

/// A [`PanoramaConfig`] field outside its documented range.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("render config: {field} = {value} is out of range, expected {expected}")]
pub struct PanoramaConfigError {
    /// The offending field, e.g. `"vertical_fov"` (the camera's fields are named as in
    /// [`CameraIntrinsicsError`]).
    pub field: &'static str,
    /// Its value (sizes converted to `f32`).
    pub value: f32,
    /// What the field accepts.
    pub expected: &'static str,
}

impl From<CameraIntrinsicsError> for PanoramaConfigError {
    fn from(e: CameraIntrinsicsError) -> Self {
        Self {
            field: e.field,
            value: e.value,
            expected: e.expected,
        }
    }
}

impl PanoramaConfig {
    /// Checks the camera ([`CameraIntrinsics::validate`]), then every other field against its
    /// documented range.
    pub fn validate(&self) -> Result<(), PanoramaConfigError> {
        fn check(
            ok: bool,
            field: &'static str,
            value: f32,
            expected: &'static str,
        ) -> Result<(), PanoramaConfigError> {
            if ok {
                Ok(())
            } else {
                Err(PanoramaConfigError {
                    field,
                    value,
                    expected,
                })
            }
        }
        self.camera.validate()?;
        check(
            self.max_range > 0.0 && self.max_range <= 10_000.0,
            "max_range",
            self.max_range,
            "in (0, 10000] m",
        )?;
        check(
            self.haze_range > 0.0,
            "haze_range",
            self.haze_range,
            "> 0 m (infinity: no haze)",
        )?;
        check(
            (0.0..=0.5).contains(&self.jitter),
            "jitter",
            self.jitter,
            "in [0, 0.5]",
        )?;
        Ok(())
    }
}
