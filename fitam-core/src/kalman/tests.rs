//! Tests of the Kalman grid: the filter, the frame paths against per-swath updates, the SIMD
//! kernels against the scalar loop, the window.

use core::mem::MaybeUninit;

use super::update::{Kernel, kalman_update, kalman_update_zr_with};
use super::*;
use crate::config::{FusionConfig, PolarConfig};
use crate::polar::PolarGeometry;

type Small = KalmanGrid<64, 48>;

fn grid() -> Small {
    Small::new(FusionConfig::default(), CellIndex::new(-32, -24)).unwrap()
}

/// One range bin from `inner` to `outer` metres, default slices, 1 m cells.
fn ring(inner: f32, outer: f32) -> PolarGeometry {
    let polar = PolarConfig {
        range_edges: heapless::Vec::from_slice(&[inner, outer]).unwrap(),
        ..PolarConfig::default()
    };
    PolarGeometry::new(&polar, 1.0).unwrap()
}

fn m(cost: f32, variance: f32) -> Measurement {
    Measurement {
        cost,
        variance,
        class: 0,
    }
}

#[test]
fn kalman_formula_and_process_noise() {
    let mut g = grid();
    let geo = ring(5.0, 20.0);
    let sw = geo.swath(CellIndex::new(0, 0), 0.0, 3, 0).unwrap();
    let cell = sw.cells().next().unwrap();
    g.process_noise_step();
    g.process_noise_step();
    let p0 = 0.4 + 2.0 * 0.001;
    assert!((g.estimate(cell).unwrap().variance - p0).abs() < 1e-6);
    let up = g.observe_swath(&sw, m(0.2, 0.141)).unwrap();
    assert_eq!(up.updated, sw.cell_count());
    let k = p0 / (p0 + 0.141);
    let e = g.estimate(cell).unwrap();
    assert!((e.mean - (1.0 + k * (0.2 - 1.0))).abs() < 1e-6);
    assert!((e.variance - p0 * 0.141 / (p0 + 0.141)).abs() < 1e-6);
    assert_eq!(g.planning_cost(cell), Some(e.mean));
    // A cell far from the swath keeps the prior and is hidden (0.402 > σ²_th).
    assert_eq!(g.planning_cost(CellIndex::new(-30, -20)), Some(1.0));
}

#[test]
fn local_observations_freeze_cells() {
    let mut g = grid();
    let c = CellIndex::new(3, 4);
    assert_eq!(g.observe_local(c, f32::INFINITY), Ok(true));
    let geo = ring(1.0, 10.0);
    let mut frame = [m(0.2, 0.01); 32];
    frame[0].cost = 0.3;
    let up = g
        .fuse_frame(&geo, CellIndex::new(0, 0), 0.0, &frame)
        .unwrap();
    assert_eq!(up.frozen, 1);
    g.process_noise_step();
    let e = g.estimate(c).unwrap();
    assert_eq!((e.mean, e.variance, e.local), (f32::INFINITY, 0.0, true));
    assert_eq!(g.planning_cost(c), Some(f32::INFINITY));
    assert_eq!(g.observe_local(CellIndex::new(100, 0), 1.0), Ok(false));
    assert!(g.observe_local(c, f32::NAN).is_err());
    assert!(g.observe_local(c, -1.0).is_err());
}

/// The frame-row path of `fuse_frame` equals fusing each (slice, bin) swath on its own, bit
/// for bit and in its report, with frozen (+inf) cells, window clipping and wrap-around.
#[test]
fn fuse_frame_equals_per_swath_updates() {
    let mut cfg = PolarConfig::default();
    cfg.range_edges = heapless::Vec::from_slice(&[0.0, 3.0, 9.5, 17.0, 40.0]).unwrap();
    // The last two panoramas' last slice overlaps the first (K·Δθ > 2π): those rows go
    // run by run in slice order.
    // Forward cameras leave a gap without slices, on one side of the rows or (the widest,
    // whose slices span more than π) between slices on both ends of the same row.
    let pano = crate::config::CameraModel::Panorama;
    let forward = |fov| crate::config::CameraModel::Forward { fov };
    for (camera, slices, widen) in [
        (pano, 5usize, 1.0),
        (pano, 8, 1.0),
        (pano, 13, 1.0),
        (pano, 7, 0.93),
        (pano, 6, 1.07),
        (forward(2.0), 3, 1.0),
        // K = 3 slices of 1.45 rad: 4.35 rad in all.
        (forward(3.0), 2, 0.9667),
    ]
    .into_iter()
    .enumerate()
    // Miri (slow; see miri.sh) takes a sweeping panorama, an overlapping one and a forward
    // camera, from one pose, for one step.
    .filter_map(|(i, c)| (!cfg!(miri) || [1, 4, 5].contains(&i)).then_some(c))
    {
        cfg.camera = camera;
        cfg.slice_width = camera.fov() / slices as f32 * widen;
        let geo = PolarGeometry::new(&cfg, 1.0).unwrap();
        let k = geo.slice_count() * geo.bin_count();
        let mut seen = FarFieldUpdate::default();
        let mut seed = 0x1234_5678_u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        for (robot, yaw) in [
            (CellIndex::new(0, 0), 0.3),
            (CellIndex::new(-30, 20), 2.0),
            (CellIndex::new(25, -22), -1.1),
        ]
        .into_iter()
        .take(if cfg!(miri) { 1 } else { 3 })
        {
            let mut a = grid();
            // Frozen cells, some impassable, and a window that wraps.
            a.move_window(CellIndex::new(-45, -30));
            for i in 0..300 {
                let c = CellIndex::new((i * 37 % 90) - 45, (i * 53 % 70) - 35);
                let cost = if i % 3 == 0 { f32::INFINITY } else { rnd() };
                a.observe_local(c, cost).unwrap();
            }
            a.process_noise_step();
            let mut b = a.clone();
            let ms: [Measurement; 64] =
                core::array::from_fn(|i| m(rnd() * 5.0, if i % 7 == 0 { 0.0 } else { rnd() }));
            let ms = &ms[..k];
            for _ in 0..if cfg!(miri) { 1 } else { 2 } {
                // The portable row loop (what a CPU without AVX2 runs) agrees too.
                let mut c = a.clone();
                let mut rows = geo.frame_rows(robot, yaw).unwrap().unwrap();
                let portable = c.fuse_rows_with::<false>(&mut rows, ms, geo.bin_count());
                let got = a.fuse_frame(&geo, robot, yaw, ms).unwrap();
                assert_eq!(portable, got);
                for y in 0..48 {
                    assert_eq!(c.mean[y].map(f32::to_bits), a.mean[y].map(f32::to_bits));
                    assert_eq!(
                        c.variance[y].map(f32::to_bits),
                        a.variance[y].map(f32::to_bits)
                    );
                    assert_eq!(c.stamp[y], a.stamp[y]);
                }
                let mut want = FarFieldUpdate::default();
                for s in 0..geo.slice_count() {
                    for bin in 0..geo.bin_count() {
                        let sw = geo.swath(robot, yaw, s, bin).unwrap();
                        want += b.observe_swath(&sw, ms[s * geo.bin_count() + bin]).unwrap();
                    }
                }
                assert_eq!(got, want);
                seen += got;
                for y in 0..48 {
                    for x in 0..64 {
                        assert_eq!(a.mean[y][x].to_bits(), b.mean[y][x].to_bits());
                        assert_eq!(a.variance[y][x].to_bits(), b.variance[y][x].to_bits());
                        assert_eq!(a.stamp[y][x], b.stamp[y][x]);
                    }
                }
                a.process_noise_step();
                b.process_noise_step();
            }
        }
        // Each camera's frames updated cells, met frozen ones and left the window.
        assert!(
            seen.updated > 0 && seen.frozen > 0 && seen.outside > 0,
            "{camera:?}: {seen:?}"
        );
    }
}

/// The SSE2 and AVX2 loops equal the scalar one bit for bit, frozen counts included, over
/// every length and tail (masked lanes past the range, or none to borrow), with frozen
/// +inf cells, stale stamps and P + R = 0.
#[test]
fn simd_kernels_equal_scalar() {
    const N: usize = 48;
    let mut seed = 0x2545_f491_u32;
    let mut rnd = || {
        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        (seed >> 8) as f32 / (1u32 << 24) as f32
    };
    let mut mean = [0.0f32; N];
    let mut variance = [0.0f32; N];
    let mut stamp = [0u32; N];
    let (mut z, mut r) = ([0.0f32; N], [0.0f32; N]);
    for i in 0..N {
        let kind = i % 5;
        mean[i] = if kind == 0 {
            f32::INFINITY
        } else {
            rnd() * 3.0
        };
        variance[i] = if kind == 1 { 0.0 } else { rnd() };
        // Kind 1 at the current step with variance 0: P = 0, and R = 0 at i = 21.
        stamp[i] = match kind {
            0 | 4 => FROZEN,
            1 => 9,
            2 => 7,
            _ => 3,
        };
        z[i] = rnd() * 2.0;
        r[i] = if i % 7 == 0 { 0.0 } else { rnd() };
    }
    let kernels = if cfg!(target_arch = "x86_64") {
        &[Kernel::Sse2, Kernel::Avx2, Kernel::Auto][..]
    } else {
        &[Kernel::Auto][..]
    };
    let mut compared = 0;
    // Miri (slow) takes the shorter lengths: every tail still comes.
    let (starts, longest) = if cfg!(miri) { (2, 20) } else { (5, N) };
    for start in 0..starts {
        for end in start..longest {
            // A measurement slice that ends at the range, or a few cells past it.
            for extra in [0, 3, 8] {
                let zl = (end - start + extra).min(N - start);
                let run = |kernel| {
                    let (mut m, mut v, mut t) = (mean, variance, stamp);
                    let frozen = kalman_update_zr_with(
                        kernel,
                        &mut m,
                        &mut v,
                        &mut t,
                        start..end,
                        &z[start..start + zl],
                        &r[start..start + zl],
                        0.01,
                        9,
                    );
                    (m.map(f32::to_bits), v.map(f32::to_bits), t, frozen)
                };
                let want = run(Kernel::Scalar);
                for &k in kernels {
                    assert_eq!(run(k), want, "{k:?} {start}..{end} +{extra}");
                    compared += 1;
                }
            }
        }
    }
    assert!(compared > if cfg!(miri) { 300 } else { 1000 });
    #[cfg(target_arch = "x86_64")]
    if !simd::has_avx2() {
        extern crate std;
        std::eprintln!("note: no AVX2 here; Kernel::Avx2 ran the SSE2 loop");
    }
}

/// The variance update keeps its precision when R ≪ P (issue 16): within 2 ulp of PR/(P + R)
/// in f64 for R/P down to 10⁻⁶, in every kernel and in the one-measurement loop. The textbook
/// (1 − K)P is off by up to 8 % there.
#[test]
fn variance_update_is_precise_when_r_is_much_smaller_than_p() {
    const N: usize = 40;
    let p = 0.9f32;
    let r: [f32; N] = core::array::from_fn(|i| p * 10f32.powf(-6.0 + 6.0 * i as f32 / N as f32));
    let exact = |r: f32| f64::from(p) * f64::from(r) / (f64::from(p) + f64::from(r));
    let close = |v: f32, r: f32| ((f64::from(v) - exact(r)) / exact(r)).abs() < 2.4e-7;
    let kernels = if cfg!(target_arch = "x86_64") {
        &[Kernel::Scalar, Kernel::Sse2, Kernel::Avx2][..]
    } else {
        &[Kernel::Scalar][..]
    };
    for &kernel in kernels {
        let (mut mean, mut variance, mut stamp) = ([1.0f32; N], [p; N], [5u32; N]);
        kalman_update_zr_with(
            kernel,
            &mut mean,
            &mut variance,
            &mut stamp,
            0..N,
            &[0.5; N],
            &r,
            0.01,
            5,
        );
        for i in 0..N {
            assert!(
                close(variance[i], r[i]),
                "{kernel:?} R/P {}: {}",
                r[i] / p,
                variance[i]
            );
        }
    }
    for &ri in &r {
        let (mut mean, mut variance, mut stamp) = ([1.0f32; 3], [p; 3], [5u32; 3]);
        kalman_update(&mut mean, &mut variance, &mut stamp, 0.5, ri, 0.01, 5);
        assert!(close(variance[0], ri), "R/P {}: {}", ri / p, variance[0]);
    }
}

#[test]
fn bad_frames_change_nothing() {
    let mut g = grid();
    let geo = ring(1.0, 10.0);
    let before = g.clone();
    let mut frame = [m(0.2, 0.1); 32];
    frame[7].variance = f32::NAN;
    assert!(matches!(
        g.fuse_frame(&geo, CellIndex::new(0, 0), 0.0, &frame),
        Err(FarFieldError::InvalidMeasurement { index: 7, fault: MeasurementFault::Variance(v) }) if v.is_nan()
    ));
    assert!(matches!(
        g.fuse_frame(&geo, CellIndex::new(0, 0), 0.0, &frame[..5]),
        Err(FarFieldError::WrongMeasurementCount {
            expected: 32,
            found: 5
        })
    ));
    frame[7].variance = 0.1;
    assert!(matches!(
        g.fuse_frame(&geo, CellIndex::new(0, 0), f32::NAN, &frame),
        Err(FarFieldError::Swath(SwathError::YawNotFinite))
    ));
    assert_eq!(
        (g.mean, g.variance, g.stamp),
        (before.mean, before.variance, before.stamp)
    );
}

#[test]
fn for_each_cell_visits_the_window_in_row_major_order() {
    let mut g = grid();
    g.observe_local(CellIndex::new(1, 1), 0.3).unwrap();
    // An origin that is no multiple of the size, so slots wrap inside rows and columns.
    g.move_window(CellIndex::new(-3, 5));
    g.observe_local(CellIndex::new(-2, 7), 0.7).unwrap();
    g.process_noise_step();
    let (w, h) = (g.mean[0].len() as i32, g.mean.len() as i32);
    let mut n = 0;
    g.for_each_cell(|cell, e| {
        let (c, r) = (n % w, n / w);
        assert_eq!(cell, CellIndex::new(-3 + c, 5 + r));
        assert_eq!(Some(*e), g.estimate(cell));
        n += 1;
    });
    assert_eq!(n, w * h);
}

#[test]
fn moving_the_window_resets_only_cells_that_left() {
    let mut g = grid();
    let keep = CellIndex::new(10, 10);
    let gone = CellIndex::new(-30, 10);
    g.observe_local(keep, 0.2).unwrap();
    g.observe_local(gone, 0.2).unwrap();
    // Shift east by 5 columns and north by 3 rows.
    let reset = g.move_window(CellIndex::new(-27, -21));
    assert_eq!(reset, 5 * 48 + 3 * 64);
    assert!(g.estimate(keep).unwrap().local);
    assert_eq!(g.estimate(gone), None);
    // The cell that re-enters the slot of `gone` is fresh.
    let new = CellIndex::new(gone.x + 64, gone.y);
    let e = g.estimate(new).unwrap();
    assert!(!e.local && e.mean == 1.0);
    // Moving back and forth never resurrects old data.
    g.move_window(CellIndex::new(-32, -24));
    assert!(!g.estimate(gone).unwrap().local);
    assert!(g.estimate(keep).unwrap().local);
    assert_eq!(g.move_window(CellIndex::new(1000, 1000)), 64 * 48);
    assert!(!g.estimate(CellIndex::new(1010, 1010)).unwrap().local);
}

#[test]
fn init_in_place_matches_new() {
    let mut slot = MaybeUninit::<Small>::uninit();
    let a =
        Small::init_in_place(&mut slot, FusionConfig::default(), CellIndex::new(-32, -24)).unwrap();
    let b = grid();
    assert_eq!((a.mean, a.variance, a.stamp), (b.mean, b.variance, b.stamp));
    let mut bad = FusionConfig::default();
    bad.process_noise = f32::NAN;
    assert!(Small::new(bad, CellIndex::new(0, 0)).is_err());
}

#[test]
fn new_boxed_matches_new() {
    let a = Small::new_boxed(FusionConfig::default(), CellIndex::new(-32, -24)).unwrap();
    let b = grid();
    assert_eq!((a.mean, a.variance, a.stamp), (b.mean, b.variance, b.stamp));
    assert_eq!((a.origin, a.step, a.fusion), (b.origin, b.step, b.fusion));
    let mut bad = FusionConfig::default();
    bad.initial_variance = -1.0;
    assert!(Small::new_boxed(bad, CellIndex::new(0, 0)).is_err());
}

#[test]
fn reset_matches_new() {
    let mut a = grid();
    a.observe_local(CellIndex::new(3, 4), 0.2).unwrap();
    a.process_noise_step();
    let mut fusion = FusionConfig::default();
    fusion.initial_mean = 2.0;
    let mut bad = fusion;
    bad.process_noise = f32::NAN;
    let before = a.clone();
    assert!(a.reset(bad, CellIndex::new(1, 2)).is_err());
    assert_eq!(
        (a.mean, a.stamp, a.step),
        (before.mean, before.stamp, before.step)
    );
    a.reset(fusion, CellIndex::new(1, 2)).unwrap();
    let b = Small::new(fusion, CellIndex::new(1, 2)).unwrap();
    assert_eq!((a.mean, a.variance, a.stamp), (b.mean, b.variance, b.stamp));
    assert_eq!((a.origin, a.step, a.fusion), (b.origin, b.step, b.fusion));
}

#[test]
fn rebase_keeps_variances() {
    let mut g = grid();
    g.step = STEP_LIMIT - 1;
    let c = CellIndex::new(0, 0);
    g.stamp[0][0] = STEP_LIMIT - 3;
    let before = g.estimate(c).unwrap().variance;
    g.process_noise_step();
    g.process_noise_step();
    assert_eq!(g.step(), 1);
    let after = g.estimate(c).unwrap().variance;
    assert!(
        (after - (before + 2.0 * 0.001)).abs() < 1e-6,
        "{before} {after}"
    );
}
