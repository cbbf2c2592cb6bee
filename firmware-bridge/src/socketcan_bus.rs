//! [`CanTransport`] over Linux SocketCAN (raw socket, classic frames), with the `socketcan`
//! crate. Non-blocking; error frames are subscribed to so that bus-off is seen.

use std::io;
use std::time::Duration;

use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions, StandardId};

use crate::protocol::WireFrame;
use crate::transport::{BusEvent, CanTransport, ErrorFrameInfo, TransportError};

/// A SocketCAN interface such as `can0` or `vcan0`.
#[derive(Debug)]
pub struct SocketCanBus {
    interface: String,
    socket: Option<CanSocket>,
}

impl SocketCanBus {
    /// A transport for `interface`; nothing is opened yet.
    pub fn new(interface: impl Into<String>) -> Self {
        Self {
            interface: interface.into(),
            socket: None,
        }
    }

    /// The interface name.
    pub fn interface(&self) -> &str {
        &self.interface
    }

    /// Whether this kernel offers SocketCAN at all (a raw CAN socket can be created).
    pub fn kernel_has_can() -> bool {
        !matches!(CanSocket::open_iface(0), Err(e) if is_no_can(&e))
    }

    fn map_err(&self, operation: &'static str, e: io::Error) -> TransportError {
        match e.raw_os_error() {
            Some(libc::ENOBUFS) | Some(libc::EAGAIN) => TransportError::NoBufferSpace,
            Some(libc::ENODEV) | Some(libc::ENXIO) => TransportError::InterfaceMissing {
                interface: self.interface.clone(),
            },
            Some(libc::ENETDOWN) => TransportError::InterfaceDown {
                interface: self.interface.clone(),
            },
            _ if is_no_can(&e) => TransportError::NoCanSupport,
            errno => TransportError::Io {
                operation,
                errno,
                message: e.to_string(),
            },
        }
    }
}

fn is_no_can(e: &io::Error) -> bool {
    matches!(
        e.raw_os_error(),
        Some(libc::EAFNOSUPPORT) | Some(libc::EPROTONOSUPPORT) | Some(libc::ESOCKTNOSUPPORT)
    )
}

impl CanTransport for SocketCanBus {
    fn open(&mut self) -> Result<(), TransportError> {
        self.socket = None;
        let socket = match CanSocket::open(&self.interface) {
            Ok(s) => s,
            // The name lookup fails first on a kernel without CAN too: tell the two apart.
            Err(e) if e.raw_os_error() == Some(libc::ENODEV) && !Self::kernel_has_can() => {
                return Err(TransportError::NoCanSupport);
            }
            Err(e) => return Err(self.map_err("open", e)),
        };
        socket
            .set_nonblocking(true)
            .map_err(|e| self.map_err("set_nonblocking", e))?;
        socket
            .set_error_filter_accept_all()
            .map_err(|e| self.map_err("set_error_filter", e))?;
        self.socket = Some(socket);
        Ok(())
    }

    fn close(&mut self) {
        self.socket = None;
    }

    fn send(&mut self, frame: &WireFrame) -> Result<(), TransportError> {
        let socket = self.socket.as_ref().ok_or(TransportError::NotOpen)?;
        let id = StandardId::new(frame.id).ok_or(TransportError::Io {
            operation: "send",
            errno: None,
            message: format!("id {:#x} is not an 11-bit identifier", frame.id),
        })?;
        let f = CanFrame::new(id, frame.payload()).ok_or(TransportError::Io {
            operation: "send",
            errno: None,
            message: "frame longer than 8 bytes".into(),
        })?;
        socket.write_frame(&f).map_err(|e| self.map_err("send", e))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<BusEvent>, TransportError> {
        let socket = self.socket.as_ref().ok_or(TransportError::NotOpen)?;
        loop {
            let r = if timeout.is_zero() {
                socket.read_frame()
            } else {
                socket.read_frame_timeout(timeout)
            };
            let frame = match r {
                Ok(f) => f,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(None);
                }
                Err(e) => return Err(self.map_err("receive", e)),
            };
            match frame {
                CanFrame::Error(ef) => {
                    let mut data = [0u8; 8];
                    let d = ef.data();
                    let n = d.len().min(8);
                    data[..n].copy_from_slice(&d[..n]);
                    return Ok(Some(BusEvent::Error(ErrorFrameInfo {
                        class: ef.error_bits(),
                        data,
                    })));
                }
                CanFrame::Data(df) if !df.is_extended() => {
                    if let Some(f) = WireFrame::new(df.raw_id() as u16, df.data()) {
                        return Ok(Some(BusEvent::Frame(f)));
                    }
                }
                // Extended-id and remote frames are not part of the protocol: skip them.
                _ => {}
            }
        }
    }
}
