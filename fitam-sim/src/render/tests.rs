use super::march::trunk_hit;
use super::*;
use crate::world::{LandCover, World};
use fitam_core::camera::CameraIntrinsics;

fn flat(size: usize, class: LandCover) -> World {
    World {
        width: size,
        height: size,
        resolution: 1.0,
        cover: vec![class; size * size],
        object_height: vec![0; size * size],
        elevation: None,
    }
}

fn small() -> PanoramaConfig {
    let mut c = PanoramaConfig::default();
    c.camera.width = 512;
    c
}

/// `base` with its camera changed by `f`.
fn with_camera(base: PanoramaConfig, f: impl FnOnce(&mut CameraIntrinsics)) -> PanoramaConfig {
    let mut c = base;
    f(&mut c.camera);
    c
}

#[test]
fn config_rejects_each_bad_field() {
    let ok = PanoramaConfig::default();
    assert_eq!(ok.validate(), Ok(()));
    let cases: [(&str, PanoramaConfig); 11] = [
        ("width", with_camera(ok, |c| c.width = 0)),
        ("height", with_camera(ok, |c| c.height = 5000)),
        (
            "camera.fov",
            with_camera(ok, |c| c.model = CameraModel::Forward { fov: 3.2 }),
        ),
        ("vertical_fov", with_camera(ok, |c| c.vertical_fov = 0.0)),
        (
            "vertical_fov",
            with_camera(ok, |c| c.vertical_fov = f32::NAN),
        ),
        ("pitch", with_camera(ok, |c| c.pitch = 1.5)),
        ("camera_height", with_camera(ok, |c| c.camera_height = -1.0)),
        (
            "max_range",
            PanoramaConfig {
                max_range: f32::INFINITY,
                ..ok
            },
        ),
        (
            "haze_range",
            PanoramaConfig {
                haze_range: 0.0,
                ..ok
            },
        ),
        ("jitter", PanoramaConfig { jitter: 0.7, ..ok }),
        (
            "jitter",
            PanoramaConfig {
                jitter: f32::NAN,
                ..ok
            },
        ),
    ];
    for (field, cfg) in cases {
        let err = Renderer::new(cfg).unwrap_err();
        assert_eq!(err.field, field, "{cfg:?}");
        assert!(err.to_string().contains(field));
    }
    // Haze may be switched off.
    assert!(
        Renderer::new(PanoramaConfig {
            haze_range: f32::INFINITY,
            ..ok
        })
        .is_ok()
    );
}

#[test]
fn scene_rejects_inconsistent_worlds() {
    let mut w = flat(16, LandCover::Grass);
    w.object_height.pop();
    assert!(matches!(
        Scene::new(&w),
        Err(SceneError::LengthMismatch {
            field: "object_height",
            expected: 256,
            actual: 255
        })
    ));
    let mut w = flat(16, LandCover::Grass);
    w.resolution = 0.0;
    assert_eq!(Scene::new(&w).unwrap_err(), SceneError::BadResolution(0.0));
    let mut w = flat(16, LandCover::Grass);
    let mut e = vec![0.0; 256];
    e[17] = f32::NAN;
    w.elevation = Some(e);
    assert!(matches!(
        Scene::new(&w),
        Err(SceneError::ElevationNotFinite { index: 17, .. })
    ));
    let w = flat(0, LandCover::Grass);
    assert!(matches!(Scene::new(&w), Err(SceneError::Empty { .. })));
    let style = SceneStyle {
        sun_elevation: 0.0,
        ..SceneStyle::default()
    };
    assert!(matches!(
        Scene::with_style(&flat(4, LandCover::Grass), &style),
        Err(SceneError::BadSun { .. })
    ));
}

#[test]
fn poses_outside_the_world_or_not_finite_are_errors() {
    let scene = Scene::new(&flat(32, LandCover::Grass)).unwrap();
    let r = Renderer::new(small()).unwrap();
    assert!(matches!(
        r.render(&scene, Pose::new(f32::NAN, 3.0, 0.0), 0),
        Err(RenderError::PoseNotFinite { .. })
    ));
    // Cell 31 spans [30.5, 31.5) m.
    assert!(r.render(&scene, Pose::new(31.4, 0.0, 0.0), 0).is_ok());
    assert!(matches!(
        r.render(&scene, Pose::new(31.6, 0.0, 0.0), 0),
        Err(RenderError::OutsideWorld { .. })
    ));
    assert!(matches!(
        r.render(&scene, Pose::new(3.0, -0.6, 0.0), 0),
        Err(RenderError::OutsideWorld { .. })
    ));
}

#[test]
fn same_inputs_give_identical_bytes() {
    let world = demo::demo_world(3, 300, true);
    let r = Renderer::new(small()).unwrap();
    let poses = demo::demo_viewpoints(&world, 3, 1);
    let a = Scene::new(&world).unwrap();
    let b = Scene::new(&world).unwrap();
    for p in poses {
        let x = r.render(&a, p, 9).unwrap();
        let y = Renderer::new(small()).unwrap().render(&b, p, 9).unwrap();
        assert_eq!(x, y);
    }
}

/// Fraction of pixels that differ, and the largest channel difference.
fn diff(a: &Image, b: &Image) -> (f64, u8) {
    let (n, worst) = diff_above(a, b, 0);
    (n, worst)
}

/// Fraction of pixels with a channel differing by more than `tol`, and the largest channel
/// difference.
fn diff_above(a: &Image, b: &Image, tol: u8) -> (f64, u8) {
    assert_eq!((a.width, a.height), (b.width, b.height));
    let mut n = 0usize;
    let mut worst = 0u8;
    for (p, q) in a.rgb.chunks_exact(3).zip(b.rgb.chunks_exact(3)) {
        let d = p.iter().zip(q).map(|(x, y)| x.abs_diff(*y)).max().unwrap();
        worst = worst.max(d);
        if d > tol {
            n += 1;
        }
    }
    (n as f64 / (a.rgb.len() / 3) as f64, worst)
}

#[test]
fn block_skipping_and_flat_blocks_match_the_cell_by_cell_march() {
    for hills in [false, true] {
        let world = demo::demo_world(11, 400, hills);
        let scene = Scene::new(&world).unwrap();
        let fast = Renderer::new(small()).unwrap();
        let slow = Renderer::new(small()).unwrap().unaccelerated();
        for p in demo::demo_viewpoints(&world, 6, 2) {
            let a = fast.render(&scene, p, 0).unwrap();
            let b = slow.render(&scene, p, 0).unwrap();
            // Only rounding at cell and block boundaries may differ: which cell a boundary
            // row samples, and on hills the terrain height (the same bilinear surface
            // evaluated two ways), which moves a texture sample, never what is visible.
            let (any, _) = diff(&a, &b);
            let (large, _) = diff_above(&a, &b, 48);
            let limit = if hills { 0.02 } else { 0.003 };
            assert!(
                any < limit && large < 0.002,
                "hills {hills}, pose {p:?}: {any} {large}"
            );
        }
    }
}

fn is_sky(p: [u8; 3]) -> bool {
    p[2] > p[0] + 25 && p[2] > p[1] && p[2] > 150
}

#[test]
fn sky_above_the_horizon_ground_below() {
    let scene = Scene::new(&flat(400, LandCover::Grass)).unwrap();
    let r = Renderer::new(small()).unwrap();
    let img = r.render(&scene, Pose::new(200.0, 200.0, 0.7), 0).unwrap();
    let mut sky_rows = 0;
    let mut ground_rows = 0;
    for y in 0..img.height {
        let s = r.row_slope(y).unwrap();
        for x in (0..img.width).step_by(7) {
            let p = img.pixel(x, y);
            if s > 0.003 {
                assert!(is_sky(p), "row {y} (slope {s}) col {x}: {p:?}");
            } else if s < -0.01 {
                // Grass: green dominates, not blue.
                assert!(p[1] > p[2] && p[1] > p[0], "row {y} col {x}: {p:?}");
            }
        }
        if s > 0.003 {
            sky_rows += 1;
        } else if s < -0.01 {
            ground_rows += 1;
        }
    }
    assert!(
        sky_rows > 15 && ground_rows > 25,
        "{sky_rows} {ground_rows}"
    );
    // The sky gets bluer (darker) upwards.
    assert!(img.pixel(0, 0)[0] < img.pixel(0, 20)[0]);
}

#[test]
fn jitter_varies_with_the_frame_seed_only() {
    let world = demo::demo_world(5, 200, false);
    let scene = Scene::new(&world).unwrap();
    let p = demo::demo_viewpoints(&world, 1, 0)[0];
    let plain = Renderer::new(small()).unwrap();
    assert_eq!(
        plain.render(&scene, p, 1).unwrap(),
        plain.render(&scene, p, 2).unwrap()
    );
    let jit = Renderer::new(PanoramaConfig {
        jitter: 0.05,
        ..small()
    })
    .unwrap();
    let a = jit.render(&scene, p, 1).unwrap();
    assert_eq!(a, jit.render(&scene, p, 1).unwrap());
    assert_ne!(a, jit.render(&scene, p, 2).unwrap());
    let (frac, worst) = diff(&a, &plain.render(&scene, p, 1).unwrap());
    assert!(frac > 0.5 && worst <= 30, "{frac} {worst}");
}

#[test]
fn render_into_reuses_the_buffer() {
    let world = demo::demo_world(5, 200, false);
    let scene = Scene::new(&world).unwrap();
    let r = Renderer::new(small()).unwrap();
    let mut out = Image::default();
    let poses = demo::demo_viewpoints(&world, 3, 4);
    r.render_into(&scene, poses[0], 0, &mut out).unwrap();
    let ptr = out.rgb.as_ptr();
    for &p in &poses[1..] {
        r.render_into(&scene, p, 0, &mut out).unwrap();
        assert_eq!(out.rgb.as_ptr(), ptr);
        assert_eq!(out, r.render(&scene, p, 0).unwrap());
    }
}

#[test]
fn fast_floor_matches_floor() {
    let mut v = -70_000.0f32;
    while v < 70_000.0 {
        for x in [v, v + 0.25, v + 0.5, v + 0.999] {
            if x.fract() != 0.0 {
                assert_eq!(shade::ifloor(x), x.floor() as i32, "{x}");
            }
            let f = shade::fract(x);
            assert!((0.0..=1.0).contains(&f), "{x} {f}");
        }
        v += 13.37;
    }
    assert_eq!(to_byte(-0.2), 0);
    assert_eq!(to_byte(0.5), 128);
    assert_eq!(to_byte(1.7), 255);
}

#[test]
fn trunk_hit_is_a_ray_circle_intersection() {
    let scene = Scene::new(&flat(8, LandCover::Grass)).unwrap();
    let frame = |u: f32, v: f32| Frame {
        scene: &scene,
        x: 0.0,
        y: 0.0,
        u,
        v,
        eye: 1.5,
        t_limit: 100.0,
        inv_res: 1.0,
    };
    // From (0.5, 3.5) along +x towards the trunk of cell (5, 3), centre (5.5, 3.5).
    let f = frame(0.5, 3.5);
    let (t, n) = trunk_hit(&f, [1.0, 0.0], 5, 3, 0.3).unwrap();
    assert!((t - 4.7).abs() < 1e-5, "{t}");
    assert!((n[0] + 1.0).abs() < 1e-5 && n[1].abs() < 1e-5, "{n:?}");
    // Passing 0.4 beside a 0.3 trunk misses it.
    let f = frame(0.5, 3.9);
    assert!(trunk_hit(&f, [1.0, 0.0], 5, 3, 0.3).is_none());
    assert!(trunk_hit(&f, [1.0, 0.0], 5, 3, 0.45).is_some());
}

#[test]
fn block_tables_bound_every_cell() {
    let world = demo::demo_world(2, 203, true);
    let scene = Scene::new(&world).unwrap();
    let w = scene.width;
    for y in 0..scene.height {
        for x in 0..w {
            let bi = (y / scene::BLOCK) * scene.block_cols + x / scene::BLOCK;
            let hi = scene
                .corner(x, y)
                .max(scene.corner(x + 1, y))
                .max(scene.corner(x, y + 1))
                .max(scene.corner(x + 1, y + 1));
            let top = hi + scene.solids[scene.tile_index(x, y)][0] as f32;
            assert!(scene.block_top[bi] >= top);
            let flat = scene.block_flat[bi];
            if !flat.is_nan() {
                assert_eq!(scene.solids[scene.tile_index(x, y)][0], 0);
                assert_eq!(hi, flat);
            }
        }
    }
    // Level open ground makes flat blocks, a bump or an object does not.
    let mut world = flat(64, LandCover::Grass);
    let mut e = vec![2.0f32; 64 * 64];
    e[10 * 64 + 50] = 3.0;
    world.elevation = Some(e);
    world.cover[40 * 64 + 12] = LandCover::Rock;
    let scene = Scene::new(&world).unwrap();
    let cols = scene.block_cols;
    assert_eq!(scene.block_flat[3 * cols + 3], 2.0);
    assert!(scene.block_flat[cols + 6].is_nan()); // the bump's block (and its corners')
    assert!(scene.block_flat[5 * cols + 1].is_nan()); // the rock's
    assert_eq!(scene.block_top[5 * cols + 1], 3.0);
}

#[test]
fn crowns_float_over_the_ground_around_each_tree() {
    let mut world = flat(40, LandCover::Grass);
    world.cover[20 * 40 + 20] = LandCover::Tree;
    world.object_height[20 * 40 + 20] = 20;
    let scene = Scene::new(&world).unwrap();
    let at = |x: usize, y: usize| scene.solids[scene.tile_index(x, y)];
    let base = scene::crown_base(20.0).round() as u8;
    assert_eq!(at(20, 20), [20, base]);
    // Neighbours: under the cone, above the crown base; the ground keeps its class.
    let [top, under] = at(21, 20);
    assert!(top > under && under == base && top < 20, "{top} {under}");
    assert_eq!(
        scene.cells[scene.tile_index(21, 20)].class,
        LandCover::Grass as u8
    );
    assert_eq!(at(26, 20), [0, 0]);
    let bare = Scene::with_style(
        &world,
        &SceneStyle {
            tree_crowns: false,
            ..SceneStyle::default()
        },
    )
    .unwrap();
    assert_eq!(bare.solids[bare.tile_index(20, 20)], [20, 0]);
    assert_eq!(bare.solids[bare.tile_index(21, 20)], [0, 0]);
}

#[test]
fn images_crop_and_round_trip_through_png() {
    let world = demo::demo_world(8, 200, false);
    let scene = Scene::new(&world).unwrap();
    let r = Renderer::new(with_camera(small(), |c| {
        c.width = 256;
        c.height = 32;
    }))
    .unwrap();
    let img = r
        .render(&scene, demo::demo_viewpoints(&world, 1, 0)[0], 0)
        .unwrap();
    let crop = img.crop_columns(10..20);
    assert_eq!((crop.width, crop.height), (10, 32));
    assert_eq!(crop.pixel(3, 7), img.pixel(13, 7));
    assert_eq!(img.crop_columns(250..300).width, 6);
    let path = std::env::temp_dir().join(format!("fitam_render_unit_{}.png", std::process::id()));
    img.save_png(&path).unwrap();
    let back = ::image::open(&path).unwrap().to_rgb8();
    std::fs::remove_file(&path).ok();
    assert_eq!(back.dimensions(), (256, 32));
    assert_eq!(back.as_raw(), &img.rgb);
    let broken = Image {
        width: 4,
        height: 4,
        rgb: vec![0; 5],
    };
    assert!(
        broken
            .save_png(std::env::temp_dir().join("fitam_never.png"))
            .is_err()
    );
}

/// Columns whose row just above the horizon is not sky.
fn blocked_columns(r: &Renderer, img: &Image) -> Vec<u32> {
    let row = (0..img.height)
        .rev()
        .find(|&y| r.row_slope(y).unwrap() > 0.01)
        .unwrap();
    (0..img.width)
        .filter(|&x| !is_sky(img.pixel(x, row)))
        .collect()
}

#[test]
fn geometry_is_in_metres_whatever_the_cell_size() {
    // The same 6 m × 8 m building 30 m east of the camera, on 1 m and on 2 m cells.
    let mut fine = flat(100, LandCover::Grass);
    for y in 46..54 {
        for x in 60..66 {
            fine.cover[y * 100 + x] = LandCover::Building;
            fine.object_height[y * 100 + x] = 10;
        }
    }
    let mut coarse = flat(50, LandCover::Grass);
    coarse.resolution = 2.0;
    for y in 23..27 {
        for x in 30..33 {
            coarse.cover[y * 50 + x] = LandCover::Building;
            coarse.object_height[y * 50 + x] = 10;
        }
    }
    // Cell centres: 1 m cells 60..65 span 59.5–65.5 m; 2 m cells 30..32 span 59–65 m.
    let r = Renderer::new(small()).unwrap();
    let pose = Pose::new(31.0, 49.5, core::f32::consts::PI);
    let a = blocked_columns(&r, &r.render(&Scene::new(&fine).unwrap(), pose, 0).unwrap());
    let b = blocked_columns(
        &r,
        &r.render(&Scene::new(&coarse).unwrap(), pose, 0).unwrap(),
    );
    // ±4 m at 29 m: about ±7.9° of 512 columns ≈ 22 columns.
    assert!((18..=26).contains(&a.len()), "{a:?}");
    assert!(a.len().abs_diff(b.len()) <= 3, "{a:?} {b:?}");
    assert!(a[0].abs_diff(b[0]) <= 3);
}

#[test]
fn tiny_and_odd_sized_worlds_render() {
    for (w, h) in [(1, 1), (5, 3), (9, 17), (33, 8)] {
        let mut world = flat(1, LandCover::Grass);
        world.width = w;
        world.height = h;
        world.cover = (0..w * h).map(|i| LandCover::ALL[i % 13]).collect();
        world.object_height = (0..w * h).map(|i| (i % 7) as u8).collect();
        world.elevation = Some((0..w * h).map(|i| (i % 5) as f32 * 0.3).collect());
        let scene = Scene::new(&world).unwrap();
        let r = Renderer::new(small()).unwrap();
        for (x, y) in [
            (0.0, 0.0),
            (w as f32 - 1.0, h as f32 - 1.0),
            ((w - 1) as f32 / 2.0, 0.4),
        ] {
            let img = r.render(&scene, Pose::new(x, y, 0.3), 0).unwrap();
            assert_eq!(img.rgb.len(), 512 * 64 * 3);
        }
    }
}

/// A 240 × 240 world of strips running north: grass, road, water, forest floor, field; one
/// tree of 8 m on the grass.
fn season_world() -> World {
    let n = 240;
    let mut w = flat(n, LandCover::Grass);
    for y in 0..n {
        for x in 0..n {
            w.cover[y * n + x] = match x {
                0..100 => LandCover::Grass,
                100..120 => LandCover::Road,
                120..150 => LandCover::Water,
                150..200 => LandCover::Forest,
                _ => LandCover::Field,
            };
        }
    }
    let i = 120 * n + 70;
    w.cover[i] = LandCover::Tree;
    w.object_height[i] = 8;
    w
}

/// Mean colour and share of near-white ("snow") cells of class `class` in `scene`.
fn cover_stats(scene: &Scene, world: &World, class: LandCover) -> ([f64; 3], f64) {
    let (mut sum, mut white, mut n) = ([0.0f64; 3], 0usize, 0usize);
    for y in 0..world.height {
        for x in 0..world.width {
            if world.cover[y * world.width + x] != class {
                continue;
            }
            let c = scene.cells[scene.tile_index(x, y)].rgb;
            for k in 0..3 {
                sum[k] += c[k] as f64 / 255.0;
            }
            white += (c.iter().all(|&v| v > 200)) as usize;
            n += 1;
        }
    }
    (sum.map(|s| s / n as f64), white as f64 / n as f64)
}

#[test]
fn summer_is_the_original_palette_byte_for_byte() {
    let world = season_world();
    let r = Renderer::new(PanoramaConfig::default()).unwrap();
    let default = Scene::new(&world).unwrap();
    let summer = Scene::with_style(&world, &Season::Summer.style()).unwrap();
    assert_eq!(Season::Summer.style(), SceneStyle::default());
    assert_eq!(default.cells, summer.cells);
    for (x, yaw) in [(60.0, 0.0), (110.0, 1.3), (170.0, -2.0)] {
        let pose = Pose::new(x, 120.0, yaw);
        let a = r.render(&default, pose, 0).unwrap();
        assert_eq!(a.rgb, r.render(&summer, pose, 0).unwrap().rgb);
        // A palette equal to summer but built field by field also keeps every byte.
        let copy = Palette {
            covers: [CoverShift {
                gain: [1.0; 3],
                snow: 0.0,
            }; 13],
            ..Season::Fall.palette()
        };
        let copy = Palette {
            foliage: Palette::summer().foliage,
            sky_horizon: Palette::summer().sky_horizon,
            sky_zenith: Palette::summer().sky_zenith,
            distant_land: Palette::summer().distant_land,
            ..copy
        };
        let style = SceneStyle {
            palette: copy,
            ..SceneStyle::default()
        };
        let same = Scene::with_style(&world, &style).unwrap();
        assert_eq!(a.rgb, r.render(&same, pose, 0).unwrap().rgb);
    }
}

#[test]
fn fall_and_winter_change_the_intended_covers() {
    let world = season_world();
    let scene = |s: Season| Scene::with_style(&world, &s.style()).unwrap();
    let (summer, fall, winter) = (
        scene(Season::Summer),
        scene(Season::Fall),
        scene(Season::Winter),
    );
    // Geometry is the season's business nowhere.
    assert_eq!(summer.solids, winter.solids);
    assert_eq!(summer.solids, fall.solids);
    let stats = |s: &Scene, c| cover_stats(s, &world, c);
    // Fall: grass turns from green (g > r) to dry (r ≥ g); water and road keep their colour.
    let (g_summer, _) = stats(&summer, LandCover::Grass);
    let (g_fall, _) = stats(&fall, LandCover::Grass);
    assert!(g_summer[1] > g_summer[0] * 1.3, "{g_summer:?}");
    assert!(g_fall[0] >= g_fall[1], "{g_fall:?}");
    for c in [LandCover::Water, LandCover::Road] {
        assert_eq!(stats(&summer, c), stats(&fall, c), "{c:?}");
    }
    // Winter: snow on most of the grass and field, less on the road and forest floor, none on
    // water; the snow share follows the palette's coverage order.
    let share = |c| stats(&winter, c).1;
    let (grass, field, road, forest, water) = (
        share(LandCover::Grass),
        share(LandCover::Field),
        share(LandCover::Road),
        share(LandCover::Forest),
        share(LandCover::Water),
    );
    assert!(grass > 0.6 && field > 0.6, "grass {grass}, field {field}");
    assert!(
        road < grass && forest < grass && road > 0.0,
        "road {road}, forest {forest}"
    );
    assert_eq!(water, 0.0);
    assert_eq!(stats(&summer, LandCover::Grass).1, 0.0);
    assert_eq!(
        stats(&summer, LandCover::Water),
        stats(&winter, LandCover::Water)
    );
    // Snow is seeded by the texture seed: another seed, other patches, about as much snow.
    let other = Scene::with_style(
        &world,
        &SceneStyle {
            texture_seed: 9,
            ..Season::Winter.style()
        },
    )
    .unwrap();
    let other_grass = cover_stats(&other, &world, LandCover::Grass).1;
    assert!(
        (other_grass - grass).abs() < 0.15,
        "{other_grass} vs {grass}"
    );
    assert_ne!(other.cells, winter.cells);

    // Rendered: the tree 20 m ahead shows green foliage in summer, orange/yellow in fall, dark
    // bare grey-brown in winter; the sky is whiter in winter.
    let r = Renderer::new(PanoramaConfig::default()).unwrap();
    let pose = Pose::new(50.0, 120.0, 0.0);
    let px = |s: &Scene, c: u32, y: u32| r.render(s, pose, 0).unwrap().pixel(c, y);
    let (ps, pf, pw) = (px(&summer, 0, 0), px(&fall, 0, 0), px(&winter, 0, 0));
    assert!(!is_sky(ps) && ps[1] > ps[0], "summer crown {ps:?}");
    assert!(pf[0] > pf[1] && pf[1] > pf[2], "fall crown {pf:?}");
    let lum = |p: [u8; 3]| p.iter().map(|&v| v as u32).sum::<u32>();
    assert!(
        lum(pw) < lum(ps) && (pw[0] as i32 - pw[1] as i32).abs() < 25,
        "winter crown {pw:?}"
    );
    let (ss, sw) = (px(&summer, 512, 0), px(&winter, 512, 0));
    assert!(is_sky(ss) && sw[0] > ss[0] + 10, "sky {ss:?} vs {sw:?}");
}

#[test]
fn palettes_are_validated_and_seasons_parse() {
    for s in Season::ALL {
        assert_eq!(s.palette().validate(), Ok(()));
        assert_eq!(s.name().parse::<Season>(), Ok(s));
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(json, format!("\"{}\"", s.name()));
        assert_eq!(serde_json::from_str::<Season>(&json).unwrap(), s);
    }
    assert!("spring".parse::<Season>().is_err());
    let mut p = Season::Winter.palette();
    p.covers[LandCover::Tree as usize].snow = 0.5;
    let style = SceneStyle {
        palette: p,
        ..SceneStyle::default()
    };
    let err = Scene::with_style(&flat(4, LandCover::Grass), &style).unwrap_err();
    assert!(
        matches!(&err, SceneError::Palette(e) if e.field == "covers[9].snow"),
        "{err:?}"
    );
    let mut p = Season::Fall.palette();
    p.sky_horizon[1] = 1.5;
    assert_eq!(p.validate().unwrap_err().field, "sky_horizon[1]");
    p = Season::Fall.palette();
    p.snow_patch_m = f32::NAN;
    assert_eq!(p.validate().unwrap_err().field, "snow_patch_m");
}
