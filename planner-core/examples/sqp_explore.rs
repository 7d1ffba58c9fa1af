//! Solves one scenario and prints the iteration history:
//! `cargo run --release -p planner-core --example sqp_explore -- exp1_constraint_satisfaction paper on`.
use std::time::Instant;

use planner_core::checker::{check, CheckSettings};
use planner_core::constraints::{Problem, Settings};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use planner_core::sqp::{self, Clock, DefaultSqpWorkspace, SqpSettings};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{waypoints_for_step, InterpolationMode};

struct Wall(Instant);
impl Clock for Wall {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args
        .get(1)
        .map_or("exp1_constraint_satisfaction", |s| s.as_str());
    let mode = match args.get(2).map(|s| s.as_str()) {
        Some("smooth") => InterpolationMode::Smooth,
        _ => InterpolationMode::Paper,
    };
    let pump = args.get(3).map(|s| s.as_str()) != Some("off");
    let cfg = excavator_config::Config::load_default().unwrap();
    let sc = cfg.scenario(name).unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let (soil, elements) = bucket_soil(
        &cfg.machine,
        sc.params.soil,
        SoilSmoothing {
            eps_v: std::env::var("SQP_EPSV")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(1e-3),
            ..SoilSmoothing::default()
        },
    )
    .unwrap();
    let terrain = DefaultTerrain::new(&sc.params.terrain).unwrap();
    let linkage = Linkage::new(&cfg.machine.hydraulics);
    let width = std::env::var("SQP_SMOOTH")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(0.0);
    let smoothed = planner_core::terrain::SmoothedTerrain::new(&terrain, width);
    let problem = Problem {
        model: &model,
        scenario: &sc.params,
        surface: &smoothed,
        soil: &soil,
        elements: &elements,
        linkage: &linkage,
        settings: Settings {
            pump_flow: pump,
            distinct_velocity_rows_only: true,
            ..Settings::default()
        },
    };
    let mut k = sc.params.initial_keypoints.clone();
    if let Ok(path) = std::env::var("SQP_START") {
        // {"keypoints": [[..4..] x 7], ...}: the first 28 numbers.
        let text = std::fs::read_to_string(path).unwrap();
        let body = &text[text.find("keypoints").unwrap()..];
        let nums: Vec<f64> = body
            .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e' || c == '+'))
            .filter_map(|t| t.parse().ok())
            .take(28)
            .collect();
        for (m, kp) in k.iter_mut().enumerate() {
            kp.copy_from_slice(&nums[4 * m..4 * m + 4]);
        }
    }
    let t = vec![sc.params.timing.initial_interval; k.len() - 1];
    let q = waypoints_for_step(sc.params.timing.initial_interval, 0.02).unwrap();
    let mut ws = Box::new(DefaultSqpWorkspace::new(&model));
    println!("workspace {} bytes", DefaultSqpWorkspace::BYTES);
    let mut set = SqpSettings::default();
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    if let Ok(v) = std::env::var("SQP_LEVELS") {
        let l: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
        set.continuation_eps_v = [0.0; 3];
        set.continuation_eps_v[..l.len()].copy_from_slice(&l);
    }
    if let Some(v) = env("SQP_STALL") {
        set.stall_tolerance = v;
    }
    if let Some(v) = env("SQP_ITS") {
        set.max_iterations = v as usize;
    }
    if let Some(v) = env("SQP_SOC") {
        set.second_order_correction = v > 0.0;
    }
    if let Some(v) = env("SQP_QN") {
        set.quasi_newton = v > 0.0;
    }
    if let Some(v) = env("SQP_CONT") {
        set.continuation_eps_v = [v, 0.0, 0.0];
    }
    if let Some(v) = env("SQP_R0") {
        set.initial_trust_radius = v;
    }
    if let Some(v) = env("SQP_RMAX") {
        set.max_trust_radius = v;
    }
    if let Some(v) = env("SQP_MU") {
        set.initial_penalty = v;
    }
    if let Some(v) = env("SQP_TOL") {
        set.improvement_tolerance = v;
    }
    if let Some(v) = env("SQP_TSCALE") {
        set.interval_trust_scale = v;
    }
    let clock = Wall(Instant::now());
    let out = sqp::solve(&problem, mode, q, &k, &t, false, &set, &mut ws, &clock);
    for (i, h) in ws.history().iter().enumerate() {
        let worst = h
            .max_violation
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > 0.0)
            .map(|(f, v)| {
                format!(
                    "{}={:.2e}",
                    planner_core::constraints::Family::ALL[f].name(),
                    v
                )
            })
            .collect::<Vec<_>>()
            .join(" ");
        println!(
            "{i:2} J={:.4e} merit={:.5} r={:.3e} mu={:.0e} qp={} acc={} {}",
            h.cost, h.merit, h.trust_radius, h.penalty, h.qp_iterations, h.accepted, worst
        );
    }
    println!(
        "{:?} J={:.4e} its={} qp_solves={} qp_its={} viol={:.3} worst={:?} {} us",
        out.status,
        out.torque_cost,
        out.iterations,
        out.qp_solves,
        out.qp_iterations,
        out.max_violation,
        out.worst_family,
        out.solve_time_us
    );
    println!("intervals {:?}", out.intervals);
    let mut data = Data::new(&model);
    let rep = check(
        &model,
        &mut data,
        &sc.params,
        &out.keypoints,
        &out.intervals,
        &CheckSettings {
            pump_flow: pump,
            ..CheckSettings::new(mode, q)
        },
    )
    .unwrap();
    println!(
        "checker feasible={} J={:?} violated={:?}",
        rep.feasible(),
        rep.torque_cost,
        rep.violated()
            .map(|(n, f)| (n, f.max_violation()))
            .collect::<Vec<_>>()
    );
    // warm replan from the result
    let t1 = Instant::now();
    let out2 = sqp::solve(
        &problem,
        mode,
        q,
        &out.keypoints,
        &out.intervals,
        true,
        &set,
        &mut ws,
        &clock,
    );
    println!(
        "warm re-solve: {:?} its={} qp_solves={} qp_its={} {} us (wall {:?}) {:?}",
        out2.status,
        out2.iterations,
        out2.qp_solves,
        out2.qp_iterations,
        out2.solve_time_us,
        t1.elapsed(),
        ws
    );
    let mut times = Vec::new();
    let reps: usize = std::env::var("SQP_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    for _ in 0..reps {
        let c = Wall(Instant::now());
        let o = sqp::solve(&problem, mode, q, &k, &t, false, &set, &mut ws, &c);
        times.push(o.solve_time_us);
    }
    times.sort();
    if reps > 0 {
        println!("cold median {} us", times[reps / 2]);
    }
}
