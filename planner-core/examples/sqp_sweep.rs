//! Every scenario of `config/scenarios/` in both modes: a cold plan from the reachability-map
//! search, then a warm replan after the terrain was lowered by that plan's
//! cut, each judged by the 1 ms checker (the warm one on the lowered
//! terrain). One line per case and the totals. Times are the fastest of
//! `SQP_SWEEP_REPEAT` runs (default 1), so indicative only (the benchmark
//! `--bench sqp` gives medians).
//!
//! `cargo run --release -p planner-core --example sqp_sweep -- [on|off|both]`
//! (pump-flow constraint, default on). `SQP_HISTORY=exp3_hard:paper` also
//! prints the iteration history of the matching cases;
//! `SQP_SWEEP_INIT=scenario` starts the cold plans from the scenario's own
//! initial trajectory (as the IPOPT comparison does) instead of the search;
//! `SQP_SWEEP_Q=20` plans with that many waypoints per segment (the onboard
//! `planner.waypoints_per_segment`) instead of a 0.02 s step;
//! `SQP_SWEEP_REPLAN_COLD=1` also plans each lowered terrain cold from the
//! search (the replan a warm start replaces) and counts the cases where the
//! warm replan was checker-feasible in fewer iterations and less time.
//! `SQP_SET=initial_penalty=30,stall_tolerance=2e-3` changes numeric
//! fields of the default `SqpSettings` for a tuning run (the fields are
//! listed in `settings_from_env`; the solver validates the result), and
//! `SQP_SET_WARM` changes them once more for the warm replans only.
mod common;

use std::time::Instant;

use planner_core::checker::{check, CheckSettings};
use planner_core::constraints::Family;
use planner_core::init::{search, DefaultReachabilityMap, InitSettings};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{ScenarioParams, SoilSmoothing};
use planner_core::soil::bucket_soil;
use planner_core::sqp::{
    self, dug_profile, shift_onto_terrain, DefaultSqpWorkspace, NoClock, SqpOutcome, SqpSettings,
};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{waypoints_for_step, InterpolationMode, Trajectory};

struct Machine {
    model: Model,
    linkage: Linkage,
}

/// The checker's verdict: "feasible" or the violated families.
fn verdict(
    m: &Machine,
    sc: &ScenarioParams,
    out: &SqpOutcome,
    mode: InterpolationMode,
    q: usize,
    pump_flow: bool,
) -> String {
    let mut data = Data::new(&m.model);
    let settings = CheckSettings {
        pump_flow,
        ..CheckSettings::new(mode, q)
    };
    common::verdict_text(&check(
        &m.model,
        &mut data,
        sc,
        &out.keypoints,
        &out.intervals,
        &settings,
    ))
}

fn print_history(ws: &DefaultSqpWorkspace, what: &str) {
    for (i, h) in ws.history().iter().enumerate() {
        let violated: Vec<String> = h
            .max_violation
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > 0.0)
            .map(|(f, v)| format!("{}={v:.2e}", Family::ALL[f].name()))
            .collect();
        println!(
            "  {what} {i:3} {:?} J={:.5e} merit={:.6} ratio={:.2} r={:.3e} mu={:.0e} qp={} accepted={} {}",
            h.phase,
            h.cost,
            h.merit,
            h.ratio,
            h.trust_radius,
            h.penalty,
            h.qp_iterations,
            h.accepted,
            violated.join(" ")
        );
    }
}

fn main() {
    let cfg = excavator_config::Config::load_default().expect("config/ loads");
    let model = Model::new(&cfg.machine).expect("model builds");
    let m = Machine {
        linkage: Linkage::new(&cfg.machine.hydraulics),
        model,
    };
    let map = DefaultReachabilityMap::build(&m.model);
    let mut data = Data::new(&m.model);
    let settings = settings_from_env("SQP_SET", SqpSettings::default());
    let warm_settings = settings_from_env("SQP_SET_WARM", settings);
    let pumps: &[bool] = match std::env::args().nth(1).as_deref() {
        Some("off") => &[false],
        Some("both") => &[true, false],
        None | Some("on") => &[true],
        Some(other) => common::fail(&format!(
            "{other:?}: expected the pump-flow constraint on, off or both"
        )),
    };
    let history = std::env::var("SQP_HISTORY").ok();
    // Each solve this many times, the fastest counted (a noisy machine).
    let repeat = common::count_from_env("SQP_SWEEP_REPEAT", 1);
    let scenario_init = match std::env::var("SQP_SWEEP_INIT").as_deref() {
        Err(_) | Ok("search") => false,
        Ok("scenario") => true,
        Ok(other) => common::fail(&format!(
            "SQP_SWEEP_INIT={other:?}: expected scenario or search"
        )),
    };
    // The onboard Q (config/runtime.toml) instead of the 0.02 s step.
    let fixed_q: Option<usize> = common::waypoints_from_env("SQP_SWEEP_Q");
    let replan_cold = match std::env::var("SQP_SWEEP_REPLAN_COLD").as_deref() {
        Err(_) | Ok("0") => false,
        Ok("1") => true,
        Ok(other) => common::fail(&format!("SQP_SWEEP_REPLAN_COLD={other:?}: expected 0 or 1")),
    };
    // Time (ms), iterations, cases the warm replan beat, cases.
    let mut replan_totals = (0.0, 0, 0, 0);
    let scenarios = cfg.scenario_paths().expect("config/scenarios lists");
    let mut ws = Box::new(DefaultSqpWorkspace::new(&m.model));
    let (mut cold_ms, mut warm_ms, mut cold_its, mut warm_its) = (0.0, 0.0, 0, 0);
    for &pump in pumps {
        for mode in [InterpolationMode::Smooth, InterpolationMode::Paper] {
            for path in &scenarios {
                let name = path.file_stem().and_then(|n| n.to_str()).unwrap_or("?");
                let mode_name = format!("{mode:?}").to_lowercase();
                let show = history.as_deref().is_some_and(|h| {
                    let (scenario, want) = h.split_once(':').unwrap_or((h, ""));
                    name.starts_with(scenario) && (want.is_empty() || want == mode_name)
                });
                let sc = cfg
                    .scenario(&path.display().to_string())
                    .expect("scenario loads")
                    .params;
                let (soil, elements) =
                    bucket_soil(&cfg.machine, sc.soil, SoilSmoothing::default()).unwrap();
                let q = fixed_q.unwrap_or_else(|| {
                    waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap()
                });
                let terrain = DefaultTerrain::new(&sc.terrain).unwrap();
                let init = InitSettings::for_planning(q);

                let p = common::planning_problem(
                    &m.model, &sc, &terrain, &soil, &elements, &m.linkage, pump,
                );
                let mut c_ms = f64::INFINITY;
                let mut cold = None;
                for _ in 0..repeat {
                    let t0 = Instant::now();
                    let (keypoints, intervals) = if scenario_init {
                        let n = sc.initial_keypoints.len().saturating_sub(1);
                        let t = sc.timing.initial_interval;
                        (sc.initial_keypoints.to_vec(), vec![t; n])
                    } else {
                        let Ok(start) = search(&p, &map, &init) else {
                            break;
                        };
                        (start.keypoints.to_vec(), start.intervals.to_vec())
                    };
                    cold = Some(sqp::solve(
                        &p, mode, q, &keypoints, &intervals, false, &settings, &mut ws, &NoClock,
                    ));
                    c_ms = c_ms.min(t0.elapsed().as_secs_f64() * 1e3);
                }
                let Some(cold) = cold else {
                    println!("{name:28} {mode_name:6} pump {pump}: search found no start");
                    continue;
                };
                if show {
                    print_history(&ws, "cold");
                }
                let cold_verdict = verdict(&m, &sc, &cold, mode, q, pump);

                let traj = Trajectory::new(mode, q, &cold.keypoints, &cold.intervals).unwrap();
                let mut lowered = terrain;
                let cut = dug_profile(&m.model, &mut data, &traj).unwrap();
                lowered.lower(&cut).unwrap();
                let mut sc_lowered = sc.clone();
                sc_lowered.terrain = lowered.points().iter().copied().collect();
                let lowered_p = common::planning_problem(
                    &m.model,
                    &sc_lowered,
                    &lowered,
                    &soil,
                    &elements,
                    &m.linkage,
                    pump,
                );
                let saved = ws.clone();
                let mut w_ms = f64::INFINITY;
                let mut warm = None;
                for _ in 0..repeat {
                    ws.clone_from(&saved);
                    let t1 = Instant::now();
                    let k = shift_onto_terrain(
                        &m.model,
                        &mut data,
                        &terrain,
                        &lowered,
                        &cold.keypoints,
                    )
                    .unwrap();
                    warm = Some(sqp::solve(
                        &lowered_p,
                        mode,
                        q,
                        &k,
                        &cold.intervals,
                        true,
                        &warm_settings,
                        &mut ws,
                        &NoClock,
                    ));
                    w_ms = w_ms.min(t1.elapsed().as_secs_f64() * 1e3);
                }
                let warm = warm.expect("at least one run");
                if show {
                    print_history(&ws, "warm");
                }
                let warm_verdict = verdict(&m, &sc_lowered, &warm, mode, q, pump);
                // What the warm start saves: a cold plan from the search on
                // the lowered terrain, the one a replan without it makes.
                let replan = if replan_cold {
                    let mut r_ms = f64::INFINITY;
                    let mut out = Err(String::new());
                    for _ in 0..repeat {
                        let t2 = Instant::now();
                        let start = match search(&lowered_p, &map, &init) {
                            Ok(start) => start,
                            Err(e) => {
                                out = Err(e.to_string());
                                break;
                            }
                        };
                        out = Ok((
                            start.relaxed(),
                            sqp::solve(
                                &lowered_p,
                                mode,
                                q,
                                &start.keypoints,
                                &start.intervals,
                                false,
                                &settings,
                                &mut ws,
                                &NoClock,
                            ),
                        ));
                        r_ms = r_ms.min(t2.elapsed().as_secs_f64() * 1e3);
                    }
                    match out {
                        Ok((relaxed, r)) => {
                            let v = verdict(&m, &sc_lowered, &r, mode, q, pump);
                            replan_totals.0 += r_ms;
                            replan_totals.1 += r.iterations;
                            replan_totals.2 += usize::from(
                                warm_verdict == "feasible"
                                    && warm.iterations < r.iterations
                                    && w_ms < r_ms,
                            );
                            replan_totals.3 += 1;
                            format!(
                                " | cold on the lowered terrain {:?} {} its {} QPs {r_ms:.0} ms J {:.6e} {v}{}",
                                r.status,
                                r.iterations,
                                r.qp_solves,
                                r.torque_cost,
                                if relaxed { " (relaxed start)" } else { "" }
                            )
                        }
                        Err(e) => format!(" | cold on the lowered terrain: {e}"),
                    }
                } else {
                    String::new()
                };
                println!(
                    "{name:28} {mode_name:6} pump {:3} | cold {:?} {} its {} QPs {} IPM {c_ms:.0} ms J {:.6e} {cold_verdict} | warm {:?} {} its {} QPs {} IPM {w_ms:.0} ms J {:.6e} {warm_verdict}{replan}",
                    if pump { "on" } else { "off" },
                    cold.status,
                    cold.iterations,
                    cold.qp_solves,
                    cold.qp_iterations,
                    cold.torque_cost,
                    warm.status,
                    warm.iterations,
                    warm.qp_solves,
                    warm.qp_iterations,
                    warm.torque_cost,
                );
                cold_ms += c_ms;
                warm_ms += w_ms;
                cold_its += cold.iterations;
                warm_its += warm.iterations;
            }
        }
    }
    println!("total: cold {cold_ms:.0} ms, {cold_its} iterations; warm {warm_ms:.0} ms, {warm_its} iterations");
    if replan_cold {
        let (ms, its, faster, cases) = replan_totals;
        println!(
            "cold on the lowered terrains: {ms:.0} ms, {its} iterations; the warm replan was feasible in fewer iterations and less time on {faster} of {cases}"
        );
    }
}

/// `base` with the overrides in the environment variable `var`
/// (`field=value`, comma-separated); a bad field, value or result stops the
/// run with a message naming it.
fn settings_from_env(var: &str, base: SqpSettings) -> SqpSettings {
    let mut settings = base;
    let Ok(spec) = std::env::var(var) else {
        return settings;
    };
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let Some((field, text)) = item.split_once('=') else {
            common::fail(&format!("{var}: {item:?} is not field=value"));
        };
        let value: f64 = match text.trim().parse() {
            Ok(v) => v,
            Err(_) => common::fail(&format!("{var}: {field}: {text:?} is not a number")),
        };
        let count = || {
            if value >= 0.0 && value.fract() == 0.0 {
                value as usize
            } else {
                common::fail(&format!("{var}: {field}: {text:?} is not a count"))
            }
        };
        match field.trim() {
            "max_iterations" => settings.max_iterations = count(),
            "max_trust_steps" => settings.max_trust_steps = count(),
            "stall_window" => settings.stall_window = count(),
            "continuation_q0" => settings.continuation_waypoints_per_segment[0] = count(),
            "continuation_q1" => settings.continuation_waypoints_per_segment[1] = count(),
            "continuation_eps_v0" => settings.continuation_eps_v[0] = value,
            "continuation_eps_v1" => settings.continuation_eps_v[1] = value,
            "initial_penalty" => settings.initial_penalty = value,
            "penalty_factor" => settings.penalty_factor = value,
            "initial_trust_radius" => settings.initial_trust_radius = value,
            "max_trust_radius" => settings.max_trust_radius = value,
            "interval_trust_scale" => settings.interval_trust_scale = value,
            "accept_ratio" => settings.accept_ratio = value,
            "improvement_tolerance" => settings.improvement_tolerance = value,
            "limit_margin" => settings.limit_margin = value,
            "feasibility_fraction" => settings.feasibility_fraction = value,
            "stall_tolerance" => settings.stall_tolerance = value,
            other => common::fail(&format!("{var}: unknown field {other:?}")),
        }
    }
    if let Err(field) = settings.validate() {
        common::fail(&format!("{var}: invalid settings: {field}"));
    }
    settings
}
