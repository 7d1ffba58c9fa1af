//! SocketCAN transport (Linux): a raw `CAN_RAW` socket on `can0`, `vcan0`, ...
//!
//! - blocking receive with timeout (`SO_RCVTIMEO`) and non-blocking receive;
//! - kernel receive timestamps (`SO_TIMESTAMPNS`) where the kernel delivers
//!   them, else the time the frame was read;
//! - error frames enabled and mapped to [`BusEvent`]s: bus-off,
//!   error-passive, warning, restarted, ... (see [`BusEvent::from_error_frame`]).

use crate::frame::{Frame, Timestamp};
use crate::transport::{BusEvent, CanTransport, Received, Rx};
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, ShouldRetry, Socket, SocketOptions};
use std::io;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Errors of the SocketCAN transport.
#[derive(Debug)]
pub enum SocketCanError {
    /// Opening or configuring the interface failed.
    Open {
        /// Interface name.
        iface: String,
        /// OS error.
        source: io::Error,
    },
    /// A read or write failed.
    Io(io::Error),
}

impl std::fmt::Display for SocketCanError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SocketCanError::Open { iface, source } => {
                write!(f, "opening CAN interface {iface}: {source}")
            }
            SocketCanError::Io(e) => write!(f, "SocketCAN I/O: {e}"),
        }
    }
}

impl std::error::Error for SocketCanError {}

/// A raw SocketCAN socket bound to one interface.
#[derive(Debug)]
pub struct SocketCanTransport {
    sock: CanSocket,
    iface: String,
    nonblocking: bool,
    kernel_timestamps: bool,
}

fn micros_since_epoch(t: SystemTime) -> Timestamp {
    Timestamp(
        t.duration_since(UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0),
    )
}

/// Converts a SocketCAN frame; error frames become events.
pub fn from_socketcan(frame: &CanFrame) -> Rx {
    match frame {
        CanFrame::Error(e) => {
            let mut d = [0u8; 8];
            let n = e.data().len().min(8);
            d[..n].copy_from_slice(&e.data()[..n]);
            Rx::Bus(BusEvent::from_error_frame(e.error_bits(), &d))
        }
        CanFrame::Remote(r) => match Frame::new_remote(r.id(), r.dlc()) {
            Some(f) => Rx::Frame(f),
            None => Rx::Bus(BusEvent::Other(0)),
        },
        CanFrame::Data(d) => match Frame::new(d.id(), d.data()) {
            Some(f) => Rx::Frame(f),
            None => Rx::Bus(BusEvent::Other(0)),
        },
    }
}

/// Converts to a SocketCAN frame.
pub fn to_socketcan(frame: &Frame) -> Option<CanFrame> {
    if frame.is_remote_frame() {
        CanFrame::new_remote(frame.id(), frame.dlc())
    } else {
        CanFrame::new(frame.id(), frame.data())
    }
}

impl SocketCanTransport {
    /// Opens `iface`, enables all error frames and kernel timestamps.
    pub fn open(iface: &str) -> Result<Self, SocketCanError> {
        let open_err = |source| SocketCanError::Open {
            iface: iface.to_string(),
            source,
        };
        let sock = CanSocket::open(iface).map_err(open_err)?;
        sock.set_error_filter_accept_all().map_err(open_err)?;
        let kernel_timestamps = match sock.set_recv_timestamp(true) {
            Ok(()) => true,
            Err(e) => {
                log::warn!("{iface}: no kernel receive timestamps ({e}); using read time");
                false
            }
        };
        sock.set_write_timeout(Duration::from_millis(100))
            .map_err(open_err)?;
        Ok(Self {
            sock,
            iface: iface.to_string(),
            nonblocking: false,
            kernel_timestamps,
        })
    }

    /// Interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Whether receive timestamps come from the kernel.
    pub fn has_kernel_timestamps(&self) -> bool {
        self.kernel_timestamps
    }

    fn set_nonblocking(&mut self, on: bool) -> Result<(), SocketCanError> {
        if self.nonblocking != on {
            self.sock.set_nonblocking(on).map_err(SocketCanError::Io)?;
            self.nonblocking = on;
        }
        Ok(())
    }

    fn read(&mut self) -> Result<Option<Received>, SocketCanError> {
        let result = if self.kernel_timestamps {
            self.sock
                .read_frame_with_timestamps()
                .map(|(f, ts)| (f, ts.socket.map(micros_since_epoch)))
        } else {
            self.sock.read_frame().map(|f| (f, None))
        };
        match result {
            Ok((frame, ts)) => Ok(Some(Received {
                at: ts.unwrap_or_else(|| micros_since_epoch(SystemTime::now())),
                rx: from_socketcan(&frame),
            })),
            Err(e) if e.should_retry() || e.kind() == io::ErrorKind::TimedOut => Ok(None),
            Err(e) => Err(SocketCanError::Io(e)),
        }
    }
}

impl CanTransport for SocketCanTransport {
    type Error = SocketCanError;

    fn send(&mut self, frame: &Frame) -> Result<(), SocketCanError> {
        self.set_nonblocking(false)?;
        let f = to_socketcan(frame).ok_or_else(|| {
            SocketCanError::Io(io::Error::new(io::ErrorKind::InvalidInput, "invalid frame"))
        })?;
        self.sock.write_frame(&f).map_err(SocketCanError::Io)
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Received>, SocketCanError> {
        if timeout.is_zero() {
            return self.try_recv();
        }
        self.set_nonblocking(false)?;
        self.sock
            .set_read_timeout(timeout)
            .map_err(SocketCanError::Io)?;
        self.read()
    }

    fn try_recv(&mut self) -> Result<Option<Received>, SocketCanError> {
        self.set_nonblocking(true)?;
        self.read()
    }

    fn now(&self) -> Timestamp {
        micros_since_epoch(SystemTime::now())
    }
}

#[cfg(test)]
mod tests {
    //! The frame and error-frame conversions need no socket, so they run on
    //! any Linux host, with or without AF_CAN.
    use super::*;
    use crate::transport::err;
    use embedded_can::{ExtendedId, StandardId};
    use socketcan::CanErrorFrame;

    fn event(class: u32, data: &[u8]) -> BusEvent {
        let f = CanErrorFrame::new_error(class, data).unwrap();
        match from_socketcan(&CanFrame::Error(f)) {
            Rx::Bus(e) => e,
            Rx::Frame(f) => panic!("error frame converted to data frame {f:?}"),
        }
    }

    #[test]
    fn error_frames_map_to_bus_events() {
        assert_eq!(event(err::BUSOFF, &[]), BusEvent::BusOff);
        assert_eq!(event(err::RESTARTED, &[]), BusEvent::Restarted);
        assert_eq!(
            event(err::CRTL, &[0, err::CRTL_RX_PASSIVE]),
            BusEvent::ErrorPassive
        );
        assert_eq!(
            event(err::CRTL, &[0, err::CRTL_TX_PASSIVE]),
            BusEvent::ErrorPassive
        );
        assert_eq!(
            event(err::CRTL, &[0, err::CRTL_TX_WARNING]),
            BusEvent::ErrorWarning
        );
        assert_eq!(
            event(err::CRTL, &[0, err::CRTL_ACTIVE]),
            BusEvent::ErrorActive
        );
        assert_eq!(
            event(err::CRTL, &[0, err::CRTL_RX_OVERFLOW]),
            BusEvent::Overflow
        );
        // Bus-off wins over a controller state reported in the same frame.
        assert_eq!(
            event(err::BUSOFF | err::CRTL, &[0, err::CRTL_TX_PASSIVE]),
            BusEvent::BusOff
        );
        // Protocol violation (CAN_ERR_PROT): not a state change.
        assert_eq!(event(0x08, &[0, 0, 0x08]), BusEvent::Other(0x08));
    }

    #[test]
    fn our_events_survive_the_socketcan_error_frame_encoding() {
        for ev in [
            BusEvent::BusOff,
            BusEvent::Restarted,
            BusEvent::ErrorPassive,
            BusEvent::ErrorWarning,
            BusEvent::ErrorActive,
            BusEvent::Overflow,
        ] {
            let (class, data) = ev.to_error_frame();
            assert_eq!(event(class, &data), ev);
        }
    }

    #[test]
    fn data_and_remote_frames_convert_both_ways() {
        let frames = [
            Frame::new(
                ExtendedId::new(0x18FF_2021).unwrap(),
                &[1, 2, 3, 4, 5, 6, 7, 8],
            )
            .unwrap(),
            Frame::new(StandardId::new(0x123).unwrap(), &[0xAA]).unwrap(),
            Frame::new_remote(ExtendedId::new(0x1FFF_FFFF).unwrap(), 3).unwrap(),
        ];
        for f in frames {
            let s = to_socketcan(&f).unwrap();
            assert_eq!(from_socketcan(&s), Rx::Frame(f));
        }
    }
}
