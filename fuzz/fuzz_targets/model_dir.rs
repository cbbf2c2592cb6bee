//! Arbitrary bytes as a model directory (`model.json` behind a 2-byte little-endian length, then
//! `model.safetensors`): loading never panics, and a model that loads predicts on a frame of
//! its card's size without panicking, with probabilities that are finite and sum to 1.
#![no_main]

use fitam_runtime::{FarFieldModel, RgbImage};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (card, weights) = if data.len() >= 2 {
        let n = (u16::from_le_bytes([data[0], data[1]]) as usize).min(data.len() - 2);
        (&data[2..2 + n], &data[2 + n..])
    } else {
        (data, &[][..])
    };
    let dir = std::path::PathBuf::from(if std::path::Path::new("/dev/shm").is_dir() {
        "/dev/shm"
    } else {
        "/tmp"
    })
    .join(format!("fitam-fuzz-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("model.json"), card).unwrap();
    std::fs::write(dir.join("model.safetensors"), weights).unwrap();
    let Ok(model) = FarFieldModel::load(&dir) else {
        return;
    };
    let c = model.card();
    // Keep each input small: the fuzzer is after panics, not after large allocations.
    let (w, h) = (c.panorama_width, c.spec.input_height as u32);
    if u64::from(w) * u64::from(h) > 1 << 20 {
        return;
    }
    let image = RgbImage::new(w, h, vec![90; (w * h * 3) as usize]).unwrap();
    let columns = model.frame_columns();
    let Ok(p) = model.predict(&image, &columns[..columns.len().min(2)], None) else {
        return;
    };
    for d in p.chunks(c.spec.classes) {
        let sum: f32 = d.iter().sum();
        assert!(
            d.iter().all(|v| v.is_finite()) && (sum - 1.0).abs() < 1e-3,
            "{d:?}"
        );
    }
});
