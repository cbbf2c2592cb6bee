//! The ray march of one image column: an exact 2-D DDA through the grid, skipping blocks that
//! cannot reach the lowest free row, painting flat blocks without stepping, and handing every
//! other cell to the [`Column`](super::column::Column) painter front to back.

use super::column::{Column, Coverage};
use super::scene::{BLOCK, BLOCK_SHIFT};
use super::{Frame, MAX_HEIGHT, Renderer, scene, shade};

impl Renderer {
    /// Marches column `c` along horizontal direction `dir` and fills it.
    ///
    /// Cells are visited in order by a 2-D DDA; a coarse [`BLOCK`]² block whose highest point
    /// cannot reach the lowest unfilled row anywhere inside it is skipped whole, and a flat
    /// block without objects is painted row by row without stepping.
    #[inline(always)]
    pub(super) fn column<const ELEV: bool>(
        &self,
        f: &Frame,
        c: usize,
        dir: [f32; 2],
        rgb: &mut [u8],
    ) {
        let scene = f.scene;
        let res = scene.resolution;
        let (sw, sh) = (scene.width as i32, scene.height as i32);
        let k = self.col_k[c];
        let (dx, dy) = (dir[0], dir[1]);
        let (step_x, delta_x) = axis_step(dx);
        let (step_y, delta_y) = axis_step(dy);
        let b = BLOCK as i32;
        let surface = |t: f32| {
            if ELEV {
                scene.surface(f.u + t * dx, f.v + t * dy)
            } else {
                0.0
            }
        };
        // Terrain where the ray leaves cell (ix, iy), stored at `i`, at distance t through an
        // x face (or a y face): linear along that edge, between two of the cell's corners.
        let (quads, base, step): (&[[u16; 4]], f32, f32) = match &scene.terrain {
            Some(t) if ELEV => (&t.quads, t.base, t.step),
            _ => (&[], 0.0, 0.0),
        };
        let (edge_x, edge_y) = ((step_x > 0) as usize, 2 * (step_y > 0) as usize);
        let edge_z = |i: usize, ix: i32, iy: i32, x_cross: bool, t: f32| -> f32 {
            if !ELEV {
                return 0.0;
            }
            let q = &quads[i];
            let (a, b, frac) = if x_cross {
                (q[edge_x], q[edge_x + 2], f.v + t * dy - iy as f32)
            } else {
                (q[edge_y], q[edge_y + 1], f.u + t * dx - ix as f32)
            };
            let (a, b) = (a as f32, b as f32);
            base + step * (a + (b - a) * fmin(fmax(frac, 0.0), 1.0))
        };
        let mut words = [0u64; MAX_HEIGHT / 64];
        let mut col = Column {
            r: self,
            f,
            c,
            dir,
            k,
            inv_k: self.col_inv_k[c],
            cov: Coverage {
                bottom: self.config.camera.height as usize,
                mask: &mut words[..(self.config.camera.height as usize).div_ceil(64)],
                floating: false,
            },
            rgb,
        };

        // The ray ends at its length or where it leaves the world.
        let t_world = axis_exit(step_x, delta_x, f.u, sw).min(axis_exit(step_y, delta_y, f.v, sh));
        let t_limit = f.t_limit.min(t_world);

        let mut ix = f.u as i32;
        let mut iy = f.v as i32;
        let mut t_max_x = next_boundary(ix, step_x, delta_x, f.u);
        let mut t_max_y = next_boundary(iy, step_y, delta_y, f.v);
        // Outward normal of the face the ray entered the current cell through (−x, +x, −y, +y).
        let mut face;
        // The camera's own cell: only its ground (whatever stands there is around the camera).
        let (mut t_in, mut z_in);
        {
            let x_cross = t_max_x < t_max_y;
            let t_out = fmin(if x_cross { t_max_x } else { t_max_y }, t_limit);
            let z_out = surface(t_out);
            let num = z_out - f.eye;
            if num >= col.next() * t_out * res {
                let cell = scene.cells[scene.tile_index(ix as usize, iy as usize)];
                col.paint_ground(cell, num, 0.0, t_out * res);
                if col.done() {
                    return;
                }
            }
            if t_out >= t_limit {
                col.finish(t_out * res, z_out - f.eye);
                return;
            }
            if x_cross {
                ix += step_x;
                t_max_x += delta_x;
                face = if step_x > 0 { 0 } else { 1 };
            } else {
                iy += step_y;
                t_max_y += delta_y;
                face = if step_y > 0 { 2 } else { 3 };
            }
            t_in = t_out;
            z_in = z_out;
        }
        // Coarse DDA over blocks; the fine one over cells runs only inside blocks that need it.
        let shift = BLOCK_SHIFT as i32;
        let (mut bx, mut by) = (ix >> shift, iy >> shift);
        let mut tb_x = block_exit(bx << shift, b, step_x, delta_x, f.u);
        let mut tb_y = block_exit(by << shift, b, step_y, delta_y, f.v);
        let (block_dx, block_dy) = (b as f32 * delta_x, b as f32 * delta_y);
        let mut fine = true;
        let block_cols = scene.block_cols as i32;
        let block_rows = scene.height.div_ceil(BLOCK) as i32;
        let (t_end, z_end) = 'march: loop {
            if t_in >= t_limit {
                break 'march (t_in, z_in);
            }
            let (bx0, by0) = (bx << shift, by << shift);
            let t_b = fmin(fmin(tb_x, tb_y), t_limit);
            let mut next = col.next();
            let bi = by as usize * scene.block_cols + bx as usize;
            let num = scene.block_top[bi] - f.eye;
            let reach = if num >= 0.0 { t_in } else { t_b };
            let visible = !self.accelerate || num >= next * reach * res;
            let flat = if self.accelerate {
                scene.block_flat[bi] - f.eye
            } else {
                f32::NAN
            };
            if visible && flat < 0.0 {
                // Flat open ground (a NaN height fails the test): where each row's ray meets
                // the plane gives its cell directly.
                col.paint_flat(flat, t_in * res, t_b * res, [bx0, by0]);
                if col.done() {
                    return;
                }
            }
            if !visible || flat < 0.0 {
                // Nothing (more) in the block can show: on to the next block.
                if t_b >= t_limit {
                    break 'march (t_limit, surface(t_limit));
                }
                if tb_x < tb_y {
                    bx += step_x;
                    tb_x += block_dx;
                    face = if step_x > 0 { 0 } else { 1 };
                } else {
                    by += step_y;
                    tb_y += block_dy;
                    face = if step_y > 0 { 2 } else { 3 };
                }
                t_in = t_b;
                z_in = surface(t_b);
                fine = false;
                if bx < 0 || by < 0 || bx >= block_cols || by >= block_rows {
                    break 'march (t_in, z_in);
                }
                continue 'march;
            }
            if !fine {
                // Enter the block's cells where the ray enters the block.
                let (pu, pv) = (f.u + t_in * dx, f.v + t_in * dy);
                ix = imin(imax(pu as i32, bx0), imin(bx0 + b, sw) - 1);
                iy = imin(imax(pv as i32, by0), imin(by0 + b, sh) - 1);
                t_max_x = fmax(next_boundary(ix, step_x, delta_x, f.u), t_in);
                t_max_y = fmax(next_boundary(iy, step_y, delta_y, f.v), t_in);
            }
            // Cell by cell through the block. Away from the world's edge a ray cannot leave
            // the world before it leaves the block (give or take a cell of rounding).
            let interior = bx0 >= b && by0 >= b && bx0 + 2 * b <= sw && by0 + 2 * b <= sh;
            loop {
                let i = scene.tile_index(ix as usize, iy as usize);
                let [height, crown] = scene.solids[i];
                let x_cross = t_max_x < t_max_y;
                let t_out = if x_cross { t_max_x } else { t_max_y };
                let z_out = edge_z(i, ix, iy, x_cross, t_out);
                let d_in = t_in * res;
                let d_out = t_out * res;
                if height == 0 {
                    let num = z_out - f.eye;
                    if num >= next * d_out {
                        col.paint_ground(scene.cells[i], num, d_in, d_out);
                        if col.done() {
                            return;
                        }
                        next = col.next();
                    }
                } else {
                    let top = z_in + height as f32 - f.eye;
                    let reach = if top >= 0.0 { d_in } else { d_out };
                    if crown == 0 {
                        if top >= next * reach {
                            col.paint_object(scene.cells[i], height, z_in, face, d_in, d_out);
                            if col.done() {
                                return;
                            }
                            next = col.next();
                        }
                    } else {
                        let cell = scene.cells[i];
                        if top >= next * reach {
                            let under = z_in + crown as f32 - f.eye;
                            col.paint_crown(scene.tints[i], top, under, face, d_in, d_out);
                            if col.done() {
                                return;
                            }
                            next = col.next();
                        }
                        // Ground under the crown, up to the trunk if the ray meets it.
                        let trunk = if cell.class == shade::TREE {
                            let radius = scene::trunk_radius(height as f32) / res;
                            trunk_hit(f, dir, ix, iy, radius)
                        } else {
                            None
                        };
                        let (d_ground, z_ground) = match trunk {
                            Some((t, _)) => {
                                let t = fmin(fmax(t, t_in), t_out);
                                (t * res, surface(t))
                            }
                            None => (d_out, z_out),
                        };
                        let num = z_ground - f.eye;
                        if num >= next * d_ground {
                            col.paint_ground(cell, num, d_in, d_ground);
                            if col.done() {
                                return;
                            }
                            next = col.next();
                        }
                        if let Some((_, normal)) = trunk
                            && top >= next * d_ground
                        {
                            let light = scene.ambient
                                + (normal[0] * scene.sun_side[0] + normal[1] * scene.sun_side[1])
                                    .max(0.0);
                            let along = (normal[1].atan2(normal[0]) + core::f32::consts::PI)
                                * scene::trunk_radius(height as f32);
                            col.paint_side(cell, height, z_in, along, light, d_ground);
                            if col.done() {
                                return;
                            }
                            next = col.next();
                        }
                    }
                }
                if x_cross {
                    ix += step_x;
                    t_max_x += delta_x;
                    face = if step_x > 0 { 0 } else { 1 };
                } else {
                    iy += step_y;
                    t_max_y += delta_y;
                    face = if step_y > 0 { 2 } else { 3 };
                }
                if !interior && (ix < 0 || ix >= sw || iy < 0 || iy >= sh) {
                    break 'march (t_out, z_out);
                }
                t_in = t_out;
                z_in = z_out;
                if t_out >= t_b {
                    // Left the block or reached the ray's end: on to the next block; keep the
                    // cell walk if it agrees with the block walk (it may not, by rounding).
                    if tb_x < tb_y {
                        bx += step_x;
                        tb_x += block_dx;
                    } else {
                        by += step_y;
                        tb_y += block_dy;
                    }
                    fine = ix >> shift == bx && iy >> shift == by;
                    if bx < 0 || by < 0 || bx >= block_cols || by >= block_rows {
                        break 'march (t_in, z_in);
                    }
                    continue 'march;
                }
            }
        };
        col.finish(t_end * res, z_end - f.eye);
    }
}

/// Where a ray from the frame's camera along `dir` meets the round trunk of radius `radius`
/// (cell units) centred in cell (ix, iy): ray distance (cell units) and the trunk's outward
/// unit normal there; None if it passes beside it.
#[inline(always)]
pub(super) fn trunk_hit(
    f: &Frame,
    dir: [f32; 2],
    ix: i32,
    iy: i32,
    radius: f32,
) -> Option<(f32, [f32; 2])> {
    let (ox, oy) = (ix as f32 + 0.5 - f.u, iy as f32 + 0.5 - f.v);
    let along = ox * dir[0] + oy * dir[1];
    let perp = ox * dir[1] - oy * dir[0];
    if perp.abs() > radius {
        return None;
    }
    let t = along - (radius * radius - perp * perp).sqrt();
    let inv = 1.0 / radius;
    Some((t, [(t * dir[0] - ox) * inv, (t * dir[1] - oy) * inv]))
}

/// Clamping of hit distances to a cell's span.
pub(super) trait MaxMin {
    fn max_min(self, lo: Self, hi: Self) -> Self;
}

impl MaxMin for f32 {
    #[inline(always)]
    fn max_min(self, lo: f32, hi: f32) -> f32 {
        fmin(fmax(self, lo), hi)
    }
}

/// Step direction and DDA increment (cell units) along one axis.
#[inline(always)]
pub(super) fn axis_step(d: f32) -> (i32, f32) {
    if d > 0.0 {
        (1, 1.0 / d)
    } else if d < 0.0 {
        (-1, -1.0 / d)
    } else {
        (0, f32::INFINITY)
    }
}

/// Ray distance (cell units) to the far boundary of cell `i` along an axis, for a ray
/// starting at `p` stepping `step` with DDA increment `delta`.
#[inline(always)]
pub(super) fn next_boundary(i: i32, step: i32, delta: f32, p: f32) -> f32 {
    match step {
        1 => ((i + 1) as f32 - p) * delta,
        -1 => (p - i as f32) * delta,
        _ => f32::INFINITY,
    }
}

/// Ray distance (cell units) to where a ray from `p` leaves [0, n) along an axis.
#[inline(always)]
pub(super) fn axis_exit(step: i32, delta: f32, p: f32, n: i32) -> f32 {
    match step {
        1 => (n as f32 - p) * delta,
        -1 => p * delta,
        _ => f32::INFINITY,
    }
}

/// `min` / `max` as one compare-and-select each (no NaN handling: never given NaN here).
/// One per type on purpose: a generic `PartialOrd` pair cost ~4 % more instructions per
/// panorama (measured with callgrind on the default panorama).
#[inline(always)]
pub(super) fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

#[inline(always)]
pub(super) fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

#[inline(always)]
pub(super) fn imin(a: i32, b: i32) -> i32 {
    if a < b { a } else { b }
}

#[inline(always)]
pub(super) fn imax(a: i32, b: i32) -> i32 {
    if a > b { a } else { b }
}

/// Ray distance to the far boundary of the block starting at cell `i0` (edge `b` cells), for a
/// ray starting at `p` stepping `step` with DDA increment `delta` = 1 / |direction|.
#[inline(always)]
pub(super) fn block_exit(i0: i32, b: i32, step: i32, delta: f32, p: f32) -> f32 {
    match step {
        1 => ((i0 + b) as f32 - p) * delta,
        -1 => (p - i0 as f32) * delta,
        _ => f32::INFINITY,
    }
}
