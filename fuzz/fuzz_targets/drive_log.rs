//! Arbitrary bytes as a drive log (`drivelog.json`, `map.safetensors` and one frame PNG, each
//! behind a 2-byte little-endian length): loading never panics, and a log that loads is valid
//! and saves and loads back to the same log.
#![no_main]

use fitam_learn::DriveLog;
use libfuzzer_sys::fuzz_target;

/// The next length-prefixed part of `data`.
fn part<'a>(data: &mut &'a [u8]) -> &'a [u8] {
    if data.len() < 2 {
        return std::mem::take(data);
    }
    let n = (u16::from_le_bytes([data[0], data[1]]) as usize).min(data.len() - 2);
    let p = &data[2..2 + n];
    *data = &data[2 + n..];
    p
}

/// A scratch folder in memory (tmpfs), one per fuzzing process.
fn scratch(name: &str) -> std::path::PathBuf {
    let base = if std::path::Path::new("/dev/shm").is_dir() {
        std::path::PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    base.join(format!("fitam-fuzz-{name}-{}", std::process::id()))
}

fuzz_target!(|data: &[u8]| {
    let mut data = data;
    let (json, map, png) = (part(&mut data), part(&mut data), data);
    let dir = scratch("drivelog");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    std::fs::write(dir.join("drivelog.json"), json).unwrap();
    std::fs::write(dir.join("map.safetensors"), map).unwrap();
    std::fs::write(dir.join("frames/000000.png"), png).unwrap();
    let Ok(log) = DriveLog::load(&dir) else {
        return;
    };
    log.validate().expect("a loaded log is valid");
    let again = scratch("drivelog-again");
    let _ = std::fs::remove_dir_all(&again);
    log.save(&again).expect("a loaded log saves");
    let back = DriveLog::load(&again).expect("a saved log loads");
    assert_eq!(back.frames, log.frames);
    assert_eq!(back.camera, log.camera);
    let bits = |c: &[f32]| c.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&back.map.cost), bits(&log.map.cost));
    assert_eq!(back.map.cover, log.map.cover);
});
