//! Property tests of the decoders and the receiver: arbitrary bytes never panic, anything
//! accepted is canonical, corruption is caught, replayed and reordered frames are rejected.

use firmware_bridge::protocol::{
    Counter4, FRAME_LEN, HeartbeatFrame, LimitReasons, LimitSource, SPEED_LIMIT_ID, SpeedLimit,
    SpeedLimitFrame, VehicleStatusFrame, WireFrame, frame_crc,
};
use firmware_bridge::rx::{RxConfig, RxError, SequenceError, SpeedLimitReceiver};

use proptest::prelude::*;

fn any_frame() -> impl Strategy<Value = WireFrame> {
    (
        prop_oneof![Just(0x2A0u16), Just(0x2A1), Just(0x2A2), 0u16..0x800],
        0u8..=8,
        any::<[u8; 8]>(),
    )
        .prop_map(|(id, len, data)| WireFrame::new(id, &data[..len as usize]).unwrap())
}

/// Random bytes, resealed with a valid CRC and version so the field checks are reached.
fn sealed_frame() -> impl Strategy<Value = WireFrame> {
    (
        prop_oneof![Just(0x2A0u16), Just(0x2A1), Just(0x2A2)],
        any::<[u8; 8]>(),
        0u8..16,
    )
        .prop_map(|(id, mut d, c)| {
            d[6] = 0x10 | c;
            d[7] = frame_crc(id, &d);
            WireFrame {
                id,
                len: 8,
                data: d,
            }
        })
}

fn valid_command() -> impl Strategy<Value = SpeedLimitFrame> {
    (0u16..=6000, 0u8..5, 0u8..0x40, any::<u16>(), 0u8..16).prop_map(
        |(raw, src, reasons, age, c)| SpeedLimitFrame {
            limit: SpeedLimit::from_raw(raw).unwrap(),
            source: LimitSource::from_u8(src).unwrap(),
            reasons: LimitReasons::from_bits(reasons).unwrap(),
            input_age_ms: age,
            counter: Counter4::wrapping(c),
        },
    )
}

fn decode_all_canonical(f: &WireFrame) -> Result<(), TestCaseError> {
    if let Ok(c) = SpeedLimitFrame::decode(f) {
        prop_assert_eq!(c.encode(), *f);
        prop_assert!(c.limit.raw() <= 6000);
    }
    if let Ok(h) = HeartbeatFrame::decode(f) {
        prop_assert_eq!(h.encode(), *f);
    }
    if let Ok(s) = VehicleStatusFrame::decode(f) {
        prop_assert_eq!(s.encode(), *f);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4096, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_frames_never_panic_and_accepted_ones_are_canonical(f in any_frame()) {
        decode_all_canonical(&f)?;
    }

    #[test]
    fn sealed_random_frames_reach_the_field_checks(f in sealed_frame()) {
        decode_all_canonical(&f)?;
    }

    #[test]
    fn valid_commands_round_trip(c in valid_command()) {
        prop_assert_eq!(SpeedLimitFrame::decode(&c.encode()), Ok(c));
    }

    #[test]
    fn one_and_two_bit_errors_are_rejected(c in valid_command(), bits in proptest::collection::btree_set(0usize..64, 1..=2)) {
        let mut f = c.encode();
        for b in &bits {
            f.data[b / 8] ^= 1 << (b % 8);
        }
        prop_assert!(SpeedLimitFrame::decode(&f).is_err(), "{:?} flipped, accepted", bits);
    }

    #[test]
    fn bursts_up_to_eight_bits_are_rejected(c in valid_command(), start in 0usize..57, pattern in 1u8..=255) {
        // A burst: an error pattern spanning ≤ 8 consecutive bits in the CRC's order (bytes in
        // order, most significant bit first), anywhere in the 64 bits.
        let mut f = c.encode();
        let pattern = pattern | 1;
        for k in 0..8 {
            if pattern & (1 << k) != 0 {
                let b = start + k;
                f.data[b / 8] ^= 0x80 >> (b % 8);
            }
        }
        prop_assert!(SpeedLimitFrame::decode(&f).is_err());
    }

    /// A stream of the sender's frames with some lost, repeated, reordered (sent again up to 7
    /// frames late) or corrupted: a frame repeated or reordered right after an accepted one is
    /// always rejected within the receiver's timeout (after it, the first frame sets the counter
    /// afresh, and a repeat cannot be told from a fresh frame: rx.rs's documented rule), a corrupted one always fails decoding, only frames the sender made are
    /// accepted, and the applied limit is always the last accepted value or the safe speed.
    #[test]
    fn receiver_rejects_repeats_reorders_and_corruption(
        ops in proptest::collection::vec((0u8..6, 1usize..=7), 1..300),
        raws in proptest::collection::vec(1u16..=6000, 300),
    ) {
        let config = RxConfig::default();
        let mut rx = SpeedLimitReceiver::new(config);
        let mut accepted_at = 0u32;
        let mut made: Vec<WireFrame> = Vec::new();
        let mut accepted: Vec<WireFrame> = Vec::new();
        let mut last_was_accept = false;
        let mut t = 0u32;
        for (i, &(op, back)) in ops.iter().enumerate() {
            let fresh = SpeedLimitFrame {
                limit: SpeedLimit::from_raw(raws[i]).unwrap(),
                source: LimitSource::Map,
                reasons: LimitReasons::FOOTPRINT,
                input_age_ms: i as u16,
                counter: Counter4::wrapping(i as u8),
            }.encode();
            made.push(fresh);
            t += 20;
            let (frame, must_reject) = match op {
                0 | 1 => (fresh, false),
                2 => continue, // lost on the bus
                3 if last_was_accept => (*accepted.last().unwrap(), true), // repeated
                4 if last_was_accept && accepted.len() > back => {
                    // An earlier frame arriving late: `back` frames before the last accepted one.
                    let last = accepted.last().unwrap();
                    let pos = made.iter().rposition(|f| f == last).unwrap();
                    if pos < back { continue }
                    (made[pos - back], true)
                }
                5 => {
                    let mut f = fresh;
                    f.data[(raws[i] % 8) as usize] ^= 1 << (raws[i] % 7);
                    match rx.on_frame(&f, t) {
                        Err(RxError::Decode(_)) => {}
                        other => prop_assert!(false, "corrupted frame gave {:?}", other),
                    }
                    last_was_accept = false;
                    continue;
                }
                _ => continue,
            };
            let r = rx.on_frame(&frame, t);
            if must_reject && t - accepted_at < config.timeout_ms {
                prop_assert!(matches!(r, Err(RxError::Sequence(_))), "op {} back {}: {:?}", op, back, r);
            }
            last_was_accept = r.is_ok();
            if let Ok(a) = r {
                accepted_at = t;
                prop_assert!(made.contains(&frame));
                prop_assert_eq!(a.command, SpeedLimitFrame::decode(&frame).unwrap());
                accepted.push(frame);
            }
            let applied = rx.limit(t).limit;
            let last_limit = accepted.last().map(|f| SpeedLimitFrame::decode(f).unwrap().limit);
            prop_assert!(applied == SpeedLimit::ZERO || Some(applied) == last_limit);
        }
    }
}

#[test]
fn exact_replay_and_reordering_are_rejected() {
    let mk = |c: u8| {
        SpeedLimitFrame {
            limit: SpeedLimit::from_raw(100 + c as u16).unwrap(),
            source: LimitSource::Map,
            reasons: LimitReasons::FOOTPRINT,
            input_age_ms: 0,
            counter: Counter4::wrapping(c),
        }
        .encode()
    };
    let mut rx = SpeedLimitReceiver::new(RxConfig {
        max_counter_delta: 1,
        ..RxConfig::default()
    });
    rx.on_frame(&mk(0), 0).unwrap();
    rx.on_frame(&mk(1), 50).unwrap();
    // Replay of frame 1.
    assert_eq!(
        rx.on_frame(&mk(1), 60),
        Err(RxError::Sequence(SequenceError::Repeated { counter: 1 }))
    );
    // Frame 3 before frame 2 (reordered): 3 is a skip (the reference moves to 3), then 2 is
    // behind it.
    assert!(matches!(
        rx.on_frame(&mk(3), 100),
        Err(RxError::Sequence(SequenceError::Skipped {
            expected: 2,
            received: 3
        }))
    ));
    assert!(matches!(
        rx.on_frame(&mk(2), 101),
        Err(RxError::Sequence(SequenceError::Skipped {
            expected: 4,
            received: 2
        }))
    ));
    // Old frames from further back stay rejected; the sender's next frame is accepted.
    for c in [15, 12, 0, 1] {
        assert!(
            rx.on_frame(&mk(c), 120).is_err(),
            "old counter {c} accepted"
        );
    }
    assert_eq!(rx.on_frame(&mk(4), 150).unwrap().command.limit.raw(), 104);
    assert_eq!(rx.limit(150).limit.raw(), 104);
    assert_eq!(rx.rejected(), 7);
}

#[test]
fn all_two_bit_errors_over_id_and_data_are_detected() {
    // CRC-8/SAE-J1850 has Hamming distance 3 at this length: every 2-bit error in the 64 frame
    // bits is caught (3-bit errors are not all caught; proptest found one). Exhaustive.
    let f = SpeedLimitFrame {
        limit: SpeedLimit::from_raw(1234).unwrap(),
        source: LimitSource::StaleMap,
        reasons: LimitReasons::NONE,
        input_age_ms: 999,
        counter: Counter4::wrapping(7),
    }
    .encode();
    let total = FRAME_LEN * 8;
    for a in 0..total {
        for b in a + 1..total {
            let mut g = f;
            g.data[a / 8] ^= 1 << (a % 8);
            g.data[b / 8] ^= 1 << (b % 8);
            assert!(SpeedLimitFrame::decode(&g).is_err(), "bits {a} and {b}");
        }
    }
    assert_eq!(f.id, SPEED_LIMIT_ID);
}
