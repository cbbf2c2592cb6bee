//! Soak and fault test of the robot path (issue 16): the perception node (`node::run`, as
//! `fitam run` runs it), the speed-limit sender on the node's map and the pose topic, and a
//! publisher of poses (50 Hz), camera frames (10 Hz) and local costmaps (5 Hz), all on
//! iceoryx2, for `FITAM_SOAK_SECONDS` (default 60 s; the README's figures come from 600 s).
//!
//! Seeded random faults: NaN poses, frames of the wrong size, frames older than any pose
//! (out of order), local costmaps with a negative cost, out-of-order poses, bursts (30 frames
//! and 200 poses at once), publisher restarts (its iceoryx2 node dropped and made again),
//! camera stalls (no frames for 1.5 s: the map goes stale), full stalls (nothing for 1 s: the
//! pose goes stale), localisation resets (a new map epoch), a subscriber that reads one map
//! every 3 s, and CAN bus-off on the sender's bus (the mock transport; a virtual CAN interface
//! cannot go bus-off, and the qemu guest test covers the interface going down).
//!
//! It asserts: nothing panics; the RSS stays bounded (and, in runs of 5 min or more, shows no
//! trend); every bad pose and local costmap is counted, and every bad frame is counted unless
//! the camera queue (two frames, oldest dropped) lost it in a burst; no map limit is commanded
//! on a stale map; the sender decides every period, so the safe speed comes within one period
//! of an input going stale, and after every stall within the timeout plus two periods; the
//! sender reopens after every bus-off. It prints the map latency (frame stamp → map received
//! by a planner), p50 / p99 / max.

mod common;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use firmware_bridge::clock::{Clock, MonotonicClock};
use firmware_bridge::iceoryx::{IceoryxMapSource, IceoryxPoseSource};
use firmware_bridge::protocol::LimitSource;
use firmware_bridge::sender::{SenderConfig, SpeedLimitSender};
use firmware_bridge::transport::{BusEvent, ErrorFrameInfo, MockBus};
use fitam_core::FitamConfig;
use fitam_core::camera::CameraIntrinsics;
use fitam_ipc::{
    self as ipc, CameraFrameMsg, FRAME_CAPACITY, FrameHeader, FusedMapMsg, LOCAL_SIDE,
    LocalCostmapMsg, LocalHeader, PoseMsg, Topic,
};
use fitam_runtime::node::{self, NodeConfig, RunSummary};
use iceoryx2::prelude::ipc::Service;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const W: u32 = 1024;
const H: u32 = 64;

fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// What the publisher sent that the node must reject, per input.
#[derive(Debug, Default, Clone, Copy)]
struct Injected {
    bad_poses: u64,
    bad_frames: u64,
    bad_locals: u64,
    frames: u64,
    bursts: u64,
    restarts: u64,
    camera_stalls: u64,
    full_stalls: u64,
    epochs: u64,
}

/// When each stall began (clock time): poses stop (full) or frames stop (camera).
#[derive(Debug, Default)]
struct Stalls {
    full: Vec<Duration>,
    camera: Vec<Duration>,
}

struct Publisher {
    _node: iceoryx2::node::Node<Service>,
    poses: iceoryx2::port::publisher::Publisher<Service, PoseMsg, ()>,
    frames: iceoryx2::port::publisher::Publisher<Service, CameraFrameMsg, ()>,
    locals: iceoryx2::port::publisher::Publisher<Service, LocalCostmapMsg, ()>,
}

impl Publisher {
    fn new(prefix: &str) -> Self {
        let (node, _) = ipc::create_node("fitam_soak_robot").unwrap();
        Self {
            poses: ipc::publisher(&node, prefix, Topic::Pose).unwrap(),
            frames: ipc::publisher(&node, prefix, Topic::Camera).unwrap(),
            locals: ipc::publisher(&node, prefix, Topic::LocalCostmap).unwrap(),
            _node: node,
        }
    }

    fn frame(&self, header: FrameHeader, pixels: &[u8]) {
        let mut s = self.frames.loan_uninit().unwrap();
        let m = s.payload_mut().as_mut_ptr();
        // SAFETY: the header and every byte are written before assume_init.
        let s = unsafe {
            std::ptr::addr_of_mut!((*m).header).write(header);
            let d = std::ptr::addr_of_mut!((*m).data) as *mut u8;
            std::ptr::write_bytes(d, 0, FRAME_CAPACITY);
            std::ptr::copy_nonoverlapping(pixels.as_ptr(), d, pixels.len().min(FRAME_CAPACITY));
            s.assume_init()
        };
        s.send().unwrap();
    }

    fn local(&self, header: LocalHeader, cost: impl Fn(usize) -> f32) {
        let mut s = self.locals.loan_uninit().unwrap();
        let m = s.payload_mut().as_mut_ptr();
        // SAFETY: as above.
        let s = unsafe {
            std::ptr::addr_of_mut!((*m).header).write(header);
            let c = std::ptr::addr_of_mut!((*m).cost) as *mut f32;
            for i in 0..LOCAL_SIDE * LOCAL_SIDE {
                c.add(i).write(cost(i));
            }
            s.assume_init()
        };
        s.send().unwrap();
    }
}

/// The robot: drives a 60 m circle at 2 m/s and publishes at its sensors' rates, with faults.
fn publish(prefix: &str, clock: MonotonicClock, seconds: f64, seed: u64) -> (Injected, Stalls) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut publisher = Publisher::new(prefix);
    let mut n = Injected::default();
    let mut stalls = Stalls::default();
    let (mut seq, mut epoch) = (0u64, 1u32);
    let pixels: Vec<u8> = (0..(W * H * 3) as usize)
        .map(|i| ((i / 3 % 89) * 5 + (i % 3) * 70) as u8)
        .collect();
    let start = clock.now();
    let mut tick = 0u64; // 20 ms ticks
    let mut camera_stall_until = Duration::ZERO;
    while (clock.now() - start).as_secs_f64() < seconds {
        tick += 1;
        let next = start + Duration::from_millis(20 * tick);
        clock.sleep_until(next);
        let now = clock.now();
        let stamp = now.as_nanos() as u64;
        let angle = (now - start).as_secs_f64() * 2.0 / 60.0;
        let (x, y, yaw) = (
            500.0 + 60.0 * angle.cos(),
            500.0 + 60.0 * angle.sin(),
            (angle + std::f64::consts::FRAC_PI_2) as f32,
        );
        seq += 1;
        let mut pose = PoseMsg {
            seq,
            stamp_ns: stamp,
            x_m: x,
            y_m: y,
            yaw_rad: yaw,
            map_epoch: epoch,
        };
        // Faults, drawn once per 100 ms camera cycle.
        let camera_cycle = tick.is_multiple_of(5);
        let fault: f64 = if camera_cycle { rng.random() } else { 1.0 };
        if fault < 0.004 {
            // Full stall: nothing for a second (the pose goes stale at the sender).
            n.full_stalls += 1;
            stalls.full.push(now);
            clock.sleep_until(clock.now() + Duration::from_secs(1));
            tick = ((clock.now() - start).as_millis() / 20) as u64;
            continue;
        } else if fault < 0.008 {
            n.camera_stalls += 1;
            stalls.camera.push(now);
            camera_stall_until = now + Duration::from_millis(1500);
        } else if fault < 0.012 {
            n.restarts += 1;
            drop(publisher);
            publisher = Publisher::new(prefix);
        } else if fault < 0.014 {
            n.epochs += 1;
            epoch += 1;
            pose.map_epoch = epoch;
        }
        if (0.014..0.034).contains(&fault) {
            n.bad_poses += 1;
            let mut bad = pose;
            bad.x_m = f64::NAN;
            publisher.poses.send_copy(bad).unwrap();
        }
        if (0.034..0.054).contains(&fault) {
            // Out of order: an older, valid pose arrives late (accepted and sorted in).
            let mut late = pose;
            late.stamp_ns = stamp.saturating_sub(60_000_000);
            publisher.poses.send_copy(late).unwrap();
        }
        publisher.poses.send_copy(pose).unwrap();
        if !camera_cycle || now < camera_stall_until {
            continue;
        }
        let header = FrameHeader {
            seq,
            stamp_ns: stamp,
            left_yaw_rad: yaw,
            ..FrameHeader::default()
        }
        .with_camera(&CameraIntrinsics {
            width: W,
            height: H,
            ..CameraIntrinsics::default()
        });
        if (0.054..0.074).contains(&fault) {
            n.bad_frames += 1;
            n.frames += 1;
            publisher.frame(
                FrameHeader {
                    width: W / 2,
                    ..header
                },
                &pixels,
            );
        } else if (0.074..0.09).contains(&fault) {
            // Out of order: a frame older than every pose the node keeps.
            n.bad_frames += 1;
            n.frames += 1;
            publisher.frame(
                FrameHeader {
                    stamp_ns: stamp.saturating_sub(30_000_000_000),
                    ..header
                },
                &pixels,
            );
        } else if (0.09..0.1).contains(&fault) {
            n.bursts += 1;
            for i in 0..200u64 {
                publisher
                    .poses
                    .send_copy(PoseMsg {
                        seq: seq + i,
                        ..pose
                    })
                    .unwrap();
            }
            for _ in 0..30 {
                n.frames += 1;
                publisher.frame(header, &pixels);
            }
        }
        n.frames += 1;
        publisher.frame(header, &pixels);
        if tick.is_multiple_of(10) {
            let (cx, cy) = (x.floor() as i32 - 32, y.floor() as i32 - 32);
            let local = LocalHeader {
                seq,
                stamp_ns: stamp,
                origin_cell_x: cx,
                origin_cell_y: cy,
                width: 64,
                height: 64,
                resolution_m: 1.0,
                map_epoch: epoch,
            };
            if (0.1..0.13).contains(&fault) {
                n.bad_locals += 1;
                publisher.local(local, |i| if i == 77 { -1.0 } else { 0.5 });
            } else {
                publisher.local(local, |i| if i % 7 == 0 { f32::NAN } else { 0.5 });
            }
        }
    }
    (n, stalls)
}

#[derive(Debug, Default)]
struct SenderLog {
    /// Every cycle: its time, its command's source and input age (ms).
    cycles: Vec<(Duration, LimitSource, u16)>,
    bus_offs_injected: u64,
    bus_off: u64,
    opens: u64,
}

/// For each stall beginning at `t`: how long until the sender's first safe cycle after it.
fn safe_after(log: &SenderLog, stalls: &[Duration]) -> Vec<Duration> {
    stalls
        .iter()
        .filter_map(|&t| {
            log.cycles
                .iter()
                .find(|(at, source, _)| *at >= t && *source != LimitSource::Map)
                .map(|(at, _, _)| *at - t)
        })
        .collect()
}

#[test]
fn robot_path_soak_with_faults() {
    let seconds: f64 = std::env::var("FITAM_SOAK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60.0);
    ipc::quiet_logging();
    let dir = std::env::temp_dir().join(format!("fitam-soak-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let fitam = FitamConfig::default();
    common::decisive_model(&fitam, W, H, 11)
        .save(dir.join("model"))
        .unwrap();
    let prefix = format!("fitam_soak_{}", std::process::id());
    let cfg = NodeConfig {
        model: dir.join("model"),
        service_prefix: prefix.clone(),
        node_name: format!("{prefix}_perception"),
        ..NodeConfig::default()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let clock = MonotonicClock::new();

    let node = {
        let (cfg, stop) = (cfg.clone(), stop.clone());
        thread::spawn(move || node::run(&cfg, Some(&stop)).map_err(|e| e.to_string()))
    };
    // Let the node come up (it opens the services) before anything subscribes.
    thread::sleep(Duration::from_millis(1500));

    // A planner reading every map (latency), and one that stalls.
    let latencies = Arc::new(Mutex::new(Vec::<u64>::new()));
    let maps_seen = Arc::new(AtomicU64::new(0));
    let planner = {
        let (prefix, stop, lat, seen) = (
            prefix.clone(),
            stop.clone(),
            latencies.clone(),
            maps_seen.clone(),
        );
        thread::spawn(move || {
            let (node, _) = ipc::create_node("fitam_soak_planner").unwrap();
            let maps = ipc::subscriber::<FusedMapMsg>(&node, &prefix, Topic::FusedMap).unwrap();
            while !stop.load(Ordering::Relaxed) {
                while let Some(s) = maps.receive().unwrap() {
                    let stamp = s.payload().0.header.stamp_ns;
                    let now = clock.now().as_nanos() as u64;
                    lat.lock().unwrap().push(now.saturating_sub(stamp));
                    seen.fetch_add(1, Ordering::Relaxed);
                }
                thread::sleep(Duration::from_millis(1));
            }
        })
    };
    let stalled = {
        let (prefix, stop) = (prefix.clone(), stop.clone());
        thread::spawn(move || {
            let (node, _) = ipc::create_node("fitam_soak_stalled").unwrap();
            let maps = ipc::subscriber::<FusedMapMsg>(&node, &prefix, Topic::FusedMap).unwrap();
            let mut read = 0u64;
            while !stop.load(Ordering::Relaxed) {
                if maps.receive().unwrap().is_some() {
                    read += 1;
                }
                thread::sleep(Duration::from_secs(3));
            }
            read
        })
    };

    // The sender on a mock bus, with bus-off injected.
    let sender = {
        let (prefix, stop) = (prefix.clone(), stop.clone());
        thread::spawn(move || {
            let cfg = SenderConfig::default();
            let bus = MockBus::new();
            let maps = IceoryxMapSource::connect(&prefix, clock).unwrap();
            let poses = IceoryxPoseSource::connect(&prefix, clock).unwrap();
            let mut s = SpeedLimitSender::new(cfg, bus.clone(), maps, poses, clock).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let mut log = SenderLog::default();
            let mut next = clock.now();
            while !stop.load(Ordering::Relaxed) {
                if rng.random::<f64>() < 0.002 {
                    log.bus_offs_injected += 1;
                    bus.inject(BusEvent::Error(ErrorFrameInfo {
                        class: ErrorFrameInfo::BUS_OFF,
                        data: [0; 8],
                    }));
                }
                let r = s.cycle();
                log.cycles
                    .push((r.at, r.command.source, r.command.input_age_ms));
                next += cfg.period;
                let now = clock.now();
                if next < now {
                    next = now;
                }
                clock.sleep_until(next);
            }
            let st = *s.stats();
            log.bus_off = st.bus_off;
            log.opens = st.opens;
            log
        })
    };

    // RSS of the process (node, sender and publisher alike), once a second.
    let rss = {
        let stop = stop.clone();
        thread::spawn(move || {
            let mut samples = Vec::new();
            while !stop.load(Ordering::Relaxed) {
                samples.push(rss_kib());
                thread::sleep(Duration::from_secs(1));
            }
            samples
        })
    };

    let t0 = Instant::now();
    let (injected, stalls) = publish(&prefix, clock, seconds, 2026);
    let wall = t0.elapsed().as_secs_f64();
    thread::sleep(Duration::from_millis(500));
    stop.store(true, Ordering::Relaxed);
    let summary: RunSummary = node.join().unwrap().unwrap();
    planner.join().unwrap();
    let stalled_reads = stalled.join().unwrap();
    let log = sender.join().unwrap();
    let rss = rss.join().unwrap();
    let _ = std::fs::remove_dir_all(&dir);

    let mut lat = std::mem::take(&mut *latencies.lock().unwrap());
    lat.sort_unstable();
    let pct = |p: f64| lat[((lat.len() - 1) as f64 * p) as usize] as f64 / 1e6;
    let st = summary.stats;
    let frames_seen = st.frames_fused + st.frames_rejected;
    // Warm-up: the shared-memory samples are touched for the first time as loans rotate.
    let warm = (rss.len() / 4).max(10);
    let (rss_warm, rss_end) = (rss[warm], *rss.last().unwrap());
    let rss_max = rss[warm..].iter().max().copied().unwrap();
    let rss_tenths: Vec<String> = (0..=10)
        .map(|i| format!("{:.1}", rss[(rss.len() - 1) * i / 10] as f64 / 1024.0))
        .collect();
    let sender_cfg = SenderConfig::default();
    let after_full = safe_after(&log, &stalls.full);
    let after_camera = safe_after(&log, &stalls.camera);
    let max_ms = |v: &[Duration]| v.iter().max().map_or(0, |d| d.as_millis());
    let max_gap = log
        .cycles
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).as_millis())
        .max()
        .unwrap_or(0);
    // A map limit on inputs older than the map timeout (the pose's is checked by the stalls).
    let map_on_stale = log
        .cycles
        .iter()
        .filter(|(_, s, age)| {
            *s == LimitSource::Map && u128::from(*age) > sender_cfg.map_timeout.as_millis()
        })
        .count();
    let safe_cycles = log
        .cycles
        .iter()
        .filter(|c| c.1 != LimitSource::Map)
        .count();
    println!(
        "soak: {wall:.0} s; publisher {injected:?}\n\
         node: {st:?}\n\
         frames lost in the camera queue: {} of {} sent\n\
         maps: {} received by the planner, {stalled_reads} by the stalled subscriber\n\
         map latency (frame stamp → planner): p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms over {} maps\n\
         RSS: {:.1} MiB after warm-up ({} s), {:.1} MiB at the end, {:.1} MiB max; MiB at each \
         tenth of the run: {}\n\
         sender: {} cycles, {} safe, longest gap between cycles {} ms; the safe speed came at \
         most {} ms after a full stall began (pose timeout {} ms) and {} ms after a camera stall \
         began (map timeout {} ms); map limits on stale maps {}; bus-off {} injected / {} seen, \
         {} opens",
        injected.frames - frames_seen,
        injected.frames,
        maps_seen.load(Ordering::Relaxed),
        pct(0.5),
        pct(0.99),
        pct(1.0),
        lat.len(),
        rss_warm as f64 / 1024.0,
        warm,
        rss_end as f64 / 1024.0,
        rss_max as f64 / 1024.0,
        rss_tenths.join(" "),
        log.cycles.len(),
        safe_cycles,
        max_gap,
        max_ms(&after_full),
        sender_cfg.pose_timeout.as_millis(),
        max_ms(&after_camera),
        sender_cfg.map_timeout.as_millis(),
        map_on_stale,
        log.bus_offs_injected,
        log.bus_off,
        log.opens,
    );

    // Every bad input is counted.
    assert_eq!(st.poses_rejected, injected.bad_poses, "bad poses");
    assert_eq!(st.local_rejected, injected.bad_locals, "bad local costmaps");
    if frames_seen == injected.frames {
        assert_eq!(st.frames_rejected, injected.bad_frames, "bad frames");
    } else {
        assert!(st.frames_rejected <= injected.bad_frames, "bad frames");
    }
    assert!(st.frames_fused > 0 && !lat.is_empty(), "no maps");
    // Bounded memory: at most 16 MiB above the figure after warm-up. Pages of the shared-memory
    // samples are first touched as loans rotate, bursts and restarts come, which takes up to a
    // minute; so only runs of 5 min or more check for a trend: the later half's peak within
    // 3 MiB of the earlier half's (a 600 s run varied by 3.3 MiB, with no trend).
    assert!(
        rss_max <= rss_warm + 16 * 1024,
        "RSS grew from {rss_warm} KiB after warm-up to {rss_max} KiB"
    );
    if seconds >= 300.0 {
        let half = warm + (rss.len() - warm) / 2;
        let (early, later) = (
            rss[warm..half].iter().max().copied().unwrap_or(rss_warm),
            rss[half..].iter().max().copied().unwrap_or(rss_warm),
        );
        assert!(
            later <= early + 3 * 1024,
            "RSS trend: peaks {early} KiB then {later} KiB"
        );
    }
    // The safe speed whenever an input goes stale, within one period of it: the sender
    // decides every period (plus 30 ms of scheduling slack on a loaded machine), and after each
    // stall the safe speed comes within the timeout + one period for the last input to be
    // picked up + one period to the next decision (+ the slack).
    assert_eq!(map_on_stale, 0, "a map limit was commanded on a stale map");
    assert!(
        max_gap <= sender_cfg.period.as_millis() + 30,
        "{max_gap} ms between two sender cycles"
    );
    assert_eq!(after_full.len(), stalls.full.len());
    for d in &after_full {
        let bound = sender_cfg.pose_timeout + 2 * sender_cfg.period + Duration::from_millis(30);
        assert!(*d <= bound, "safe speed {d:?} after a full stall");
    }
    assert_eq!(after_camera.len(), stalls.camera.len());
    for d in &after_camera {
        let bound = sender_cfg.map_timeout + 2 * sender_cfg.period + Duration::from_millis(30);
        assert!(*d <= bound, "safe speed {d:?} after a camera stall");
    }
    assert_eq!(log.bus_off, log.bus_offs_injected, "bus-off events");
    assert!(
        log.opens > log.bus_off,
        "the sender reopens after each bus-off"
    );
}
