//! The camera's intrinsics ([`CameraIntrinsics`]) and its two rules: column ↔ yaw
//! ([`CameraModel::column_offset`]) and row ↔ slope, with the flat-ground row of a range
//! ([`CameraRows`]).
//!
//! The formulas are evaluated with a [`Trig`] the caller picks: the core's own [`Libm`]
//! (what [`SliceLayout`](crate::SliceLayout) uses), or, with the `std` feature, [`StdTrig`]
//! (what the simulator's renders and the Hadsell baseline's layout were made with). The two
//! differ in the last bit for some inputs (`atanf` for about 40 % of all `f32`), so one formula
//! lives here and each caller keeps the implementation its outputs were made with.

use core::f32::consts::TAU;
use core::fmt;

use serde::{Deserialize, Serialize};

pub use crate::config::CameraModel;

/// The trigonometric functions the camera formulas are evaluated with.
pub trait Trig {
    /// Tangent.
    fn tan(x: f32) -> f32;
    /// Arc tangent.
    fn atan(x: f32) -> f32;
}

/// The core's `libm` (`tanf`, `atanf`): no_std.
#[derive(Debug, Clone, Copy)]
pub enum Libm {}

impl Trig for Libm {
    fn tan(x: f32) -> f32 {
        libm::tanf(x)
    }
    fn atan(x: f32) -> f32 {
        libm::atanf(x)
    }
}

/// The standard library's `f32::tan` and `f32::atan` (the platform's maths library).
#[cfg(feature = "std")]
#[derive(Debug, Clone, Copy)]
pub enum StdTrig {}

#[cfg(feature = "std")]
impl Trig for StdTrig {
    fn tan(x: f32) -> f32 {
        x.tan()
    }
    fn atan(x: f32) -> f32 {
        x.atan()
    }
}

impl CameraModel {
    /// The frame's left yaw for a camera looking along `camera_yaw`: the panorama's column 0
    /// looks along `camera_yaw` itself; a forward camera's left edge is half its FOV
    /// counter-clockwise of its axis.
    pub fn left_yaw(&self, camera_yaw: f32) -> f32 {
        match *self {
            CameraModel::Panorama => camera_yaw,
            CameraModel::Forward { fov } => camera_yaw + fov / 2.0,
        }
    }

    /// Horizontal angle, counter-clockwise, of the ray through continuous column coordinate
    /// `u` (column `c` covers `[c, c + 1)`) of an image `width_px` wide from the camera's axis:
    /// `atan((W/2 − u)/f)` with `f = (W/2)/tan(fov/2)` for a forward camera, 0 for a panorama
    /// (every column of a cylinder is its own axis).
    pub fn column_axis_angle<T: Trig>(&self, width_px: u32, u: f32) -> f32 {
        match *self {
            CameraModel::Panorama => 0.0,
            CameraModel::Forward { fov } => {
                let w = width_px as f32;
                let f = (w / 2.0) / T::tan(fov / 2.0);
                T::atan((w / 2.0 - u) / f)
            }
        }
    }

    /// Clockwise angle of continuous column coordinate `u` from the image's left edge, for an
    /// image `width_px` wide: `2πu/W` for a panorama, `fov/2 −`
    /// [`column_axis_angle`](Self::column_axis_angle) for a forward camera. A column's centre is
    /// `u = c + ½`, its left edge `u = c`.
    pub fn column_offset<T: Trig>(&self, width_px: u32, u: f32) -> f32 {
        match *self {
            CameraModel::Panorama => TAU * u / width_px as f32,
            CameraModel::Forward { fov } => fov / 2.0 - self.column_axis_angle::<T>(width_px, u),
        }
    }
}

/// What a camera image is: its model and horizontal field of view, its size, and where its
/// rows look.
///
/// Rows are spaced evenly in the **tangent** of the elevation angle over `vertical_fov` (a
/// cylindrical projection for the panorama, a pinhole for the forward camera), so vertical
/// edges stay vertical and the horizon is one straight row. `pitch` moves the image centre up
/// or down like a shifted lens (the optical axis stays horizontal); the vertical field of view
/// is that of the centred lens. Row coordinates are continuous: row `r` covers `[r, r + 1)`,
/// 0 at the top. Columns: [`CameraModel::column_offset`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    /// Camera model and horizontal field of view (a panorama is 2π; column 0 looks along the
    /// frame's left yaw and columns run clockwise, as in [`SliceLayout`](crate::SliceLayout)).
    pub model: CameraModel,
    /// Image width, pixels (1..=16384).
    pub width: u32,
    /// Image height, pixels (1..=4096).
    pub height: u32,
    /// Vertical field of view, radians, in (0, 2π/3).
    pub vertical_fov: f32,
    /// Elevation of the image's vertical centre, radians (negative: below the horizon), with
    /// `|pitch| + vertical_fov / 2 < 85°`.
    pub pitch: f32,
    /// Camera height above the ground under it, metres, in (0, 100].
    pub camera_height: f32,
}

impl Default for CameraIntrinsics {
    /// The simulated panorama: 1024 × 64 px, 10° vertical FOV centred 1° below the horizon,
    /// 1.5 m above the ground.
    fn default() -> Self {
        Self {
            model: CameraModel::Panorama,
            width: 1024,
            height: 64,
            vertical_fov: 10f32.to_radians(),
            pitch: -1f32.to_radians(),
            camera_height: 1.5,
        }
    }
}

/// A [`CameraIntrinsics`] field (or an argument of its maths) outside its documented range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraIntrinsicsError {
    /// The offending field, e.g. `"vertical_fov"` (`"camera.fov"` for the forward camera's
    /// horizontal FOV, `"range"` for [`CameraRows::flat_ground_row`]'s argument).
    pub field: &'static str,
    /// Its value (sizes converted to `f32`).
    pub value: f32,
    /// What the field accepts.
    pub expected: &'static str,
}

impl fmt::Display for CameraIntrinsicsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "camera: {} = {} is out of range, expected {}",
            self.field, self.value, self.expected
        )
    }
}

impl core::error::Error for CameraIntrinsicsError {}

fn check(
    ok: bool,
    field: &'static str,
    value: f32,
    expected: &'static str,
) -> Result<(), CameraIntrinsicsError> {
    if ok {
        Ok(())
    } else {
        Err(CameraIntrinsicsError {
            field,
            value,
            expected,
        })
    }
}

impl CameraIntrinsics {
    /// Checks every field against its documented range, in declaration order.
    pub fn validate(&self) -> Result<(), CameraIntrinsicsError> {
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
        if let CameraModel::Forward { fov } = self.model {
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
            self.pitch.is_finite() && libm::fabsf(self.pitch) + vfov / 2.0 < 85f32.to_radians(),
            "pitch",
            self.pitch,
            "finite, with |pitch| + vertical_fov/2 < 85°",
        )?;
        check(
            self.camera_height > 0.0 && self.camera_height <= 100.0,
            "camera_height",
            self.camera_height,
            "in (0, 100] m",
        )
    }

    /// The frame's left yaw for a camera looking along `camera_yaw`
    /// ([`CameraModel::left_yaw`]).
    pub fn left_yaw(&self, camera_yaw: f32) -> f32 {
        self.model.left_yaw(camera_yaw)
    }

    /// Clockwise angle of continuous column coordinate `u` from the left edge
    /// ([`CameraModel::column_offset`] at this width).
    pub fn column_offset<T: Trig>(&self, u: f32) -> f32 {
        self.model.column_offset::<T>(self.width, u)
    }

    /// The vertical model, its tangents evaluated with `T`.
    pub fn rows<T: Trig>(&self) -> CameraRows {
        CameraRows {
            height: self.height,
            centre_slope: T::tan(self.pitch),
            row_dt: 2.0 * T::tan(self.vertical_fov / 2.0) / self.height as f32,
            camera_height: self.camera_height,
        }
    }
}

/// A camera's vertical model ([`CameraIntrinsics::rows`]): row ↔ slope (tangent of
/// elevation) and where flat ground at a range appears. Plain arithmetic on the two tangents
/// the intrinsics give.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraRows {
    height: u32,
    /// Tangent of the pitch: the slope of the image's vertical centre.
    centre_slope: f32,
    /// Row spacing in slope.
    row_dt: f32,
    camera_height: f32,
}

impl CameraRows {
    /// Row spacing in slope (tangent of elevation).
    pub fn row_dt(&self) -> f32 {
        self.row_dt
    }

    /// Slope (tangent of elevation) of the ray through continuous row coordinate `y`.
    pub fn slope_of_row(&self, y: f32) -> f32 {
        self.centre_slope + (self.height as f32 / 2.0 - y) * self.row_dt
    }

    /// Continuous row coordinate where a ray of slope `t` (tangent of elevation) appears.
    pub fn row_of_slope(&self, t: f32) -> f32 {
        self.height as f32 / 2.0 - (t - self.centre_slope) / self.row_dt
    }

    /// Slope of the ray to flat ground `range_m` away: `−camera_height / range_m`.
    pub fn flat_ground_slope(&self, range_m: f32) -> f32 {
        -self.camera_height / range_m
    }

    /// The footline of `range_m`: the continuous row where flat ground that far away appears.
    pub fn flat_ground_row(&self, range_m: f32) -> Result<f32, CameraIntrinsicsError> {
        check(
            range_m.is_finite() && range_m > 0.0,
            "range",
            range_m,
            "finite and > 0 m",
        )?;
        Ok(self.row_of_slope(self.flat_ground_slope(range_m)))
    }

    /// Where a ray through row `y` meets flat ground, metres (None at or above the horizon).
    pub fn flat_ground_range(&self, y: f32) -> Option<f32> {
        let t = self.slope_of_row(y);
        (t < 0.0).then(|| self.camera_height / -t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flat_ground_row_projects_back_to_its_range() {
        let rows = CameraIntrinsics::default().rows::<Libm>();
        for d in [25.0f32, 50.0, 100.0] {
            let y = rows.flat_ground_row(d).unwrap();
            let back = rows.flat_ground_range(y).unwrap();
            assert!((back - d).abs() < 1e-3 * d, "{d} m → row {y} → {back} m");
        }
        assert!(rows.flat_ground_range(0.0).is_none());
        assert_eq!(rows.flat_ground_row(-3.0).unwrap_err().field, "range");
    }

    #[test]
    fn validation_names_the_field() {
        let ok = CameraIntrinsics::default();
        assert_eq!(ok.validate(), Ok(()));
        let bad = [
            ("width", CameraIntrinsics { width: 0, ..ok }),
            ("height", CameraIntrinsics { height: 5000, ..ok }),
            (
                "camera.fov",
                CameraIntrinsics {
                    model: CameraModel::Forward { fov: 3.2 },
                    ..ok
                },
            ),
            (
                "vertical_fov",
                CameraIntrinsics {
                    vertical_fov: f32::NAN,
                    ..ok
                },
            ),
            ("pitch", CameraIntrinsics { pitch: 1.5, ..ok }),
            (
                "camera_height",
                CameraIntrinsics {
                    camera_height: 0.0,
                    ..ok
                },
            ),
        ];
        for (field, c) in bad {
            assert_eq!(c.validate().unwrap_err().field, field);
        }
    }

    #[test]
    fn a_columns_left_edge_is_its_offset_at_its_integer_coordinate() {
        let pano = CameraModel::Panorama;
        assert_eq!(pano.column_offset::<Libm>(1024, 32.0), TAU * 32.0 / 1024.0);
        let fwd = CameraModel::Forward { fov: 1.5 };
        assert_eq!(
            fwd.column_offset::<Libm>(960, 10.0),
            0.75 - fwd.column_axis_angle::<Libm>(960, 10.0)
        );
        assert!((fwd.column_offset::<Libm>(960, 480.0) - 0.75).abs() < 1e-7);
    }
}
