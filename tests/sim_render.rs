//! The panorama renderer seen from outside: determinism, occlusion, the horizon, terrain, the
//! column ↔ yaw ↔ slice convention shared with fitam-core, and class appearance.

use std::f32::consts::{PI, TAU};

use fitam_core::camera::{CameraIntrinsics, CameraModel, StdTrig};
use fitam_core::config::PolarConfig;
use fitam_core::{CellIndex, PolarGeometry, Pose, SliceLayout};
use fitam_sim::render::{Image, PanoramaConfig, Renderer, Scene, SceneStyle, demo};
use fitam_sim::world::{LandCover, World};

fn flat_world(size: usize, class: LandCover) -> World {
    World {
        width: size,
        height: size,
        resolution: 1.0,
        cover: vec![class; size * size],
        object_height: vec![0; size * size],
        elevation: None,
    }
}

/// Puts `class` of height `h` on the cells x0..x1 × y0..y1.
fn fill(
    world: &mut World,
    x: std::ops::Range<usize>,
    y: std::ops::Range<usize>,
    class: LandCover,
    h: u8,
) {
    for yy in y {
        for xx in x.clone() {
            let i = yy * world.width + xx;
            world.cover[i] = class;
            world.object_height[i] = h;
        }
    }
}

/// The default renderer settings with `camera`.
fn camera(camera: CameraIntrinsics) -> PanoramaConfig {
    PanoramaConfig {
        camera,
        ..PanoramaConfig::default()
    }
}

fn render(world: &World, config: PanoramaConfig, pose: Pose) -> (Renderer, Image) {
    let scene = Scene::new(world).unwrap();
    let r = Renderer::new(config).unwrap();
    let img = r.render(&scene, pose, 0).unwrap();
    (r, img)
}

/// Panorama column whose centre looks closest to `yaw`.
fn column_at(r: &Renderer, camera_yaw: f32, yaw: f32) -> u32 {
    let w = r.config().camera.width;
    (0..w)
        .min_by(|&a, &b| {
            let d = |c: u32| {
                let e = (r.column_yaw(camera_yaw, c).unwrap() - yaw).rem_euclid(TAU);
                e.min(TAU - e)
            };
            d(a).total_cmp(&d(b))
        })
        .unwrap()
}

/// Image row whose centre sees the ground (or a point) at slope `s`, the nearest.
fn row_at(r: &Renderer, s: f32) -> u32 {
    (0..r.config().camera.height)
        .min_by(|&a, &b| {
            (r.row_slope(a).unwrap() - s)
                .abs()
                .total_cmp(&(r.row_slope(b).unwrap() - s).abs())
        })
        .unwrap()
}

/// Rows seeing flat ground from `near` to `far` metres away (camera 1.5 m high).
fn band(r: &Renderer, near: f32, far: f32) -> std::ops::RangeInclusive<u32> {
    row_at(r, -1.5 / far)..=row_at(r, -1.5 / near)
}

fn is_sky(p: [u8; 3]) -> bool {
    p[2] > p[0] + 25 && p[2] > p[1] && p[2] > 150
}

fn is_water(p: [u8; 3]) -> bool {
    p[2] as i32 > p[0] as i32 + 45 && p[2] as i32 > p[1] as i32 + 20
}

/// Foliage (green dominant) or bark (dark, red ≥ blue).
fn is_tree(p: [u8; 3]) -> bool {
    (p[1] > p[0] && p[1] > p[2]) || (p.iter().all(|&v| v < 110) && p[0] >= p[2])
}

#[test]
fn same_inputs_render_identical_bytes() {
    let world = demo::demo_world(21, 500, true);
    let poses = demo::demo_viewpoints(&world, 4, 21);
    let forward = PanoramaConfig {
        camera: CameraIntrinsics {
            model: CameraModel::Forward { fov: 1.6 },
            width: 640,
            height: 128,
            ..CameraIntrinsics::default()
        },
        jitter: 0.03,
        ..PanoramaConfig::default()
    };
    for config in [PanoramaConfig::default(), forward] {
        let (a, b) = (Scene::new(&world).unwrap(), Scene::new(&world).unwrap());
        let (ra, rb) = (
            Renderer::new(config).unwrap(),
            Renderer::new(config).unwrap(),
        );
        for (k, &p) in poses.iter().enumerate() {
            let x = ra.render(&a, p, k as u64).unwrap();
            let y = rb.render(&b, p, k as u64).unwrap();
            assert!(x == y, "pose {p:?} renders differently");
        }
    }
}

#[test]
fn a_building_straight_ahead_hides_the_water_behind_it() {
    let mut world = flat_world(300, LandCover::Grass);
    fill(&mut world, 90..121, 110..191, LandCover::Water, 0); // 40–70 m ahead, ±40 m wide
    let without = world.clone();
    fill(&mut world, 80..86, 147..154, LandCover::Building, 12); // 30–35 m ahead, ±3 m
    // Left yaw π: the middle of the panorama looks east (+x).
    let pose = Pose::new(50.0, 150.0, PI);
    let (r, img) = render(&world, PanoramaConfig::default(), pose);
    let (_, bare) = render(&without, PanoramaConfig::default(), pose);
    let foot = row_at(&r, -1.5 / 30.0);
    let water_rows = band(&r, 40.0, 70.0);
    let count = |img: &Image, c: u32| {
        water_rows
            .clone()
            .filter(|&y| is_water(img.pixel(c, y)))
            .count()
    };
    // Columns looking at the building (±3 m at 30 m is ±5.7°).
    for deg in [-4.0f32, -2.0, 0.0, 2.0, 4.0] {
        let c = column_at(&r, pose.yaw, deg.to_radians());
        assert!(
            count(&bare, c) >= 3,
            "without the building water shows at {deg}°"
        );
        assert_eq!(
            count(&img, c),
            0,
            "water seen through the building at {deg}°"
        );
        for y in 0..foot {
            let p = img.pixel(c, y);
            assert!(
                !is_sky(p) && !is_water(p),
                "{deg}° row {y}: {p:?} is not building"
            );
        }
    }
    // Beside it the water shows.
    for deg in [-20.0f32, -12.0, 12.0, 20.0] {
        let c = column_at(&r, pose.yaw, deg.to_radians());
        assert!(count(&img, c) >= 3, "no water at {deg}°");
        assert!(is_sky(img.pixel(c, 0)));
    }
}

#[test]
fn sky_above_the_horizon_and_ground_below_for_both_cameras() {
    let world = flat_world(500, LandCover::Field);
    let forward = camera(CameraIntrinsics {
        model: CameraModel::Forward { fov: 1.2 },
        width: 400,
        height: 96,
        vertical_fov: 0.5,
        ..CameraIntrinsics::default()
    });
    for config in [PanoramaConfig::default(), forward] {
        let (r, img) = render(&world, config, Pose::new(250.0, 250.0, 1.0));
        for y in 0..img.height {
            let s = r.row_slope(y).unwrap();
            for x in (0..img.width).step_by(5) {
                let p = img.pixel(x, y);
                if s > 0.004 {
                    assert!(is_sky(p), "row {y} col {x}: {p:?} should be sky");
                } else if s < -0.012 {
                    // Fields: yellow to green, never blue.
                    assert!(
                        p[0] > p[2] + 20 && p[1] > p[2] + 20,
                        "row {y} col {x}: {p:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn a_tall_tree_occludes_the_building_behind_it() {
    let mut world = flat_world(200, LandCover::Grass);
    fill(&mut world, 100..111, 88..113, LandCover::Building, 15); // 50–60 m ahead, ±12 m
    let without = world.clone();
    fill(&mut world, 60..61, 100..101, LandCover::Tree, 20); // 10 m ahead
    let pose = Pose::new(50.0, 100.0, PI);
    for crowns in [true, false] {
        let style = SceneStyle {
            tree_crowns: crowns,
            ..SceneStyle::default()
        };
        let r = Renderer::new(PanoramaConfig::default()).unwrap();
        let img = r
            .render(&Scene::with_style(&world, &style).unwrap(), pose, 0)
            .unwrap();
        let bare = r
            .render(&Scene::with_style(&without, &style).unwrap(), pose, 0)
            .unwrap();
        let horizon = row_at(&r, 0.0);
        // The trunk (≥ 0.36 m radius at 10 m) covers ±2°; every row of those columns is tree.
        for deg in [-1.0f32, 0.0, 1.0] {
            let c = column_at(&r, pose.yaw, deg.to_radians());
            assert!(
                !is_tree(bare.pixel(c, horizon - 3)),
                "the building shows without the tree"
            );
            for y in 0..img.height {
                let p = img.pixel(c, y);
                assert!(
                    is_tree(p),
                    "crowns {crowns}, {deg}° row {y}: {p:?} is not tree"
                );
            }
        }
        // Beside the tree the building still shows.
        let c = column_at(&r, pose.yaw, 6f32.to_radians());
        assert_eq!(img.pixel(c, horizon - 3), bare.pixel(c, horizon - 3));
    }
}

#[test]
fn one_column_of_yaw_shifts_the_panorama_by_one_column() {
    let world = demo::demo_world(4, 600, false);
    let scene = Scene::new(&world).unwrap();
    let r = Renderer::new(PanoramaConfig::default()).unwrap();
    let w = r.config().camera.width as usize;
    for pose in demo::demo_viewpoints(&world, 3, 8) {
        let a = r.render(&scene, pose, 0).unwrap();
        // Column c of the turned frame looks where column c + 1 looked.
        let turned = Pose {
            yaw: pose.yaw - TAU / w as f32,
            ..pose
        };
        let b = r.render(&scene, turned, 0).unwrap();
        let same = |shift: usize| {
            (0..w)
                .filter(|&c| {
                    (0..a.height)
                        .all(|y| b.pixel(c as u32, y) == a.pixel(((c + shift) % w) as u32, y))
                })
                .count()
        };
        let (shifted, unshifted) = (same(1), same(0));
        assert!(
            shifted * 100 >= 99 * w,
            "{pose:?}: only {shifted} of {w} columns shifted"
        );
        assert!(
            unshifted * 2 < w,
            "{pose:?}: {unshifted} columns unchanged without the shift"
        );
    }
}

#[test]
fn column_yaws_follow_fitam_core_slice_layout() {
    let panorama = PolarConfig::default();
    let forward = PolarConfig {
        slice_width: PI / 20.0,
        camera: CameraModel::Forward { fov: 1.5 },
        ..PolarConfig::default()
    };
    for (polar, width) in [(panorama, 1536u32), (forward, 1440)] {
        let r = Renderer::new(camera(CameraIntrinsics {
            model: polar.camera,
            width,
            ..CameraIntrinsics::default()
        }))
        .unwrap();
        let layout = SliceLayout::new(&polar, width).unwrap();
        for camera_yaw in [0.0f32, 1.3, -2.9] {
            assert_eq!(r.left_yaw(camera_yaw), layout.left_yaw(camera_yaw));
            for c in 0..width {
                let yaw = r.column_yaw(camera_yaw, c).unwrap();
                // The one formula: bit for bit with the renderer's trigonometry, within float
                // error of the core's (libm) one.
                let u = c as f32 + 0.5;
                let std_offset = polar.camera.column_offset::<StdTrig>(width, u);
                assert_eq!(yaw, layout.left_yaw(camera_yaw) - std_offset);
                let expected = layout.left_yaw(camera_yaw) - layout.column_offset(c);
                assert!(
                    (yaw - expected).abs() < 2e-5,
                    "column {c}: {yaw} vs {expected}"
                );
                // Columns run clockwise from the left edge into slices of Δθ.
                let offset = (r.left_yaw(camera_yaw) - yaw).rem_euclid(TAU);
                let slice = ((offset / polar.slice_width) as usize).min(layout.slice_count() - 1);
                let boundary = (offset / polar.slice_width).fract();
                if boundary > 1e-3 && boundary < 1.0 - 1e-3 {
                    assert_eq!(Some(slice), layout.column_slice(c), "column {c}");
                }
            }
            assert_eq!(r.column_yaw(camera_yaw, width), None);
        }
    }
}

/// Fills the cells of polar bin (slice, bin) around `pose` with water and checks the water
/// shows in that slice's columns and nowhere else.
fn check_swath_lands_in_its_slice(
    polar: &PolarConfig,
    config: PanoramaConfig,
    pose: Pose,
    slice: usize,
    bin: usize,
) {
    let mut world = flat_world(300, LandCover::Grass);
    let geometry = PolarGeometry::new(polar, 1.0).unwrap();
    let layout = SliceLayout::new(polar, config.camera.width).unwrap();
    let origin = CellIndex::new(pose.x as i32, pose.y as i32);
    let swath = geometry
        .swath(origin, layout.left_yaw(pose.yaw), slice, bin)
        .unwrap();
    for cell in swath.cells() {
        world.cover[cell.y as usize * 300 + cell.x as usize] = LandCover::Water;
    }
    let (r, img) = render(&world, config, pose);
    let rows = band(&r, polar.range_edges[bin], polar.range_edges[bin + 1]);
    let wet: Vec<u32> = (0..img.width)
        .filter(|&c| rows.clone().any(|y| is_water(img.pixel(c, y))))
        .collect();
    let cols = layout.slice_columns(slice).unwrap();
    // Cells whose centres lie inside the wedge stick out of it by up to half a diagonal
    // (0.71 m) at the bin's inner edge: that angle in this slice's columns, plus one.
    let per_column = polar.slice_width / cols.len() as f32;
    let margin = ((0.71 / polar.range_edges[bin]) / per_column).ceil() as i64 + 1;
    let w = config.camera.width as i64;
    for &c in &wet {
        // Distance to the slice's columns (around the seam for a panorama).
        let gap = |c: i64| {
            (cols.start as i64 - c)
                .max(c - (cols.end as i64 - 1))
                .max(0)
        };
        let gap = match config.camera.model {
            CameraModel::Panorama => gap(c as i64).min(gap(c as i64 - w)).min(gap(c as i64 + w)),
            CameraModel::Forward { .. } => gap(c as i64),
        };
        assert!(
            gap <= margin,
            "water in column {c}, slice {slice} has columns {cols:?}"
        );
    }
    let inside = cols.clone().filter(|c| wet.contains(c)).count();
    assert!(
        inside * 10 >= cols.len() * 9,
        "water in {inside} of the slice's {} columns",
        cols.len()
    );
}

#[test]
fn a_polar_bin_filled_with_water_appears_in_its_slice() {
    let polar = PolarConfig::default();
    let config = PanoramaConfig::default();
    for (yaw, slice, bin) in [(0.3f32, 5usize, 1usize), (-2.0, 17, 0), (2.5, 31, 2)] {
        check_swath_lands_in_its_slice(&polar, config, Pose::new(150.0, 150.0, yaw), slice, bin);
    }
    let forward = PolarConfig {
        slice_width: PI / 16.0,
        camera: CameraModel::Forward { fov: 1.5 },
        ..PolarConfig::default()
    };
    let config = camera(CameraIntrinsics {
        model: forward.camera,
        width: 960,
        ..CameraIntrinsics::default()
    });
    for (yaw, slice, bin) in [(0.3f32, 1usize, 1usize), (2.0, 6, 2)] {
        check_swath_lands_in_its_slice(&forward, config, Pose::new(150.0, 150.0, yaw), slice, bin);
    }
}

#[test]
fn ground_classes_have_distinct_mean_colours_in_their_slices() {
    // The eight ground classes: the first eight ids, Road … Water.
    let classes: [LandCover; 8] = LandCover::ALL[..8].try_into().unwrap();
    // Slice i of the panorama (left yaw 0) looks over ground of class i mod 8.
    let polar = PolarConfig::default();
    let mut world = flat_world(400, LandCover::Grass);
    let (cx, cy) = (200.0f32, 200.0f32);
    for y in 0..400 {
        for x in 0..400 {
            let offset = (-(y as f32 - cy).atan2(x as f32 - cx)).rem_euclid(TAU);
            let slice = (offset / polar.slice_width) as usize % 32;
            world.cover[y * 400 + x] = classes[slice % 8];
        }
    }
    let (r, img) = render(&world, PanoramaConfig::default(), Pose::new(cx, cy, 0.0));
    let layout = SliceLayout::new(&polar, img.width).unwrap();
    // Mean colour of the 25–100 m ground band, away from the slice edges.
    let rows = band(&r, 25.0, 100.0);
    let mean = |slice: usize| -> [f32; 3] {
        let cols = layout.slice_columns(slice).unwrap();
        let mut sum = [0.0f32; 3];
        let mut n = 0.0;
        for c in cols.start + 6..cols.end - 6 {
            for y in rows.clone() {
                let p = img.pixel(c, y);
                for k in 0..3 {
                    sum[k] += p[k] as f32;
                }
                n += 1.0;
            }
        }
        sum.map(|v| v / n)
    };
    let means: Vec<[f32; 3]> = (0..32).map(mean).collect();
    let dist =
        |a: [f32; 3], b: [f32; 3]| ((0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>()).sqrt();
    for i in 0..32 {
        for j in 0..32 {
            if i % 8 != j % 8 {
                let d = dist(means[i], means[j]);
                assert!(
                    d >= 15.0,
                    "{:?} (slice {i}, {:?}) and {:?} (slice {j}, {:?}): {d}",
                    classes[i % 8],
                    means[i],
                    classes[j % 8],
                    means[j]
                );
            }
        }
    }
}

#[test]
fn a_hill_in_front_raises_the_horizon_and_hides_what_is_behind_it() {
    let size = 400;
    let mut world = flat_world(size, LandCover::Grass);
    fill(&mut world, 350..360, 190..211, LandCover::Building, 12); // 250 m east
    let hill = |x: usize, y: usize| {
        let (dx, dy) = (x as f32 - 200.0, y as f32 - 200.0); // 100 m east of the camera
        6.0 * (-(dx * dx + dy * dy) / (2.0 * 20.0 * 20.0)).exp()
    };
    let mut hilly = world.clone();
    hilly.elevation = Some((0..size * size).map(|i| hill(i % size, i / size)).collect());
    let no_building = |w: &World| {
        let mut w = w.clone();
        fill(&mut w, 350..360, 190..211, LandCover::Grass, 0);
        w
    };
    let pose = Pose::new(100.0, 200.0, PI); // middle column looks east
    let config = PanoramaConfig::default();
    let (r, flat_img) = render(&world, config, pose);
    let (_, flat_bare) = render(&no_building(&world), config, pose);
    let (_, hill_img) = render(&hilly, config, pose);
    let (_, hill_bare) = render(&no_building(&hilly), config, pose);
    let first_non_sky =
        |img: &Image, c: u32| (0..img.height).find(|&y| !is_sky(img.pixel(c, y))).unwrap();
    let east = column_at(&r, pose.yaw, 0.0);
    let west = column_at(&r, pose.yaw, PI);
    // On flat ground the building shows above the horizon; behind the hill it does not.
    assert_ne!(
        flat_img.crop_columns(east - 3..east + 4),
        flat_bare.crop_columns(east - 3..east + 4)
    );
    assert_eq!(
        hill_img.crop_columns(east - 3..east + 4),
        hill_bare.crop_columns(east - 3..east + 4)
    );
    // The hill's crest (6 m at 100 m: slope 0.045) stands well above the flat horizon.
    let crest = first_non_sky(&hill_bare, east);
    assert!(
        crest + 10 <= first_non_sky(&hill_bare, west),
        "crest row {crest}"
    );
    assert!(crest <= row_at(&r, 0.04), "crest row {crest}");
    assert_eq!(
        first_non_sky(&flat_bare, west),
        first_non_sky(&hill_bare, west)
    );
}

#[test]
fn crowns_leave_the_view_under_them_open() {
    // A row of tall trees 3 m to either side of the line of sight; their crowns meet over it.
    let mut world = flat_world(200, LandCover::Grass);
    for x in (70..92).step_by(3) {
        fill(&mut world, x..x + 1, 97..98, LandCover::Tree, 20);
        fill(&mut world, x..x + 1, 103..104, LandCover::Tree, 20);
    }
    let without = world.clone();
    fill(&mut world, 120..126, 95..106, LandCover::Building, 4); // 70 m ahead, below the crowns
    let pose = Pose::new(50.0, 100.0, PI);
    let config = camera(CameraIntrinsics {
        vertical_fov: 40f32.to_radians(),
        pitch: 8f32.to_radians(),
        height: 128,
        ..CameraIntrinsics::default()
    });
    let (r, img) = render(&world, config, pose);
    let (_, bare) = render(&without, config, pose);
    let c = column_at(&r, pose.yaw, 0.0);
    // Under the crowns, at eye level: the building (slopes −0.02 … 0.035 at 70 m).
    let eye_rows = row_at(&r, 0.03)..=row_at(&r, -0.015);
    let differ = eye_rows
        .clone()
        .filter(|&y| img.pixel(c, y) != bare.pixel(c, y))
        .count();
    assert!(
        differ * 10 >= eye_rows.count() * 9,
        "building hidden under the crowns: {differ}"
    );
    // Overhead: foliage (the crown underside between 20 m and 41 m ahead).
    for y in row_at(&r, 0.3)..=row_at(&r, 0.15) {
        let p = img.pixel(c, y);
        assert!(is_tree(p) && !is_sky(p), "row {y}: {p:?}");
    }
    // Without crowns that is sky.
    let style = SceneStyle {
        tree_crowns: false,
        ..SceneStyle::default()
    };
    let poles = r
        .render(&Scene::with_style(&world, &style).unwrap(), pose, 0)
        .unwrap();
    assert!(is_sky(poles.pixel(c, row_at(&r, 0.2))));
}

#[test]
fn writes_a_demo_png() {
    let world = demo::demo_world(7, 1000, true);
    let scene = Scene::new(&world).unwrap();
    let r = Renderer::new(PanoramaConfig::default()).unwrap();
    // On the road north of the village, and on a field by a forest and a lake.
    let poses = [Pose::new(527.0, 345.0, 1.2), Pose::new(300.0, 600.0, 0.0)];
    let mut sheet = Image::new(r.config().camera.width / 2, 0);
    for p in poses {
        let img = r.render(&scene, p, 0).unwrap();
        // Two halves of 180° each, rows doubled for viewing.
        for half in 0..2 {
            let part = img.crop_columns(half * sheet.width..(half + 1) * sheet.width);
            for y in 0..part.height as usize {
                let row = &part.rgb[3 * y * part.width as usize..3 * (y + 1) * part.width as usize];
                for _ in 0..2 {
                    sheet.rgb.extend_from_slice(row);
                    sheet.height += 1;
                }
            }
        }
    }
    let path = std::env::temp_dir().join("fitam_render_demo.png");
    sheet.save_png(&path).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > 10_000);
}
