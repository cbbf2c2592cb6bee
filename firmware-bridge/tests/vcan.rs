//! The sender and a vehicle receiver over real SocketCAN (vcan). The host kernel here has no
//! CAN, so these tests skip loudly there; `firmware-bridge/vcan-test/run.sh` runs this binary,
//! statically linked, in a qemu guest with Debian's CAN modules, where `vcan0` exists and a
//! candump capture of it is checked against the DBC afterwards.
//!
//! Frames the sender put on vcan0 are printed as `SENT <id> <data>` lines for that check.

#![cfg(target_os = "linux")]

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use firmware_bridge::clock::{Clock, MonotonicClock};
use firmware_bridge::input::Latest;
use firmware_bridge::protocol::{
    LimitSource, SPEED_LIMIT_ID, SpeedLimitFrame, VEHICLE_STATUS_ID, VehicleRxState, WireFrame,
};
use firmware_bridge::rx::{RxConfig, SpeedLimitReceiver};
use firmware_bridge::sender::{SenderConfig, SpeedLimitSender};
use firmware_bridge::socketcan_bus::SocketCanBus;
use firmware_bridge::transport::{BusEvent, CanTransport, TransportError};
use fitam_core::Pose;
use fitam_core::cost::nav2;
use fitam_core::message::FusedMap;
use socketcan::{CanInterface, Socket};

fn no_can() -> bool {
    if SocketCanBus::kernel_has_can() {
        return false;
    }
    // Straight to stderr, past the test harness's capture, so the skip is seen.
    let _ = writeln!(
        std::io::stderr(),
        "skipped: no CAN in this kernel (socket(AF_CAN) not supported); firmware-bridge/vcan-test/run.sh runs this test in a qemu guest"
    );
    true
}

/// Records what the kernel accepted, for the capture check.
struct Recording<T> {
    inner: T,
    sent: Arc<Mutex<Vec<WireFrame>>>,
}

impl<T: CanTransport> CanTransport for Recording<T> {
    fn open(&mut self) -> Result<(), TransportError> {
        self.inner.open()
    }
    fn close(&mut self) {
        self.inner.close()
    }
    fn send(&mut self, frame: &WireFrame) -> Result<(), TransportError> {
        self.inner.send(frame)?;
        self.sent.lock().unwrap().push(*frame);
        Ok(())
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<BusEvent>, TransportError> {
        self.inner.recv(timeout)
    }
}

const W: usize = 64;

/// A 64 × 64 fused map around the origin: 0.4 s/m (2.5 m/s) everywhere, all known.
fn road_map() -> FusedMap<W, W> {
    let mut m = FusedMap::<W, W>::zeroed();
    m.header.width = W as u32;
    m.header.height = W as u32;
    m.header.resolution_m = 1.0;
    m.header.origin_cell_x = -32;
    m.header.origin_cell_y = -32;
    m.header.unknown_cost = 1.0;
    for row in m.cost.iter_mut() {
        row.fill(0.4);
    }
    for row in m.costmap.iter_mut() {
        row.fill(nav2::FREE + 10);
    }
    m
}

#[test]
fn missing_interface_is_a_clear_error() {
    let mut bus = SocketCanBus::new("fitamnone0");
    let e = bus.open().unwrap_err();
    if SocketCanBus::kernel_has_can() {
        assert_eq!(
            e,
            TransportError::InterfaceMissing {
                interface: "fitamnone0".into()
            }
        );
    } else {
        assert_eq!(e, TransportError::NoCanSupport);
        eprintln!("note: no CAN in this kernel; checked the NoCanSupport error only: {e}");
    }
    assert!(!e.to_string().is_empty());
    assert_eq!(
        bus.send(&WireFrame::default()),
        Err(TransportError::NotOpen)
    );
}

/// Interface missing at start: the sender reports it and retries; once the interface is
/// created it connects; when the interface goes down it reopens.
#[test]
fn sender_waits_for_a_missing_interface_and_survives_it_going_down() {
    if no_can() {
        return;
    }
    let name = "vcan1";
    let clock = MonotonicClock::new();
    let (maps, poses) = (Latest::<FusedMap<W, W>>::new(), Latest::<Pose>::new());
    let cfg = SenderConfig {
        period: Duration::from_millis(10),
        backoff_initial: Duration::from_millis(20),
        backoff_max: Duration::from_millis(80),
        ..SenderConfig::default()
    };
    let mut sender =
        SpeedLimitSender::new(cfg, SocketCanBus::new(name), maps, poses, clock).unwrap();
    let step = |sender: &mut SpeedLimitSender<_, _, _, _>, n: usize| {
        for _ in 0..n {
            sender.cycle();
            thread::sleep(Duration::from_millis(10));
        }
    };
    step(&mut sender, 20);
    assert!(!sender.link_up());
    assert_eq!(
        sender.link_error(),
        Some(&TransportError::InterfaceMissing {
            interface: name.into()
        })
    );
    let failures_while_missing = sender.stats().open_failures;
    assert!(
        failures_while_missing >= 2,
        "retried {failures_while_missing} times in 200 ms"
    );
    println!(
        "VCAN missing {name}: {failures_while_missing} open attempts in 200 ms, error: {}",
        sender.link_error().unwrap()
    );

    let iface = CanInterface::create_vcan(name, None).expect("create vcan1 over netlink");
    iface.bring_up().expect("bring vcan1 up");
    let created = Instant::now();
    let listener = socketcan::CanSocket::open(name).unwrap();
    let mut waited = 0;
    while !sender.link_up() && waited < 100 {
        step(&mut sender, 1);
        waited += 1;
    }
    assert!(sender.link_up(), "did not connect after vcan1 appeared");
    println!(
        "VCAN {name} created: sender connected after {:?}",
        created.elapsed()
    );
    step(&mut sender, 3);
    use socketcan::{EmbeddedFrame, Frame};
    let f = listener
        .read_frame_timeout(Duration::from_secs(1))
        .expect("a frame on vcan1");
    assert_eq!(f.raw_id(), SPEED_LIMIT_ID as u32);
    let cmd = SpeedLimitFrame::decode(&WireFrame::new(SPEED_LIMIT_ID, f.data()).unwrap()).unwrap();
    assert_eq!(cmd.source, LimitSource::Startup);

    iface.bring_down().unwrap();
    step(&mut sender, 5);
    assert!(
        !sender.link_up(),
        "sending on a downed interface must take the link down"
    );
    let err = sender.link_error().cloned();
    println!("VCAN {name} down: link error {err:?}");
    iface.bring_up().unwrap();
    let mut waited = 0;
    while !sender.link_up() && waited < 100 {
        step(&mut sender, 1);
        waited += 1;
    }
    assert!(sender.link_up(), "did not reopen after vcan1 came back");
    assert!(sender.stats().link_failures >= 1 && sender.stats().opens >= 2);
    println!("VCAN {name} back up: reopened; stats {:?}", sender.stats());
    let _ = iface.delete();
}

/// The sender on vcan0 at 20 ms, a vehicle receiver on another socket: map-derived limits
/// arrive and are applied, the vehicle's status comes back, and when the pose stops the
/// watchdog's safe speed reaches the vehicle.
#[test]
fn sender_to_vehicle_over_vcan0_with_watchdog() {
    if no_can() {
        return;
    }
    let iface = "vcan0";
    let clock = MonotonicClock::new();
    let maps = Latest::<FusedMap<W, W>>::new();
    let poses = Latest::<Pose>::new();
    let sent = Arc::new(Mutex::new(Vec::new()));
    let cfg = SenderConfig {
        period: Duration::from_millis(20),
        heartbeat_period: Duration::from_millis(100),
        pose_timeout: Duration::from_millis(200),
        map_timeout: Duration::from_millis(500),
        ..SenderConfig::default()
    };
    let bus = Recording {
        inner: SocketCanBus::new(iface),
        sent: Arc::clone(&sent),
    };
    // The vehicle listens before the sender starts, so it sees every frame.
    let vehicle_socket =
        socketcan::CanSocket::open(iface).expect("vcan0 (the guest's init creates it)");
    let stop = Arc::new(AtomicBool::new(false));

    let vehicle = {
        let stop = Arc::clone(&stop);
        thread::spawn(move || {
            use socketcan::{EmbeddedFrame, Frame, StandardId};
            // Times on the sender's clock, so latencies compare with its input stamps.
            let ms = || clock.now().as_millis() as u32;
            let mut rx = SpeedLimitReceiver::new(RxConfig::default());
            let mut timeline = Vec::new();
            let mut received = 0u32;
            let mut next_status = 0u32;
            let mut last_limit = None;
            while !stop.load(Ordering::Relaxed) {
                let now = ms();
                if let Ok(f) = vehicle_socket.read_frame_timeout(Duration::from_millis(5))
                    && f.raw_id() == SPEED_LIMIT_ID as u32
                {
                    received += 1;
                    let w = WireFrame::new(SPEED_LIMIT_ID, f.data()).unwrap();
                    let at = ms();
                    let _ = rx.on_frame(&w, at);
                    // The limit as of this frame: judged after the loop, a scheduling pause of
                    // the TCG guest longer than the receiver's timeout would read as a timeout.
                    last_limit = Some(rx.limit(at));
                    timeline.push((clock.now(), SpeedLimitFrame::decode(&w).unwrap()));
                }
                if now >= next_status {
                    next_status = now + 50;
                    let s = rx.status_frame(now).encode();
                    let f = socketcan::CanFrame::new(
                        StandardId::new(VEHICLE_STATUS_ID).unwrap(),
                        s.payload(),
                    )
                    .unwrap();
                    vehicle_socket.write_frame(&f).unwrap();
                }
            }
            (received, rx.rejected(), last_limit, timeline)
        })
    };

    let t0 = clock.now();
    maps.update(t0, road_map, |_| {});
    poses.publish(Pose::new(0.0, 0.0, 0.0), t0);
    let sender = {
        let (stop, maps, poses, clock) = (Arc::clone(&stop), maps.clone(), poses.clone(), clock);
        thread::spawn(move || {
            let mut s = SpeedLimitSender::new(cfg, bus, maps, poses, clock).unwrap();
            s.run_until(&stop);
            (*s.stats(), s.vehicle_status())
        })
    };
    // Inputs: map every 100 ms throughout, pose every 20 ms for the first second only.
    let mut last_pose = t0;
    while clock.now() - t0 < Duration::from_millis(1800) {
        let now = clock.now();
        if now - t0 < Duration::from_millis(1000) {
            poses.publish(Pose::new(0.0, 0.0, 0.0), now);
            last_pose = now;
        }
        if (now - t0).as_millis() % 100 < 20 {
            maps.update(now, road_map, |_| {});
        }
        thread::sleep(Duration::from_millis(20));
    }
    stop.store(true, Ordering::Relaxed);
    let (stats, vehicle_status) = sender.join().unwrap();
    let (received, rejected, final_limit, timeline) = vehicle.join().unwrap();

    println!();
    for f in sent.lock().unwrap().iter() {
        let data: String = f.payload().iter().map(|b| format!("{b:02x}")).collect();
        println!("SENT {:03x} {data}", f.id);
    }
    let map_frames = timeline
        .iter()
        .filter(|(_, c)| c.source == LimitSource::Map)
        .count();
    let first_safe = timeline
        .iter()
        .find(|(_, c)| c.source == LimitSource::StalePose)
        .map(|(t, c)| (*t, *c));
    println!(
        "VCAN vcan0: sender stats {stats:?}; vehicle received {received} speed-limit frames, rejected {rejected}, {map_frames} map-derived"
    );
    assert!(stats.limits_sent >= 50, "{stats:?}");
    assert_eq!(
        rejected, 0,
        "the vehicle rejected frames from a healthy sender"
    );
    assert!(map_frames >= 20);
    assert!(
        timeline
            .iter()
            .filter(|(_, c)| c.source == LimitSource::Map)
            .all(|(_, c)| c.limit.raw() == 250)
    );
    let (t_safe, safe) = first_safe.expect("the watchdog's safe speed never reached the vehicle");
    assert_eq!(safe.limit.raw(), 0);
    assert!(
        safe.input_age_ms >= 200,
        "safe speed before the pose timeout: age {}",
        safe.input_age_ms
    );
    let since_last_pose = t_safe.saturating_sub(last_pose);
    println!(
        "VCAN watchdog: first safe-speed frame at the vehicle {since_last_pose:?} after the last pose (timeout 200 ms, period 20 ms), carried input age {} ms",
        safe.input_age_ms
    );
    // After the watchdog fired, every command is the safe speed, and the vehicle was tracking
    // them (not falling back on its own timeout) when the last one arrived.
    assert!(
        timeline
            .iter()
            .filter(|(t, _)| *t >= t_safe)
            .all(|(_, c)| c.source != LimitSource::Map && c.limit.raw() == 0),
        "a non-safe command after the pose went stale"
    );
    let final_limit = final_limit.expect("no speed-limit frame received");
    assert_eq!(final_limit.limit.raw(), 0);
    assert_eq!(
        final_limit.state,
        VehicleRxState::Tracking,
        "safe-speed commands keep arriving"
    );
    let (status, _) = vehicle_status.expect("the sender never saw the vehicle's status");
    assert_eq!(status.applied.raw(), 0);
    assert!(
        stats.vehicle_status_rx >= 10 && stats.vehicle_status_rejected == 0,
        "{stats:?}"
    );
}
