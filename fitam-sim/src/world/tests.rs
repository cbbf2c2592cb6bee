use std::fs;

use super::io::elevation_quantisation;
use super::*;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fitam-world-unit-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

fn sample_world() -> World {
    let mut w = World::filled(7, 5, 2.0, LandCover::Field);
    for (i, c) in LandCover::ALL.iter().enumerate() {
        w.cover[i] = *c;
        w.object_height[i] = (i * 3) as u8;
    }
    w.elevation = Some(
        (0..35)
            .map(|i| -3.0 + i as f32 * ELEVATION_STEP_M * 7.0)
            .collect(),
    );
    w
}

#[test]
fn summary_counts_and_fractions() {
    let mut w = World::filled(10, 10, 1.0, LandCover::Grass);
    for i in 0..25 {
        w.cover[i] = LandCover::Forest;
    }
    let s = w.summary();
    assert_eq!(s.counts[LandCover::Forest as usize], 25);
    assert_eq!(s.fraction(LandCover::Forest), 0.25);
    assert_eq!(s.fraction_of(&[LandCover::Forest, LandCover::Grass]), 1.0);
    assert!(s.to_string().contains("forest"));
    assert_eq!(s.elevation_range, None);
}

#[test]
fn validate_catches_inconsistent_worlds() {
    let mut w = World::filled(4, 4, 1.0, LandCover::Road);
    assert!(w.validate().is_ok());
    w.object_height.pop();
    assert!(matches!(w.validate(), Err(WorldError::InvalidWorld(_))));
    let mut w = World::filled(4, 4, 0.0, LandCover::Road);
    assert!(w.validate().is_err());
    w.resolution = 1.0;
    w.elevation = Some(vec![f32::NAN; 16]);
    assert!(w.validate().unwrap_err().to_string().contains("elevation"));
}

#[test]
fn elevation_quantisation_is_exact_on_the_grid_and_close_elsewhere() {
    let (o, s) = elevation_quantisation(&[-3.0, 10.0, 250.0]);
    assert_eq!((o, s), (-3.0, ELEVATION_STEP_M));
    // 258 m > 65535 steps of 1/256 m: the next power of two.
    let (o, s) = elevation_quantisation(&[-3.0, 255.0]);
    assert_eq!((o, s), (-3.0, 2.0 * ELEVATION_STEP_M));
    // A 1000 m span needs a coarser, power-of-two scale.
    let (o, s) = elevation_quantisation(&[0.0, 1000.0]);
    assert_eq!(o, 0.0);
    assert_eq!(s, 4.0 * ELEVATION_STEP_M);
    assert!(1000.0 / s <= 65535.0);

    let dir = tmp("elev");
    let mut w = World::filled(3, 2, 1.0, LandCover::Grass);
    w.elevation = Some(vec![0.1, 0.2, 0.3, 1.0, 2.5, -0.7]);
    save(&w, &dir).unwrap();
    let back = load(&dir).unwrap();
    for (a, b) in back
        .elevation
        .unwrap()
        .iter()
        .zip(w.elevation.as_ref().unwrap())
    {
        assert!((a - b).abs() <= ELEVATION_STEP_M / 2.0, "{a} vs {b}");
    }
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn round_trip_of_every_class_and_orientation() {
    let w = sample_world();
    let dir = tmp("all");
    save(&w, &dir).unwrap();
    assert_eq!(load(&dir).unwrap(), w);
    // PNG row 0 is the northern row: cell (0, 4) is the first pixel.
    let img = image::open(dir.join(COVER_FILE)).unwrap().into_luma8();
    assert_eq!(img.get_pixel(0, 0).0[0], w.cover[4 * 7] as u8);
    assert_eq!(img.get_pixel(0, 4).0[0], w.cover[0] as u8);
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn load_reports_unknown_ids_and_pixel_formats_with_the_file() {
    let w = sample_world();
    let dir = tmp("bad");
    save(&w, &dir).unwrap();
    // An id of 200 at PNG pixel (5, 1) = world cell (5, 3).
    let mut img = image::open(dir.join(COVER_FILE)).unwrap().into_luma8();
    img.put_pixel(5, 1, image::Luma([200]));
    img.save(dir.join(COVER_FILE)).unwrap();
    match load(&dir) {
        Err(WorldError::UnknownClass {
            id,
            x,
            y,
            row,
            path,
        }) => {
            assert_eq!((id, x, y, row), (200, 5, 3, 1));
            assert!(path.ends_with(COVER_FILE));
        }
        other => panic!("expected UnknownClass, got {other:?}"),
    }
    // An RGB heights.png.
    save(&w, &dir).unwrap();
    image::RgbImage::new(7, 5)
        .save(dir.join(HEIGHTS_FILE))
        .unwrap();
    let err = load(&dir).unwrap_err();
    assert!(matches!(err, WorldError::PixelFormat { .. }), "{err:?}");
    assert!(err.to_string().contains(HEIGHTS_FILE), "{err}");
    // An 8-bit elevation.png where 16-bit is required.
    save(&w, &dir).unwrap();
    image::GrayImage::new(7, 5)
        .save(dir.join(ELEVATION_FILE))
        .unwrap();
    let err = load(&dir).unwrap_err();
    assert!(matches!(err, WorldError::PixelFormat { .. }), "{err:?}");
    // Wrong size of heights.png.
    save(&w, &dir).unwrap();
    image::GrayImage::new(7, 6)
        .save(dir.join(HEIGHTS_FILE))
        .unwrap();
    match load(&dir) {
        Err(WorldError::Dimensions {
            expected, found, ..
        }) => {
            assert_eq!((expected, found), ((7, 5), (7, 6)));
        }
        other => panic!("expected Dimensions, got {other:?}"),
    }
    // A file name escaping the directory.
    save(&w, &dir).unwrap();
    let json = fs::read_to_string(dir.join(META_FILE)).unwrap();
    fs::write(
        dir.join(META_FILE),
        json.replace("\"heights.png\"", "\"../heights.png\""),
    )
    .unwrap();
    assert!(matches!(load(&dir), Err(WorldError::Metadata { .. })));
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn class_table_and_preview_colours() {
    let table = WorldMeta::class_table();
    assert_eq!(table.len(), 13);
    assert_eq!(table[7].name, "water");
    assert_eq!(table[7].cost_s_per_m, None);
    assert_eq!(table[0].cost_s_per_m, Some(0.2));
    let colours: std::collections::HashSet<[u8; 3]> =
        LandCover::ALL.iter().map(|c| c.preview_rgb()).collect();
    assert_eq!(colours.len(), 13, "two classes share a preview colour");
    let w = sample_world();
    let img = preview_image(&w);
    assert_eq!(img.dimensions(), (7, 5));
}
