//! The dig-cycle loop, on the cycle (planner) thread: plan cycle k (cold
//! the first time, warm-started after), hand the motion over (move to the
//! entry, settle, dig, settle, move to the dump pose, dwell), wait for the dig to
//! end, lower the runtime's terrain copy with the executed tip path, and
//! replan cycle k+1 while the machine settles, dumps and waits; the next
//! motion starts at the dump pose with the move to the new entry. Every
//! move to the entry or to the dump pose is checked against the ground
//! before the motion is handed over ([`crate::clearance`]); one that would
//! cut it becomes two, lifted over the pit end with the boom raised
//! ([`crate::transfer`]), and one that cuts it even so makes the plan a
//! rejected one (family `motion`).
//!
//! Plans the checker rejects, plans whose moves would cut the ground and
//! planner failures go to the supervisor; the
//! last valid plan is executed again if there is one, once: when the next
//! cycle has no valid plan of its own either, the ground has moved on twice
//! from what that plan was made for (typically a dig zone dug out so deep
//! that no entry meets the task's headings), and running it again would
//! swing the bucket through the air. Then, once the running motion has
//! finished (the dump and the return), the supervisor holds as it does
//! without a last valid plan; the loop tries two cold plans and ends if
//! neither is valid, or if the valid one's moves would cut the ground too.
//! A valid plan whose moves cannot be built, with nothing to fall back on,
//! holds the same way (after the running motion). A supervisor stop (hold, fault, e-stop) or a
//! termination signal ends the loop too (after a controlled stop). A
//! planner call that panics is a planner failure with reason `panic`, and
//! the planner is not called again ([`crate::planner_guard`]).
//!
//! Unless the operator is waited for (`[cycle] operator_wait_s` above 0):
//! then a stop outside a dig waits that long for `excavator command resume`
//! (Hold) or `reset` (Fault, a released EStop). Once the supervisor is
//! Ready again, the machine goes from where it stopped to the dump pose and
//! dwells there (so a loaded bucket is emptied), and the cycle whose dig had
//! not started runs again from there, with the plan it had. After a stop
//! during a dig the bucket is in the ground: it leaves the way it went in
//! (back onto the cut, then the dig backwards to its entry, through ground it
//! has just emptied), then to the dump pose; the cycle ends with what it dug
//! (taken off the terrain as any dig is), and the next one is planned on
//! that ground. Without the operator's wait, or after a second stop on
//! the way out, a stop in a dig ends the loop.

use std::time::{Duration, Instant};

use excavator_config::CycleSettings;
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{JointLimits, NJ};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::Trajectory;

use crate::planner::{CyclePlan, CyclePlanner, PlanFailure};
use crate::planner_guard::PanicGuard;
use crate::stream::handover::{CycleEnd, DigRecord, Event, PlanKind};
use crate::stream::motion::{dwell, joint_move, motion, Segment, SegmentKind};
use crate::stream::Shared;
use crate::supervisor::{State, Transition, Trigger};
use crate::transfer::{plan_transfer, PitEnd, TransferLimits};

/// Settings of the loop.
#[derive(Debug, Clone)]
pub struct LoopSettings {
    /// Cycles to dig (u32::MAX: until stopped).
    pub cycles: u32,
    /// Poses and times of the cycle.
    pub cycle: CycleSettings,
    /// Joint limits (transfer moves).
    pub limits: [JointLimits; NJ],
    /// Cylinder areas and the pump limit (transfer moves).
    pub linkage: Linkage,
    /// Bucket width, m (volume from the dug area).
    pub bucket_width: f64,
    /// The arm (the transfer moves' ground clearance, [`crate::clearance`]).
    pub model: Model,
    /// How long to wait for the supervisor to become ready.
    pub ready_timeout: Duration,
    /// The longest a controlled stop can take: from each joint's speed
    /// limit at its `supervisor.stop_deceleration` ([`stop_time`]).
    pub stop_time: Duration,
    /// Cycle records the report keeps, the latest ([`KEPT_CYCLES`] in a
    /// session); older ones are summed in [`LoopReport::earlier`].
    pub kept_cycles: usize,
}

/// Cycle records a session's report keeps. A run until stopped digs a
/// cycle every 15-20 s, and each record (plans, their ground, the dig)
/// takes a few kB: kept whole, a week's run would hold 30 000 of them.
/// The transitions are kept to [`KEPT_TRANSITIONS`].
pub const KEPT_CYCLES: usize = 500;

/// Supervisor transitions the report keeps, the latest.
pub const KEPT_TRANSITIONS: usize = 4096;

/// Motion ids the loop remembers as done or aborted (it only ever asks
/// about the last few).
const KEPT_MOTION_IDS: usize = 64;

/// Adds motion `id` to `ids`, forgetting the oldest beyond [`KEPT_MOTION_IDS`].
fn remember(ids: &mut Vec<u64>, id: u64) {
    if ids.len() >= KEPT_MOTION_IDS {
        ids.remove(0);
    }
    ids.push(id);
}

/// The kind of a hold's cold replan `attempt` (1 or 2) in the planner
/// statistics: the second one's time holds the first's.
fn attempt_kind(attempt: u32) -> PlanKind {
    if attempt > 1 {
        PlanKind::Retried
    } else {
        PlanKind::Cold
    }
}

/// The longest controlled stop: `max_j velocity_max_j / deceleration_j`, s.
pub fn stop_time(limits: &[JointLimits; NJ], deceleration: &[f64; NJ]) -> Duration {
    let s = limits
        .iter()
        .zip(deceleration)
        .map(|(l, a)| l.velocity_max / a)
        .fold(0.0, f64::max);
    Duration::try_from_secs_f64(s).unwrap_or(Duration::from_secs(60))
}

/// One cycle as the loop saw it.
#[derive(Debug, Clone)]
pub struct CycleRecord {
    /// Cycle.
    pub cycle: u32,
    /// The plan the planner returned (None: it failed), or the cold plan a
    /// hold for want of a plan recovered with (then see `rejected`).
    pub plan: Option<CyclePlan>,
    /// The plan executed instead (the last valid one), if `plan` was not usable.
    pub fallback: Option<u32>,
    /// The plan the cycle's planning returned, when it was not valid (or
    /// its moves could not be built) and the cold replan of the hold that
    /// followed took its place in `plan`.
    pub rejected: Option<CyclePlan>,
    /// Why the planner failed, if it did, and how long that planning took
    /// (`elapsed_us`: a cold retry's includes the failed warm attempt's).
    /// A cycle recovered after it (a hold, a cold replan) keeps it beside
    /// its new `plan`.
    pub failure: Option<PlanFailure>,
    /// Why a warm start was retried cold, if it was.
    pub retry: Option<String>,
    /// Motion id streamed.
    pub motion: Option<u64>,
    /// The ground that motion ran over (None: no motion): its plan's own
    /// for the cycle's plan, the runtime's terrain as it was then for a
    /// fallback, whose plan was made on the ground before the last dig.
    /// The feed-forward torque was evaluated and the transfer moves checked
    /// on it, so the dig is to be judged against it too
    /// ([`crate::evaluate::cycle_tracking`]).
    pub ground: Option<DefaultTerrain>,
    /// What the streaming thread measured during the dig.
    pub dig: Option<DigRecord>,
    /// Area the runtime's terrain copy lost, m^2.
    pub area_dug: f64,
    /// The cycle's supervisor events (transitions, noted and refused
    /// triggers, aborted motions) and what the loop did about them: those
    /// that name this cycle (its plan rejected, its planner failed) or came
    /// while its motion ran, up to the end of its dump and return (which
    /// overlaps the planning of the next cycle); those that came while no
    /// motion ran belong to the latest cycle (see [`Event::cycle`]).
    pub events: Vec<String>,
}

/// What the cycle records the report no longer keeps came to.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EarlierCycles {
    /// Records dropped (the oldest first).
    pub count: u64,
    /// Of those, cycles with a dig.
    pub dug: u64,
    /// Area the terrain copy lost in them, m^2.
    pub area_dug: f64,
    /// Supervisor transitions dropped.
    pub transitions: u64,
}

/// The loop's result.
#[derive(Debug, Clone)]
pub struct LoopReport {
    /// Per cycle, the latest [`LoopSettings::kept_cycles`].
    pub cycles: Vec<CycleRecord>,
    /// The cycles before those.
    pub earlier: EarlierCycles,
    /// Supervisor transitions, the latest [`KEPT_TRANSITIONS`].
    pub transitions: Vec<Transition>,
    /// Why the loop ended early (None: all cycles done).
    pub stopped: Option<String>,
    /// The runtime's terrain at the end.
    pub terrain: DefaultTerrain,
}

/// How the loop sleeps: returns false when a termination signal arrived.
pub type Waiter<'a> = &'a dyn Fn(Duration) -> bool;

#[derive(Clone, Copy)]
enum Stop {
    Supervisor(State),
    /// The supervisor stopped during the dig of this cycle.
    InGround(State, u32),
    /// No operator resume or reset came within the wait.
    Unresumed(State),
    Signal,
    Timeout(&'static str),
    /// The streaming thread has ended (an error or a panic of its own):
    /// nothing can move the machine or report on it any more.
    StreamingEnded,
}

/// The loop (see the module doc).
pub struct CycleLoop<'a, 'q> {
    end: &'a mut CycleEnd<'q>,
    shared: &'a Shared,
    settings: LoopSettings,
    wait: Waiter<'a>,
    publish: &'a mut dyn FnMut(&CyclePlan),
    progress: &'a mut dyn FnMut(&str),
    report: LoopReport,
    next_motion: u64,
    digs: Vec<DigRecord>,
    done: Vec<u64>,
    aborted: Vec<u64>,
    /// Kinematics workspace of `settings.model`.
    data: Data,
}

impl core::fmt::Debug for CycleLoop<'_, '_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("CycleLoop")
            .field("cycles", &self.report.cycles.len())
            .finish_non_exhaustive()
    }
}

impl<'a, 'q> CycleLoop<'a, 'q> {
    /// A loop on the cycle thread's ends of the hand-over.
    pub fn new(
        end: &'a mut CycleEnd<'q>,
        shared: &'a Shared,
        settings: LoopSettings,
        terrain: DefaultTerrain,
        wait: Waiter<'a>,
        publish: &'a mut dyn FnMut(&CyclePlan),
        progress: &'a mut dyn FnMut(&str),
    ) -> Self {
        let data = Data::new(&settings.model);
        Self {
            end,
            shared,
            settings,
            data,
            wait,
            publish,
            progress,
            report: LoopReport {
                cycles: Vec::new(),
                earlier: EarlierCycles::default(),
                transitions: Vec::new(),
                stopped: None,
                terrain,
            },
            next_motion: 1,
            digs: Vec::new(),
            done: Vec::new(),
            aborted: Vec::new(),
        }
    }

    /// Cycle `k`'s record: the latest (the loop pushes one per cycle, and
    /// keeps at least two).
    fn current(&mut self, k: u32) -> &mut CycleRecord {
        let c = self
            .report
            .cycles
            .last_mut()
            .expect("the loop pushes cycle k's record before it is used");
        debug_assert_eq!(c.cycle, k);
        c
    }

    /// Keeps `text` in the events of cycle `cycle` ([`Event::cycle`]): the
    /// loop plans cycle k + 1 while motion k dumps and returns, so what
    /// that motion meets belongs to k, not to the latest record. `None`
    /// (no motion ran), or a cycle without a record (none are expected):
    /// the latest record, so that nothing is dropped.
    fn note(&mut self, cycle: Option<u32>, text: String) {
        let records = &mut self.report.cycles;
        let at = cycle
            .and_then(|k| records.iter().rposition(|c| c.cycle == k))
            .or(records.len().checked_sub(1));
        if let Some(c) = at.and_then(|i| records.get_mut(i)) {
            c.events.push(text);
        }
    }

    /// Takes every pending event: logs it and keeps what the loop needs.
    fn pump(&mut self) {
        while let Some(e) = self.end.events.dequeue() {
            let cycle = e.cycle();
            match e {
                Event::Transition { transition: t, .. } => {
                    if t.to.stopping() {
                        log::warn!(target: "runtime::supervisor", "{t}");
                    } else {
                        log::info!(target: "runtime::supervisor", "{t}");
                    }
                    if self.report.transitions.len() >= KEPT_TRANSITIONS {
                        self.report.transitions.remove(0);
                        self.report.earlier.transitions += 1;
                    }
                    self.report.transitions.push(t);
                    self.note(cycle, format!("{:.2} s {t}", t.time_s));
                }
                Event::Noted {
                    time_s,
                    trigger,
                    refused,
                    state,
                    ..
                } => {
                    let verb = if refused { "refused" } else { "noted" };
                    // In a stop a fallback does not run next: say what does.
                    let what = trigger.noted_in(state);
                    log::warn!(target: "runtime::supervisor", "{verb}: {what}");
                    self.note(cycle, format!("{time_s:.2} s {verb}: {what}"));
                }
                Event::SegmentStarted {
                    cycle,
                    kind,
                    time_s,
                    ..
                } => {
                    log::debug!(target: "runtime::cycle", "cycle {cycle}: {} at {time_s:.2} s", kind.name());
                    (self.progress)(&format!("cycle {cycle}: {}", kind.name()));
                }
                Event::DigDone(d) => {
                    log::info!(
                        target: "runtime::cycle",
                        "cycle {}: dig done at {:.2} s, tip error RMS {:.1} mm (feedback), {} deadline misses",
                        d.cycle,
                        d.end_s,
                        d.tracking_rms() * 1e3,
                        d.deadline_misses
                    );
                    self.digs.push(d);
                }
                Event::MotionDone { motion, .. } => remember(&mut self.done, motion),
                Event::MotionAborted {
                    motion,
                    cycle,
                    time_s,
                } => {
                    log::warn!(target: "runtime::cycle", "cycle {cycle}: motion {motion} aborted at {time_s:.2} s");
                    self.note(Some(cycle), format!("{time_s:.2} s motion aborted"));
                    remember(&mut self.aborted, motion);
                }
            }
        }
    }

    fn state(&self) -> State {
        match self
            .shared
            .state
            .load(core::sync::atomic::Ordering::Acquire)
        {
            0 => State::Init,
            1 => State::Ready,
            2 => State::Active,
            3 => State::Hold,
            4 => State::Fault,
            _ => State::EStop,
        }
    }

    /// Waits until `pred` holds (checked after each pump), up to `timeout`.
    fn wait_for(
        &mut self,
        timeout: Duration,
        what: &'static str,
        mut pred: impl FnMut(&Self) -> bool,
    ) -> Result<(), Stop> {
        let until = Instant::now() + timeout;
        loop {
            self.pump();
            if pred(self) {
                return Ok(());
            }
            let s = self.state();
            if s.stopping() {
                // The streaming thread queues a stop's events (a cut-short
                // dig) before it stores the state: take them before judging,
                // or a stop in a dig passes for one outside it.
                self.pump();
                if pred(self) {
                    return Ok(());
                }
                return Err(Stop::Supervisor(s));
            }
            if self.streaming_ended() {
                return Err(Stop::StreamingEnded);
            }
            if Instant::now() > until {
                return Err(Stop::Timeout(what));
            }
            if !(self.wait)(Duration::from_millis(2)) {
                return Err(Stop::Signal);
            }
        }
    }

    /// Waits until motion `id` (its dump and return included) has finished.
    /// A motion the supervisor aborted is `Err(Supervisor(the stop))`, even
    /// when the operator has resumed already: it will never finish, and the
    /// bucket still has to be taken to the dump pose.
    fn wait_for_motion(&mut self, id: u64) -> Result<(), Stop> {
        self.wait_for(Duration::from_secs(600), "the last motion", |s| {
            s.done.contains(&id) || s.aborted.contains(&id)
        })?;
        if self.done.contains(&id) {
            Ok(())
        } else {
            Err(Stop::Supervisor(self.last_stop(State::Hold)))
        }
    }

    /// Before a hold for want of a plan (`what`) in cycle `k`: holding
    /// stops the machine where it is, so the running motion (the last
    /// cycle's dump and return) runs to its end first. When the operator
    /// resumes that motion from a stop, the machine is at the dump pose
    /// and `last_motion` is behind it.
    fn finish_running(
        &mut self,
        k: u32,
        what: &str,
        last_motion: &mut Option<u64>,
        pose: &mut [f64; NJ],
    ) -> Result<(), Stop> {
        let Some(id) = *last_motion else {
            return Ok(());
        };
        (self.progress)(&format!("cycle {k}: {what}, finishing the running motion"));
        if let Err(e) = self.wait_for_motion(id) {
            self.await_operator(e, k, Some(k))?;
            *last_motion = None;
            *pose = self.settings.cycle.dump_pose;
        }
        Ok(())
    }

    /// How the loop ends in a hold it asked for: once the supervisor has
    /// stopped (it may be a fault or an e-stop that came first, which the
    /// report then names).
    fn held(&mut self) -> Stop {
        match self.wait_for(Duration::from_secs(1), "the hold", |s| s.state().stopping()) {
            Ok(()) => Stop::Supervisor(self.last_stop(self.state())),
            Err(e) => e,
        }
    }

    fn control(&mut self, t: Trigger) {
        // The queue holds 15; the streaming thread drains it every period.
        let mut t = t;
        for _ in 0..1000 {
            match self.end.control.enqueue(t) {
                Ok(()) => return,
                Err(back) => {
                    t = back;
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        }
        log::error!(target: "runtime::cycle", "control queue full, dropped {t}");
    }

    /// Whether the streaming thread has ended ([`Shared::streaming_ended`]).
    fn streaming_ended(&self) -> bool {
        self.shared
            .streaming_ended
            .load(core::sync::atomic::Ordering::Acquire)
    }

    /// Ends the loop: a controlled stop if the machine is still moving.
    fn finish(&mut self, why: Stop) {
        match why {
            Stop::Supervisor(_) | Stop::InGround(..) | Stop::Unresumed(_) => {}
            Stop::StreamingEnded => log::error!(
                target: "runtime::cycle",
                "the streaming thread has ended: no setpoints, the valve controllers stop on their timeout"
            ),
            Stop::Signal => {
                log::warn!(target: "runtime::cycle", "termination signal: controlled stop");
                self.control(Trigger::OperatorStop);
            }
            Stop::Timeout(what) => {
                log::error!(target: "runtime::cycle", "timed out waiting for {what}: controlled stop");
                self.control(Trigger::OperatorStop);
            }
        }
        // Let the controlled stop run out: the setpoint pose stops changing.
        // A slow deceleration takes longer than 5 s (0.785 rad/s at 0.05
        // rad/s^2: 15.7 s), and leaving early would end the session with
        // the last setpoint still moving.
        let until = Instant::now()
            + self.settings.stop_time.max(Duration::from_secs(4))
            + Duration::from_secs(1);
        let mut last = self.shared.pose();
        let mut still = 0;
        while Instant::now() < until && still < 10 && !self.streaming_ended() {
            std::thread::sleep(Duration::from_millis(20));
            self.pump();
            let now = self.shared.pose();
            still = if now == last { still + 1 } else { 0 };
            last = now;
        }
        self.pump();
        let text = match why {
            // The operator reads this line first: it names the trigger
            // that stopped the machine (the transitions are pumped by now).
            Stop::Supervisor(s) => self.stop_text(s),
            Stop::InGround(s, k) => format!(
                "{}; stopped in the dig of cycle {k} with the bucket in the ground, which the loop does not resume from",
                self.stop_text(s)
            ),
            Stop::Unresumed(s) => format!(
                "{}; no operator resume or reset within {} s",
                self.stop_text(s),
                self.settings.cycle.operator_wait
            ),
            Stop::Signal => "termination signal (operator stop)".into(),
            Stop::Timeout(what) => format!("timed out waiting for {what}"),
            Stop::StreamingEnded => "the streaming thread ended".into(),
        };
        self.report.stopped = Some(text);
    }

    /// `"supervisor hold: <the trigger of the last transition into hold>"`.
    fn stop_text(&self, s: State) -> String {
        match self.report.transitions.iter().rev().find(|t| t.to == s) {
            Some(t) => format!("supervisor {}: {}", s.name(), t.reason),
            None => format!("supervisor {}", s.name()),
        }
    }

    /// The stopping state the supervisor last went to (`now` if none).
    fn last_stop(&self, now: State) -> State {
        self.report
            .transitions
            .iter()
            .rev()
            .map(|t| t.to)
            .find(|s| s.stopping())
            .unwrap_or(now)
    }

    /// Hands `m` to the streaming thread (waiting while its queue is full).
    fn hand_over(&mut self, m: crate::stream::motion::Motion) -> Result<(), Stop> {
        let mut slot = Some(m);
        while let Some(m) = slot.take() {
            if let Err(back) = self.end.motions.enqueue(m) {
                slot = Some(back);
                if self.streaming_ended() {
                    return Err(Stop::StreamingEnded);
                }
                if !(self.wait)(Duration::from_millis(5)) {
                    return Err(Stop::Signal);
                }
            }
        }
        Ok(())
    }

    /// After a supervisor stop outside a dig (see the module doc): waits
    /// for the operator's resume or reset (unless it came already), then
    /// moves from the stop to the dump pose and dwells there. `Ok`: the
    /// machine is Ready at the dump pose. A stop during that move waits
    /// for the operator again.
    ///
    /// `next`: the cycle that runs from the dump pose then (None: the run
    /// is over, the move only empties the last bucket).
    fn await_operator(&mut self, why: Stop, k: u32, next: Option<u32>) -> Result<(), Stop> {
        let mut why = why;
        loop {
            let Stop::Supervisor(held) = why else {
                return Err(why);
            };
            self.wait_for_operator(held, k)?;
            let from = self.shared.pose().unwrap_or(self.settings.cycle.dump_pose);
            let m = match self.ending_at_dump(k, &from, &[], self.report.terrain) {
                Ok(m) => m,
                Err(e) => {
                    self.reject_motion(k, "move to the dump pose", &e, false);
                    return Err(Stop::Supervisor(State::Hold));
                }
            };
            let then = match next {
                Some(k) => format!(", then cycle {k} again"),
                None => String::new(),
            };
            let text = format!(
                "resumed after {}: to the dump pose in {:.1} s{then}",
                held.name(),
                m.duration()
            );
            match self.run_recovery(k, m, text) {
                Ok(()) => return Ok(()),
                Err(e) => why = e,
            }
        }
    }

    /// Waits up to `cycle.operator_wait` for the supervisor to be Ready
    /// again after `held` (at once if it is); `Err(Supervisor(held))`
    /// without waiting when the wait is 0.
    fn wait_for_operator(&mut self, held: State, k: u32) -> Result<(), Stop> {
        let wait = self.settings.cycle.operator_wait;
        if wait <= 0.0 {
            return Err(Stop::Supervisor(held));
        }
        if self.state().stopping() {
            let text = self.stop_text(held);
            log::warn!(
                target: "runtime::cycle",
                "cycle {k}: {text}; waiting up to {wait} s for the operator (excavator command resume | reset)"
            );
            (self.progress)(&format!(
                "cycle {k}: {}, waiting for the operator",
                held.name()
            ));
        }
        match self.wait_ready(Duration::from_secs_f64(wait))? {
            true => Ok(()),
            false => Err(Stop::Unresumed(held)),
        }
    }

    /// Waits up to `timeout` for the supervisor to be Ready with a known
    /// pose, through a stop (where [`Self::wait_for`] gives up); `Ok(false)`
    /// when the time ran out.
    fn wait_ready(&mut self, timeout: Duration) -> Result<bool, Stop> {
        let until = Instant::now() + timeout;
        loop {
            self.pump();
            if self.state() == State::Ready && self.shared.pose().is_some() {
                return Ok(true);
            }
            if self.streaming_ended() {
                return Err(Stop::StreamingEnded);
            }
            if Instant::now() > until {
                return Ok(false);
            }
            if !(self.wait)(Duration::from_millis(5)) {
                return Err(Stop::Signal);
            }
        }
    }

    /// After a stop `dug_s` s into the dig of cycle `k` (plan `plan`):
    /// waits for the operator, then takes the bucket out the way it went
    /// in (back onto the cut where the stop began, the dig backwards to its
    /// entry: through ground the bucket has just emptied), to the dump
    /// pose, and dwells. A stop on that way out ends the loop: where it
    /// stands then, no known path leads out.
    fn retreat(&mut self, k: u32, plan: &CyclePlan, dug_s: f64, held: State) -> Result<(), Stop> {
        match self.wait_for_operator(held, k) {
            Err(Stop::Supervisor(s)) => return Err(Stop::InGround(s, k)),
            Err(e) => return Err(e),
            Ok(()) => {}
        }
        let from = self.shared.pose().unwrap_or(plan.keypoints[0]);
        let m = match self.retreat_motion(k, &from, plan, dug_s) {
            Ok(m) => m,
            Err(e) => {
                self.reject_motion(k, "retreat", &e, false);
                return Err(Stop::InGround(State::Hold, k));
            }
        };
        let text = format!(
            "resumed after {} in the dig: back along the cut {dug_s:.1} s to the entry, to the dump pose, {:.1} s",
            held.name(),
            m.duration()
        );
        self.run_recovery(k, m, text).map_err(|e| match e {
            Stop::Supervisor(s) => Stop::InGround(s, k),
            e => e,
        })
    }

    /// Streams a recovery motion to its end; `text` says what it does
    /// (logged and kept in the cycle's events).
    fn run_recovery(
        &mut self,
        k: u32,
        m: crate::stream::motion::Motion,
        text: String,
    ) -> Result<(), Stop> {
        log::info!(target: "runtime::cycle", "cycle {k}: {text}");
        self.note(Some(k), text);
        let id = m.id;
        self.hand_over(m)?;
        self.wait_for_motion(id)
    }

    /// The way out of a dig stopped `dug_s` s in (see [`Self::retreat`]).
    fn retreat_motion(
        &mut self,
        k: u32,
        from: &[f64; NJ],
        plan: &CyclePlan,
        dug_s: f64,
    ) -> Result<crate::stream::motion::Motion, String> {
        let c = &self.settings.cycle;
        let back = Segment::backwards(
            SegmentKind::Retreat,
            plan.trajectory().map_err(|e| e.to_string())?,
            dug_s,
        );
        // The stop ramp ran on past the cut's last pose: back onto it first.
        let onto = joint_move(
            from,
            &back.first(),
            &self.settings.limits,
            &self.settings.linkage,
            c.transfer_speed_fraction,
        )
        .map_err(|e| e.to_string())?;
        let lead = [Segment::forward(SegmentKind::Retreat, onto), back];
        self.ending_at_dump(k, from, &lead, self.report.terrain)
    }

    /// A motion that could not be built: the supervisor holds, unless the
    /// last valid plan runs instead (`fallback`).
    fn reject_motion(&mut self, k: u32, what: &str, e: &str, fallback: bool) {
        log::error!(target: "runtime::cycle", "cycle {k}: {what}: {e}");
        self.note(Some(k), format!("{what} rejected: {e}"));
        self.control(Trigger::PlanRejected {
            cycle: k,
            family: "motion",
            fallback,
        });
    }

    /// Motion `k`: `lead` (from `from` if it is empty), then to the dump
    /// pose within the transfer limits and the dwell there.
    fn ending_at_dump(
        &mut self,
        k: u32,
        from: &[f64; NJ],
        lead: &[Segment],
        terrain: DefaultTerrain,
    ) -> Result<crate::stream::motion::Motion, String> {
        let e = |e: crate::stream::motion::MotionError| e.to_string();
        let start = lead.last().map_or(*from, Segment::last);
        let dump_pose = self.settings.cycle.dump_pose;
        let to_dump = self.transfer(
            k,
            &start,
            &dump_pose,
            &terrain,
            PitEnd::From,
            "the move to the dump pose",
        )?;
        let c = &self.settings.cycle;
        let dwell = dwell(&c.dump_pose, c.dump_dwell).map_err(e)?;
        let tail = to_dump
            .into_iter()
            .map(|leg| Segment::forward(SegmentKind::ToDump, leg))
            .chain([Segment::forward(SegmentKind::Dwell, dwell)]);
        let id = self.next_motion;
        self.next_motion += 1;
        motion(id, k, terrain, lead.iter().cloned().chain(tail)).map_err(e)
    }

    /// The transfer moves `from -> to` of cycle `k` (called `what` in an
    /// error and in the event of a lift) within the cycle's speed fraction,
    /// clear of `ground`: one, or two lifted over the `pit` end
    /// ([`plan_transfer`]).
    fn transfer(
        &mut self,
        k: u32,
        from: &[f64; NJ],
        to: &[f64; NJ],
        ground: &DefaultTerrain,
        pit: PitEnd,
        what: &str,
    ) -> Result<Vec<Trajectory>, String> {
        let limits = TransferLimits {
            model: &self.settings.model,
            limits: &self.settings.limits,
            linkage: &self.settings.linkage,
            speed_fraction: self.settings.cycle.transfer_speed_fraction,
        };
        let t = plan_transfer(&limits, &mut self.data, ground, from, to, pit, what)?;
        if let Some(lift) = t.lift {
            let text = format!(
                "{what} would cut the ground as one straight move: lifted, as two through the pose it {} with the boom raised by {lift} rad",
                pit.pose()
            );
            log::info!(target: "runtime::cycle", "cycle {k}: {text}");
            self.note(Some(k), text);
        }
        Ok(t.legs)
    }

    /// Runs `settings.cycles` cycles with `planner`.
    pub fn run(mut self, planner: &mut dyn CyclePlanner) -> LoopReport {
        let mut planner = PanicGuard::new(planner);
        (self.progress)("waiting for the valve controllers");
        let t = self.settings.ready_timeout;
        if let Err(e) = self.wait_for(t, "the supervisor to become ready", |s| {
            s.state() == State::Ready && s.shared.pose().is_some()
        }) {
            self.finish(e);
            return self.report;
        }
        let mut pose = self.shared.pose().unwrap_or([0.0; NJ]);
        let mut last_valid: Option<CyclePlan> = None;
        let mut last_motion = None;
        for k in 0..self.settings.cycles {
            if self.report.cycles.len() >= self.settings.kept_cycles.max(2) {
                let old = self.report.cycles.remove(0);
                let e = &mut self.report.earlier;
                e.count += 1;
                e.dug += u64::from(old.dig.is_some());
                e.area_dug += old.area_dug;
            }
            self.report.cycles.push(CycleRecord {
                cycle: k,
                plan: None,
                fallback: None,
                rejected: None,
                failure: None,
                retry: None,
                motion: None,
                ground: None,
                dig: None,
                area_dug: 0.0,
                events: Vec::new(),
            });
            let warm = last_valid.is_some();
            (self.progress)(&format!(
                "cycle {k}: planning ({})",
                if warm { "warm" } else { "cold" }
            ));
            let terrain = self.report.terrain;
            let mut result = planner.plan(k, &terrain, last_valid.as_ref());
            // A warm start that ends infeasible (the shifted plan can sit in a
            // bad basin) gets one cold retry from the search on the same ground.
            // Not after a panic: the planner is not called again.
            let warm_failed = match &result {
                _ if planner.panicked() => None,
                Ok(p) if p.warm && !p.valid() => {
                    Some(format!("warm start {} (feasible {})", p.status, p.feasible))
                }
                Err(f) if warm => Some(format!("warm start failed: {}", f.message)),
                _ => None,
            };
            if let Some(why) = &warm_failed {
                log::warn!(target: "runtime::planner", "cycle {k}: {why}; planning cold");
                (self.progress)(&format!("cycle {k}: planning (cold retry)"));
                // The cycle's planning time is both attempts', however the
                // warm one ended: a warm start that fails outright can take
                // its whole budget too.
                let spent = match &result {
                    Ok(p) => p.plan_time_us,
                    Err(f) => f.elapsed_us,
                };
                result = match planner.plan(k, &terrain, None) {
                    Ok(p) => Ok(CyclePlan {
                        plan_time_us: p.plan_time_us.saturating_add(spent),
                        ..p
                    }),
                    Err(f) => Err(PlanFailure {
                        elapsed_us: f.elapsed_us.saturating_add(spent),
                        ..f
                    }),
                };
                self.current(k).retry = warm_failed.clone();
            }
            self.pump();
            // After a cycle that ran the last valid plan again, the ground has
            // moved on from it twice: a second miss holds (see the module doc).
            let stale = k > 0
                && self
                    .report
                    .cycles
                    .iter()
                    .rev()
                    .nth(1)
                    .is_some_and(|c| c.fallback.is_some());
            let fallback = last_valid.is_some() && !stale;
            // What a plan of this cycle's own falls back on if its moves
            // cannot be built (`last_valid` moves on to it first).
            let mut prior_valid = last_valid.clone().filter(|_| fallback);
            if !fallback && !matches!(&result, Ok(p) if p.valid()) {
                if let Err(e) = self.finish_running(k, "no plan", &mut last_motion, &mut pose) {
                    self.finish(e);
                    return self.report;
                }
            }
            let chosen = match result {
                Ok(p) => {
                    let kind = if warm_failed.is_some() {
                        PlanKind::Retried
                    } else if p.warm_replan() {
                        PlanKind::Warm
                    } else {
                        PlanKind::Cold
                    };
                    self.shared.planner.record(kind, p.plan_time_us);
                    log::info!(
                        target: "runtime::planner",
                        "cycle {k}: {} plan {} feasible={} J={:.4e} {} iterations {:.1} ms",
                        if p.warm { "warm" } else { "cold" },
                        p.status,
                        p.feasible,
                        p.torque_cost,
                        p.iterations,
                        p.plan_time_us as f64 * 1e-3
                    );
                    (self.publish)(&p);
                    let valid = p.valid();
                    if !valid {
                        let family = p.violated.unwrap_or(p.status.name());
                        self.control(Trigger::PlanRejected {
                            cycle: k,
                            family,
                            fallback,
                        });
                    }
                    self.current(k).plan = Some(p.clone());
                    if valid {
                        last_valid = Some(p.clone());
                        Some(p)
                    } else {
                        None
                    }
                }
                Err(f) => {
                    log::warn!(
                        target: "runtime::planner",
                        "cycle {k}: {} ({:.1} ms)",
                        f.message,
                        f.elapsed_us as f64 * 1e-3
                    );
                    self.current(k).failure = Some(f.clone());
                    self.control(Trigger::PlannerFailure {
                        cycle: k,
                        reason: f.reason,
                        fallback,
                    });
                    None
                }
            };
            // The loop's cold replans in a hold run once a cycle: when the
            // moves of the plan they give cannot be built either, the loop ends.
            let mut recovered = false;
            let mut plan = match chosen {
                Some(p) => p,
                None => match last_valid.as_ref().filter(|_| fallback) {
                    Some(p) => {
                        self.current(k).fallback = Some(p.cycle);
                        p.clone()
                    }
                    None => match self.recover(&mut planner, k, &terrain) {
                        // The supervisor held (no fallback); a cold plan resumed it.
                        Ok(Some(p)) => {
                            recovered = true;
                            pose = self.shared.pose().unwrap_or(pose);
                            last_valid = Some(p.clone());
                            p
                        }
                        Ok(None) => {
                            let e = self.held();
                            self.finish(e);
                            return self.report;
                        }
                        Err(e) => {
                            self.finish(e);
                            return self.report;
                        }
                    },
                },
            };
            // Streams cycle k's motion until its dig has ended; after a stop
            // the operator resumed, from the dump pose again.
            loop {
                // The last motion was stopped while this cycle was planned
                // (and perhaps resumed already): first to the dump pose.
                if last_motion.is_some_and(|id| self.aborted.contains(&id)) {
                    let held = self.last_stop(State::Hold);
                    match self.await_operator(Stop::Supervisor(held), k, Some(k)) {
                        Ok(()) => pose = self.settings.cycle.dump_pose,
                        Err(e) => {
                            self.finish(e);
                            return self.report;
                        }
                    }
                }
                // The ground the motion runs over: a plan's own is the
                // runtime's terrain it was just planned on; a fallback was
                // planned on the ground before the last dig, which still
                // holds the soil that dig removed. Its transfer moves are
                // checked against, and its feed-forward torque (soil force
                // included) evaluated on, the ground as it is now.
                let ground = if self.current(k).fallback.is_some() {
                    self.report.terrain
                } else {
                    plan.terrain
                };
                let m = match self.build_motion(k, &pose, &plan, &ground) {
                    Ok(m) => m,
                    Err(e) => {
                        // A valid plan of this cycle's own whose moves would
                        // cut the ground falls back as a plan that is not
                        // valid does; the fallback's moves are checked in turn.
                        let own = self.current(k).fallback.is_none();
                        if let Some(p) = prior_valid.take().filter(|_| own) {
                            self.reject_motion(k, "motion", &e, true);
                            self.current(k).fallback = Some(p.cycle);
                            last_valid = Some(p.clone());
                            plan = p;
                            continue;
                        }
                        // No plan to fall back on: hold as without a valid
                        // plan, once the running motion has dumped and returned.
                        if let Err(stop) =
                            self.finish_running(k, "no motion", &mut last_motion, &mut pose)
                        {
                            self.finish(stop);
                            return self.report;
                        }
                        self.reject_motion(k, "motion", &e, false);
                        let cold = if recovered {
                            Ok(None)
                        } else {
                            recovered = true;
                            self.recover(&mut planner, k, &terrain)
                        };
                        match cold {
                            Ok(Some(p)) => {
                                // The cold plan is this cycle's own.
                                self.current(k).fallback = None;
                                pose = self.shared.pose().unwrap_or(pose);
                                last_valid = Some(p.clone());
                                plan = p;
                                continue;
                            }
                            Ok(None) => {
                                let stop = self.held();
                                self.finish(stop);
                            }
                            Err(stop) => self.finish(stop),
                        }
                        return self.report;
                    }
                };
                let id = m.id;
                log::debug!(target: "runtime::cycle", "cycle {k}: motion {id}, {:.1} s", m.duration());
                if let Err(e) = self.hand_over(m) {
                    self.finish(e);
                    return self.report;
                }
                self.current(k).motion = Some(id);
                self.current(k).ground = Some(ground);
                last_motion = Some(id);
                // A motion aborted before its dig has none: its stop is the
                // answer, also when the operator resumed before the loop
                // saw the stopping state.
                let r = self
                    .wait_for(Duration::from_secs(600), "the dig to end", |s| {
                        s.digs.iter().any(|d| d.motion == id) || s.aborted.contains(&id)
                    })
                    .and_then(|()| match self.digs.iter().any(|d| d.motion == id) {
                        true => Ok(()),
                        false => Err(Stop::Supervisor(self.last_stop(State::Hold))),
                    });
                let pos = self.digs.iter().position(|d| d.motion == id);
                let dig = pos.map(|i| self.digs.remove(i));
                if let Some(d) = &dig {
                    self.current(k).area_dug = self.lower_terrain(d);
                }
                let cut_short = dig.filter(|d| !d.complete).map(|d| d.end_s - d.start_s);
                self.current(k).dig = dig;
                if let Some(dug_s) = cut_short {
                    let held = self.last_stop(self.state());
                    match self.retreat(k, &plan, dug_s, held) {
                        Ok(()) => {
                            // Cycle k ends with what it dug; k + 1 starts at the dump pose.
                            last_motion = None;
                            break;
                        }
                        Err(e) => {
                            self.finish(e);
                            return self.report;
                        }
                    }
                }
                match r {
                    Ok(()) => break,
                    Err(e) => match self.await_operator(e, k, Some(k)) {
                        Ok(()) => {
                            // Recovered: the aborted motion is behind us.
                            last_motion = None;
                            pose = self.settings.cycle.dump_pose;
                        }
                        Err(e) => {
                            self.finish(e);
                            return self.report;
                        }
                    },
                }
            }
            pose = self.settings.cycle.dump_pose;
        }
        if let Some(id) = last_motion {
            (self.progress)("dumping the last bucket");
            if let Err(e) = self.wait_for_motion(id) {
                // Resuming empties the bucket at the dump pose, and that is all
                // that was left to do.
                let k = self.report.cycles.last().map_or(0, |c| c.cycle);
                if let Err(e) = self.await_operator(e, k, None) {
                    self.finish(e);
                    return self.report;
                }
            }
        }
        self.pump();
        self.report
    }

    /// After a hold for want of a plan: waits for the controlled stop, plans
    /// cold (twice at most) and, with a valid plan, resumes (Hold -> Ready).
    /// A hold that another trigger caused first (the operator's stop) is
    /// not lifted: it waits for the operator as any stop does, and the run
    /// ends with it when the operator wait is 0.
    ///
    /// The two attempts are one planning, as a warm start and its cold
    /// retry are: a failed attempt's time (an error's `elapsed_us`, a plan
    /// that is not valid) counts in the next one's `plan_time_us`, and only
    /// the outcome is published and counted in the planner statistics: the
    /// valid plan, else the second attempt's plan if it returned one (an
    /// error publishes nothing, as a failed cold retry does not). The
    /// planning before the hold is a plan of its own (published and counted
    /// when it returned one): the hold came between, and the cycle's record
    /// keeps its failure, and a valid cold plan takes the record's `plan`
    /// (what was there moves to `rejected`), resumed or not.
    ///
    /// `Ok(None)`: no valid plan, or the supervisor did not hold or did
    /// not resume; `Err`: a termination signal or the streaming thread's
    /// end came first.
    fn recover(
        &mut self,
        planner: &mut dyn CyclePlanner,
        k: u32,
        terrain: &DefaultTerrain,
    ) -> Result<Option<CyclePlan>, Stop> {
        let until = Instant::now() + Duration::from_secs(2);
        while self.state() != State::Hold && Instant::now() < until {
            self.pump();
            if self.streaming_ended() {
                return Err(Stop::StreamingEnded);
            }
            if !(self.wait)(Duration::from_millis(5)) {
                return Err(Stop::Signal);
            }
        }
        if self.state() != State::Hold {
            return Ok(None);
        }
        // Only a hold the loop asked for is the loop's to lift: one that came
        // first (the operator's stop while the plan was made) is the
        // operator's, as any stop is. Once the operator resumed, the loop
        // still needs its plan, and holds again without one.
        self.pump();
        let own = self
            .report
            .transitions
            .iter()
            .rev()
            .find(|t| t.to == State::Hold)
            .is_some_and(|t| {
                matches!(
                    t.reason,
                    Trigger::PlannerFailure { .. } | Trigger::PlanRejected { .. }
                )
            });
        if !own {
            self.wait_for_operator(State::Hold, k)?;
        }
        // Time the attempts so far took, us.
        let mut spent: u64 = 0;
        // The last attempt's plan, if it returned one that is not valid.
        let mut rejected: Option<CyclePlan> = None;
        for attempt in 1..=2 {
            (self.progress)(&format!("cycle {k}: holding, cold replan {attempt}"));
            let p = match planner.plan(k, terrain, None) {
                Ok(p) => CyclePlan {
                    plan_time_us: p.plan_time_us.saturating_add(spent),
                    ..p
                },
                Err(f) => {
                    spent = spent.saturating_add(f.elapsed_us);
                    rejected = None;
                    let text = format!(
                        "cold replan {attempt} failed: {} ({:.1} ms, {:.1} ms in all)",
                        f.message,
                        f.elapsed_us as f64 * 1e-3,
                        spent as f64 * 1e-3
                    );
                    log::warn!(target: "runtime::planner", "cycle {k}: {text}");
                    self.note(Some(k), text);
                    continue;
                }
            };
            spent = p.plan_time_us;
            if !p.valid() {
                let text = format!(
                    "cold replan {attempt} not valid: {} (feasible {}, {:.1} ms in all)",
                    p.status,
                    p.feasible,
                    spent as f64 * 1e-3
                );
                log::warn!(target: "runtime::planner", "cycle {k}: {text}");
                self.note(Some(k), text);
                rejected = Some(p);
                continue;
            }
            self.shared
                .planner
                .record(attempt_kind(attempt), p.plan_time_us);
            (self.publish)(&p);
            let record = self.current(k);
            record.rejected = record.plan.replace(p.clone());
            // The streaming thread holds the resume until the stop ramp
            // ends. (`wait_for` would give up at once: the state is Hold.)
            if self.state() == State::Hold {
                self.control(Trigger::Resume);
            }
            let ready = self.wait_ready(Duration::from_secs(10))?;
            self.pump();
            if !ready {
                self.note(
                    Some(k),
                    format!("cold replan {attempt} valid, but the supervisor did not resume within 10 s"),
                );
                return Ok(None);
            }
            self.note(
                Some(k),
                format!(
                    "recovered with a cold plan (attempt {attempt}), {:.1} ms of planning",
                    p.plan_time_us as f64 * 1e-3
                ),
            );
            return Ok(Some(p));
        }
        // No valid plan: what the planning came to, if it was a plan.
        // (Only the second attempt leaves one: it clears or replaces the first's.)
        if let Some(p) = rejected {
            self.shared
                .planner
                .record(PlanKind::Retried, p.plan_time_us);
            (self.publish)(&p);
        }
        if self.state() == State::Ready {
            // The operator resumed a hold of theirs: hold for want of a plan.
            self.control(Trigger::PlannerFailure {
                cycle: k,
                reason: "no valid cold plan",
                fallback: false,
            });
        }
        Ok(None)
    }

    /// Cycle `k`'s motion from `from`: to `plan`'s entry, the dig, to the
    /// dump pose. `ground` is the ground it runs over: the transfer moves
    /// are checked against it, and the motion carries it for the
    /// feed-forward torque.
    fn build_motion(
        &mut self,
        k: u32,
        from: &[f64; NJ],
        plan: &CyclePlan,
        ground: &DefaultTerrain,
    ) -> Result<crate::stream::motion::Motion, String> {
        let (Some(&entry), Some(&end)) = (plan.keypoints.first(), plan.keypoints.last()) else {
            return Err("the plan has no keypoints".into());
        };
        let e = |e: crate::stream::motion::MotionError| e.to_string();
        let to_entry =
            self.transfer(k, from, &entry, ground, PitEnd::To, "the move to the entry")?;
        let c = &self.settings.cycle;
        let lead: Vec<Segment> = to_entry
            .into_iter()
            .map(|leg| Segment::forward(SegmentKind::ToEntry, leg))
            .chain([
                // Stand at the entry before the dig: the cylinders lag the
                // transfer move, and a dig that starts with the tip still
                // catching up trips the tracking limit (seen under load).
                Segment::forward(SegmentKind::Settle, dwell(&entry, c.settle).map_err(e)?),
                Segment::forward(
                    SegmentKind::Dig,
                    plan.trajectory().map_err(|e| e.to_string())?,
                ),
                Segment::forward(SegmentKind::Settle, dwell(&end, c.settle).map_err(e)?),
            ])
            .collect();
        self.ending_at_dump(k, from, &lead, *ground)
    }

    /// Lowers the runtime's terrain copy with the executed tip path; returns the area removed.
    fn lower_terrain(&mut self, d: &DigRecord) -> f64 {
        let mut tracker = hil_sim::dig::DigTracker::default();
        let terrain = self.report.terrain;
        for [r, z] in d.path() {
            tracker.record(&terrain, r, z);
        }
        match tracker.finish(&mut self.report.terrain, self.settings.bucket_width) {
            Ok(r) => {
                log::info!(
                    target: "runtime::cycle",
                    "cycle {}: terrain lowered by {:.3} m^2 ({:.3} m^3), thinned to its capacity within {:.1} mm",
                    d.cycle,
                    r.area,
                    r.volume,
                    r.thinned_by * 1e3
                );
                r.area
            }
            Err(e) => {
                log::warn!(target: "runtime::cycle", "cycle {}: terrain not updated: {e}", d.cycle);
                0.0
            }
        }
    }
}

#[cfg(test)]
#[path = "cycle_tests.rs"]
mod tests;
