//! The cycle loop on the in-process bus with the simulated machine: the
//! fallback rule (a planner that stops producing valid plans gets the last
//! valid plan run again once, then, after that motion has finished, the
//! supervisor holds), an operator's stop and resume over iceoryx2, after a
//! dig and in one, and a transfer move through the ground refused before
//! anything moves (in cycle 0) or falling back on the last valid plan
//! (later). And the loop against a scripted streaming end (no plant,
//! no bus, no real time): what it hands over for a fallback.

use excavator_config::{Config, RuntimeConfig, Scenario};
use planner_core::terrain::DefaultTerrain;

use std::time::{Duration, Instant};

use crate::cli::run::{apply_prefix, inproc_session, Recording};
use crate::ipc::{operator, supervisor, CommandPayload, Ipc, Publisher, ServiceNames};
use crate::onboard::{PlannerHook, SessionResult};
use crate::planner::{CyclePlan, CyclePlanner, PlanFailure, SqpPlanner};
use crate::plant_thread::PlantRun;
use crate::supervisor::{State, Trigger};

/// The shipped configuration and its scenario; None (the test skips) in a
/// debug build, since the plant and the SQP must keep up with the wall clock.
fn release_setup() -> Option<(Config, RuntimeConfig, Scenario)> {
    if cfg!(debug_assertions) {
        println!("SKIPPED: needs an optimised build (cargo test --release)");
        return None;
    }
    let config = Config::load_default().expect("config loads");
    let rt = config.runtime().expect("runtime.toml loads");
    let scenario = config
        .scenario(&rt.planner.scenario)
        .expect("scenario loads");
    Some((config, rt, scenario))
}

/// An in-process session of `cycles` cycles (`publish`: on iceoryx2)
/// with the real planner wrapped by `hook`.
fn hooked_session(
    config: &Config,
    rt: &RuntimeConfig,
    scenario: &Scenario,
    cycles: u32,
    publish: bool,
    hook: PlannerHook<'_>,
) -> (SessionResult, PlantRun) {
    let (session, plant, _) = inproc_session(
        config,
        rt,
        scenario,
        cycles,
        publish,
        Recording::default(),
        &mut |_| {},
        Some(hook),
    )
    .expect("session runs");
    (session, plant)
}

/// What the test planners return for a cycle they fail.
fn no_plan(cycle: u32) -> PlanFailure {
    PlanFailure {
        cycle,
        reason: "test",
        message: format!("cycle {cycle}: no plan (test planner)"),
        elapsed_us: 0,
    }
}

/// The real planner on the scenario, as a session makes it.
fn sqp_planner(config: &Config, rt: &RuntimeConfig, scenario: &Scenario) -> SqpPlanner {
    SqpPlanner::new(&config.machine, scenario.params.clone(), rt.planner.clone()).expect("planner")
}

/// The real planner, except that its first `failures` calls from cycle
/// `from` on fail.
struct FailCalls {
    inner: SqpPlanner,
    from: u32,
    failures: u32,
}

impl CyclePlanner for FailCalls {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        if cycle >= self.from && self.failures > 0 {
            self.failures -= 1;
            return Err(no_plan(cycle));
        }
        self.inner.plan(cycle, terrain, previous)
    }
}

#[test]
fn a_second_cycle_without_a_valid_plan_holds_instead_of_rerunning_the_old_one() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    let mut hook = |inner: SqpPlanner| -> Box<dyn CyclePlanner> {
        Box::new(FailCalls {
            inner,
            from: 1,
            failures: u32::MAX,
        })
    };
    let (session, _plant) = hooked_session(&config, &rt, &scenario, 4, false, &mut hook);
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

#[test]
fn a_hold_for_want_of_a_plan_resumes_with_a_cold_plan_once_the_planner_recovers() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    // Cycle 1: the warm plan and its cold retry fail, cycle 0's plan runs
    // again; cycle 2: both fail again, the supervisor holds, and the first
    // of the loop's cold replans succeeds.
    let mut hook = |inner: SqpPlanner| -> Box<dyn CyclePlanner> {
        Box::new(FailCalls {
            inner,
            from: 1,
            failures: 4,
        })
    };
    let (session, _plant) = hooked_session(&config, &rt, &scenario, 3, false, &mut hook);
    let report = &session.cycles;
    assert_eq!(report.stopped, None, "{:?}", report.transitions);
    assert_eq!(report.cycles.len(), 3);
    assert_eq!(report.cycles[1].fallback, Some(0));
    let c2 = &report.cycles[2];
    assert!(
        c2.events
            .iter()
            .any(|e| e.contains("recovered with a cold plan (attempt 1)")),
        "{:?}",
        c2.events
    );
    assert!(c2.plan.as_ref().is_some_and(|p| p.valid() && !p.warm));
    assert!(c2.dig.as_ref().is_some_and(|d| d.complete) && c2.area_dug > 0.0);
}

/// As [`release_setup`], on services of this test's own (`tag`), with
/// the operator waited for up to 60 s after a stop.
fn operator_setup(tag: &str) -> Option<(Config, RuntimeConfig, Scenario, ServiceNames)> {
    let (config, mut rt, scenario) = release_setup()?;
    let prefix = format!("excavator-test-{}-{tag}", std::process::id());
    apply_prefix(&mut rt, Some(&prefix));
    rt.cycle.operator_wait = 60.0;
    let names = crate::onboard::service_names(&rt);
    Some((config, rt, scenario, names))
}

/// The operator on a thread of its own: once `excavator/state` shows the
/// hold (within 120 s), a resume with `sequence`; returns how many
/// subscribers got it (0: no hold came).
fn resume_when_held(names: ServiceNames, sequence: u64) -> std::thread::JoinHandle<usize> {
    std::thread::spawn(move || {
        let ipc = Ipc::with_names(names).expect("ipc");
        let states = ipc.state_subscriber().expect("state subscriber");
        let commands = ipc.command_publisher().expect("command publisher");
        let until = Instant::now() + Duration::from_secs(120);
        while Instant::now() < until {
            let s = states
                .receive_timeout(Duration::from_millis(20))
                .expect("state");
            if s.is_some_and(|s| s.supervisor_state == supervisor::HOLD) {
                let delivered = send(&commands, sequence, operator::RESUME);
                // Let the streaming thread take it before the publisher goes.
                std::thread::sleep(Duration::from_millis(100));
                return delivered;
            }
        }
        0
    })
}

/// Publishes one operator command; returns how many subscribers got it.
fn send(commands: &Publisher<CommandPayload>, sequence: u64, command: u32) -> usize {
    let c = CommandPayload {
        sequence,
        command,
        sender_pid: std::process::id(),
    };
    commands.publish(&c).expect("publish")
}

/// The real planner; before planning cycle `at` it sends the operator's
/// stop, so the machine holds right after the dig before it (in the settle,
/// the bucket out of the ground and full), with a garbage command first.
struct StopBefore {
    inner: SqpPlanner,
    at: u32,
    names: ServiceNames,
}

impl CyclePlanner for StopBefore {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        if cycle == self.at {
            let ipc = Ipc::with_names(self.names.clone()).expect("ipc");
            let commands = ipc.command_publisher().expect("command publisher");
            for (sequence, command) in [(1, 99), (2, operator::STOP)] {
                assert_eq!(send(&commands, sequence, command), 1);
            }
            // Let the streaming thread take them before the publisher goes.
            std::thread::sleep(Duration::from_millis(100));
        }
        self.inner.plan(cycle, terrain, previous)
    }
}

#[test]
fn an_operator_stop_after_a_dig_holds_and_a_resume_dumps_and_digs_the_next_cycle() {
    let Some((config, rt, scenario, names)) = operator_setup("operator") else {
        return;
    };
    // The operator: resumes once the state shows the hold.
    let resumer = resume_when_held(names.clone(), 1);
    let stop_names = names.clone();
    let mut hook = move |inner: SqpPlanner| -> Box<dyn CyclePlanner> {
        Box::new(StopBefore {
            inner,
            at: 1,
            names: stop_names.clone(),
        })
    };
    let (session, _plant) = hooked_session(&config, &rt, &scenario, 2, true, &mut hook);
    assert_eq!(
        resumer.join().expect("operator thread"),
        1,
        "resume delivered"
    );
    let report = &session.cycles;
    assert_eq!(report.stopped, None, "{:?}", report.transitions);
    assert_eq!(report.cycles.len(), 2);
    // The operator's stop and resume, in that order, then cycle 1 ran.
    let path: Vec<(State, State, Trigger)> = report
        .transitions
        .iter()
        .map(|t| (t.from, t.to, t.reason))
        .collect();
    let stop = path
        .iter()
        .position(|&(_, to, why)| to == State::Hold && why == Trigger::OperatorStop)
        .unwrap_or_else(|| panic!("no operator stop in {path:?}"));
    assert_eq!(
        path.get(stop + 1).map(|&(from, to, why)| (from, to, why)),
        Some((State::Hold, State::Ready, Trigger::Resume)),
        "{path:?}"
    );
    // Cycle 0's dig was whole before the stop; cycle 1 dug after the move
    // to the dump pose, from the plan it had.
    for c in &report.cycles {
        let dig = c
            .dig
            .as_ref()
            .unwrap_or_else(|| panic!("cycle {} dug nothing", c.cycle));
        assert!(dig.complete, "cycle {} dig cut short", c.cycle);
        assert!(c.area_dug > 0.0, "cycle {}", c.cycle);
    }
    let c1 = &report.cycles[1];
    assert!(c1.plan.as_ref().is_some_and(|p| p.valid()));
    assert!(
        c1.events
            .iter()
            .any(|e| e.contains("resumed after hold: to the dump pose")),
        "{:?}",
        c1.events
    );
    // The unknown command value was counted and changed nothing.
    assert_eq!(
        (
            session.stream.commands_received,
            session.stream.commands_ignored
        ),
        (3, 1)
    );
}

#[test]
fn an_operator_stop_in_a_dig_and_a_resume_retreat_along_the_cut_and_the_next_cycle_digs() {
    let Some((config, rt, scenario, names)) = operator_setup("retreat") else {
        return;
    };
    // The operator: 3 s after the first motion starts (the dig of cycle 0
    // runs from about 1 s to 7 s), a stop; a resume once the state shows
    // the hold (it takes effect when the machine stands).
    let operator = std::thread::spawn(move || {
        let ipc = Ipc::with_names(names).expect("ipc");
        let states = ipc.state_subscriber().expect("state subscriber");
        let commands = ipc.command_publisher().expect("command publisher");
        let until = Instant::now() + Duration::from_secs(120);
        let mut wanted = supervisor::ACTIVE;
        let mut delivered = 0;
        while Instant::now() < until {
            let s = states
                .receive_timeout(Duration::from_millis(20))
                .expect("state");
            if s.is_none_or(|s| s.supervisor_state != wanted) {
                continue;
            }
            if wanted == supervisor::ACTIVE {
                std::thread::sleep(Duration::from_secs(3));
                delivered += send(&commands, 1, operator::STOP);
                wanted = supervisor::HOLD;
            } else {
                delivered += send(&commands, 2, operator::RESUME);
                std::thread::sleep(Duration::from_millis(100));
                break;
            }
        }
        delivered
    });
    let (session, plant, _) = inproc_session(
        &config,
        &rt,
        &scenario,
        2,
        true,
        Recording::default(),
        &mut |_| {},
        None,
    )
    .expect("session runs");
    assert_eq!(
        operator.join().expect("operator thread"),
        2,
        "stop and resume delivered"
    );
    let report = &session.cycles;
    assert_eq!(report.stopped, None, "{:?}", report.transitions);
    assert_eq!(report.cycles.len(), 2);
    let (c0, c1) = (&report.cycles[0], &report.cycles[1]);
    let d0 = c0.dig.as_ref().expect("cycle 0 dug");
    assert!(!d0.complete, "the stop cut dig 0 short: {:?}", c0.events);
    assert!(c0.area_dug > 0.0, "what dig 0 cut is off the terrain");
    assert!(
        c0.events.iter().any(|e| e.contains("back along the cut")),
        "{:?}",
        c0.events
    );
    // The way out went through emptied ground: no second stop (the tip
    // followed within the tracking limit), and cycle 1 dug in full.
    let stops = report
        .transitions
        .iter()
        .filter(|t| t.to.stopping())
        .count();
    assert_eq!(stops, 1, "{:?}", report.transitions);
    let d1 = c1.dig.as_ref().expect("cycle 1 dug");
    assert!(d1.complete && c1.area_dug > 0.0);
    // Planned on the ground the cut-short dig left (warm, or the cheaper
    // cold plan of the comparison).
    assert!(c1.plan.as_ref().is_some_and(|p| p.valid()));
    // The plant closed a work cycle for the cut-short dig and one for cycle 1.
    assert_eq!(plant.cycles.len(), 2, "{:?}", plant.cycles);
}

/// The real planner, with a narrow spoil heap added to the ground of the
/// plans from cycle `from` on, between the dump pose and the entry, `height`
/// m above the dump pose's tip ([`crate::transfer::spoil_heap`]): the dig
/// itself stays as planned, the transfer moves to
/// and from it would hit the heap (the one back to the dump pose does, on
/// the shipped config). After cycle 0 the plan is cycle 0's again (its
/// keypoints, on the heap), so that the geometry does not depend on what
/// the paced plant dug: cycle 0's plan is the same in every run (and a
/// cold plan of a later cycle is cycle 0's too). Every call for cycle
/// `fails_at` fails.
struct SpoilHeap {
    inner: SqpPlanner,
    model: planner_core::model::Model,
    dump: [f64; 4],
    from: u32,
    /// How far the heap's top stands above the dump pose's tip, m.
    height: f64,
    fails_at: Option<u32>,
    /// Cycle 0's plan.
    first: Option<CyclePlan>,
}

impl CyclePlanner for SpoilHeap {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        if self.fails_at == Some(cycle) {
            return Err(no_plan(cycle));
        }
        let mut plan = self.inner.plan(cycle, terrain, previous)?;
        if cycle == 0 && self.first.is_none() {
            self.first = Some(plan.clone());
        }
        if cycle < self.from {
            return Ok(plan);
        }
        if let Some(first) = self.first.as_ref().filter(|_| cycle > 0) {
            plan = CyclePlan {
                cycle,
                terrain: plan.terrain,
                ..first.clone()
            };
        }
        plan.terrain =
            crate::transfer::spoil_heap(&self.model, &self.dump, &plan.keypoints[0], self.height);
        Ok(plan)
    }
}

/// A heap too tall for the lifted moves ([`crate::transfer`]) to clear,
/// m above the dump pose's tip.
const TALL_HEAP: f64 = 6.0;

/// A two-cycle session with the [`SpoilHeap`] planner from cycle `from`;
/// None (the test skips) in a debug build.
fn spoil_heap_session(from: u32) -> Option<(SessionResult, PlantRun)> {
    spoil_heap_session_of(2, from, None)
}

/// [`spoil_heap_session`] of `cycles` cycles, whose planner fails every
/// call for cycle `fails_at`.
fn spoil_heap_session_of(
    cycles: u32,
    from: u32,
    fails_at: Option<u32>,
) -> Option<(SessionResult, PlantRun)> {
    let (config, rt, scenario) = release_setup()?;
    let model = planner_core::model::Model::new(&config.machine).expect("model");
    let dump = rt.cycle.dump_pose;
    let mut hook = |inner: SqpPlanner| -> Box<dyn CyclePlanner> {
        Box::new(SpoilHeap {
            inner,
            model: model.clone(),
            dump,
            from,
            height: TALL_HEAP,
            fails_at,
            first: None,
        })
    };
    Some(hooked_session(
        &config, &rt, &scenario, cycles, false, &mut hook,
    ))
}

#[test]
fn a_transfer_move_through_the_ground_is_rejected_before_anything_moves() {
    let Some((session, plant)) = spoil_heap_session(0) else {
        return;
    };
    let report = &session.cycles;
    assert_eq!(report.cycles.len(), 1, "{:?}", report.stopped);
    let c0 = &report.cycles[0];
    assert!(c0.plan.as_ref().is_some_and(|p| p.valid()));
    assert!(c0.motion.is_none(), "{c0:?}");
    assert!(
        c0.events
            .iter()
            .any(|e| e.starts_with("motion rejected: the move to the")
                && e.contains("would take the bucket")
                && e.contains("into the ground at r = ")),
        "{:?}",
        c0.events
    );
    assert_eq!(
        report.stopped.as_deref(),
        Some("supervisor hold: plan for cycle 0 rejected by the checker (motion), no valid plan to fall back on")
    );
    // Nothing moved: the supervisor never went active, the plant dug nothing.
    assert!(
        !report.transitions.iter().any(|t| t.to == State::Active),
        "{:?}",
        report.transitions
    );
    assert!(plant.cycles.is_empty(), "{:?}", plant.cycles);
}

/// Cycle 1's plan is valid, but its moves would hit a spoil heap: the loop
/// falls back on cycle 0's plan as for a plan that is not valid, checks
/// that plan's moves on the ground as it is now, and runs it; the machine
/// does not hold. Before, a rejected move held the machine whatever the
/// fallback rule offered (a demo run ended so in cycle 4: the cold plan's
/// move to its entry would have taken the heel 0.96 m into the pit's rim).
#[test]
fn a_valid_plan_whose_moves_would_cut_the_ground_falls_back_on_the_last_valid_plan() {
    let Some((session, plant)) = spoil_heap_session(1) else {
        return;
    };
    let report = &session.cycles;
    assert_eq!(report.stopped, None, "{:?}", report.cycles);
    assert_eq!(report.cycles.len(), 2);
    let c1 = &report.cycles[1];
    assert!(c1.plan.as_ref().is_some_and(|p| p.valid()), "{c1:?}");
    assert_eq!(c1.fallback, Some(0));
    assert!(c1.motion.is_some(), "{c1:?}");
    assert!(
        c1.events
            .iter()
            .any(|e| e.starts_with("motion rejected: the move to the")
                && e.contains("into the ground at r = ")),
        "{:?}",
        c1.events
    );
    assert!(
        !report.transitions.iter().any(|t| t.to == State::Hold),
        "{:?}",
        report.transitions
    );
    // The fallback ran over the ground as dug: its dig is recorded.
    assert!(c1.dig.as_ref().is_some_and(|d| d.complete), "{c1:?}");
    assert_eq!(plant.cycles.len(), 2, "{:?}", plant.cycles);
}

/// Cycle 1 has no plan and runs cycle 0's again; cycle 2's plan is valid,
/// but its moves would hit a spoil heap, and there is nothing to fall back
/// on (cycle 1 was the fallback). The hold waits for cycle 1's motion to
/// dump and return, as a hold for want of a plan does, and the loop's cold
/// replans run; theirs hit the heap too, and the loop ends in the hold.
/// Before, the hold came at once and stopped cycle 1's motion on its way
/// to the dump pose with the bucket full, and no cold replan was tried.
#[test]
fn a_valid_plan_whose_moves_cut_the_ground_with_no_fallback_holds_after_the_running_dump() {
    let Some((session, plant)) = spoil_heap_session_of(3, 2, Some(1)) else {
        return;
    };
    let report = &session.cycles;
    assert_eq!(report.cycles.len(), 3, "{:?}", report.stopped);
    let c1 = &report.cycles[1];
    assert_eq!(c1.fallback, Some(0), "{c1:?}");
    assert!(c1.dig.as_ref().is_some_and(|d| d.complete), "{c1:?}");
    let c2 = &report.cycles[2];
    assert!(c2.motion.is_none(), "{c2:?}");
    assert_eq!(c2.fallback, None);
    // The cold replan's plan is the record's, the cycle's first plan it
    // replaced is kept beside it; both were valid, both had their moves
    // rejected.
    assert!(c2.plan.as_ref().is_some_and(|p| p.valid()), "{c2:?}");
    assert!(c2.rejected.as_ref().is_some_and(|p| p.valid()), "{c2:?}");
    let rejected = c2
        .events
        .iter()
        .filter(|e| e.starts_with("motion rejected: the move to the"))
        .count();
    assert_eq!(rejected, 2, "{:?}", c2.events);
    assert!(
        c2.events
            .iter()
            .any(|e| e.starts_with("recovered with a cold plan (attempt 1)")),
        "{:?}",
        c2.events
    );
    assert_eq!(
        report.stopped.as_deref(),
        Some("supervisor hold: plan for cycle 2 rejected by the checker (motion), no valid plan to fall back on")
    );
    // Every hold came with the machine at rest (Ready), none stopped a motion.
    let holds: Vec<_> = report
        .transitions
        .iter()
        .filter(|t| t.to == State::Hold)
        .collect();
    assert_eq!(holds.len(), 2, "{:?}", report.transitions);
    assert!(
        holds.iter().all(|t| t.from == State::Ready),
        "{:?}",
        report.transitions
    );
    assert_eq!(plant.cycles.len(), 2, "{:?}", plant.cycles);
}

/// The real planner, except that every call from cycle 1 on fails; before
/// failing cycle `stop_at` the first time, it has the operator stop the
/// running motion and resume it once the machine holds.
struct StopResumeThenFail {
    inner: SqpPlanner,
    stop_at: u32,
    names: ServiceNames,
    stopped: bool,
}

impl CyclePlanner for StopResumeThenFail {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        if cycle == 0 {
            return self.inner.plan(cycle, terrain, previous);
        }
        if cycle == self.stop_at && !self.stopped {
            self.stopped = true;
            let ipc = Ipc::with_names(self.names.clone()).expect("ipc");
            let states = ipc.state_subscriber().expect("state subscriber");
            let commands = ipc.command_publisher().expect("command publisher");
            assert_eq!(send(&commands, 1, operator::STOP), 1);
            let until = Instant::now() + Duration::from_secs(30);
            let mut wanted = supervisor::HOLD;
            while Instant::now() < until {
                let s = states
                    .receive_timeout(Duration::from_millis(20))
                    .expect("state");
                if s.is_some_and(|s| s.supervisor_state == wanted) {
                    if wanted == supervisor::READY {
                        break;
                    }
                    assert_eq!(send(&commands, 2, operator::RESUME), 1);
                    wanted = supervisor::READY;
                }
            }
            assert_eq!(wanted, supervisor::READY, "the machine never held");
        }
        Err(no_plan(cycle))
    }
}

#[test]
fn a_motion_stopped_and_resumed_while_no_plan_comes_is_dumped_not_waited_for() {
    let Some((config, rt, scenario, names)) = operator_setup("no-plan") else {
        return;
    };
    // Cycle 1 has no plan and runs cycle 0's again; while cycle 2 is
    // planned, that motion is stopped and resumed, and cycle 2 has no plan
    // either. The loop used to wait 600 s for the aborted motion to
    // finish, then end with the bucket still full.
    let mut hook = move |inner: SqpPlanner| -> Box<dyn CyclePlanner> {
        Box::new(StopResumeThenFail {
            inner,
            stop_at: 2,
            names: names.clone(),
            stopped: false,
        })
    };
    let (session, _plant) = hooked_session(&config, &rt, &scenario, 4, true, &mut hook);
    let report = &session.cycles;
    assert_eq!(report.cycles.len(), 3, "{:?}", report.stopped);
    assert_eq!(report.cycles[1].fallback, Some(0));
    let c2 = &report.cycles[2];
    assert!(
        c2.events
            .iter()
            .any(|e| e.contains("resumed after hold: to the dump pose")),
        "{:?}",
        c2.events
    );
    assert_eq!(
        report.stopped.as_deref(),
        Some("supervisor hold: planner failed for cycle 2 (test), no valid plan to fall back on"),
        "{:?}",
        c2.events
    );
}

/// The operator stops the machine while its first plan is made, and that
/// planning fails: the hold is the operator's, not one the loop asked for.
/// `calls` counts the planner calls.
struct StopThenFail {
    inner: SqpPlanner,
    names: ServiceNames,
    calls: std::sync::Arc<std::sync::atomic::AtomicU32>,
}

impl CyclePlanner for StopThenFail {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        if self.calls.fetch_add(1, Ordering::Relaxed) > 0 {
            return self.inner.plan(cycle, terrain, previous);
        }
        let ipc = Ipc::with_names(self.names.clone()).expect("ipc");
        let states = ipc.state_subscriber().expect("state subscriber");
        let commands = ipc.command_publisher().expect("command publisher");
        assert_eq!(send(&commands, 1, operator::STOP), 1);
        let until = Instant::now() + Duration::from_secs(30);
        while Instant::now() < until {
            let s = states
                .receive_timeout(Duration::from_millis(20))
                .expect("state");
            if s.is_some_and(|s| s.supervisor_state == supervisor::HOLD) {
                return Err(no_plan(cycle));
            }
        }
        panic!("the machine never held");
    }
}

#[test]
fn an_operator_stop_while_the_first_plan_fails_is_not_lifted_by_the_loops_cold_replan() {
    let Some((config, mut rt, scenario, names)) = operator_setup("stop-no-plan") else {
        return;
    };
    rt.cycle.operator_wait = 0.0;
    // Before, the loop took the operator's hold for its own: it planned
    // cold, resumed the machine and dug cycle 0.
    let calls: std::sync::Arc<std::sync::atomic::AtomicU32> = std::sync::Arc::default();
    let counted = std::sync::Arc::clone(&calls);
    let mut hook = move |inner: SqpPlanner| -> Box<dyn CyclePlanner> {
        Box::new(StopThenFail {
            inner,
            names: names.clone(),
            calls: counted.clone(),
        })
    };
    let (session, _plant) = hooked_session(&config, &rt, &scenario, 2, true, &mut hook);
    let report = &session.cycles;
    assert_eq!(
        report.stopped.as_deref(),
        Some("supervisor hold: operator stop"),
        "{:?}",
        report.transitions
    );
    assert!(report.cycles[0].motion.is_none(), "cycle 0 was streamed");
    assert!(
        !report
            .transitions
            .iter()
            .any(|t| t.reason == Trigger::Resume),
        "{:?}",
        report.transitions
    );
    assert_eq!(
        calls.load(Ordering::Relaxed),
        1,
        "the loop planned cold in the operator's hold"
    );
}

#[test]
fn an_operator_stop_while_the_first_plan_fails_waits_for_the_operator_then_plans_cold() {
    let Some((config, rt, scenario, names)) = operator_setup("stop-no-plan-resume") else {
        return;
    };
    // The operator resumes once the state shows the hold; the loop then
    // plans cold (no resume of its own: the machine is Ready) and digs.
    let resumer = resume_when_held(names.clone(), 2);
    let calls: std::sync::Arc<std::sync::atomic::AtomicU32> = std::sync::Arc::default();
    let counted = std::sync::Arc::clone(&calls);
    let mut hook = move |inner: SqpPlanner| -> Box<dyn CyclePlanner> {
        Box::new(StopThenFail {
            inner,
            names: names.clone(),
            calls: counted.clone(),
        })
    };
    let (session, _plant) = hooked_session(&config, &rt, &scenario, 1, true, &mut hook);
    assert_eq!(
        resumer.join().expect("operator thread"),
        1,
        "resume delivered"
    );
    let report = &session.cycles;
    assert_eq!(report.stopped, None, "{:?}", report.transitions);
    let resumes = report
        .transitions
        .iter()
        .filter(|t| t.reason == Trigger::Resume)
        .count();
    assert_eq!(resumes, 1, "the operator's only: {:?}", report.transitions);
    assert_eq!(
        calls.load(Ordering::Relaxed),
        2,
        "the failed plan and one cold replan"
    );
    let c0 = &report.cycles[0];
    assert!(c0.plan.as_ref().is_some_and(|p| p.valid()), "{c0:?}");
    assert!(c0.dig.is_some_and(|d| d.complete), "{:?}", c0.events);
}

#[test]
fn the_wait_for_a_controlled_stop_covers_the_slowest_joint() {
    let config = Config::load_default().expect("config loads");
    let limits = config.machine.limits();
    let decel = [1.0, 1.0, 0.05, 1.0];
    let t = crate::cycle::stop_time(&limits, &decel);
    let expected = limits[2].velocity_max / 0.05;
    assert!((t.as_secs_f64() - expected).abs() < 1e-9, "{t:?}");
    // The shipped limits at 0.05 rad/s^2 take longer than the 5 s the
    // loop used to wait.
    assert!(t > Duration::from_secs(5), "{t:?}");
}

// ---------------------------------------------------------------------------
// The loop against a scripted streaming end: no plant, no bus, no real time.
// Each motion handed over "runs" at once and exactly as planned (feedback =
// setpoint), so what the loop hands over, publishes and records can be
// checked to the bit.

use core::sync::atomic::{AtomicBool, Ordering};

use planner_core::params::NJ;

use crate::cycle::{CycleLoop, LoopReport, LoopSettings};
use crate::stream::handover::{DigRecord, Event, Handover, PlanKind, StreamEnd};
use crate::stream::motion::{Motion, Segment, SegmentKind};
use crate::stream::{Dynamics, Shared};
use crate::supervisor::Supervisor;

/// Sampling step of the scripted dig record (the streaming rate), s.
const SCRIPT_DT: f64 = 0.01;

/// What the scripted streaming end was given and did.
#[derive(Debug, Default)]
struct Streamed {
    /// Every motion executed, in order.
    motions: Vec<Motion>,
    /// The ids of the motions aborted ([`StreamScript::abort_first_unseen`]).
    aborted: Vec<u64>,
    /// The dig record it reported per motion with a dig.
    digs: Vec<DigRecord>,
    /// The triggers the loop sent the supervisor.
    triggers: Vec<Trigger>,
}

/// How [`scripted_stream`] departs from executing every motion.
#[derive(Debug, Clone, Copy, Default)]
struct StreamScript {
    /// End after this many motions, as a streaming thread that failed
    /// would (`Shared::streaming_ended`).
    ends_after: Option<usize>,
    /// Abort the first motion in its first segment with an operator stop
    /// and resume at once, the state never showing the hold (a cycle
    /// thread that did not look in those periods).
    abort_first_unseen: bool,
}

/// Plays the streaming thread's part: the supervisor Ready with a pose
/// (`start`), every motion executed at once, its segments started, its
/// dig recorded from the planned tip path at [`SCRIPT_DT`] (what the
/// streaming thread records when the feedback follows the setpoint) and
/// the motion done; runs until `stop`. The loop's triggers go to a real
/// [`Supervisor`] (a planner failure without a fallback holds, a resume
/// leaves the hold at once: the machine is at rest), whose transitions and
/// noted triggers come back as the streaming thread reports them; see
/// [`StreamScript`] for the rest.
fn scripted_stream(
    mut end: StreamEnd<'_>,
    shared: &Shared,
    dynamics: &mut Dynamics,
    start: [f64; NJ],
    stop: &AtomicBool,
    script: StreamScript,
) -> Streamed {
    let mut out = Streamed::default();
    shared.set_pose(&start);
    let mut sup = Supervisor::new();
    sup.handle(Trigger::SelfTestPassed, 0.0);
    shared.state.store(sup.state().code(), Ordering::Release);
    let mut time_s = 0.0;
    let emit = |end: &mut StreamEnd<'_>, e: Event| {
        let mut e = e;
        while let Err(back) = end.events.enqueue(e) {
            if stop.load(Ordering::Acquire) {
                return;
            }
            e = back;
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    loop {
        while let Some(t) = end.control.dequeue() {
            out.triggers.push(t);
            let cycle = t.cycle();
            let outcome = sup.handle(t, time_s);
            let e = Event::of_outcome(outcome, t, time_s, sup.state(), cycle);
            // The event first: the loop takes a stop's events before it
            // judges the state, as the streaming thread queues them.
            emit(&mut end, e);
            shared.state.store(sup.state().code(), Ordering::Release);
        }
        let Some(m) = end.motions.dequeue() else {
            if stop.load(Ordering::Acquire) {
                return out;
            }
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        if script.abort_first_unseen && out.aborted.is_empty() && out.motions.is_empty() {
            let kind = m.segments[0].kind;
            let (motion, cycle) = (m.id, m.cycle);
            let started = Event::SegmentStarted {
                motion,
                cycle,
                index: 0,
                kind,
                time_s,
            };
            emit(&mut end, started);
            for (k, t) in [Trigger::OperatorStop, Trigger::Resume]
                .into_iter()
                .enumerate()
            {
                let outcome = sup.handle(t, time_s);
                emit(
                    &mut end,
                    Event::of_outcome(outcome, t, time_s, sup.state(), None),
                );
                if k == 0 {
                    emit(
                        &mut end,
                        Event::MotionAborted {
                            motion,
                            cycle,
                            time_s,
                        },
                    );
                }
            }
            shared.state.store(sup.state().code(), Ordering::Release);
            out.aborted.push(m.id);
            continue;
        }
        for (index, seg) in m.segments.iter().enumerate() {
            let kind = seg.kind;
            let started = Event::SegmentStarted {
                motion: m.id,
                cycle: m.cycle,
                index,
                kind,
                time_s,
            };
            emit(&mut end, started);
            let length = seg.duration();
            if kind == SegmentKind::Dig {
                let mut d = DigRecord::new(m.id, m.cycle, time_s);
                let n = (length / SCRIPT_DT).ceil() as usize;
                for i in 0..=n {
                    let (q, _, _) = seg
                        .sample((i as f64 * SCRIPT_DT).min(length))
                        .expect("sample");
                    let tip = dynamics.tip(&q).expect("tip");
                    d.record(tip[0].hypot(tip[1]), tip[2], 0.0);
                }
                d.end_s = time_s + length;
                d.complete = true;
                out.digs.push(d);
                emit(&mut end, Event::DigDone(d));
            }
            time_s += length;
        }
        if let Some(last) = m.segments.last() {
            shared.set_pose(&last.last());
        }
        let done = Event::MotionDone {
            motion: m.id,
            cycle: m.cycle,
            time_s,
        };
        emit(&mut end, done);
        out.motions.push(m);
        if script.ends_after == Some(out.motions.len()) {
            shared.streaming_ended.store(true, Ordering::Release);
            return out;
        }
    }
}

/// The loop's settings for `cycles` cycles, as a session makes them.
fn loop_settings(config: &Config, rt: &RuntimeConfig, cycles: u32) -> LoopSettings {
    LoopSettings {
        cycles,
        cycle: rt.cycle.clone(),
        limits: config.machine.limits(),
        linkage: planner_core::linkage::Linkage::new(&config.machine.hydraulics),
        bucket_width: config.machine.bucket_shape.width,
        model: planner_core::model::Model::new(&config.machine).expect("model"),
        ready_timeout: Duration::from_secs_f64(rt.supervisor.startup_timeout + 1.0),
        stop_time: crate::cycle::stop_time(
            &config.machine.limits(),
            &rt.supervisor.stop_deceleration,
        ),
        kept_cycles: crate::cycle::KEPT_CYCLES,
    }
}

/// `cycles` cycles of the loop with `planner` against [`scripted_stream`],
/// starting at the scenario's first keypoint (where the plant starts); also
/// returns every plan the loop published and the planner statistics.
fn scripted_session(
    config: &Config,
    rt: &RuntimeConfig,
    scenario: &Scenario,
    cycles: u32,
    planner: &mut dyn CyclePlanner,
) -> (LoopReport, Streamed, Vec<CyclePlan>, Shared) {
    scripted_session_ending(config, rt, scenario, cycles, planner, None)
}

/// [`scripted_session`] with the scripted streaming end ending after
/// `ends_after` motions (see [`scripted_stream`]).
fn scripted_session_ending(
    config: &Config,
    rt: &RuntimeConfig,
    scenario: &Scenario,
    cycles: u32,
    planner: &mut dyn CyclePlanner,
    ends_after: Option<usize>,
) -> (LoopReport, Streamed, Vec<CyclePlan>, Shared) {
    let settings = loop_settings(config, rt, cycles);
    let script = StreamScript {
        ends_after,
        ..StreamScript::default()
    };
    scripted_session_with(config, scenario, settings, planner, script)
}

/// [`scripted_session_ending`] with the loop's `settings`.
fn scripted_session_with(
    config: &Config,
    scenario: &Scenario,
    settings: LoopSettings,
    planner: &mut dyn CyclePlanner,
    script: StreamScript,
) -> (LoopReport, Streamed, Vec<CyclePlan>, Shared) {
    let terrain = DefaultTerrain::new(&scenario.params.terrain).expect("terrain");
    let start = scenario.params.initial_keypoints[0];
    let mut dynamics = Dynamics::new(&config.machine, scenario.params.soil).expect("dynamics");
    let shared = Shared::default();
    let stop = AtomicBool::new(false);
    let mut handover = Handover::new();
    let (mut cycle_end, stream_end) = handover.split();
    let mut published = Vec::new();
    let (report, streamed) = std::thread::scope(|s| {
        let h =
            s.spawn(|| scripted_stream(stream_end, &shared, &mut dynamics, start, &stop, script));
        let wait = |d: Duration| {
            std::thread::sleep(d);
            true
        };
        let mut publish = |p: &CyclePlan| published.push(p.clone());
        let mut progress = |_: &str| {};
        let report = CycleLoop::new(
            &mut cycle_end,
            &shared,
            settings,
            terrain,
            &wait,
            &mut publish,
            &mut progress,
        )
        .run(planner);
        stop.store(true, Ordering::Release);
        (report, h.join().expect("scripted stream"))
    });
    (report, streamed, published, shared)
}

/// The real planner's first plan, returned again for every later cycle
/// (on that cycle's ground): a loop that never holds.
struct Replay {
    inner: SqpPlanner,
    first: Option<CyclePlan>,
}

impl CyclePlanner for Replay {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        match &self.first {
            Some(p) => Ok(CyclePlan {
                cycle,
                terrain: *terrain,
                ..p.clone()
            }),
            None => {
                let p = self.inner.plan(cycle, terrain, previous)?;
                self.first = Some(p.clone());
                Ok(p)
            }
        }
    }
}

/// A run until stopped must not hold every cycle's record (plans, ground,
/// dig) for good: the report keeps the latest, and sums up the rest.
#[test]
fn the_report_keeps_the_latest_cycles_and_sums_up_the_earlier_ones() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    let mut planner = Replay {
        inner: sqp_planner(&config, &rt, &scenario),
        first: None,
    };
    let settings = LoopSettings {
        kept_cycles: 2,
        ..loop_settings(&config, &rt, 5)
    };
    let (report, streamed, published, _) = scripted_session_with(
        &config,
        &scenario,
        settings,
        &mut planner,
        StreamScript::default(),
    );
    assert_eq!(report.stopped, None, "{:?}", report.cycles);
    assert_eq!(published.len(), 5);
    let kept: Vec<u32> = report.cycles.iter().map(|c| c.cycle).collect();
    assert_eq!(kept, [3, 4]);
    assert!(report.cycles.iter().all(|c| c.dig.is_some()));
    let e = report.earlier;
    assert_eq!((e.count, e.dug, e.transitions), (3, 3, 0), "{e:?}");
    assert_eq!(streamed.digs.len(), 5);
    // Cycle 0 dug the ground the later ones dig again through the air.
    assert!(e.area_dug > 0.1, "{e:?}");
}

/// A scripted two-cycle session in which cycle 0 plans and digs and
/// cycle 1 has no plan and runs cycle 0's again, on the ground cycle 0 has
/// dug; checked to have ended without a stop, with cycle 1 a fallback to
/// cycle 0 and two motions streamed.
struct FallbackRun {
    config: Config,
    scenario: Scenario,
    report: LoopReport,
    /// Cycle 0's plan.
    plan: CyclePlan,
    /// The motions streamed: cycle 0's own, then cycle 1's fallback.
    own: Motion,
    fallback: Motion,
    /// The dig records the streaming end reported.
    digs: Vec<DigRecord>,
}

/// Runs [`FallbackRun`]'s session; None (the test skips) in a debug build.
fn fallback_session() -> Option<FallbackRun> {
    let (config, rt, scenario) = release_setup()?;
    let mut planner = FailCalls {
        inner: sqp_planner(&config, &rt, &scenario),
        from: 1,
        failures: u32::MAX,
    };
    let (report, streamed, _, _) = scripted_session(&config, &rt, &scenario, 2, &mut planner);
    assert_eq!(report.stopped, None, "{:?}", report.cycles);
    let plan = report.cycles[0].plan.clone().expect("cycle 0 planned");
    assert_eq!(report.cycles[1].fallback, Some(0));
    let [own, fallback] =
        <[Motion; 2]>::try_from(streamed.motions).unwrap_or_else(|m| panic!("{} motions", m.len()));
    Some(FallbackRun {
        config,
        scenario,
        report,
        plan,
        own,
        fallback,
        digs: streamed.digs,
    })
}

/// `m`'s dig segment.
fn dig_segment(m: &Motion) -> Segment {
    m.segments
        .iter()
        .find(|s| s.kind == SegmentKind::Dig)
        .cloned()
        .expect("a dig segment")
}

/// The machine's model and bucket soil, as the session evaluates them.
fn model_and_soil(
    config: &Config,
    scenario: &Scenario,
) -> (
    planner_core::model::Model,
    planner_core::soil::SoilModel,
    planner_core::soil::DefaultBucketElements,
) {
    let model = planner_core::model::Model::new(&config.machine).expect("model");
    let (soil, elements) = planner_core::soil::bucket_soil(
        &config.machine,
        scenario.params.soil,
        planner_core::params::SoilSmoothing::default(),
    )
    .expect("soil");
    (model, soil, elements)
}

#[test]
fn a_fallback_streams_the_feed_forward_of_the_ground_it_digs_not_the_one_it_was_planned_on() {
    let Some(FallbackRun {
        config,
        scenario,
        plan,
        own,
        fallback,
        digs,
        ..
    }) = fallback_session()
    else {
        return;
    };
    let (own, fallback) = (&own, &fallback);
    assert!(plan.valid(), "{plan:?}");
    assert_eq!((own.cycle, fallback.cycle), (0, 1));

    // The ground cycle 1 digs: cycle 0's, lowered by what cycle 0 dug
    // (as the loop lowers its copy).
    let mut ground = plan.terrain;
    let mut tracker = hil_sim::dig::DigTracker::default();
    for [r, z] in digs[0].path() {
        tracker.record(&plan.terrain, r, z);
    }
    let cut = tracker
        .finish(&mut ground, config.machine.bucket_shape.width)
        .expect("lowered");
    assert!(cut.area > 0.05, "cycle 0 dug {} m^2", cut.area);
    assert_eq!(
        own.terrain, plan.terrain,
        "cycle 0 digs the ground it planned on"
    );
    assert_eq!(
        fallback.terrain, ground,
        "the fallback's feed-forward must see the ground as dug"
    );

    // What the streaming thread sends with each dig setpoint, against a
    // fresh evaluation on either ground.
    let (dig_own, dig_fallback) = (dig_segment(own), dig_segment(fallback));
    let mut streamer = Dynamics::new(&config.machine, scenario.params.soil).expect("dynamics");
    let (model, soil, elements) = model_and_soil(&config, &scenario);
    let mut data = planner_core::model::Data::new(&model);
    let on = |surface| planner_core::soil_dynamics::SoilContext {
        soil: &soil,
        surface,
        elements: &elements,
    };
    let (now, then) = (on(&ground), on(&plan.terrain));
    let length = dig_fallback.duration();
    assert_eq!(length, dig_own.duration());
    let n = (length / SCRIPT_DT) as usize;
    let (mut soil_now, mut soil_then, mut different) = (0.0, 0.0, 0);
    for i in 0..=n {
        let t = (i as f64 * SCRIPT_DT).min(length);
        let (q, qd, qdd) = dig_fallback.sample(t).expect("sample");
        assert_eq!(
            dig_own.sample(t).expect("sample"),
            (q, qd, qdd),
            "the same dig"
        );
        let streamed_own = streamer.torque(Some(own), &q, &qd, &qdd);
        let streamed_fallback = streamer.torque(Some(fallback), &q, &qd, &qdd);
        let mut fresh = |ctx| {
            planner_core::soil_dynamics::rnea_with_soil(&model, &mut data, ctx, &q, &qd, &qdd)
                .expect("dynamics")
        };
        let (tau_now, load_now) = fresh(&now);
        let (tau_then, load_then) = fresh(&then);
        assert_eq!(streamed_fallback, tau_now, "t = {t} s into the dig");
        assert_eq!(streamed_own, tau_then, "t = {t} s into the dig");
        different += usize::from(tau_now != tau_then);
        soil_now += load_now.base.f.norm();
        soil_then += load_then.base.f.norm();
    }
    println!(
        "soil force summed over {} dig samples: {soil_then:.4e} N on the planned ground, {soil_now:.4e} N on the dug one; {different} samples differ",
        n + 1
    );
    assert!(different > n / 2, "{different} of {} samples differ", n + 1);
    assert!(
        soil_now < 0.5 * soil_then,
        "soil force {soil_now:.4e} N on the dug ground vs {soil_then:.4e} N planned"
    );
}

#[test]
fn a_fallbacks_dig_is_judged_and_drawn_on_the_ground_it_ran_over() {
    // As above: cycle 1 runs cycle 0's plan again on the ground cycle 0 dug.
    let Some(FallbackRun {
        config,
        scenario,
        report,
        plan,
        own,
        fallback,
        ..
    }) = fallback_session()
    else {
        return;
    };
    let fallback = &fallback;
    // The record keeps the ground each motion carried.
    assert_eq!(report.cycles[0].ground, Some(own.terrain));
    assert_eq!(report.cycles[1].ground, Some(fallback.terrain));
    assert_ne!(fallback.terrain, plan.terrain, "cycle 0 dug nothing");

    // A plant that does exactly what it was sent: the fallback's dig, with
    // the feed-forward torque the streaming thread evaluates for it (the
    // soil as dug), sampled at the streaming rate.
    let dig = report.cycles[1].dig.expect("cycle 1 dug");
    let segment = dig_segment(fallback);
    let mut streamer = Dynamics::new(&config.machine, scenario.params.soil).expect("dynamics");
    let length = segment.duration();
    let samples: Vec<crate::plant_thread::PlantSample> = (0..=(length / SCRIPT_DT) as usize)
        .map(|i| {
            let t = (i as f64 * SCRIPT_DT).min(length);
            let (q, qd, qdd) = segment.sample(t).expect("sample");
            let tip = streamer.tip(&q).expect("tip");
            crate::plant_thread::PlantSample {
                t_ns: ((dig.start_s + t) * 1e9).round() as u64,
                q,
                tau: streamer.torque(Some(fallback), &q, &qd, &qdd),
                tip: [tip[0].hypot(tip[1]), tip[2]],
            }
        })
        .collect();
    let (model, soil, elements) = model_and_soil(&config, &scenario);
    let executed = crate::evaluate::executed_plan(&report.cycles, 1).expect("executed");
    assert_eq!(executed.cycle, 0, "cycle 1 ran cycle 0's plan");
    let tracking =
        crate::evaluate::cycle_tracking(&report.cycles, 1, 0, &samples, &model, &soil, &elements)
            .expect("samples in the dig");
    // Against the plan's own (undug) ground the same plant is far off:
    // what the demo reported for a fallback before.
    let on_planned = crate::evaluate::dig_tracking(
        executed,
        &plan.terrain,
        &dig,
        0,
        &samples,
        &model,
        &soil,
        &elements,
    )
    .expect("samples in the dig");
    println!(
        "fallback torque NRMS on the ground it ran over {:?}, on its plan's ground {:?}",
        tracking.torque_nrms, on_planned.torque_nrms
    );
    assert!(tracking.tip_rms < 1e-6, "tip RMS {} m", tracking.tip_rms);
    assert!(
        tracking.torque_nrms.iter().all(|&x| x < 1e-3),
        "torque NRMS {:?} for a plant that did what it was sent",
        tracking.torque_nrms
    );
    assert!(
        on_planned.torque_nrms.iter().any(|&x| x > 0.05),
        "the grounds give the same torques: {:?}",
        on_planned.torque_nrms
    );

    // The terrain figure draws the fallback over that ground too.
    let mut data = planner_core::model::Data::new(&model);
    let curves = crate::figures::CycleCurves::of(
        1,
        executed,
        report.cycles[1].ground.as_ref().expect("ground"),
        &tracking,
        &model,
        &mut data,
    );
    let profile = |t: &DefaultTerrain| -> Vec<(f64, f64)> {
        t.points().iter().map(|p| (p[0], p[1])).collect()
    };
    assert_eq!(curves.terrain, profile(&fallback.terrain));
    assert_ne!(curves.terrain, profile(&plan.terrain));
    assert_eq!(curves.executed.len(), tracking.report.samples.len());
}

/// How long the scripted warm attempts of the cold-retry test take, us.
const WARM_US: u64 = 40_000;
/// How long its cold retries take, us.
const COLD_US: u64 = 7_000;

#[test]
fn a_cold_retry_counts_the_failed_warm_attempts_time_also_when_it_was_an_error() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    let inner = sqp_planner(&config, &rt, &scenario);
    // Cycle 0: the real plan. After that every warm attempt ends after
    // WARM_US, with an `Err` in cycle 1 and a plan that is not feasible in
    // cycle 2; the cold retry is cycle 0's plan again in COLD_US.
    use Step::*;
    let mut planner = Steps {
        inner,
        first: None,
        steps: [
            Real,
            Fail(WARM_US),
            Valid(COLD_US),
            Invalid(WARM_US),
            Valid(COLD_US),
        ]
        .into(),
    };
    let (report, _, published, shared) = scripted_session(&config, &rt, &scenario, 3, &mut planner);
    assert_eq!(report.stopped, None, "{:?}", report.cycles);
    let times: Vec<u64> = report
        .cycles
        .iter()
        .map(|c| c.plan.as_ref().expect("a plan").plan_time_us)
        .collect();
    // Cycle 1's warm attempt failed (Err), cycle 2's ended infeasible: both
    // retries took the warm attempt's time and their own.
    for k in [1, 2] {
        let c = &report.cycles[k];
        assert!(c.retry.is_some(), "cycle {k}: {c:?}");
        assert_eq!(times[k], WARM_US + COLD_US, "cycle {k}: {:?}", c.retry);
    }
    assert!(report.cycles[1]
        .retry
        .as_deref()
        .is_some_and(|r| r.starts_with("warm start failed")));
    // The published plans are the recorded ones, times and all.
    let published_times: Vec<u64> = published.iter().map(|p| p.plan_time_us).collect();
    assert_eq!(published_times, times);
    // The status service's figures: cycle 0's cold plan, and the two
    // retries apart from it with both attempts' time.
    assert_eq!(shared.planner.get(PlanKind::Cold), (1, [times[0]; 3]));
    assert_eq!(
        shared.planner.get(PlanKind::Retried),
        (2, [WARM_US + COLD_US; 3])
    );
    assert_eq!(
        shared.planner.get(PlanKind::Warm).0,
        0,
        "no warm plan was kept"
    );
}

/// One planner call of [`Steps`]: the real planner, or cycle 0's plan again
/// (on the ground asked for) after this many us, failed, not valid or valid.
#[derive(Debug, Clone, Copy)]
enum Step {
    Real,
    Fail(u64),
    Invalid(u64),
    Valid(u64),
}

/// Answers the planner calls in order with `steps` (fails when they run
/// out); the first step must be [`Step::Real`], whose plan the others
/// repeat.
struct Steps {
    inner: SqpPlanner,
    first: Option<CyclePlan>,
    steps: std::collections::VecDeque<Step>,
}

impl CyclePlanner for Steps {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        let step = self.steps.pop_front().unwrap_or(Step::Fail(0));
        let first = match (step, self.first.clone()) {
            (Step::Real, _) => {
                let p = self.inner.plan(cycle, terrain, previous)?;
                self.first = Some(p.clone());
                return Ok(p);
            }
            (_, Some(first)) => first,
            (_, None) => return Err(no_plan(cycle)),
        };
        let again = |us, feasible: bool| CyclePlan {
            cycle,
            warm: previous.is_some(),
            terrain: *terrain,
            alternative: None,
            feasible,
            violated: (!feasible).then_some("swept_volume"),
            plan_time_us: us,
            ..first.clone()
        };
        match step {
            Step::Real => Err(no_plan(cycle)),
            Step::Fail(us) => Err(PlanFailure {
                elapsed_us: us,
                ..no_plan(cycle)
            }),
            Step::Invalid(us) => Ok(again(us, false)),
            Step::Valid(us) => Ok(again(us, true)),
        }
    }
}

/// [`scripted_session`] of `cycles` cycles with the real planner answering
/// in the order of `steps` (see [`Steps`]), each of which must be asked
/// for: the loop's report, the published plans and the shared figures.
fn steps_session(
    config: &Config,
    rt: &RuntimeConfig,
    scenario: &Scenario,
    cycles: u32,
    steps: &[Step],
) -> (LoopReport, Vec<CyclePlan>, Shared) {
    let mut planner = Steps {
        inner: sqp_planner(config, rt, scenario),
        first: None,
        steps: steps.iter().copied().collect(),
    };
    let (report, _, published, shared) =
        scripted_session(config, rt, scenario, cycles, &mut planner);
    assert!(planner.steps.is_empty(), "{:?} not asked", planner.steps);
    (report, published, shared)
}

#[test]
fn the_cold_replans_in_a_hold_count_the_failed_attempts_time_and_publish_only_the_outcome() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    use Step::*;
    let (warm, cold) = (Fail(40_000), Fail(5_000));
    // Cycle 0 plans; cycles 1, 3 and 5 run the last valid plan again;
    // cycles 2, 4 and 6 have none either and hold, and the loop replans
    // cold twice: an error then a valid plan (2), a plan that is not
    // valid then a valid one (4), an error then a plan that is not valid
    // (6: the loop ends).
    let steps = [
        vec![Real],
        vec![warm, cold],
        vec![warm, cold, Fail(30_000), Valid(7_000)],
        vec![warm, cold],
        vec![warm, cold, Invalid(30_000), Valid(7_000)],
        vec![warm, cold],
        vec![warm, cold, Fail(30_000), Invalid(20_000)],
    ];
    let (report, published, shared) = steps_session(&config, &rt, &scenario, 7, &steps.concat());
    assert_eq!(report.cycles.len(), 7, "{:?}", report.stopped);
    assert!(
        report
            .stopped
            .as_deref()
            .is_some_and(|s| s.starts_with("supervisor hold: planner failed for cycle 6")),
        "{:?}",
        report.stopped
    );
    for k in [1, 3, 5] {
        assert!(report.cycles[k].fallback.is_some(), "cycle {k}");
    }
    // The recovered plans: both attempts' time, the failed one's included.
    for k in [2, 4] {
        let c = &report.cycles[k];
        let p = c.plan.as_ref().expect("recovered");
        assert!(p.valid() && !p.warm, "cycle {k}: {p:?}");
        assert_eq!(p.plan_time_us, 37_000, "cycle {k}: {:?}", c.events);
        assert!(
            c.events
                .iter()
                .any(|e| e.contains("recovered with a cold plan (attempt 2)")),
            "cycle {k}: {:?}",
            c.events
        );
        assert!(c.dig.is_some_and(|d| d.complete), "cycle {k}");
    }
    // Published: cycle 0's plan, the two recoveries and cycle 6's last
    // attempt (not valid, both attempts' time); not cycle 4's first
    // attempt, which the second one's time counts.
    let got: Vec<(u32, bool, u64)> = published
        .iter()
        .map(|p| (p.cycle, p.valid(), p.plan_time_us))
        .collect();
    let first = report.cycles[0]
        .plan
        .as_ref()
        .expect("cycle 0")
        .plan_time_us;
    assert_eq!(
        got,
        [
            (0, true, first),
            (2, true, 37_000),
            (4, true, 37_000),
            (6, false, 50_000)
        ]
    );
    // The status service counts the same four: cycle 0's cold plan, and
    // the three second attempts as retries.
    assert_eq!(shared.planner.get(PlanKind::Cold), (1, [first; 3]));
    let mean = (37_000 + 37_000 + 50_000) / 3;
    assert_eq!(
        shared.planner.get(PlanKind::Retried),
        (3, [50_000, mean, 50_000])
    );
    assert!(report.cycles[6]
        .events
        .iter()
        .any(|e| e.contains("cold replan 2 not valid") && e.contains("50.0 ms in all")));

    // The failed plannings before each fallback and hold (warm and cold
    // retry, 45 ms) are in the record and the JSON row: as the cycle's
    // planning time when no plan came, beside the plan a recovery found.
    let row = |k: usize| crate::cli::run::cycle_row(&report.cycles[k]);
    let ms = |v: &serde_json::Value, field: &str| v[field].as_f64();
    for k in 1..=6 {
        let f = report.cycles[k].failure.as_ref().expect("a failure");
        assert_eq!(f.elapsed_us, 45_000, "cycle {k}: {f:?}");
        let r = row(k);
        assert_eq!(ms(&r, "failure_time_ms"), Some(45.0), "cycle {k}: {r}");
        assert_eq!(r["failure"].as_str(), Some(f.message.as_str()));
        let planned = if k == 2 || k == 4 { 37.0 } else { 45.0 };
        assert_eq!(ms(&r, "plan_time_ms"), Some(planned), "cycle {k}: {r}");
    }
    let r0 = row(0);
    assert!(
        r0["failure_time_ms"].is_null() && r0["failure"].is_null(),
        "{r0}"
    );
    assert_eq!(ms(&r0, "plan_time_ms"), Some(first as f64 * 1e-3));
}

#[test]
fn a_hold_after_a_plan_that_was_not_valid_keeps_that_plan_beside_the_recovered_one() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    use Step::*;
    // Cycle 1 runs cycle 0's plan again; cycle 2's warm plan and its cold
    // retry are not valid, the supervisor holds and the loop's first cold
    // replan is valid.
    let steps = [
        vec![Real],
        vec![Fail(40_000), Fail(5_000)],
        vec![Invalid(40_000), Invalid(5_000), Valid(7_000)],
    ];
    let (report, published, shared) = steps_session(&config, &rt, &scenario, 3, &steps.concat());
    assert_eq!(report.stopped, None, "{:?}", report.cycles);
    let c2 = &report.cycles[2];
    let p = c2.plan.as_ref().expect("recovered");
    assert!(p.valid() && p.plan_time_us == 7_000, "{p:?}");
    let r = c2.rejected.as_ref().expect("the plan the hold replaced");
    assert!(!r.valid() && r.plan_time_us == 45_000, "{r:?}");
    assert!(report.cycles[..2].iter().all(|c| c.rejected.is_none()));
    // Both were published, the rejected one first.
    let got: Vec<(u32, bool, u64)> = published
        .iter()
        .skip(1)
        .map(|p| (p.cycle, p.valid(), p.plan_time_us))
        .collect();
    assert_eq!(got, [(2, false, 45_000), (2, true, 7_000)]);
    let row = crate::cli::run::cycle_row(c2);
    let rejected = &row["rejected_plan"];
    assert_eq!(rejected["plan_time_ms"].as_f64(), Some(45.0), "{row}");
    assert_eq!(rejected["feasible"].as_bool(), Some(false), "{row}");
    assert_eq!(rejected["violated_family"].as_str(), Some("swept_volume"));
    assert_eq!(row["plan_time_ms"].as_f64(), Some(7.0), "{row}");
    assert!(crate::cli::run::cycle_row(&report.cycles[1])["rejected_plan"].is_null());
    // In the status service's figures the hold's first cold replan is a
    // cold plan like cycle 0's, the warm start's cold retry a retry.
    let first = report.cycles[0]
        .plan
        .as_ref()
        .expect("cycle 0")
        .plan_time_us;
    assert_eq!(
        shared.planner.get(PlanKind::Cold),
        (2, [7_000, (first + 7_000) / 2, first.max(7_000)])
    );
    assert_eq!(shared.planner.get(PlanKind::Retried), (1, [45_000; 3]));
}

// ---------------------------------------------------------------------------
// The loop on the real streaming thread, against the scripted valve
// controllers of the streaming tests (they echo the setpoints as feedback,
// and report fault bits on cue).

use std::sync::Mutex;

use crate::stream::tests::Script;

/// The real planner for cycle 0; no plan after that. Before failing cycle
/// 1 the first time (it is asked right after dig 0 ended, while motion 0
/// settles), it waits until motion 0 has left the dig's last pose for the
/// dump pose, has the stick's valve report a fault, and waits for the
/// supervisor's Fault.
struct FaultInTheDump<'a> {
    inner: SqpPlanner,
    script: &'a Mutex<Script>,
    shared: &'a Shared,
    injected: bool,
}

impl CyclePlanner for FaultInTheDump<'_> {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        if cycle == 0 {
            return self.inner.plan(cycle, terrain, previous);
        }
        let last = previous.and_then(|p| p.keypoints.last().copied());
        let (Some(last), false) = (last, self.injected) else {
            return Err(no_plan(cycle));
        };
        self.injected = true;
        let until = Instant::now() + Duration::from_secs(10);
        let away = |q: [f64; NJ]| (0..NJ).any(|j| (q[j] - last[j]).abs() > 0.02);
        while !self.shared.pose().is_some_and(away) {
            assert!(Instant::now() < until, "motion 0 never left the dig's end");
            std::thread::sleep(Duration::from_millis(5));
        }
        self.script.lock().expect("script").valve_faults = 0x01;
        let until = Instant::now() + Duration::from_secs(2);
        while self.shared.state.load(Ordering::Acquire) != State::Fault.code() {
            assert!(Instant::now() < until, "no fault");
            std::thread::sleep(Duration::from_millis(5));
        }
        Err(no_plan(cycle))
    }
}

#[test]
fn a_fault_in_the_dump_of_cycle_0_is_filed_under_cycle_0_though_cycle_1_is_planned() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    let env = crate::stream::tests::env();
    let inner = sqp_planner(&config, &rt, &scenario);
    let terrain = DefaultTerrain::new(&scenario.params.terrain).expect("terrain");
    let out = crate::stream::tests::run_loop(&env, |c| {
        let mut planner = FaultInTheDump {
            inner,
            script: c.script,
            shared: c.shared,
            injected: false,
        };
        let wait = |d: Duration| {
            std::thread::sleep(d);
            true
        };
        let mut publish = |_: &CyclePlan| {};
        let mut progress = |_: &str| {};
        CycleLoop::new(
            c.cycle,
            c.shared,
            loop_settings(&config, &rt, 2),
            terrain,
            &wait,
            &mut publish,
            &mut progress,
        )
        .run(&mut planner)
    });
    let report = out.result;
    assert_eq!(report.cycles.len(), 2, "{:?}", report.stopped);
    assert!(
        report
            .stopped
            .as_deref()
            .is_some_and(|s| s.starts_with("supervisor fault: valve fault")),
        "{:?}",
        report.stopped
    );
    // The fault came after dig 0, in the move to the dump pose.
    let dig = report.cycles[0].dig.expect("dig 0");
    assert!(dig.complete);
    let fault = report
        .transitions
        .iter()
        .find(|t| t.to == State::Fault)
        .expect("a fault");
    assert!(fault.time_s > dig.end_s, "{fault:?} vs {dig:?}");
    // Filed under the cycle whose motion it stopped, not the one being
    // planned when it came.
    let (c0, c1) = (&report.cycles[0].events, &report.cycles[1].events);
    let is_fault = |e: &String| e.contains("-> fault (valve fault");
    assert!(c0.iter().any(is_fault), "cycle 0: {c0:?}; cycle 1: {c1:?}");
    assert!(
        c0.iter().any(|e| e.ends_with("motion aborted")),
        "cycle 0: {c0:?}"
    );
    assert!(!c1.iter().any(is_fault), "cycle 1: {c1:?}");
    // Cycle 1's own: its planner failure (the machine already faulted).
    // The last valid plan was offered, but in Fault it does not run next:
    // the loop ended here (no operator wait), and would have run it only
    // after a reset.
    let failure = c1
        .iter()
        .find(|e| e.contains("noted: planner failed for cycle 1"))
        .unwrap_or_else(|| panic!("cycle 1: {c1:?}"));
    assert!(
        failure.ends_with(
            "noted: planner failed for cycle 1 (test), the machine stays stopped in fault: the last valid plan can run only after a reset"
        ),
        "{failure}"
    );
    assert!(report.cycles[1].fallback.is_some() && report.cycles[1].motion.is_none());
    assert!(!c0.iter().any(|e| e.contains("cycle 1")), "cycle 0: {c0:?}");
    assert!(
        !c1.iter().any(|e| e.ends_with("motion aborted")),
        "cycle 1: {c1:?}"
    );
}

/// The real planner, except that it panics in cycle `from` and after;
/// counts its calls.
struct PanicsFrom {
    inner: SqpPlanner,
    from: u32,
    calls: u32,
}

impl CyclePlanner for PanicsFrom {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        self.calls += 1;
        if cycle >= self.from {
            panic!("planner defect in cycle {cycle}");
        }
        self.inner.plan(cycle, terrain, previous)
    }
}

/// Runs `f` on a thread of its own and waits up to `limit` for it: a loop
/// that hangs fails the test instead of hanging it.
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (done, ended) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = done.send(f());
    });
    ended
        .recv_timeout(limit)
        .unwrap_or_else(|e| panic!("not ended within {limit:?}: {e}"))
}

#[test]
fn a_planner_that_panics_falls_back_once_then_holds_and_is_not_called_again() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    let (report, motions, triggers, calls) = within(Duration::from_secs(300), move || {
        let mut planner = PanicsFrom {
            inner: sqp_planner(&config, &rt, &scenario),
            from: 1,
            calls: 0,
        };
        let (report, streamed, _, _) = scripted_session(&config, &rt, &scenario, 4, &mut planner);
        (
            report,
            streamed.motions.len(),
            streamed.triggers,
            planner.calls,
        )
    });
    // Cycle 0's plan, and cycle 1's warm replan, which panicked: no cold
    // retry, no cold replans in the hold.
    assert_eq!(calls, 2);
    assert_eq!(report.cycles.len(), 3, "{:?}", report.stopped);
    let c1 = &report.cycles[1];
    let f1 = c1.failure.as_ref().expect("cycle 1 failed");
    assert_eq!(f1.reason, "panic");
    assert_eq!(
        f1.message,
        "the planner panicked: planner defect in cycle 1"
    );
    assert_eq!(c1.retry, None);
    // Cycle 0's plan, made and checked before the panic, ran once more.
    assert_eq!(c1.fallback, Some(0));
    assert!(c1.dig.as_ref().is_some_and(|d| d.complete));
    assert!(triggers.contains(&Trigger::PlannerFailure {
        cycle: 1,
        reason: "panic",
        fallback: true
    }));
    let c2 = &report.cycles[2];
    let f2 = c2.failure.as_ref().expect("cycle 2 failed");
    assert!(
        f2.message.ends_with("and is not called again"),
        "{}",
        f2.message
    );
    assert_eq!((c2.fallback, c2.motion), (None, None));
    assert_eq!(motions, 2);
    assert_eq!(
        report.stopped.as_deref(),
        Some("supervisor hold: planner failed for cycle 2 (panic), no valid plan to fall back on")
    );
}

#[test]
fn a_panic_in_the_cycle_loop_ends_the_session_instead_of_hanging_it() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    // The loop's first progress line comes once the streaming thread and
    // the plant run: a panic there leaves both to the stop flags' guards.
    let unwound = within(Duration::from_secs(120), move || {
        std::panic::catch_unwind(move || {
            let mut progress = |line: &str| {
                if line.starts_with("waiting for the valve controllers") {
                    panic!("cycle loop defect");
                }
            };
            let _ = inproc_session(
                &config,
                &rt,
                &scenario,
                2,
                false,
                Recording::default(),
                &mut progress,
                None,
            );
        })
        .is_err()
    });
    assert!(unwound, "the panic comes out of the session");
}

#[test]
fn a_motion_aborted_before_its_dig_is_not_waited_for_when_the_hold_went_unseen() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    // The first motion is stopped in its move to the entry and resumed
    // before the loop looks at the state: the loop waited 600 s for that
    // motion's dig (the test fails after 120). Now the abort counts as the
    // stop it was: with the operator's wait, to the dump pose and cycle 0
    // again, which digs.
    let (report, streamed) = within(Duration::from_secs(120), move || {
        let mut planner = sqp_planner(&config, &rt, &scenario);
        let mut settings = loop_settings(&config, &rt, 1);
        settings.cycle.operator_wait = 60.0;
        let script = StreamScript {
            abort_first_unseen: true,
            ..StreamScript::default()
        };
        let (report, streamed, _, _) =
            scripted_session_with(&config, &scenario, settings, &mut planner, script);
        (report, streamed)
    });
    assert_eq!(report.stopped, None, "{:?}", report.cycles);
    assert_eq!(streamed.aborted.len(), 1);
    let c0 = &report.cycles[0];
    assert!(
        c0.events
            .iter()
            .any(|e| e.contains("resumed after hold: to the dump pose")),
        "{:?}",
        c0.events
    );
    assert!(c0.dig.as_ref().is_some_and(|d| d.complete), "{c0:?}");
    // The recovery move, then cycle 0's motion again.
    assert_eq!(streamed.motions.len(), 2);
}

#[test]
fn a_streaming_thread_that_ends_ends_the_loop_instead_of_a_wait_for_the_dig() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    // The dig waits up to 600 s; the test fails after 120.
    let (report, motions) = within(Duration::from_secs(120), move || {
        let mut planner = sqp_planner(&config, &rt, &scenario);
        let (report, streamed, _, _) =
            scripted_session_ending(&config, &rt, &scenario, 3, &mut planner, Some(1));
        (report, streamed.motions.len())
    });
    assert_eq!(motions, 1);
    assert_eq!(report.cycles.len(), 2);
    assert!(report.cycles[0].dig.as_ref().is_some_and(|d| d.complete));
    // Cycle 1's motion was handed over and never ran.
    assert!(report.cycles[1].motion.is_some());
    assert!(report.cycles[1].dig.is_none());
    assert_eq!(
        report.stopped.as_deref(),
        Some("the streaming thread ended")
    );
}

/// Cycle 0's real plan with a [`SpoilHeap`] `height` m above the dump
/// pose's tip, against the scripted streaming end: the report and the
/// motions streamed.
fn scripted_heap(height: f64) -> Option<(Config, Scenario, LoopReport, Streamed)> {
    let (config, rt, scenario) = release_setup()?;
    let mut planner = SpoilHeap {
        inner: sqp_planner(&config, &rt, &scenario),
        model: planner_core::model::Model::new(&config.machine).expect("model"),
        dump: rt.cycle.dump_pose,
        from: 0,
        height,
        fails_at: None,
        first: None,
    };
    let (report, streamed, _, _) = scripted_session(&config, &rt, &scenario, 1, &mut planner);
    Some((config, scenario, report, streamed))
}

#[test]
fn a_move_that_would_cut_a_low_heap_is_lifted_over_it_and_one_over_a_tall_heap_is_not() {
    let Some((config, _, report, streamed)) = scripted_heap(0.5) else {
        return;
    };
    assert_eq!(report.stopped, None, "{:?}", report.cycles);
    let c0 = &report.cycles[0];
    assert!(c0.dig.as_ref().is_some_and(|d| d.complete), "{c0:?}");
    let lifted: Vec<&String> = c0
        .events
        .iter()
        .filter(|e| e.contains("would cut the ground as one straight move: lifted, as two"))
        .collect();
    assert!(!lifted.is_empty(), "{:?}", c0.events);
    println!("{lifted:?}");
    assert!(
        !c0.events.iter().any(|e| e.contains("rejected")),
        "{:?}",
        c0.events
    );
    // Every transfer move streamed clears the heap (checked again here,
    // on the ground the motion carries), and a lifted one is two moves.
    let [m] = <[Motion; 1]>::try_from(streamed.motions).expect("one motion");
    let model = planner_core::model::Model::new(&config.machine).expect("model");
    let mut data = planner_core::model::Data::new(&model);
    let transfers: Vec<&Segment> = m
        .segments
        .iter()
        .filter(|s| matches!(s.kind, SegmentKind::ToEntry | SegmentKind::ToDump))
        .collect();
    assert_eq!(transfers.len(), 2 + lifted.len(), "{:?}", c0.events);
    for s in transfers {
        let t = &s.trajectory;
        crate::clearance::check_transfer(&model, &mut data, &m.terrain, "a streamed move", t)
            .expect("clear of the heap");
    }
    // A heap too tall to lift over is still refused before anything moves.
    let Some((_, _, tall, streamed)) = scripted_heap(TALL_HEAP) else {
        return;
    };
    assert!(streamed.motions.is_empty());
    assert!(
        tall.cycles[0]
            .events
            .iter()
            .any(|e| e.starts_with("motion rejected: the move to the")
                && e.contains("with the boom raised by up to 0.6 rad, it cuts the ground too")),
        "{:?}",
        tall.cycles[0].events
    );
}

/// A transport whose `send` panics once it has sent `sends` frames: a
/// defect on the streaming thread, which is the one that sends.
struct PanicsAfterSends<T> {
    inner: T,
    sends: u32,
}

impl<T: can_io::transport::CanTransport> can_io::transport::CanTransport for PanicsAfterSends<T> {
    type Error = T::Error;

    fn send(&mut self, frame: &can_io::Frame) -> Result<(), Self::Error> {
        if self.sends == 0 {
            panic!("transport defect");
        }
        self.sends -= 1;
        self.inner.send(frame)
    }

    fn recv_timeout(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<can_io::transport::Received>, Self::Error> {
        self.inner.recv_timeout(timeout)
    }

    fn try_recv(&mut self) -> Result<Option<can_io::transport::Received>, Self::Error> {
        self.inner.try_recv()
    }

    fn now(&self) -> can_io::Timestamp {
        self.inner.now()
    }
}

#[test]
fn a_streaming_thread_that_panics_ends_the_session_with_how_far_the_loop_got() {
    let Some((config, rt, scenario)) = release_setup() else {
        return;
    };
    let error = within(Duration::from_secs(120), move || {
        use can_io::transport::inproc::{BusConfig, InProcessBus};
        let bus = InProcessBus::new(BusConfig {
            bitrate: rt.can.bitrate,
            ..BusConfig::default()
        });
        let plant = hil_sim::Plant::new(
            &config.machine,
            scenario.params.soil,
            &scenario.params.terrain,
            scenario.params.initial_keypoints[0],
            hil_sim::PlantSettings::default(),
        )
        .expect("plant");
        let stop = AtomicBool::new(false);
        let runtime = PanicsAfterSends {
            inner: bus.connect("runtime"),
            // About 2 s of setpoints (four per 10 ms period, and the
            // heartbeats): into cycle 0's move to its entry.
            sends: 800,
        };
        std::thread::scope(|s| {
            s.spawn(|| {
                let period_ns = rt.stream.period_ns();
                crate::plant_thread::run_plant(plant, &bus, &stop, false, period_ns)
            });
            let _stop = crate::stop_flag::SetOnDrop(&stop);
            crate::onboard::run_session(
                &config,
                &rt,
                &scenario,
                runtime,
                2,
                false,
                &mut |_| {},
                None,
            )
            .err()
        })
    });
    let error = error.expect("the session fails");
    assert!(
        error.starts_with("streaming thread panicked: transport defect; the cycle loop began 1 cycle, 0 of them dug, and ended: the streaming thread ended"),
        "{error}"
    );
}
