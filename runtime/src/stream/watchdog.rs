//! Thresholds that turn measurements into supervisor triggers, once per
//! streaming period: feedback age, E2E errors in a sliding window,
//! tracking error that persists, valve fault bits, and the start-up check.
//! Fixed storage; no allocation.
//!
//! Both feedback streams are watched. `feedback_timeout` is the limit on
//! an axis' AxisFeedback; its ValveFeedback, sent at half that rate, may
//! be as many of its own periods old (twice the time, 200 ms on the
//! shipped 100 ms). Without that, an ECU whose ValveFeedback stopped (or
//! failed every check) while its AxisFeedback kept coming would leave its
//! last fault bits standing for good: a spool or pressure-sensor fault
//! after that would never be seen.
//!
//! Times are the transport's clock, which is monotonic (SocketCAN's and the
//! in-process bus's). Should a time still come earlier than one recorded
//! (a clock that steps back), no difference underflows: the start-up and
//! persistence timers restart from the earlier time, and the E2E window
//! moves back with it (errors already counted age out one window later), so
//! nothing fires without its full time.

use can_io::{Axis, AxisStatus, MessageKind};
use excavator_config::SupervisorSettings;
use planner_core::params::NJ;

use crate::stream::feedback::FeedbackView;
use crate::supervisor::{State, Trigger};

/// Buckets of the E2E window.
const WINDOW_BUCKETS: usize = 10;

const AXES: [Axis; NJ] = [Axis::Swing, Axis::Boom, Axis::Stick, Axis::Bucket];

/// At most this many triggers per period.
pub type Triggers = heapless::Vec<Trigger, 8>;

/// The watchdog's thresholds and running state.
#[derive(Debug, Clone)]
pub struct Watchdog {
    cfg: SupervisorSettings,
    bucket_us: u64,
    buckets: [u32; WINDOW_BUCKETS],
    bucket_index: u64,
    tracking_since_us: Option<u64>,
    started_us: u64,
}

impl Watchdog {
    /// A watchdog starting at `now_us` (bus time).
    pub fn new(cfg: SupervisorSettings, now_us: u64) -> Self {
        let bucket_us = ((cfg.e2e_window * 1e6) as u64 / WINDOW_BUCKETS as u64).max(1);
        Self {
            cfg,
            bucket_us,
            buckets: [0; WINDOW_BUCKETS],
            bucket_index: now_us / bucket_us,
            tracking_since_us: None,
            started_us: now_us,
        }
    }

    /// Restarts the start-up timer (after a reset to Init).
    pub fn restart(&mut self, now_us: u64) {
        self.started_us = now_us;
        self.tracking_since_us = None;
    }

    /// E2E errors in the window ending at `now_us`.
    pub fn e2e_errors(&mut self, now_us: u64) -> u32 {
        self.roll(now_us);
        self.buckets.iter().sum()
    }

    fn roll(&mut self, now_us: u64) {
        let idx = now_us / self.bucket_us;
        if idx < self.bucket_index {
            // The clock went back: the counts stay, and the window ages
            // them out from here.
            self.bucket_index = idx;
        }
        let steps = idx.saturating_sub(self.bucket_index);
        for k in 0..steps.min(WINDOW_BUCKETS as u64) {
            let b = ((self.bucket_index + 1 + k) % WINDOW_BUCKETS as u64) as usize;
            self.buckets[b] = 0;
        }
        self.bucket_index = idx;
    }

    /// Adds `n` E2E errors at `now_us`.
    pub fn add_e2e_errors(&mut self, now_us: u64, n: u32) {
        self.roll(now_us);
        let b = (self.bucket_index % WINDOW_BUCKETS as u64) as usize;
        self.buckets[b] = self.buckets[b].saturating_add(n);
    }

    /// The period's checks in `state`; `tracking_error` (m) is None when no
    /// motion is followed. Also returns whether a fault condition is
    /// present now (for the supervisor's recovery rules).
    pub fn check(
        &mut self,
        state: State,
        fb: &FeedbackView,
        now_us: u64,
        tracking_error: Option<f64>,
    ) -> (Triggers, bool) {
        let mut out = Triggers::new();
        let mut fault = false;
        let timeout_us = (self.cfg.feedback_timeout * 1e6) as u64;
        let valve_timeout_us = timeout_us * u64::from(MessageKind::ValveFeedback.period_ms())
            / u64::from(MessageKind::AxisFeedback.period_ms());
        let now = can_io::Timestamp(now_us);
        // A stream past its limit: (message, axis, age in us), the
        // AxisFeedback first (u64::MAX: never received).
        let (axis, age) = fb.oldest(now);
        let (valve_axis, valve_age) = fb.oldest_valve(now);
        let late = if age > timeout_us {
            Some((MessageKind::AxisFeedback, axis, age))
        } else if valve_age > valve_timeout_us {
            Some((MessageKind::ValveFeedback, valve_axis, valve_age))
        } else {
            None
        };
        let fresh = late.is_none();
        // A valve controller that still latches an e-stop holds its spool
        // centred whatever it is sent: the machine is not ready.
        let latched = fb
            .axes
            .iter()
            .position(|a| a.status.contains(AxisStatus::ESTOP_LATCHED));
        let ready = fb.all_reported() && fresh && latched.is_none();
        if state == State::Init {
            self.started_us = self.started_us.min(now_us);
            let elapsed = now_us.saturating_sub(self.started_us);
            if ready {
                // Self test below, after the fault bits.
            } else if elapsed > (self.cfg.startup_timeout * 1e6) as u64 {
                fault = true;
                let (j, estop_latched) = match (late, latched) {
                    (Some((_, j, _)), _) => (j, false),
                    (None, Some(j)) if fb.all_reported() => (j, true),
                    _ => (axis, false),
                };
                let _ = out.push(Trigger::StartupTimeout {
                    axis: AXES[j],
                    estop_latched,
                });
            }
        } else if let Some((stream, j, age)) = late {
            fault = true;
            let _ = out.push(Trigger::FeedbackTimeout {
                axis: AXES[j],
                stream,
                age_s: if age == u64::MAX {
                    f64::INFINITY
                } else {
                    age as f64 * 1e-6
                },
            });
        }
        let errors = self.e2e_errors(now_us);
        if errors >= self.cfg.e2e_error_limit {
            fault = true;
            let _ = out.push(Trigger::E2eErrors {
                count: errors,
                limit: self.cfg.e2e_error_limit,
            });
        }
        for (j, a) in fb.axes.iter().enumerate() {
            let axis_bit = if a.status.contains(AxisStatus::VALVE_FAULT) {
                AxisStatus::VALVE_FAULT.bits()
            } else {
                0
            };
            if a.valve_faults != 0 || axis_bit != 0 {
                fault = true;
                let _ = out.push(Trigger::ValveFault {
                    axis: AXES[j],
                    bits: a.valve_faults | axis_bit,
                });
                break;
            }
        }
        if state == State::Init && !fault && ready {
            let _ = out.push(Trigger::SelfTestPassed);
        }
        match tracking_error {
            Some(e) if e > self.cfg.tracking_error_limit => {
                // Above the limit since then (or since now, if the clock
                // went back past it).
                let since = self.tracking_since_us.map_or(now_us, |s| s.min(now_us));
                self.tracking_since_us = Some(since);
                if now_us.saturating_sub(since) >= (self.cfg.tracking_error_persist * 1e6) as u64 {
                    let _ = out.push(Trigger::TrackingError {
                        error_m: e,
                        limit_m: self.cfg.tracking_error_limit,
                    });
                }
            }
            _ => self.tracking_since_us = None,
        }
        (out, fault)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_io::{AxisFeedback, SetpointMode, Timestamp, ValveFaults, ValveFeedback};
    use excavator_config::Config;
    use hil_sim::{Plant, PlantSettings};

    fn settings() -> SupervisorSettings {
        Config::load_default()
            .unwrap()
            .runtime()
            .unwrap()
            .supervisor
    }

    fn view() -> FeedbackView {
        let cfg = Config::load_default().unwrap();
        let sc = cfg.scenario("exp3_soft_soil").unwrap();
        let p = Plant::new(
            &cfg.machine,
            sc.params.soil,
            &sc.params.terrain,
            sc.params.initial_keypoints[0],
            PlantSettings::default(),
        )
        .unwrap();
        FeedbackView::new(*p.actuators(), *p.ranges())
    }

    /// Both feedbacks of every axis at `at_us`.
    fn report(v: &mut FeedbackView, at_us: u64, status: AxisStatus) {
        report_axes(v, at_us, status);
        for axis in AXES {
            v.valve_feedback(&valve(axis, ValveFaults::EMPTY), Timestamp(at_us));
        }
    }

    /// Only the AxisFeedback of every axis at `at_us`.
    fn report_axes(v: &mut FeedbackView, at_us: u64, status: AxisStatus) {
        for axis in AXES {
            let fb = AxisFeedback {
                axis,
                counter: 0,
                mode: SetpointMode::Hold,
                position: if axis == Axis::Swing { 0.0 } else { 0.8 },
                velocity: 0.0,
                status,
            };
            v.axis_feedback(&fb, Timestamp(at_us));
        }
    }

    fn valve(axis: Axis, faults: ValveFaults) -> ValveFeedback {
        ValveFeedback {
            axis,
            counter: 0,
            pressure_a: 1e5,
            pressure_b: 1e5,
            spool: 0.0,
            faults,
        }
    }

    fn has(t: &Triggers, f: impl Fn(&Trigger) -> bool) -> bool {
        t.iter().any(f)
    }

    #[test]
    fn self_test_needs_every_axis_and_times_out() {
        let mut w = Watchdog::new(settings(), 0);
        let mut v = view();
        let (t, _) = w.check(State::Init, &v, 10_000, None);
        assert!(t.is_empty());
        let (t, f) = w.check(State::Init, &v, 2_100_000, None);
        assert!(
            f && has(&t, |t| matches!(t, Trigger::StartupTimeout { .. })),
            "{t:?}"
        );
        report(&mut v, 2_100_000, AxisStatus::EMPTY);
        let (t, f) = w.check(State::Init, &v, 2_110_000, None);
        assert!(!f);
        assert_eq!(t.as_slice(), &[Trigger::SelfTestPassed]);
    }

    #[test]
    fn feedback_timeout_after_the_limit() {
        let s = settings();
        let limit_us = (s.feedback_timeout * 1e6) as u64;
        let mut w = Watchdog::new(s, 0);
        let mut v = view();
        report(&mut v, 1_000_000, AxisStatus::EMPTY);
        let (t, f) = w.check(State::Active, &v, 1_000_000 + limit_us - 1000, None);
        assert!(!f && t.is_empty(), "{t:?}");
        let (t, f) = w.check(State::Active, &v, 1_000_000 + limit_us + 1000, None);
        assert!(f);
        let want = (limit_us + 1000) as f64 * 1e-6;
        let fired = t.iter().any(
            |t| matches!(t, Trigger::FeedbackTimeout { age_s, .. } if (*age_s - want).abs() < 1e-9),
        );
        assert!(fired, "{t:?}");
    }

    #[test]
    fn a_valve_feedback_that_stops_faults_after_as_many_of_its_periods() {
        let s = settings();
        let limit_us = (s.feedback_timeout * 1e6) as u64;
        // ValveFeedback comes every 20 ms, AxisFeedback every 10 ms.
        let valve_limit_us = 2 * limit_us;
        let mut w = Watchdog::new(s, 0);
        let mut v = view();
        report(&mut v, 1_000_000, AxisStatus::EMPTY);
        // The boom's ValveFeedback comes on; the others' stop, while every
        // AxisFeedback keeps coming.
        let mut now = 1_000_000;
        let mut check = |v: &mut FeedbackView, until: u64| {
            let mut last = (Triggers::new(), false);
            while now < until {
                now += 10_000;
                report_axes(v, now, AxisStatus::EMPTY);
                v.valve_feedback(&valve(Axis::Boom, ValveFaults::EMPTY), Timestamp(now));
                last = w.check(State::Active, v, now, None);
                if last.1 {
                    break;
                }
            }
            (now, last)
        };
        let (at, (t, f)) = check(&mut v, 1_000_000 + valve_limit_us);
        assert!(!f && t.is_empty(), "at {at} us: {t:?}");
        let (at, (t, f)) = check(&mut v, 1_000_000 + valve_limit_us + 10_000);
        assert!(f, "at {at} us: {t:?}");
        assert_eq!(
            t.as_slice(),
            &[Trigger::FeedbackTimeout {
                axis: Axis::Swing,
                stream: MessageKind::ValveFeedback,
                age_s: (valve_limit_us + 10_000) as f64 * 1e-6,
            }]
        );
    }

    #[test]
    fn the_self_test_waits_for_the_valve_feedback_too() {
        let s = settings();
        let startup_us = (s.startup_timeout * 1e6) as u64;
        let mut w = Watchdog::new(s, 0);
        let mut v = view();
        report_axes(&mut v, 10_000, AxisStatus::EMPTY);
        let (t, f) = w.check(State::Init, &v, 10_000, None);
        assert!(!f && t.is_empty(), "{t:?}");
        for axis in [Axis::Swing, Axis::Boom, Axis::Bucket] {
            v.valve_feedback(&valve(axis, ValveFaults::EMPTY), Timestamp(20_000));
        }
        report_axes(&mut v, startup_us + 10_000, AxisStatus::EMPTY);
        let (t, f) = w.check(State::Init, &v, startup_us + 10_000, None);
        assert!(f, "{t:?}");
        assert_eq!(
            t.as_slice(),
            &[Trigger::StartupTimeout {
                axis: Axis::Stick,
                estop_latched: false
            }]
        );
        // Once it comes, the self test passes.
        report(&mut v, startup_us + 20_000, AxisStatus::EMPTY);
        w.restart(startup_us + 20_000);
        let (t, f) = w.check(State::Init, &v, startup_us + 20_000, None);
        assert!(!f);
        assert_eq!(t.as_slice(), &[Trigger::SelfTestPassed]);
    }

    /// A valve controller that reports its e-stop latched fails the self
    /// test (it passed on the fault bits alone, and the machine then went
    /// Ready with that axis held in its safe state), and at the start-up
    /// timeout it is named; once it reports clear, the self test passes.
    #[test]
    fn the_self_test_waits_while_a_valve_controller_latches_an_e_stop() {
        let s = settings();
        let startup_us = (s.startup_timeout * 1e6) as u64;
        let mut w = Watchdog::new(s, 0);
        let mut v = view();
        let latch_boom = |v: &mut FeedbackView, at_us: u64| {
            report(v, at_us, AxisStatus::EMPTY);
            let fb = AxisFeedback {
                axis: Axis::Boom,
                counter: 0,
                mode: SetpointMode::Hold,
                position: 0.8,
                velocity: 0.0,
                status: AxisStatus::ESTOP_LATCHED,
            };
            v.axis_feedback(&fb, Timestamp(at_us));
        };
        latch_boom(&mut v, 10_000);
        let (t, f) = w.check(State::Init, &v, 10_000, None);
        assert!(!f && t.is_empty(), "{t:?}");
        latch_boom(&mut v, startup_us + 10_000);
        let (t, f) = w.check(State::Init, &v, startup_us + 10_000, None);
        assert!(f, "{t:?}");
        assert_eq!(
            t.as_slice(),
            &[Trigger::StartupTimeout {
                axis: Axis::Boom,
                estop_latched: true
            }]
        );
        report(&mut v, startup_us + 20_000, AxisStatus::EMPTY);
        w.restart(startup_us + 20_000);
        let (t, _) = w.check(State::Init, &v, startup_us + 20_000, None);
        assert_eq!(t.as_slice(), &[Trigger::SelfTestPassed]);
    }

    #[test]
    fn e2e_errors_over_the_window_limit() {
        let mut w = Watchdog::new(settings(), 0);
        let mut v = view();
        report(&mut v, 0, AxisStatus::EMPTY);
        w.add_e2e_errors(0, 4);
        let (t, _) = w.check(State::Active, &v, 10_000, None);
        assert!(t.is_empty(), "4 < 5: {t:?}");
        w.add_e2e_errors(20_000, 1);
        report(&mut v, 20_000, AxisStatus::EMPTY);
        let (t, f) = w.check(State::Active, &v, 30_000, None);
        assert!(
            f && has(&t, |t| matches!(
                t,
                Trigger::E2eErrors { count: 5, limit: 5 }
            )),
            "{t:?}"
        );
        // One window later the errors have aged out.
        report(&mut v, 1_200_000, AxisStatus::EMPTY);
        assert_eq!(w.e2e_errors(1_200_000), 0);
    }

    #[test]
    fn tracking_error_must_persist() {
        let mut w = Watchdog::new(settings(), 0);
        let mut v = view();
        for k in 0..=12u64 {
            let now = k * 10_000;
            report(&mut v, now, AxisStatus::EMPTY);
            let (t, _) = w.check(State::Active, &v, now, Some(0.3));
            let fired = has(&t, |t| matches!(t, Trigger::TrackingError { .. }));
            assert_eq!(fired, now >= 100_000, "at {now} us: {t:?}");
        }
        // Back below the limit: the timer restarts.
        let (_, _) = w.check(State::Active, &v, 130_000, Some(0.1));
        let (t, _) = w.check(State::Active, &v, 140_000, Some(0.3));
        assert!(t.is_empty(), "{t:?}");
    }

    #[test]
    fn valve_fault_bits_fault() {
        let mut w = Watchdog::new(settings(), 0);
        let mut v = view();
        report(&mut v, 0, AxisStatus::EMPTY);
        v.valve_feedback(&valve(Axis::Stick, ValveFaults::SPOOL), Timestamp(0));
        let (t, f) = w.check(State::Active, &v, 1_000, None);
        assert!(f);
        assert!(
            has(&t, |t| matches!(
                t,
                Trigger::ValveFault {
                    axis: Axis::Stick,
                    ..
                }
            )),
            "{t:?}"
        );
        let mut v = view();
        report(&mut v, 0, AxisStatus::VALVE_FAULT);
        let (t, _) = w.check(State::Ready, &v, 1_000, None);
        assert!(
            has(&t, |t| matches!(
                t,
                Trigger::ValveFault {
                    axis: Axis::Swing,
                    ..
                }
            )),
            "{t:?}"
        );
    }

    #[test]
    fn a_clock_that_steps_back_restarts_the_timers_without_a_trigger() {
        let s = settings();
        let persist_us = (s.tracking_error_persist * 1e6) as u64;
        let startup_us = (s.startup_timeout * 1e6) as u64;
        let window_us = (s.e2e_window * 1e6) as u64;
        assert!(persist_us >= 30_000, "{persist_us}");
        let mut w = Watchdog::new(s.clone(), 10_000_000);
        let mut v = view();
        w.add_e2e_errors(10_000_000, 4);
        report(&mut v, 10_000_000, AxisStatus::EMPTY);
        let (t, _) = w.check(State::Active, &v, 10_000_000, Some(0.3));
        assert!(t.is_empty(), "{t:?}");
        // The clock steps back 5 s with the error still above the limit:
        // no trigger before it has persisted from there.
        let back = 5_000_000;
        let mut now = back;
        while now < back + persist_us {
            report(&mut v, now, AxisStatus::EMPTY);
            let (t, _) = w.check(State::Active, &v, now, Some(0.3));
            assert!(t.is_empty(), "at {now} us: {t:?}");
            now += 10_000;
        }
        report(&mut v, now, AxisStatus::EMPTY);
        let (t, _) = w.check(State::Active, &v, now, Some(0.3));
        assert!(
            has(&t, |t| matches!(t, Trigger::TrackingError { .. })),
            "at {now} us: {t:?}"
        );
        // E2E errors counted before the step age out one window after it.
        assert_eq!(w.e2e_errors(now), 4);
        assert_eq!(w.e2e_errors(back + window_us + window_us / 10), 0);
        // The start-up timeout runs from the earlier time.
        let mut w = Watchdog::new(s, 10_000_000);
        let v = view();
        let (t, _) = w.check(State::Init, &v, back, None);
        assert!(t.is_empty(), "{t:?}");
        let (t, f) = w.check(State::Init, &v, back + startup_us + 10_000, None);
        assert!(
            f && has(&t, |t| matches!(t, Trigger::StartupTimeout { .. })),
            "{t:?}"
        );
    }
}
