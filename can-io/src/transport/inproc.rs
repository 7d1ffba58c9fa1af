//! An in-process CAN bus with real bus semantics and fault injection.
//!
//! Every connected node sees every frame except its own. Frames are
//! serialised on one virtual wire: a frame occupies the bus for its
//! worst-case bit time at the configured bitrate, and when several are
//! ready the lowest identifier wins arbitration, as on real CAN. Receivers
//! see a frame (with that timestamp) when its transmission ends.
//!
//! Two clocks: [`Clock::Wall`] for the demo and real-time loops (blocking
//! receives really wait), and [`Clock::Simulated`] for deterministic
//! lock-step tests, where time moves only through [`InProcessBus::advance`]
//! or a `recv_timeout`, which consumes simulated time up to the next delivery
//! or its deadline. Use the simulated clock from one thread.
//!
//! Faults ([`Faults`], per sending node): drop rate, corruption rate (one
//! data bit flipped, as if a bug or gateway damaged the frame before the CAN
//! CRC was computed, so only the E2E CRC can catch it), fixed delay and
//! random jitter. Per node also: babbling ([`InProcessBus::set_babbling`], a
//! node that transmits one frame back-to-back and starves everything with a
//! higher ID) and bus-off ([`InProcessBus::set_bus_off`]).

use crate::frame::{Frame, Timestamp};
use crate::transport::{BusEvent, CanTransport, Received, Rx};
use embedded_can::{Frame as _, Id};
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Where bus time comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clock {
    /// Monotonic wall clock, reported as µs since the UNIX epoch.
    Wall,
    /// Simulated time starting at `start`, advanced explicitly.
    Simulated {
        /// Initial bus time.
        start: Timestamp,
    },
}

/// Bus parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusConfig {
    /// Bit rate, bit/s (classic CAN: up to 1 000 000). Default 500 000.
    pub bitrate: u32,
    /// Clock source. Default wall clock.
    pub clock: Clock,
    /// Receive queue capacity per node, frames; further frames are dropped
    /// and counted as overflows (like a full socket buffer). Default 1024.
    pub rx_capacity: usize,
    /// Transmit queue capacity per node, frames; `send` fails with
    /// [`InProcError::TxQueueFull`] beyond it. Default 64.
    pub tx_capacity: usize,
    /// Seed of the fault-injection random generator (runs are reproducible).
    pub seed: u64,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            bitrate: 500_000,
            clock: Clock::Wall,
            rx_capacity: 1024,
            tx_capacity: 64,
            seed: 0x5EED_CAFE,
        }
    }
}

impl BusConfig {
    /// Default config with a simulated clock starting at 1 700 000 000 s.
    pub fn simulated() -> Self {
        Self {
            clock: Clock::Simulated {
                start: Timestamp(1_700_000_000_000_000),
            },
            ..Self::default()
        }
    }
}

/// Faults applied to the frames one node sends. All zero = a perfect bus.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Faults {
    /// Probability 0..=1 that a frame is lost (the sender is not told).
    pub drop_rate: f64,
    /// Probability 0..=1 that one random data bit is flipped.
    pub corrupt_rate: f64,
    /// Fixed delay before the frame enters arbitration, µs. Delay plus
    /// jitter saturate at the end of bus time: `u64::MAX` holds the frame
    /// back for good (it keeps its place in the sender's queue).
    pub delay_us: u64,
    /// Additional uniformly random delay 0..=jitter_us, µs.
    pub jitter_us: u64,
}

/// Handle of a connected node, for the fault-injection calls.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct NodeId(usize);

/// Errors of [`BusNode`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InProcError {
    /// The node is bus-off (injected); it can neither send nor receive.
    BusOff,
    /// The node's transmit queue is full (the bus is saturated, e.g. by a
    /// babbling node).
    TxQueueFull,
}

impl std::fmt::Display for InProcError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            InProcError::BusOff => f.write_str("node is bus-off"),
            InProcError::TxQueueFull => f.write_str("transmit queue full"),
        }
    }
}

impl std::error::Error for InProcError {}

/// Bus-wide counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStats {
    /// Frames that completed transmission (babble included).
    pub transmitted: u64,
    /// Frames dropped by injection.
    pub dropped: u64,
    /// Frames corrupted by injection.
    pub corrupted: u64,
    /// Babble frames transmitted.
    pub babbled: u64,
    /// Receptions lost to full receive queues (all nodes).
    pub rx_overflows: u64,
}

#[derive(Debug)]
struct Slot {
    name: String,
    connected: bool,
    rx: VecDeque<Received>,
    faults: Faults,
    bus_off: bool,
    babble: Option<Frame>,
    tx_pending: usize,
}

#[derive(Debug)]
struct Pending {
    ready_at: u64,
    seq: u64,
    frame: Frame,
    sender: usize,
}

#[derive(Debug)]
struct State {
    cfg: BusConfig,
    sim_now: u64,
    slots: Vec<Slot>,
    pending: Vec<Pending>,
    in_flight: Option<(Frame, usize, u64, bool)>,
    bus_free_at: u64,
    seq: u64,
    rng: u64,
    stats: BusStats,
}

#[derive(Debug)]
struct Shared {
    state: Mutex<State>,
    cond: Condvar,
    wall: Option<(Instant, u64)>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic in another thread while holding the lock leaves the state
        // consistent enough for a test bus; never propagate the poison.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn now_us(&self, st: &State) -> u64 {
        match self.wall {
            Some((origin, epoch)) => epoch + origin.elapsed().as_micros() as u64,
            None => st.sim_now,
        }
    }
}

/// Worst-case length of a frame on the wire, bits, stuff bits included
/// (Davis et al. 2007: 29-bit ID: 8n + 67 + ⌊(54 + 8n - 1)/4⌋).
pub fn frame_bits(frame: &Frame) -> u64 {
    let n = if frame.is_remote_frame() {
        0
    } else {
        frame.dlc() as u64
    };
    let (fixed, stuffable) = if frame.is_extended() {
        (67, 54)
    } else {
        (47, 34)
    };
    8 * n + fixed + (stuffable + 8 * n - 1) / 4
}

/// Arbitration key: lower wins. Standard IDs compare by their 11 bits
/// against an extended ID's top 11 bits and win ties (SRR/IDE recessive).
fn arbitration_key(frame: &Frame) -> u64 {
    let base = match frame.id() {
        Id::Standard(s) => u64::from(s.as_raw()) << 20,
        Id::Extended(e) => {
            let raw = u64::from(e.as_raw());
            ((raw >> 18) << 20) | (1 << 19) | ((raw & 0x3FFFF) << 1)
        }
    };
    base | u64::from(frame.is_remote_frame())
}

impl State {
    fn next_random(&mut self) -> u64 {
        // splitmix64: tiny, seedable, good enough for fault injection.
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && ((self.next_random() >> 11) as f64 / (1u64 << 53) as f64) < p
    }

    fn frame_time_us(&self, frame: &Frame) -> u64 {
        let bitrate = u64::from(self.cfg.bitrate.max(1));
        (frame_bits(frame) * 1_000_000).div_ceil(bitrate).max(1)
    }

    fn babbler(&self) -> Option<(usize, Frame)> {
        self.slots
            .iter()
            .enumerate()
            .filter(|(_, s)| s.connected && !s.bus_off)
            .filter_map(|(i, s)| s.babble.map(|f| (i, f)))
            .min_by_key(|(_, f)| arbitration_key(f))
    }

    /// When the next thing happens on the wire, if anything is queued.
    fn next_event(&self) -> Option<u64> {
        if let Some((_, _, done, _)) = self.in_flight {
            return Some(done);
        }
        let pending = self.pending.iter().map(|p| p.ready_at).min();
        let ready = if self.babbler().is_some() {
            Some(self.bus_free_at)
        } else {
            pending
        };
        ready.map(|t| t.max(self.bus_free_at))
    }

    /// Runs the wire up to `now`: completes transmissions and arbitrates.
    fn run_until(&mut self, now: u64) {
        loop {
            if let Some((frame, sender, done, babble)) = self.in_flight {
                if done > now {
                    return;
                }
                self.in_flight = None;
                self.deliver(frame, sender, done, babble);
            }
            let Some(start) = self.next_event() else {
                return;
            };
            if start > now {
                return;
            }
            // Arbitration among everything ready at `start`.
            let best_pending = self
                .pending
                .iter()
                .enumerate()
                .filter(|(_, p)| p.ready_at <= start)
                .min_by_key(|(_, p)| (arbitration_key(&p.frame), p.seq))
                .map(|(i, p)| (i, arbitration_key(&p.frame)));
            let babbler = self.babbler();
            let (frame, sender, is_babble) = match (best_pending, babbler) {
                (Some((_, pk)), Some((b, bf))) if arbitration_key(&bf) <= pk => (bf, b, true),
                (Some((i, _)), _) => {
                    let p = self.pending.swap_remove(i);
                    let slot = &mut self.slots[p.sender];
                    slot.tx_pending = slot.tx_pending.saturating_sub(1);
                    (p.frame, p.sender, false)
                }
                (None, Some((b, bf))) => (bf, b, true),
                (None, None) => return,
            };
            let done = start.saturating_add(self.frame_time_us(&frame));
            self.bus_free_at = done;
            self.in_flight = Some((frame, sender, done, is_babble));
        }
    }

    fn deliver(&mut self, frame: Frame, sender: usize, at: u64, babble: bool) {
        self.stats.transmitted += 1;
        if babble {
            self.stats.babbled += 1;
        }
        let cap = self.cfg.rx_capacity;
        let received = Received {
            at: Timestamp(at),
            rx: Rx::Frame(frame),
        };
        for (i, slot) in self.slots.iter_mut().enumerate() {
            if i == sender || !slot.connected || slot.bus_off {
                continue;
            }
            if slot.rx.len() >= cap {
                self.stats.rx_overflows += 1;
            } else {
                slot.rx.push_back(received);
            }
        }
    }

    fn push_event(&mut self, node: usize, ev: BusEvent, at: u64) {
        // Events bypass the capacity limit: losing a bus-off report would
        // hide the very fault the runtime must react to.
        self.slots[node].rx.push_back(Received {
            at: Timestamp(at),
            rx: Rx::Bus(ev),
        });
    }
}

/// The bus. Cloning gives another handle to the same bus.
#[derive(Clone, Debug)]
pub struct InProcessBus {
    shared: Arc<Shared>,
}

impl Default for InProcessBus {
    fn default() -> Self {
        Self::new(BusConfig::default())
    }
}

impl InProcessBus {
    /// A new, empty bus.
    pub fn new(cfg: BusConfig) -> Self {
        let (wall, sim_now) = match cfg.clock {
            Clock::Wall => {
                let epoch = SystemTime::now()
                    .duration_since(UNIX_EPOCH)
                    .map(|d| d.as_micros() as u64)
                    .unwrap_or(0);
                (Some((Instant::now(), epoch)), 0)
            }
            Clock::Simulated { start } => (None, start.as_micros()),
        };
        let state = State {
            cfg,
            sim_now,
            slots: Vec::new(),
            pending: Vec::new(),
            in_flight: None,
            bus_free_at: 0,
            seq: 0,
            rng: cfg.seed,
            stats: BusStats::default(),
        };
        Self {
            shared: Arc::new(Shared {
                state: Mutex::new(state),
                cond: Condvar::new(),
                wall,
            }),
        }
    }

    /// Connects a new node.
    pub fn connect(&self, name: &str) -> BusNode {
        let mut st = self.shared.lock();
        // The receive FIFO is allocated at its full size here, like a CAN
        // controller's: a node that falls behind then overflows (counted)
        // instead of growing the queue, so a sender never allocates.
        let rx = VecDeque::with_capacity(st.cfg.rx_capacity);
        st.slots.push(Slot {
            name: name.to_string(),
            connected: true,
            rx,
            faults: Faults::default(),
            bus_off: false,
            babble: None,
            tx_pending: 0,
        });
        BusNode {
            shared: Arc::clone(&self.shared),
            id: st.slots.len() - 1,
        }
    }

    fn with_slot(&self, node: NodeId, f: impl FnOnce(&mut State, u64)) {
        let mut st = self.shared.lock();
        let now = self.shared.now_us(&st);
        st.run_until(now);
        if node.0 < st.slots.len() {
            f(&mut st, now);
        }
        drop(st);
        self.shared.cond.notify_all();
    }

    /// Sets the faults applied to frames `node` sends from now on.
    pub fn set_faults(&self, node: NodeId, faults: Faults) {
        self.with_slot(node, |st, _| st.slots[node.0].faults = faults);
    }

    /// Makes `node` babble `frame` back-to-back (`None` stops it).
    pub fn set_babbling(&self, node: NodeId, frame: Option<Frame>) {
        self.with_slot(node, |st, now| {
            // The babbler starts now, not at the last time the bus was busy.
            st.bus_free_at = st.bus_free_at.max(now);
            st.slots[node.0].babble = frame;
        });
    }

    /// Forces `node` bus-off (`true`, it receives [`BusEvent::BusOff`], its
    /// queued frames are lost, sends fail) or restarts it (`false`,
    /// [`BusEvent::Restarted`]).
    pub fn set_bus_off(&self, node: NodeId, off: bool) {
        self.with_slot(node, |st, now| {
            if st.slots[node.0].bus_off == off {
                return;
            }
            st.slots[node.0].bus_off = off;
            if off {
                st.pending.retain(|p| p.sender != node.0);
                st.slots[node.0].tx_pending = 0;
                st.slots[node.0].rx.clear();
                st.push_event(node.0, BusEvent::BusOff, now);
            } else {
                st.push_event(node.0, BusEvent::Restarted, now);
            }
        });
    }

    /// Delivers a controller event (e.g. [`BusEvent::ErrorPassive`]) to `node`.
    pub fn inject_event(&self, node: NodeId, ev: BusEvent) {
        self.with_slot(node, |st, now| st.push_event(node.0, ev, now));
    }

    /// Current bus time.
    pub fn now(&self) -> Timestamp {
        let st = self.shared.lock();
        Timestamp(self.shared.now_us(&st))
    }

    /// Simulated clock: moves time forward by `us` and delivers what
    /// completes meanwhile. Wall clock: only delivers what is due (time is
    /// the wall's).
    pub fn advance(&self, us: u64) {
        let mut st = self.shared.lock();
        if self.shared.wall.is_none() {
            st.sim_now = st.sim_now.saturating_add(us);
        }
        let now = self.shared.now_us(&st);
        st.run_until(now);
        drop(st);
        self.shared.cond.notify_all();
    }

    /// Bus-wide counters.
    pub fn stats(&self) -> BusStats {
        self.shared.lock().stats
    }

    /// Name a node connected with.
    pub fn node_name(&self, node: NodeId) -> Option<String> {
        self.shared.lock().slots.get(node.0).map(|s| s.name.clone())
    }
}

/// One node's endpoint on an [`InProcessBus`]. Dropping it disconnects.
#[derive(Debug)]
pub struct BusNode {
    shared: Arc<Shared>,
    id: usize,
}

impl BusNode {
    /// This node's handle for fault injection.
    pub fn id(&self) -> NodeId {
        NodeId(self.id)
    }

    /// The bus this node is on.
    pub fn bus(&self) -> InProcessBus {
        InProcessBus {
            shared: Arc::clone(&self.shared),
        }
    }

    fn pop(&self, st: &mut State) -> Option<Received> {
        st.slots[self.id].rx.pop_front()
    }
}

impl Drop for BusNode {
    fn drop(&mut self) {
        let mut st = self.shared.lock();
        let id = self.id;
        st.slots[id].connected = false;
        st.slots[id].babble = None;
        st.slots[id].rx.clear();
        st.pending.retain(|p| p.sender != id);
    }
}

impl CanTransport for BusNode {
    type Error = InProcError;

    fn send(&mut self, frame: &Frame) -> Result<(), InProcError> {
        let mut st = self.shared.lock();
        let now = self.shared.now_us(&st);
        st.run_until(now);
        let slot = &st.slots[self.id];
        if slot.bus_off {
            return Err(InProcError::BusOff);
        }
        if slot.tx_pending >= st.cfg.tx_capacity {
            return Err(InProcError::TxQueueFull);
        }
        let faults = slot.faults;
        if st.chance(faults.drop_rate) {
            st.stats.dropped += 1;
            return Ok(());
        }
        let mut frame = *frame;
        if frame.dlc() > 0 && !frame.is_remote_frame() && st.chance(faults.corrupt_rate) {
            let bit = (st.next_random() % (frame.dlc() as u64 * 8)) as usize;
            let mut data = *frame.data8();
            data[bit / 8] ^= 1 << (bit % 8);
            frame = Frame::new(frame.id(), &data[..frame.dlc()]).unwrap_or(frame);
            st.stats.corrupted += 1;
        }
        let jitter = match faults.jitter_us {
            0 => 0,
            // The whole range: `jitter_us + 1` would overflow.
            u64::MAX => st.next_random(),
            j => st.next_random() % (j + 1),
        };
        st.seq += 1;
        let p = Pending {
            // Saturating: an absurd delay holds the frame back for ever (it
            // still occupies the sender's queue) instead of wrapping to "now".
            ready_at: now.saturating_add(faults.delay_us).saturating_add(jitter),
            seq: st.seq,
            frame,
            sender: self.id,
        };
        st.pending.push(p);
        st.slots[self.id].tx_pending += 1;
        st.run_until(now);
        drop(st);
        self.shared.cond.notify_all();
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<Received>, InProcError> {
        let timeout_us = timeout.as_micros().min(u128::from(u64::MAX / 4)) as u64;
        let mut st = self.shared.lock();
        let deadline = self.shared.now_us(&st).saturating_add(timeout_us);
        loop {
            let now = self.shared.now_us(&st);
            st.run_until(now);
            if let Some(r) = self.pop(&mut st) {
                return Ok(Some(r));
            }
            if now >= deadline {
                return Ok(None);
            }
            let wake = st
                .next_event()
                .map_or(deadline, |t| t.min(deadline))
                .max(now.saturating_add(1));
            if self.shared.wall.is_some() {
                st = self
                    .shared
                    .cond
                    .wait_timeout(st, Duration::from_micros(wake - now))
                    .map(|(g, _)| g)
                    .unwrap_or_else(|e| e.into_inner().0);
            } else {
                // Simulated: waiting is moving the clock to the next event.
                st.sim_now = wake;
            }
        }
    }

    fn try_recv(&mut self) -> Result<Option<Received>, InProcError> {
        let mut st = self.shared.lock();
        let now = self.shared.now_us(&st);
        st.run_until(now);
        Ok(self.pop(&mut st))
    }

    fn now(&self) -> Timestamp {
        let st = self.shared.lock();
        Timestamp(self.shared.now_us(&st))
    }
}
