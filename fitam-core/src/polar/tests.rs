//! Tests of the polar geometry, swaths, frame rows and slice layouts.

use core::f32::consts::TAU;

use heapless::Vec;

use super::geometry::ccw_from;
use super::sweep::{crossing_slack, sweep_end};
use super::*;
use crate::config::{CameraModel, PolarConfig};
use crate::geometry::CellIndex;

fn geometry() -> PolarGeometry {
    PolarGeometry::new(&PolarConfig::default(), 1.0).unwrap()
}

#[test]
fn default_ring_is_partitioned_exactly() {
    let g = geometry();
    let o = CellIndex::new(7, -3);
    let mut total = 0;
    let mut per_bin = [0usize; 3];
    for s in 0..32 {
        for (b, count) in per_bin.iter_mut().enumerate() {
            let n = g.swath(o, 0.3, s, b).unwrap().cell_count();
            *count += n;
            total += n;
        }
    }
    // Annulus cell counts: every cell with 625 ≤ dx²+dy² < 10000 exactly once.
    let mut expected = 0;
    for dy in -100i32..=100 {
        for dx in -100i32..=100 {
            let q = dx * dx + dy * dy;
            if (625..10000).contains(&q) {
                expected += 1;
            }
        }
    }
    assert_eq!(total, expected);
    // ≈ 196 / 319 / 443 cells per wedge in the reference (which double-counts boundaries).
    assert!(
        per_bin[0] / 32 > 170 && per_bin[0] / 32 < 200,
        "{per_bin:?}"
    );
    assert!(
        per_bin[2] / 32 > 410 && per_bin[2] / 32 < 450,
        "{per_bin:?}"
    );
}

#[test]
fn cells_of_a_swath_match_its_predicate_and_lie_in_the_right_direction() {
    let g = geometry();
    let o = CellIndex::new(0, 0);
    // Left yaw π/2 + Δθ/2: slice 0 is centred on +y.
    let sw = g
        .swath(
            o,
            core::f32::consts::FRAC_PI_2 + g.slice_width() / 2.0,
            0,
            1,
        )
        .unwrap();
    assert!(sw.contains(CellIndex::new(0, 60)));
    assert!(!sw.contains(CellIndex::new(0, -60)));
    assert!(!sw.contains(CellIndex::new(0, 49)));
    assert!(sw.contains(CellIndex::new(0, 50)));
    assert!(!sw.contains(CellIndex::new(0, 75)));
    for c in sw.cells() {
        assert!(sw.contains(c));
        assert!(c.y > 45);
    }
}

/// A frame's rows yield, for every (slice, bin), exactly the runs of that bin's swath in
/// order; disjoint rows are sorted and non-overlapping, and the other rows come in slice
/// order. Covers panoramas that close the circle, panoramas whose last slice overlaps the
/// first (K·Δθ > 2π), forward cameras, rows past the extent table and tiny run buffers.
#[test]
fn frame_rows_equal_per_swath_runs() {
    extern crate std;
    use std::vec::Vec as StdVec;
    let edge_sets: [&[f32]; 5] = [
        &[25.0, 50.0, 75.0, 100.0],
        &[0.0, 2.5, 7.0, 13.3],
        &[1.0, 1.5, 30.0],
        &[3.0, 9.0, 17.0, 30.0],
        // Too large for the geometry's extent table.
        &[10.0, 40.0, 80.0, 400.0],
    ];
    let cameras = [
        (CameraModel::Panorama, 1.0),
        (CameraModel::Panorama, 0.93),
        (CameraModel::Panorama, 1.07),
        (CameraModel::Forward { fov: 1.5 }, 1.0),
    ];
    let mut seed = 0x9e37_79b9_u32;
    let (mut checked, mut overlapping, mut ordered, mut swept) = (0, 0, 0, 0);
    for (e, edges) in edge_sets.iter().enumerate() {
        for slices in [1usize, 3, 4, 5, 7, 8, 13, 32, 41] {
            for (camera, factor) in cameras {
                let mut cfg = PolarConfig::default();
                cfg.range_edges = Vec::from_slice(edges).unwrap();
                cfg.camera = camera;
                cfg.slice_width = camera.fov() / slices as f32 * factor;
                if cfg.validate(1.0).is_err() {
                    continue;
                }
                let g = PolarGeometry::new(&cfg, 1.0).unwrap();
                assert_eq!(g.extent_rows == 0, e == 4);
                let (k, b) = (g.slice_count(), g.bin_count());
                let rounds = if e == 4 { 1 } else { 4 };
                for _ in 0..rounds {
                    seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    let yaw = (seed >> 8) as f32 / (1u32 << 24) as f32 * 40.0 - 20.0;
                    let o = CellIndex::new((seed % 7) as i32 - 3, (seed % 5) as i32 - 2);
                    let Some(mut rows) = g.frame_rows(o, yaw).unwrap() else {
                        // Slices wider than π.
                        assert!(cfg.slice_width > core::f32::consts::PI);
                        continue;
                    };
                    // The sweep takes every disjoint frame of slices up to 1.5 rad.
                    let disjoint = g.closes_circle || k as f32 * cfg.slice_width <= TAU - 0.01;
                    assert_eq!(
                        rows.sweeps.is_some(),
                        disjoint && cfg.slice_width <= 1.5,
                        "K {slices} Δθ {}",
                        cfg.slice_width
                    );
                    swept += rows.sweeps.is_some() as usize;
                    let mut expected: StdVec<_> = (0..k * b)
                        .map(|i| g.swath(o, yaw, i / b, i % b).unwrap().runs())
                        .collect();
                    let mut last_y = i32::MIN;
                    let mut last_slice = 0;
                    while let Some(row) = rows.next_row() {
                        assert!(!row.runs.is_empty() && row.y >= last_y);
                        if row.disjoint {
                            assert!(row.y > last_y);
                            assert!(row.runs.windows(2).all(|w| w[0].x_end <= w[1].x_start));
                            ordered += 1;
                        } else {
                            // Parts of one row continue in slice order.
                            if row.y > last_y {
                                last_slice = 0;
                            }
                            assert!(row.runs.windows(2).all(|w| w[0].slice <= w[1].slice));
                            assert!(row.runs[0].slice >= last_slice);
                            last_slice = row.runs[row.runs.len() - 1].slice;
                            overlapping += 1;
                        }
                        last_y = row.y;
                        for r in row.runs {
                            assert!(r.x_start < r.x_end);
                            let want = expected[r.slice as usize * b + r.bin as usize]
                                .next()
                                .unwrap();
                            assert_eq!(
                                (want.y, want.x_start, want.x_end),
                                (row.y, r.x_start, r.x_end),
                                "edges {edges:?} K {slices} yaw {yaw} run {r:?}"
                            );
                            checked += 1;
                        }
                    }
                    for runs in &mut expected {
                        assert_eq!(runs.next(), None, "edges {edges:?} K {slices} yaw {yaw}");
                    }
                }
            }
        }
    }
    assert!(
        checked > 50_000 && ordered > 1000 && overlapping > 100 && swept > 100,
        "{checked} {ordered} {overlapping} {swept}"
    );
}

/// Where the crossing estimate is clear of an integer by the slack, the exact walk ends at
/// the first dx east of it, for rays at every bearing (nearly along the rows included) and
/// rows on both sides; and nearly every crossing is that clear.
#[test]
fn crossings_clear_of_the_slack_need_no_walk() {
    let reach = 103.0;
    let mut seed = 0x51ed_2701_u32;
    let mut rnd = || {
        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (seed >> 8) as f32 / (1u32 << 24) as f32
    };
    let (mut clear, mut tested) = (0, 0);
    for i in 0..200_000 {
        // Every fourth ray within a hundredth of a radian of the rows.
        let a = if i % 4 == 0 {
            (rnd() - 0.5) * 0.02
                + if rnd() < 0.5 {
                    0.0
                } else {
                    core::f32::consts::PI
                }
        } else {
            rnd() * TAU
        };
        let (sn, cs) = libm::sincosf(a);
        let u = [cs, sn];
        if u[1] == 0.0 {
            continue;
        }
        let dy = 1 + (rnd() * 100.0) as i32;
        let dy = if u[1] > 0.0 { dy } else { -dy };
        let t = u[0] / u[1] * dy as f32;
        if t.abs() > reach - 1.0 {
            continue;
        }
        tested += 1;
        let floor = libm::floorf(t) as i32;
        let frac = t - floor as f32;
        let slack = crossing_slack(u, reach);
        if frac > slack && frac < 1.0 - slack {
            clear += 1;
            // North the half-plane lies west of the end, south east of it.
            let inside = |dx: i32| ccw_from(u, dx as f32, dy as f32);
            let west_side = |dx: i32| inside(dx) == (dy > 0);
            assert!(
                west_side(floor) && !west_side(floor + 1),
                "u {u:?} dy {dy} t {t}"
            );
            assert_eq!(
                sweep_end(u, t, dy, dy > 0),
                floor + 1,
                "u {u:?} dy {dy} t {t}"
            );
        }
    }
    assert!(
        tested > 50_000 && clear as f32 > 0.99 * tested as f32,
        "{clear} of {tested}"
    );
}

#[test]
fn bad_indices_and_yaw_are_errors() {
    let g = geometry();
    let o = CellIndex::new(0, 0);
    assert_eq!(
        g.swath(o, 0.0, 32, 0),
        Err(SwathError::SliceOutOfRange {
            slice: 32,
            slice_count: 32
        })
    );
    assert_eq!(
        g.swath(o, 0.0, 0, 3),
        Err(SwathError::BinOutOfRange {
            bin: 3,
            bin_count: 3
        })
    );
    assert_eq!(g.swath(o, f32::NAN, 0, 0), Err(SwathError::YawNotFinite));
}

#[test]
fn panorama_columns_partition_into_equal_slices() {
    let l = SliceLayout::new(&PolarConfig::default(), 4608).unwrap();
    let mut next = 0;
    for i in 0..32 {
        let r = l.slice_columns(i).unwrap();
        assert_eq!(r.start, next);
        assert_eq!(r.len(), 144);
        next = r.end;
    }
    assert_eq!(next, 4608);
    assert_eq!(l.column_slice(4608), None);
    assert_eq!(l.column_slice(145), Some(1));
}

#[test]
fn whole_panorama_slices_start_where_the_layout_puts_them() {
    // The dataset's and the runtime's slice starts are the layout's slices.
    for width in [256u32, 512, 1024, 1536, 2048, 4608] {
        let l = SliceLayout::new(&PolarConfig::default(), width).unwrap();
        let px = SliceLayout::whole_panorama_columns(TAU / 32.0, width).unwrap();
        assert_eq!(px, width / 32);
        let starts: Vec<u32, 32> = SliceLayout::whole_slice_starts(width, px).collect();
        assert_eq!(starts.len(), 32);
        for (i, &s) in starts.iter().enumerate() {
            assert_eq!(
                l.slice_columns(i).unwrap(),
                s..s + px,
                "width {width}, slice {i}"
            );
        }
    }
    assert_eq!(
        SliceLayout::whole_panorama_columns(TAU / 32.0, 1000),
        Err(31.25)
    );
    assert!(SliceLayout::whole_panorama_columns(TAU / 32.0, 16).is_err());
}

#[test]
fn a_panorama_columns_left_edge_is_its_share_of_the_circle() {
    // Bit for bit the dataset's former `col · 2π / W`.
    for width in 256u32..=2048 {
        let l = SliceLayout::new(&PolarConfig::default(), width).unwrap();
        for c in 0..=width {
            assert_eq!(l.edge_offset(c), c as f32 * TAU / width as f32);
        }
    }
}

#[test]
fn forward_camera_columns_cover_the_image_monotonically() {
    let mut cfg = PolarConfig::default();
    cfg.slice_width = core::f32::consts::PI / 20.0;
    cfg.camera = CameraModel::Forward { fov: 1.5 };
    let l = SliceLayout::new(&cfg, 1440).unwrap();
    assert_eq!(l.slice_count(), 10);
    let mut next = 0;
    for i in 0..l.slice_count() {
        let r = l.slice_columns(i).unwrap();
        assert_eq!(r.start, next);
        for c in r.clone() {
            assert_eq!(l.column_slice(c), Some(i));
        }
        next = r.end;
    }
    assert_eq!(next, 1440);
    // Pinhole: a radian spans more pixels near the image edge (x = f·tan θ).
    let centre = l.slice_columns(4).unwrap().len();
    let edge = l.slice_columns(0).unwrap().len();
    assert!(edge > centre, "{edge} {centre}");
    assert!((l.left_yaw(0.0) - 0.75).abs() < 1e-6);
}
