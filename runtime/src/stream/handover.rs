//! Lock-free hand-over between the cycle (planner) thread and the streaming
//! thread: three single-producer single-consumer queues (heapless, fixed
//! capacity, allocated once here; enqueue and dequeue neither lock nor
//! allocate).
//!
//! - motions, cycle -> stream: finished [`Motion`]s; the streaming thread
//!   takes the next one when the current one ends, so a plan handed over
//!   while a motion runs starts seamlessly after it;
//! - control, cycle -> stream: supervisor [`Trigger`]s from outside the
//!   streaming thread (planner failure, rejected plan, operator stop, resume);
//! - events, stream -> cycle: [`Event`]s (transitions, segment and motion
//!   progress, what a dig did), for logging, publishing and the terrain update.
//!
//! Planner statistics for `excavator/status` go the same way through
//! [`PlannerStats`] (atomics).

use core::sync::atomic::{AtomicU64, Ordering};

use heapless::spsc::{Consumer, Producer, Queue};

use crate::stream::motion::{Motion, SegmentKind};
use crate::supervisor::{Outcome, State, Transition, Trigger};

/// Motions in flight (one running is outside the queue): capacity 2.
pub const MOTION_SLOTS: usize = 3;
/// Control triggers: capacity 15.
pub const CONTROL_SLOTS: usize = 16;
/// Events: capacity 255.
pub const EVENT_SLOTS: usize = 256;

/// r bins of the dig record: 5 cm from r = 0.
pub const DIG_BINS: usize = 320;
/// Bin width, m.
pub const DIG_BIN_WIDTH: f64 = 0.05;

/// What the streaming thread saw during one dig segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DigRecord {
    /// Motion id.
    pub motion: u64,
    /// Cycle.
    pub cycle: u32,
    /// Segment start and end, s since the loop started.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Lowest feedback tip height per r bin (NaN: bin not visited), m.
    pub lowest_z: [f32; DIG_BINS],
    /// Samples.
    pub samples: u32,
    /// Sum of squared tip errors (setpoint vs feedback), m^2.
    pub tracking_sq_sum: f64,
    /// Largest tip error, m.
    pub tracking_max: f64,
    /// Deadline misses during the dig.
    pub deadline_misses: u64,
    /// Whether the dig segment ran to its end; false: a supervisor stop cut
    /// it short, and the bucket stopped in the ground.
    pub complete: bool,
}

impl DigRecord {
    /// Empty record.
    pub fn new(motion: u64, cycle: u32, start_s: f64) -> Self {
        Self {
            motion,
            cycle,
            start_s,
            end_s: start_s,
            lowest_z: [f32::NAN; DIG_BINS],
            samples: 0,
            tracking_sq_sum: 0.0,
            tracking_max: 0.0,
            deadline_misses: 0,
            complete: false,
        }
    }

    /// Records the feedback tip at `(r, z)` and the tip error `e` (m).
    pub fn record(&mut self, r: f64, z: f64, e: f64) {
        if r.is_finite() && z.is_finite() && r >= 0.0 {
            let i = (r / DIG_BIN_WIDTH) as usize;
            if i < DIG_BINS {
                let z = z as f32;
                if self.lowest_z[i].is_nan() || z < self.lowest_z[i] {
                    self.lowest_z[i] = z;
                }
            }
        }
        if e.is_finite() {
            self.samples += 1;
            self.tracking_sq_sum += e * e;
            self.tracking_max = self.tracking_max.max(e);
        }
    }

    /// RMS tip error, m.
    pub fn tracking_rms(&self) -> f64 {
        if self.samples == 0 {
            0.0
        } else {
            (self.tracking_sq_sum / f64::from(self.samples)).sqrt()
        }
    }

    /// The visited bins as (r at the bin centre, lowest z).
    pub fn path(&self) -> impl Iterator<Item = [f64; 2]> + '_ {
        self.lowest_z
            .iter()
            .enumerate()
            .filter(|(_, z)| !z.is_nan())
            .map(|(i, z)| [(i as f64 + 0.5) * DIG_BIN_WIDTH, f64::from(*z)])
    }
}

/// From the streaming thread. Plain data in a fixed-size queue: boxing the
/// large dig record would allocate on the streaming path.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// A supervisor transition.
    Transition {
        /// What changed.
        transition: Transition,
        /// The dig cycle it belongs to ([`Event::cycle`]).
        cycle: Option<u32>,
    },
    /// A trigger that changed nothing (noted or refused), for the log.
    Noted {
        /// Time, s.
        time_s: f64,
        /// The trigger.
        trigger: Trigger,
        /// Whether the supervisor refused it.
        refused: bool,
        /// The supervisor's state when it came (it did not change): what
        /// a noted trigger means depends on it ([`Trigger::noted_in`]).
        state: State,
        /// The dig cycle it belongs to ([`Event::cycle`]).
        cycle: Option<u32>,
    },
    /// A segment started.
    SegmentStarted {
        /// Motion id.
        motion: u64,
        /// Cycle.
        cycle: u32,
        /// Segment index.
        index: usize,
        /// Kind.
        kind: SegmentKind,
        /// Time, s.
        time_s: f64,
    },
    /// A dig segment ended, or a stop cut it short (`complete` false).
    DigDone(DigRecord),
    /// A motion ended normally.
    MotionDone {
        /// Motion id.
        motion: u64,
        /// Cycle.
        cycle: u32,
        /// Time, s.
        time_s: f64,
    },
    /// A motion was dropped (stop, or it did not start where the machine was).
    MotionAborted {
        /// Motion id.
        motion: u64,
        /// Cycle.
        cycle: u32,
        /// Time, s.
        time_s: f64,
    },
}

impl Event {
    /// What the streaming thread reports for the supervisor's `outcome` of
    /// `trigger` at `time_s`: the transition, or the trigger noted or
    /// refused in `state` (the supervisor's, it did not change); filed
    /// under dig cycle `cycle` ([`Event::cycle`]).
    pub fn of_outcome(
        outcome: Outcome,
        trigger: Trigger,
        time_s: f64,
        state: State,
        cycle: Option<u32>,
    ) -> Self {
        match outcome {
            Outcome::Changed(transition) => Event::Transition { transition, cycle },
            Outcome::Noted | Outcome::Refused => Event::Noted {
                time_s,
                trigger,
                refused: outcome == Outcome::Refused,
                state,
                cycle,
            },
        }
    }

    /// The dig cycle the event belongs to: the one its trigger names (a
    /// plan's), else the one whose motion produced it: the motion streaming
    /// when it came, the one starting (`Start`) or just ended
    /// (`MotionFinished`). `None`: no motion was running (the machine held
    /// a pose, e.g. between cycles or after a stop).
    ///
    /// The cycle thread files an event under that cycle's record: it plans
    /// cycle k + 1 while motion k settles, dumps and returns, so "the
    /// cycle being planned" is the wrong one for what that motion meets.
    pub fn cycle(&self) -> Option<u32> {
        match *self {
            Event::Transition { cycle, .. } | Event::Noted { cycle, .. } => cycle,
            Event::SegmentStarted { cycle, .. }
            | Event::MotionDone { cycle, .. }
            | Event::MotionAborted { cycle, .. } => Some(cycle),
            Event::DigDone(d) => Some(d.cycle),
        }
    }
}

/// Which kind of planning a recorded plan came from (`excavator/status`
/// counts and times each kind apart).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanKind {
    /// One cold attempt (search init), the cycle's whole planning.
    Cold,
    /// A warm replan, or the cold plan its comparison preferred.
    Warm,
    /// The second attempt of a planning whose first one failed: the cold
    /// retry after a failed warm start, a hold's second cold replan. Its
    /// time is both attempts', so it would skew the cold figures.
    Retried,
}

/// Plan counts and times per [`PlanKind`], us (count, last, sum, max).
#[derive(Debug, Default)]
pub struct PlannerStats {
    kinds: [[AtomicU64; 4]; 3],
}

impl PlannerStats {
    fn figures(&self, kind: PlanKind) -> &[AtomicU64; 4] {
        &self.kinds[kind as usize]
    }

    /// Records one planning's time (all its attempts).
    pub fn record(&self, kind: PlanKind, time_us: u64) {
        let a = self.figures(kind);
        a[0].fetch_add(1, Ordering::Relaxed);
        a[1].store(time_us, Ordering::Relaxed);
        a[2].fetch_add(time_us, Ordering::Relaxed);
        a[3].fetch_max(time_us, Ordering::Relaxed);
    }

    /// (count, [last, mean, max]) of the plans of `kind`.
    pub fn get(&self, kind: PlanKind) -> (u64, [u64; 3]) {
        let a = self.figures(kind);
        let n = a[0].load(Ordering::Relaxed);
        let mean = a[2].load(Ordering::Relaxed).checked_div(n).unwrap_or(0);
        (
            n,
            [
                a[1].load(Ordering::Relaxed),
                mean,
                a[3].load(Ordering::Relaxed),
            ],
        )
    }
}

/// The three queues (allocated once, boxed: a motion is ~30 kB).
#[derive(Debug)]
pub struct Handover {
    motions: Box<Queue<Motion, MOTION_SLOTS>>,
    control: Box<Queue<Trigger, CONTROL_SLOTS>>,
    events: Box<Queue<Event, EVENT_SLOTS>>,
}

impl Default for Handover {
    fn default() -> Self {
        Self::new()
    }
}

/// The cycle thread's ends.
pub struct CycleEnd<'a> {
    /// Motions to stream.
    pub motions: Producer<'a, Motion>,
    /// Triggers for the supervisor.
    pub control: Producer<'a, Trigger>,
    /// Events from the streaming thread.
    pub events: Consumer<'a, Event>,
}

/// The streaming thread's ends.
pub struct StreamEnd<'a> {
    /// Motions to stream.
    pub motions: Consumer<'a, Motion>,
    /// Triggers for the supervisor.
    pub control: Consumer<'a, Trigger>,
    /// Events to the cycle thread.
    pub events: Producer<'a, Event>,
}

impl core::fmt::Debug for CycleEnd<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("CycleEnd")
            .field("events_pending", &self.events.len())
            .finish_non_exhaustive()
    }
}

impl core::fmt::Debug for StreamEnd<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("StreamEnd")
            .field("motions_pending", &self.motions.len())
            .finish_non_exhaustive()
    }
}

impl Handover {
    /// Allocates the queues.
    pub fn new() -> Self {
        Self {
            motions: Box::new(Queue::new()),
            control: Box::new(Queue::new()),
            events: Box::new(Queue::new()),
        }
    }

    /// Splits into the two threads' ends.
    pub fn split(&mut self) -> (CycleEnd<'_>, StreamEnd<'_>) {
        let (mp, mc) = self.motions.split();
        let (cp, cc) = self.control.split();
        let (ep, ec) = self.events.split();
        (
            CycleEnd {
                motions: mp,
                control: cp,
                events: ec,
            },
            StreamEnd {
                motions: mc,
                control: cc,
                events: ep,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dig_record_keeps_the_lowest_point_per_bin() {
        let mut d = DigRecord::new(1, 0, 0.0);
        d.record(6.01, -0.5, 0.01);
        d.record(6.02, -0.7, 0.03);
        d.record(6.30, -0.2, f64::NAN);
        d.record(-1.0, -9.0, 0.0);
        let p: Vec<[f64; 2]> = d.path().collect();
        assert_eq!(p.len(), 2);
        assert!((p[0][0] - 6.025).abs() < 1e-9 && (p[0][1] + 0.7).abs() < 1e-6);
        assert_eq!(d.samples, 3);
        assert!((d.tracking_rms() - ((0.0001 + 0.0009) / 3.0f64).sqrt()).abs() < 1e-12);
        assert_eq!(d.tracking_max, 0.03);
    }

    #[test]
    fn planner_stats() {
        let s = PlannerStats::default();
        s.record(PlanKind::Cold, 300);
        s.record(PlanKind::Warm, 100);
        s.record(PlanKind::Warm, 50);
        s.record(PlanKind::Retried, 700);
        assert_eq!(s.get(PlanKind::Cold), (1, [300, 300, 300]));
        assert_eq!(s.get(PlanKind::Warm), (2, [50, 75, 100]));
        assert_eq!(s.get(PlanKind::Retried), (1, [700, 700, 700]));
    }
}
