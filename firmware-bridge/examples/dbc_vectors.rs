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

fn bits(v: u8, names: &[&str]) -> String {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| format!(",\"{n}\":{}", (v >> i) & 1))
        .collect()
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
        let f = c.encode();
        println!(
            "{{\"id\":{},\"data\":\"{}\",\"signals\":{{\"SpeedLimit_raw\":{},\"LimitSource\":{},\"InputAge\":{},\"Counter\":{},\"ProtocolVersion\":1,\"Crc\":{}{}}}}}",
            f.id,
            hex(&f),
            c.limit.raw(),
            c.source as u8,
            c.input_age_ms,
            c.counter.get(),
            f.data[7],
            bits(
                c.reasons.bits(),
                &[
                    "ReasonVehicleMax",
                    "ReasonFootprint",
                    "ReasonLookahead",
                    "ReasonUnknownTerrain",
                    "ReasonImpassable",
                    "ReasonOutsideMap"
                ]
            ),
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
        let f = h.encode();
        println!(
            "{{\"id\":{},\"data\":\"{}\",\"signals\":{{\"SenderState\":{},\"Uptime\":{},\"BusProblems\":{},\"Counter\":{},\"ProtocolVersion\":1,\"Crc\":{}{}}}}}",
            f.id,
            hex(&f),
            h.state as u8,
            h.uptime_s,
            h.bus_problems,
            h.counter.get(),
            f.data[7],
            bits(
                h.faults.bits(),
                &[
                    "FaultMapStale",
                    "FaultPoseStale",
                    "FaultNoMap",
                    "FaultNoPose",
                    "FaultBusErrors",
                    "FaultTxDropped"
                ]
            ),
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
        let f = s.encode();
        println!(
            "{{\"id\":{},\"data\":\"{}\",\"signals\":{{\"AppliedLimit_raw\":{},\"RxState\":{},\"RejectedFrames\":{},\"LastRejection\":{},\"Counter\":{},\"ProtocolVersion\":1,\"Crc\":{}}}}}",
            f.id,
            hex(&f),
            s.applied.raw(),
            s.state as u8,
            s.rejected,
            s.last_rejection,
            s.counter.get(),
            f.data[7],
        );
    }
}
