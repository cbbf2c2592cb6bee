//! The CAN bus as a trait, so the sender is tested without a kernel; [`MockBus`] is the
//! scripted implementation the tests use, `socketcan_bus::SocketCanBus` the Linux one.

use std::collections::VecDeque;
use std::fmt;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use crate::protocol::WireFrame;

/// Why a transport operation failed. The sender's reaction is given per variant.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TransportError {
    /// The kernel has no CAN support (`EAFNOSUPPORT`/`EPROTONOSUPPORT`: `CONFIG_CAN` off or
    /// the `can`/`can-raw` modules not loaded). The sender retries with backoff.
    NoCanSupport,
    /// No interface of that name (`ENODEV`). The sender retries with backoff.
    InterfaceMissing {
        /// Interface name.
        interface: String,
    },
    /// The interface is down (`ENETDOWN`), e.g. after bus-off without auto-restart. The sender
    /// reopens with backoff.
    InterfaceDown {
        /// Interface name.
        interface: String,
    },
    /// The transmit queue is full (`ENOBUFS`/`EAGAIN`): typical in error-passive with no node
    /// acknowledging. The frame is dropped; the next period sends a fresh one.
    NoBufferSpace,
    /// The controller reported bus-off. The sender reopens with backoff.
    BusOff,
    /// Not open (a send before a successful `open`).
    NotOpen,
    /// Anything else from the operating system.
    Io {
        /// What was being done.
        operation: &'static str,
        /// `errno`, if there was one.
        errno: Option<i32>,
        /// The system's message.
        message: String,
    },
}

impl TransportError {
    /// Whether the link must be closed and reopened.
    pub fn needs_reopen(&self) -> bool {
        !matches!(self, TransportError::NoBufferSpace)
    }
}

impl fmt::Display for TransportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TransportError::NoCanSupport => f.write_str(
                "this kernel has no SocketCAN (address family not supported): load can and can-raw, or enable CONFIG_CAN",
            ),
            TransportError::InterfaceMissing { interface } => write!(
                f,
                "CAN interface '{interface}' does not exist: check the name, the adapter and its driver (`ip link show {interface}`)"
            ),
            TransportError::InterfaceDown { interface } => write!(
                f,
                "CAN interface '{interface}' is down: `ip link set {interface} up type can bitrate 500000 restart-ms 100`"
            ),
            TransportError::NoBufferSpace => f.write_str(
                "CAN transmit queue full (no buffer space): no node acknowledges, or the controller is error-passive",
            ),
            TransportError::BusOff => f.write_str("CAN controller is bus-off"),
            TransportError::NotOpen => f.write_str("CAN transport is not open"),
            TransportError::Io { operation, errno, message } => match errno {
                Some(e) => write!(f, "CAN {operation} failed: {message} (errno {e})"),
                None => write!(f, "CAN {operation} failed: {message}"),
            },
        }
    }
}

impl std::error::Error for TransportError {}

/// The controller's error-frame report, decoded from the Linux `can_frame` error bits
/// (`linux/can/error.h`) so that any transport can produce one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ErrorFrameInfo {
    /// The error class bits of the id word (`CAN_ERR_*`).
    pub class: u32,
    /// The 8 data bytes (details per class).
    pub data: [u8; 8],
}

impl ErrorFrameInfo {
    /// `CAN_ERR_TX_TIMEOUT`.
    pub const TX_TIMEOUT: u32 = 0x001;
    /// `CAN_ERR_LOSTARB`.
    pub const LOST_ARBITRATION: u32 = 0x002;
    /// `CAN_ERR_CRTL`: controller problem, details in byte 1.
    pub const CONTROLLER: u32 = 0x004;
    /// `CAN_ERR_PROT`: protocol violation.
    pub const PROTOCOL: u32 = 0x008;
    /// `CAN_ERR_TRX`: transceiver.
    pub const TRANSCEIVER: u32 = 0x010;
    /// `CAN_ERR_ACK`: no acknowledge on transmission.
    pub const NO_ACK: u32 = 0x020;
    /// `CAN_ERR_BUSOFF`.
    pub const BUS_OFF: u32 = 0x040;
    /// `CAN_ERR_BUSERROR`.
    pub const BUS_ERROR: u32 = 0x080;
    /// `CAN_ERR_RESTARTED`: the controller restarted after bus-off.
    pub const RESTARTED: u32 = 0x100;

    /// Byte 1 bits for `CAN_ERR_CRTL`: `CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE`.
    const CRTL_PASSIVE: u8 = 0x10 | 0x20;

    /// Whether the controller went bus-off.
    pub fn is_bus_off(&self) -> bool {
        self.class & Self::BUS_OFF != 0
    }

    /// Whether the controller reports error-passive.
    pub fn is_error_passive(&self) -> bool {
        self.class & Self::CONTROLLER != 0 && self.data[1] & Self::CRTL_PASSIVE != 0
    }
}

impl fmt::Display for ErrorFrameInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const NAMES: [(u32, &str); 9] = [
            (ErrorFrameInfo::TX_TIMEOUT, "tx-timeout"),
            (ErrorFrameInfo::LOST_ARBITRATION, "lost-arbitration"),
            (ErrorFrameInfo::CONTROLLER, "controller"),
            (ErrorFrameInfo::PROTOCOL, "protocol-violation"),
            (ErrorFrameInfo::TRANSCEIVER, "transceiver"),
            (ErrorFrameInfo::NO_ACK, "no-ack"),
            (ErrorFrameInfo::BUS_OFF, "bus-off"),
            (ErrorFrameInfo::BUS_ERROR, "bus-error"),
            (ErrorFrameInfo::RESTARTED, "restarted"),
        ];
        write!(f, "CAN error frame")?;
        for (bit, name) in NAMES {
            if self.class & bit != 0 {
                write!(f, " {name}")?;
            }
        }
        if self.is_error_passive() {
            write!(f, " (error-passive)")?;
        }
        write!(f, " [class {:#x}, data {:02x?}]", self.class, self.data)
    }
}

/// Something received from the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BusEvent {
    /// A data frame with a standard id.
    Frame(WireFrame),
    /// An error frame from the controller.
    Error(ErrorFrameInfo),
}

/// A CAN bus the sender can use.
pub trait CanTransport {
    /// Opens (or reopens, closing any previous socket) the interface.
    fn open(&mut self) -> Result<(), TransportError>;
    /// Closes it; `send` fails with [`TransportError::NotOpen`] until the next `open`.
    fn close(&mut self);
    /// Queues one frame without blocking.
    fn send(&mut self, frame: &WireFrame) -> Result<(), TransportError>;
    /// The next received frame or error frame, waiting at most `timeout` (zero: do not wait);
    /// None if nothing arrived.
    fn recv(&mut self, timeout: Duration) -> Result<Option<BusEvent>, TransportError>;
}

/// One step of a [`MockBus`] script: what the next call of that kind returns.
pub type Scripted = Result<(), TransportError>;

#[derive(Debug, Default)]
struct MockState {
    open: bool,
    open_script: VecDeque<Scripted>,
    send_script: VecDeque<Scripted>,
    rx: VecDeque<BusEvent>,
    sent: Vec<WireFrame>,
    opens: usize,
}

/// A scripted in-memory bus. Clones share state, so a test keeps one to script and inspect
/// while the sender owns the other. Unscripted calls succeed.
#[derive(Debug, Clone, Default)]
pub struct MockBus {
    state: Arc<Mutex<MockState>>,
}

impl MockBus {
    /// A bus on which everything succeeds.
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, MockState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The next `open` calls return these, in order.
    pub fn script_open(&self, results: impl IntoIterator<Item = Scripted>) {
        self.lock().open_script.extend(results);
    }

    /// The next `send` calls return these, in order (a failed send records nothing).
    pub fn script_send(&self, results: impl IntoIterator<Item = Scripted>) {
        self.lock().send_script.extend(results);
    }

    /// Queues something for `recv`.
    pub fn inject(&self, event: BusEvent) {
        self.lock().rx.push_back(event);
    }

    /// Takes the frames sent so far.
    pub fn take_sent(&self) -> Vec<WireFrame> {
        std::mem::take(&mut self.lock().sent)
    }

    /// How many times `open` was called.
    pub fn open_calls(&self) -> usize {
        self.lock().opens
    }

    /// Whether the bus is open now.
    pub fn is_open(&self) -> bool {
        self.lock().open
    }
}

impl CanTransport for MockBus {
    fn open(&mut self) -> Result<(), TransportError> {
        let mut s = self.lock();
        s.opens += 1;
        let r = s.open_script.pop_front().unwrap_or(Ok(()));
        s.open = r.is_ok();
        r
    }

    fn close(&mut self) {
        self.lock().open = false;
    }

    fn send(&mut self, frame: &WireFrame) -> Result<(), TransportError> {
        let mut s = self.lock();
        if !s.open {
            return Err(TransportError::NotOpen);
        }
        let r = s.send_script.pop_front().unwrap_or(Ok(()));
        if r.is_ok() {
            s.sent.push(*frame);
        }
        r
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<BusEvent>, TransportError> {
        let mut s = self.lock();
        if !s.open {
            return Err(TransportError::NotOpen);
        }
        Ok(s.rx.pop_front())
    }
}
