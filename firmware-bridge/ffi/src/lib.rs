//! C ABI of the FITAM speed-limit protocol, vehicle side: decode and check frames, keep the
//! receiver (counter tracking, timeout → safe speed) in caller-owned storage, encode the
//! status frame. Declared in `firmware-bridge/include/fitam_bridge.h`. no_std, no allocator:
//! `libfitam_bridge.a` links into a bare C controller.
//!
//! Every function checks its pointers and returns a code (`FITAM_OK` or a negative
//! `FITAM_ERR_*`); none panics on input.

#![no_std]
#![deny(missing_docs)]

use core::mem::{align_of, size_of};

use firmware_bridge::protocol::{
    Counter4, FRAME_LEN, LimitReasons, LimitSource, SpeedLimit, SpeedLimitFrame, WireFrame,
    crc8_sae_j1850,
};
use firmware_bridge::rx::{RxConfig, RxError, SpeedLimitReceiver};

/// `FITAM_OK`.
pub const OK: i32 = 0;
/// `FITAM_ERR_INVALID_ARGUMENT`: a null pointer, a length above 8, an uninitialised receiver,
/// or a field out of range on encode.
pub const ERR_INVALID_ARGUMENT: i32 = -10;

/// Bytes of caller storage for a receiver (`FITAM_RX_SIZE`).
pub const RX_SIZE: usize = 64;
const RX_MAGIC: u32 = 0x4649_5458; // "FITX"

#[repr(C)]
struct RxCell {
    magic: u32,
    rx: SpeedLimitReceiver,
}

const _: () = assert!(size_of::<RxCell>() <= RX_SIZE && align_of::<RxCell>() <= 8);

/// `fitam_rx_t`: opaque, 8-byte aligned storage the C side owns (a static, typically).
#[repr(C, align(8))]
pub struct FitamRx {
    opaque: [u8; RX_SIZE],
}

/// `fitam_speed_limit_t`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct FitamSpeedLimit {
    /// Limit, 0.01 m/s per unit, 0…6000.
    pub limit_cmps: u16,
    /// `FITAM_SOURCE_*`.
    pub source: u8,
    /// `FITAM_REASON_*` bits.
    pub reasons: u8,
    /// Age of the sender's inputs, ms.
    pub input_age_ms: u16,
    /// Rolling counter, 0…15.
    pub counter: u8,
    /// Zero.
    pub reserved: u8,
}

fn to_c(f: &SpeedLimitFrame) -> FitamSpeedLimit {
    FitamSpeedLimit {
        limit_cmps: f.limit.raw(),
        source: f.source as u8,
        reasons: f.reasons.bits(),
        input_age_ms: f.input_age_ms,
        counter: f.counter.get(),
        reserved: 0,
    }
}

fn rx_error_code(e: &RxError) -> i32 {
    -(e.code() as i32)
}

/// Builds a frame from C arguments; None for a null pointer, len > 8 or an id above 11 bits.
///
/// # Safety
/// `data` must be null or point to `len` readable bytes.
unsafe fn frame_from(can_id: u32, data: *const u8, len: u8) -> Option<WireFrame> {
    if data.is_null() || len as usize > FRAME_LEN || can_id > 0x7FF {
        return None;
    }
    // SAFETY: non-null and `len` ≤ 8 bytes readable, per the caller's contract.
    let bytes = unsafe { core::slice::from_raw_parts(data, len as usize) };
    WireFrame::new(can_id as u16, bytes)
}

/// `fitam_decode_speed_limit`: checks one frame (id, length, CRC, version, ranges); no
/// counter check.
///
/// # Safety
/// `data` must point to `len` readable bytes and `out` to writable storage (or be null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fitam_decode_speed_limit(
    can_id: u32,
    data: *const u8,
    len: u8,
    out: *mut FitamSpeedLimit,
) -> i32 {
    // SAFETY: forwarded contract.
    let Some(frame) = (unsafe { frame_from(can_id, data, len) }) else {
        return ERR_INVALID_ARGUMENT;
    };
    if out.is_null() {
        return ERR_INVALID_ARGUMENT;
    }
    match SpeedLimitFrame::decode(&frame) {
        Ok(f) => {
            // SAFETY: checked non-null; the caller provides writable storage.
            unsafe { out.write(to_c(&f)) };
            OK
        }
        Err(e) => -(e.code() as i32),
    }
}

/// `fitam_encode_speed_limit`: the 8 data bytes of a command (for tests and C senders).
///
/// # Safety
/// `cmd` must point to a readable command and `out` to 8 writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fitam_encode_speed_limit(
    cmd: *const FitamSpeedLimit,
    out: *mut u8,
) -> i32 {
    if cmd.is_null() || out.is_null() {
        return ERR_INVALID_ARGUMENT;
    }
    // SAFETY: checked non-null.
    let c = unsafe { cmd.read() };
    let (Some(limit), Some(source), Some(reasons)) = (
        SpeedLimit::from_raw(c.limit_cmps),
        LimitSource::from_u8(c.source),
        LimitReasons::from_bits(c.reasons),
    ) else {
        return ERR_INVALID_ARGUMENT;
    };
    if c.counter > 15 {
        return ERR_INVALID_ARGUMENT;
    }
    let frame = SpeedLimitFrame {
        limit,
        source,
        reasons,
        input_age_ms: c.input_age_ms,
        counter: Counter4::wrapping(c.counter),
    }
    .encode();
    // SAFETY: checked non-null; the caller provides 8 writable bytes.
    unsafe { core::ptr::copy_nonoverlapping(frame.data.as_ptr(), out, FRAME_LEN) };
    OK
}

/// `fitam_crc8_sae_j1850`.
///
/// # Safety
/// `data` must point to `len` readable bytes (or be null with `len` 0).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fitam_crc8_sae_j1850(data: *const u8, len: usize) -> u8 {
    if data.is_null() {
        return crc8_sae_j1850(&[]);
    }
    // SAFETY: the caller's contract.
    crc8_sae_j1850(unsafe { core::slice::from_raw_parts(data, len) })
}

/// `fitam_rx_size`: the bytes a receiver needs (≤ `FITAM_RX_SIZE`).
#[unsafe(no_mangle)]
pub extern "C" fn fitam_rx_size() -> usize {
    size_of::<RxCell>()
}

/// # Safety
/// `rx` must be null or point to a `FitamRx`.
unsafe fn cell<'a>(rx: *mut FitamRx) -> Option<&'a mut SpeedLimitReceiver> {
    if rx.is_null() {
        return None;
    }
    let c = rx.cast::<RxCell>();
    // SAFETY: FitamRx is large and aligned enough for RxCell (checked at compile time); the
    // magic, written by `fitam_rx_init`, tells an initialised receiver from zeroed storage.
    unsafe {
        if core::ptr::addr_of!((*c).magic).read() != RX_MAGIC {
            return None;
        }
        Some(&mut (*c).rx)
    }
}

/// `fitam_rx_init`: a receiver applying `safe_limit_cmps` until the first valid command and
/// after `timeout_ms` without one.
///
/// # Safety
/// `rx` must point to writable `fitam_rx_t` storage.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fitam_rx_init(
    rx: *mut FitamRx,
    timeout_ms: u32,
    safe_limit_cmps: u16,
    max_counter_delta: u8,
) -> i32 {
    let Some(safe_limit) = SpeedLimit::from_raw(safe_limit_cmps) else {
        return ERR_INVALID_ARGUMENT;
    };
    if rx.is_null() || max_counter_delta == 0 || max_counter_delta > 7 {
        return ERR_INVALID_ARGUMENT;
    }
    let cfg = RxConfig {
        timeout_ms,
        safe_limit,
        max_counter_delta,
    };
    // SAFETY: non-null, size and alignment checked at compile time.
    unsafe {
        rx.cast::<RxCell>().write(RxCell {
            magic: RX_MAGIC,
            rx: SpeedLimitReceiver::new(cfg),
        })
    };
    OK
}

/// `fitam_rx_on_frame`: feeds one received frame; on `FITAM_OK` the command is accepted and,
/// if `out` is not null, written there.
///
/// # Safety
/// `rx` from `fitam_rx_init`; `data` `len` readable bytes; `out` null or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fitam_rx_on_frame(
    rx: *mut FitamRx,
    can_id: u32,
    data: *const u8,
    len: u8,
    now_ms: u32,
    out: *mut FitamSpeedLimit,
) -> i32 {
    // SAFETY: forwarded contracts.
    let (Some(r), Some(frame)) = (unsafe { cell(rx) }, unsafe {
        frame_from(can_id, data, len)
    }) else {
        return ERR_INVALID_ARGUMENT;
    };
    match r.on_frame(&frame, now_ms) {
        Ok(a) => {
            if !out.is_null() {
                // SAFETY: non-null, writable per contract.
                unsafe { out.write(to_c(&a.command)) };
            }
            OK
        }
        Err(e) => rx_error_code(&e),
    }
}

/// `fitam_rx_limit`: the limit to apply at `now_ms`, 0.01 m/s; `state` (if not null) gets
/// `FITAM_RX_*`. An invalid `rx` gives 0 (stop) and state 0.
///
/// # Safety
/// `rx` from `fitam_rx_init`; `state` null or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fitam_rx_limit(rx: *mut FitamRx, now_ms: u32, state: *mut u8) -> u16 {
    // SAFETY: forwarded contract.
    let (limit, st) = match unsafe { cell(rx) } {
        Some(r) => {
            let a = r.limit(now_ms);
            (a.limit.raw(), a.state as u8)
        }
        None => (0, 0),
    };
    if !state.is_null() {
        // SAFETY: non-null, writable per contract.
        unsafe { state.write(st) };
    }
    limit
}

/// `fitam_rx_rejected`: frames rejected since init.
///
/// # Safety
/// `rx` from `fitam_rx_init`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fitam_rx_rejected(rx: *mut FitamRx) -> u32 {
    // SAFETY: forwarded contract.
    unsafe { cell(rx) }.map_or(0, |r| r.rejected())
}

/// `fitam_rx_status_frame`: the 8 data bytes of the next vehicle status frame (id 0x2A2).
///
/// # Safety
/// `rx` from `fitam_rx_init`; `out` 8 writable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fitam_rx_status_frame(rx: *mut FitamRx, now_ms: u32, out: *mut u8) -> i32 {
    // SAFETY: forwarded contract.
    let Some(r) = (unsafe { cell(rx) }) else {
        return ERR_INVALID_ARGUMENT;
    };
    if out.is_null() {
        return ERR_INVALID_ARGUMENT;
    }
    let f = r.status_frame(now_ms).encode();
    // SAFETY: non-null, 8 writable bytes per contract.
    unsafe { core::ptr::copy_nonoverlapping(f.data.as_ptr(), out, FRAME_LEN) };
    OK
}

/// `fitam_error_name`: a static, NUL-terminated name for a return code.
#[unsafe(no_mangle)]
pub extern "C" fn fitam_error_name(code: i32) -> *const u8 {
    let s: &'static [u8] = match code {
        0 => b"ok\0",
        -1 => b"unexpected id\0",
        -2 => b"wrong length\0",
        -3 => b"bad CRC\0",
        -4 => b"unsupported protocol version\0",
        -5 => b"limit out of range\0",
        -6 => b"undefined enum value\0",
        -7 => b"reserved bits set\0",
        -8 => b"repeated counter\0",
        -9 => b"skipped or out-of-order counter\0",
        -10 => b"invalid argument\0",
        _ => b"unknown code\0",
    };
    s.as_ptr()
}

#[cfg(target_os = "linux")]
unsafe extern "C" {
    fn abort() -> !;
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    // The decoders do not panic on any input (property-tested); this is for the impossible.
    #[cfg(target_os = "linux")]
    // SAFETY: libc's abort has no preconditions.
    unsafe {
        abort()
    }
    #[cfg(not(target_os = "linux"))]
    loop {
        core::hint::spin_loop();
    }
}

/// Never called: the precompiled host libcore references it even with panic = abort, so a
/// Linux link needs the symbol. Not part of `fitam_bridge.h`.
#[cfg(target_os = "linux")]
#[unsafe(no_mangle)]
pub extern "C" fn rust_eh_personality() {}
