//! All constraint rows with Jacobians for a 7-keypoint, Q = 50 trajectory
//! (paper and smooth mode), values only, one state's torque Jacobian, and
//! the 1 ms checker. `cargo bench -p planner-core --bench constraints`.
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

use planner_core::checker::{check, CheckSettings};
use planner_core::constraints::{evaluate, state_torque, Jacobians, Problem, Settings, Workspace};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use planner_core::terrain::{DefaultTerrain, SmoothedTerrain};
use planner_core::trajectory::{InterpolationMode, Trajectory};

fn bench(c: &mut Criterion) {
    let cfg = excavator_config::Config::load_default().unwrap();
    let sc = cfg.scenario("exp3_soft_soil").unwrap();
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
    let mut ws = Workspace::new(&model);
    for (name, mode) in [
        ("paper", InterpolationMode::Paper),
        ("smooth", InterpolationMode::Smooth),
    ] {
        let traj = Trajectory::new(mode, 50, &k, &t).unwrap();
        c.bench_function(&format!("constraints_jacobians_{name}_q50"), |b| {
            b.iter(|| {
                let mut s = 0.0;
                evaluate(&problem, black_box(&traj), &mut ws, Jacobians::Yes, |r| {
                    s += r.jacobian[9]
                })
                .unwrap();
                s
            })
        });
        c.bench_function(&format!("constraints_values_{name}_q50"), |b| {
            b.iter(|| {
                let mut s = 0.0;
                evaluate(&problem, black_box(&traj), &mut ws, Jacobians::No, |r| {
                    s += r.value
                })
                .unwrap();
                s
            })
        });
        c.bench_function(&format!("state_torque_{name}"), |b| {
            b.iter(|| {
                state_torque(&problem, black_box(&traj), 120, &mut ws)
                    .unwrap()
                    .tau[1]
            })
        });
        let mut data = Data::new(&model);
        let settings = CheckSettings::new(mode, 50);
        c.bench_function(&format!("checker_1ms_{name}"), |b| {
            b.iter(|| {
                check(&model, &mut data, &sc.params, black_box(&k), &t, &settings)
                    .unwrap()
                    .torque_cost
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
