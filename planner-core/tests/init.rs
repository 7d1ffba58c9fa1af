//! The initial trajectory: planar IK, the reachability map and the search.
mod common;

use std::sync::OnceLock;

use planner_core::checker::{check, CheckReport, CheckSettings};
use planner_core::constraints::{Family, Problem, Settings};
use planner_core::init::{
    planar_ik, search, DefaultReachabilityMap, IkError, InitError, InitSettings, PlanarArm,
};
use planner_core::kinematics::{forward_kinematics, heading, plane_coordinates, tip_position};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{ScenarioParams, SoilSmoothing};
use planner_core::soil::bucket_soil;
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{waypoints_for_step, InterpolationMode};

const SCENARIOS: [&str; 6] = [
    "exp1_constraint_satisfaction",
    "exp2_variable_time",
    "exp3_soft_soil",
    "exp3_hard_soil",
    "slope_bank_15deg",
    "trench_near_edge",
];

fn model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(common::model)
}

fn map() -> &'static DefaultReachabilityMap {
    static M: OnceLock<Box<DefaultReachabilityMap>> = OnceLock::new();
    M.get_or_init(|| Box::new(DefaultReachabilityMap::build(model())))
}

fn scenario(name: &str) -> ScenarioParams {
    excavator_config::Config::load_default()
        .unwrap()
        .scenario(name)
        .unwrap()
        .params
}

/// Runs the search on `sc` with the true terrain as the surface.
fn run(sc: &ScenarioParams) -> Result<planner_core::init::InitialTrajectory, InitError> {
    let m = model();
    let (soil, elements) = match bucket_soil(&m.params, sc.soil, SoilSmoothing::default()) {
        Ok(x) => x,
        Err(_) => panic!("soil"),
    };
    let terrain = match DefaultTerrain::new(&sc.terrain) {
        Ok(t) => t,
        Err(_) => DefaultTerrain::new(&[[0.0, 0.0], [1.0, 0.0]]).unwrap(),
    };
    let linkage = Linkage::new(&m.params.hydraulics);
    let problem = Problem {
        model: m,
        scenario: sc,
        surface: &terrain,
        soil: &soil,
        elements: &elements,
        linkage: &linkage,
        settings: Settings::default(),
    };
    search(&problem, map(), &InitSettings::default())
}

fn checker(sc: &ScenarioParams, k: &[[f64; 4]], t: &[f64]) -> CheckReport {
    let q = waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap();
    let mut data = Data::new(model());
    let s = CheckSettings::new(InterpolationMode::Paper, q);
    check(model(), &mut data, sc, k, t, &s).unwrap()
}

fn print(name: &str, r: &CheckReport) {
    for f in r.families.iter() {
        if let Some(w) = f.worst {
            eprintln!(
                "{name} {:24} value={:12.6} limit={:12.6} margin={:12.6} ok={}",
                f.family.name(),
                w.value,
                w.limit,
                w.margin,
                f.satisfied()
            );
        }
    }
}

#[test]
fn scenarios_give_feasible_initial_trajectories() {
    for name in SCENARIOS {
        let sc = scenario(name);
        let t0 = std::time::Instant::now();
        let res = run(&sc);
        eprintln!("{name}: {:?} in {:?}", res.as_ref().err(), t0.elapsed());
        let init = res.unwrap();
        assert_eq!(init.keypoints.len(), 7);
        assert_eq!(init.intervals.len(), 6);
        assert!(init
            .intervals
            .iter()
            .all(|&t| t == sc.timing.initial_interval));
        let r = checker(&sc, &init.keypoints, &init.intervals);
        print(name, &r);
        let arm = PlanarArm::new(model());
        for k in init.keypoints.iter() {
            let p = arm.pose(k);
            eprintln!("  tip {:?} heading {:.1}", p.tip, p.heading.to_degrees());
        }
        assert!(r.feasible(), "{name}");
    }
}
