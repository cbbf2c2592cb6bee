//! Buildings: rotated boxes set back from the roads, denser in settlements and near towns,
//! each with a small grass yard.

use rand::Rng;

use super::noise::{Fbm, stream_rng, uniform};
use super::roads::Road;
use super::shapes::{for_each_in_rect, rect_inside};
use super::{Gen, P, height_u8, stream};
use crate::world::LandCover;

impl Gen<'_> {
    /// Buildings along the roads; returns how many were placed.
    pub(super) fn buildings(&mut self, roads: &[Road], towns: &[P]) -> usize {
        let cfg = &self.cfg.buildings;
        if cfg.density <= 0.0 {
            return 0;
        }
        let mut rng = stream_rng(self.cfg.seed, stream::BUILDINGS);
        let settlement = Fbm::new(self.cfg.seed, stream::SETTLEMENT, 500.0, 2, self.res);
        let (w, h) = (self.w, self.h);
        let spacing = self.cells(cfg.attempt_spacing_m);
        let town_r = self.cells(250.0);
        let yard = self.cells(cfg.yard_m);
        let margin = 1.0f32.max(self.cells(1.0));
        let mut placed = 0;
        let mut cells = Vec::new();
        for road in roads {
            let road_half = (road.width_m / (2.0 * self.res)).max(1.0);
            let mut next = spacing * rng.random_range(0.2..1.0);
            let mut walked = 0.0f32;
            for seg in road.points.windows(2) {
                let (p, q) = (seg[0], seg[1]);
                let len = ((q.0 - p.0).powi(2) + (q.1 - p.1).powi(2)).sqrt();
                if len <= 0.0 {
                    continue;
                }
                let dir = (q.1 - p.1).atan2(q.0 - p.0);
                while next <= walked + len {
                    let t = (next - walked) / len;
                    next += spacing * rng.random_range(0.6..1.4);
                    let at = (p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1));
                    let d_town = towns
                        .iter()
                        .map(|tn| ((tn.0 - at.0).powi(2) + (tn.1 - at.1).powi(2)).sqrt())
                        .fold(f32::INFINITY, f32::min);
                    let s = (1.5 * settlement.sample(at.0, at.1)
                        + (1.0 - d_town / town_r).max(0.0))
                    .clamp(0.0, 1.0);
                    let u: f32 = rng.random();
                    let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
                    let hu = self.cells(uniform(&mut rng, cfg.length_m)) * 0.5;
                    let hv = self.cells(uniform(&mut rng, cfg.depth_m)) * 0.5;
                    let setback = self.cells(uniform(&mut rng, cfg.setback_m));
                    let rot = dir + rng.random_range(-0.1..0.1);
                    let height = height_u8(uniform(&mut rng, cfg.height_m));
                    if u >= cfg.density * s {
                        continue;
                    }
                    let off = road_half + setback + hv + margin;
                    let (nx, ny) = (-dir.sin() * side, dir.cos() * side);
                    let c = (at.0 + nx * off, at.1 + ny * off);
                    if !rect_inside(w, h, c, rot, hu + margin, hv + margin) {
                        continue;
                    }
                    let cover = &self.world.cover;
                    let mut ok = true;
                    for_each_in_rect(w, h, c, rot, hu + margin, hv + margin, |x, y| {
                        ok &= !matches!(
                            cover[y * w + x],
                            LandCover::Road | LandCover::Water | LandCover::Building
                        );
                    });
                    if !ok {
                        continue;
                    }
                    let cover = &mut self.world.cover;
                    for_each_in_rect(w, h, c, rot, hu + yard, hv + yard, |x, y| {
                        let i = y * w + x;
                        if matches!(
                            cover[i],
                            LandCover::Field | LandCover::YoungForest | LandCover::Forest
                        ) {
                            cover[i] = LandCover::Grass;
                        }
                    });
                    cells.clear();
                    for_each_in_rect(w, h, c, rot, hu, hv, |x, y| cells.push(y * w + x));
                    for &i in &cells {
                        cover[i] = LandCover::Building;
                        self.world.object_height[i] = height;
                    }
                    placed += 1;
                }
                walked += len;
            }
        }
        placed
    }
}
