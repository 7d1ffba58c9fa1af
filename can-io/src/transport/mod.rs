//! The transport abstraction: one small trait, several buses.
//!
//! - [`inproc`] (std): an in-process bus with arbitration, bus timing and
//!   fault injection, for tests, the HIL simulation and the demo;
//! - [`socketcan`] (std, Linux): a raw SocketCAN socket (`can0`, `vcan0`);
//! - [`crate::candump::Recorder`] (std): wraps any transport and logs it.

#[cfg(feature = "std")]
pub mod inproc;
#[cfg(all(feature = "std", target_os = "linux"))]
pub mod socketcan;

use crate::frame::{Frame, Timestamp};
use core::time::Duration;

/// A controller state change or error reported by the bus (SocketCAN error
/// frames, or injected on the in-process bus).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BusEvent {
    /// An error counter passed 96 (error warning).
    ErrorWarning,
    /// An error counter passed 127: the controller may no longer send
    /// active error flags.
    ErrorPassive,
    /// Back to error-active.
    ErrorActive,
    /// TEC passed 255: the controller left the bus and sends nothing.
    BusOff,
    /// The controller was restarted after bus-off.
    Restarted,
    /// A receive or transmit buffer overflowed; frames were lost.
    Overflow,
    /// Any other error frame; the raw SocketCAN error class bits.
    Other(u32),
}

/// SocketCAN error-frame class bits (linux/can/error.h).
pub mod err {
    /// Flag marking an error frame in `can_id`.
    pub const FLAG: u32 = 0x2000_0000;
    /// The error-class bits of `can_id` (`CAN_ERR_MASK`); the RTR and EFF
    /// flags above them carry no error class.
    pub const MASK: u32 = 0x1FFF_FFFF;
    /// Controller problems, details in `data[1]`.
    pub const CRTL: u32 = 0x0000_0004;
    /// Bus off.
    pub const BUSOFF: u32 = 0x0000_0040;
    /// Controller restarted.
    pub const RESTARTED: u32 = 0x0000_0100;
    /// `data[1]`: RX buffer overflow.
    pub const CRTL_RX_OVERFLOW: u8 = 0x01;
    /// `data[1]`: TX buffer overflow.
    pub const CRTL_TX_OVERFLOW: u8 = 0x02;
    /// `data[1]`: RX warning level.
    pub const CRTL_RX_WARNING: u8 = 0x04;
    /// `data[1]`: TX warning level.
    pub const CRTL_TX_WARNING: u8 = 0x08;
    /// `data[1]`: RX error passive.
    pub const CRTL_RX_PASSIVE: u8 = 0x10;
    /// `data[1]`: TX error passive.
    pub const CRTL_TX_PASSIVE: u8 = 0x20;
    /// `data[1]`: back to error active.
    pub const CRTL_ACTIVE: u8 = 0x40;
}

impl BusEvent {
    /// Maps a SocketCAN error frame (class bits from `can_id`, details in
    /// `data`) to the most severe event it reports: bus-off, restarted,
    /// error-passive, warning, active, overflow, else `Other`.
    pub fn from_error_frame(class: u32, data: &[u8; 8]) -> BusEvent {
        let class = class & err::MASK;
        let ctrl = if class & err::CRTL != 0 { data[1] } else { 0 };
        if class & err::BUSOFF != 0 {
            BusEvent::BusOff
        } else if class & err::RESTARTED != 0 {
            BusEvent::Restarted
        } else if ctrl & (err::CRTL_RX_PASSIVE | err::CRTL_TX_PASSIVE) != 0 {
            BusEvent::ErrorPassive
        } else if ctrl & (err::CRTL_RX_WARNING | err::CRTL_TX_WARNING) != 0 {
            BusEvent::ErrorWarning
        } else if ctrl & err::CRTL_ACTIVE != 0 {
            BusEvent::ErrorActive
        } else if ctrl & (err::CRTL_RX_OVERFLOW | err::CRTL_TX_OVERFLOW) != 0 {
            BusEvent::Overflow
        } else {
            BusEvent::Other(class)
        }
    }

    /// The SocketCAN error frame (class bits without the flag, data) that
    /// reports this event; inverse of [`from_error_frame`](Self::from_error_frame).
    /// The recorder logs in-process events this way, as candump does.
    pub fn to_error_frame(self) -> (u32, [u8; 8]) {
        let mut d = [0u8; 8];
        let class = match self {
            BusEvent::BusOff => err::BUSOFF,
            BusEvent::Restarted => err::RESTARTED,
            BusEvent::ErrorPassive => {
                d[1] = err::CRTL_RX_PASSIVE | err::CRTL_TX_PASSIVE;
                err::CRTL
            }
            BusEvent::ErrorWarning => {
                d[1] = err::CRTL_RX_WARNING | err::CRTL_TX_WARNING;
                err::CRTL
            }
            BusEvent::ErrorActive => {
                d[1] = err::CRTL_ACTIVE;
                err::CRTL
            }
            BusEvent::Overflow => {
                d[1] = err::CRTL_RX_OVERFLOW;
                err::CRTL
            }
            BusEvent::Other(bits) => bits & err::MASK,
        };
        (class, d)
    }
}

/// What a receive call returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rx {
    /// A data or remote frame.
    Frame(Frame),
    /// A bus/controller event.
    Bus(BusEvent),
}

/// A reception with its timestamp (the time it was read on SocketCAN, on
/// the monotonic clock of `socketcan::monotonic_now`; bus delivery time on
/// the in-process bus).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Received {
    /// When it was received.
    pub at: Timestamp,
    /// What was received.
    pub rx: Rx,
}

/// A CAN bus endpoint.
///
/// Frames a node sends are not received back by the same node (SocketCAN's
/// default without `CAN_RAW_RECV_OWN_MSGS`).
pub trait CanTransport {
    /// Transport-specific error.
    type Error: core::fmt::Debug;

    /// Queues one frame for transmission.
    fn send(&mut self, frame: &Frame) -> Result<(), Self::Error>;

    /// Waits up to `timeout` for the next frame or event; `Ok(None)` on timeout.
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Received>, Self::Error>;

    /// The next frame or event if one is already there; never blocks.
    fn try_recv(&mut self) -> Result<Option<Received>, Self::Error>;

    /// The transport's clock, the same one receive timestamps use: feed it to
    /// [`E2eReceiver::check`](crate::e2e::E2eReceiver::check) for cycles without reception.
    fn now(&self) -> Timestamp;
}

impl<T: CanTransport + ?Sized> CanTransport for &mut T {
    type Error = T::Error;

    fn send(&mut self, frame: &Frame) -> Result<(), Self::Error> {
        (**self).send(frame)
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Received>, Self::Error> {
        (**self).recv_timeout(timeout)
    }

    fn try_recv(&mut self) -> Result<Option<Received>, Self::Error> {
        (**self).try_recv()
    }

    fn now(&self) -> Timestamp {
        (**self).now()
    }
}
