//! Random dig tasks through a cold plan and successive warm replans, each
//! judged by the 1 ms checker: where the solver's `Converged` and the
//! checker disagree, and whether every solve stays within its caps.
//!
//! Each task takes a scenario of `config/scenarios/` and redraws its
//! terrain (2-6 breakpoints between 3.5 and 11.5 m, heights within
//! +-0.6 m), its soil (kp and kv 0.3-5 x, ks 0.5-1.5 x the preset), its
//! volume window, the mode, the pump limit and `Q` (20 or 50). It is then
//! planned cold from the search, and replanned warm on the terrain each
//! plan's cut leaves (`SQP_SOAK_CYCLES` plans in all, while they stay
//! checker-feasible and the lowered profile can be thinned to the terrain's
//! capacity within 1 cm, as the runtime's is).
//! One line per disagreement, then the totals.
//!
//! `cargo run --release -p planner-core --example sqp_soak` with
//! `SQP_SOAK_TASKS` (default 100), `SQP_SOAK_SEED` (default 1),
//! `SQP_SOAK_CYCLES` (default 4) and `SQP_SOAK_Q` (every task at that `Q`,
//! e.g. 10, which `config/runtime.toml` calls too coarse).
mod common;

use planner_core::checker::{check, CheckSettings};
use planner_core::init::{search, DefaultReachabilityMap, InitSettings};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use planner_core::sqp::{
    self, dug_profile, shift_onto_terrain, DefaultSqpWorkspace, NoClock, SqpOutcome, SqpSettings,
    SqpStatus,
};
use planner_core::terrain::{DefaultTerrain, TerrainError};
use planner_core::trajectory::{InterpolationMode, Trajectory};

/// The runtime's terrain goes through hil-sim's `DigTracker`, which lowers
/// into this many points and thins back within this tolerance (m); hil-sim
/// depends on planner-core, so the two values are repeated here.
const WIDE_POINTS: usize = 4 * planner_core::params::MAX_TERRAIN_POINTS;
const THINNING_TOLERANCE: f64 = 0.01;

/// SplitMix64: a reproducible stream from the seed, no dependency.
struct Draw(u64);

impl Draw {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    fn pick(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n - 1)
    }
}

#[derive(Default)]
struct Totals {
    solves: usize,
    no_start: usize,
    converged: usize,
    disagreements: usize,
    feasible: usize,
    over_cap: usize,
    terrain_full: usize,
}

fn main() {
    let tasks = common::count_from_env("SQP_SOAK_TASKS", 100);
    let cycles = common::count_from_env("SQP_SOAK_CYCLES", 4);
    let fixed_q = common::waypoints_from_env("SQP_SOAK_Q");
    let seed: u64 = match std::env::var("SQP_SOAK_SEED") {
        Err(_) => 1,
        Ok(v) => v.parse().unwrap_or_else(|_| {
            common::fail(&format!(
                "SQP_SOAK_SEED={v:?}: expected an unsigned integer"
            ))
        }),
    };
    let cfg = excavator_config::Config::load_default().expect("config/ loads");
    let model = Model::new(&cfg.machine).expect("model builds");
    let linkage = Linkage::new(&cfg.machine.hydraulics);
    let map = DefaultReachabilityMap::build(&model);
    let mut data = Data::new(&model);
    let mut ws = Box::new(DefaultSqpWorkspace::new(&model));
    let settings = SqpSettings::default();
    let scenarios = cfg.scenario_paths().expect("config/scenarios lists");
    let mut draw = Draw(seed);
    let mut t = Totals::default();
    for task in 0..tasks {
        let path = &scenarios[draw.pick(scenarios.len())];
        let name = path.file_stem().and_then(|n| n.to_str()).unwrap_or("?");
        let mut sc = cfg
            .scenario(&path.display().to_string())
            .expect("scenario loads")
            .params;
        let inner = 2 + draw.pick(5);
        let mut points = vec![[2.5, draw.range(-0.3, 0.3)]];
        for i in 0..inner {
            let r = 3.5 + (i as f64 + draw.range(0.1, 0.9)) * 8.0 / inner as f64;
            points.push([r, draw.range(-0.6, 0.6)]);
        }
        points.push([13.0, draw.range(-0.3, 0.3)]);
        sc.terrain = points.iter().copied().collect();
        sc.soil.kp *= draw.range(0.3, 5.0);
        sc.soil.kv *= draw.range(0.3, 5.0);
        sc.soil.ks *= draw.range(0.5, 1.5);
        sc.task.volume_min = draw.range(0.2, 1.1);
        sc.task.volume_max = sc.task.volume_min + draw.range(0.05, 0.5);
        let mode = [InterpolationMode::Smooth, InterpolationMode::Paper][draw.pick(2)];
        let pump = draw.pick(2) == 0;
        let q = fixed_q.unwrap_or([20, 50][draw.pick(2)]);
        let Ok((soil, elements)) = bucket_soil(&cfg.machine, sc.soil, SoilSmoothing::default())
        else {
            continue;
        };
        let mut terrain = DefaultTerrain::new(&points).expect("drawn terrain is valid");
        let mut before = terrain;
        let mut previous: Option<SqpOutcome> = None;
        for cycle in 0..cycles {
            let problem =
                common::planning_problem(&model, &sc, &terrain, &soil, &elements, &linkage, pump);
            let (keypoints, intervals, warm) = match &previous {
                Some(p) => {
                    match shift_onto_terrain(&model, &mut data, &before, &terrain, &p.keypoints) {
                        Ok(k) => (k.to_vec(), p.intervals.to_vec(), true),
                        Err(e) => {
                            println!("task {task} cycle {cycle}: shift refused: {e:?}");
                            break;
                        }
                    }
                }
                None => match search(&problem, &map, &InitSettings::for_planning(q)) {
                    Ok(s) => (s.keypoints.to_vec(), s.intervals.to_vec(), false),
                    Err(_) => {
                        t.no_start += 1;
                        break;
                    }
                },
            };
            let out = sqp::solve(
                &problem, mode, q, &keypoints, &intervals, warm, &settings, &mut ws, &NoClock,
            );
            t.solves += 1;
            if out.iterations > settings.max_iterations {
                t.over_cap += 1;
                println!(
                    "task {task} cycle {cycle}: {} iterations over the cap",
                    out.iterations
                );
            }
            let check_settings = CheckSettings {
                pump_flow: pump,
                ..CheckSettings::new(mode, q)
            };
            let report = check(
                &model,
                &mut data,
                &sc,
                &out.keypoints,
                &out.intervals,
                &check_settings,
            );
            let feasible = matches!(&report, Ok(r) if r.feasible());
            t.feasible += usize::from(feasible);
            if out.status == SqpStatus::Converged {
                t.converged += 1;
                if !feasible {
                    t.disagreements += 1;
                    let verdict = common::verdict_text(&report);
                    println!(
                        "task {task} cycle {cycle} ({name}, {mode:?}, pump {}, Q {q}, {}): Converged, checker: {verdict}",
                        if pump { "on" } else { "off" },
                        if warm { "warm" } else { "cold" }
                    );
                }
            }
            if !feasible {
                break;
            }
            let Ok(traj) = Trajectory::new(mode, q, &out.keypoints, &out.intervals) else {
                break;
            };
            let Ok(cut) = dug_profile(&model, &mut data, &traj) else {
                break;
            };
            before = terrain;
            match terrain.lower_thinned::<WIDE_POINTS>(&cut, THINNING_TOLERANCE) {
                Ok(_) => {}
                Err(TerrainError::TooManyPoints { .. }) => {
                    t.terrain_full += 1;
                    break;
                }
                Err(e) => {
                    println!("task {task} cycle {cycle}: terrain refused the cut: {e}");
                    break;
                }
            }
            sc.terrain = terrain.points().iter().copied().collect();
            previous = Some(out);
        }
    }
    println!(
        "{tasks} tasks, {} solves: no start {}, converged {}, converged but checker-infeasible {}, checker-feasible {}, over the iteration cap {}, stopped by a full terrain {}",
        t.solves, t.no_start, t.converged, t.disagreements, t.feasible, t.over_cap, t.terrain_full
    );
}
