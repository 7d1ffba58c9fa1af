//! The receive path of one node in one place: classify, decode and E2E-check
//! every frame, count what is rejected, and once per control cycle report
//! each watched stream's status. `no_std`, fixed capacity. Only a frame that
//! decodes can be accepted by its stream's E2E receiver (see
//! [`Inbox::receive`]).
//!
//! ```
//! # use can_io::*;
//! # let addrs = Addresses::DEFAULT;
//! let mut inbox = Inbox::for_node(Node::Runtime, addrs, 50_000, Timestamp(0));
//! // for every received frame:  inbox.receive(&frame, received.at)
//! // once per control cycle:
//! for s in inbox.end_cycle(Timestamp(10_000)).iter().flatten() {
//!     if !s.status.is_usable() { /* supervisor: hold, naming s.instance */ }
//! }
//! ```

use crate::addr::{Addresses, Node};
use crate::codec::{classify, decode, DecodeError};
use crate::e2e::{E2eReceiver, E2eStatus};
use crate::frame::{Frame, Timestamp};
use crate::message::Message;
use crate::spec::{Instance, INSTANCES};

/// Number of E2E-protected streams (3 kinds x 4 axes).
pub const STREAMS: usize = 12;

/// Frames rejected before or by decoding, by reason (saturating).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RejectCounters {
    /// 11-bit identifiers.
    pub standard_id: u32,
    /// Remote frames.
    pub remote_frame: u32,
    /// Identifiers of no message.
    pub unknown_id: u32,
    /// DLC other than 8.
    pub wrong_dlc: u32,
    /// CRC mismatch on a protected frame of an unwatched stream (on a
    /// watched one it is the E2E receiver's `CrcError`).
    pub crc_mismatch: u32,
    /// Raw value out of range / undefined enum value, on any stream: for a
    /// watched one the frame never reaches the E2E receiver.
    pub out_of_range: u32,
}

impl RejectCounters {
    /// All rejections.
    pub fn total(&self) -> u32 {
        [
            self.standard_id,
            self.remote_frame,
            self.unknown_id,
            self.wrong_dlc,
            self.crc_mismatch,
            self.out_of_range,
        ]
        .iter()
        .fold(0u32, |a, b| a.saturating_add(*b))
    }

    fn count(&mut self, e: &DecodeError) {
        let c = match e {
            DecodeError::StandardId { .. } => &mut self.standard_id,
            DecodeError::RemoteFrame { .. } => &mut self.remote_frame,
            DecodeError::UnknownId { .. } => &mut self.unknown_id,
            DecodeError::WrongDlc { .. } => &mut self.wrong_dlc,
            DecodeError::CrcMismatch { .. } => &mut self.crc_mismatch,
            DecodeError::OutOfRange { .. } => &mut self.out_of_range,
        };
        *c = c.saturating_add(1);
    }
}

/// What [`Inbox::receive`] made of a well-formed frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Inbound {
    /// A message to use. `e2e` is the stream status for watched protected
    /// streams (always usable here: `Ok` or `WrongSequence`), else `None`.
    Message {
        /// The decoded message.
        message: Message,
        /// E2E status of a watched stream.
        e2e: Option<E2eStatus>,
    },
    /// A frame of a watched stream that E2E says not to use (`Repeated`,
    /// `OutOfOrder`, `CrcError`, `Timeout` after a silent gap).
    Discarded {
        /// The stream.
        instance: Instance,
        /// Why.
        e2e: E2eStatus,
    },
}

/// One stream's status at the end of a cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StreamStatus {
    /// The stream.
    pub instance: Instance,
    /// Its last frame's status this cycle, or `NoNewData` / `Timeout` when
    /// none arrived; `Timeout` also when frames arrived but none was
    /// accepted for longer than the timeout (see [`E2eReceiver::end_cycle`]).
    pub status: E2eStatus,
}

#[derive(Clone, Debug)]
struct Stream {
    instance: Instance,
    rx: E2eReceiver,
}

/// The receive path of one node (see the module doc).
#[derive(Clone, Debug)]
pub struct Inbox {
    addrs: Addresses,
    streams: [Option<Stream>; STREAMS],
    rejected: RejectCounters,
}

fn slot(inst: &Instance) -> Option<usize> {
    // data IDs are 0x0A00 | kind (1..=3) << 4 | axis (0..=3)
    inst.data_id()
        .map(|d| usize::from((d >> 4) & 0xF) * 4 - 4 + usize::from(d & 0xF))
}

impl Inbox {
    /// Watches the protected streams `node` consumes (the runtime: all axis
    /// and valve feedback; an ECU: its setpoint), `timeout_us` each.
    pub fn for_node(node: Node, addrs: Addresses, timeout_us: u64, now: Timestamp) -> Self {
        Self::new(addrs, timeout_us, now, |i| i.is_received_by(node))
    }

    /// Watches every protected stream (a bus monitor).
    pub fn monitor(addrs: Addresses, timeout_us: u64, now: Timestamp) -> Self {
        Self::new(addrs, timeout_us, now, |_| true)
    }

    /// Watches the protected streams for which `watch` is true.
    pub fn new(
        addrs: Addresses,
        timeout_us: u64,
        now: Timestamp,
        watch: impl Fn(&Instance) -> bool,
    ) -> Self {
        let mut streams: [Option<Stream>; STREAMS] = Default::default();
        for inst in INSTANCES.iter().filter(|i| watch(i)) {
            if let (Some(s), Some(rx)) = (
                slot(inst),
                E2eReceiver::for_instance(*inst, timeout_us, now),
            ) {
                streams[s] = Some(Stream {
                    instance: *inst,
                    rx,
                });
            }
        }
        Self {
            addrs,
            streams,
            rejected: RejectCounters::default(),
        }
    }

    /// Handles one received frame. Malformed frames are counted and returned
    /// as the error; frames of watched streams go through their E2E receiver.
    ///
    /// A frame of a watched stream is decoded *before* its E2E check: one
    /// whose CRC is intact but whose values do not decode (an undefined enum
    /// value, a raw value out of range) is counted as `out_of_range` and
    /// returned as that error without reaching the E2E receiver, so it
    /// neither refreshes the stream's timeout nor advances its counter. A
    /// stream of nothing but such frames goes `NoNewData` -> `Timeout` at
    /// [`end_cycle`](Self::end_cycle) like a silent one. A CRC mismatch on a
    /// watched stream stays the E2E receiver's business (`CrcError`,
    /// [`Inbound::Discarded`]).
    pub fn receive(&mut self, frame: &Frame, at: Timestamp) -> Result<Inbound, DecodeError> {
        let inst = classify(frame, &self.addrs).inspect_err(|e| self.rejected.count(e))?;
        let decoded = decode(frame, &self.addrs);
        let Some(stream) = slot(&inst).and_then(|s| self.streams[s].as_mut()) else {
            let message = decoded.inspect_err(|e| self.rejected.count(e))?;
            return Ok(Inbound::Message { message, e2e: None });
        };
        if let Err(e @ DecodeError::OutOfRange { .. }) = decoded {
            self.rejected.count(&e);
            return Err(e);
        }
        let st = stream.rx.check(Some(frame.data8()), at);
        if !st.is_usable() {
            return Ok(Inbound::Discarded {
                instance: inst,
                e2e: st,
            });
        }
        // Usable means the CRC matched, and decode() found nothing else
        // wrong above: `decoded` is Ok here.
        let message = decoded.inspect_err(|e| self.rejected.count(e))?;
        Ok(Inbound::Message {
            message,
            e2e: Some(st),
        })
    }

    /// Ends a control cycle ([`E2eReceiver::end_cycle`] of every watched
    /// stream): a stream that got no frame since the last call is checked
    /// for `NoNewData` / `Timeout`, one that got only unusable frames
    /// reports `Timeout` once its last accepted frame is older than the
    /// timeout. Returns each watched stream's status for the cycle (index =
    /// stream slot, `None` = unwatched).
    pub fn end_cycle(&mut self, now: Timestamp) -> [Option<StreamStatus>; STREAMS] {
        let mut out = [None; STREAMS];
        for (o, s) in out.iter_mut().zip(self.streams.iter_mut()) {
            if let Some(s) = s {
                let status = s.rx.end_cycle(now);
                *o = Some(StreamStatus {
                    instance: s.instance,
                    status,
                });
            }
        }
        out
    }

    /// The E2E receiver of a watched stream.
    pub fn receiver(&self, inst: &Instance) -> Option<&E2eReceiver> {
        slot(inst)
            .and_then(|s| self.streams[s].as_ref())
            .map(|s| &s.rx)
    }

    /// Rejections so far.
    pub fn rejected(&self) -> &RejectCounters {
        &self.rejected
    }

    /// The totals a [`Heartbeat`](crate::Heartbeat) reports:
    /// (CRC errors, sequence errors = repeated + wrong sequence + out of
    /// order, timeouts, rejected frames), summed over the watched streams.
    pub fn heartbeat_counts(&self) -> (u32, u32, u32, u32) {
        let mut crc = 0u32;
        let mut seq = 0u32;
        let mut timeouts = 0u32;
        for s in self.streams.iter().flatten() {
            let c = s.rx.counters();
            crc = crc.saturating_add(c.crc_error);
            seq = seq
                .saturating_add(c.repeated)
                .saturating_add(c.wrong_sequence)
                .saturating_add(c.out_of_order);
            timeouts = timeouts.saturating_add(c.timeout);
        }
        (crc, seq, timeouts, self.rejected.total())
    }
}
