//! The reference's obstacles (§4.3): trees, bushes, rocks and fallen trees, sampled per parent
//! class with the reference densities and painted in rank order.

use std::f32::consts::PI;

use rand::Rng;
use rayon::prelude::*;

use super::config::ObstacleKind;
use super::noise::{stream_rng, uniform};
use super::shapes::{for_each_in_capsule, for_each_on_segment};
use super::{Gen, ObstacleStat, height_u8, stream};
use crate::world::LandCover;

/// Ground an obstacle footprint may cover: natural land, marsh, beach, other obstacles.
pub(super) fn obstacle_may_cover(c: LandCover) -> bool {
    !matches!(c, LandCover::Road | LandCover::Water | LandCover::Building)
}

impl Gen<'_> {
    /// The reference's obstacles (§4.3).
    pub(super) fn obstacles(&mut self) -> Vec<ObstacleStat> {
        let cfg = self.cfg;
        let (w, h, res) = (self.w, self.h, self.res);
        let mut counts = [0usize; 13];
        for c in &self.world.cover {
            counts[*c as usize] += 1;
        }
        let n = w * h;
        let cover = &self.world.cover;
        // Sampling reads the cover before any obstacle is painted, one RNG stream per rule.
        let sampled: Vec<(ObstacleStat, Vec<Obstacle>)> = cfg
            .obstacles
            .par_iter()
            .enumerate()
            .map(|(ri, rule)| {
                let parent_cells = counts[rule.parent as usize];
                let area = parent_cells as f64 * (res as f64 * res as f64);
                let count = (area * rule.density_per_m2 as f64).floor() as usize;
                let mut rng = stream_rng(cfg.seed, stream::OBSTACLES + ri as u64);
                let mut out = Vec::with_capacity(count);
                while out.len() < count {
                    let i = rng.random_range(0..n);
                    if cover[i] != rule.parent {
                        continue;
                    }
                    let d = uniform(&mut rng, rule.diameter_m);
                    let height = match rule.height_m {
                        Some(r) => uniform(&mut rng, r),
                        None => d,
                    };
                    let angle = if rule.kind == ObstacleKind::FallenTree {
                        rng.random_range(0.0..PI)
                    } else {
                        0.0
                    };
                    out.push(Obstacle {
                        x: (i % w) as i32,
                        y: (i / w) as i32,
                        diameter_m: d,
                        height: height_u8(height),
                        angle,
                    });
                }
                let stat = ObstacleStat {
                    parent: rule.parent,
                    kind: rule.kind,
                    parent_cells,
                    count,
                };
                (stat, out)
            })
            .collect();

        let mut order: Vec<usize> = (0..cfg.obstacles.len()).collect();
        order.sort_by_key(|&i| (cfg.obstacles[i].kind.paint_rank(), i));
        for ri in order {
            let rule = &cfg.obstacles[ri];
            let class = rule.kind.cover();
            for o in &sampled[ri].1 {
                let world = &mut self.world;
                let mut paint = |x: usize, y: usize| {
                    let i = y * w + x;
                    if obstacle_may_cover(world.cover[i]) {
                        world.cover[i] = class;
                        world.object_height[i] = o.height;
                    }
                };
                match rule.kind {
                    ObstacleKind::FallenTree => {
                        // A `length × diameter` bar: a 4-connected traversal of its centre line
                        // (no see-through gaps at 1 m cells) plus the cells within half its width.
                        let half_len = rule.length_m / (2.0 * res);
                        let (s, c) = o.angle.sin_cos();
                        let (cx, cy) = (o.x as f32, o.y as f32);
                        let a = (cx - half_len * c, cy - half_len * s);
                        let b = (cx + half_len * c, cy + half_len * s);
                        for_each_on_segment(w, h, a, b, &mut paint);
                        let half_w = o.diameter_m / (2.0 * res);
                        if half_w > 0.5 {
                            for_each_in_capsule(w, h, a, b, half_w, &mut paint);
                        }
                    }
                    _ => {
                        // Reference bug fix (§4.3): the authors draw a filled circle of radius
                        // `min(1, int(Ø/res))`, i.e. 0 or 1 pixel whatever the size (intended
                        // `max`). We use radius max(1, round(Ø / (2·res))) cells — the object's
                        // radius, at least one cell — so every obstacle covers at least the
                        // 5-cell plus of radius 1 and large objects at fine resolutions grow.
                        let r = ((o.diameter_m / (2.0 * res)).round() as i32).max(1);
                        for dy in -r..=r {
                            for dx in -r..=r {
                                if dx * dx + dy * dy > r * r {
                                    continue;
                                }
                                let (x, y) = (o.x + dx, o.y + dy);
                                if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                                    paint(x as usize, y as usize);
                                }
                            }
                        }
                    }
                }
            }
        }
        sampled.into_iter().map(|(s, _)| s).collect()
    }
}

pub(super) struct Obstacle {
    pub(super) x: i32,
    pub(super) y: i32,
    pub(super) diameter_m: f32,
    pub(super) height: u8,
    pub(super) angle: f32,
}
