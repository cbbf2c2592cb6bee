//! Camera and atmosphere settings of the renderer.

use fitam_core::config::CameraModel;

/// Camera, image and atmosphere settings of a [`Renderer`](super::Renderer).
///
/// Rows are spaced evenly in the **tangent** of the elevation angle (a cylindrical projection
/// for the panorama, a pinhole for the forward camera), so vertical edges stay vertical and the
/// horizon is one straight row. `pitch` moves the image centre up or down like a shifted lens
/// (the optical axis stays horizontal); the vertical field of view is that of the centred lens.
/// For the small fields of view used here the rows are also within 0.5 % of evenly spaced in
/// angle, like the authors' equirectangular VTK panorama.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanoramaConfig {
    /// Camera model and horizontal field of view (a panorama is 2π; column 0 looks along the
    /// frame's left yaw and columns run clockwise, as in [`fitam_core::SliceLayout`]).
    pub camera: CameraModel,
    /// Image width, pixels (1..=16384).
    pub width: u32,
    /// Image height, pixels (1..=4096).
    pub height: u32,
    /// Vertical field of view, radians, in (0, 2π/3).
    pub vertical_fov: f32,
    /// Elevation of the image's vertical centre, radians (negative: below the horizon).
    pub pitch: f32,
    /// Camera height above the ground under it, metres, in (0, 100].
    pub camera_height: f32,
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
    /// 1024 × 64 panorama, 10° vertical FOV centred 1° below the horizon, camera 1.5 m high,
    /// 400 m rays, 700 m haze, no jitter. With the default 32 slices of 11.25° each slice is
    /// 32 × 64 px; the 25–100 m ground band (0.86°–3.43° below the horizon) covers rows 31–47,
    /// the horizon lies 25.6 rows below the top edge, the bottom row sees the ground 14 m away.
    fn default() -> Self {
        Self {
            camera: CameraModel::Panorama,
            width: 1024,
            height: 64,
            vertical_fov: 10f32.to_radians(),
            pitch: -1f32.to_radians(),
            camera_height: 1.5,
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
    /// The offending field, e.g. `"vertical_fov"`.
    pub field: &'static str,
    /// Its value (sizes converted to `f32`).
    pub value: f32,
    /// What the field accepts.
    pub expected: &'static str,
}

impl PanoramaConfig {
    /// Checks every field against its documented range.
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
        check(
            (1..=16384).contains(&self.width),
            "width",
            self.width as f32,
            "1..=16384 px",
        )?;
        check(
            (1..=4096).contains(&self.height),
            "height",
            self.height as f32,
            "1..=4096 px",
        )?;
        if let CameraModel::Forward { fov } = self.camera {
            check(
                fov > 0.0 && fov < core::f32::consts::PI,
                "camera.fov",
                fov,
                "in (0, π) radians for a forward camera",
            )?;
        }
        let vfov = self.vertical_fov;
        check(
            vfov > 0.0 && vfov < 2.0 * core::f32::consts::FRAC_PI_3,
            "vertical_fov",
            vfov,
            "in (0, 2π/3) radians",
        )?;
        check(
            self.pitch.is_finite() && self.pitch.abs() + vfov / 2.0 < 85f32.to_radians(),
            "pitch",
            self.pitch,
            "finite, with |pitch| + vertical_fov/2 < 85°",
        )?;
        check(
            self.camera_height > 0.0 && self.camera_height <= 100.0,
            "camera_height",
            self.camera_height,
            "in (0, 100] m",
        )?;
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
