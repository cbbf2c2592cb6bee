//! Colours, procedural texture and the per-pixel shading of ground, object sides and tops.
//!
//! Everything is a pure function of world position, class and a per-scene salt: deterministic
//! hash noise, no state. Colours are display RGB in [0, 1].

use core::f32::consts::FRAC_1_SQRT_2;

use crate::world::LandCover;

/// Shading class of tree-crown slabs (after the land-cover ids 0..=12).
pub(crate) const CANOPY: u8 = 13;

pub(crate) const ROAD: u8 = LandCover::Road as u8;
pub(crate) const FIELD: u8 = LandCover::Field as u8;
pub(crate) const GRASS: u8 = LandCover::Grass as u8;
pub(crate) const YOUNG_FOREST: u8 = LandCover::YoungForest as u8;
pub(crate) const FOREST: u8 = LandCover::Forest as u8;
pub(crate) const MARSH: u8 = LandCover::Marsh as u8;
pub(crate) const BEACH: u8 = LandCover::Beach as u8;
pub(crate) const WATER: u8 = LandCover::Water as u8;
pub(crate) const BUILDING: u8 = LandCover::Building as u8;
pub(crate) const TREE: u8 = LandCover::Tree as u8;
pub(crate) const ROCK: u8 = LandCover::Rock as u8;
pub(crate) const BUSH: u8 = LandCover::Bush as u8;
pub(crate) const FALLEN_TREE: u8 = LandCover::FallenTree as u8;

/// Road-cell flags: a non-road 4-neighbour lies to the west / east / south / north.
pub(crate) const EDGE_W: u8 = 1;
pub(crate) const EDGE_E: u8 = 2;
pub(crate) const EDGE_S: u8 = 4;
pub(crate) const EDGE_N: u8 = 8;
/// Road-cell flag: the cell is on the road's centre line.
pub(crate) const CENTRE: u8 = 16;
/// Field-cell flags: crop-row direction (0..4, multiples of 45°) in bits 5..7.
pub(crate) const ROW_DIR_SHIFT: u8 = 5;

/// Horizon sky colour: also the colour distance haze blends towards.
pub(crate) const SKY_HORIZON: [f32; 3] = [0.78, 0.86, 0.92];
/// Sky colour high above the horizon (the reference's sky is (0.529, 0.808, 0.922)).
pub(crate) const SKY_ZENITH: [f32; 3] = [0.45, 0.68, 0.90];
/// Land beyond the last ray sample or outside the world, before haze.
pub(crate) const DISTANT_LAND: [f32; 3] = [0.40, 0.47, 0.30];

const WINDOW: [f32; 3] = [0.16, 0.20, 0.27];
const ROAD_MARK: [f32; 3] = [0.86, 0.86, 0.80];
const ROAD_CENTRE: [f32; 3] = [0.88, 0.78, 0.35];
const TRUNK: [f32; 3] = [0.25, 0.19, 0.13];

/// 32-bit integer hash of a lattice point (xorshift-multiply finaliser).
#[inline(always)]
pub(crate) fn hash2(x: i32, y: i32, salt: u32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ salt.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    h
}

/// A hash as a number in [0, 1).
#[inline(always)]
pub(crate) fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Smooth value noise in [0, 1] on the integer lattice.
pub(crate) fn value_noise(x: f32, y: f32, salt: u32) -> f32 {
    let (ix, iy) = (ifloor(x), ifloor(y));
    let (fx, fy) = (x - ix as f32, y - iy as f32);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let a = unit(hash2(ix, iy, salt));
    let b = unit(hash2(ix + 1, iy, salt));
    let c = unit(hash2(ix, iy + 1, salt));
    let d = unit(hash2(ix + 1, iy + 1, salt));
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Two octaves of value noise at feature size `scale` metres, in [0, 1].
pub(crate) fn fbm(x: f32, y: f32, scale: f32, salt: u32) -> f32 {
    let (x, y) = (x / scale, y / scale);
    0.65 * value_noise(x, y, salt) + 0.35 * value_noise(2.03 * x + 17.1, 2.03 * y - 9.7, !salt)
}

#[inline(always)]
pub(crate) fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    [c[0] * k, c[1] * k, c[2] * k]
}

#[inline(always)]
pub(crate) fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

/// Sky colour at slope `s` (tangent of the elevation angle) above the horizon.
#[inline(always)]
pub(crate) fn sky(s: f32) -> [f32; 3] {
    sky_between(s, SKY_HORIZON, SKY_ZENITH)
}

/// Sky colour at slope `s` above the horizon between the given horizon and zenith colours.
#[inline(always)]
pub(crate) fn sky_between(s: f32, horizon: [f32; 3], zenith: [f32; 3]) -> [f32; 3] {
    let t = (s * 4.0).clamp(0.0, 1.0);
    mix(horizon, zenith, t * (2.0 - t))
}

/// `floor(v)` as an integer for texture lattices, in three instructions: adding 1.5 · 2²³
/// rounds `v − ½` to an integer held in the low mantissa bits (no libm call — the baseline
/// x86-64 target has no SSE4.1 `roundss` — and no saturating cast). Exact for |v| < 2²²
/// except that an exact integer may round down by one (a lattice-boundary shift of measure
/// zero); garbage, never UB, beyond.
#[inline(always)]
pub(crate) fn ifloor(v: f32) -> i32 {
    ((v - 0.5) + 12_582_912.0).to_bits() as i32 - 0x4B40_0000
}

/// Fractional part in [0, 1).
#[inline(always)]
pub(crate) fn fract(v: f32) -> f32 {
    v - ifloor(v) as f32
}

/// The colour a cell of class `class` is given at world position (x, y) metres before
/// lighting: base colour with low-frequency variation (patches, parcels, mottling).
pub(crate) fn cell_colour(class: u8, x: f32, y: f32, salt: u32) -> [f32; 3] {
    let n_small = fbm(x, y, 3.0, salt ^ 0x1111);
    let n_mid = fbm(x, y, 9.0, salt ^ 0x2222);
    let n_large = fbm(x, y, 40.0, salt ^ 0x3333);
    match class {
        ROAD => scale([0.36, 0.36, 0.38], 0.9 + 0.2 * n_mid),
        FIELD => {
            // Parcels of 60 m: wheat, green crop, ploughed soil, hay.
            let parcel = hash2(ifloor(x / 60.0), ifloor(y / 60.0), salt);
            let base = match parcel % 4 {
                0 => [0.80, 0.70, 0.38],
                1 => [0.58, 0.68, 0.30],
                2 => [0.52, 0.40, 0.27],
                _ => [0.74, 0.67, 0.44],
            };
            scale(base, 0.9 + 0.2 * n_mid)
        }
        GRASS => scale(
            mix([0.30, 0.50, 0.18], [0.44, 0.56, 0.22], n_large),
            0.88 + 0.24 * n_mid,
        ),
        YOUNG_FOREST => {
            // Clumpy shrubs: bright and dark green patches of a few metres.
            let clump = (n_small - 0.5) * 2.2;
            scale([0.24, 0.42, 0.14], (1.0 + 0.45 * clump).max(0.45))
        }
        FOREST => scale(
            mix([0.24, 0.28, 0.14], [0.30, 0.24, 0.15], n_mid),
            0.7 + 0.6 * n_small,
        ),
        MARSH => {
            if n_small > 0.58 {
                scale([0.24, 0.31, 0.33], 0.9 + 0.2 * n_mid)
            } else {
                scale([0.42, 0.45, 0.26], 0.8 + 0.4 * n_mid)
            }
        }
        BEACH => scale([0.86, 0.79, 0.60], 0.92 + 0.16 * n_mid),
        WATER => scale([0.18, 0.36, 0.52], 0.9 + 0.2 * n_large),
        BUILDING => [0.7, 0.66, 0.6], // replaced per building
        TREE | CANOPY => {
            let tint = mix([0.14, 0.31, 0.11], [0.30, 0.38, 0.13], n_large * n_large);
            scale(tint, 0.8 + 0.4 * n_small)
        }
        ROCK => scale([0.52, 0.51, 0.49], 0.8 + 0.4 * n_small),
        BUSH => scale([0.22, 0.40, 0.16], 0.8 + 0.4 * n_small),
        FALLEN_TREE => scale([0.42, 0.32, 0.22], 0.85 + 0.3 * n_small),
        _ => [0.5, 0.5, 0.5],
    }
}

/// Wall colour of a building with the given hash.
pub(crate) fn wall_colour(h: u32) -> [f32; 3] {
    let base = match h % 5 {
        0 => [0.78, 0.72, 0.62],
        1 => [0.62, 0.62, 0.63],
        2 => [0.63, 0.36, 0.28],
        3 => [0.86, 0.85, 0.82],
        _ => [0.70, 0.60, 0.45],
    };
    scale(base, 0.9 + 0.2 * unit(h.rotate_left(7)))
}

/// Ground pixel at world point (x, y) metres, `d` metres away along horizontal direction
/// `dir`; `(fx, fy)` is the point's position inside its cell in [0, 1)², `foot` the length of
/// ground along the ray one image row covers there (texture finer than that is faded out
/// rather than aliased).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn ground_pixel(
    class: u8,
    flags: u8,
    base: [f32; 3],
    x: f32,
    y: f32,
    fx: f32,
    fy: f32,
    d: f32,
    dir: [f32; 2],
    foot: f32,
    salt: u32,
) -> [f32; 3] {
    // Fine grain on a 0.25 m lattice, fading with distance as a lens would blur it.
    let grain = unit(hash2(ifloor(x * 4.0), ifloor(y * 4.0), salt)) - 0.5;
    let fade = (1.0 - d * (1.0 / 150.0)).max(0.25);
    match class {
        ROAD => {
            let edge = (flags & EDGE_E != 0 && (0.55..0.8).contains(&fx))
                || (flags & EDGE_W != 0 && fx > 0.2 && fx <= 0.45)
                || (flags & EDGE_N != 0 && (0.55..0.8).contains(&fy))
                || (flags & EDGE_S != 0 && fy > 0.2 && fy <= 0.45);
            if edge {
                return scale(ROAD_MARK, 1.0 + 0.1 * grain);
            }
            if flags & CENTRE != 0
                && (0.3..0.7).contains(&fx)
                && (0.3..0.7).contains(&fy)
                && fract((x + y) * (1.0 / 6.0)) < 0.5
            {
                return scale(ROAD_CENTRE, 1.0 + 0.1 * grain);
            }
            scale(base, 1.0 + 0.25 * grain * fade)
        }
        FIELD => {
            let (a, b) = match (flags >> ROW_DIR_SHIFT) & 3 {
                0 => (1.0, 0.0),
                1 => (FRAC_1_SQRT_2, FRAC_1_SQRT_2),
                2 => (0.0, 1.0),
                _ => (-FRAC_1_SQRT_2, FRAC_1_SQRT_2),
            };
            let stripe = if fract((a * x + b * y) * (1.0 / 0.9)) < 0.45 {
                -1.0
            } else {
                1.0
            };
            // Rows 0.9 m apart alias once a pixel spans half a period across them.
            let across = (a * dir[0] + b * dir[1]).abs() * foot + 0.004 * d;
            let contrast = (1.0 - across * (1.0 / 0.45)).max(0.0);
            scale(base, 1.0 + 0.14 * stripe * contrast + 0.2 * grain * fade)
        }
        WATER => {
            // Ripples stretched across the view, and more sky reflected at grazing angles.
            let ripple = unit(hash2(ifloor(x * 1.5), ifloor(y * 6.0), salt)) - 0.5;
            let c = scale(base, 1.0 + 0.25 * ripple * fade);
            mix(c, SKY_HORIZON, (0.2 + d * (1.0 / 250.0)).min(0.75))
        }
        YOUNG_FOREST | FOREST | MARSH => scale(base, 1.0 + 0.5 * grain * fade),
        _ => scale(base, 1.0 + 0.3 * grain * fade),
    }
}

/// Pixel on the vertical side of an object `height` metres tall (`inv_height` = 1 / height),
/// `rel_z` ∈ [0, height] metres above its foot, at `along` metres along the face; `light` is
/// the face's lighting factor.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn side_pixel(
    class: u8,
    base: [f32; 3],
    height: f32,
    inv_height: f32,
    rel_z: f32,
    along: f32,
    light: f32,
    salt: u32,
) -> [f32; 3] {
    match class {
        BUILDING => {
            let storey = rel_z * (1.0 / 3.0);
            let bay = along * (1.0 / 2.5);
            let (sf, bf) = (fract(storey), fract(bay));
            let c = if rel_z > height - 0.4 {
                scale(base, 0.75)
            } else if rel_z < height - 0.8
                && (0.35..0.75).contains(&sf)
                && (0.25..0.75).contains(&bf)
            {
                let glint = unit(hash2(ifloor(bay), ifloor(storey), salt));
                mix(WINDOW, SKY_HORIZON, 0.1 + 0.25 * glint)
            } else {
                base
            };
            scale(c, light)
        }
        TREE | CANOPY | BUSH => {
            // Foliage clumps of ~0.7 m, darker towards the bottom, soft lighting; a tree's
            // trunk shows below its crown.
            let clump = unit(hash2(
                ifloor(along * 1.4),
                ifloor(rel_z * 1.4),
                salt ^ 0x7ee,
            ));
            let soft = 0.5 + 0.5 * light;
            if class == TREE && rel_z < super::scene::crown_base(height) {
                let bark = unit(hash2(
                    ifloor(along * 6.0),
                    ifloor(rel_z * 2.0),
                    salt ^ 0xba4c,
                ));
                scale(TRUNK, soft * (0.8 + 0.4 * bark))
            } else {
                // rel_z ≤ height, so the depth factor stays in [0.55, 1].
                let depth = 0.55 + 0.45 * rel_z * inv_height;
                scale(base, depth * (0.7 + 0.6 * clump) * soft)
            }
        }
        FALLEN_TREE => {
            let bark = if fract(rel_z * 3.0) < 0.5 { 0.85 } else { 1.05 };
            scale(base, bark * light)
        }
        _ => {
            let grain = unit(hash2(
                ifloor(along * 3.0),
                ifloor(rel_z * 3.0),
                salt ^ 0x5ca1,
            ));
            scale(base, light * (0.8 + 0.4 * grain))
        }
    }
}

/// Pixel on the underside of a crown at world point (x, y): shadowed foliage.
#[inline(always)]
pub(crate) fn crown_under_pixel(base: [f32; 3], x: f32, y: f32, salt: u32) -> [f32; 3] {
    let clump = unit(hash2(ifloor(x * 1.4), ifloor(y * 1.4), salt ^ 0x0dd));
    scale(base, 0.35 + 0.25 * clump)
}

/// Pixel on the flat top of an object (seen only when it is below the camera).
#[inline(always)]
pub(crate) fn top_pixel(class: u8, base: [f32; 3], x: f32, y: f32, salt: u32) -> [f32; 3] {
    let grain = unit(hash2(ifloor(x * 3.0), ifloor(y * 3.0), salt ^ 0x70b));
    match class {
        BUILDING => scale([0.36, 0.27, 0.24], 0.9 + 0.2 * grain),
        TREE | CANOPY | BUSH => scale(base, 0.9 + 0.5 * grain),
        _ => scale(base, 1.05 + 0.3 * grain),
    }
}
