//! Painting one image column front to back: the rows each ground cell, object side and top,
//! or tree crown covers, with the coverage that keeps near surfaces in front.

use super::march::{MaxMin, imax, imin};
use super::scene::{BLOCK, CellStyle};
use super::shade;
use super::{Frame, Renderer, to_byte};

/// Rows of one image column already filled: all rows from `bottom` down, plus (when
/// `floating`) the rows set in `mask`, filled by crowns that float above open ground.
pub(super) struct Coverage<'m> {
    pub(super) bottom: usize,
    pub(super) mask: &'m mut [u64],
    pub(super) floating: bool,
}

impl Coverage<'_> {
    #[inline(always)]
    pub(super) fn covered(&self, r: usize) -> bool {
        self.floating && (self.mask[r >> 6] >> (r & 63)) & 1 != 0
    }

    #[inline(always)]
    pub(super) fn set(&mut self, r: usize) {
        self.mask[r >> 6] |= 1 << (r & 63);
        self.floating = true;
    }

    /// Moves `bottom` up past rows already filled, so that `bottom − 1` is the lowest free row.
    #[inline(always)]
    pub(super) fn settle(&mut self) {
        if self.floating {
            while self.bottom > 0 && self.covered(self.bottom - 1) {
                self.bottom -= 1;
            }
        }
    }
}

/// One column being painted front to back.
pub(super) struct Column<'a, 'm> {
    pub(super) r: &'a Renderer,
    pub(super) f: &'a Frame<'a>,
    pub(super) c: usize,
    pub(super) dir: [f32; 2],
    /// Row slope factor of this column (`row_t · k` is a row's slope) and its inverse.
    pub(super) k: f32,
    pub(super) inv_k: f32,
    pub(super) cov: Coverage<'m>,
    pub(super) rgb: &'a mut [u8],
}

impl Column<'_, '_> {
    /// Slope of the lowest free row.
    #[inline(always)]
    pub(super) fn next(&self) -> f32 {
        self.r.row_t[self.cov.bottom - 1] * self.k
    }

    #[inline(always)]
    pub(super) fn done(&self) -> bool {
        self.cov.bottom == 0
    }

    /// Slope of row `r`.
    #[inline(always)]
    pub(super) fn slope(&self, r: usize) -> f32 {
        self.r.row_t[r] * self.k
    }

    /// Distance at which row `r`'s ray reaches height `num` relative to the eye.
    #[inline(always)]
    pub(super) fn hit(&self, r: usize, num: f32) -> f32 {
        num * self.inv_k * self.r.row_inv_t[r]
    }

    #[inline(always)]
    pub(super) fn put(&mut self, r: usize, colour: [f32; 3], d: f32) {
        self.r
            .put(self.rgb, r, self.c, colour, d, self.f.scene.sky_horizon);
    }

    /// Ground pixel of `cell` for row `r` hitting the ground at distance `d`.
    #[inline(always)]
    pub(super) fn ground(&mut self, r: usize, cell: CellStyle, d: f32, foot_k: f32) {
        let f = self.f;
        let inv_res = f.inv_res;
        let (wx, wy) = (f.x + d * self.dir[0], f.y + d * self.dir[1]);
        let (cu, cv) = (wx * inv_res + 0.5, wy * inv_res + 0.5);
        let col = shade::ground_pixel(
            cell.class,
            cell.flags,
            cell.colour(),
            wx,
            wy,
            shade::fract(cu),
            shade::fract(cv),
            d,
            self.dir,
            d * d * foot_k,
            f.scene.salt,
        );
        self.put(r, col, d);
    }

    /// Ground length per row at distance d is `d² · foot_k` for ground `num` below the eye.
    #[inline(always)]
    pub(super) fn foot_k(&self, num: f32) -> f32 {
        self.r.row_dt * self.k / num.abs().max(0.1)
    }

    /// Rows whose rays meet a flat, object-free block's ground plane (`num` metres relative to
    /// the eye, negative) between `d_in` and `d_out`; `block` is its first cell.
    #[inline(always)]
    pub(super) fn paint_flat(&mut self, num: f32, d_in: f32, d_out: f32, block: [i32; 2]) {
        let scene = self.f.scene;
        let inv_res = self.f.inv_res;
        let b = BLOCK as i32;
        let hi = [
            (block[0] + b).min(scene.width as i32) - 1,
            (block[1] + b).min(scene.height as i32) - 1,
        ];
        let foot_k = self.foot_k(num);
        while self.cov.bottom > 0 {
            let r = self.cov.bottom - 1;
            if num < self.slope(r) * d_out {
                break;
            }
            if !self.cov.covered(r) {
                let d = self.hit(r, num).max_min(d_in, d_out);
                let (wx, wy) = (self.f.x + d * self.dir[0], self.f.y + d * self.dir[1]);
                let cx = imin(imax(shade::ifloor(wx * inv_res + 0.5), block[0]), hi[0]);
                let cy = imin(imax(shade::ifloor(wy * inv_res + 0.5), block[1]), hi[1]);
                let cell = scene.cells[scene.tile_index(cx as usize, cy as usize)];
                self.ground(r, cell, d, foot_k);
            }
            self.cov.bottom = r;
        }
        self.cov.settle();
    }

    // The four row loops (flat block, ground, object side, object top) share a shape but stay
    // written out: through one helper taking a closure, the closures were not inlined and the
    // default panorama cost ~10 % more instructions.

    /// Rows a ground cell covers (its surface `num` metres relative to the eye at its far edge
    /// `d_out`).
    #[inline(always)]
    pub(super) fn paint_ground(&mut self, cell: CellStyle, num: f32, d_in: f32, d_out: f32) {
        let foot_k = self.foot_k(num);
        while self.cov.bottom > 0 {
            let r = self.cov.bottom - 1;
            let s = self.slope(r);
            if num < s * d_out {
                break;
            }
            if !self.cov.covered(r) {
                let d = if s != 0.0 {
                    self.hit(r, num).max_min(d_in, d_out)
                } else {
                    d_out
                };
                self.ground(r, cell, d, foot_k);
            }
            self.cov.bottom = r;
        }
        self.cov.settle();
    }

    /// Rows the vertical side of an object standing on ground at `z_foot` covers, `d` away,
    /// `along` metres along the side, lit by `light`.
    #[inline(always)]
    pub(super) fn paint_side(
        &mut self,
        cell: CellStyle,
        height: u8,
        z_foot: f32,
        along: f32,
        light: f32,
        d: f32,
    ) {
        let f = self.f;
        let h = height as f32;
        let num = z_foot + h - f.eye;
        let base = cell.colour();
        let salt = f.scene.salt;
        let inv_h = 1.0 / h;
        while self.cov.bottom > 0 {
            let r = self.cov.bottom - 1;
            let s = self.slope(r);
            if num < s * d {
                break;
            }
            if !self.cov.covered(r) {
                let rel = (f.eye + s * d - z_foot).clamp(0.0, h);
                let col = shade::side_pixel(cell.class, base, h, inv_h, rel, along, light, salt);
                self.put(r, col, d);
            }
            self.cov.bottom = r;
        }
        self.cov.settle();
    }

    /// Rows an object standing on the ground covers: its side facing the camera (at the entry
    /// distance `d_in`), then its top if that is below the eye.
    #[inline(always)]
    pub(super) fn paint_object(
        &mut self,
        cell: CellStyle,
        height: u8,
        z_foot: f32,
        face: usize,
        d_in: f32,
        d_out: f32,
    ) {
        let f = self.f;
        let h = height as f32;
        let num = z_foot + h - f.eye;
        let base = cell.colour();
        let salt = f.scene.salt;
        if num >= self.next() * d_in {
            let along = if face < 2 {
                f.y + d_in * self.dir[1]
            } else {
                f.x + d_in * self.dir[0]
            };
            self.paint_side(cell, height, z_foot, along, f.scene.face_light[face], d_in);
        }
        if num < 0.0 {
            while self.cov.bottom > 0 {
                let r = self.cov.bottom - 1;
                let s = self.slope(r);
                if num < s * d_out {
                    break;
                }
                if !self.cov.covered(r) {
                    let d = if s < 0.0 {
                        self.hit(r, num).max_min(d_in, d_out)
                    } else {
                        d_out
                    };
                    let (wx, wy) = (f.x + d * self.dir[0], f.y + d * self.dir[1]);
                    let col = shade::top_pixel(cell.class, base, wx, wy, salt);
                    self.put(r, col, d);
                }
                self.cov.bottom = r;
            }
            self.cov.settle();
        }
    }

    /// Rows a crown slab covers: from `under` to `top` metres relative to the eye, between
    /// `d_in` and `d_out`: its side at `d_in`, its underside when above
    /// the eye, its top when below.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn paint_crown(
        &mut self,
        tint: u8,
        top: f32,
        under: f32,
        face: usize,
        d_in: f32,
        d_out: f32,
    ) {
        let f = self.f;
        let salt = f.scene.salt;
        // Slope interval the slab spans, and that of its side.
        let (inv_in, inv_out) = (1.0 / d_in, 1.0 / d_out);
        let side_lo = under * inv_in;
        let side_hi = top * inv_in;
        let lo = if under > 0.0 {
            under * inv_out
        } else {
            side_lo
        };
        let hi = if top > 0.0 { side_hi } else { top * inv_out };
        // Rows are evenly spaced in slope / k: row r's axis slope is row_t[0] − r · dt.
        let (t0, inv_dt) = (self.r.row_t[0], 1.0 / self.r.row_dt);
        let r_first = (-shade::ifloor(-(t0 - hi * self.inv_k) * inv_dt)).max(0) as usize;
        let r_last = shade::ifloor((t0 - lo * self.inv_k) * inv_dt);
        if r_last < 0 {
            return;
        }
        let r_last = (r_last as usize).min(self.cov.bottom - 1);
        if r_first > r_last {
            return;
        }
        // Free rows of [r_first, r_last], a 64-row word at a time.
        let (w_first, w_last) = (r_first >> 6, r_last >> 6);
        let free_in = |cov: &Coverage, w: usize| -> u64 {
            let lo = if w == w_first { r_first & 63 } else { 0 };
            let hi = if w == w_last { r_last & 63 } else { 63 };
            let range = (u64::MAX << lo) & (u64::MAX >> (63 - hi));
            if cov.floating {
                range & !cov.mask[w]
            } else {
                range
            }
        };
        if (w_first..w_last + 1).all(|w| free_in(&self.cov, w) == 0) {
            return;
        }
        let base = f.scene.crown_colour(tint);
        let h = top - under;
        let inv_h = 1.0 / h.max(0.5);
        let along = if face < 2 {
            f.y + d_in * self.dir[1]
        } else {
            f.x + d_in * self.dir[0]
        };
        let light = f.scene.face_light[face];
        for w in w_first..w_last + 1 {
            let mut free = free_in(&self.cov, w);
            while free != 0 {
                let r = (w << 6) + free.trailing_zeros() as usize;
                free &= free - 1;
                let s = self.slope(r);
                if s < lo || s > hi {
                    continue;
                }
                if s < side_lo {
                    let d = self.hit(r, under).max_min(d_in, d_out);
                    let (wx, wy) = (f.x + d * self.dir[0], f.y + d * self.dir[1]);
                    let col = shade::crown_under_pixel(base, wx, wy, salt);
                    self.put(r, col, d);
                } else if s > side_hi {
                    let d = self.hit(r, top).max_min(d_in, d_out);
                    let (wx, wy) = (f.x + d * self.dir[0], f.y + d * self.dir[1]);
                    let col = shade::top_pixel(shade::CANOPY, base, wx, wy, salt);
                    self.put(r, col, d);
                } else {
                    let rel = (s * d_in - under).clamp(0.0, h);
                    let col =
                        shade::side_pixel(shade::CANOPY, base, h, inv_h, rel, along, light, salt);
                    self.put(r, col, d_in);
                }
                self.cov.set(r);
            }
        }
        self.cov.settle();
    }

    /// Fills the rows no surface covered: flat land at `num` metres relative to the eye from
    /// `d_end` on, then sky.
    pub(super) fn finish(&mut self, d_end: f32, num: f32) {
        for r in 0..self.cov.bottom {
            if self.cov.covered(r) {
                continue;
            }
            let s = self.slope(r);
            if num < 0.0 && s < 0.0 {
                let d = self.hit(r, num).max(d_end);
                self.put(r, self.f.scene.distant_land, d);
            } else {
                let scene = self.f.scene;
                let sky = if self.k == 1.0 && scene.original_sky {
                    self.r.sky_rows[r]
                } else {
                    shade::sky_between(s, scene.sky_horizon, scene.sky_zenith).map(to_byte)
                };
                let i = 3 * (r * self.r.config.camera.width as usize + self.c);
                self.rgb[i..i + 3].copy_from_slice(&sky);
            }
        }
    }
}
