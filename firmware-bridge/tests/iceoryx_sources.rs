//! The sender fed by fitam's iceoryx2 services: a fused map and poses published in shared
//! memory become speed-limit frames; when the map stops coming, the watchdog stops the vehicle.

use std::time::Duration;

use firmware_bridge::clock::{Clock, ManualClock};
use firmware_bridge::iceoryx::{IceoryxMapSource, IceoryxPoseSource};
use firmware_bridge::protocol::{LimitSource, SPEED_LIMIT_ID, SpeedLimitFrame};
use firmware_bridge::sender::{SenderConfig, SpeedLimitSender};
use firmware_bridge::transport::MockBus;
use fitam_core::message::FusedMap;
use fitam_ipc::{FusedMapMsg, MAP_WINDOW, PoseMsg, Topic};

/// Publishes a map of uniform, known `cost` around the origin.
fn publish_map(
    maps: &fitam_ipc::iceoryx2::port::publisher::Publisher<
        fitam_ipc::iceoryx2::prelude::ipc::Service,
        FusedMapMsg,
        (),
    >,
    seq: u64,
    cost: f32,
) {
    let mut s = maps.loan_uninit().unwrap();
    let p = s.payload_mut().as_mut_ptr();
    // SAFETY: every bit pattern is a valid map; zeroed, then the fields set.
    let s = unsafe {
        std::ptr::write_bytes(p, 0, 1);
        let m: &mut FusedMap<MAP_WINDOW, MAP_WINDOW> = &mut (*p).0;
        m.header.seq = seq;
        m.header.resolution_m = 1.0;
        m.header.origin_cell_x = -(MAP_WINDOW as i32) / 2;
        m.header.origin_cell_y = -(MAP_WINDOW as i32) / 2;
        m.header.unknown_cost = 1.0;
        for row in m.cost.iter_mut() {
            row.fill(cost);
        }
        for row in m.costmap.iter_mut() {
            row.fill(10);
        }
        s.assume_init()
    };
    s.send().unwrap();
}

fn limit_frames(bus: &MockBus) -> Vec<SpeedLimitFrame> {
    bus.take_sent()
        .into_iter()
        .filter(|f| f.id == SPEED_LIMIT_ID)
        .map(|f| SpeedLimitFrame::decode(&f).unwrap())
        .collect()
}

#[test]
fn maps_and_poses_over_iceoryx2_drive_the_limit_and_the_watchdog() {
    let prefix = format!("fitam_bridge_test_{}", std::process::id());
    fitam_ipc::quiet_logging();
    let (node, _) = fitam_ipc::create_node("fitam_bridge_test_publisher").unwrap();
    let maps = fitam_ipc::publisher::<FusedMapMsg>(&node, &prefix, Topic::FusedMap).unwrap();
    let poses = fitam_ipc::publisher::<PoseMsg>(&node, &prefix, Topic::Pose).unwrap();

    let clock = ManualClock::at(Duration::from_secs(10));
    let map_source = IceoryxMapSource::connect(&prefix, clock.clone()).unwrap();
    let pose_source = IceoryxPoseSource::connect(&prefix, clock.clone()).unwrap();
    let bus = MockBus::new();
    let cfg = SenderConfig::default();
    let mut sender =
        SpeedLimitSender::new(cfg, bus.clone(), map_source, pose_source, clock.clone()).unwrap();

    // Nothing published yet: the safe speed.
    sender.cycle();
    let f = limit_frames(&bus);
    assert_eq!(f.last().unwrap().limit.mps(), cfg.safe_speed_mps);

    // Terrain at 0.5 s/m (2 m/s) under the robot at the origin: the limit follows the map.
    let pose = PoseMsg {
        seq: 1,
        stamp_ns: 1,
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
        map_epoch: 1,
    };
    poses.send_copy(pose).unwrap();
    publish_map(&maps, 1, 0.5);
    clock.advance(cfg.period);
    sender.cycle();
    let f = limit_frames(&bus);
    let last = f.last().unwrap();
    assert!((last.limit.mps() - 2.0).abs() < 0.011, "{last:?}");
    assert_eq!(last.source, LimitSource::Map);

    // A NaN pose is skipped; the last good one stays in use.
    poses
        .send_copy(PoseMsg {
            x_m: f64::NAN,
            ..pose
        })
        .unwrap();
    // Faster terrain in a newer map: the newest sample wins.
    publish_map(&maps, 2, 0.25);
    clock.advance(cfg.period);
    sender.cycle();
    let last = *limit_frames(&bus).last().unwrap();
    assert!((last.limit.mps() - 4.0).abs() < 0.011, "{last:?}");

    // No new map for longer than the map timeout (poses keep coming): the safe speed.
    for _ in 0..((cfg.map_timeout.as_millis() / cfg.period.as_millis()) + 2) {
        poses.send_copy(pose).unwrap();
        clock.advance(cfg.period);
        sender.cycle();
    }
    let last = *limit_frames(&bus).last().unwrap();
    assert_eq!(last.limit.mps(), cfg.safe_speed_mps, "{last:?}");
    assert_eq!(last.source, LimitSource::StaleMap);
    assert!(clock.now() > Duration::from_secs(10) + cfg.map_timeout);
}
