//! FK, ID (tip wrench and soil), CRBA, the soil wrench and all derivatives
//! allocate nothing on the heap.
use excavator_tests::alloc::{allocations_in, Counting};
use planner_core::derivatives::rnea_derivatives;
use planner_core::dynamics::{crba, rnea, ExternalWrench};
use planner_core::kinematics::{
    forward_kinematics, heading, tip_jacobian_body, tip_jacobian_space,
};
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use planner_core::soil_dynamics::{rnea_derivatives_with_soil, rnea_with_soil, SoilContext};
use planner_core::terrain::DefaultTerrain;

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn model_algorithms_allocate_nothing() {
    let cfg = excavator_config::Config::load_default().unwrap();
    let sc = cfg.scenario("exp3_hard_soil").unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let mut d = Data::new(&model);
    let smoothing = SoilSmoothing::default();
    let (soil, elements) = bucket_soil(&cfg.machine, sc.params.soil, smoothing).unwrap();
    let terrain = DefaultTerrain::new(&sc.params.terrain).unwrap();
    let ctx = SoilContext {
        soil: &soil,
        surface: &terrain,
        elements: &elements,
    };
    let keypoints = sc.params.initial_keypoints.clone();
    let qd = [0.0, -0.05, 0.01, -0.4];
    let qdd = [0.0, 0.1, -0.2, 0.3];
    let tip = ExternalWrench::Tip {
        force: [-3e4, 0.0, 2e4],
        moment: [0.0, 1e3, 0.0],
    };
    let mut sink = 0.0;
    let n = allocations_in(|| {
        for q in keypoints.iter() {
            forward_kinematics(&model, &mut d, q).unwrap();
            sink += tip_jacobian_space(&d)[(0, 1)] + tip_jacobian_body(&d)[(3, 2)];
            sink += heading(&model, &d).x;
            sink += rnea(&model, &mut d, q, &qd, &qdd, &tip).unwrap()[1];
            sink += crba(&model, &mut d, q).unwrap()[(1, 1)];
            sink += rnea_derivatives(&model, &mut d, q, &qd, &qdd, &tip)
                .unwrap()
                .dtau_dq[(1, 2)];
            let (tau, load) = rnea_with_soil(&model, &mut d, &ctx, q, &qd, &qdd).unwrap();
            sink += tau[3] + load.tip.f.x;
            let (der, _) = rnea_derivatives_with_soil(&model, &mut d, &ctx, q, &qd, &qdd).unwrap();
            sink += der.dtau_dqd[(3, 3)];
            // Error paths too.
            let bad = [f64::NAN, q[1], q[2], q[3]];
            assert!(rnea_with_soil(&model, &mut d, &ctx, &bad, &qd, &qdd).is_err());
        }
    });
    assert!(sink.is_finite());
    assert_eq!(n, 0, "{n} heap allocations in the model algorithms");
}
