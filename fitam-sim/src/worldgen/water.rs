//! Rivers, and beaches and marsh along the shores.

use std::f32::consts::{FRAC_PI_2, PI};

use rand::Rng;
use rayon::prelude::*;

use super::noise::{Fbm, lower_quantile, normal, sorted, stochastic_round, stream_rng, uniform};
use super::shapes::for_each_in_capsule;
use super::{Gen, is_natural, stream};
use crate::world::LandCover;

impl Gen<'_> {
    /// Meandering rivers from a map edge; returns how many were drawn.
    pub(super) fn rivers(&mut self) -> usize {
        let cfg = &self.cfg.water;
        let mut rng = stream_rng(self.cfg.seed, stream::RIVERS);
        let side_km = ((self.w as f32 * self.res) * (self.h as f32 * self.res)).sqrt() / 1000.0;
        let n = stochastic_round(&mut rng, cfg.rivers_per_km * side_km);
        let (w, h) = (self.w, self.h);
        let (wf, hf) = ((w - 1) as f32, (h - 1) as f32);
        let step = self.cells(5.0).max(1.0);
        let max_steps = (4.0 * (wf + hf) / step) as usize + 8;
        for _ in 0..n {
            let edge = rng.random_range(0..4u32);
            let s = rng.random::<f32>();
            let (mut p, base_heading) = match edge {
                0 => ((s * wf, 0.0), FRAC_PI_2),
                1 => ((wf, s * hf), PI),
                2 => ((s * wf, hf), -FRAC_PI_2),
                _ => ((0.0, s * hf), 0.0),
            };
            let target = base_heading + rng.random_range(-0.5..0.5);
            let mut heading = target + rng.random_range(-0.3..0.3);
            let mut curv = 0.0f32;
            let mut width = uniform(&mut rng, cfg.river_width_m);
            for _ in 0..max_steps {
                curv = 0.85 * curv + 0.06 * normal(&mut rng);
                heading += curv + 0.04 * (target - heading);
                let q = (p.0 + step * heading.cos(), p.1 + step * heading.sin());
                width = (width + normal(&mut rng) * 0.3)
                    .clamp(cfg.river_width_m.0, cfg.river_width_m.1);
                let r = self.cells(width * 0.5).max(1.0);
                let cover = &mut self.world.cover;
                for_each_in_capsule(w, h, p, q, r, |x, y| cover[y * w + x] = LandCover::Water);
                p = q;
                if p.0 < -r || p.1 < -r || p.0 > wf + r || p.1 > hf + r {
                    break;
                }
            }
        }
        // Rivers keep the terrain's elevation (they follow its slope; lakes are flat at 0 m).
        n
    }

    /// Beaches and marsh along some shores.
    pub(super) fn shores(&mut self) {
        let cfg = &self.cfg.water;
        let max_band_m = cfg.beach_width_m.1.max(cfg.marsh_width_m);
        if max_band_m <= 0.0
            || (cfg.beach_shore_share <= 0.0 && cfg.marsh_shore_share <= 0.0)
            || !self.world.cover.contains(&LandCover::Water)
        {
            return;
        }
        let dist = self.water_distance(self.cells(max_band_m).ceil() as u32 + 1);
        let (seed, res) = (self.cfg.seed, self.res);
        let beach = Fbm::new(seed, stream::BEACH, 150.0, 2, res);
        let marsh = Fbm::new(seed, stream::MARSH, 220.0, 2, res);
        let pts = self.sample_points();
        let t_beach = lower_quantile(
            &sorted(pts.iter().map(|&(x, y)| beach.sample(x, y)).collect()),
            1.0 - cfg.beach_shore_share,
        );
        let t_marsh = lower_quantile(
            &sorted(pts.iter().map(|&(x, y)| marsh.sample(x, y)).collect()),
            1.0 - cfg.marsh_shore_share,
        );
        let (bw, mw) = (cfg.beach_width_m, cfg.marsh_width_m);
        let w = self.w;
        self.world
            .cover
            .par_chunks_mut(w)
            .zip(dist.par_chunks(w))
            .enumerate()
            .for_each(|(y, (row, drow))| {
                for x in 0..w {
                    let d = drow[x];
                    if d == 0 || d == u16::MAX || !is_natural(row[x]) {
                        continue;
                    }
                    // Chamfer 3-4 units → metres (distance to the nearest water cell centre).
                    let d_m = d as f32 / 3.0 * res;
                    let (xf, yf) = (x as f32, y as f32);
                    let fb = beach.sample(xf, yf);
                    if fb >= t_beach {
                        let width = bw.0 + (bw.1 - bw.0) * ((fb - t_beach) * 4.0).clamp(0.0, 1.0);
                        if d_m <= width.max(res) {
                            row[x] = LandCover::Beach;
                            continue;
                        }
                    }
                    let fm = marsh.sample(xf, yf);
                    if fm >= t_marsh
                        && d_m <= (mw * ((fm - t_marsh) * 4.0).clamp(0.0, 1.0)).max(res)
                    {
                        row[x] = LandCover::Marsh;
                    }
                }
            });
    }

    /// Chamfer (3-4) distance to the nearest water cell, in thirds of a cell, saturating at
    /// `cap_cells` cells (`u16::MAX` beyond); 0 on water.
    ///
    /// Computed in fixed bands of rows, each with a halo of `cap_cells` rows on both sides and
    /// processed in parallel: a distance ≤ the cap is realised by a path that stays within
    /// `cap_cells` rows, so every band gives the same values as one pass over the whole grid,
    /// for any thread count.
    pub(super) fn water_distance(&self, cap_cells: u32) -> Vec<u16> {
        const BAND: usize = 512;
        let (w, h) = (self.w, self.h);
        let cap = (cap_cells.saturating_mul(3)).min(u16::MAX as u32 - 8) as u16;
        let halo = cap_cells as usize + 1;
        let cover = &self.world.cover;
        let mut d = vec![u16::MAX; w * h];
        d.par_chunks_mut(BAND * w).enumerate().for_each(|(b, out)| {
            let y0 = (b * BAND).saturating_sub(halo);
            let y1 = ((b + 1) * BAND + halo).min(h);
            let rows = &cover[y0 * w..y1 * w];
            if !rows.contains(&LandCover::Water) {
                return; // all u16::MAX already
            }
            let mut local: Vec<u16> = rows
                .iter()
                .map(|c| if *c == LandCover::Water { 0 } else { u16::MAX })
                .collect();
            chamfer(&mut local, w, y1 - y0, cap);
            let off = (b * BAND - y0) * w;
            out.copy_from_slice(&local[off..off + out.len()]);
        });
        d
    }
}

/// Two-pass 3-4 chamfer distance transform in place (0 = source, `u16::MAX` = none), values
/// above `cap` become `u16::MAX`. Each pass first takes the (final) previous row's three
/// neighbours — a vectorisable loop — then scans the row for the in-row neighbour, which is the
/// raster-order algorithm's result.
pub(super) fn chamfer(d: &mut [u16], w: usize, h: usize, cap: u16) {
    fn from_row(cur: &mut [u16], prev: &[u16]) {
        let w = cur.len();
        let prev = &prev[..w];
        if w == 1 {
            cur[0] = cur[0].min(prev[0].saturating_add(3));
            return;
        }
        cur[0] = cur[0]
            .min(prev[0].saturating_add(3))
            .min(prev[1].saturating_add(4));
        cur[w - 1] = cur[w - 1]
            .min(prev[w - 1].saturating_add(3))
            .min(prev[w - 2].saturating_add(4));
        for (c, p) in cur[1..w - 1].iter_mut().zip(prev.windows(3)) {
            *c = (*c)
                .min(p[1].saturating_add(3))
                .min(p[0].saturating_add(4))
                .min(p[2].saturating_add(4));
        }
    }
    for y in 0..h {
        if y > 0 {
            let (before, rest) = d.split_at_mut(y * w);
            from_row(&mut rest[..w], &before[(y - 1) * w..]);
        }
        let row = &mut d[y * w..(y + 1) * w];
        for x in 1..w {
            row[x] = row[x].min(row[x - 1].saturating_add(3));
        }
    }
    for y in (0..h).rev() {
        if y + 1 < h {
            let (head, after) = d.split_at_mut((y + 1) * w);
            from_row(&mut head[y * w..], &after[..w]);
        }
        let row = &mut d[y * w..(y + 1) * w];
        for x in (0..w - 1).rev() {
            row[x] = row[x].min(row[x + 1].saturating_add(3));
        }
    }
    for v in d.iter_mut() {
        if *v > cap {
            *v = u16::MAX;
        }
    }
}
