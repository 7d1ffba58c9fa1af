//! The planner as the cycle loop calls it: [`PanicGuard`] turns a panic in
//! a planning call into that call's [`PlanFailure`] (reason `"panic"`), and
//! answers every later call with a failure without calling the planner.
//!
//! A panic is a defect, in the planner or in the solver's second thread
//! (`plan_threads::SecondCore` resumes its panics on the caller's thread).
//! Unwinding out of the loop would leave the streaming thread running with
//! nobody to hand it motions or to end it. As a failure, it goes through the
//! loop's fallback rule: the last valid plan, made before the panic and
//! checked, may run once, and the next cycle holds. The planner is not called
//! again because a solve that unwound may have left its workspace half-written
//! (its warm-start record, the QP state). That is also why `AssertUnwindSafe`
//! is sound here: nothing the call could have broken is used after it.

use std::any::Any;
use std::panic::{self, AssertUnwindSafe};
use std::time::Instant;

use planner_core::terrain::DefaultTerrain;

use crate::planner::{CyclePlan, CyclePlanner, PlanFailure};

/// The reason a [`PlanFailure`] gives for a planner that panicked.
pub const PANIC_REASON: &str = "panic";

/// Wraps a planner (see the module doc).
pub struct PanicGuard<'p> {
    planner: &'p mut dyn CyclePlanner,
    /// The cycle and the message of the panic, once there was one.
    panicked: Option<(u32, String)>,
}

impl<'p> PanicGuard<'p> {
    /// Guards `planner`.
    pub fn new(planner: &'p mut dyn CyclePlanner) -> Self {
        Self {
            planner,
            panicked: None,
        }
    }

    /// Whether a call has panicked (the planner is not called any more).
    pub fn panicked(&self) -> bool {
        self.panicked.is_some()
    }
}

/// What a joined thread's error says of a `thread` that panicked, with the
/// panic's message: `plant thread panicked: index out of bounds ...`.
pub(crate) fn thread_panicked(thread: &str) -> impl FnOnce(Box<dyn Any + Send>) -> String + '_ {
    move |payload| format!("{thread} thread panicked: {}", message(payload.as_ref()))
}

/// A panic's message: the `&str` or `String` that `panic!` carries.
fn message(payload: &(dyn Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s
    } else {
        "(no message)"
    }
}

impl CyclePlanner for PanicGuard<'_> {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        if let Some((k, why)) = &self.panicked {
            return Err(PlanFailure {
                cycle,
                reason: PANIC_REASON,
                message: format!(
                    "the planner panicked in cycle {k} ({why}) and is not called again"
                ),
                elapsed_us: 0,
            });
        }
        let t0 = Instant::now();
        let planner = &mut *self.planner;
        match panic::catch_unwind(AssertUnwindSafe(|| planner.plan(cycle, terrain, previous))) {
            Ok(result) => result,
            Err(payload) => {
                let why = message(payload.as_ref()).to_string();
                log::error!(target: "runtime::planner", "cycle {cycle}: the planner panicked: {why}");
                let failure = PlanFailure {
                    cycle,
                    reason: PANIC_REASON,
                    message: format!("the planner panicked: {why}"),
                    elapsed_us: t0.elapsed().as_micros() as u64,
                };
                self.panicked = Some((cycle, why));
                Err(failure)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts its calls and panics in the ones `panics` names.
    struct Panics {
        calls: u32,
        panics: fn(u32) -> bool,
    }

    impl CyclePlanner for Panics {
        fn plan(
            &mut self,
            cycle: u32,
            _: &DefaultTerrain,
            _: Option<&CyclePlan>,
        ) -> Result<CyclePlan, PlanFailure> {
            self.calls += 1;
            if (self.panics)(cycle) {
                panic!("cycle {cycle} went wrong");
            }
            Err(PlanFailure {
                cycle,
                reason: "test",
                message: "no plan".into(),
                elapsed_us: 7,
            })
        }
    }

    fn terrain() -> DefaultTerrain {
        let config = excavator_config::Config::load_default().expect("config/");
        let scenario = config
            .scenario("exp1_constraint_satisfaction")
            .expect("scenario");
        DefaultTerrain::new(&scenario.params.terrain).expect("terrain")
    }

    #[test]
    fn a_panic_becomes_the_calls_failure_and_the_planner_is_not_called_again() {
        let ground = terrain();
        let mut inner = Panics {
            calls: 0,
            panics: |cycle| cycle == 1,
        };
        let mut guard = PanicGuard::new(&mut inner);
        // A failure of the planner's own passes through unchanged.
        let first = guard
            .plan(0, &ground, None)
            .expect_err("test planner fails");
        assert_eq!((first.reason, first.elapsed_us), ("test", 7));
        assert!(!guard.panicked());
        let panicked = guard
            .plan(1, &ground, None)
            .expect_err("panic is a failure");
        assert_eq!(panicked.cycle, 1);
        assert_eq!(panicked.reason, PANIC_REASON);
        assert_eq!(panicked.message, "the planner panicked: cycle 1 went wrong");
        assert!(guard.panicked());
        let later = guard.plan(2, &ground, None).expect_err("not called");
        assert_eq!(later.cycle, 2);
        assert_eq!(later.reason, PANIC_REASON);
        assert_eq!(
            later.message,
            "the planner panicked in cycle 1 (cycle 1 went wrong) and is not called again"
        );
        assert_eq!(inner.calls, 2);
    }

    #[test]
    fn a_panic_without_a_message_is_named_as_such() {
        let mut inner = Panics {
            calls: 0,
            panics: |_| true,
        };
        let payload: Box<dyn Any + Send> = Box::new(42_u32);
        assert_eq!(message(payload.as_ref()), "(no message)");
        let mut guard = PanicGuard::new(&mut inner);
        let f = guard.plan(0, &terrain(), None).expect_err("panic");
        assert_eq!(f.message, "the planner panicked: cycle 0 went wrong");
    }

    #[test]
    fn a_thread_panic_reads_with_the_thread_and_its_message() {
        let formatted: Box<dyn Any + Send> = Box::new(String::from("index 7 of 4"));
        assert_eq!(
            thread_panicked("plant")(formatted),
            "plant thread panicked: index 7 of 4"
        );
        let silent: Box<dyn Any + Send> = Box::new(());
        assert_eq!(
            thread_panicked("candump")(silent),
            "candump thread panicked: (no message)"
        );
    }
}
