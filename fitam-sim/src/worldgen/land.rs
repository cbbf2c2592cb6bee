//! The base pass: lakes, woodland (forest, young forest, clearings), field parcels and grass,
//! and the optional height map.

use rayon::prelude::*;

use super::noise::{Coarse, Fbm, ParcelRow, lower_quantile, sorted, stream_seed};
use super::{Gen, P, stream};
use crate::world::{ELEVATION_STEP_M, LandCover};

impl Gen<'_> {
    pub(super) fn base_pass(&mut self) {
        let cfg = self.cfg;
        let (seed, res, w, h) = (cfg.seed, self.res, self.w, self.h);
        let l = &cfg.land;
        let amp = cfg.relief.amplitude_m;
        // The smooth fields are evaluated on coarse lattices and interpolated bilinearly
        // (see `Coarse`); terrain at most 4 cells apart when it becomes the height map.
        let field = |stream: u64, scale_m: f32, octaves: u32, max_step: usize| {
            let fbm = Fbm::new(seed, stream, scale_m, octaves, res);
            Coarse::new(
                &fbm,
                w,
                h,
                Coarse::step_for(scale_m, octaves, res, max_step),
            )
        };
        let terrain_max_step = if amp > 0.0 { 4 } else { 8 };
        let wood = field(stream::WOODLAND, l.stand_scale_m, 5, 8);
        let young = field(stream::YOUNG, l.stand_scale_m * 0.4, 3, 8);
        let clearing = field(stream::CLEARING, 80.0, 3, 8);
        let terrain = field(
            stream::TERRAIN,
            cfg.relief.scale_m,
            cfg.relief.octaves,
            terrain_max_step,
        );
        // Young forest where min(young noise, EDGE_K · (woodland − threshold)) is low: in patches
        // and along stand edges.
        const EDGE_K: f32 = 6.0;

        let pts = self.sample_points();
        let at = |f: &Coarse, p: &P| f.at(p.0 as usize, p.1 as usize);
        let a_s = sorted(pts.iter().map(|p| at(&wood, p)).collect());
        let t_wood = lower_quantile(&a_s, 1.0 - l.woodland_fraction);
        let t_s = sorted(pts.iter().map(|p| at(&terrain, p)).collect());
        let t_lake = lower_quantile(&t_s, cfg.water.lake_fraction);
        let t_base = if t_lake.is_finite() {
            t_lake
        } else {
            lower_quantile(&t_s, 0.005)
        };
        let t_top = lower_quantile(&t_s, 0.995);
        let c_s = sorted(pts.iter().map(|p| at(&clearing, p)).collect());
        let t_clear = lower_quantile(&c_s, 1.0 - l.clearing_share);
        let y_s = sorted(
            pts.iter()
                .filter_map(|p| {
                    let a = at(&wood, p);
                    (a >= t_wood).then(|| at(&young, p).min(EDGE_K * (a - t_wood)))
                })
                .collect(),
        );
        let t_young = lower_quantile(&y_s, l.young_forest_share);

        let parcel = (l.parcel_size_m / res).max(2.0);
        let parcel_seed = stream_seed(seed, stream::PARCELS);
        let field_share = l.field_share;
        let span = (t_top - t_base).max(1e-6);

        let mut elevation = (amp > 0.0).then(|| vec![0.0f32; w * h]);
        let cover = &mut self.world.cover;
        let body = |y: usize, row: &mut [LandCover], erow: Option<&mut [f32]>| {
            let mut a = vec![0.0f32; w];
            let mut t = vec![0.0f32; w];
            let mut b = vec![0.0f32; w];
            let mut c = vec![0.0f32; w];
            wood.row(y, &mut a);
            terrain.row(y, &mut t);
            young.row(y, &mut b);
            clearing.row(y, &mut c);
            let mut parcels = ParcelRow::new(parcel_seed, parcel, y as f32);
            for x in 0..w {
                row[x] = if t[x] < t_lake {
                    LandCover::Water
                } else if a[x] >= t_wood {
                    if c[x] >= t_clear {
                        LandCover::Grass
                    } else if b[x].min(EDGE_K * (a[x] - t_wood)) < t_young {
                        LandCover::YoungForest
                    } else {
                        LandCover::Forest
                    }
                } else if parcels.value(x as f32) < field_share {
                    LandCover::Field
                } else {
                    LandCover::Grass
                };
            }
            if let Some(erow) = erow {
                for x in 0..w {
                    let e = if row[x] == LandCover::Water {
                        0.0
                    } else {
                        amp * ((t[x] - t_base) / span).clamp(0.0, 1.0)
                    };
                    // e ≥ 0: truncation of e/step + ½ rounds to the 1/256 m grid.
                    erow[x] = ((e / ELEVATION_STEP_M + 0.5) as i32) as f32 * ELEVATION_STEP_M;
                }
            }
        };
        match &mut elevation {
            Some(e) => cover
                .par_chunks_mut(w)
                .zip(e.par_chunks_mut(w))
                .enumerate()
                .for_each(|(y, (row, erow))| body(y, row, Some(erow))),
            None => cover
                .par_chunks_mut(w)
                .enumerate()
                .for_each(|(y, row)| body(y, row, None)),
        }
        self.world.elevation = elevation;
    }
}
