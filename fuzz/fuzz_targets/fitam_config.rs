//! Arbitrary bytes as a far-field configuration file: parsing and validation never panic, and a
//! configuration that validates builds its polar geometry and labels a frame without panicking.
#![no_main]

use fitam_core::label::{CellObservation, LocalCostmap, label_frame};
use fitam_core::{CellIndex, FitamConfig, PolarGeometry};
use libfuzzer_sys::fuzz_target;

struct Field;
impl LocalCostmap for Field {
    fn observation(&self, c: CellIndex) -> Option<CellObservation> {
        Some(CellObservation::Known(if (c.x ^ c.y) & 8 == 0 {
            0.3
        } else {
            1.5
        }))
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(cfg) = serde_json::from_slice::<FitamConfig>(data) else {
        return;
    };
    if cfg.validate().is_err() {
        return;
    }
    let geometry = PolarGeometry::new(&cfg.polar, cfg.map.resolution)
        .expect("a validated configuration builds its geometry");
    let _ = label_frame(
        &geometry,
        CellIndex::new(0, 0),
        0.3,
        0..geometry.slice_count().min(4),
        &Field,
        &cfg.classes,
        &cfg.label,
        |_| Ok::<(), ()>(()),
    );
});
