//! Which noted supervisor triggers reach the events and the log.
//!
//! The watchdog's fault triggers repeat every period while their condition
//! lasts, and an e-stop's frames every 20 ms while it is pressed; noted by a
//! supervisor that is already stopped, each would be an event, a log line
//! and an entry of the cycle's record. Reporting none of them hid a second,
//! different fault (the boom's feedback stopping while the stick's valve
//! fault held the machine), after which a reset is refused with nothing
//! saying why. So in a stopping state each distinct condition is reported
//! once per stay: the one that caused the transition is known already, a
//! new axis, feedback stream, fault-bit pattern or e-stop sender is reported
//! when it first comes.
//!
//! Fixed capacity, no allocation (the streaming path).

use can_io::{Axis, MessageKind};

use crate::supervisor::{State, Trigger};

/// A repeating condition, without its magnitudes (ages, counts, errors).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Condition {
    FeedbackTimeout(Axis, MessageKind),
    E2eErrors,
    ValveFault(Axis, u8),
    TrackingError,
    StartupTimeout(Axis),
    SelfTestPassed,
    EmergencyStop(u8),
}

impl Condition {
    /// The condition `t` repeats for, if it is one that repeats.
    fn of(t: &Trigger) -> Option<Self> {
        Some(match *t {
            Trigger::FeedbackTimeout { axis, stream, .. } => Self::FeedbackTimeout(axis, stream),
            Trigger::E2eErrors { .. } => Self::E2eErrors,
            Trigger::ValveFault { axis, bits } => Self::ValveFault(axis, bits),
            Trigger::TrackingError { .. } => Self::TrackingError,
            Trigger::StartupTimeout { axis, .. } => Self::StartupTimeout(axis),
            Trigger::SelfTestPassed => Self::SelfTestPassed,
            Trigger::EmergencyStop { sender } => Self::EmergencyStop(sender),
            _ => return None,
        })
    }
}

/// Conditions kept per stay in a state: more than the four axes' two
/// feedback streams, a valve fault each and an e-stop sender or two.
const KEPT: usize = 16;

/// The conditions reported since the supervisor's last transition.
#[derive(Debug, Default)]
pub struct NotedFilter {
    seen: heapless::Vec<Condition, KEPT>,
}

impl NotedFilter {
    /// A transition caused by `t`: a new stay, which knows its cause.
    pub fn transition(&mut self, t: &Trigger) {
        self.seen.clear();
        if let Some(c) = Condition::of(t) {
            self.remember(c);
        }
    }

    /// Whether trigger `t`, noted by the supervisor in `state` (no
    /// transition), is reported. A trigger that does not repeat always is;
    /// a repeating one never outside a stopping state (it either changes
    /// the state soon or is the healthy case: the self test's pass, a
    /// tracking error not yet persistent), and in one the first time its
    /// condition comes in this stay.
    pub fn report(&mut self, t: &Trigger, state: State) -> bool {
        let Some(c) = Condition::of(t) else {
            return true;
        };
        if !state.stopping() || c == Condition::SelfTestPassed || self.seen.contains(&c) {
            return false;
        }
        self.remember(c);
        true
    }

    fn remember(&mut self, c: Condition) {
        if self.seen.is_full() {
            self.seen.remove(0);
        }
        // Room was made above.
        let _ = self.seen.push(c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timeout(axis: Axis, age_s: f64) -> Trigger {
        Trigger::FeedbackTimeout {
            axis,
            stream: MessageKind::AxisFeedback,
            age_s,
        }
    }

    #[test]
    fn a_stopped_supervisor_reports_each_new_condition_once() {
        let mut f = NotedFilter::default();
        let stick = Trigger::ValveFault {
            axis: Axis::Stick,
            bits: 1,
        };
        f.transition(&stick);
        // The cause repeats: already known.
        assert!(!f.report(&stick, State::Fault));
        // The boom's feedback stops: once, whatever its age.
        assert!(f.report(&timeout(Axis::Boom, 0.2), State::Fault));
        assert!(!f.report(&timeout(Axis::Boom, 0.3), State::Fault));
        // Other fault bits of the stick are news.
        let more = Trigger::ValveFault {
            axis: Axis::Stick,
            bits: 3,
        };
        assert!(f.report(&more, State::Fault));
        // Non-repeating triggers always are.
        assert!(f.report(&Trigger::Reset, State::Fault));
        assert!(f.report(&Trigger::Reset, State::Fault));
        // A new stay forgets.
        f.transition(&Trigger::Reset);
        assert!(f.report(&timeout(Axis::Boom, 0.4), State::Hold));
    }

    #[test]
    fn a_held_e_stop_is_reported_by_its_transition_only() {
        let mut f = NotedFilter::default();
        let boom = Trigger::EmergencyStop { sender: 0x22 };
        f.transition(&boom);
        assert!((0..250).all(|_| !f.report(&boom, State::EStop)));
        let other = Trigger::EmergencyStop { sender: 0x21 };
        assert!(f.report(&other, State::EStop));
        assert!(!f.report(&other, State::EStop));
    }

    #[test]
    fn repeating_conditions_outside_a_stop_stay_quiet() {
        let mut f = NotedFilter::default();
        let tracking = Trigger::TrackingError {
            error_m: 0.3,
            limit_m: 0.25,
        };
        assert!(!f.report(&tracking, State::Active));
        assert!(!f.report(&Trigger::SelfTestPassed, State::Ready));
        assert!(!f.report(&Trigger::SelfTestPassed, State::Fault));
        assert!(f.report(&Trigger::MotionFinished, State::Ready));
    }

    #[test]
    fn a_full_filter_forgets_its_oldest_condition() {
        let mut f = NotedFilter::default();
        f.transition(&Trigger::OperatorStop);
        for bits in 0..KEPT as u8 + 1 {
            let t = Trigger::ValveFault {
                axis: Axis::Boom,
                bits,
            };
            assert!(f.report(&t, State::Hold), "{bits}");
        }
        let first = Trigger::ValveFault {
            axis: Axis::Boom,
            bits: 0,
        };
        assert!(f.report(&first, State::Hold), "forgotten, so news again");
    }
}
