//! Arbitrary bytes as a rosbag2 MCAP for `fitam import` (seeded with a small bag of every
//! message kind it reads, `corpus/mcap_import/`): the import and `--list` never panic; what
//! they report holds together (every frame has the camera's size and a finite pose, the map
//! has its cells).
#![no_main]

use std::io::Cursor;

use fitam_bag::grid::MapBounds;
use fitam_bag::import::ImportConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // fitam-bag catches the panic of mcap 0.26's unchecked subtraction (a malformed bag, not a
    // crash); libFuzzer's hook would abort on it even when caught. A panic that escapes this
    // closure still aborts: libfuzzer-sys catches it and aborts itself.
    static QUIET: std::sync::Once = std::sync::Once::new();
    QUIET.call_once(|| std::panic::set_hook(Box::new(|_| {})));
    let _ = fitam_bag::list(Cursor::new(data));
    let mut cfg = ImportConfig::default();
    // Fixed bounds keep the dense map small whatever cells a bag names.
    cfg.costmap.bounds = Some(MapBounds {
        origin: [-32, -32],
        width: 64,
        height: 64,
    });
    let mut frames = Vec::new();
    let Ok(imported) = fitam_bag::import(
        Cursor::new(data),
        &cfg,
        false,
        |f| {
            frames.push((
                f.x,
                f.y,
                f.left_yaw,
                f.image.width,
                f.image.height,
                f.image.data.len(),
            ));
            Ok::<(), std::io::Error>(())
        },
        |_, _| {},
    ) else {
        return;
    };
    let c = imported.camera;
    assert!(c.validate().is_ok());
    for &(x, y, yaw, w, h, len) in &frames {
        assert!(x.is_finite() && y.is_finite() && yaw.is_finite());
        assert_eq!(
            (w, h, len),
            (c.width, c.height, (c.width * c.height * 3) as usize)
        );
    }
    let m = &imported.map;
    assert_eq!(m.cost.len(), m.width * m.height);
    assert!(m.cost.iter().all(|&v| v.is_nan() || v >= 0.0));
});
