//! Arbitrary CAN frames into the three decoders and the vehicle-side receiver: nothing panics,
//! a frame a decoder accepts is canonical (it re-encodes to the same bytes), a speed limit never
//! exceeds its 60 m/s range, and the receiver's applied limit is always the last accepted one or
//! the safe speed.
#![no_main]

use firmware_bridge::protocol::{
    HeartbeatFrame, SpeedLimit, SpeedLimitFrame, VehicleStatusFrame, WireFrame,
};
use firmware_bridge::rx::{RxConfig, SpeedLimitReceiver};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut rx = SpeedLimitReceiver::new(RxConfig::default());
    let mut last = None;
    let mut t = 0u32;
    // 12 bytes a frame: id (2), len (1), data (8), time step (1).
    for c in data.chunks_exact(12) {
        let f = WireFrame {
            id: u16::from_le_bytes([c[0], c[1]]) & 0x7ff,
            len: c[2],
            data: c[3..11].try_into().expect("8 bytes"),
        };
        if let Ok(s) = SpeedLimitFrame::decode(&f) {
            assert_eq!(s.encode(), f);
            assert!(s.limit.raw() <= 6000);
        }
        if let Ok(h) = HeartbeatFrame::decode(&f) {
            assert_eq!(h.encode(), f);
        }
        if let Ok(v) = VehicleStatusFrame::decode(&f) {
            assert_eq!(v.encode(), f);
        }
        t = t.wrapping_add(c[11] as u32 * 10);
        if let Ok(a) = rx.on_frame(&f, t) {
            last = Some(a.command.limit);
        }
        let applied = rx.limit(t).limit;
        assert!(applied == SpeedLimit::ZERO || Some(applied) == last);
    }
});
