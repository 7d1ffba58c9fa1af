//! Encode messages to frames and decode frames to messages.
//!
//! Decoding checks, in this order: extended data frame, known identifier
//! (exact match with the configured [`Addresses`]), DLC 8, E2E CRC (protected
//! kinds), every signal's raw range. The first failure is returned as a typed
//! [`DecodeError`]; nothing panics on any input. Stateful E2E checks
//! (counter sequence, timeouts) belong to [`crate::e2e::E2eReceiver`].
//!
//! One exception to the range check: the `Reason` of an `EmergencyStop`.
//! A stop must latch on `Active` alone, so a reason this receiver does not
//! know (a newer sender, a value outside the table) decodes as
//! [`StopReason::Unspecified`] instead of rejecting the frame.

use crate::addr::{Addresses, Axis};
use crate::crc::e2e_crc;
use crate::frame::Frame;
use crate::message::*;
use crate::signal::{EncodeError, SignalSpec};
use crate::spec::{Instance, DLC};
use embedded_can::{Frame as _, Id};

/// The largest signal table has 13 entries.
const MAX_SIGNALS: usize = 16;

/// Why a frame was not accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// An 11-bit identifier: this protocol uses 29-bit IDs only.
    StandardId {
        /// The identifier.
        id: u16,
    },
    /// A remote (RTR) frame: not used by this protocol.
    RemoteFrame {
        /// The raw identifier.
        id: u32,
    },
    /// No message of the protocol has this identifier (with these addresses).
    UnknownId {
        /// The raw 29-bit identifier.
        id: u32,
    },
    /// A known identifier with a DLC other than 8.
    WrongDlc {
        /// The message the ID belongs to.
        instance: Instance,
        /// The DLC received.
        dlc: u8,
    },
    /// The E2E CRC does not match the payload and the expected data ID.
    CrcMismatch {
        /// The message the ID belongs to.
        instance: Instance,
        /// CRC computed by the receiver.
        expected: u8,
        /// CRC found in byte 0.
        received: u8,
    },
    /// A signal's raw value is outside its range (or an undefined enum value).
    OutOfRange {
        /// The message.
        instance: Instance,
        /// The signal's DBC name.
        signal: &'static str,
        /// The raw value found.
        raw: i64,
    },
}

impl core::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DecodeError::StandardId { id } => write!(f, "standard 11-bit id 0x{id:03X}"),
            DecodeError::RemoteFrame { id } => write!(f, "remote frame 0x{id:08X}"),
            DecodeError::UnknownId { id } => write!(f, "unknown id 0x{id:08X}"),
            DecodeError::WrongDlc { instance, dlc } => {
                write!(f, "{instance}: dlc {dlc}, expected {DLC}")
            }
            DecodeError::CrcMismatch {
                instance,
                expected,
                received,
            } => {
                write!(
                    f,
                    "{instance}: e2e crc 0x{received:02X}, expected 0x{expected:02X}"
                )
            }
            DecodeError::OutOfRange {
                instance,
                signal,
                raw,
            } => {
                write!(f, "{instance}.{signal}: raw value {raw} out of range")
            }
        }
    }
}

/// Encodes a message into its frame, CRC included for protected kinds.
///
/// Values outside a signal's range saturate or are rejected according to
/// that signal's [`Policy`](crate::signal::Policy); NaN is always rejected.
pub fn encode(msg: &Message, addrs: &Addresses) -> Result<Frame, EncodeError> {
    let inst = msg.instance();
    let t = inst.signals();
    let mut raws = [0i64; MAX_SIGNALS];
    let phys = |i: usize, v: f32| t[i].raw_from_phys(v);
    let int = |i: usize, v: i64| t[i].raw_from_int(v);
    let mut set = |first: usize, vals: &[Result<i64, EncodeError>]| -> Result<(), EncodeError> {
        for (slot, v) in raws[first..].iter_mut().zip(vals) {
            *slot = (*v)?;
        }
        Ok(())
    };
    match msg {
        Message::Setpoint(m) => set(
            1,
            &[
                int(1, m.counter.into()),
                int(2, m.mode.to_raw().into()),
                phys(3, m.position),
                phys(4, m.velocity),
                phys(5, m.feed_forward),
            ],
        )?,
        Message::AxisFeedback(m) => {
            set(
                1,
                &[
                    int(1, m.counter.into()),
                    int(2, m.mode.to_raw().into()),
                    phys(3, m.position),
                    phys(4, m.velocity),
                ],
            )?;
            set(5, &bits(m.status.bits()))?;
        }
        Message::ValveFeedback(m) => {
            set(
                1,
                &[
                    int(1, m.counter.into()),
                    phys(2, m.pressure_a),
                    phys(3, m.pressure_b),
                    phys(4, m.spool),
                ],
            )?;
            set(5, &bits(m.faults.bits()))?;
        }
        Message::Heartbeat(m) => set(
            0,
            &[
                int(0, m.state.to_raw().into()),
                int(1, m.counter.into()),
                int(2, m.can_rx_errors.into()),
                int(3, m.can_tx_errors.into()),
                int(4, m.crc_errors.into()),
                int(5, m.sequence_errors.into()),
                int(6, m.timeouts.into()),
                int(7, m.rejected_frames.into()),
            ],
        )?,
        Message::EmergencyStop(m) => set(
            0,
            &[
                int(0, m.active.into()),
                int(1, m.reason.to_raw().into()),
                int(2, m.counter.into()),
            ],
        )?,
        Message::CycleMarker(m) => set(
            0,
            &[
                int(0, m.event.to_raw().into()),
                int(1, m.cycle.into()),
                phys(2, m.elapsed),
            ],
        )?,
        Message::SupervisorStatus(m) => set(
            0,
            &[
                int(0, m.state.to_raw().into()),
                int(1, m.estop_latched.into()),
                int(2, m.hold_reason.to_raw().into()),
                int(3, m.reason_axis.map_or(0, |a| a.index() as i64 + 1)),
                phys(4, m.speed_scale),
                int(5, m.counter.into()),
            ],
        )?,
    }
    let mut word = 0u64;
    for (s, r) in t.iter().zip(raws.iter()) {
        s.pack(&mut word, *r);
    }
    let mut data = word.to_le_bytes();
    seal(&inst, &mut data);
    Ok(Frame::with_data8(inst.id(addrs), data))
}

/// Writes the E2E CRC of a protected instance into byte 0.
fn seal(inst: &Instance, data: &mut [u8; 8]) {
    if let Some(data_id) = inst.data_id() {
        data[0] = e2e_crc(data_id, &data[1..]);
    }
}

/// `frame` with signal `signal` set to the raw value `raw` (no range check)
/// and its E2E CRC recomputed: what a faulty sender that seals whatever it
/// sends puts on the bus. For fault injection and tests; `None` when the
/// frame is of no message or the message has no such signal.
pub fn resealed_with_raw(
    frame: &Frame,
    addrs: &Addresses,
    signal: &str,
    raw: i64,
) -> Option<Frame> {
    let inst = classify(frame, addrs).ok()?;
    let spec = inst.signals().iter().find(|s| s.name == signal)?;
    let mut word = u64::from_le_bytes(*frame.data8());
    spec.pack(&mut word, raw);
    let mut data = word.to_le_bytes();
    seal(&inst, &mut data);
    Some(Frame::with_data8(inst.id(addrs), data))
}

/// The 8 flag bits as raw 0/1 values, LSB first.
fn bits(b: u8) -> [Result<i64, EncodeError>; 8] {
    core::array::from_fn(|i| Ok(i64::from((b >> i) & 1)))
}

/// Identifies the message a frame claims to be and checks its shape (ID,
/// frame type, DLC) without looking at the payload. Receivers use it to pick
/// the E2E stream before calling [`decode`].
pub fn classify(frame: &Frame, addrs: &Addresses) -> Result<Instance, DecodeError> {
    let raw = match frame.id() {
        Id::Standard(s) => return Err(DecodeError::StandardId { id: s.as_raw() }),
        Id::Extended(e) => e.as_raw(),
    };
    if frame.is_remote_frame() {
        return Err(DecodeError::RemoteFrame { id: raw });
    }
    let instance = Instance::from_id(raw, addrs).ok_or(DecodeError::UnknownId { id: raw })?;
    if frame.dlc() != DLC {
        return Err(DecodeError::WrongDlc {
            instance,
            dlc: frame.dlc() as u8,
        });
    }
    Ok(instance)
}

/// Decodes a frame, checking everything a single frame can show (see the
/// module doc). Reserved bits are ignored.
pub fn decode(frame: &Frame, addrs: &Addresses) -> Result<Message, DecodeError> {
    let inst = classify(frame, addrs)?;
    let data = *frame.data8();
    if let Some(data_id) = inst.data_id() {
        let expected = e2e_crc(data_id, &data[1..]);
        if expected != data[0] {
            return Err(DecodeError::CrcMismatch {
                instance: inst,
                expected,
                received: data[0],
            });
        }
    }
    let t = inst.signals();
    let word = u64::from_le_bytes(data);
    let mut raws = [0i64; MAX_SIGNALS];
    for (slot, s) in raws.iter_mut().zip(t) {
        let r = s.unpack(word);
        if r < s.raw_min || r > s.raw_max {
            if let Some(substitute) = lenient_on_decode(inst, s) {
                *slot = substitute;
                continue;
            }
            return Err(DecodeError::OutOfRange {
                instance: inst,
                signal: s.name,
                raw: r,
            });
        }
        *slot = r;
    }
    let r = Raw {
        inst,
        t,
        raws: &raws,
    };
    let axis = |inst: Instance| match inst.node {
        crate::addr::Node::Ecu(a) => a,
        // Protected kinds only exist for ECUs (Instance::from_id checks the
        // instance table); Swing is an unreachable placeholder.
        crate::addr::Node::Runtime => Axis::Swing,
    };
    Ok(match inst.kind {
        crate::spec::MessageKind::Setpoint => Message::Setpoint(Setpoint {
            axis: axis(inst),
            counter: r.u8(1),
            mode: r.choice(2, SetpointMode::from_raw)?,
            position: r.phys(3),
            velocity: r.phys(4),
            feed_forward: r.phys(5),
        }),
        crate::spec::MessageKind::AxisFeedback => Message::AxisFeedback(AxisFeedback {
            axis: axis(inst),
            counter: r.u8(1),
            mode: r.choice(2, SetpointMode::from_raw)?,
            position: r.phys(3),
            velocity: r.phys(4),
            status: AxisStatus::from_bits(r.flags(5)),
        }),
        crate::spec::MessageKind::ValveFeedback => Message::ValveFeedback(ValveFeedback {
            axis: axis(inst),
            counter: r.u8(1),
            pressure_a: r.phys(2),
            pressure_b: r.phys(3),
            spool: r.phys(4),
            faults: ValveFaults::from_bits(r.flags(5)),
        }),
        crate::spec::MessageKind::Heartbeat => Message::Heartbeat(Heartbeat {
            node: inst.node,
            state: r.choice(0, NodeState::from_raw)?,
            counter: r.u8(1),
            can_rx_errors: r.u8(2),
            can_tx_errors: r.u8(3),
            crc_errors: r.u32(4),
            sequence_errors: r.u32(5),
            timeouts: r.u32(6),
            rejected_frames: r.u32(7),
        }),
        crate::spec::MessageKind::EmergencyStop => Message::EmergencyStop(EmergencyStop {
            sender: inst.node,
            active: r.raws[0] != 0,
            reason: r.choice(1, StopReason::from_raw)?,
            counter: r.u8(2),
        }),
        crate::spec::MessageKind::CycleMarker => Message::CycleMarker(CycleMarker {
            event: r.choice(0, CycleEvent::from_raw)?,
            cycle: r.u32(1),
            elapsed: r.phys(2),
        }),
        crate::spec::MessageKind::SupervisorStatus => Message::SupervisorStatus(SupervisorStatus {
            state: r.choice(0, NodeState::from_raw)?,
            estop_latched: r.raws[1] != 0,
            hold_reason: r.choice(2, HoldReason::from_raw)?,
            reason_axis: if r.raws[3] == 0 {
                None
            } else {
                Some(r.choice(3, |n| Axis::from_index((n - 1) as usize))?)
            },
            speed_scale: r.phys(4),
            counter: r.u8(5),
        }),
    })
}

/// The raw value that stands in for an out-of-range one of signal `s`, for
/// the only signal that has one: an emergency stop's `Reason` (an unknown
/// reason is [`StopReason::Unspecified`]; the stop itself is `Active`).
/// Every other signal is rejected when out of range.
fn lenient_on_decode(inst: Instance, s: &SignalSpec) -> Option<i64> {
    (inst.kind == crate::spec::MessageKind::EmergencyStop && s.name == "Reason")
        .then_some(i64::from(StopReason::Unspecified.to_raw()))
}

/// Range-checked raw values of one frame, with typed accessors.
struct Raw<'a> {
    inst: Instance,
    t: &'static [SignalSpec],
    raws: &'a [i64; MAX_SIGNALS],
}

impl Raw<'_> {
    fn phys(&self, i: usize) -> f32 {
        self.t[i].phys_from_raw(self.raws[i])
    }

    // The range check in decode() bounds every raw value by its table range,
    // which for these signals lies within the target type.
    fn u8(&self, i: usize) -> u8 {
        self.raws[i].clamp(0, 255) as u8
    }

    fn u32(&self, i: usize) -> u32 {
        self.raws[i].clamp(0, i64::from(u32::MAX)) as u32
    }

    fn flags(&self, first: usize) -> u8 {
        (0..8).fold(0u8, |acc, i| {
            acc | (((self.raws[first + i] & 1) as u8) << i)
        })
    }

    fn choice<T>(&self, i: usize, f: impl Fn(i64) -> Option<T>) -> Result<T, DecodeError> {
        f(self.raws[i]).ok_or(DecodeError::OutOfRange {
            instance: self.inst,
            signal: self.t[i].name,
            raw: self.raws[i],
        })
    }
}
