//! Prints frames made by the protocol's encoders, one JSON object a line, with the values the
//! Rust side means (`dbc/check_dbc.py` decodes the frames with cantools and compares).
//! Edge cases plus a seeded pseudo-random sweep; the same output every run.

use firmware_bridge::protocol::{
    Counter4, HeartbeatFrame, LimitReasons, LimitSource, SenderFaults, SenderState, SpeedLimit,
    SpeedLimitFrame, VehicleRxState, VehicleStatusFrame, WireFrame,
};

fn hex(f: &WireFrame) -> String {
    f.payload().iter().map(|b| format!("{b:02x}")).collect()
}

/// One line: the frame, then its signals as the Rust side means them: `fields`, the counter,
/// the version and the CRC, then one 0/1 signal per bit of `flags` (named by `flag_names`,
/// bit 0 first).
fn print_vector(
    f: &WireFrame,
    fields: &[(&str, u32)],
    counter: Counter4,
    flags: u8,
    flag_names: &[&str],
) {
    let tail = [
        ("Counter", u32::from(counter.get())),
        ("ProtocolVersion", 1),
        ("Crc", u32::from(f.data[7])),
    ];
    let bits = flag_names
        .iter()
        .enumerate()
        .map(|(i, &n)| (n, u32::from((flags >> i) & 1)));
    let signals: Vec<String> = fields
        .iter()
        .copied()
        .chain(tail)
        .chain(bits)
        .map(|(n, v)| format!("\"{n}\":{v}"))
        .collect();
    println!(
        "{{\"id\":{},\"data\":\"{}\",\"signals\":{{{}}}}}",
        f.id,
        hex(f),
        signals.join(",")
    );
}

fn main() {
    let mut seed = 0x2A0_u64;
    let mut next = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 33) as u32
    };
    let edges = [0u16, 1, 99, 100, 425, 5999, 6000];
    for i in 0..400u32 {
        let raw = if (i as usize) < edges.len() {
            edges[i as usize]
        } else {
            (next() % 6001) as u16
        };
        let c = SpeedLimitFrame {
            limit: SpeedLimit::from_raw(raw).unwrap(),
            source: LimitSource::from_u8((next() % 5) as u8).unwrap(),
            reasons: LimitReasons::from_bits((next() % 64) as u8).unwrap(),
            input_age_ms: if i == 1 { u16::MAX } else { next() as u16 },
            counter: Counter4::wrapping(i as u8),
        };
        print_vector(
            &c.encode(),
            &[
                ("SpeedLimit_raw", c.limit.raw().into()),
                ("LimitSource", c.source as u32),
                ("InputAge", c.input_age_ms.into()),
            ],
            c.counter,
            c.reasons.bits(),
            &[
                "ReasonVehicleMax",
                "ReasonFootprint",
                "ReasonLookahead",
                "ReasonUnknownTerrain",
                "ReasonImpassable",
                "ReasonOutsideMap",
            ],
        );
    }
    for i in 0..100u32 {
        let h = HeartbeatFrame {
            state: SenderState::from_u8((next() % 3) as u8).unwrap(),
            faults: SenderFaults::from_bits((next() % 64) as u8).unwrap(),
            uptime_s: next() as u16,
            bus_problems: next() as u16,
            counter: Counter4::wrapping(i as u8),
        };
        print_vector(
            &h.encode(),
            &[
                ("SenderState", h.state as u32),
                ("Uptime", h.uptime_s.into()),
                ("BusProblems", h.bus_problems.into()),
            ],
            h.counter,
            h.faults.bits(),
            &[
                "FaultMapStale",
                "FaultPoseStale",
                "FaultNoMap",
                "FaultNoPose",
                "FaultBusErrors",
                "FaultTxDropped",
            ],
        );
    }
    for i in 0..100u32 {
        let s = VehicleStatusFrame {
            applied: SpeedLimit::from_raw((next() % 6001) as u16).unwrap(),
            state: VehicleRxState::from_u8((next() % 3) as u8).unwrap(),
            rejected: next() as u8,
            last_rejection: (next() % 10) as u8,
            counter: Counter4::wrapping(i as u8),
        };
        print_vector(
            &s.encode(),
            &[
                ("AppliedLimit_raw", s.applied.raw().into()),
                ("RxState", s.state as u32),
                ("RejectedFrames", s.rejected.into()),
                ("LastRejection", s.last_rejection.into()),
            ],
            s.counter,
            0,
            &[],
        );
    }
}
