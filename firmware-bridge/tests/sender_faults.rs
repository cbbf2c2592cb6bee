//! The std sender against a scripted bus and a manual clock: cyclic sending, the watchdog,
//! interface loss, full transmit queues, bus-off, and the vehicle receiver on the other end.
//! Deterministic: no sleeps, no kernel.

use std::time::Duration;

use firmware_bridge::clock::{Clock, ManualClock};
use firmware_bridge::input::Latest;
use firmware_bridge::limit::{CellCost, CostView};
use firmware_bridge::protocol::{
    Counter4, HEARTBEAT_ID, HeartbeatFrame, LimitSource, SPEED_LIMIT_ID, SenderFaults, SenderState,
    SpeedLimit, SpeedLimitFrame, VehicleRxState, VehicleStatusFrame, WireFrame,
};
use firmware_bridge::rx::{RxConfig, SpeedLimitReceiver};
use firmware_bridge::sender::{SenderConfig, SpeedLimitSender};
use firmware_bridge::transport::{BusEvent, ErrorFrameInfo, MockBus, TransportError};
use fitam_core::{CellIndex, Pose};
use proptest::prelude::*;

/// Uniform terrain of one cost, 1 m cells, everywhere.
#[derive(Debug, Clone, Copy)]
struct Uniform(f32);

impl CostView for Uniform {
    fn resolution_m(&self) -> f32 {
        1.0
    }
    fn cell_cost(&self, _: CellIndex) -> Option<CellCost> {
        Some(CellCost {
            cost: self.0,
            known: true,
        })
    }
    fn unknown_cost(&self) -> f32 {
        1.0
    }
}

type Sender = SpeedLimitSender<MockBus, Latest<Uniform>, Latest<Pose>, ManualClock>;

struct Rig {
    bus: MockBus,
    maps: Latest<Uniform>,
    poses: Latest<Pose>,
    clock: ManualClock,
    sender: Sender,
}

fn rig(cfg: SenderConfig, start: Duration) -> Rig {
    let bus = MockBus::new();
    let (maps, poses) = (Latest::new(), Latest::new());
    let clock = ManualClock::at(start);
    let sender =
        SpeedLimitSender::new(cfg, bus.clone(), maps.clone(), poses.clone(), clock.clone())
            .unwrap();
    Rig {
        bus,
        maps,
        poses,
        clock,
        sender,
    }
}

fn limits(frames: &[WireFrame]) -> Vec<SpeedLimitFrame> {
    frames
        .iter()
        .filter(|f| f.id == SPEED_LIMIT_ID)
        .map(|f| SpeedLimitFrame::decode(f).unwrap())
        .collect()
}

fn heartbeats(frames: &[WireFrame]) -> Vec<HeartbeatFrame> {
    frames
        .iter()
        .filter(|f| f.id == HEARTBEAT_ID)
        .map(|f| HeartbeatFrame::decode(f).unwrap())
        .collect()
}

const MS: Duration = Duration::from_millis(1);

#[test]
fn sends_every_period_even_when_unchanged() {
    let mut r = rig(SenderConfig::default(), Duration::ZERO);
    for _ in 0..10 {
        let now = r.clock.now();
        r.maps.publish(Uniform(0.5), now);
        r.poses.publish(Pose::new(0.0, 0.0, 0.0), now);
        let rep = r.sender.cycle();
        assert!(rep.sent && rep.link_up);
        r.clock.advance(50 * MS);
    }
    let sent = r.bus.take_sent();
    let l = limits(&sent);
    assert_eq!(l.len(), 10);
    for (i, f) in l.iter().enumerate() {
        assert_eq!(f.counter, Counter4::wrapping(i as u8));
        assert_eq!(f.limit, SpeedLimit::from_raw(200).unwrap());
        assert_eq!(f.source, LimitSource::Map);
        assert_eq!(f.input_age_ms, 0);
    }
    // Heartbeats at 0 and 250 ms.
    let hb = heartbeats(&sent);
    assert_eq!(hb.len(), 2);
    assert_eq!(hb[1].counter, Counter4::wrapping(1));
    assert!(
        hb.iter()
            .all(|h| h.state == SenderState::Running && h.faults == SenderFaults::NONE)
    );
}

#[test]
fn startup_commands_the_safe_speed_until_both_inputs_arrive() {
    let cfg = SenderConfig {
        safe_speed_mps: 0.3,
        ..SenderConfig::default()
    };
    let mut r = rig(cfg, Duration::ZERO);
    let rep = r.sender.cycle();
    assert_eq!(rep.command.source, LimitSource::Startup);
    assert_eq!(rep.command.limit, SpeedLimit::from_raw(30).unwrap());
    let hb = heartbeats(&r.bus.take_sent());
    assert_eq!(hb[0].state, SenderState::Starting);
    assert_eq!(hb[0].faults, SenderFaults::NO_MAP | SenderFaults::NO_POSE);
    r.maps.publish(Uniform(0.5), r.clock.now());
    assert_eq!(r.sender.cycle().command.source, LimitSource::Startup);
    r.poses.publish(Pose::new(0.0, 0.0, 0.0), r.clock.now());
    assert_eq!(r.sender.cycle().command.source, LimitSource::Map);
}

/// Runs cycles every period from `start`; the map arrives once at `map_at`, the pose every
/// cycle. Returns the time of the first safe-speed frame and checks every frame before it.
fn first_stale_frame(
    period: Duration,
    timeout: Duration,
    start: Duration,
    map_at: Duration,
) -> Duration {
    let cfg = SenderConfig {
        period,
        map_timeout: timeout,
        pose_timeout: timeout,
        ..SenderConfig::default()
    };
    let mut r = rig(cfg, start);
    r.maps.publish(Uniform(0.25), map_at);
    for _ in 0..10_000 {
        let now = r.clock.now();
        r.poses.publish(Pose::new(0.0, 0.0, 0.0), now);
        let rep = r.sender.cycle();
        assert!(rep.sent);
        if rep.command.source == LimitSource::StaleMap {
            assert_eq!(rep.command.limit, SpeedLimit::ZERO);
            assert!(
                now - map_at > timeout,
                "safe speed while the map was still fresh"
            );
            return now;
        }
        assert_eq!(rep.command.source, LimitSource::Map, "at {now:?}");
        assert!(
            now - map_at <= timeout,
            "map-derived limit from a stale map at {now:?}"
        );
        r.clock.advance(period);
    }
    panic!("the watchdog never fired");
}

#[test]
fn stale_map_gives_the_safe_speed_within_one_period() {
    let (period, timeout) = (50 * MS, 500 * MS);
    let map_at = Duration::from_millis(13);
    let t = first_stale_frame(period, timeout, map_at, map_at);
    assert!(
        t - (map_at + timeout) <= period,
        "safe speed {:?} after the timeout",
        t - (map_at + timeout)
    );
    assert_eq!(t, Duration::from_millis(563));
}

proptest! {
    #[test]
    fn watchdog_fires_within_one_period_for_any_timing(
        period_ms in 1u64..200,
        timeout_ms in 1u64..2000,
        phase_us in 0u64..200_000,
    ) {
        let (period, timeout) = (Duration::from_millis(period_ms), Duration::from_millis(timeout_ms));
        let start = Duration::from_secs(5);
        let map_at = start + Duration::from_micros(phase_us % (period_ms * 1000));
        let t = first_stale_frame(period, timeout, start, map_at.min(start));
        let expiry = map_at.min(start) + timeout;
        prop_assert!(t > expiry);
        prop_assert!(t - expiry <= period);
    }
}

#[test]
fn stale_pose_gives_the_safe_speed_and_recovers() {
    let mut r = rig(SenderConfig::default(), Duration::ZERO);
    r.poses.publish(Pose::new(0.0, 0.0, 0.0), Duration::ZERO);
    let mut first_safe = None;
    for _ in 0..10 {
        let now = r.clock.now();
        r.maps.publish(Uniform(0.5), now);
        let rep = r.sender.cycle();
        if rep.command.source == LimitSource::StalePose && first_safe.is_none() {
            first_safe = Some(now);
        }
        r.clock.advance(50 * MS);
    }
    assert_eq!(
        first_safe,
        Some(Duration::from_millis(250)),
        "pose timeout 200 ms, period 50 ms"
    );
    let hb = heartbeats(&r.bus.take_sent());
    assert_eq!(hb.last().unwrap().state, SenderState::SafeStop);
    assert!(hb.last().unwrap().faults.contains(SenderFaults::POSE_STALE));
    r.poses.publish(Pose::new(0.0, 0.0, 0.0), r.clock.now());
    assert_eq!(r.sender.cycle().command.source, LimitSource::Map);
}

#[test]
fn bad_pose_commands_the_safe_speed() {
    let mut r = rig(SenderConfig::default(), Duration::ZERO);
    r.maps.publish(Uniform(0.5), Duration::ZERO);
    r.poses
        .publish(Pose::new(f32::NAN, 0.0, 0.0), Duration::ZERO);
    let rep = r.sender.cycle();
    assert_eq!(rep.command.source, LimitSource::InputFault);
    assert_eq!(rep.command.limit, SpeedLimit::ZERO);
}

#[test]
fn interface_missing_at_start_is_reported_and_retried_with_backoff() {
    let mut r = rig(SenderConfig::default(), Duration::ZERO);
    let missing = TransportError::InterfaceMissing {
        interface: "can0".into(),
    };
    r.bus.script_open([
        Err(missing.clone()),
        Err(missing.clone()),
        Err(missing.clone()),
        Ok(()),
    ]);
    let mut opened_at = None;
    let mut attempts_at = Vec::new();
    for _ in 0..40 {
        let now = r.clock.now();
        r.maps.publish(Uniform(0.5), now);
        r.poses.publish(Pose::new(0.0, 0.0, 0.0), now);
        let before = r.bus.open_calls();
        let rep = r.sender.cycle();
        if r.bus.open_calls() > before {
            attempts_at.push(now.as_millis());
        }
        if rep.link_up && opened_at.is_none() {
            opened_at = Some(now);
        }
        if !rep.link_up {
            assert!(!rep.sent);
            assert_eq!(r.sender.link_error(), Some(&missing));
        }
        r.clock.advance(50 * MS);
    }
    // Backoff 100, 200, 400 ms after failures at 0, 100 and 300 ms.
    assert_eq!(attempts_at, vec![0, 100, 300, 700]);
    assert_eq!(opened_at, Some(Duration::from_millis(700)));
    let msg = missing.to_string();
    assert!(msg.contains("'can0' does not exist"), "{msg}");
    let l = limits(&r.bus.take_sent());
    assert_eq!(
        l[0].counter,
        Counter4::ZERO,
        "the first frame on the bus starts the sequence"
    );
    assert_eq!(l.len(), 40 - 14);
    assert_eq!(r.sender.stats().open_failures, 3);
}

#[test]
fn backoff_doubles_up_to_its_cap() {
    let cfg = SenderConfig {
        backoff_initial: 100 * MS,
        backoff_max: 400 * MS,
        period: 10 * MS,
        ..SenderConfig::default()
    };
    let mut r = rig(cfg, Duration::ZERO);
    r.bus
        .script_open(std::iter::repeat_n(Err(TransportError::NoCanSupport), 6));
    let mut attempts_at = Vec::new();
    for _ in 0..300 {
        let before = r.bus.open_calls();
        r.sender.cycle();
        if r.bus.open_calls() > before {
            attempts_at.push(r.clock.now().as_millis());
        }
        r.clock.advance(10 * MS);
    }
    assert_eq!(attempts_at, vec![0, 100, 300, 700, 1100, 1500, 1900]);
    assert!(r.sender.link_up());
}

#[test]
fn full_transmit_queue_drops_frames_without_a_backlog_or_a_counter_gap() {
    let mut r = rig(SenderConfig::default(), Duration::ZERO);
    r.maps.publish(Uniform(0.5), Duration::ZERO);
    r.poses.publish(Pose::new(0.0, 0.0, 0.0), Duration::ZERO);
    r.sender.cycle(); // limit + heartbeat sent
    r.bus
        .script_send(std::iter::repeat_n(Err(TransportError::NoBufferSpace), 3));
    for _ in 0..3 {
        r.clock.advance(50 * MS);
        let rep = r.sender.cycle();
        assert!(!rep.sent && rep.link_up);
        assert_eq!(rep.error, Some(TransportError::NoBufferSpace));
    }
    for _ in 0..3 {
        r.clock.advance(50 * MS);
        assert!(r.sender.cycle().sent);
    }
    let sent = r.bus.take_sent();
    let counters: Vec<u8> = limits(&sent).iter().map(|f| f.counter.get()).collect();
    assert_eq!(
        counters,
        vec![0, 1, 2, 3],
        "one frame per accepted send, counters contiguous"
    );
    assert_eq!(r.sender.stats().tx_dropped, 3);
    assert_eq!(r.bus.open_calls(), 1, "no reopen for a full queue");
    let hb = heartbeats(&sent);
    assert!(hb.last().unwrap().faults.contains(SenderFaults::TX_DROPPED));
    assert_eq!(hb.last().unwrap().bus_problems, 3);
}

#[test]
fn bus_off_closes_and_reopens_error_passive_does_not() {
    let mut r = rig(SenderConfig::default(), Duration::ZERO);
    r.maps.publish(Uniform(0.5), Duration::ZERO);
    r.poses.publish(Pose::new(0.0, 0.0, 0.0), Duration::ZERO);
    assert!(r.sender.cycle().sent);
    let passive = ErrorFrameInfo {
        class: ErrorFrameInfo::CONTROLLER,
        data: [0, 0x20, 0, 0, 0, 0, 0, 0],
    };
    assert!(passive.is_error_passive() && !passive.is_bus_off());
    r.bus.inject(BusEvent::Error(passive));
    r.clock.advance(50 * MS);
    assert!(r.sender.cycle().sent);
    assert!(r.sender.link_up());
    r.bus.inject(BusEvent::Error(ErrorFrameInfo {
        class: ErrorFrameInfo::BUS_OFF,
        data: [0; 8],
    }));
    r.clock.advance(50 * MS);
    let rep = r.sender.cycle();
    assert!(!rep.sent && !rep.link_up);
    assert_eq!(rep.error, Some(TransportError::BusOff));
    assert!(!r.bus.is_open(), "socket closed on bus-off");
    r.clock.advance(50 * MS);
    assert!(
        !r.sender.cycle().link_up,
        "reopen waits for the initial backoff"
    );
    r.clock.advance(50 * MS);
    let rep = r.sender.cycle();
    assert!(rep.link_up && rep.sent);
    let s = *r.sender.stats();
    assert_eq!(
        (s.error_frames, s.bus_off, s.link_failures, s.opens),
        (2, 1, 1, 2)
    );
}

#[test]
fn interface_going_down_mid_run_is_reopened() {
    let mut r = rig(SenderConfig::default(), Duration::ZERO);
    r.sender.cycle();
    let down = TransportError::InterfaceDown {
        interface: "can0".into(),
    };
    r.bus.script_send([Err(down.clone())]);
    r.bus.script_open([Err(down.clone()), Ok(())]);
    r.clock.advance(50 * MS);
    assert_eq!(r.sender.cycle().error, Some(down));
    for _ in 0..6 {
        r.clock.advance(50 * MS);
        r.sender.cycle();
    }
    assert!(r.sender.link_up());
    assert_eq!(r.bus.open_calls(), 3);
}

#[test]
fn vehicle_status_is_read_and_replays_are_rejected() {
    let mut r = rig(SenderConfig::default(), Duration::ZERO);
    r.sender.cycle();
    let st = VehicleStatusFrame {
        applied: SpeedLimit::from_raw(150).unwrap(),
        state: VehicleRxState::Tracking,
        rejected: 0,
        last_rejection: 0,
        counter: Counter4::wrapping(4),
    };
    r.bus.inject(BusEvent::Frame(st.encode()));
    r.bus.inject(BusEvent::Frame(st.encode()));
    let mut corrupt = st.encode();
    corrupt.data[1] ^= 1;
    r.bus.inject(BusEvent::Frame(corrupt));
    r.sender.cycle();
    assert_eq!(r.sender.vehicle_status().map(|v| v.0), Some(st));
    assert_eq!(r.sender.stats().vehicle_status_rx, 1);
    assert_eq!(r.sender.stats().vehicle_status_rejected, 2);
}

#[test]
fn vehicle_follows_the_sender_and_stops_when_the_map_goes_stale() {
    let cfg = SenderConfig {
        map_timeout: 300 * MS,
        ..SenderConfig::default()
    };
    let mut r = rig(cfg, Duration::ZERO);
    let mut vehicle = SpeedLimitReceiver::new(RxConfig::default());
    r.maps.publish(Uniform(0.4), Duration::ZERO);
    let mut applied = Vec::new();
    for _ in 0..12 {
        let now = r.clock.now();
        r.poses.publish(Pose::new(0.0, 0.0, 0.0), now);
        r.sender.cycle();
        let ms = now.as_millis() as u32;
        for f in r.bus.take_sent().iter().filter(|f| f.id == SPEED_LIMIT_ID) {
            vehicle
                .on_frame(f, ms)
                .expect("vehicle accepts every sender frame");
        }
        applied.push((ms, vehicle.limit(ms).limit.raw()));
        r.clock.advance(50 * MS);
    }
    // 2.5 m/s while the map is ≤ 300 ms old, then the safe speed from the 350 ms cycle.
    for (ms, raw) in applied {
        assert_eq!(raw, if ms <= 300 { 250 } else { 0 }, "at {ms} ms");
    }
    assert_eq!(vehicle.rejected(), 0);
}
