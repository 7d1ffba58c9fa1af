//! Planning one dig cycle: the [`CyclePlanner`] trait the cycle loop uses,
//! and its implementation [`SqpPlanner`] (planner-core's SQP).
//!
//! Cold (first cycle, or no previous plan): the reachability-map search
//! gives the initial trajectory, the SQP optimises it. Warm (after a
//! cycle): the previous plan is moved onto the lowered terrain
//! ([`shift_onto_terrain`]) and the SQP restarts from it with its QP state.
//! Every plan is then checked by the independent 1 ms checker on the true
//! terrain; its verdict decides whether the plan may run.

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
use planner_core::trajectory::{InterpolationMode, MAX_SEGMENTS};

use crate::plan_threads::PlanThreads;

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
    /// Planning time (search + SQP), us.
    pub plan_time_us: u64,
    /// SQP time alone, us.
    pub solve_time_us: u64,
    /// The terrain it was planned on.
    pub terrain: DefaultTerrain,
}

impl CyclePlan {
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

/// Wall clock for the solver's budget.
#[derive(Debug)]
struct Wall(Instant);

impl Clock for Wall {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// The SQP planner (see the module doc). Allocates its workspace (~0.4 MB)
/// and the reachability map once.
pub struct SqpPlanner {
    model: Model,
    data: Data,
    scenario: ScenarioParams,
    soil: SoilModel,
    elements: DefaultBucketElements,
    linkage: Linkage,
    ws: Box<DefaultSqpWorkspace>,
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
        let map = Box::new(DefaultReachabilityMap::build(&model));
        let threads = PlanThreads::new(settings.threads)?;
        Ok(Self {
            threads,
            data: Data::new(&model),
            linkage: Linkage::new(&machine.hydraulics),
            model,
            scenario,
            soil,
            elements,
            ws,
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
        let fail = |reason: &'static str, message: String| PlanFailure {
            cycle,
            reason,
            message,
        };
        let q = self.settings.waypoints_per_segment;
        let problem = Problem {
            model: &self.model,
            scenario: &self.scenario,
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
                if init.relaxed {
                    // Worth a line: on dug ground the strict limits can stop
                    // every candidate, and the SQP must then repair the start.
                    log::info!(
                        target: "runtime::planner",
                        "cycle {cycle}: initial trajectory from the relaxed search (limits exceeded, for the SQP to repair)"
                    );
                }
                (init.keypoints, init.intervals)
            }
        };
        let settings = self.sqp_settings(warm);
        let clock = Wall(Instant::now());
        let (mode, ws) = (self.mode, &mut self.ws);
        let out = self.threads.run(|fork| {
            sqp::solve_forked(
                &problem, mode, q, &keypoints, &intervals, warm, &settings, ws, &clock, fork,
            )
        });
        if let SqpStatus::InvalidInput(what) = out.status {
            return Err(fail("invalid input", format!("SQP: invalid input: {what}")));
        }
        // The independent check on the true terrain.
        let mut sc = self.scenario.clone();
        sc.terrain = terrain.points().iter().copied().collect();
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
            plan_time_us: t0.elapsed().as_micros() as u64,
            solve_time_us: out.solve_time_us,
            terrain: *terrain,
        })
    }
}
