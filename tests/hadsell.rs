//! The Hadsell et al. spatial-label baseline: footline geometry against the renderer on flat
//! and sloped ground, patch labels against a plain computation, the shadow rule, seeded
//! training on a colour rule, the most-recent policy's plumbing, and typed errors.

use std::sync::Arc;

use fitam::experiment::predictors::hadsell::camera_of;
use fitam_core::CellIndex;
use fitam_core::camera::{CameraIntrinsics, CameraModel, CameraRows, StdTrig};
use fitam_learn::baselines::hadsell::{
    CameraError, HadsellConfig, HadsellError, PatchDataset, PatchLayout, SpatialLabelUpdate,
    build_dataset, dilated_obstacles, label_patches, train_net,
};
use fitam_learn::drivelog::{DriveLog, LoggedFrame, ObservedMap, RgbImage};
use fitam_runtime::model::{IMAGENET_MEAN, IMAGENET_STD};
use fitam_sim::eval::{self, EvalConfig, FrameContext, MostRecentFarField, Policy, PredictError};
use fitam_sim::render::{PanoramaConfig, Renderer, Scene};
use fitam_sim::world::{LandCover, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn camera() -> CameraIntrinsics {
    camera_of(&PanoramaConfig::default()).unwrap()
}

/// The camera's vertical model as the baseline evaluates it.
fn rows() -> CameraRows {
    camera().rows::<StdTrig>()
}

fn layout() -> PatchLayout {
    PatchLayout::new(camera(), &HadsellConfig::default()).unwrap()
}

#[test]
fn footlines_are_log_spaced_and_the_bands_shrink_with_range() {
    let cfg = HadsellConfig::default();
    let d = cfg.footline_ranges();
    let expected = [25.0, 31.498, 39.685, 50.0, 62.996, 79.370, 100.0];
    for (a, b) in d.iter().zip(expected) {
        assert!((a - b).abs() < 1e-2, "{d:?}");
    }
    let e = cfg.range_edges();
    assert_eq!(e.len(), 8);
    assert!(
        (e[0] - 24.0).abs() < 1e-4 && (e[7] - 101.0).abs() < 1e-4,
        "{e:?}"
    );
    let l = layout();
    let bands = l.bands();
    assert_eq!(bands.len(), 7);
    for w in bands.windows(2) {
        assert!(w[1].rows < w[0].rows && w[1].patches > w[0].patches);
        assert!(
            w[1].footline_row < w[0].footline_row,
            "farther footlines lie higher"
        );
    }
    assert_eq!(l.yaw_bins(), bands[0].patches);
    assert_eq!(
        l.sites().len(),
        bands.iter().map(|b| b.patches).sum::<usize>()
    );
    // Every polar bin the update reads has a patch.
    for j in 0..l.yaw_bins() {
        for b in 0..7 {
            let s = l.first_site(j, b).unwrap();
            assert_eq!((l.sites()[s].yaw_bin, l.sites()[s].band), (j, b));
        }
    }
}

#[test]
fn the_flat_ground_row_of_a_range_projects_back_to_it_and_matches_the_renderer() {
    let cam = rows();
    let renderer = Renderer::new(PanoramaConfig::default()).unwrap();
    for r in 0..camera().height {
        // The same intrinsics and maths: bit for bit.
        let a = renderer.row_slope(r).unwrap();
        let b = cam.slope_of_row(r as f32 + 0.5);
        assert_eq!(a, b, "row {r}: renderer {a}, camera {b}");
    }
    for d in HadsellConfig::default().footline_ranges() {
        let y = cam.flat_ground_row(d).unwrap();
        let back = cam.flat_ground_range(y).unwrap();
        assert!((back - d).abs() < 1e-3 * d, "{d} m → row {y} → {back} m");
    }
    assert!(
        cam.flat_ground_range(0.0).is_none(),
        "the top row looks above the horizon"
    );
    assert_eq!(cam.flat_ground_row(-3.0).unwrap_err().field, "range");
}

/// Grass with a band of water 45–55 m east of the camera at (50, 100); `grade` > 0 raises the
/// ground from 10 m east of the camera on.
fn stripe_world(grade: f32) -> World {
    let mut w = World::filled(200, 200, 1.0, LandCover::Grass);
    for y in 80..120 {
        for x in 95..=105 {
            w.set_cover(CellIndex::new(x, y), LandCover::Water);
        }
    }
    if grade > 0.0 {
        w.elevation = Some(
            (0..w.cell_count())
                .map(|i| grade * ((i % w.width) as f32 - 60.0).max(0.0))
                .collect(),
        );
    }
    w
}

/// Where the ray of slope `t` from 1.5 m above (50, 100) meets the ground of `stripe_world`.
fn ground_hit(grade: f32, t: f32) -> f32 {
    let mut s = 0.0f32;
    while s < 1000.0 {
        let ground = grade * (s - 10.0).max(0.0);
        if 1.5 + t * s <= ground {
            return s;
        }
        s += 0.01;
    }
    f32::INFINITY
}

#[test]
fn on_flat_ground_the_50_m_footline_shows_what_lies_50_m_away_and_on_a_slope_it_does_not() {
    let cam = rows();
    let renderer = Renderer::new(PanoramaConfig::default()).unwrap();
    let y = cam.flat_ground_row(50.0).unwrap();
    let row = y.floor() as u32;
    let t = renderer.row_slope(row).unwrap();
    let is_water = |grade: f32| {
        let world = stripe_world(grade);
        let scene = Scene::new(&world).unwrap();
        let img = renderer
            .render(&scene, fitam_core::Pose::new(50.0, 100.0, 0.0), 0)
            .unwrap();
        // Column 0 looks (almost) due east.
        let px = &img.rgb[(row as usize * img.width as usize) * 3..][..3];
        px[2] as i32 > px[1] as i32
    };
    assert!((ground_hit(0.0, t) - 50.0).abs() < 3.0);
    assert!(
        is_water(0.0),
        "flat ground: the 50 m footline sees the water 45–55 m away"
    );
    let grade = 0.05;
    let seen = ground_hit(grade, t);
    assert!(
        seen < 30.0,
        "on a 5 % slope the 50 m footline sees the ground {seen} m away"
    );
    assert!(
        !is_water(grade),
        "on a slope the 50 m footline sees grass short of the water"
    );
}

/// A seeded observed map with unobserved, impassable and traversable cells.
fn random_map(seed: u64) -> ObservedMap {
    let (w, h) = (260, 240);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cost = (0..w * h)
        .map(|_| match rng.random_range(0..10) {
            0 | 1 => f32::NAN,
            2 => f32::INFINITY,
            _ => rng.random_range(0.2..10.0),
        })
        .collect();
    ObservedMap {
        width: w,
        height: h,
        resolution: 1.0,
        origin: CellIndex::new(-20, -10),
        cost,
        cover: None,
        cover_names: Vec::new(),
    }
}

#[test]
fn patch_labels_equal_a_plain_computation() {
    let l = layout();
    let map = random_map(3);
    for radius in [0usize, 1, 2] {
        let obstacles = dilated_obstacles(&map, radius);
        for &(x, y, yaw) in &[
            (100.0f32, 110.0f32, 0.3f32),
            (30.0, 20.0, -2.0),
            (210.0, 200.0, 5.9),
        ] {
            let got = label_patches(&l, &map, &obstacles, x, y, yaw);
            assert_eq!(got.len(), l.sites().len());
            let mut seen = [0usize; 3];
            for (s, g) in l.sites().iter().zip(&got) {
                let d = l.bands()[s.band].range_m;
                let a = yaw - s.yaw_offset;
                let (px, py) = (x + d * a.cos(), y + d * a.sin());
                let (cx, cy) = ((px + 0.5).floor() as i32, (py + 0.5).floor() as i32);
                let (ix, iy) = (cx - map.origin.x, cy - map.origin.y);
                let inside = |ix: i32, iy: i32| {
                    ix >= 0 && iy >= 0 && (ix as usize) < map.width && (iy as usize) < map.height
                };
                let expected = if !inside(ix, iy)
                    || map.cost[iy as usize * map.width + ix as usize].is_nan()
                {
                    None
                } else {
                    let r = radius as i32;
                    let mut obstacle = false;
                    for dy in -r..=r {
                        for dx in -r..=r {
                            if dx.abs() + dy.abs() <= r
                                && inside(ix + dx, iy + dy)
                                && map.cost[(iy + dy) as usize * map.width + (ix + dx) as usize]
                                    == f32::INFINITY
                            {
                                obstacle = true;
                            }
                        }
                    }
                    Some(obstacle)
                };
                assert_eq!(
                    *g, expected,
                    "site {s:?} at ({x}, {y}, {yaw}), radius {radius}"
                );
                seen[match g {
                    None => 0,
                    Some(false) => 1,
                    Some(true) => 2,
                }] += 1;
            }
            if (x, y) == (100.0, 110.0) {
                assert!(
                    seen.iter().all(|&n| n > 0),
                    "every outcome occurs: {seen:?}"
                );
            }
        }
    }
}

#[test]
fn nothing_is_written_behind_the_first_obstacle_nor_on_local_cells() {
    let cfg = HadsellConfig::default();
    let l = layout();
    let update = SpatialLabelUpdate::new(&l, &cfg, 1.0).unwrap();
    let g = update.geometry();
    let robot = CellIndex::new(500, 400);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for trial in 0..4 {
        let left_yaw = rng.random_range(0.0..std::f32::consts::TAU);
        // Per yaw bin: None (no patch) or obstacle / free verdicts per band.
        let verdicts: Vec<Vec<Option<bool>>> = (0..l.yaw_bins())
            .map(|_| {
                (0..7)
                    .map(|_| match rng.random_range(0..6) {
                        0 => None,
                        1 => Some(true),
                        _ => Some(false),
                    })
                    .collect()
            })
            .collect();
        let local_radius = 20.0 + 15.0 * trial as f32;
        let is_local = |c: CellIndex| {
            let (dx, dy) = ((c.x - robot.x) as f32, (c.y - robot.y) as f32);
            (dx * dx + dy * dy).sqrt() < local_radius || (c.x + c.y) % 7 == 0
        };
        let mut out = Vec::new();
        update
            .writes(
                robot,
                left_yaw,
                &|j, b| verdicts[j][b],
                1.0,
                &is_local,
                &mut out,
            )
            .unwrap();
        assert!(
            out.iter().all(|&(c, _)| !is_local(c)),
            "a local cell was written"
        );
        let written: std::collections::HashMap<CellIndex, f32> = out.iter().copied().collect();
        assert_eq!(written.len(), out.len(), "polar bins partition the ring");
        for (j, per_band) in verdicts.iter().enumerate() {
            let shadow_from = per_band.iter().position(|v| *v == Some(true));
            for (b, v) in per_band.iter().enumerate() {
                let swath = g.swath(robot, left_yaw, j, b).unwrap();
                for c in swath.cells() {
                    let w = written.get(&c).copied();
                    if is_local(c) {
                        assert_eq!(w, None);
                        continue;
                    }
                    let expected = match (v, shadow_from) {
                        (_, Some(s)) if b > s => None,
                        (None, _) => None,
                        (Some(true), _) => Some(2.0),
                        (Some(false), _) => Some(1.0),
                    };
                    assert_eq!(w, expected, "yaw bin {j}, band {b}, cell {c:?}");
                }
            }
        }
    }
}

/// Patches whose colour says the class: obstacles reddish, free ground greenish, with noise.
fn colour_patches(n: usize, seed: u64) -> PatchDataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (rows, cols) = (10, 20);
    let mut data = Vec::with_capacity(n * rows * cols * 3);
    let mut labels = Vec::with_capacity(n);
    for i in 0..n {
        let obstacle = i % 2 == 0;
        let base: [f32; 3] = if obstacle {
            [0.55, 0.35, 0.3]
        } else {
            [0.35, 0.55, 0.3]
        };
        let shade = rng.random_range(0.7..1.3f32);
        for _ in 0..rows * cols {
            for c in 0..3 {
                let v = (base[c] * shade + rng.random_range(-0.15..0.15f32)).clamp(0.0, 1.0);
                data.push((v - IMAGENET_MEAN[c]) / IMAGENET_STD[c]);
            }
        }
        labels.push(obstacle as u8);
    }
    PatchDataset::new(rows, cols, data, labels).unwrap()
}

/// The patch CNN equals the same layers written with candle's own NCHW `conv2d` and
/// `max_pool2d` (PyTorch's semantics, its "same" padding of an even kernel: 2 before, 3 after).
#[test]
fn the_patch_net_equals_candles_convolutions_in_pytorch_layout() {
    use candle_core::{D, Device, Tensor};
    let (rows, cols, n) = (10, 20, 7);
    let net = fitam_learn::baselines::hadsell::SpatialLabelNet::init(rows, cols, 3).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let data: Vec<f32> = (0..n * rows * cols * 3)
        .map(|_| rng.random_range(-2.0..2.0f32))
        .collect();
    let x = Tensor::from_slice(&data, (n, rows, cols, 3), &Device::Cpu).unwrap();
    let ours = net.logits(&x).unwrap().to_vec2::<f32>().unwrap();

    let t = net.tensors();
    let y = x
        .permute((0, 3, 1, 2))
        .unwrap()
        .pad_with_zeros(2, 2, 3)
        .unwrap()
        .pad_with_zeros(3, 2, 3)
        .unwrap()
        .contiguous()
        .unwrap()
        .conv2d(&t[0], 0, 1, 1, 1)
        .unwrap()
        .broadcast_add(&t[1].reshape((1, 16, 1, 1)).unwrap())
        .unwrap()
        .max_pool2d(2)
        .unwrap()
        .conv2d(&t[2], 0, 1, 1, 1)
        .unwrap()
        .broadcast_add(&t[3].reshape((1, 64, 1, 1)).unwrap())
        .unwrap()
        .flatten_from(1)
        .unwrap();
    let reference = y
        .matmul(&t[4].t().unwrap())
        .unwrap()
        .broadcast_add(&t[5].reshape((1, 2)).unwrap())
        .unwrap();
    assert_eq!(reference.dims(), [n, 2]);
    let diff = (Tensor::new(ours.concat(), &Device::Cpu).unwrap()
        - reference.flatten_all().unwrap())
    .unwrap()
    .abs()
    .unwrap()
    .max(D::Minus1)
    .unwrap()
    .to_scalar::<f32>()
    .unwrap();
    assert!(diff < 1e-4, "max |ours − candle| = {diff}");
}

#[test]
fn training_is_seeded_and_learns_a_colour_rule() {
    let ds = colour_patches(320, 1);
    let cfg = HadsellConfig {
        max_epochs: 4,
        batch_size: 64,
        ..HadsellConfig::default()
    };
    let (a, report) = train_net(&ds, &cfg, false).unwrap();
    let (b, _) = train_net(&ds, &cfg, false).unwrap();
    for (x, y) in a.tensors().iter().zip(b.tensors()) {
        let (x, y) = (
            x.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            y.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        );
        assert_eq!(x, y, "the same seed gives the same weights");
    }
    assert!(report.val_accuracy > 0.9, "{report:?}");
    let test = colour_patches(200, 2);
    let p = a.obstacle_probability(&test.data).unwrap();
    let correct = p
        .iter()
        .zip(&test.labels)
        .filter(|&(&p, &l)| (p > 0.5) == (l == 1))
        .count();
    assert!(correct >= 190, "{correct} of 200 held-out patches right");
    let (c, _) = train_net(
        &ds,
        &HadsellConfig {
            seed: 5,
            ..cfg.clone()
        },
        false,
    )
    .unwrap();
    let first = |n: &fitam_learn::baselines::hadsell::SpatialLabelNet| {
        n.tensors()[0]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
    };
    assert_ne!(first(&a), first(&c), "another seed, other weights");
}

#[test]
fn bad_input_gives_typed_errors() {
    let bad = |f: fn(&mut HadsellConfig)| {
        let mut c = HadsellConfig::default();
        f(&mut c);
        c.validate()
    };
    assert!(matches!(
        bad(|c| c.footlines = 1),
        Err(HadsellError::Config {
            field: "footlines",
            ..
        })
    ));
    assert!(matches!(
        bad(|c| c.patch_rows = 11),
        Err(HadsellError::Config {
            field: "patch_rows",
            ..
        })
    ));
    assert!(matches!(
        bad(|c| c.max_range_m = 10.0),
        Err(HadsellError::Config {
            field: "max_range_m",
            ..
        })
    ));
    assert!(matches!(
        bad(|c| c.obstacle_cost = f32::INFINITY),
        Err(HadsellError::Config { .. })
    ));
    assert!(matches!(
        bad(|c| c.validation_fraction = 1.0),
        Err(HadsellError::Config { .. })
    ));
    // A camera pitched up so far that the near bands fall below the image.
    let up = CameraIntrinsics {
        pitch: 3f32.to_radians(),
        ..camera()
    };
    assert!(matches!(
        PatchLayout::new(up, &HadsellConfig::default()),
        Err(HadsellError::Camera(_))
    ));
    let nan = CameraIntrinsics {
        camera_height: f32::NAN,
        ..camera()
    };
    assert!(matches!(
        PatchLayout::new(nan, &HadsellConfig::default()),
        Err(HadsellError::Camera(CameraError::Invalid { .. }))
    ));
    let forward = CameraIntrinsics {
        model: CameraModel::Forward { fov: 1.5 },
        ..camera()
    };
    assert!(matches!(
        PatchLayout::new(forward, &HadsellConfig::default()),
        Err(HadsellError::Camera(CameraError::NotPanorama(_)))
    ));
    let l = layout();
    let small = RgbImage::new(64, 64, vec![0; 64 * 64 * 3]).unwrap();
    assert!(matches!(
        l.extract(&small, 0, &mut Vec::new()),
        Err(HadsellError::Input(_))
    ));
    let img = RgbImage::new(1024, 64, vec![0; 1024 * 64 * 3]).unwrap();
    assert!(matches!(
        l.extract(&img, usize::MAX, &mut Vec::new()),
        Err(HadsellError::Input(_))
    ));
    assert!(matches!(
        PatchDataset::new(10, 20, vec![0.0; 5], vec![0]),
        Err(HadsellError::Data(_))
    ));
    // One class only.
    let one = PatchDataset::new(10, 20, vec![0.0; 600 * 4], vec![1; 4]).unwrap();
    assert!(matches!(
        train_net(&one, &HadsellConfig::default(), false),
        Err(HadsellError::Data(_))
    ));
    let net = fitam_learn::baselines::hadsell::SpatialLabelNet::init(10, 20, 0).unwrap();
    assert!(matches!(
        net.obstacle_probability(&[]),
        Err(HadsellError::Input(_))
    ));
    assert!(fitam_learn::baselines::hadsell::SpatialLabelNet::init(9, 20, 0).is_err());
    // A drive without obstacles has no obstacle class.
    let mut map = random_map(4);
    for c in &mut map.cost {
        if c.is_infinite() {
            *c = 1.0;
        }
    }
    let log = DriveLog {
        frames: vec![LoggedFrame {
            x: 120.0,
            y: 110.0,
            left_yaw: 0.0,
            time_s: 0.0,
            image: img,
        }],
        map,
        camera: None,
    };
    assert!(matches!(
        build_dataset(&log, &l, &HadsellConfig::default()),
        Err(HadsellError::Data(_))
    ));
    // A frame of the wrong size.
    let mut log = log;
    log.map = random_map(4);
    log.frames[0].image = small;
    assert!(matches!(
        build_dataset(&log, &l, &HadsellConfig::default()),
        Err(HadsellError::Input(_))
    ));
}

/// A most-recent method that writes `cost` everywhere in the 100 m disk, local cells included
/// (the trial must drop those).
struct Blanket(f32);

impl MostRecentFarField for Blanket {
    fn name(&self) -> &str {
        "blanket"
    }

    fn observe(
        &self,
        ctx: &FrameContext<'_>,
        _is_local: &dyn Fn(CellIndex) -> bool,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), PredictError> {
        out.clear();
        for dy in -100..=100 {
            for dx in -100..=100 {
                if dx * dx + dy * dy <= 100 * 100 {
                    out.push((ctx.robot.offset(dx, dy), self.0));
                }
            }
        }
        Ok(())
    }
}

#[test]
fn most_recent_writes_of_the_unknown_cost_change_nothing_and_never_touch_local_cells() {
    let mut cfg = EvalConfig {
        worlds: 1,
        world: fitam_sim::worldgen::WorldConfig::square(300.0, 5),
        ..EvalConfig::default()
    };
    cfg.queries.count = 2;
    cfg.queries.min_distance_m = 120.0;
    let worlds = eval::prepare_worlds(&cfg).unwrap();
    let unknown = cfg.trial.fitam.fusion.unknown_cost;
    let policies = vec![
        Policy::NoFarField,
        Policy::MostRecent(Arc::new(Blanket(unknown))),
        // Writing the cheapest cost over local cells would shortcut obstacles if it were kept;
        // the trial drops such writes, so every move stays on locally observed cells.
        Policy::MostRecent(Arc::new(Blanket(0.2))),
    ];
    let (records, outcomes) = eval::run_trials(&cfg, &worlds, &policies, &|| ()).unwrap();
    for q in 0..2 {
        let (a, b) = (&outcomes[3 * q], &outcomes[3 * q + 1]);
        assert_eq!(a, b, "writing the unknown cost is no information");
        assert_eq!(a.path, b.path);
        let c = &records[3 * q + 2];
        assert!(c.cost_s.is_finite(), "{c:?}");
        for cell in &outcomes[3 * q + 2].path {
            assert!(worlds[0].world.cost_at(*cell).unwrap().is_finite());
        }
    }
}
