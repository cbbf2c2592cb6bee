//! The road network: towns and edge points joined by a minimum spanning tree, through roads,
//! loops and dead-end branches, each a curved polyline painted over land and water.

use std::f32::consts::FRAC_PI_2;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::noise::{normal, stochastic_round, stream_rng, uniform};
use super::shapes::for_each_in_capsule;
use super::{Gen, P, stream};
use crate::world::LandCover;

pub(super) struct Road {
    pub(super) points: Vec<P>,
    pub(super) width_m: f32,
}

pub(super) struct Network {
    pub(super) roads: Vec<Road>,
    pub(super) towns: Vec<P>,
}

impl Gen<'_> {
    /// The road network; returns (node count, network).
    pub(super) fn roads(&mut self) -> (usize, Network) {
        let cfg = &self.cfg.roads;
        let mut rng = stream_rng(self.cfg.seed, stream::ROADS);
        let (w, h) = (self.w, self.h);
        let (wf, hf) = ((w - 1) as f32, (h - 1) as f32);
        let area_km2 = (w as f32 * self.res) * (h as f32 * self.res) / 1.0e6;
        let side_km = area_km2.sqrt();
        let max_seg = self.cells(20.0).max(2.0);
        let curvature = cfg.curvature;

        // Towns: uniform inside a margin, avoiding water where possible.
        // At least 2 towns unless the config asks for no towns at all.
        let mut n_towns = stochastic_round(&mut rng, cfg.towns_per_km2 * area_km2);
        if cfg.towns_per_km2 > 0.0 {
            n_towns = n_towns.max(2);
        }
        let margin = (0.05 * wf.min(hf)).min(self.cells(100.0));
        let mut towns = Vec::with_capacity(n_towns);
        for _ in 0..n_towns {
            let mut p = (0.0, 0.0);
            for _ in 0..30 {
                p = (
                    rng.random_range(margin..=wf - margin),
                    rng.random_range(margin..=hf - margin),
                );
                let i = p.1.round() as usize * w + p.0.round() as usize;
                if self.world.cover[i] != LandCover::Water {
                    break;
                }
            }
            towns.push(p);
        }
        // Through roads: pairs of points on two different edges.
        let n_through = stochastic_round(&mut rng, cfg.through_roads_per_km * side_km);
        let edge_point = |rng: &mut ChaCha8Rng, e: u32| -> P {
            let s = rng.random_range(0.1f32..0.9);
            match e {
                0 => (s * wf, 0.0),
                1 => (wf, s * hf),
                2 => (s * wf, hf),
                _ => (0.0, s * hf),
            }
        };
        let mut nodes = towns.clone();
        let mut through = Vec::new();
        for _ in 0..n_through {
            let e1 = rng.random_range(0..4u32);
            let e2 = (e1 + rng.random_range(1..4u32)) % 4;
            let a = edge_point(&mut rng, e1);
            let b = edge_point(&mut rng, e2);
            through.push((nodes.len(), nodes.len() + 1));
            nodes.push(a);
            nodes.push(b);
        }

        // Minimum spanning tree over all nodes (Prim), so every node is linked.
        let n = nodes.len();
        if n == 0 {
            return (
                0,
                Network {
                    roads: Vec::new(),
                    towns,
                },
            );
        }
        let d2 = |i: usize, j: usize| {
            (nodes[i].0 - nodes[j].0).powi(2) + (nodes[i].1 - nodes[j].1).powi(2)
        };
        let mut in_tree = vec![false; n];
        let mut best = vec![(f32::INFINITY, usize::MAX); n];
        let mut links: Vec<(usize, usize)> = Vec::new();
        in_tree[0] = true;
        for (j, b) in best.iter_mut().enumerate().skip(1) {
            *b = (d2(0, j), 0);
        }
        for _ in 1..n {
            let (j, _) = (0..n)
                .filter(|&j| !in_tree[j])
                .map(|j| (j, best[j].0))
                .fold((usize::MAX, f32::INFINITY), |acc, (j, d)| {
                    if d < acc.1 { (j, d) } else { acc }
                });
            in_tree[j] = true;
            links.push((best[j].1, j));
            for k in 0..n {
                if !in_tree[k] {
                    let dk = d2(j, k);
                    if dk < best[k].0 {
                        best[k] = (dk, j);
                    }
                }
            }
        }
        // Loops: a town's link to the nearest of its 3 nearest nodes not yet linked to it.
        let mut linked: std::collections::HashSet<(usize, usize)> =
            links.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
        for i in 0..towns.len() {
            if rng.random::<f32>() >= cfg.loop_probability {
                continue;
            }
            let mut near = [(f32::INFINITY, usize::MAX); 3];
            for j in (0..n).filter(|&j| j != i) {
                let d = d2(i, j);
                if d < near[2].0 {
                    near[2] = (d, j);
                    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                }
            }
            if let Some(&(_, j)) = near
                .iter()
                .find(|&&(_, j)| j != usize::MAX && !linked.contains(&(i.min(j), i.max(j))))
            {
                linked.insert((i.min(j), i.max(j)));
                links.push((i, j));
            }
        }

        let mut roads = Vec::new();
        for &(a, b) in &through {
            let width_m = uniform(&mut rng, cfg.main_width_m);
            let points = curvy(&mut rng, nodes[a], nodes[b], curvature, max_seg, w, h);
            roads.push(Road { points, width_m });
        }
        for &(a, b) in &links {
            let width_m = uniform(&mut rng, cfg.secondary_width_m);
            let points = curvy(&mut rng, nodes[a], nodes[b], curvature, max_seg, w, h);
            roads.push(Road { points, width_m });
        }
        // Branches: dead ends starting on a vertex of an existing road.
        let n_branch = stochastic_round(&mut rng, cfg.branches_per_km2 * area_km2);
        for _ in 0..n_branch {
            if roads.is_empty() {
                break;
            }
            let total: usize = roads.iter().map(|r: &Road| r.points.len()).sum();
            let mut k = rng.random_range(0..total);
            let ri = roads
                .iter()
                .position(|r| {
                    if k < r.points.len() {
                        true
                    } else {
                        k -= r.points.len();
                        false
                    }
                })
                .expect("k < total");
            let pts = &roads[ri].points;
            let start = pts[k];
            let (p, q) = if k + 1 < pts.len() {
                (pts[k], pts[k + 1])
            } else {
                (pts[k - 1], pts[k])
            };
            let tangent = (q.1 - p.1).atan2(q.0 - p.0);
            let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let dir = tangent + side * (FRAC_PI_2 + rng.random_range(-0.5..0.5));
            let len = self.cells(uniform(&mut rng, cfg.branch_length_m));
            let end = (
                (start.0 + len * dir.cos()).clamp(0.0, wf),
                (start.1 + len * dir.sin()).clamp(0.0, hf),
            );
            let width_m = uniform(&mut rng, cfg.branch_width_m);
            if ((end.0 - start.0).powi(2) + (end.1 - start.1).powi(2)).sqrt() < self.cells(10.0) {
                continue;
            }
            let points = curvy(&mut rng, start, end, curvature, max_seg, w, h);
            roads.push(Road { points, width_m });
        }

        // Paint.
        let cover = &mut self.world.cover;
        for r in &roads {
            let rad = (r.width_m / (2.0 * self.res)).max(1.0);
            for seg in r.points.windows(2) {
                for_each_in_capsule(w, h, seg[0], seg[1], rad, |x, y| {
                    cover[y * w + x] = LandCover::Road
                });
            }
        }
        (n, Network { roads, towns })
    }
}

/// A curved polyline from `a` to `b` by midpoint displacement (lateral offsets of
/// `curvature × segment length`, Gaussian), refined until segments are at most `max_seg` long,
/// vertices clamped into `[0, w−1] × [0, h−1]`. Endpoints are kept.
pub(super) fn curvy(
    rng: &mut ChaCha8Rng,
    a: P,
    b: P,
    curvature: f32,
    max_seg: f32,
    w: usize,
    h: usize,
) -> Vec<P> {
    let mut pts = vec![a, b];
    let clamp = |p: P| {
        (
            p.0.clamp(0.0, (w - 1) as f32),
            p.1.clamp(0.0, (h - 1) as f32),
        )
    };
    for _ in 0..24 {
        let mut next = Vec::with_capacity(pts.len() * 2);
        let mut refined = false;
        for win in pts.windows(2) {
            let (p, q) = (win[0], win[1]);
            next.push(p);
            let (dx, dy) = (q.0 - p.0, q.1 - p.1);
            let len = (dx * dx + dy * dy).sqrt();
            if len > max_seg {
                let off = normal(rng).clamp(-2.5, 2.5) * curvature * len;
                let (nx, ny) = (-dy / len, dx / len);
                next.push(clamp((
                    (p.0 + q.0) * 0.5 + nx * off,
                    (p.1 + q.1) * 0.5 + ny * off,
                )));
                refined = true;
            }
        }
        next.push(*pts.last().expect("non-empty"));
        pts = next;
        if !refined {
            break;
        }
    }
    pts
}
