//! End-to-end protection in the AUTOSAR E2E sense: the sender numbers each
//! frame of a stream with a 4-bit alive counter and seals it with a CRC-8
//! over the stream's data ID and payload (see [`crate::crc`]); the receiver
//! runs one [`E2eReceiver`] per stream and classifies every reception and
//! every control cycle.
//!
//! Layout in every protected frame: byte 0 = CRC, byte 1 bits 0..3 = counter.
//!
//! **Counter rule.** With `delta = (counter - last accepted counter) mod 16`:
//! 0 is `Repeated`, 1 is `Ok`, 2..=[`MAX_DELTA_COUNTER`] (7) is
//! `WrongSequence` (1..=6 frames lost; usable, the sequence resynchronises),
//! and 8..=15 is `OutOfOrder`: a frame from the past (15 = one step behind,
//! a duplicate delivered late by a reordering gateway, or a replay) or a
//! loss too large to tell from one. It is not usable, does not
//! resynchronise and does not refresh the timeout (AUTOSAR's
//! MaxDeltaCounter).
//!
//! **Timeout.** A 4-bit counter cannot tell "16 frames lost" from "in
//! sequence", nor "8 lost" from "8 behind": the timeout closes that gap.
//! Configure it below 8 periods (e.g. 3-5 periods; at 100 Hz, 30-50 ms):
//! then a healthy sender cannot produce a jump of 8 or more within the
//! timeout (a longer gap restarts the sequence), and `OutOfOrder` only ever
//! means an old frame. With a timeout of 8 or more periods (the runtime's
//! 100 ms feedback timeout is 10 periods of the 100 Hz `AxisFeedback`), a
//! real loss of 7 or more frames within the timeout shows as unusable
//! `OutOfOrder` frames until the timeout expires and the next frame
//! restarts the sequence: data is withheld, never old data accepted (a safe
//! failure; the runtime's feedback timeout then faults, as it would for the
//! same gap in silence). Keep it at most [`MAX_TIMEOUT_PERIODS`] (14)
//! periods in any case ([`wrap_safe_timeout_us`]): past 16 the counter
//! wraps within the timeout, and a loss of 16 frames passes for none (20
//! for 4).

use crate::crc::e2e_crc;
use crate::frame::Timestamp;
use crate::spec::Instance;

/// Alive counter modulus.
pub const COUNTER_MODULUS: u8 = 16;

/// Largest counter jump still taken as new data (`WrongSequence`, 6 frames
/// lost); a jump above it is [`E2eStatus::OutOfOrder`]. Half the counter
/// range: a frame one step behind (jump 15) must never pass for 14 lost.
pub const MAX_DELTA_COUNTER: u8 = 7;

/// Longest timeout, in periods of the stream, at which a loss can never
/// hide a whole wrap of the counter: the wrap takes 16 periods, and the
/// receive stamps of the two frames around a gap may each be a period off
/// (a late frame, a cycle's stamp), so 16 - 2.
pub const MAX_TIMEOUT_PERIODS: u64 = 14;

/// `timeout_us` cut to [`MAX_TIMEOUT_PERIODS`] transmit periods of
/// `period_us` µs (see the module doc): the receive timeout for a stream
/// whose sender transmits every `period_us`. A supervisor may wait longer
/// before it faults, but the E2E receiver must restart its sequence by then.
pub const fn wrap_safe_timeout_us(timeout_us: u64, period_us: u64) -> u64 {
    let bound = MAX_TIMEOUT_PERIODS.saturating_mul(period_us);
    if timeout_us < bound {
        timeout_us
    } else {
        bound
    }
}

/// Sender side of one stream: hands out the alive counter.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct E2eSender {
    next: u8,
}

impl Default for E2eSender {
    fn default() -> Self {
        Self::new()
    }
}

impl E2eSender {
    /// Starts at counter 0.
    pub const fn new() -> Self {
        Self { next: 0 }
    }

    /// The counter for the next frame; advances mod 16.
    pub fn next_counter(&mut self) -> u8 {
        let c = self.next;
        self.next = (self.next + 1) % COUNTER_MODULUS;
        c
    }
}

/// What one check found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum E2eStatus {
    /// CRC correct, counter = previous + 1 (or the first frame / the first
    /// after a timeout, which (re)starts the sequence).
    Ok,
    /// CRC correct, same counter as the previous accepted frame: a stuck or
    /// duplicating sender. The data is not new.
    Repeated,
    /// CRC correct, counter jumped by 2..=[`MAX_DELTA_COUNTER`]: `lost`
    /// frames are missing (1..=6). The data itself is intact and current;
    /// the sequence resynchronises on it.
    WrongSequence {
        /// Frames missed between the previous accepted frame and this one.
        lost: u8,
    },
    /// CRC correct, counter jumped by more than [`MAX_DELTA_COUNTER`]
    /// (8..=15): a frame from the past (a late duplicate, a replay) or a
    /// loss too large to tell from one. Not usable; neither resynchronises
    /// nor refreshes the timeout (see the module doc).
    OutOfOrder,
    /// CRC mismatch: corrupted, or a frame of another message (data ID).
    CrcError,
    /// No accepted frame for longer than the timeout: reported by a cycle
    /// check ([`E2eReceiver::end_cycle`], `check(None)`) whether or not
    /// unusable frames arrived in the cycle, and by a frame check for a
    /// repeated frame or a late new frame once the timeout has expired.
    Timeout,
    /// No frame this cycle, but still within the timeout.
    NoNewData,
}

impl E2eStatus {
    /// Whether the frame's values may be used (fresh and intact).
    pub const fn is_usable(self) -> bool {
        matches!(self, E2eStatus::Ok | E2eStatus::WrongSequence { .. })
    }
}

/// How often each status occurred (saturating).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct E2eCounters {
    /// [`E2eStatus::Ok`].
    pub ok: u32,
    /// [`E2eStatus::Repeated`].
    pub repeated: u32,
    /// [`E2eStatus::WrongSequence`] events.
    pub wrong_sequence: u32,
    /// Sum of `lost` over all wrong-sequence events.
    pub lost_frames: u32,
    /// [`E2eStatus::OutOfOrder`].
    pub out_of_order: u32,
    /// [`E2eStatus::CrcError`].
    pub crc_error: u32,
    /// [`E2eStatus::Timeout`].
    pub timeout: u32,
    /// [`E2eStatus::NoNewData`].
    pub no_new_data: u32,
}

impl E2eCounters {
    /// Total checks performed (frame checks, and cycle checks that reported
    /// `NoNewData` or `Timeout`).
    pub fn total(&self) -> u64 {
        [
            self.ok,
            self.repeated,
            self.wrong_sequence,
            self.out_of_order,
            self.crc_error,
            self.timeout,
            self.no_new_data,
        ]
        .iter()
        .map(|&c| u64::from(c))
        .sum()
    }
}

/// Receiver side of one stream.
///
/// Call [`check`](Self::check) with `Some(payload)` for every frame of the
/// stream (after [`crate::classify`] routed it here, and only for frames
/// that decode: see [`crate::Inbox::receive`]), and [`end_cycle`](Self::end_cycle)
/// once per control cycle (it calls `check(None)` for a cycle without
/// frames). `now` must come from one clock (use the transport's receive
/// timestamps and [`CanTransport::now`](crate::CanTransport::now)).
///
/// Timeout is judged against the last *accepted* (Ok / WrongSequence)
/// frame, so a sender that keeps repeating the same frame, or a stream of
/// nothing but corrupted or out-of-order frames, times out too: the cycle
/// check reports `Timeout` once the last accepted frame is older than the
/// timeout, whatever arrived since. A new (counter changed) valid frame
/// after a gap longer than the timeout restarts the sequence, whatever its
/// counter: it is reported as `Timeout` if no cycle check reported the gap
/// already, else as `Ok`; the frame after it is judged normally. The first
/// frame ever is `Ok`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct E2eReceiver {
    data_id: u16,
    timeout_us: u64,
    last_counter: Option<u8>,
    last_accepted: Timestamp,
    timed_out: bool,
    /// Status of the last frame checked since the last cycle check.
    cycle_last: Option<E2eStatus>,
    counters: E2eCounters,
}

impl E2eReceiver {
    /// A receiver for data ID `data_id`, timing out `timeout_us` µs after the
    /// last accepted frame; the clock starts at `now` (no frame yet).
    pub const fn new(data_id: u16, timeout_us: u64, now: Timestamp) -> Self {
        Self {
            data_id,
            timeout_us,
            last_counter: None,
            last_accepted: now,
            timed_out: false,
            cycle_last: None,
            counters: E2eCounters {
                ok: 0,
                repeated: 0,
                wrong_sequence: 0,
                lost_frames: 0,
                out_of_order: 0,
                crc_error: 0,
                timeout: 0,
                no_new_data: 0,
            },
        }
    }

    /// A receiver for a protected message instance; `None` for unprotected ones.
    pub fn for_instance(instance: Instance, timeout_us: u64, now: Timestamp) -> Option<Self> {
        instance.data_id().map(|id| Self::new(id, timeout_us, now))
    }

    /// The data ID this receiver expects.
    pub const fn data_id(&self) -> u16 {
        self.data_id
    }

    /// Counts so far.
    pub const fn counters(&self) -> &E2eCounters {
        &self.counters
    }

    /// Checks one reception (`Some`) or one cycle without reception (`None`).
    pub fn check(&mut self, payload: Option<&[u8; 8]>, now: Timestamp) -> E2eStatus {
        let status = self.classify(payload, now);
        self.cycle_last = payload.map(|_| status);
        self.count(status);
        status
    }

    /// Ends a control cycle and returns the stream's status for it: the
    /// last frame's status if a frame was checked since the last cycle end
    /// and either one was usable or the stream is within its timeout;
    /// `Timeout` (counted) once the last accepted frame is older than the
    /// timeout, even if unusable frames (`CrcError`, `Repeated`,
    /// `OutOfOrder`) kept arriving, whose own statuses stay counted; and
    /// `check(None, now)` (`NoNewData` / `Timeout`) if no frame came.
    pub fn end_cycle(&mut self, now: Timestamp) -> E2eStatus {
        match self.cycle_last.take() {
            None => self.check(None, now),
            // Usable, or a frame check that already reported the timeout.
            Some(st) if st.is_usable() || st == E2eStatus::Timeout => st,
            Some(st) => {
                if now.micros_since(self.last_accepted) > self.timeout_us {
                    self.timed_out = true;
                    self.count(E2eStatus::Timeout);
                    E2eStatus::Timeout
                } else {
                    st
                }
            }
        }
    }

    fn count(&mut self, status: E2eStatus) {
        let c = &mut self.counters;
        let slot = match status {
            E2eStatus::Ok => &mut c.ok,
            E2eStatus::Repeated => &mut c.repeated,
            E2eStatus::WrongSequence { lost } => {
                c.lost_frames = c.lost_frames.saturating_add(lost.into());
                &mut c.wrong_sequence
            }
            E2eStatus::OutOfOrder => &mut c.out_of_order,
            E2eStatus::CrcError => &mut c.crc_error,
            E2eStatus::Timeout => &mut c.timeout,
            E2eStatus::NoNewData => &mut c.no_new_data,
        };
        *slot = slot.saturating_add(1);
    }

    fn classify(&mut self, payload: Option<&[u8; 8]>, now: Timestamp) -> E2eStatus {
        let silent_too_long = now.micros_since(self.last_accepted) > self.timeout_us;
        let Some(p) = payload else {
            if silent_too_long {
                self.timed_out = true;
                return E2eStatus::Timeout;
            }
            return E2eStatus::NoNewData;
        };
        if e2e_crc(self.data_id, &p[1..]) != p[0] {
            return E2eStatus::CrcError;
        }
        let counter = p[1] & 0x0F;
        let Some(last) = self.last_counter else {
            self.accept(counter, now);
            return E2eStatus::Ok;
        };
        let delta = counter.wrapping_sub(last) % COUNTER_MODULUS;
        if delta == 0 {
            // Not new data, so it never refreshes the timeout: a stuck sender
            // repeating one frame goes from Repeated to Timeout.
            if silent_too_long {
                self.timed_out = true;
                return E2eStatus::Timeout;
            }
            return E2eStatus::Repeated;
        }
        if self.timed_out || silent_too_long {
            // The counter history is meaningless after a gap (it may have
            // wrapped any number of times): restart the sequence here.
            let unreported = !self.timed_out;
            self.accept(counter, now);
            return if unreported {
                E2eStatus::Timeout
            } else {
                E2eStatus::Ok
            };
        }
        if delta > MAX_DELTA_COUNTER {
            // From the past (or a loss beyond the rule): keep the sequence
            // and the timeout where the last accepted frame left them.
            return E2eStatus::OutOfOrder;
        }
        self.accept(counter, now);
        if delta == 1 {
            E2eStatus::Ok
        } else {
            E2eStatus::WrongSequence { lost: delta - 1 }
        }
    }

    fn accept(&mut self, counter: u8, now: Timestamp) {
        self.last_counter = Some(counter);
        self.last_accepted = now;
        self.timed_out = false;
    }
}
