//! Cold plans (reachability-map search, then the SQP to convergence) and
//! warm replans (after the terrain was lowered by the cold plan's cut) for
//! every scenario, in smooth mode (the onboard default) and paper mode,
//! pump flow on. Medians and the slowest of N runs on two threads (each
//! evaluation pass split in halves, the second on `plan-threads`' spinning
//! helper, as `excavator` runs it), and the medians on one thread; the warm
//! / cold and two / one thread ratios are measured in the same run.
//!
//! `cargo bench -p planner-core --bench sqp` (N = 100) or
//! `SQP_BENCH_RUNS=10 cargo bench -p planner-core --bench sqp` for a quick look.
//! The trajectories have `Q` waypoints per segment for a 0.02 s step
//! (problem.md's default, 50 at the scenarios' 1 s intervals);
//! `SQP_BENCH_Q=20` times the onboard `Q` (`planner.waypoints_per_segment`
//! in `config/runtime.toml`) instead.
// The bench checks no plans, so it leaves the verdict helper unused.
#[allow(dead_code)]
#[path = "../examples/common/mod.rs"]
mod common;

use std::time::Instant;

use plan_threads::PlanThreads;
use planner_core::init::{search, DefaultReachabilityMap, InitSettings};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use planner_core::sqp::{
    self, dug_profile, shift_onto_terrain, DefaultSqpWorkspace, NoClock, SqpSettings,
};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{waypoints_for_step, InterpolationMode, Trajectory};

const SCENARIOS: [&str; 6] = [
    "exp1_constraint_satisfaction",
    "exp2_variable_time",
    "exp3_soft_soil",
    "exp3_hard_soil",
    "slope_bank_15deg",
    "trench_near_edge",
];

fn stats(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    (v[v.len() / 2], v[v.len() - 1])
}

fn main() {
    let runs = common::count_from_env("SQP_BENCH_RUNS", 100);
    let fixed_q: Option<usize> = common::waypoints_from_env("SQP_BENCH_Q");
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let linkage = Linkage::new(&cfg.machine.hydraulics);
    let map = DefaultReachabilityMap::build(&model);
    let mut data = Data::new(&model);
    let settings = SqpSettings::default();
    println!(
        "SQP workspace {} bytes, reachability map {} bytes, {runs} runs each, Q = {}",
        DefaultSqpWorkspace::BYTES,
        DefaultReachabilityMap::BYTES,
        fixed_q.map_or("0.02 s step".to_string(), |q| q.to_string())
    );
    println!("| scenario | mode | cold median (ms) | cold max (ms) | cold its | warm median (ms) | warm max (ms) | warm its | warm / cold | cold, 1 thread (ms) | warm, 1 thread (ms) | 2 / 1 threads, cold | 2 / 1 threads, warm |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    // Each run times both thread counts, alternating which goes first.
    let threads = [PlanThreads::new(2).unwrap(), PlanThreads::new(1).unwrap()];
    for mode in [InterpolationMode::Smooth, InterpolationMode::Paper] {
        for name in SCENARIOS {
            let sc = cfg.scenario(name).unwrap().params;
            let (soil, elements) =
                bucket_soil(&cfg.machine, sc.soil, SoilSmoothing::default()).unwrap();
            let q = fixed_q
                .unwrap_or_else(|| waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap());
            let terrain = DefaultTerrain::new(&sc.terrain).unwrap();
            let init_settings = InitSettings::for_planning(q);
            let mut ws = Box::new(DefaultSqpWorkspace::new(&model));
            let mut cold_t = [Vec::new(), Vec::new()];
            let mut cold_its = [0; 2];
            let mut plan = None;
            for run in 0..runs {
                for f in [run % 2, 1 - run % 2] {
                    let t0 = Instant::now();
                    let p = common::planning_problem(
                        &model, &sc, &terrain, &soil, &elements, &linkage, true,
                    );
                    let start = search(&p, &map, &init_settings).unwrap();
                    let out = threads[f].run(|fork| {
                        sqp::solve_forked(
                            &p,
                            mode,
                            q,
                            &start.keypoints,
                            &start.intervals,
                            false,
                            &settings,
                            &mut ws,
                            &NoClock,
                            fork,
                        )
                    });
                    cold_t[f].push(t0.elapsed().as_secs_f64() * 1e3);
                    cold_its[f] = out.iterations;
                    plan = Some(out);
                }
            }
            // The same plan with either thread count.
            assert_eq!(cold_its[0], cold_its[1], "{name}: thread counts disagree");
            let plan = plan.unwrap();
            let saved = ws.clone();
            let traj = Trajectory::new(mode, q, &plan.keypoints, &plan.intervals).unwrap();
            let cut = dug_profile(&model, &mut data, &traj).unwrap();
            let mut lowered = terrain;
            lowered.lower(&cut).unwrap();
            let mut warm_t = [Vec::new(), Vec::new()];
            let mut warm_its = [0; 2];
            for run in 0..runs {
                for f in [run % 2, 1 - run % 2] {
                    ws.clone_from(&saved);
                    let t0 = Instant::now();
                    let k =
                        shift_onto_terrain(&model, &mut data, &terrain, &lowered, &plan.keypoints)
                            .unwrap();
                    let p = common::planning_problem(
                        &model, &sc, &lowered, &soil, &elements, &linkage, true,
                    );
                    let out = threads[f].run(|fork| {
                        sqp::solve_forked(
                            &p,
                            mode,
                            q,
                            &k,
                            &plan.intervals,
                            true,
                            &settings,
                            &mut ws,
                            &NoClock,
                            fork,
                        )
                    });
                    warm_t[f].push(t0.elapsed().as_secs_f64() * 1e3);
                    warm_its[f] = out.iterations;
                }
            }
            assert_eq!(warm_its[0], warm_its[1], "{name}: thread counts disagree");
            let [(cm, cx), (cm1, _)] = cold_t.map(stats);
            let [(wm, wx), (wm1, _)] = warm_t.map(stats);
            println!(
                "| {name} | {mode:?} | {cm:.1} | {cx:.1} | {} | {wm:.1} | {wx:.1} | {} | {:.2} | {cm1:.1} | {wm1:.1} | {:.2} | {:.2} |",
                cold_its[0],
                warm_its[0],
                wm / cm,
                cm / cm1,
                wm / wm1
            );
        }
    }
}
