//! Report figures drawn directly into PNGs (no font or plotting stack needed): the Fig. 5
//! style scatter of each method's trial cost against No FF's, and a map with every policy's
//! path for one trial.

use std::path::{Path, PathBuf};

use fitam_core::CellIndex;
use image::{Rgb, RgbImage};

use super::TrialRecord;
use crate::world::{World, preview_image};

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{}", path.display())]
pub struct PlotError {
    /// The PNG file.
    pub path: PathBuf,
    /// The encoder's or the file system's error.
    #[source]
    pub source: image::ImageError,
}

/// Colours of the methods, in the order they are listed: No FF magenta, then red, blue, green, …
pub const PALETTE: [[u8; 3]; 6] = [
    [230, 0, 230],
    [214, 39, 40],
    [31, 119, 180],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
];

/// 3 × 5 pixel digits, '.', '-', 'e', for tick labels; each row is 3 bits, MSB left.
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        _ => return None,
    })
}

fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, scale: i64, colour: [u8; 3]) {
    for (k, c) in s.chars().enumerate() {
        let Some(g) = glyph(c) else { continue };
        for (row, bits) in g.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for dy in 0..scale {
                        for dx in 0..scale {
                            put(
                                img,
                                x + (k as i64 * 4 + col) * scale + dx,
                                y + row as i64 * scale + dy,
                                colour,
                            );
                        }
                    }
                }
            }
        }
    }
}

fn put(img: &mut RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

fn disc(img: &mut RgbImage, x: i64, y: i64, r: i64, c: [u8; 3]) {
    for dy in -r..=r {
        for dx in -r..=r {
            if dx * dx + dy * dy <= r * r {
                put(img, x + dx, y + dy, c);
            }
        }
    }
}

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3], width: i64) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        disc(
            img,
            (x0 + t * (x1 - x0)).round() as i64,
            (y0 + t * (y1 - y0)).round() as i64,
            width / 2,
            c,
        );
    }
}

/// Scatter of every method's successful trial cost (y) against No FF's on the same query (x),
/// with y = x; one colour per method (legend squares top-left in `methods` order, No FF
/// omitted). Axes run from 0 to the largest cost, ticks labelled in seconds.
pub fn scatter_png(
    path: &Path,
    records: &[TrialRecord],
    methods: &[String],
    baseline: &str,
) -> Result<(), PlotError> {
    let (w, h, m) = (900i64, 900i64, 70i64);
    let mut img = RgbImage::from_pixel(w as u32, h as u32, Rgb([255, 255, 255]));
    let base: std::collections::HashMap<(usize, usize), f64> = records
        .iter()
        .filter(|r| r.policy == baseline && r.reached_goal)
        .map(|r| ((r.world, r.query), r.cost_s))
        .collect();
    let pairs: Vec<(usize, f64, f64)> = records
        .iter()
        .filter(|r| r.policy != baseline && r.reached_goal)
        .filter_map(|r| {
            let k = methods.iter().position(|m| m == &r.policy)?;
            base.get(&(r.world, r.query)).map(|&b| (k, b, r.cost_s))
        })
        .collect();
    let max = pairs.iter().map(|p| p.1.max(p.2)).fold(1.0f64, f64::max) * 1.05;
    let to_px = |x: f64, y: f64| {
        (
            m as f64 + x / max * (w - 2 * m) as f64,
            (h - m) as f64 - y / max * (h - 2 * m) as f64,
        )
    };
    // Axes, ticks and the diagonal.
    let black = [0, 0, 0];
    line(&mut img, to_px(0.0, 0.0), to_px(max, 0.0), black, 2);
    line(&mut img, to_px(0.0, 0.0), to_px(0.0, max), black, 2);
    line(
        &mut img,
        to_px(0.0, 0.0),
        to_px(max, max),
        [170, 170, 170],
        1,
    );
    let step = nice_step(max / 5.0);
    let mut t = 0.0;
    while t <= max {
        let (x, y) = to_px(t, 0.0);
        line(&mut img, (x, y), (x, y + 8.0), black, 2);
        text(
            &mut img,
            x as i64 - 12,
            y as i64 + 14,
            &format!("{t:.0}"),
            3,
            black,
        );
        let (x, y) = to_px(0.0, t);
        line(&mut img, (x - 8.0, y), (x, y), black, 2);
        text(&mut img, 4, y as i64 - 7, &format!("{t:.0}"), 3, black);
        t += step;
    }
    for &(k, b, c) in &pairs {
        let (x, y) = to_px(b, c);
        disc(&mut img, x as i64, y as i64, 3, PALETTE[k % PALETTE.len()]);
    }
    for (k, name) in methods.iter().enumerate() {
        if name != baseline {
            let y = m + 10 + 30 * k as i64;
            for dy in 0..18 {
                for dx in 0..18 {
                    put(&mut img, m + 20 + dx, y + dy, PALETTE[k % PALETTE.len()]);
                }
            }
        }
    }
    img.save(path).map_err(|source| PlotError {
        path: path.to_owned(),
        source,
    })
}

fn nice_step(raw: f64) -> f64 {
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|k| k * p)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * p)
}

/// The world's class map with each policy's driven path (colours as in [`PALETTE`], in the
/// order of `paths`), start and goal marked; north up.
pub fn paths_png(
    path: &Path,
    world: &World,
    paths: &[(String, Vec<CellIndex>)],
    start: CellIndex,
    goal: CellIndex,
) -> Result<(), PlotError> {
    let mut img = preview_image(world);
    let h = world.height as f64;
    let px = |c: CellIndex| (c.x as f64, h - 1.0 - c.y as f64);
    let width = (world.width / 300).max(1) as i64 + 1;
    for (k, (_, cells)) in paths.iter().enumerate() {
        for pair in cells.windows(2) {
            line(
                &mut img,
                px(pair[0]),
                px(pair[1]),
                PALETTE[k % PALETTE.len()],
                width,
            );
        }
    }
    let (sx, sy) = px(start);
    disc(&mut img, sx as i64, sy as i64, 3 * width, [255, 255, 255]);
    let (gx, gy) = px(goal);
    disc(&mut img, gx as i64, gy as i64, 3 * width, [0, 0, 0]);
    img.save(path).map_err(|source| PlotError {
        path: path.to_owned(),
        source,
    })
}
