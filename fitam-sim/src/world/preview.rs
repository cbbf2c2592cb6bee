//! A colour preview of a world: one pixel per cell, north up, shaded by the terrain.

use std::path::Path;

use image::{ExtendedColorType, RgbImage};

use super::io::write_png;
use super::{LandCover, World, WorldError};

impl LandCover {
    /// Colour of the class in [`preview_image`] (RGB).
    pub fn preview_rgb(self) -> [u8; 3] {
        match self {
            LandCover::Road => [120, 120, 120],
            LandCover::Field => [226, 205, 120],
            LandCover::Grass => [150, 200, 95],
            LandCover::YoungForest => [80, 160, 70],
            LandCover::Forest => [30, 100, 40],
            LandCover::Marsh => [110, 130, 95],
            LandCover::Beach => [238, 222, 170],
            LandCover::Water => [60, 110, 200],
            LandCover::Building => [190, 60, 50],
            LandCover::Tree => [10, 55, 20],
            LandCover::Rock => [90, 80, 75],
            LandCover::Bush => [120, 110, 40],
            LandCover::FallenTree => [110, 70, 40],
        }
    }
}

/// A colour rendering of the class map, north up, shaded by the terrain when there is one.
pub fn preview_image(world: &World) -> RgbImage {
    let (w, h) = (world.width, world.height);
    let mut img = RgbImage::new(w as u32, h as u32);
    for (row, pixels) in img.rows_mut().enumerate() {
        let y = h - 1 - row;
        for (x, px) in pixels.enumerate() {
            let i = y * w + x;
            let mut rgb = world.cover[i].preview_rgb();
            if let Some(e) = &world.elevation {
                // Lambert shading, light from the north-west, slopes from central differences.
                let ex = |xx: usize| e[y * w + xx];
                let ey = |yy: usize| e[yy * w + x];
                let dzdx =
                    (ex((x + 1).min(w - 1)) - ex(x.saturating_sub(1))) / (2.0 * world.resolution);
                let dzdy =
                    (ey((y + 1).min(h - 1)) - ey(y.saturating_sub(1))) / (2.0 * world.resolution);
                let (lx, ly, lz) = (-0.5f32, 0.5f32, std::f32::consts::FRAC_1_SQRT_2);
                let norm = (dzdx * dzdx + dzdy * dzdy + 1.0).sqrt();
                let shade = ((-dzdx * lx - dzdy * ly + lz) / norm).clamp(0.0, 1.0);
                let k = 0.55 + 0.6 * shade;
                rgb = rgb.map(|c| (c as f32 * k).clamp(0.0, 255.0) as u8);
            }
            *px = image::Rgb(rgb);
        }
    }
    img
}

/// Writes [`preview_image`] to `path` as an RGB PNG.
pub fn preview_png(world: &World, path: impl AsRef<Path>) -> Result<(), WorldError> {
    world.validate()?;
    let path = path.as_ref();
    let img = preview_image(world);
    write_png(
        path,
        img.as_raw(),
        world.width,
        world.height,
        ExtendedColorType::Rgb8,
    )
}
