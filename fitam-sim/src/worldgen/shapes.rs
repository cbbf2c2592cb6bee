//! Rasterising shapes onto the grid (cell units, cell centres at integers): capsules,
//! 4-connected segments, rotated rectangles.

pub(super) type P = (f32, f32);

pub(super) fn polyline_length(p: &[P]) -> f32 {
    p.windows(2)
        .map(|w| ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt())
        .sum()
}

/// Calls `f(x, y)` for every in-grid cell whose centre lies within `r` of segment `a–b`.
pub(super) fn for_each_in_capsule(
    w: usize,
    h: usize,
    a: P,
    b: P,
    r: f32,
    mut f: impl FnMut(usize, usize),
) {
    let x0 = (a.0.min(b.0) - r).floor().max(0.0) as usize;
    let y0 = (a.1.min(b.1) - r).floor().max(0.0) as usize;
    let x1 = (a.0.max(b.0) + r).ceil().min((w - 1) as f32);
    let y1 = (a.1.max(b.1) + r).ceil().min((h - 1) as f32);
    if x1 < 0.0 || y1 < 0.0 {
        return;
    }
    let (x1, y1) = (x1 as usize, y1 as usize);
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let r2 = r * r;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (px, py) = (x as f32 - a.0, y as f32 - a.1);
            let t = if len2 > 0.0 {
                ((px * dx + py * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (ex, ey) = (px - t * dx, py - t * dy);
            if ex * ex + ey * ey <= r2 {
                f(x, y);
            }
        }
    }
}

/// Calls `f(x, y)` for the cells of a 4-connected traversal (Amanatides–Woo, ties stepping x
/// first) of segment `a–b`, clipped to the grid.
pub(super) fn for_each_on_segment(w: usize, h: usize, a: P, b: P, mut f: impl FnMut(usize, usize)) {
    let mut cx = (a.0 + 0.5).floor() as i64;
    let mut cy = (a.1 + 0.5).floor() as i64;
    let ex = (b.0 + 0.5).floor() as i64;
    let ey = (b.1 + 0.5).floor() as i64;
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let sx: i64 = if dx > 0.0 { 1 } else { -1 };
    let sy: i64 = if dy > 0.0 { 1 } else { -1 };
    let tdx = if dx != 0.0 {
        (1.0 / dx).abs()
    } else {
        f32::INFINITY
    };
    let tdy = if dy != 0.0 {
        (1.0 / dy).abs()
    } else {
        f32::INFINITY
    };
    let bx = if dx > 0.0 {
        cx as f32 + 0.5
    } else {
        cx as f32 - 0.5
    };
    let by = if dy > 0.0 {
        cy as f32 + 0.5
    } else {
        cy as f32 - 0.5
    };
    let mut tx = if dx != 0.0 {
        (bx - a.0) / dx
    } else {
        f32::INFINITY
    };
    let mut ty = if dy != 0.0 {
        (by - a.1) / dy
    } else {
        f32::INFINITY
    };
    let steps = (ex - cx).abs() + (ey - cy).abs();
    for _ in 0..=steps {
        if cx >= 0 && cy >= 0 && (cx as usize) < w && (cy as usize) < h {
            f(cx as usize, cy as usize);
        }
        if cx == ex && cy == ey {
            break;
        }
        if tx <= ty {
            cx += sx;
            tx += tdx;
        } else {
            cy += sy;
            ty += tdy;
        }
    }
}

/// Calls `f(x, y)` for every in-grid cell whose centre lies in the rectangle centred at `c`
/// with half-extents `hu` (along `dir`) and `hv` (across), in cells.
pub(super) fn for_each_in_rect(
    w: usize,
    h: usize,
    c: P,
    dir: f32,
    hu: f32,
    hv: f32,
    mut f: impl FnMut(usize, usize),
) {
    let (s, co) = dir.sin_cos();
    let ext_x = hu * co.abs() + hv * s.abs();
    let ext_y = hu * s.abs() + hv * co.abs();
    let x0 = (c.0 - ext_x).floor().max(0.0);
    let y0 = (c.1 - ext_y).floor().max(0.0);
    let x1 = (c.0 + ext_x).ceil().min((w - 1) as f32);
    let y1 = (c.1 + ext_y).ceil().min((h - 1) as f32);
    if x1 < x0 || y1 < y0 {
        return;
    }
    for y in y0 as usize..=y1 as usize {
        for x in x0 as usize..=x1 as usize {
            let (px, py) = (x as f32 - c.0, y as f32 - c.1);
            let u = px * co + py * s;
            let v = -px * s + py * co;
            if u.abs() <= hu && v.abs() <= hv {
                f(x, y);
            }
        }
    }
}

/// Whether a rectangle (as in [`for_each_in_rect`]) lies entirely inside the grid.
pub(super) fn rect_inside(w: usize, h: usize, c: P, dir: f32, hu: f32, hv: f32) -> bool {
    let (s, co) = dir.sin_cos();
    let ext_x = hu * co.abs() + hv * s.abs();
    let ext_y = hu * s.abs() + hv * co.abs();
    c.0 - ext_x >= 0.0
        && c.1 - ext_y >= 0.0
        && c.0 + ext_x <= (w - 1) as f32
        && c.1 + ext_y <= (h - 1) as f32
}
