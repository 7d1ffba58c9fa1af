//! Planning one dig cycle: the [`CyclePlanner`] trait the cycle loop uses,
//! and its implementation [`SqpPlanner`] (planner-core's SQP).
//!
//! Cold (first cycle, or no previous plan): the reachability-map search
//! gives the initial trajectory, the SQP optimises it. Warm (after a
//! cycle): the previous plan is moved onto the lowered terrain
//! ([`shift_onto_terrain`]) and the SQP restarts from it with its QP state
//! (if the workspace's last solve ended in that plan; otherwise without).
//! Every plan is then checked by the independent 1 ms checker on the true
//! terrain; its verdict decides whether the plan may run.
//!
//! With `planner.compare_cold`, a valid warm replan is followed by a cold
//! plan from the search on the same ground, and the cheaper valid plan of
//! the two runs. The two are different local optima and either can be the
//! cheaper: over three replans per scenario on the ground each plan's cut
//! leaves (these settings, one thread) the cold plan won 1 of 13 valid
//! comparisons in smooth mode (15 % cheaper) and 8 of 13 in paper mode
//! (0.5-11 % cheaper). A compared replan took 83-369 ms in all there, of
//! a dig cycle's 15-20 s.

use std::time::Instant;

use excavator_config::{PlanMode, PlannerSettings};
use planner_core::checker::{check, CheckSettings};
use planner_core::constraints::{Family, Problem, Settings};
use planner_core::init::{search, DefaultReachabilityMap, InitSettings};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{MachineParams, ScenarioParams, SoilSmoothing, MAX_KEYPOINTS, NJ};
use planner_core::soil::{bucket_soil, DefaultBucketElements, SoilModel};
use planner_core::sqp::{
    self, shift_onto_terrain, Clock, DefaultSqpWorkspace, SqpSettings, SqpStatus,
};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{InterpolationMode, Trajectory, TrajectoryError, MAX_SEGMENTS};

use plan_threads::PlanThreads;

/// A planned dig, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct CyclePlan {
    /// Cycle.
    pub cycle: u32,
    /// Warm-started.
    pub warm: bool,
    /// The solver's verdict.
    pub status: SqpStatus,
    /// The 1 ms checker passed every enforced family on the true terrain.
    pub feasible: bool,
    /// The worst violated family if not feasible.
    pub violated: Option<&'static str>,
    /// Interpolation mode.
    pub mode: InterpolationMode,
    /// Waypoints per segment.
    pub waypoints_per_segment: usize,
    /// Keypoints, rad.
    pub keypoints: heapless::Vec<[f64; NJ], MAX_KEYPOINTS>,
    /// Intervals, s.
    pub intervals: heapless::Vec<f64, MAX_SEGMENTS>,
    /// Torque cost, N^2 m^2 s.
    pub torque_cost: f64,
    /// SQP iterations.
    pub iterations: usize,
    /// Largest violation (solver's measure, in units of the tolerance).
    pub max_violation: f64,
    /// Swept volume by the checker, m^3.
    pub swept_volume: f64,
    /// Planning time of the cycle, us: search, SQP and checker; both plans
    /// of a compared replan; for a cold retry the cycle loop adds the warm
    /// attempt it follows (a plan or a [`PlanFailure`]).
    pub plan_time_us: u64,
    /// SQP time alone, us.
    pub solve_time_us: u64,
    /// The terrain it was planned on.
    pub terrain: DefaultTerrain,
    /// After a compared replan (`planner.compare_cold`), the plan of the
    /// two that was not kept; `None` when no comparison ran.
    pub alternative: Option<Alternative>,
}

/// The other plan of a compared replan.
#[derive(Debug, Clone, PartialEq)]
pub enum Alternative {
    /// It planned; the kept plan is valid and no dearer if this one is valid.
    Planned(Box<CyclePlan>),
    /// The cold plan did not come out (e.g. no initial trajectory); the
    /// warm replan was kept.
    Failed(PlanFailure),
}

impl CyclePlan {
    /// The plan's trajectory (its keypoints and intervals in its mode at
    /// its waypoints per segment).
    pub fn trajectory(&self) -> Result<Trajectory, TrajectoryError> {
        Trajectory::new(
            self.mode,
            self.waypoints_per_segment,
            &self.keypoints,
            &self.intervals,
        )
    }

    /// This cycle's planning was a warm replan: the kept plan is warm, or
    /// it is the cold plan a comparison preferred.
    pub fn warm_replan(&self) -> bool {
        self.warm || self.alternative.is_some()
    }

    /// Usable: converged or stopped by a budget with a feasible plan.
    pub fn valid(&self) -> bool {
        self.feasible
            && matches!(
                self.status,
                SqpStatus::Converged | SqpStatus::IterationLimit | SqpStatus::TimeLimit
            )
    }
}

/// Why no plan came out at all.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanFailure {
    /// Cycle.
    pub cycle: u32,
    /// Short reason (for the supervisor).
    pub reason: &'static str,
    /// Full message.
    pub message: String,
    /// Wall-clock time from the start of the call to the failure, us: the
    /// cycle's planning time counts it (a cold retry after a failed warm
    /// start adds it to its own).
    pub elapsed_us: u64,
}

/// Plans a dig cycle on a terrain; `previous` is the last plan, for a warm start.
pub trait CyclePlanner {
    /// Plans cycle `cycle` on `terrain`.
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure>;
}

/// A plan's keypoints.
type Keypoints = heapless::Vec<[f64; NJ], MAX_KEYPOINTS>;

/// Wall clock for the solver's budget.
#[derive(Debug)]
struct Wall(Instant);

impl Clock for Wall {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// The SQP planner (see the module doc). Allocates its workspace (~0.7 MB;
/// a second one for `planner.compare_cold`) and the reachability map once.
pub struct SqpPlanner {
    model: Model,
    data: Data,
    scenario: ScenarioParams,
    soil: SoilModel,
    elements: DefaultBucketElements,
    linkage: Linkage,
    ws: Box<DefaultSqpWorkspace>,
    /// The comparison's cold plan runs here, so that the workspace of the
    /// kept plan (its QP point and penalty) is the one the next warm
    /// replan starts from: the two are swapped when the cold plan wins.
    spare: Option<Box<DefaultSqpWorkspace>>,
    /// The keypoints the last solve in `ws` (in `spare`) ended with: its
    /// QP point and penalty belong to that plan and warm-start a replan
    /// from it only.
    ws_plan: Option<Keypoints>,
    spare_plan: Option<Keypoints>,
    map: Box<DefaultReachabilityMap>,
    settings: PlannerSettings,
    mode: InterpolationMode,
    threads: PlanThreads,
}

impl core::fmt::Debug for SqpPlanner {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SqpPlanner")
            .field("mode", &self.mode)
            .field("settings", &self.settings)
            .field("threads", &self.threads.threads())
            .finish_non_exhaustive()
    }
}

impl SqpPlanner {
    /// For `machine` and the scenario's task and soil.
    pub fn new(
        machine: &MachineParams,
        scenario: ScenarioParams,
        settings: PlannerSettings,
    ) -> Result<Self, String> {
        let model = Model::new(machine).map_err(|e| format!("model: {e:?}"))?;
        let (soil, elements) = bucket_soil(machine, scenario.soil, SoilSmoothing::default())
            .map_err(|e| format!("soil: {e}"))?;
        let ws = Box::new(DefaultSqpWorkspace::new(&model));
        let spare = settings
            .compare_cold
            .then(|| Box::new(DefaultSqpWorkspace::new(&model)));
        let map = Box::new(DefaultReachabilityMap::build(&model));
        let threads = PlanThreads::new(settings.threads)?;
        if let Some(core) = threads.second_core() {
            log::info!(
                target: "runtime::planner",
                "2 planning threads: the second half of each pass on a helper that spins {} while a solve runs",
                if core.spins_idle() { "under SCHED_IDLE" } else { "at normal priority (SCHED_IDLE not permitted)" }
            );
        }
        Ok(Self {
            threads,
            data: Data::new(&model),
            linkage: Linkage::new(&machine.hydraulics),
            model,
            scenario,
            soil,
            elements,
            ws,
            spare,
            ws_plan: None,
            spare_plan: None,
            map,
            mode: match settings.mode {
                PlanMode::Paper => InterpolationMode::Paper,
                PlanMode::Smooth => InterpolationMode::Smooth,
            },
            settings,
        })
    }

    fn sqp_settings(&self, warm: bool) -> SqpSettings {
        let (it, budget) = if warm {
            (
                self.settings.warm_max_iterations,
                self.settings.warm_time_budget,
            )
        } else {
            (
                self.settings.cold_max_iterations,
                self.settings.cold_time_budget,
            )
        };
        SqpSettings {
            max_iterations: it,
            time_budget_us: Some((budget * 1e6) as u64),
            ..SqpSettings::default()
        }
    }
}

impl CyclePlanner for SqpPlanner {
    fn plan(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
    ) -> Result<CyclePlan, PlanFailure> {
        let t0 = Instant::now();
        let first = self
            .plan_in(cycle, terrain, previous, false)
            .map_err(|f| PlanFailure {
                elapsed_us: elapsed_us(t0),
                ..f
            })?;
        if !(first.warm && first.valid() && self.spare.is_some()) {
            return Ok(first);
        }
        let cold = self.plan_in(cycle, terrain, None, true);
        let mut kept = self.keep_cheaper(cycle, first, cold);
        // The cycle's planning time: both plans.
        kept.plan_time_us = elapsed_us(t0);
        Ok(kept)
    }
}

/// Microseconds since `t0` (saturating: a u64 of them is 584 000 years).
fn elapsed_us(t0: Instant) -> u64 {
    u64::try_from(t0.elapsed().as_micros()).unwrap_or(u64::MAX)
}

impl SqpPlanner {
    /// Of a valid warm replan and the cold plan on the same ground, the
    /// cheaper valid one, carrying the other as its `alternative`.
    fn keep_cheaper(
        &mut self,
        cycle: u32,
        mut warm: CyclePlan,
        cold: Result<CyclePlan, PlanFailure>,
    ) -> CyclePlan {
        match cold {
            Ok(mut cold) if cold.valid() && cold.torque_cost < warm.torque_cost => {
                log::info!(
                    target: "runtime::planner",
                    "cycle {cycle}: cold plan J={:.4e} below the warm replan's J={:.4e}: running the cold plan",
                    cold.torque_cost,
                    warm.torque_cost
                );
                if let Some(spare) = self.spare.as_mut() {
                    std::mem::swap(&mut self.ws, spare);
                    std::mem::swap(&mut self.ws_plan, &mut self.spare_plan);
                }
                cold.alternative = Some(Alternative::Planned(Box::new(warm)));
                cold
            }
            Ok(cold) => {
                log::info!(
                    target: "runtime::planner",
                    "cycle {cycle}: warm replan J={:.4e} kept (cold plan {} feasible={} J={:.4e})",
                    warm.torque_cost,
                    cold.status,
                    cold.feasible,
                    cold.torque_cost
                );
                warm.alternative = Some(Alternative::Planned(Box::new(cold)));
                warm
            }
            Err(f) => {
                log::warn!(
                    target: "runtime::planner",
                    "cycle {cycle}: no cold plan to compare ({}): warm replan kept",
                    f.message
                );
                warm.alternative = Some(Alternative::Failed(f));
                warm
            }
        }
    }

    /// One plan: warm from `previous` if it can be moved onto `terrain`,
    /// else cold from the search; solved in the spare workspace if `spare`.
    fn plan_in(
        &mut self,
        cycle: u32,
        terrain: &DefaultTerrain,
        previous: Option<&CyclePlan>,
        spare: bool,
    ) -> Result<CyclePlan, PlanFailure> {
        let t0 = Instant::now();
        let fail = |reason: &'static str, message: String| PlanFailure {
            cycle,
            reason,
            message,
            elapsed_us: elapsed_us(t0),
        };
        let q = self.settings.waypoints_per_segment;
        // The task on the ground as it is now: the initial-trajectory search
        // takes its geometry from the scenario's terrain (not from
        // `Problem::surface`), and the checker judges on it.
        let mut sc = self.scenario.clone();
        sc.terrain = terrain.points().iter().copied().collect();
        let problem = Problem {
            model: &self.model,
            scenario: &sc,
            surface: terrain,
            soil: &self.soil,
            elements: &self.elements,
            linkage: &self.linkage,
            settings: Settings {
                pump_flow: true,
                distinct_velocity_rows_only: true,
                ..Settings::default()
            },
        };
        // Warm: the previous plan moved onto the new ground; cold: the search.
        let warm_start = previous.and_then(|p| {
            shift_onto_terrain(
                &self.model,
                &mut self.data,
                &p.terrain,
                terrain,
                &p.keypoints,
            )
            .ok()
            .map(|k| (k, p.intervals.clone()))
        });
        let warm = warm_start.is_some();
        let (keypoints, intervals) = match warm_start {
            Some(ki) => ki,
            None => {
                let s = InitSettings::for_planning(q);
                let init = search(&problem, &self.map, &s)
                    .map_err(|e| fail("no initial trajectory", e.to_string()))?;
                if init.relaxed() {
                    // Worth a line: on dug ground the strict limits can stop
                    // every candidate, and the SQP must then repair the start.
                    log::info!(
                        target: "runtime::planner",
                        "cycle {cycle}: initial trajectory from the relaxed search ({} x the limits, for the SQP to repair)",
                        init.relaxation
                    );
                }
                (init.keypoints, init.intervals)
            }
        };
        let settings = self.sqp_settings(warm);
        let clock = Wall(Instant::now());
        let mode = self.mode;
        let (ws, owner) = match (spare, self.spare.as_mut()) {
            (true, Some(s)) => (s, &mut self.spare_plan),
            _ => (&mut self.ws, &mut self.ws_plan),
        };
        // The workspace's QP point and penalty are those of the last solve
        // in it, which need not be `previous` (after a cycle whose plans
        // were not kept, the loop replans from the last valid plan): then
        // the shifted plan starts without them.
        if warm && previous.map(|p| &p.keypoints) != owner.as_ref() {
            ws.clear_warm_start();
        }
        let out = self.threads.run(|fork| {
            sqp::solve_forked(
                &problem, mode, q, &keypoints, &intervals, warm, &settings, ws, &clock, fork,
            )
        });
        *owner = Some(out.keypoints.clone());
        if let SqpStatus::InvalidInput(what) = out.status {
            return Err(fail("invalid input", format!("SQP: invalid input: {what}")));
        }
        // The independent check on the true terrain.
        let cs = CheckSettings::new(self.mode, q);
        let report = check(
            &self.model,
            &mut self.data,
            &sc,
            &out.keypoints,
            &out.intervals,
            &cs,
        )
        .map_err(|e| fail("checker refused the plan", e.to_string()))?;
        let feasible = report.feasible();
        let violated = report.violated().next().map(|(n, _)| n);
        Ok(CyclePlan {
            cycle,
            warm,
            status: out.status,
            feasible,
            violated,
            mode: self.mode,
            waypoints_per_segment: q,
            keypoints: out.keypoints.clone(),
            intervals: out.intervals.clone(),
            torque_cost: out.torque_cost,
            iterations: out.iterations,
            max_violation: out.max_violation,
            swept_volume: report
                .get(Family::SweptVolume)
                .worst
                .map_or(f64::NAN, |w| w.value),
            plan_time_us: elapsed_us(t0),
            solve_time_us: out.solve_time_us,
            terrain: *terrain,
            alternative: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use excavator_config::Config;
    use planner_core::sqp::dug_profile;

    struct Setup {
        config: Config,
        scenario: ScenarioParams,
        settings: PlannerSettings,
        terrain: DefaultTerrain,
    }

    /// The shipped runtime.toml's scenario and planner, on one thread.
    fn setup() -> Setup {
        let config = Config::load_default().expect("config");
        let rt = config.runtime().expect("runtime.toml");
        let scenario = config.scenario(&rt.planner.scenario).expect("scenario");
        let terrain = DefaultTerrain::new(&scenario.params.terrain).expect("terrain");
        Setup {
            scenario: scenario.params.clone(),
            settings: PlannerSettings {
                threads: 1,
                ..rt.planner.clone()
            },
            config,
            terrain,
        }
    }

    fn planner(s: &Setup, compare_cold: bool) -> SqpPlanner {
        let settings = PlannerSettings {
            compare_cold,
            ..s.settings.clone()
        };
        SqpPlanner::new(&s.config.machine, s.scenario.clone(), settings).expect("planner")
    }

    /// The ground after `plan`'s dig.
    fn lowered(s: &Setup, plan: &CyclePlan) -> DefaultTerrain {
        let model = Model::new(&s.config.machine).expect("model");
        let mut data = Data::new(&model);
        let traj = plan.trajectory().expect("trajectory");
        let cut = dug_profile(&model, &mut data, &traj).expect("cut");
        let mut t = plan.terrain;
        t.lower(&cut).expect("lower");
        t
    }

    #[test]
    fn a_cold_plan_on_dug_ground_searches_that_ground_not_the_scenarios() {
        // The search places the keypoints on the scenario's terrain; on dug
        // ground that must be the ground the plan is for. A planner whose
        // scenario was written for the dug ground must plan the same.
        let s = setup();
        let mut p = planner(&s, false);
        // Two cycles' cuts: a pit the search's start must go down into.
        let first = p.plan(0, &s.terrain, None).expect("cold plan");
        let once = lowered(&s, &first);
        let ground = lowered(&s, &p.plan(1, &once, None).expect("cold plan"));
        let on_old_scenario = p.plan(2, &ground, None).expect("cold plan");
        let mut sc = s.scenario.clone();
        sc.terrain = ground.points().iter().copied().collect();
        let settings = PlannerSettings {
            compare_cold: false,
            ..s.settings.clone()
        };
        let mut q = SqpPlanner::new(&s.config.machine, sc, settings).expect("planner");
        let on_dug_scenario = q.plan(2, &ground, None).expect("cold plan");
        assert!(!on_old_scenario.warm && !on_dug_scenario.warm);
        assert_eq!(on_old_scenario.keypoints, on_dug_scenario.keypoints);
        assert_eq!(on_old_scenario.torque_cost, on_dug_scenario.torque_cost);
    }

    #[test]
    fn a_compared_replan_runs_the_cheaper_valid_plan_and_carries_the_other() {
        let s = setup();
        let mut compared = planner(&s, true);
        let first = compared.plan(0, &s.terrain, None).expect("cold plan");
        assert!(first.valid() && !first.warm, "{first:?}");
        assert!(first.alternative.is_none(), "a cold plan is not compared");
        let ground = lowered(&s, &first);
        let replan = compared.plan(1, &ground, Some(&first)).expect("replan");
        assert!(replan.valid() && replan.warm_replan(), "{replan:?}");
        let Some(Alternative::Planned(other)) = &replan.alternative else {
            panic!("no comparison: {:?}", replan.alternative);
        };
        assert_ne!(other.warm, replan.warm, "one warm and one cold plan");
        assert_eq!(other.terrain, ground);
        if other.valid() {
            assert!(replan.torque_cost <= other.torque_cost);
        }
        assert!(replan.plan_time_us >= other.plan_time_us);

        // The warm plan of the pair is the replan an uncompared planner
        // makes, bit for bit: the comparison's cold plan runs in its own
        // workspace and does not disturb it.
        let mut plain = planner(&s, false);
        let first_plain = plain.plan(0, &s.terrain, None).expect("cold plan");
        assert_eq!(first_plain.keypoints, first.keypoints);
        let warm_only = plain.plan(1, &ground, Some(&first)).expect("warm replan");
        assert!(warm_only.warm && warm_only.alternative.is_none());
        let warm_of_pair = if replan.warm { &replan } else { other };
        assert_eq!(warm_only.keypoints, warm_of_pair.keypoints);
        assert_eq!(warm_only.torque_cost, warm_of_pair.torque_cost);
    }

    #[test]
    fn a_warm_replan_never_starts_from_the_qp_state_of_another_plan() {
        // After a cycle whose plans were not kept (the loop ran the last
        // valid plan again), the next warm replan starts from that plan;
        // the workspace then holds the QP point and penalty of the solve
        // that was not kept, which belong to another plan.
        let s = setup();
        let mut p = planner(&s, false);
        let first = p.plan(0, &s.terrain, None).expect("cold plan");
        assert!(first.valid(), "{first:?}");
        let ground = lowered(&s, &first);
        let other = p.plan(1, &ground, None).expect("a plan not kept");
        assert_ne!(other.keypoints, first.keypoints);
        let replan = p.plan(2, &ground, Some(&first)).expect("warm replan");
        assert!(replan.warm);
        // The same replan by a planner that has solved nothing else: the
        // shifted plan with no QP state to carry.
        let mut fresh = planner(&s, false);
        let reference = fresh.plan(2, &ground, Some(&first)).expect("warm replan");
        assert_eq!(replan.keypoints, reference.keypoints);
        assert_eq!(replan.torque_cost, reference.torque_cost);
        assert_eq!(replan.iterations, reference.iterations);
    }

    #[test]
    fn the_warm_replan_stays_unless_a_valid_cold_plan_is_cheaper() {
        let s = setup();
        let mut p = planner(&s, true);
        let warm = p.plan(0, &s.terrain, None).expect("plan");
        let warm = CyclePlan { warm: true, ..warm };
        let dearer = CyclePlan {
            warm: false,
            torque_cost: warm.torque_cost * 1.5,
            ..warm.clone()
        };
        let cheaper_invalid = CyclePlan {
            warm: false,
            feasible: false,
            torque_cost: warm.torque_cost * 0.5,
            ..warm.clone()
        };
        for cold in [dearer, cheaper_invalid] {
            let kept = p.keep_cheaper(1, warm.clone(), Ok(cold.clone()));
            assert!(kept.warm);
            assert_eq!(kept.alternative, Some(Alternative::Planned(Box::new(cold))));
        }
        let failure = PlanFailure {
            cycle: 1,
            reason: "no initial trajectory",
            message: "test".into(),
            elapsed_us: 1_000,
        };
        let kept = p.keep_cheaper(1, warm.clone(), Err(failure.clone()));
        assert!(kept.warm && kept.warm_replan());
        assert_eq!(kept.alternative, Some(Alternative::Failed(failure)));
        let cheaper = CyclePlan {
            warm: false,
            torque_cost: warm.torque_cost * 0.9,
            ..warm.clone()
        };
        let kept = p.keep_cheaper(1, warm.clone(), Ok(cheaper.clone()));
        assert!(!kept.warm && kept.warm_replan());
        assert_eq!(kept.torque_cost, cheaper.torque_cost);
        assert_eq!(kept.alternative, Some(Alternative::Planned(Box::new(warm))));
    }
}
