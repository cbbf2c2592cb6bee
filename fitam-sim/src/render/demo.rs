//! A small seeded landscape for the renderer's benchmark, tests and demo images.
//!
//! This is a fixture, not the procedural world generator of [`world`](crate::world): simple
//! noise thresholds and rectangles, enough to put every class in front of the camera.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::shade::{fbm, hash2};
use crate::core::Pose;
use crate::world::{LandCover, World};

/// A `size × size` world of 1 m cells: grass with forest and young-forest stands, field
/// parcels, a lake with beach and marsh fringes, a few roads with buildings beside them, lone
/// trees, bushes, rocks and fallen trees; rolling terrain (±≈8 m) when `hills`. Same seed, same
/// world.
pub fn demo_world(seed: u64, size: usize, hills: bool) -> World {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = size * size;
    let s: [u32; 5] = core::array::from_fn(|_| rng.random());
    let mut cover = vec![LandCover::Grass; n];
    let mut object_height = vec![0u8; n];
    let mut elevation = vec![0.0f32; n];

    for y in 0..size {
        for x in 0..size {
            let i = y * size + x;
            let (px, py) = (x as f32, y as f32);
            let wet = fbm(px, py, 220.0, s[0]);
            let wood = fbm(px, py, 110.0, s[1]);
            if hills {
                // Lakes lie level at −0.6 m and the land rises from their shores.
                let shore = ((wet - 0.3) / 0.04).clamp(0.0, 1.0);
                let land = 30.0 * (wet - 0.3) + 3.0 * fbm(px, py, 35.0, s[2]);
                elevation[i] = -0.6 + shore * (0.6 + land);
            }
            cover[i] = if wet < 0.3 {
                LandCover::Water
            } else if wet < 0.315 {
                LandCover::Beach
            } else if wet < 0.34 && fbm(px, py, 25.0, s[3]) > 0.45 {
                LandCover::Marsh
            } else if wood > 0.62 {
                LandCover::Forest
            } else if wood > 0.56 {
                LandCover::YoungForest
            } else {
                LandCover::Grass
            };
        }
    }

    let grass_like = |c: LandCover| matches!(c, LandCover::Grass | LandCover::Field);
    // Field parcels.
    for _ in 0..(n / 30_000).max(2) {
        let (w, h) = (rng.random_range(50..180), rng.random_range(50..180));
        let (x0, y0) = (rng.random_range(0..size), rng.random_range(0..size));
        for y in y0..(y0 + h).min(size) {
            for x in x0..(x0 + w).min(size) {
                let i = y * size + x;
                if cover[i] == LandCover::Grass {
                    cover[i] = LandCover::Field;
                }
            }
        }
    }

    // Roads: polylines across the map, 4–7 m wide, with buildings along them.
    let mut road_points: Vec<(f32, f32, f32, f32)> = Vec::new();
    for r in 0..(size / 300).max(2) {
        let horizontal = r % 2 == 0;
        let width = rng.random_range(4.0f32..7.0);
        let mut p = if horizontal {
            (0.0f32, rng.random_range(0.15..0.85) * size as f32)
        } else {
            (rng.random_range(0.15..0.85) * size as f32, 0.0f32)
        };
        let mut heading: f32 = if horizontal {
            0.0
        } else {
            core::f32::consts::FRAC_PI_2
        };
        let base = heading;
        while p.0 >= 0.0 && p.1 >= 0.0 && p.0 < size as f32 && p.1 < size as f32 {
            heading = (heading + rng.random_range(-0.35f32..0.35)).clamp(base - 0.6, base + 0.6);
            let len = rng.random_range(60.0f32..160.0);
            let (dx, dy) = (heading.cos(), heading.sin());
            let mut t = 0.0;
            while t < len {
                let (cx, cy) = (p.0 + t * dx, p.1 + t * dy);
                let rad = width / 2.0;
                let reach = rad.ceil() as i32;
                for oy in -reach..=reach {
                    for ox in -reach..=reach {
                        let (x, y) = (
                            (cx + ox as f32).round() as i64,
                            (cy + oy as f32).round() as i64,
                        );
                        if x < 0 || y < 0 || x >= size as i64 || y >= size as i64 {
                            continue;
                        }
                        let (ex, ey) = (x as f32 - cx, y as f32 - cy);
                        if ex * ex + ey * ey <= rad * rad {
                            cover[y as usize * size + x as usize] = LandCover::Road;
                        }
                    }
                }
                t += 1.0;
            }
            road_points.push((p.0, p.1, dx, dy));
            p = (p.0 + len * dx, p.1 + len * dy);
        }
    }
    for &(px, py, dx, dy) in &road_points {
        for _ in 0..rng.random_range(0..3) {
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let t = rng.random_range(0.0f32..60.0);
            let off = rng.random_range(10.0f32..22.0) * side;
            let (cx, cy) = (px + t * dx - off * dy, py + t * dy + off * dx);
            let (bw, bh) = (
                rng.random_range(8..20) as i64,
                rng.random_range(8..14) as i64,
            );
            let height = rng.random_range(5..=15u8);
            let (x0, y0) = (cx as i64 - bw / 2, cy as i64 - bh / 2);
            let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < size as i64 && y < size as i64;
            let free = (y0..y0 + bh).all(|y| {
                (x0..x0 + bw)
                    .all(|x| inside(x, y) && grass_like(cover[y as usize * size + x as usize]))
            });
            if !free {
                continue;
            }
            for y in y0..y0 + bh {
                for x in x0..x0 + bw {
                    let i = y as usize * size + x as usize;
                    cover[i] = LandCover::Building;
                    object_height[i] = height;
                }
            }
        }
    }

    // Trees, bushes, rocks, fallen trees.
    for y in 1..size - 1 {
        for x in 1..size - 1 {
            let i = y * size + x;
            let u = (hash2(x as i32, y as i32, s[4]) >> 8) as f32 / 16_777_216.0;
            let (class, h) = match cover[i] {
                LandCover::Forest if u < 0.07 => (LandCover::Tree, rng.random_range(10..=25u8)),
                LandCover::Forest if u < 0.072 => (LandCover::FallenTree, 1),
                LandCover::Forest if u < 0.074 => (LandCover::Rock, 1),
                LandCover::YoungForest if u < 0.05 => (LandCover::Tree, rng.random_range(5..=10u8)),
                LandCover::YoungForest if u < 0.08 => (LandCover::Bush, rng.random_range(1..=2u8)),
                LandCover::Grass if u < 0.0015 => (LandCover::Tree, rng.random_range(6..=16u8)),
                LandCover::Grass if u < 0.004 => (LandCover::Bush, rng.random_range(1..=2u8)),
                LandCover::Grass if u < 0.0048 => (LandCover::Rock, 1),
                _ => continue,
            };
            cover[i] = class;
            object_height[i] = h;
            if class == LandCover::FallenTree {
                let (ax, ay) = if u < 0.071 { (1, 0) } else { (0, 1) };
                for k in 1..5 {
                    let (xx, yy) = (x + k * ax, y + k * ay);
                    if xx < size && yy < size && cover[yy * size + xx] == LandCover::Forest {
                        cover[yy * size + xx] = LandCover::FallenTree;
                        object_height[yy * size + xx] = 1;
                    }
                }
            }
        }
    }

    World {
        width: size,
        height: size,
        resolution: 1.0,
        cover,
        object_height,
        elevation: hills.then_some(elevation),
    }
}

/// `count` seeded camera positions on open, passable ground (road, field, grass) at least 50
/// cells from the edge, with seeded yaws. Empty if the world has no such cell.
pub fn demo_viewpoints(world: &World, count: usize, seed: u64) -> Vec<Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let margin = 50.min(world.width / 4).min(world.height / 4);
    let open: Vec<usize> = (0..world.cover.len())
        .filter(|&i| {
            let (x, y) = (i % world.width, i / world.width);
            x >= margin
                && y >= margin
                && x + margin < world.width
                && y + margin < world.height
                && matches!(
                    world.cover[i],
                    LandCover::Road | LandCover::Field | LandCover::Grass
                )
        })
        .collect();
    if open.is_empty() {
        return Vec::new();
    }
    (0..count)
        .map(|_| {
            let i = open[rng.random_range(0..open.len())];
            let r = world.resolution;
            Pose::new(
                (i % world.width) as f32 * r,
                (i / world.width) as f32 * r,
                rng.random_range(-core::f32::consts::PI..core::f32::consts::PI),
            )
        })
        .collect()
}
