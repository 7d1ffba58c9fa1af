//! The safety supervisor: a state machine Init -> Ready -> Active -> Hold ->
//! Fault / EStop with explicit recovery rules. It does no I/O: the streaming
//! thread feeds it [`Trigger`]s (from the watchdog's thresholds, the bus, the
//! planner thread and the operator) and acts on the state it reports
//! (controlled stop, hold, e-stop). Every transition is returned as a
//! [`Transition`] with its reason, to be logged and published.
//!
//! | from | trigger | to | what the streaming thread does |
//! |---|---|---|---|
//! | Init | `SelfTestPassed` (every axis reports, no fault bits, no e-stop latched) | Ready | hold the measured pose |
//! | Init | `StartupTimeout` | Fault | hold |
//! | Ready | `Start` | Active | stream the queued motion |
//! | Active | `MotionFinished` (queue empty) | Ready | hold the final pose |
//! | Ready, Active | `TrackingError`, `OperatorStop`, `PlanRejected { fallback: false }`, `PlannerFailure { fallback: false }` | Hold | controlled stop, then hold |
//! | Ready, Active | `PlanRejected { fallback: true }`, `PlannerFailure { fallback: true }` | (stays) | logged; the last valid plan is executed again (the cycle loop offers that once in a row) |
//! | Hold, Fault, EStop | `PlanRejected { fallback: true }`, `PlannerFailure { fallback: true }` | (stays) | logged as noted in that state ([`NotedIn`]): the machine stays stopped, the last valid plan can run only after a resume or reset |
//! | Init, Ready, Active, Hold | `FeedbackTimeout`, `E2eErrors`, `BusOff`, `ValveFault`, `StartupTimeout` | Fault | controlled stop, then hold |
//! | any but EStop | `EmergencyStop` (frame from any node, or the operator) | EStop | setpoints in `Hold` mode at once (ECUs latch the stop) |
//! | Hold | `Resume` (accepted only when no fault condition is active) | Ready | hold |
//! | Fault | `Reset` (accepted only when no fault condition is active) | Init | self test again |
//! | EStop | `EStopReleased` (from a node whose stop is asserted) | EStop (released once every node has released its own) | still holding |
//! | EStop (released) | `Reset` (also the operator's own stop's release) | Init | self test again |
//!
//! Anything else is refused (no transition) and reported as such, e.g.
//! `Start` in Hold, `Resume` in Fault, `Reset` while the e-stop is pressed.
//!
//! The streaming thread hands a `Resume` or `Reset` over only once the
//! machine is at rest (the controlled stop ended; see `stream`), so that
//! leaving Hold or Fault never cuts a stop ramp short; a later stop drops
//! a waiting one.

use core::fmt;

use can_io::Axis;

use crate::ipc::supervisor as wire;

/// The e-stop sender address of the operator's own stop (no CAN node).
pub const OPERATOR: u8 = 0xFF;

/// Supervisor states (numbering of `StatePayload::supervisor_state`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Starting: waiting for every axis to report.
    Init,
    /// Ready to move, holding.
    Ready,
    /// Executing motion.
    Active,
    /// Stopped under control; recoverable by `Resume`.
    Hold,
    /// Stopped after a fault; needs `Reset`.
    Fault,
    /// Emergency stop; needs the stop released and `Reset`.
    EStop,
}

impl State {
    /// The wire value of `StatePayload::supervisor_state`.
    pub fn code(self) -> u8 {
        match self {
            State::Init => wire::INIT,
            State::Ready => wire::READY,
            State::Active => wire::ACTIVE,
            State::Hold => wire::HOLD,
            State::Fault => wire::FAULT,
            State::EStop => wire::ESTOP,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        wire::NAMES[self.code() as usize]
    }

    /// Whether motion must be stopped (controlled stop or e-stop).
    pub fn stopping(self) -> bool {
        matches!(self, State::Hold | State::Fault | State::EStop)
    }
}

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trigger {
    /// Every axis reported usable feedback, no fault bits.
    SelfTestPassed,
    /// Not every axis reported within the start-up time.
    StartupTimeout {
        /// An axis that did not report, or reported its e-stop latched.
        axis: Axis,
        /// The axis reports, but with `ESTOP_LATCHED`: its valve
        /// controller still holds an e-stop (it needs its own reset).
        estop_latched: bool,
    },
    /// Motion requested (a motion is queued).
    Start,
    /// The motion queue ran empty.
    MotionFinished,
    /// No usable feedback (`stream`: AxisFeedback or ValveFeedback) of
    /// `axis` for `age_s`.
    FeedbackTimeout {
        /// Axis.
        axis: Axis,
        /// The feedback message that stopped coming.
        stream: can_io::MessageKind,
        /// Age of its newest usable frame, s.
        age_s: f64,
    },
    /// Too many E2E errors in the window.
    E2eErrors {
        /// Errors counted in the window.
        count: u32,
        /// The limit.
        limit: u32,
    },
    /// The CAN controller went bus-off.
    BusOff,
    /// Bucket-tip tracking error above the limit for long enough.
    TrackingError {
        /// Error, m.
        error_m: f64,
        /// Limit, m.
        limit_m: f64,
    },
    /// The checker rejected a new plan.
    PlanRejected {
        /// Cycle the plan was for.
        cycle: u32,
        /// The family that failed (scenario-README name).
        family: &'static str,
        /// A last valid plan is executed instead.
        fallback: bool,
    },
    /// The planner failed (no plan, invalid input, infeasible).
    PlannerFailure {
        /// Cycle.
        cycle: u32,
        /// Why.
        reason: &'static str,
        /// A last valid plan is executed instead.
        fallback: bool,
    },
    /// An emergency-stop frame (or the operator's e-stop).
    EmergencyStop {
        /// Source address of the frame's sender (0xFF: the operator locally).
        sender: u8,
    },
    /// A node released its emergency stop (a frame with `Active = 0`).
    EStopReleased {
        /// Source address of the releasing node.
        sender: u8,
    },
    /// A valve controller reported fault bits.
    ValveFault {
        /// Axis.
        axis: Axis,
        /// `ValveFaults` / `AxisStatus::VALVE_FAULT` bits.
        bits: u8,
    },
    /// The operator asked for a controlled stop.
    OperatorStop,
    /// Leave Hold.
    Resume,
    /// Leave Fault / EStop: an operator's reset (`excavator command reset`).
    Reset,
}

impl Trigger {
    /// The dig cycle the trigger is about, if it names one (a plan's).
    pub fn cycle(&self) -> Option<u32> {
        match *self {
            Trigger::PlanRejected { cycle, .. } | Trigger::PlannerFailure { cycle, .. } => {
                Some(cycle)
            }
            _ => None,
        }
    }

    /// The trigger as the supervisor noted it in `state`, for the log and
    /// the cycle's events ([`NotedIn`]).
    pub fn noted_in(self, state: State) -> NotedIn {
        NotedIn {
            trigger: self,
            state,
        }
    }
}

/// A noted trigger with the state it was noted in. A rejected plan or a
/// planner failure with a fallback changes nothing in any state, but only
/// in Ready or Active does the last valid plan run next: in Hold, Fault or
/// EStop the machine stays stopped, and the cycle loop runs that plan only
/// once the operator has resumed (Hold) or reset (Fault, a released
/// EStop), after the move to the dump pose, if it waits for the operator
/// at all (else the loop ends). The text says so instead of "executing
/// the last valid plan"; any other trigger reads as its [`fmt::Display`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NotedIn {
    /// The trigger.
    pub trigger: Trigger,
    /// The supervisor's state when it was noted.
    pub state: State,
}

impl fmt::Display for NotedIn {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let after = match self.state {
            State::Hold => "a resume",
            State::Fault => "a reset",
            State::EStop => "the e-stop's release and a reset",
            State::Init | State::Ready | State::Active => return self.trigger.fmt(f),
        };
        match self.trigger {
            Trigger::PlanRejected {
                cycle,
                family,
                fallback: true,
            } => write!(
                f,
                "plan for cycle {cycle} rejected by the checker ({family})"
            )?,
            Trigger::PlannerFailure {
                cycle,
                reason,
                fallback: true,
            } => write!(f, "planner failed for cycle {cycle} ({reason})")?,
            t => return t.fmt(f),
        }
        write!(
            f,
            ", the machine stays stopped in {}: the last valid plan can run only after {after}",
            self.state.name()
        )
    }
}

impl fmt::Display for Trigger {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Trigger::SelfTestPassed => write!(f, "self test passed: all axes report, no faults"),
            Trigger::StartupTimeout {
                axis,
                estop_latched: false,
            } => write!(f, "start-up timeout: no feedback from {axis:?}"),
            Trigger::StartupTimeout {
                axis,
                estop_latched: true,
            } => write!(
                f,
                "start-up timeout: {axis:?} reports its e-stop latched (reset its valve controller)"
            ),
            Trigger::Start => write!(f, "start: motion queued"),
            Trigger::MotionFinished => write!(f, "motion finished"),
            Trigger::FeedbackTimeout {
                axis,
                stream,
                age_s,
            } => {
                write!(
                    f,
                    "feedback timeout: {axis:?} {} silent for {:.1} ms",
                    stream.name(),
                    age_s * 1e3
                )
            }
            Trigger::E2eErrors { count, limit } => {
                write!(f, "E2E errors: {count} in the window (limit {limit})")
            }
            Trigger::BusOff => write!(f, "CAN bus-off"),
            Trigger::TrackingError { error_m, limit_m } => write!(
                f,
                "tracking error {:.1} mm above the limit {:.1} mm",
                error_m * 1e3,
                limit_m * 1e3
            ),
            Trigger::PlanRejected {
                cycle,
                family,
                fallback,
            } => write!(
                f,
                "plan for cycle {cycle} rejected by the checker ({family}){}",
                if fallback {
                    ", executing the last valid plan"
                } else {
                    ", no valid plan to fall back on"
                }
            ),
            Trigger::PlannerFailure {
                cycle,
                reason,
                fallback,
            } => write!(
                f,
                "planner failed for cycle {cycle} ({reason}){}",
                if fallback {
                    ", executing the last valid plan"
                } else {
                    ", no valid plan to fall back on"
                }
            ),
            Trigger::EmergencyStop { sender } => write!(f, "emergency stop from {sender:#04x}"),
            Trigger::EStopReleased { sender } => {
                write!(f, "emergency stop released by {sender:#04x}")
            }
            Trigger::ValveFault { axis, bits } => {
                write!(f, "valve fault on {axis:?} (bits {bits:#04x})")
            }
            Trigger::OperatorStop => write!(f, "operator stop"),
            Trigger::Resume => write!(f, "resume"),
            Trigger::Reset => write!(f, "reset"),
        }
    }
}

/// A state change, with its reason.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Time, s since the loop started.
    pub time_s: f64,
    /// State before.
    pub from: State,
    /// State after.
    pub to: State,
    /// Why.
    pub reason: Trigger,
}

impl fmt::Display for Transition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} -> {} ({})",
            self.from.name(),
            self.to.name(),
            self.reason
        )
    }
}

/// What [`Supervisor::handle`] did with a trigger.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// The state changed.
    Changed(Transition),
    /// Recorded, no state change (e.g. a rejected plan with a fallback, a
    /// second fault while already faulted).
    Noted,
    /// Not allowed in this state (e.g. `Resume` in Fault).
    Refused,
}

/// The state machine (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Supervisor {
    state: State,
    /// The nodes whose emergency stop is asserted (a bit per source
    /// address): each releases only its own, and the operator's (0xFF) is
    /// released by the operator's reset.
    estop_senders: [u64; 4],
    /// A fault condition is present now (set by the watchdog each period);
    /// `Resume` and `Reset` are refused while it is.
    fault_active: bool,
    transitions: u64,
}

impl Default for Supervisor {
    fn default() -> Self {
        Self::new()
    }
}

impl Supervisor {
    /// In Init.
    pub fn new() -> Self {
        Self {
            state: State::Init,
            estop_senders: [0; 4],
            fault_active: false,
            transitions: 0,
        }
    }

    /// Current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Transitions so far.
    pub fn transitions(&self) -> u64 {
        self.transitions
    }

    /// Tells the supervisor whether any fault condition is present now.
    pub fn set_fault_active(&mut self, active: bool) {
        self.fault_active = active;
    }

    fn go(&mut self, to: State, reason: Trigger, time_s: f64) -> Outcome {
        let t = Transition {
            time_s,
            from: self.state,
            to,
            reason,
        };
        self.state = to;
        self.transitions += 1;
        Outcome::Changed(t)
    }

    /// `sender`'s word and bit in `estop_senders`.
    fn estop_bit(sender: u8) -> (usize, u64) {
        (usize::from(sender / 64), 1u64 << (sender % 64))
    }

    fn set_estop(&mut self, sender: u8, asserted: bool) {
        let (word, bit) = Self::estop_bit(sender);
        if asserted {
            self.estop_senders[word] |= bit;
        } else {
            self.estop_senders[word] &= !bit;
        }
    }

    /// Every node's e-stop released, the operator's own aside (a reset is
    /// its release).
    fn estop_released_but_operators(&self) -> bool {
        let (word, bit) = Self::estop_bit(OPERATOR);
        let mut others = self.estop_senders;
        others[word] &= !bit;
        others == [0; 4]
    }

    /// Applies `trigger` at `time_s` (see the table in the module doc).
    pub fn handle(&mut self, trigger: Trigger, time_s: f64) -> Outcome {
        use State::*;
        use Trigger as T;
        let s = self.state;
        match trigger {
            T::EmergencyStop { sender } => {
                self.set_estop(sender, true);
                match s {
                    EStop => Outcome::Noted,
                    _ => self.go(EStop, trigger, time_s),
                }
            }
            T::EStopReleased { sender } => {
                if s == EStop {
                    self.set_estop(sender, false);
                    Outcome::Noted
                } else {
                    Outcome::Refused
                }
            }
            T::FeedbackTimeout { .. }
            | T::E2eErrors { .. }
            | T::BusOff
            | T::ValveFault { .. }
            | T::StartupTimeout { .. } => match s {
                Init | Ready | Active | Hold => self.go(Fault, trigger, time_s),
                Fault | EStop => Outcome::Noted,
            },
            T::TrackingError { .. } | T::OperatorStop => match s {
                Ready | Active => self.go(Hold, trigger, time_s),
                Hold | Fault | EStop => Outcome::Noted,
                Init => Outcome::Refused,
            },
            T::PlanRejected { fallback, .. } | T::PlannerFailure { fallback, .. } => match s {
                Ready | Active if !fallback => self.go(Hold, trigger, time_s),
                _ => Outcome::Noted,
            },
            T::SelfTestPassed => match s {
                Init if !self.fault_active => self.go(Ready, trigger, time_s),
                _ => Outcome::Refused,
            },
            T::Start => match s {
                Ready => self.go(Active, trigger, time_s),
                _ => Outcome::Refused,
            },
            T::MotionFinished => match s {
                Active => self.go(Ready, trigger, time_s),
                _ => Outcome::Refused,
            },
            T::Resume => match s {
                Hold if !self.fault_active => self.go(Ready, trigger, time_s),
                _ => Outcome::Refused,
            },
            T::Reset => match s {
                Fault if !self.fault_active => self.go(Init, trigger, time_s),
                EStop if !self.fault_active && self.estop_released_but_operators() => {
                    self.set_estop(OPERATOR, false);
                    self.go(Init, trigger, time_s)
                }
                _ => Outcome::Refused,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use State::*;

    fn at(state: State) -> Supervisor {
        let mut s = Supervisor::new();
        let path: &[Trigger] = match state {
            Init => &[],
            Ready => &[Trigger::SelfTestPassed],
            Active => &[Trigger::SelfTestPassed, Trigger::Start],
            Hold => &[Trigger::SelfTestPassed, Trigger::OperatorStop],
            Fault => &[Trigger::SelfTestPassed, Trigger::BusOff],
            EStop => &[Trigger::EmergencyStop { sender: 0x21 }],
        };
        for t in path {
            assert!(matches!(s.handle(*t, 0.0), Outcome::Changed(_)), "{t}");
        }
        assert_eq!(s.state(), state);
        s
    }

    fn expect(from: State, t: Trigger, to: Option<State>) {
        let mut s = at(from);
        let out = s.handle(t, 1.0);
        match to {
            Some(to) => {
                let Outcome::Changed(tr) = out else {
                    panic!("{from:?} + {t}: expected -> {to:?}, got {out:?}")
                };
                assert_eq!((tr.from, tr.to, tr.reason), (from, to, t));
                assert_eq!(s.state(), to);
            }
            None => {
                assert!(
                    !matches!(out, Outcome::Changed(_)),
                    "{from:?} + {t}: {out:?}"
                );
                assert_eq!(s.state(), from);
            }
        }
    }

    const AX: Axis = Axis::Boom;

    fn faults() -> [Trigger; 5] {
        [
            Trigger::FeedbackTimeout {
                axis: AX,
                stream: can_io::MessageKind::AxisFeedback,
                age_s: 0.06,
            },
            Trigger::E2eErrors { count: 6, limit: 5 },
            Trigger::BusOff,
            Trigger::ValveFault {
                axis: AX,
                bits: 0x10,
            },
            Trigger::StartupTimeout {
                axis: AX,
                estop_latched: false,
            },
        ]
    }

    fn holds() -> [Trigger; 4] {
        [
            Trigger::TrackingError {
                error_m: 0.3,
                limit_m: 0.25,
            },
            Trigger::OperatorStop,
            Trigger::PlanRejected {
                cycle: 1,
                family: "torque",
                fallback: false,
            },
            Trigger::PlannerFailure {
                cycle: 1,
                reason: "infeasible",
                fallback: false,
            },
        ]
    }

    #[test]
    fn nominal_path_init_ready_active_ready() {
        expect(Init, Trigger::SelfTestPassed, Some(Ready));
        expect(Ready, Trigger::Start, Some(Active));
        expect(Active, Trigger::MotionFinished, Some(Ready));
    }

    #[test]
    fn self_test_refused_while_a_fault_is_present() {
        let mut s = Supervisor::new();
        s.set_fault_active(true);
        assert_eq!(s.handle(Trigger::SelfTestPassed, 0.0), Outcome::Refused);
        s.set_fault_active(false);
        assert!(matches!(
            s.handle(Trigger::SelfTestPassed, 0.0),
            Outcome::Changed(_)
        ));
    }

    #[test]
    fn every_fault_trigger_faults_from_every_running_state() {
        for from in [Init, Ready, Active, Hold] {
            for t in faults() {
                expect(from, t, Some(Fault));
            }
        }
        for t in faults() {
            expect(Fault, t, None);
            expect(EStop, t, None);
        }
    }

    #[test]
    fn every_hold_trigger_holds_from_ready_and_active() {
        for from in [Ready, Active] {
            for t in holds() {
                expect(from, t, Some(Hold));
            }
        }
        for t in holds() {
            expect(Hold, t, None);
            expect(Fault, t, None);
            expect(EStop, t, None);
        }
    }

    #[test]
    fn rejected_plan_or_planner_failure_with_fallback_keeps_going() {
        for t in [
            Trigger::PlanRejected {
                cycle: 2,
                family: "torque",
                fallback: true,
            },
            Trigger::PlannerFailure {
                cycle: 2,
                reason: "time limit",
                fallback: true,
            },
        ] {
            let mut s = at(Active);
            assert_eq!(s.handle(t, 1.0), Outcome::Noted);
            assert_eq!(s.state(), Active);
        }
    }

    #[test]
    fn emergency_stop_from_every_state() {
        for from in [Init, Ready, Active, Hold, Fault] {
            expect(from, Trigger::EmergencyStop { sender: 0x10 }, Some(EStop));
        }
        expect(EStop, Trigger::EmergencyStop { sender: 0x10 }, None);
    }

    #[test]
    fn recovery_rules() {
        // Hold -> Ready by Resume, unless a fault condition is present.
        expect(Hold, Trigger::Resume, Some(Ready));
        let mut s = at(Hold);
        s.set_fault_active(true);
        assert_eq!(s.handle(Trigger::Resume, 1.0), Outcome::Refused);
        // Fault needs Reset (Resume refused), then self test again.
        expect(Fault, Trigger::Resume, None);
        expect(Fault, Trigger::Reset, Some(Init));
        let mut s = at(Fault);
        s.set_fault_active(true);
        assert_eq!(s.handle(Trigger::Reset, 1.0), Outcome::Refused);
        // EStop: Reset refused until released; a new stop frame re-arms it.
        let mut s = at(EStop);
        assert_eq!(s.handle(Trigger::Reset, 1.0), Outcome::Refused);
        let released = |sender| Trigger::EStopReleased { sender };
        assert_eq!(s.handle(released(0x21), 1.0), Outcome::Noted);
        assert_eq!(
            s.handle(Trigger::EmergencyStop { sender: 0x21 }, 1.0),
            Outcome::Noted
        );
        assert_eq!(s.handle(Trigger::Reset, 1.0), Outcome::Refused);
        assert_eq!(s.handle(released(0x21), 1.0), Outcome::Noted);
        assert!(matches!(s.handle(Trigger::Reset, 2.0), Outcome::Changed(t) if t.to == Init));
        // Released e-stop outside EStop is meaningless.
        expect(Ready, released(0x21), None);
    }

    /// Each node releases only its own e-stop: the swing's release while
    /// the boom's stop stands lets no reset through (a single flag did),
    /// and the operator's own stop is released by the operator's reset.
    #[test]
    fn an_e_stop_is_released_only_by_its_own_sender() {
        let mut s = at(EStop);
        let boom = Trigger::EmergencyStop { sender: 0x22 };
        assert_eq!(s.handle(boom, 0.5), Outcome::Noted);
        let released = |sender| Trigger::EStopReleased { sender };
        assert_eq!(s.handle(released(0x21), 1.0), Outcome::Noted);
        assert_eq!(
            s.handle(Trigger::Reset, 1.0),
            Outcome::Refused,
            "the boom's stands"
        );
        assert_eq!(s.handle(released(0x21), 1.1), Outcome::Noted);
        assert_eq!(
            s.handle(Trigger::Reset, 1.1),
            Outcome::Refused,
            "still the boom's"
        );
        assert_eq!(s.handle(released(0x22), 1.2), Outcome::Noted);
        assert!(matches!(s.handle(Trigger::Reset, 1.3), Outcome::Changed(t) if t.to == Init));

        let mut s = at(Ready);
        let operator = Trigger::EmergencyStop { sender: OPERATOR };
        assert!(matches!(s.handle(operator, 0.0), Outcome::Changed(t) if t.to == EStop));
        assert!(matches!(s.handle(Trigger::Reset, 1.0), Outcome::Changed(t) if t.to == Init));
        // With a node's stop as well, that node's release is still needed.
        let mut s = at(Ready);
        s.handle(operator, 0.0);
        s.handle(boom, 0.1);
        assert_eq!(s.handle(Trigger::Reset, 1.0), Outcome::Refused);
        s.handle(released(0x22), 1.1);
        assert!(matches!(s.handle(Trigger::Reset, 1.2), Outcome::Changed(t) if t.to == Init));
    }

    #[test]
    fn refused_triggers_change_nothing() {
        expect(Init, Trigger::Start, None);
        expect(Hold, Trigger::Start, None);
        expect(Fault, Trigger::Start, None);
        expect(EStop, Trigger::Start, None);
        expect(Ready, Trigger::MotionFinished, None);
        expect(Ready, Trigger::Resume, None);
        expect(Active, Trigger::Reset, None);
        expect(Init, Trigger::OperatorStop, None);
        expect(Ready, Trigger::SelfTestPassed, None);
    }

    #[test]
    fn transitions_are_counted_and_printable() {
        let mut s = Supervisor::new();
        let Outcome::Changed(t) = s.handle(Trigger::SelfTestPassed, 0.25) else {
            panic!()
        };
        assert_eq!(s.transitions(), 1);
        assert_eq!(
            t.to_string(),
            "init -> ready (self test passed: all axes report, no faults)"
        );
        assert_eq!(State::EStop.code(), 5);
        assert!(State::Fault.stopping() && !State::Active.stopping());
    }

    #[test]
    fn a_fallback_noted_in_a_stop_says_the_machine_stays_stopped() {
        let failure = Trigger::PlannerFailure {
            cycle: 3,
            reason: "entry_heading",
            fallback: true,
        };
        let rejected = Trigger::PlanRejected {
            cycle: 3,
            family: "torque",
            fallback: true,
        };
        // Noted in every state; only in Ready and Active does the fallback run next.
        for state in [Ready, Active, Hold, Fault, EStop] {
            let mut s = at(state);
            assert_eq!(s.handle(failure, 1.0), Outcome::Noted, "{state:?}");
            assert_eq!(s.handle(rejected, 1.0), Outcome::Noted, "{state:?}");
        }
        assert_eq!(
            failure.noted_in(Active).to_string(),
            "planner failed for cycle 3 (entry_heading), executing the last valid plan"
        );
        assert_eq!(
            failure.noted_in(Fault).to_string(),
            "planner failed for cycle 3 (entry_heading), the machine stays stopped in fault: the last valid plan can run only after a reset"
        );
        assert_eq!(
            rejected.noted_in(Hold).to_string(),
            "plan for cycle 3 rejected by the checker (torque), the machine stays stopped in hold: the last valid plan can run only after a resume"
        );
        assert!(failure
            .noted_in(EStop)
            .to_string()
            .ends_with("only after the e-stop's release and a reset"));
        // Without a fallback, and any other trigger: as displayed.
        let alone = Trigger::PlannerFailure {
            cycle: 3,
            reason: "entry_heading",
            fallback: false,
        };
        assert_eq!(alone.noted_in(Fault).to_string(), alone.to_string());
        assert_eq!(
            Trigger::BusOff.noted_in(Fault).to_string(),
            Trigger::BusOff.to_string()
        );
    }
}
