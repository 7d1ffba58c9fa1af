//! A classic CAN 2.0 frame that needs no heap, plus the timestamp type used
//! by every transport.
//!
//! The transports and the codec all speak [`Frame`]; it implements
//! [`embedded_can::Frame`], so it converts to and from the frame type of any
//! HAL (SocketCAN's `CanFrame` conversion lives in the SocketCAN transport).

use embedded_can::{ExtendedId, Id, StandardId};

/// Maximum payload of a classic CAN frame, bytes.
pub const MAX_DLC: usize = 8;

/// A classic CAN 2.0A/2.0B data or remote frame (no CAN FD).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    id: Id,
    remote: bool,
    dlc: u8,
    data: [u8; MAX_DLC],
}

impl Frame {
    /// A data frame with an extended (29-bit) identifier. `None` if `data`
    /// is longer than 8 bytes.
    pub fn extended(id: ExtendedId, data: &[u8]) -> Option<Self> {
        <Self as embedded_can::Frame>::new(id, data)
    }

    /// A full 8-byte data frame; infallible because the array has the
    /// right size by type.
    pub fn with_data8(id: impl Into<Id>, data: [u8; MAX_DLC]) -> Self {
        Self {
            id: id.into(),
            remote: false,
            dlc: MAX_DLC as u8,
            data,
        }
    }

    /// The raw identifier: 29 bits for extended frames, 11 for standard ones.
    pub fn raw_id(&self) -> u32 {
        match self.id {
            Id::Standard(s) => u32::from(s.as_raw()),
            Id::Extended(e) => e.as_raw(),
        }
    }

    /// The payload as a fixed 8-byte array (bytes past the DLC are zero).
    pub fn data8(&self) -> &[u8; MAX_DLC] {
        &self.data
    }
}

impl embedded_can::Frame for Frame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > MAX_DLC {
            return None;
        }
        let mut buf = [0u8; MAX_DLC];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            id: id.into(),
            remote: false,
            // data.len() <= 8 was checked above, so this cannot truncate.
            dlc: data.len() as u8,
            data: buf,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > MAX_DLC {
            return None;
        }
        Some(Self {
            id: id.into(),
            remote: true,
            dlc: dlc as u8,
            data: [0; MAX_DLC],
        })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        usize::from(self.dlc)
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..usize::from(self.dlc)]
        }
    }
}

impl core::fmt::Debug for Frame {
    /// candump style: `18EF2110#0011223344556677`, `123#R`.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.id {
            Id::Standard(s) => write!(f, "{:03X}#", s.as_raw())?,
            Id::Extended(e) => write!(f, "{:08X}#", e.as_raw())?,
        }
        if self.remote {
            write!(f, "R")?;
            if self.dlc > 0 {
                write!(f, "{}", self.dlc)?;
            }
            return Ok(());
        }
        for b in &self.data[..usize::from(self.dlc)] {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

/// Convenience for building standard-ID frames in tests and tools.
pub fn standard_id(raw: u16) -> Option<Id> {
    StandardId::new(raw).map(Id::Standard)
}

/// A point in time in microseconds.
///
/// Transports on a host clock (SocketCAN, the in-process bus in wall-clock
/// mode) count on the monotonic clock from the wall-clock time of its first
/// use, i.e. about the UNIX epoch, so that candump logs carry real dates and
/// a step of the system time moves no stamp; the in-process bus in
/// simulated mode counts from its configured start. Only differences
/// matter to the E2E receiver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(pub u64);

impl Timestamp {
    /// From microseconds.
    pub const fn from_micros(us: u64) -> Self {
        Self(us)
    }

    /// Microseconds.
    pub const fn as_micros(self) -> u64 {
        self.0
    }

    /// `self - earlier` in microseconds, 0 if `earlier` is later.
    pub const fn micros_since(self, earlier: Timestamp) -> u64 {
        self.0.saturating_sub(earlier.0)
    }

    /// `self + us`, saturating.
    pub const fn add_micros(self, us: u64) -> Self {
        Self(self.0.saturating_add(us))
    }
}
