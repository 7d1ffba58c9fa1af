//! One scenario set up for planning (model, soil, terrain, linkage) and a
//! solve-and-check helper, shared by the solver's acceptance tests.

use std::time::Instant;

use planner_core::checker::{check, CheckReport, CheckSettings};
use planner_core::constraints::{Family, Problem, Settings};
use planner_core::kinematics::{forward_kinematics_unchecked, plane_coordinates, tip_position};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{ScenarioParams, SoilSmoothing, NJ};
use planner_core::soil::{bucket_soil, DefaultBucketElements, SoilModel};
use planner_core::sqp::{
    self, Clock, DefaultSqpWorkspace, IterationRecord, SqpOutcome, SqpSettings,
};
use planner_core::terrain::{DefaultTerrain, Surface};
use planner_core::trajectory::{waypoints_for_step, InterpolationMode, Trajectory};

/// Wall clock for the solver's time figures.
#[derive(Debug)]
pub struct Wall(pub Instant);

impl Clock for Wall {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// A scenario ready to plan.
#[allow(missing_debug_implementations)]
pub struct Fixture {
    /// Machine model.
    pub model: Model,
    /// Scenario numbers (terrain replaced by [`Fixture::terrain`]).
    pub scenario: ScenarioParams,
    /// Soil of the scenario.
    pub soil: SoilModel,
    /// Bucket elements.
    pub elements: DefaultBucketElements,
    /// Current terrain.
    pub terrain: DefaultTerrain,
    /// Cylinders and pump.
    pub linkage: Linkage,
    /// Waypoints per segment.
    pub q: usize,
}

/// One solve and its independent check.
#[allow(missing_debug_implementations)]
pub struct Planned {
    /// The solver's outcome.
    pub outcome: SqpOutcome,
    /// The 1 ms checker on the true terrain.
    pub report: CheckReport,
    /// The solver's per-iteration history.
    pub history: Vec<IterationRecord>,
}

impl Planned {
    /// The checker's swept volume, m^3.
    pub fn swept_volume(&self) -> f64 {
        self.report
            .get(Family::SweptVolume)
            .worst
            .map_or(f64::NAN, |w| w.value)
    }
}

impl Fixture {
    /// Scenario `name` from `config/scenarios`.
    pub fn new(name: &str) -> Self {
        let cfg = excavator_config::Config::load_default().expect("config");
        let sc = cfg.scenario(name).expect("scenario");
        Self::from_params(&cfg.machine, sc.params.clone())
    }

    /// From numbers (terrain from `scenario.terrain`).
    pub fn from_params(
        machine: &planner_core::params::MachineParams,
        scenario: ScenarioParams,
    ) -> Self {
        let model = Model::new(machine).expect("model");
        let (soil, elements) =
            bucket_soil(machine, scenario.soil, SoilSmoothing::default()).expect("soil");
        let terrain = DefaultTerrain::new(&scenario.terrain).expect("terrain");
        let linkage = Linkage::new(&machine.hydraulics);
        let q = waypoints_for_step(scenario.timing.initial_interval, 0.02).expect("Q");
        Self {
            model,
            scenario,
            soil,
            elements,
            terrain,
            linkage,
            q,
        }
    }

    /// The problem on the current terrain.
    pub fn problem(
        &self,
        pump_flow: bool,
    ) -> Problem<'_, DefaultTerrain, { planner_core::soil::MAX_BUCKET_ELEMENTS }> {
        Problem {
            model: &self.model,
            scenario: &self.scenario,
            surface: &self.terrain,
            soil: &self.soil,
            elements: &self.elements,
            linkage: &self.linkage,
            settings: Settings {
                pump_flow,
                distinct_velocity_rows_only: true,
                ..Settings::default()
            },
        }
    }

    /// The scenario's initial keypoints and intervals.
    pub fn initial(&self) -> (Vec<[f64; NJ]>, Vec<f64>) {
        let k = self.scenario.initial_keypoints.to_vec();
        let t = vec![self.scenario.timing.initial_interval; k.len() - 1];
        (k, t)
    }

    /// Solves from `start` and checks the result with the 1 ms checker.
    #[allow(clippy::too_many_arguments)]
    pub fn plan_from(
        &self,
        mode: InterpolationMode,
        pump_flow: bool,
        keypoints: &[[f64; NJ]],
        intervals: &[f64],
        warm: bool,
        settings: &SqpSettings,
        ws: &mut DefaultSqpWorkspace,
    ) -> Planned {
        let clock = Wall(Instant::now());
        let problem = self.problem(pump_flow);
        let outcome = sqp::solve(
            &problem, mode, self.q, keypoints, intervals, warm, settings, ws, &clock,
        );
        let report = self.check(mode, pump_flow, &outcome.keypoints, &outcome.intervals);
        Planned {
            outcome,
            report,
            history: ws.history().to_vec(),
        }
    }

    /// Cold solve from the scenario's initial trajectory.
    pub fn plan(&self, mode: InterpolationMode, pump_flow: bool) -> Planned {
        let (k, t) = self.initial();
        let mut ws = Box::new(DefaultSqpWorkspace::new(&self.model));
        self.plan_from(
            mode,
            pump_flow,
            &k,
            &t,
            false,
            &SqpSettings::default(),
            &mut ws,
        )
    }

    /// The checker on the current (true) terrain.
    pub fn check(
        &self,
        mode: InterpolationMode,
        pump_flow: bool,
        k: &[[f64; NJ]],
        t: &[f64],
    ) -> CheckReport {
        let mut data = Data::new(&self.model);
        let mut sc = self.scenario.clone();
        sc.terrain = self.terrain.points().iter().copied().collect();
        let settings = CheckSettings {
            pump_flow,
            ..CheckSettings::new(mode, self.q)
        };
        check(&self.model, &mut data, &sc, k, t, &settings).expect("checker")
    }

    /// Deepest point of the tip path below the current terrain over the
    /// plan's waypoints, m.
    pub fn max_depth(&self, mode: InterpolationMode, k: &[[f64; NJ]], t: &[f64]) -> f64 {
        let traj = Trajectory::new(mode, self.q, k, t).expect("trajectory");
        let mut data = Data::new(&self.model);
        let mut deepest = f64::NEG_INFINITY;
        for i in 0..traj.n_waypoints() {
            let st = traj.state(i).expect("state");
            forward_kinematics_unchecked(&self.model, &mut data, &st.q);
            let [r, z] = plane_coordinates(&tip_position(&data));
            deepest = deepest.max(self.terrain.height_slope(r).0 - z);
        }
        deepest
    }
}

impl Fixture {
    /// The status of a paper-mode solve from `k`, `t` (bad input allowed).
    pub fn plan_from_status(
        &self,
        k: &[[f64; NJ]],
        t: &[f64],
        settings: &SqpSettings,
        ws: &mut DefaultSqpWorkspace,
    ) -> planner_core::sqp::SqpStatus {
        let clock = Wall(Instant::now());
        sqp::solve(
            &self.problem(true),
            InterpolationMode::Paper,
            self.q,
            k,
            t,
            false,
            settings,
            ws,
            &clock,
        )
        .status
    }
}
