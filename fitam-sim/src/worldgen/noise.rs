//! Random streams and noise: seeded ChaCha8 streams, hashed lattice values, fractal value
//! noise (point samples, rows, coarse lattices), Voronoi parcels, quantiles of samples.

use std::f32::consts::TAU;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

#[inline]
pub(super) fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

pub(super) fn stream_seed(seed: u64, stream: u64) -> u64 {
    splitmix64(seed ^ splitmix64(stream.wrapping_mul(0xD6E8_FEB8_6659_FD93)))
}

pub(super) fn stream_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(stream_seed(seed, stream))
}

/// Hash of a lattice point.
#[inline]
pub(super) fn lattice_hash(seed: u64, ix: i32, iy: i32) -> u64 {
    splitmix64(seed ^ ((ix as u32 as u64) | ((iy as u32 as u64) << 32)))
}

/// Lattice value in [-1, 1).
#[inline]
pub(super) fn lattice_value(seed: u64, ix: i32, iy: i32) -> f32 {
    (lattice_hash(seed, ix, iy) >> 40) as f32 * (2.0 / 16_777_216.0) - 1.0
}

/// Uniform in [0, 1) from a hash.
#[inline]
pub(super) fn unit(h: u64) -> f32 {
    (h >> 40) as f32 * (1.0 / 16_777_216.0)
}

/// ⌊v⌋ for |v| < 2³¹ without a libm call (the x86-64 baseline has no SSE4.1 `roundss`).
#[inline]
pub(super) fn fast_floor(v: f32) -> i32 {
    let i = v as i32;
    if (i as f32) > v { i - 1 } else { i }
}

#[inline]
pub(super) fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Octave {
    pub(super) seed: u64,
    /// Lattice units per cell.
    pub(super) freq: f32,
    pub(super) ox: f32,
    pub(super) oy: f32,
    pub(super) amp: f32,
}

/// Fractal (fBm) value noise over cell coordinates; values roughly in [-1, 1].
///
/// [`Fbm::sample`] and [`Fbm::add_row`] give bit-identical values (same operations in the same
/// order), the latter reusing lattice values along a row.
#[derive(Debug, Clone)]
pub(super) struct Fbm {
    pub(super) octaves: Vec<Octave>,
}

impl Fbm {
    pub(super) fn new(seed: u64, stream: u64, scale_m: f32, octaves: u32, resolution: f32) -> Self {
        let mut rng = stream_rng(seed, stream);
        let mut amp = 1.0f32;
        let mut total = 0.0f32;
        let mut out = Vec::new();
        for k in 0..octaves {
            let scale_cells = (scale_m / resolution) / (1u32 << k) as f32;
            out.push(Octave {
                seed: rng.random(),
                freq: 1.0 / scale_cells.max(1.0),
                ox: rng.random_range(0.0..4096.0),
                oy: rng.random_range(0.0..4096.0),
                amp,
            });
            total += amp;
            amp *= 0.5;
        }
        for o in &mut out {
            o.amp /= total;
        }
        Self { octaves: out }
    }

    #[inline]
    pub(super) fn sample(&self, x: f32, y: f32) -> f32 {
        let mut acc = 0.0f32;
        for o in &self.octaves {
            let v = y * o.freq + o.oy;
            let iv = fast_floor(v);
            let sv = smooth(v - iv as f32);
            let u = x * o.freq + o.ox;
            let iu = fast_floor(u);
            let su = smooth(u - iu as f32);
            let a = column_value(o.seed, iu, iv, sv);
            let b = column_value(o.seed, iu + 1, iv, sv);
            acc += o.amp * (a + (b - a) * su);
        }
        acc
    }

    /// Adds the noise of row `y` (cells 0..out.len()) to `out`.
    #[cfg(test)]
    pub(super) fn add_row(&self, y: f32, out: &mut [f32]) {
        self.add_row_strided(y, 1.0, out);
    }

    /// Adds the noise at cells (i · step, y), i = 0..out.len(), to `out`.
    pub(super) fn add_row_strided(&self, y: f32, step: f32, out: &mut [f32]) {
        for o in &self.octaves {
            let v = y * o.freq + o.oy;
            let iv = fast_floor(v);
            let sv = smooth(v - iv as f32);
            let mut cur = i32::MIN;
            let (mut a, mut b) = (0.0f32, 0.0f32);
            for (x, acc) in out.iter_mut().enumerate() {
                let u = (x as f32 * step) * o.freq + o.ox;
                let iu = fast_floor(u);
                let su = smooth(u - iu as f32);
                if iu != cur {
                    if iu == cur.wrapping_add(1) {
                        a = b;
                    } else {
                        a = column_value(o.seed, iu, iv, sv);
                    }
                    b = column_value(o.seed, iu + 1, iv, sv);
                    cur = iu;
                }
                *acc += o.amp * (a + (b - a) * su);
            }
        }
    }
}

#[inline]
pub(super) fn column_value(seed: u64, iu: i32, iv: i32, sv: f32) -> f32 {
    let h0 = lattice_value(seed, iu, iv);
    let h1 = lattice_value(seed, iu, iv + 1);
    h0 + (h1 - h0) * sv
}

/// A noise field evaluated every `step` cells in x and y and interpolated bilinearly in between:
/// ~1/step² of the noise cost. The fields it holds have their finest octave ≥ 20 m, smooth at
/// that spacing. Values are a pure function of (field, cell), whatever the row split.
pub(super) struct Coarse {
    pub(super) step: usize,
    pub(super) cw: usize,
    pub(super) v: Vec<f32>,
    pub(super) w: usize,
    /// k / step for k in 0..step.
    pub(super) frac: Vec<f32>,
}

impl Coarse {
    pub(super) fn new(f: &Fbm, w: usize, h: usize, step: usize) -> Self {
        let cw = (w - 1) / step + 2;
        let ch = (h - 1) / step + 2;
        let mut v = vec![0.0f32; cw * ch];
        v.par_chunks_mut(cw)
            .enumerate()
            .for_each(|(j, row)| f.add_row_strided((j * step) as f32, step as f32, row));
        let frac = (0..step).map(|k| k as f32 / step as f32).collect();
        Self {
            step,
            cw,
            v,
            w,
            frac,
        }
    }

    /// Lattice spacing for a field whose finest octave has wavelength
    /// `scale_m / 2^(octaves−1)`: a quarter of it, 1 ..= `max_step` cells.
    pub(super) fn step_for(scale_m: f32, octaves: u32, res: f32, max_step: usize) -> usize {
        let finest_cells = scale_m / res / (1u64 << octaves.saturating_sub(1)) as f32;
        ((finest_cells / 4.0).floor() as usize).clamp(1, max_step)
    }

    /// The interpolated value at cell (x, y).
    pub(super) fn at(&self, x: usize, y: usize) -> f32 {
        let (i, j) = (x / self.step, y / self.step);
        let fx = self.frac[x % self.step];
        let fy = self.frac[y % self.step];
        let r0 = &self.v[j * self.cw..(j + 1) * self.cw];
        let r1 = &self.v[(j + 1) * self.cw..(j + 2) * self.cw];
        let a = r0[i] + (r1[i] - r0[i]) * fy;
        let b = r0[i + 1] + (r1[i + 1] - r0[i + 1]) * fy;
        a + (b - a) * fx
    }

    /// Row `y`, interpolated into `out` (length = world width); same values as [`Coarse::at`].
    pub(super) fn row(&self, y: usize, out: &mut [f32]) {
        let step = self.step;
        let j = y / step;
        let fy = self.frac[y % step];
        let r0 = &self.v[j * self.cw..(j + 1) * self.cw];
        let r1 = &self.v[(j + 1) * self.cw..(j + 2) * self.cw];
        for (i, chunk) in out[..self.w].chunks_mut(step).enumerate() {
            let a = r0[i] + (r1[i] - r0[i]) * fy;
            let b = r0[i + 1] + (r1[i + 1] - r0[i + 1]) * fy;
            for (o, fx) in chunk.iter_mut().zip(&self.frac) {
                *o = a + (b - a) * fx;
            }
        }
    }
}

/// Threshold below which a fraction `f` of `sorted` lies (−∞ for 0, +∞ for 1).
pub(super) fn lower_quantile(sorted: &[f32], f: f32) -> f32 {
    if f <= 0.0 || sorted.is_empty() {
        return f32::NEG_INFINITY;
    }
    if f >= 1.0 {
        return f32::INFINITY;
    }
    let k = ((f as f64) * sorted.len() as f64).round() as usize;
    if k == 0 {
        f32::NEG_INFINITY
    } else if k >= sorted.len() {
        f32::INFINITY
    } else {
        sorted[k]
    }
}

pub(super) fn sorted(mut v: Vec<f32>) -> Vec<f32> {
    v.sort_by(f32::total_cmp);
    v
}

pub(super) fn normal(rng: &mut ChaCha8Rng) -> f32 {
    // Box–Muller.
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

pub(super) fn uniform(rng: &mut ChaCha8Rng, r: (f32, f32)) -> f32 {
    if r.1 > r.0 {
        rng.random_range(r.0..r.1)
    } else {
        r.0
    }
}

/// Stochastic rounding: ⌊λ⌋ plus one with probability frac(λ).
pub(super) fn stochastic_round(rng: &mut ChaCha8Rng, lambda: f32) -> usize {
    let base = lambda.floor();
    let extra = rng.random::<f32>() < lambda - base;
    base as usize + extra as usize
}

/// Voronoi parcels along one row: jittered lattice points, each with a uniform value; a cell
/// takes the value of its nearest point. Caches the 3 × 3 neighbourhood while the lattice
/// column is unchanged.
pub(super) struct ParcelRow {
    pub(super) seed: u64,
    pub(super) size: f32,
    pub(super) y: f32,
    pub(super) jy: i32,
    pub(super) cur: i32,
    pub(super) pts: [(f32, f32, f32); 9],
}

impl ParcelRow {
    pub(super) fn new(seed: u64, size: f32, y: f32) -> Self {
        Self {
            seed,
            size,
            y,
            jy: fast_floor(y / size),
            cur: i32::MIN,
            pts: [(0.0, 0.0, 0.0); 9],
        }
    }

    pub(super) fn value(&mut self, x: f32) -> f32 {
        let jx = fast_floor(x / self.size);
        if jx != self.cur {
            self.cur = jx;
            let mut k = 0;
            for dj in -1..=1 {
                for di in -1..=1 {
                    let (i, j) = (jx + di, self.jy + dj);
                    let hsh = lattice_hash(self.seed, i, j);
                    let px = (i as f32 + 0.1 + 0.8 * unit(hsh)) * self.size;
                    let py = (j as f32 + 0.1 + 0.8 * unit(splitmix64(hsh))) * self.size;
                    self.pts[k] = (px, py, unit(splitmix64(hsh ^ 0x5555)));
                    k += 1;
                }
            }
        }
        let mut best = (f32::INFINITY, 0.0);
        for &(px, py, v) in &self.pts {
            let d = (px - x).powi(2) + (py - self.y).powi(2);
            if d < best.0 {
                best = (d, v);
            }
        }
        best.1
    }
}
