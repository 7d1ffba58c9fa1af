//! The fallback rule of the cycle loop, on the in-process bus with the
//! simulated machine: a planner that stops producing valid plans gets the
//! last valid plan run again once, then (after that motion has finished)
//! the supervisor holds.

use excavator_config::Config;
use planner_core::terrain::DefaultTerrain;

use crate::cli::run::inproc_session;
use crate::planner::{CyclePlan, CyclePlanner, PlanFailure, SqpPlanner};
use crate::supervisor::State;

/// The real planner for the cycles before `from`, a failure from then on.
struct FailFrom {
    inner: SqpPlanner,
    from: u32,
}

impl CyclePlanner for FailFrom {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        if cycle < self.from {
            return self.inner.plan(cycle, terrain, previous);
        }
        Err(PlanFailure {
            cycle,
            reason: "test",
            message: format!("cycle {cycle}: no plan (test planner)"),
        })
    }
}

#[test]
fn a_second_cycle_without_a_valid_plan_holds_instead_of_rerunning_the_old_one() {
    if cfg!(debug_assertions) {
        // The plant and the SQP must keep up with the wall clock.
        println!("SKIPPED: needs an optimised build (cargo test --release)");
        return;
    }
    let config = Config::load_default().expect("config loads");
    let rt = config.runtime().expect("runtime.toml loads");
    let scenario = config
        .scenario(&rt.planner.scenario)
        .expect("scenario loads");
    let mut hook =
        |inner: SqpPlanner| -> Box<dyn CyclePlanner> { Box::new(FailFrom { inner, from: 1 }) };
    let (session, _plant, _) = inproc_session(
        &config,
        &rt,
        &scenario,
        4,
        false,
        None,
        &mut |_| {},
        Some(&mut hook),
    )
    .expect("session runs");
    let report = &session.cycles;
    // Cycle 0 planned and ran; cycle 1 ran cycle 0's plan again; cycle 2
    // had no plan either, so the supervisor held, the two cold retries
    // failed too, and the loop ended before cycle 3.
    assert_eq!(report.cycles.len(), 3, "{:?}", report.stopped);
    assert!(report.cycles[0].plan.as_ref().is_some_and(|p| p.valid()));
    assert!(report.cycles[0].motion.is_some());
    assert_eq!(report.cycles[1].fallback, Some(0));
    assert!(report.cycles[1].motion.is_some());
    assert_eq!(report.cycles[2].fallback, None);
    assert!(report.cycles[2].motion.is_none());
    // The stop names the trigger: cycle 2's failure, with nothing to fall back on.
    assert_eq!(
        report.stopped.as_deref(),
        Some("supervisor hold: planner failed for cycle 2 (test), no valid plan to fall back on")
    );
    // The hold came after cycle 1's motion (the dump and the return) had
    // finished, not in the middle of it.
    assert!(
        report
            .transitions
            .iter()
            .any(|t| t.to == State::Hold && t.from == State::Ready),
        "{:?}",
        report.transitions
    );
}
