//! SocketCAN transport (Linux): a raw `CAN_RAW` socket on `can0`, `vcan0`, ...
//!
//! - blocking receive with timeout (`SO_RCVTIMEO`) and non-blocking receive;
//! - receive timestamps and [`CanTransport::now`] on one monotonic clock
//!   ([`monotonic_now`]: `CLOCK_MONOTONIC`), a frame stamped when it is
//!   read (not with the kernel's `SO_TIMESTAMPNS` stamp, which is wall-clock
//!   time and steps with it);
//! - error frames enabled and mapped to [`BusEvent`]s: bus-off,
//!   error-passive, warning, restarted, ... (see [`BusEvent::from_error_frame`]).

use crate::frame::{Frame, Timestamp};
use crate::transport::{BusEvent, CanTransport, Received, Rx};
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, ShouldRetry, Socket, SocketOptions};
use std::io;
use std::sync::OnceLock;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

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
}

fn micros_since_epoch(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// The transport's clock: `CLOCK_MONOTONIC` (`std::time::Instant`), in µs
/// counted from the wall-clock time (µs since the UNIX epoch) of its first
/// use in this process, as the in-process bus's wall clock does. It never
/// steps: the wall clock (`SystemTime`) this transport used before moved
/// with every step of the system time (NTP, `date`), and after a step back
/// the watchdog's differences against times recorded earlier underflowed,
/// and feedback stamped before the step looked fresh until the clock caught
/// up (the feedback timeout blind for the step's length). Stamps of two
/// processes stay comparable to within the wall clock's corrections since
/// each one started.
pub fn monotonic_now() -> Timestamp {
    static ORIGIN: OnceLock<(Instant, u64)> = OnceLock::new();
    let origin = *ORIGIN.get_or_init(|| (Instant::now(), micros_since_epoch(SystemTime::now())));
    micros_at(origin, Instant::now())
}

/// `at` on the clock that reads `origin.1` µs at the instant `origin.0`
/// (an instant before it reads `origin.1`).
fn micros_at(origin: (Instant, u64), at: Instant) -> Timestamp {
    let us = at.saturating_duration_since(origin.0).as_micros();
    Timestamp(
        origin
            .1
            .saturating_add(u64::try_from(us).unwrap_or(u64::MAX)),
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
    /// Opens `iface` and enables all error frames.
    pub fn open(iface: &str) -> Result<Self, SocketCanError> {
        let open_err = |source| SocketCanError::Open {
            iface: iface.to_string(),
            source,
        };
        let sock = CanSocket::open(iface).map_err(open_err)?;
        sock.set_error_filter_accept_all().map_err(open_err)?;
        sock.set_write_timeout(Duration::from_millis(100))
            .map_err(open_err)?;
        Ok(Self {
            sock,
            iface: iface.to_string(),
            nonblocking: false,
        })
    }

    /// Interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Whether receive timestamps come from the kernel: no, never since
    /// they are wall-clock time; frames are stamped with [`monotonic_now`]
    /// as they are read.
    pub fn has_kernel_timestamps(&self) -> bool {
        false
    }

    fn set_nonblocking(&mut self, on: bool) -> Result<(), SocketCanError> {
        if self.nonblocking != on {
            self.sock.set_nonblocking(on).map_err(SocketCanError::Io)?;
            self.nonblocking = on;
        }
        Ok(())
    }

    fn read(&mut self) -> Result<Option<Received>, SocketCanError> {
        match self.sock.read_frame() {
            // Stamped on the monotonic clock as it is read. The kernel's
            // receive timestamp (SO_TIMESTAMPNS) would be earlier and more
            // exact, but it is CLOCK_REALTIME, which steps; the streaming
            // thread drains the socket every period, so a frame's age reads
            // at most one period young (10 ms against the 100 ms timeout).
            Ok(frame) => Ok(Some(Received {
                at: monotonic_now(),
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
        // SO_RCVTIMEO counts whole microseconds, and {0 s, 0 us} means no
        // timeout at all: a wait under 1 us would block until a frame came.
        let timeout = timeout.max(Duration::from_micros(1));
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
        monotonic_now()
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

    #[test]
    fn the_clock_counts_monotonic_microseconds_from_a_wall_clock_origin() {
        let t0 = Instant::now();
        let origin = (t0, 1_700_000_000_000_000);
        assert_eq!(micros_at(origin, t0), Timestamp(origin.1));
        assert_eq!(
            micros_at(origin, t0 + Duration::from_micros(1_500_250)),
            Timestamp(origin.1 + 1_500_250)
        );
        // An instant before the origin reads the origin, never a wrap.
        if let Some(before) = t0.checked_sub(Duration::from_secs(1)) {
            assert_eq!(micros_at(origin, before), Timestamp(origin.1));
        }
        // This process's clock: started at the wall clock, and it follows
        // Instant, never going back.
        let start = Instant::now();
        let first = monotonic_now();
        let wall = micros_since_epoch(SystemTime::now());
        assert!(first.0.abs_diff(wall) < 600_000_000, "{first:?} vs {wall}");
        let mut last = first;
        for _ in 0..10_000 {
            let t = monotonic_now();
            assert!(t.0 >= last.0, "{t:?} after {last:?}");
            last = t;
        }
        std::thread::sleep(Duration::from_millis(20));
        let moved = monotonic_now().0 - first.0;
        let elapsed = start.elapsed().as_micros() as u64;
        assert!(
            (20_000..=elapsed + 1).contains(&moved),
            "{moved} us in {elapsed} us"
        );
    }
}
