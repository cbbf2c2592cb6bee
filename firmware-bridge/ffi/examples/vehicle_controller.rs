//! A vehicle controller, no_std and without an allocator, that links the protocol and applies
//! the received limit: a CAN receive interrupt hands frames to the receiver, and a 10 ms
//! control loop commands `min(driver request, applied limit)` through a rate-limited speed
//! controller. The bus is simulated by a robot that sends 0x2A0 every 50 ms, including a
//! corrupted frame and a replay, and then falls silent: the vehicle must stop.
//!
//! Run: `cd firmware-bridge/ffi && cargo run --example vehicle_controller` (exit 0 = all
//! expectations held; it prints a short trace through libc's `write`).

#![no_std]
#![no_main]

// The panic handler and C runtime glue live in the library.
extern crate fitam_bridge;

use firmware_bridge::protocol::{
    Counter4, LimitReasons, LimitSource, SPEED_LIMIT_ID, SpeedLimit, SpeedLimitFrame,
    VehicleRxState, WireFrame,
};
use firmware_bridge::rx::{RxConfig, SpeedLimitReceiver};

unsafe extern "C" {
    fn write(fd: i32, buf: *const u8, len: usize) -> isize;
}

fn print(s: &str) {
    // SAFETY: a valid buffer of s.len() bytes.
    unsafe { write(1, s.as_ptr(), s.len()) };
}

/// Formats an unsigned number without alloc.
fn print_num(mut v: u32) {
    let mut buf = [0u8; 10];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    print(core::str::from_utf8(&buf[i..]).unwrap_or("?"));
}

/// Receive mailbox filled by the CAN interrupt (here: the simulated robot), drained by the
/// control loop. Single-threaded, so a plain struct owned by `main` stands in for it.
struct Mailbox {
    frames: [WireFrame; 4],
    len: usize,
}

impl Mailbox {
    fn push(&mut self, f: WireFrame) {
        if self.len < self.frames.len() {
            self.frames[self.len] = f;
            self.len += 1;
        }
    }
}

/// The robot side of the simulation: one command every 50 ms until `silent_from_ms`.
fn robot_frame(t_ms: u32, counter: &mut Counter4) -> Option<WireFrame> {
    if !t_ms.is_multiple_of(50) || t_ms >= 2000 {
        return None;
    }
    // 3.0 m/s, then slow terrain ahead: 1.2 m/s from 1 s on.
    let limit = if t_ms < 1000 { 300 } else { 120 };
    let f = SpeedLimitFrame {
        limit: SpeedLimit::from_raw(limit)?,
        source: LimitSource::Map,
        reasons: LimitReasons::LOOKAHEAD,
        input_age_ms: 20,
        counter: *counter,
    };
    *counter = counter.next();
    Some(f.encode())
}

fn run() -> i32 {
    let mut rx = SpeedLimitReceiver::new(RxConfig {
        timeout_ms: 200,
        safe_limit: SpeedLimit::ZERO,
        max_counter_delta: 2,
    });
    let mut mailbox = Mailbox {
        frames: [WireFrame::default(); 4],
        len: 0,
    };
    let mut counter = Counter4::ZERO;
    let mut last_good: Option<WireFrame> = None;
    let driver_request_mps = 4.0f32;
    let accel = 2.0f32; // m/s² either way
    let dt = 0.01f32;
    let mut speed = 0.0f32;
    let mut rejected_corrupt = false;
    let mut rejected_replay = false;
    let mut max_speed_over_limit = 0.0f32;
    let mut stopped_at = None;

    for t_ms in (0..3000u32).step_by(10) {
        // "Interrupt": frames arriving on the bus.
        if let Some(f) = robot_frame(t_ms, &mut counter) {
            if t_ms == 500 {
                let mut bad = f;
                bad.data[0] ^= 0x04; // a bit error the transceiver let through
                mailbox.push(bad);
            } else {
                mailbox.push(f);
                if t_ms == 700
                    && let Some(old) = last_good
                {
                    mailbox.push(old); // a duplicated (replayed) frame
                }
                last_good = Some(f);
            }
        }
        // Control loop: drain the mailbox, then apply.
        for f in &mailbox.frames[..mailbox.len] {
            if f.id != SPEED_LIMIT_ID {
                continue;
            }
            if let Err(e) = rx.on_frame(f, t_ms) {
                match t_ms {
                    500 => rejected_corrupt = true,
                    700 => rejected_replay = true,
                    _ => {}
                }
                let _ = e;
            }
        }
        mailbox.len = 0;
        let applied = rx.limit(t_ms);
        let target = driver_request_mps.min(applied.limit.mps());
        let before = speed;
        speed = if speed < target {
            (speed + accel * dt).min(target)
        } else {
            (speed - accel * dt).max(target)
        };
        // Braking down to a lower limit takes time, but the controller never speeds up past one.
        if speed > before && speed > applied.limit.mps() {
            max_speed_over_limit = max_speed_over_limit.max(speed - applied.limit.mps());
        }
        if applied.state == VehicleRxState::TimedOut && speed == 0.0 && stopped_at.is_none() {
            stopped_at = Some(t_ms);
        }
        if t_ms.is_multiple_of(500) {
            print("t=");
            print_num(t_ms);
            print(" ms  limit=");
            print_num(applied.limit.raw() as u32);
            print(" cm/s  speed=");
            print_num((speed * 100.0) as u32);
            print(" cm/s  state=");
            print_num(applied.state as u32);
            print("\n");
        }
    }
    // Robot silent from 2000 ms; last frame at 1950, timeout 200 ms → safe speed from 2151 ms,
    // then 1.2 m/s at 2 m/s² → stopped 600 ms later.
    let ok = rejected_corrupt
        && rejected_replay
        && max_speed_over_limit == 0.0
        && rx.rejected() == 2
        && stopped_at.is_some_and(|t| (2150..=2800).contains(&t));
    print(if ok {
        "vehicle controller: limits applied, bad frames rejected, stopped after the timeout\n"
    } else {
        "vehicle controller: FAILED\n"
    });
    if let Some(t) = stopped_at {
        print("stopped at t=");
        print_num(t);
        print(" ms\n");
    }
    if ok { 0 } else { 1 }
}

/// Entered from the C runtime's start files.
#[unsafe(no_mangle)]
pub extern "C" fn main(_argc: i32, _argv: *const *const u8) -> i32 {
    run()
}
