//! Links fitam-core's and firmware-bridge's (protocol, receiver, limit) public API into a freestanding binary (see Cargo.toml). Running it is
//! optional; `.ci/run` runs it on Linux and checks its exit status.

#![no_std]
#![no_main]

use core::mem::MaybeUninit;
use core::panic::PanicInfo;

use firmware_bridge::limit::{GridView, LimitConfig, speed_limit};
use firmware_bridge::protocol::{Counter4, LimitSource, SpeedLimit, SpeedLimitFrame};
use firmware_bridge::rx::{RxConfig, SpeedLimitReceiver};
use fitam_core::config::FitamConfig;
use fitam_core::label::{CellObservation, LocalCostmap, label_frame};
use fitam_core::message::{FusedMap, MapStamp};
use fitam_core::{CellIndex, KalmanGrid, PolarGeometry, Pose, SliceLayout};

type Grid = KalmanGrid<128, 128>;

// Vehicle-controller style storage: statics, no heap.
static mut GRID: MaybeUninit<Grid> = MaybeUninit::uninit();
static mut MAP: FusedMap<128, 128> = FusedMap::zeroed();

struct Road;
impl LocalCostmap for Road {
    fn observation(&self, c: CellIndex) -> Option<CellObservation> {
        Some(CellObservation::Known(if c.y.abs() < 10 {
            0.2
        } else {
            2.0
        }))
    }
}

fn run() -> Result<i32, ()> {
    let cfg = FitamConfig::default();
    cfg.validate().map_err(|_| ())?;
    let geometry = PolarGeometry::new(&cfg.polar, cfg.map.resolution).map_err(|_| ())?;
    let layout = SliceLayout::new(&cfg.polar, 1024).map_err(|_| ())?;
    let pose = Pose::new(1.5, -2.0, 0.3);
    let robot = pose.cell(cfg.map.resolution).map_err(|_| ())?;
    // SAFETY: single-threaded program; each static is borrowed once.
    let grid =
        unsafe { Grid::init_in_place(&mut *(&raw mut GRID), cfg.fusion, CellIndex::new(-64, -64)) }
            .map_err(|_| ())?;
    grid.center_on(robot);
    let mut frame = [fitam_core::Measurement {
        cost: 1.0,
        variance: 0.5,
        class: 0,
    }; 96];
    let b = geometry.bin_count();
    label_frame(
        &geometry,
        robot,
        layout.left_yaw(pose.yaw),
        0..geometry.slice_count(),
        &Road,
        &cfg.classes,
        &cfg.label,
        |fb| -> Result<(), ()> {
            let label = fb.label.map_or(0, |l| l.class);
            let p = cfg.classes.gt_distribution(label);
            frame[fb.slice * b + fb.bin] = cfg
                .classes
                .decode(&p, cfg.classes.variance_model)
                .map_err(|_| ())?;
            Ok(())
        },
    )
    .map_err(|_| ())?;
    grid.observe_local(robot, 0.2).map_err(|_| ())?;
    grid.fuse_frame(&geometry, robot, layout.left_yaw(pose.yaw), &frame)
        .map_err(|_| ())?;
    grid.process_noise_step();
    // SAFETY: as above.
    let map = unsafe { &mut *(&raw mut MAP) };
    map.fill_from_grid(
        grid,
        MapStamp {
            seq: 1,
            stamp_ns: 0,
            model_id: 0,
            resolution_m: 1.0,
            byte_min_cost: 0.2,
            byte_max_cost: 10.0,
        },
    );
    // The bridge: limit from the map, CAN frame encode, vehicle-side decode and timeout.
    let decision = speed_limit(map, &pose, &LimitConfig::default()).map_err(|_| ())?;
    let from_grid = speed_limit(
        &GridView {
            grid,
            resolution_m: 1.0,
        },
        &pose,
        &LimitConfig::default(),
    )
    .map_err(|_| ())?;
    let frame = SpeedLimitFrame {
        limit: SpeedLimit::from_mps(decision.limit_mps).map_err(|_| ())?,
        source: LimitSource::Map,
        reasons: decision.reasons,
        input_age_ms: 12,
        counter: Counter4::ZERO,
    };
    let mut rx = SpeedLimitReceiver::new(RxConfig::default());
    let got = rx.on_frame(&frame.encode(), 1000).map_err(|_| ())?.command;
    let replay_rejected = rx.on_frame(&frame.encode(), 1010).is_err();
    let applied = rx.limit(1100).limit;
    let timed_out = rx.limit(1201).limit == SpeedLimit::ZERO;
    let bridge_ok = got == frame
        && replay_rejected
        && applied == frame.limit
        && timed_out
        && decision.limit_mps == from_grid.limit_mps
        && decision.limit_mps > 0.0;
    // Exit 0 only if the road ahead became confident and cheap and the bridge's CAN round trip
    // held.
    let ahead = grid.planning_cost(robot.offset(60, 0)).ok_or(())?;
    Ok(
        if ahead < 0.5 && map.costmap[64][64 + 60] < 100 && bridge_ok {
            0
        } else {
            1
        },
    )
}

unsafe extern "C" {
    fn exit(code: i32) -> !;
}

/// Entered from the C runtime's start files (statically linked libc), which set up the
/// process before calling it.
#[unsafe(no_mangle)]
pub extern "C" fn main(_argc: i32, _argv: *const *const u8) -> i32 {
    run().unwrap_or(2)
}

#[panic_handler]
fn panic(_: &PanicInfo) -> ! {
    // SAFETY: as above.
    unsafe { exit(101) }
}

// The precompiled host libcore references it even with panic = abort.
#[unsafe(no_mangle)]
pub extern "C" fn rust_eh_personality() {}
