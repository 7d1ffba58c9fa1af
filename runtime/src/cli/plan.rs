//! `excavator plan`: solve a scenario with the SQP planner, check the result
//! on the 1 ms grid, print a summary, and optionally write a JSON report and
//! the paper-style figures (see [`super::plot_plan`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use excavator_config::Config;
use planner_core::checker::{check, CheckReport, CheckSettings};
use planner_core::constraints::{
    keypoint_geometry, Family, Problem, Settings, DIG_KEYPOINTS, MIN_KEYPOINTS,
};
use planner_core::init::{self, DefaultReachabilityMap, InitSettings};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{JointLimits, SoilSmoothing, NJ};
use planner_core::soil::bucket_soil;
use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};
use planner_core::sqp::{
    self, Clock, DefaultSqpWorkspace, IterationRecord, SqpOutcome, SqpSettings, SqpStatus,
};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{waypoints_for_step, InterpolationMode, Trajectory};
use serde_json::{json, Map, Value};

use super::check::{Mode, Switch};
use super::plot_plan;
use super::JsonReport;
use crate::planner_guard::thread_panicked;
use plan_threads::{PlanThreads, PLAN_STACK};

/// Where the solver starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Init {
    /// The scenario's `[initial]` keypoints, every interval at `initial_interval`.
    Scenario,
    /// `planner_core::init::search` (an initial trajectory found from the task).
    Search,
}

impl Init {
    fn name(self) -> &'static str {
        match self {
            Init::Scenario => "scenario",
            Init::Search => "search",
        }
    }
}

/// The paper's experiment comparisons.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Compare {
    /// Fig. 5: fixed-time plan of exp1_constraint_satisfaction vs the
    /// variable-time plan of exp2_variable_time.
    Exp2,
    /// Fig. 6: exp3_soft_soil vs exp3_hard_soil.
    Exp3,
}

/// `excavator plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Scenario file, or a name in config/scenarios.
    #[arg(long, required_unless_present = "compare", conflicts_with = "compare")]
    scenario: Option<String>,
    /// Interpolation mode.
    #[arg(long, value_enum, default_value = "paper")]
    mode: Mode,
    /// Whether the pump-flow constraint is imposed (and counts for feasibility).
    #[arg(long, value_enum, default_value = "on")]
    pump_flow: Switch,
    /// Initial trajectory: the scenario's keypoints, or the initial-trajectory search.
    #[arg(long, value_enum, default_value = "scenario")]
    init: Init,
    /// Write the plan report as JSON (readable by `excavator check --plan`).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write path.svg, history.svg and dynamics.svg (or the comparison figure) into this directory.
    #[arg(long)]
    svg: Option<PathBuf>,
    /// Waypoints per segment Q (default: a step of about 0.02 s at the
    /// scenario's initial interval).
    #[arg(long)]
    waypoints: Option<usize>,
    /// SQP iterations (convexifications) at most.
    #[arg(long)]
    max_iterations: Option<usize>,
    /// Threads of the solve: 1, or 2 (each evaluation pass split over two
    /// cores; the same plan).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Wall-clock budget of the solve, ms.
    #[arg(long)]
    time_budget_ms: Option<u64>,
    /// Solve an experiment's pair of scenarios and draw the paper's comparison
    /// figure (exp2: Fig. 5, exp3: Fig. 6) into --svg DIR.
    #[arg(long, value_enum, requires = "svg")]
    compare: Option<Compare>,
}

struct Wall(Instant);

impl Clock for Wall {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

/// Options shared by the plans of one invocation.
#[derive(Debug, Clone, Copy)]
pub struct PlanOptions {
    /// Interpolation mode.
    pub mode: InterpolationMode,
    /// Constraint 12 on or off.
    pub pump_flow: bool,
    /// Start.
    pub init: Init,
    /// Q, if given.
    pub waypoints: Option<usize>,
    /// Solver settings.
    pub settings: SqpSettings,
    /// Threads of the solve (1 or 2).
    pub threads: usize,
}

/// The plan's own waypoints, evaluated on the true terrain.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Time, s.
    pub time: Vec<f64>,
    /// Joint positions, rad.
    pub q: Vec<[f64; NJ]>,
    /// Joint velocities, rad/s.
    pub qd: Vec<[f64; NJ]>,
    /// Bucket tip (r, z), m.
    pub tip: Vec<[f64; 2]>,
    /// Joint torques with the soil wrench, N m (`None` outside the joint range).
    pub tau: Vec<Option<[f64; NJ]>>,
    /// Pump flow, m^3/s.
    pub pump: Vec<f64>,
}

/// One keypoint's pose in the excavation plane.
#[derive(Debug, Clone, Copy)]
pub struct Mark {
    /// Tip (r, z), m.
    pub tip: [f64; 2],
    /// Heel, m.
    pub heel: [f64; 2],
    /// Bucket pin, m.
    pub pin: [f64; 2],
    /// Heading d_h (unit).
    pub heading: [f64; 2],
    /// Time, s.
    pub time: f64,
}

/// Everything `plan` computed for one scenario.
#[derive(Debug)]
pub struct PlanResult {
    /// Scenario name.
    pub scenario: String,
    /// Options.
    pub options: PlanOptions,
    /// Q.
    pub waypoints_per_segment: usize,
    /// The solver's answer.
    pub outcome: SqpOutcome,
    /// Per-iteration record.
    pub history: Vec<IterationRecord>,
    /// The 1 ms checker on the result (or why it could not check).
    pub report: Result<CheckReport, String>,
    /// Waypoint series of the result.
    pub series: Series,
    /// Keypoint poses of the result.
    pub marks: Vec<Mark>,
    /// Tip path of the initial trajectory.
    pub initial_tip: Vec<[f64; 2]>,
    /// Keypoints the solve started from, rad.
    pub initial_keypoints: Vec<[f64; NJ]>,
    /// Intervals the solve started from, s.
    pub initial_intervals: Vec<f64>,
    /// Terrain points (r, z), m.
    pub terrain: Vec<[f64; 2]>,
    /// Dig zone [r_min, r_max], m.
    pub dig_zone: [f64; 2],
    /// Swept volume W x shoelace area of the tips at k0, k1, k2, k4, m^3.
    pub swept_volume: f64,
    /// [V_min, V_max], m^3.
    pub volume_window: [f64; 2],
    /// Max over the waypoints of s(r) - z, m.
    pub max_depth: f64,
    /// Joint limits.
    pub limits: [JointLimits; NJ],
    /// Pump limit, m^3/s.
    pub pump_flow_max: f64,
    /// Soil smoothing of solver and checker.
    pub smoothing: SoilSmoothing,
    /// Time of the initial-trajectory search, us (`--init search`).
    pub init_time_us: Option<u64>,
    /// The factor on the speed, pump and torque limits of the search pass
    /// that gave the start: 1 for the strict pass, 1.6 or 2 for a relaxed
    /// one (joint speeds, pump flow or torques above their limits for the
    /// SQP to repair; `--init search`).
    pub init_relaxation: Option<f64>,
}

impl PlanResult {
    /// Checker verdict (false when the checker could not run).
    pub fn feasible(&self) -> bool {
        self.report.as_ref().is_ok_and(CheckReport::feasible)
    }

    /// Sum of the intervals, s.
    pub fn total_time(&self) -> f64 {
        self.outcome.intervals.iter().sum()
    }
}

fn mode_name(m: InterpolationMode) -> &'static str {
    match m {
        InterpolationMode::Paper => "paper",
        InterpolationMode::Smooth => "smooth",
    }
}

fn mark(model: &Model, data: &mut Data, q: &[f64; NJ], time: f64) -> Mark {
    let g = keypoint_geometry(model, data, q);
    Mark {
        tip: g.tip.rz(),
        heel: g.heel.rz(),
        pin: g.pin.rz(),
        heading: g.heading.rz(),
        time,
    }
}

fn tip_path(model: &Model, data: &mut Data, t: &Trajectory) -> Vec<[f64; 2]> {
    (0..t.n_waypoints())
        .filter_map(|i| t.state(i).ok())
        .map(|s| keypoint_geometry(model, data, &s.q).tip.rz())
        .collect()
}

/// W x clockwise shoelace area of the tips at k0, k1, k2, k4 (problem.md
/// constraint 1).
fn swept_volume(width: f64, marks: &[Mark]) -> f64 {
    if marks.len() < MIN_KEYPOINTS {
        return f64::NAN;
    }
    let p: [[f64; 2]; 4] = core::array::from_fn(|i| marks[DIG_KEYPOINTS[i]].tip);
    let mut area = 0.0;
    for i in 0..4 {
        let (a, b) = (p[i], p[(i + 1) % 4]);
        area += b[0] * a[1] - a[0] * b[1];
    }
    0.5 * width * area
}

/// Solves one scenario and evaluates the result.
pub fn plan_scenario(config: &Config, name: &str, o: &PlanOptions) -> Result<PlanResult, String> {
    let sc = config.scenario(name).map_err(|e| e.to_string())?;
    let p = &sc.params;
    let model = Model::new(&config.machine).map_err(|e| e.to_string())?;
    let smoothing = SoilSmoothing::default();
    let (soil, elements) =
        bucket_soil(&config.machine, p.soil, smoothing).map_err(|e| format!("{}: {e}", sc.name))?;
    let terrain =
        DefaultTerrain::new(&p.terrain).map_err(|e| format!("{}: terrain: {e}", sc.name))?;
    let linkage = Linkage::new(&config.machine.hydraulics);
    let problem = Problem {
        model: &model,
        scenario: p,
        surface: &terrain,
        soil: &soil,
        elements: &elements,
        linkage: &linkage,
        settings: Settings {
            pump_flow: o.pump_flow,
            distinct_velocity_rows_only: true,
            ..Settings::default()
        },
    };
    let interval = p.timing.initial_interval;
    let q = match o.waypoints {
        Some(q) => q,
        None => waypoints_for_step(interval, 0.02)
            .map_err(|e| format!("{}: initial_interval {interval} s: {e}", sc.name))?,
    };
    let mut init_time_us = None;
    let mut init_relaxation = None;
    let (k0, t0): (Vec<[f64; NJ]>, Vec<f64>) = match o.init {
        Init::Scenario => (
            p.initial_keypoints.to_vec(),
            vec![interval; p.initial_keypoints.len().saturating_sub(1)],
        ),
        Init::Search => {
            let t = Instant::now();
            let map = Box::new(DefaultReachabilityMap::build(&model));
            let settings = InitSettings {
                swing: p.initial_keypoints.first().map_or(0.0, |k| k[0]),
                ..InitSettings::for_planning(q)
            };
            let init = init::search(&problem, &*map, &settings)
                .map_err(|e| format!("{}: --init search: {e}", sc.name))?;
            init_time_us = Some(t.elapsed().as_micros() as u64);
            init_relaxation = Some(init.relaxation);
            (init.keypoints.to_vec(), init.intervals.to_vec())
        }
    };
    let mut ws = Box::new(DefaultSqpWorkspace::new(&model));
    let clock = Wall(Instant::now());
    let threads = PlanThreads::new(o.threads)?;
    let outcome = threads.run(|fork| {
        sqp::solve_forked(
            &problem,
            o.mode,
            q,
            &k0,
            &t0,
            false,
            &o.settings,
            &mut ws,
            &clock,
            fork,
        )
    });
    let history = ws.history().to_vec();
    drop(ws);

    let mut data = Data::new(&model);
    let report = check(
        &model,
        &mut data,
        p,
        &outcome.keypoints,
        &outcome.intervals,
        &CheckSettings {
            pump_flow: o.pump_flow,
            smoothing,
            ..CheckSettings::new(o.mode, q)
        },
    )
    .map_err(|e| e.to_string());

    let ctx = SoilContext {
        soil: &soil,
        surface: &terrain,
        elements: &elements,
    };
    let mut series = Series::default();
    let mut marks = Vec::new();
    if let Ok(traj) = Trajectory::new(o.mode, q, &outcome.keypoints, &outcome.intervals) {
        for i in 0..traj.n_waypoints() {
            let Ok(s) = traj.state(i) else { continue };
            let tip = keypoint_geometry(&model, &mut data, &s.q).tip.rz();
            let tau = rnea_with_soil(&model, &mut data, &ctx, &s.q, &s.qd, &s.qdd)
                .ok()
                .map(|(t, _)| t);
            series.time.push(s.time);
            series.q.push(s.q);
            series.qd.push(s.qd);
            series.tip.push(tip);
            series.tau.push(tau);
            series.pump.push(linkage.pump_flow(&s.q, &s.qd).total);
        }
        for (k, t) in traj.keypoints().iter().zip(traj.keypoint_times()) {
            marks.push(mark(&model, &mut data, k, *t));
        }
    }
    let initial_tip = Trajectory::new(o.mode, q, &k0, &t0)
        .map(|t| tip_path(&model, &mut data, &t))
        .unwrap_or_default();
    let max_depth = series
        .tip
        .iter()
        .map(|t| terrain.height(t[0]) - t[1])
        .fold(f64::NAN, f64::max);
    Ok(PlanResult {
        scenario: sc.name.clone(),
        options: *o,
        waypoints_per_segment: q,
        swept_volume: swept_volume(model.bucket.width, &marks),
        volume_window: [p.task.volume_min, p.task.volume_max],
        outcome,
        history,
        report,
        series,
        marks,
        initial_tip,
        initial_keypoints: k0,
        initial_intervals: t0,
        terrain: p.terrain.to_vec(),
        dig_zone: p.constraints.dig_zone_r,
        max_depth,
        limits: model.limits,
        pump_flow_max: linkage.pump_flow_max,
        smoothing,
        init_time_us,
        init_relaxation,
    })
}

fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

fn family_map(v: &[f64]) -> Value {
    let mut out = Map::new();
    for (f, x) in Family::ALL.iter().zip(v) {
        out.insert(f.name().into(), num(*x));
    }
    Value::Object(out)
}

/// The JSON report of one plan.
pub fn plan_json(r: &PlanResult) -> Value {
    let o = &r.outcome;
    let (family, field) = status_detail(&o.status);
    let violations = r.report.as_ref().ok().map(|rep| {
        let v: Vec<f64> = rep.families.iter().map(|f| f.max_violation()).collect();
        family_map(&v)
    });
    let violated: Vec<&str> = r
        .report
        .as_ref()
        .map(|rep| rep.violated().map(|(n, _)| n).collect())
        .unwrap_or_default();
    let history: Vec<Value> = r
        .history
        .iter()
        .map(|h| {
            json!({
                "cost": num(h.cost),
                "merit": num(h.merit),
                "trust_radius": num(h.trust_radius),
                "penalty": num(h.penalty),
                "qp_iterations": h.qp_iterations,
                "accepted": h.accepted,
                "ratio": num(h.ratio),
                "max_violation": family_map(&h.max_violation),
            })
        })
        .collect();
    let s = &r.series;
    let mut out = Map::new();
    out.insert("scenario".into(), json!(r.scenario));
    out.insert("mode".into(), json!(mode_name(r.options.mode)));
    out.insert("pump_flow".into(), json!(r.options.pump_flow));
    out.insert("init".into(), json!(r.options.init.name()));
    out.insert("init_time_us".into(), json!(r.init_time_us));
    out.insert(
        "init_relaxed".into(),
        json!(r.init_relaxation.map(|f| f > 1.0)),
    );
    out.insert("init_relaxation".into(), json!(r.init_relaxation));
    out.insert("status".into(), json!(o.status.name()));
    out.insert("infeasible_family".into(), json!(family));
    out.insert("invalid_input_field".into(), json!(field));
    out.insert("feasible".into(), json!(r.feasible()));
    out.insert("check_error".into(), json!(r.report.as_ref().err()));
    out.insert("violated".into(), json!(violated));
    out.insert("torque_cost".into(), json!(num(o.torque_cost)));
    out.insert(
        "checker_torque_cost".into(),
        json!(r.report.as_ref().ok().and_then(|rep| rep.torque_cost)),
    );
    out.insert("total_time".into(), json!(num(r.total_time())));
    out.insert("intervals".into(), json!(o.intervals.to_vec()));
    out.insert("keypoints".into(), json!(o.keypoints.to_vec()));
    out.insert(
        "keypoint_times".into(),
        json!(r.marks.iter().map(|m| m.time).collect::<Vec<_>>()),
    );
    out.insert(
        "keypoint_tips".into(),
        json!(r.marks.iter().map(|m| m.tip).collect::<Vec<_>>()),
    );
    out.insert(
        "keypoint_heels".into(),
        json!(r.marks.iter().map(|m| m.heel).collect::<Vec<_>>()),
    );
    out.insert(
        "keypoint_pins".into(),
        json!(r.marks.iter().map(|m| m.pin).collect::<Vec<_>>()),
    );
    out.insert(
        "keypoint_headings".into(),
        json!(r.marks.iter().map(|m| m.heading).collect::<Vec<_>>()),
    );
    out.insert(
        "waypoints_per_segment".into(),
        json!(r.waypoints_per_segment),
    );
    out.insert("swept_volume".into(), json!(num(r.swept_volume)));
    out.insert("volume_window".into(), json!(r.volume_window));
    out.insert("max_depth".into(), json!(num(r.max_depth)));
    out.insert("times".into(), json!(s.time));
    out.insert("tip_path".into(), json!(s.tip));
    out.insert("torques".into(), json!(s.tau));
    out.insert("velocities".into(), json!(s.qd));
    out.insert("positions".into(), json!(s.q));
    out.insert("pump_flow_series".into(), json!(s.pump));
    out.insert("pump_flow_max".into(), json!(r.pump_flow_max));
    out.insert("violations".into(), json!(violations));
    out.insert("iterations".into(), json!(o.iterations));
    out.insert("qp_solves".into(), json!(o.qp_solves));
    out.insert("qp_iterations".into(), json!(o.qp_iterations));
    out.insert("solve_time_us".into(), json!(o.solve_time_us));
    out.insert("threads".into(), json!(r.options.threads));
    out.insert(
        "max_violation_normalized".into(),
        json!(num(o.max_violation)),
    );
    out.insert("penalty".into(), json!(num(o.penalty)));
    out.insert("trust_radius".into(), json!(num(o.trust_radius)));
    out.insert("history".into(), json!(history));
    out.insert(
        "smoothing".into(),
        json!({
            "eps_v": r.smoothing.eps_v,
            "eps_h": r.smoothing.eps_h,
            "elements_per_plate": r.smoothing.elements_per_plate,
            "terrain_smoothing": 0.0,
        }),
    );
    out.insert("warm_started".into(), json!(o.warm_started));
    out.insert("initial_keypoints".into(), json!(r.initial_keypoints));
    out.insert("initial_intervals".into(), json!(r.initial_intervals));
    out.insert("initial_tip_path".into(), json!(r.initial_tip));
    Value::Object(out)
}

/// The one-screen summary.
pub fn summary(r: &PlanResult) -> String {
    let o = &r.outcome;
    let mut out = format!(
        "excavator plan: {} ({} mode, pump flow {}, init {}, Q = {})\n",
        r.scenario,
        mode_name(r.options.mode),
        if r.options.pump_flow { "on" } else { "off" },
        r.options.init.name(),
        r.waypoints_per_segment
    );
    let line = |k: &str, v: String| format!("  {k:<14} {v}\n");
    out += &line("status", o.status.to_string());
    out += &line(
        "feasible",
        match &r.report {
            Ok(rep) => format!(
                "{} (1 ms checker, {} grid points)",
                if rep.feasible() { "yes" } else { "NO" },
                rep.grid_points
            ),
            Err(e) => format!("NO (checker: {e})"),
        },
    );
    out += &line("torque cost", format!("{:.6e} N^2 m^2 s", o.torque_cost));
    out += &line("total time", format!("{:.3} s", r.total_time()));
    out += &line(
        "intervals",
        o.intervals
            .iter()
            .map(|t| format!("{t:.3}"))
            .collect::<Vec<_>>()
            .join(" ")
            + " s",
    );
    out += &line(
        "swept volume",
        format!(
            "{:.4} m^3 (window [{}, {}])",
            r.swept_volume, r.volume_window[0], r.volume_window[1]
        ),
    );
    out += &line(
        "max depth",
        format!("{:.4} m below the surface", r.max_depth),
    );
    out += &line(
        "iterations",
        format!(
            "{} (QP solves {}, interior-point iterations {})",
            o.iterations, o.qp_solves, o.qp_iterations
        ),
    );
    out += &line(
        "solve time",
        match r.init_time_us {
            Some(us) => format!(
                "{:.1} ms on {} thread(s) (initial-trajectory search {:.1} ms{})",
                o.solve_time_us as f64 / 1e3,
                r.options.threads,
                us as f64 / 1e3,
                match r.init_relaxation {
                    Some(f) if f > 1.0 => format!(
                        ", relaxed: its start may exceed speed, pump or torque limits up to {f} x"
                    ),
                    _ => String::new(),
                }
            ),
            None => format!(
                "{:.1} ms on {} thread(s)",
                o.solve_time_us as f64 / 1e3,
                r.options.threads
            ),
        },
    );
    if let Ok(rep) = &r.report {
        // The checker's values: angles in rad (headings and turns), not the
        // solver rows' units of `Family::unit`; shown as `excavator check` does.
        let v: Vec<String> = rep
            .violated()
            .map(|(n, f)| {
                let (unit, scale) = super::check::display_unit(f.family);
                format!("{n} (by {:.3e} {unit})", f.max_violation() * scale)
            })
            .collect();
        out += &line(
            "violated",
            if v.is_empty() {
                "none".into()
            } else {
                v.join(", ")
            },
        );
    }
    out
}

fn options(a: &PlanArgs) -> Result<PlanOptions, String> {
    let mut settings = SqpSettings::default();
    if let Some(n) = a.max_iterations {
        settings.max_iterations = n;
    }
    if let Some(ms) = a.time_budget_ms {
        settings.time_budget_us = Some(ms.saturating_mul(1000));
    }
    settings
        .validate()
        .map_err(|w| format!("solver settings: {w} is out of range"))?;
    if !(1..=2).contains(&a.threads) {
        return Err(format!("--threads {}: must be 1 or 2", a.threads));
    }
    if let Some(q) = a.waypoints {
        planner_core::trajectory::check_waypoints_per_segment(q)
            .map_err(|e| format!("--waypoints {q}: {e}"))?;
    }
    Ok(PlanOptions {
        mode: match a.mode {
            Mode::Paper => InterpolationMode::Paper,
            Mode::Smooth => InterpolationMode::Smooth,
        },
        pump_flow: a.pump_flow == Switch::On,
        init: a.init,
        waypoints: a.waypoints,
        settings,
        threads: a.threads,
    })
}

fn invalid(r: &PlanResult) -> Result<(), String> {
    match r.outcome.status {
        SqpStatus::InvalidInput(field) => Err(format!(
            "{}: the planner refused the input: {field}",
            r.scenario
        )),
        _ => Ok(()),
    }
}

fn compare(config: &Config, which: Compare, o: &PlanOptions, a: &PlanArgs) -> Result<(), String> {
    let (first, second) = match which {
        Compare::Exp2 => ("exp1_constraint_satisfaction", "exp2_variable_time"),
        Compare::Exp3 => ("exp3_soft_soil", "exp3_hard_soil"),
    };
    let report = JsonReport::create_if(a.json.as_deref(), "--json")?;
    let r1 = plan_scenario(config, first, o)?;
    let r2 = plan_scenario(config, second, o)?;
    print!("{}\n{}\n", summary(&r1), summary(&r2));
    let verdict = match which {
        Compare::Exp2 => format!(
            "Exp II: torque cost {:.4e} (variable time) vs {:.4e} (fixed): {}; duration {:.3} s vs {:.3} s: {}",
            r2.outcome.torque_cost,
            r1.outcome.torque_cost,
            if r2.outcome.torque_cost < r1.outcome.torque_cost { "lower" } else { "NOT lower" },
            r2.total_time(),
            r1.total_time(),
            if r2.total_time() < r1.total_time() { "shorter" } else { "not shorter" },
        ),
        Compare::Exp3 => format!(
            "Exp III: max depth {:.4} m (hard) vs {:.4} m (soft): {}",
            r2.max_depth,
            r1.max_depth,
            if r2.max_depth < r1.max_depth { "hard is shallower" } else { "hard is NOT shallower" },
        ),
    };
    println!("{verdict}");
    if let Some(report) = report {
        let v = json!({
            "compare": match which { Compare::Exp2 => "exp2", Compare::Exp3 => "exp3" },
            "verdict": verdict,
            "plans": [plan_json(&r1), plan_json(&r2)],
        });
        let path = report.path().to_path_buf();
        report.write(&v)?;
        println!("wrote {}", path.display());
    }
    invalid(&r1)?;
    invalid(&r2)?;
    if let Some(dir) = &a.svg {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let path = match which {
            Compare::Exp2 => {
                let p = dir.join("fig5_exp2.svg");
                plot_plan::fig5(&r1, &r2, &p)?;
                p
            }
            Compare::Exp3 => {
                let p = dir.join("fig6_exp3.svg");
                plot_plan::fig6(&r1, &r2, &p)?;
                p
            }
        };
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// Runs `plan` on a thread with a [`PLAN_STACK`] stack.
pub fn run(config: &Config, a: PlanArgs) -> Result<(), String> {
    std::thread::scope(|s| {
        std::thread::Builder::new()
            .name("plan".into())
            .stack_size(PLAN_STACK)
            .spawn_scoped(s, || run_on_thread(config, a))
            .map_err(|e| format!("cannot start the planning thread: {e}"))?
            .join()
            .map_err(thread_panicked("the planning"))?
    })
}

fn run_on_thread(config: &Config, a: PlanArgs) -> Result<(), String> {
    let o = options(&a)?;
    if let Some(which) = a.compare {
        return compare(config, which, &o, &a);
    }
    let name = a
        .scenario
        .as_deref()
        .ok_or("--scenario NAME|FILE is required")?;
    let report = JsonReport::create_if(a.json.as_deref(), "--json")?;
    let r = plan_scenario(config, name, &o)?;
    print!("{}", summary(&r));
    if let Some(report) = report {
        let path = report.path().to_path_buf();
        report.write(&plan_json(&r))?;
        println!("wrote {}", path.display());
    }
    invalid(&r)?;
    if let Some(dir) = &a.svg {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let files = [
            ("path.svg", plot_plan::path as fn(&PlanResult, &Path) -> _),
            ("history.svg", plot_plan::history),
            ("dynamics.svg", plot_plan::dynamics),
        ];
        for (file, draw) in files {
            let p = dir.join(file);
            draw(&r, &p)?;
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// The family an `Infeasible` status names and the field an `InvalidInput`
/// names, as the JSON reports (`infeasible_family`,
/// `invalid_input_field`) give them beside the bare status name. Shared
/// with `run` and `demo`.
pub fn status_detail(status: &SqpStatus) -> (Option<&'static str>, Option<&'static str>) {
    match *status {
        SqpStatus::Infeasible(f) => (Some(f.name()), None),
        SqpStatus::InvalidInput(w) => (None, Some(w)),
        _ => (None, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_status_names_its_family_or_field_beside_the_bare_name() {
        let infeasible = SqpStatus::Infeasible(Family::EntryHeading);
        assert_eq!(infeasible.name(), "infeasible");
        assert_eq!(status_detail(&infeasible), (Some("entry_heading"), None));
        let invalid = SqpStatus::InvalidInput("terrain");
        assert_eq!(status_detail(&invalid), (None, Some("terrain")));
        assert_eq!(status_detail(&SqpStatus::Converged), (None, None));
    }

    #[test]
    fn the_summary_states_the_checkers_violations_in_the_checkers_units() {
        // One SQP iteration in smooth mode on the trench leaves the tip's
        // path turning the wrong way: the checker measures that turn as an
        // angle (rad), while the solver's row for the family is a cross
        // product (m^2).
        let config = Config::load_default().expect("config/");
        let o = PlanOptions {
            mode: InterpolationMode::Smooth,
            pump_flow: true,
            init: Init::Scenario,
            waypoints: None,
            settings: SqpSettings {
                max_iterations: 1,
                ..SqpSettings::default()
            },
            threads: 1,
        };
        let r = std::thread::Builder::new()
            .stack_size(PLAN_STACK)
            .spawn(move || plan_scenario(&config, "trench_near_edge", &o))
            .expect("thread")
            .join()
            .expect("no panic")
            .expect("a plan");
        let rep = r.report.as_ref().expect("checked");
        let turn = rep.get(Family::TranslationMonotonic);
        assert!(!turn.satisfied(), "the test needs a violated turn");
        let text = summary(&r);
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with("violated"))
            .expect("a violated line");
        let expected = format!(
            "translation_monotonic (by {:.3e} deg turn)",
            turn.max_violation().to_degrees()
        );
        assert!(line.contains(&expected), "{line}\nexpected {expected}");
        assert!(!line.contains("m^2"), "{line}");
    }
}
