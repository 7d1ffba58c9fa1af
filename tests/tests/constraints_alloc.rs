//! Evaluating every constraint row with Jacobians, the per-state torque
//! Jacobian and the fine-grid checker allocate nothing on the heap.
use excavator_tests::alloc::{allocations_in, Counting};
use planner_core::checker::{check, CheckSettings};
use planner_core::constraints::{
    evaluate, state_torque, summarize, Jacobians, Problem, Settings, Workspace,
};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use planner_core::terrain::{DefaultTerrain, SmoothedTerrain};
use planner_core::trajectory::{InterpolationMode, Trajectory};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn constraints_and_checker_allocate_nothing() {
    let cfg = excavator_config::Config::load_default().unwrap();
    let sc = cfg.scenario("slope_bank_15deg").unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let smoothing = SoilSmoothing::default();
    let (soil, elements) = bucket_soil(&cfg.machine, sc.params.soil, smoothing).unwrap();
    let terrain = DefaultTerrain::new(&sc.params.terrain).unwrap();
    let smooth = SmoothedTerrain::new(&terrain, 0.5);
    let linkage = Linkage::new(&cfg.machine.hydraulics);
    let problem = Problem {
        model: &model,
        scenario: &sc.params,
        surface: &smooth,
        soil: &soil,
        elements: &elements,
        linkage: &linkage,
        settings: Settings::default(),
    };
    let k = sc.params.initial_keypoints.clone();
    let t = [1.0; 6];
    let paper = Trajectory::new(InterpolationMode::Paper, 20, &k, &t).unwrap();
    let spline = Trajectory::new(InterpolationMode::Smooth, 20, &k, &t).unwrap();
    let mut ws = Workspace::new(&model);
    let mut data = Data::new(&model);
    let mut rows = 0usize;
    let mut sink = 0.0;
    let mut feasible = 0;
    let n = allocations_in(|| {
        for traj in [&paper, &spline] {
            evaluate(&problem, traj, &mut ws, Jacobians::Yes, |r| {
                rows += 1;
                sink += r.jacobian[5];
            })
            .unwrap();
            sink += summarize(&problem, traj, &mut ws).unwrap().families[0].rows as f64;
            sink += state_torque(&problem, traj, 3, &mut ws).unwrap().tau[1];
            let s = CheckSettings::new(traj.mode(), 20);
            let r = check(&model, &mut data, &sc.params, &k, &t, &s).unwrap();
            feasible += usize::from(r.feasible());
            sink += r.torque_cost.unwrap_or(0.0);
        }
        // Error paths too.
        let mut bad = k.clone();
        bad[0][2] = f64::NAN;
        let s = CheckSettings::new(InterpolationMode::Paper, 20);
        assert!(check(&model, &mut data, &sc.params, &bad, &t, &s).is_err());
    });
    assert!(sink.is_finite() && rows > 1000 && feasible >= 1);
    assert_eq!(n, 0, "{n} heap allocations");
}
