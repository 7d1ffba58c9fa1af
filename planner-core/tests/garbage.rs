//! Bad numbers never panic: NaN, infinities, huge values and angles out of
//! the joint range give typed errors, and every `Ok` is finite.
mod common;

use planner_core::derivatives::rnea_derivatives;
use planner_core::dynamics::{crba, rnea, ExternalWrench};
use planner_core::error::StateError;
use planner_core::kinematics::forward_kinematics;
use planner_core::model::Data;
use planner_core::params::SoilSmoothing;
use planner_core::soil::{BucketElements, SoilModel};
use planner_core::soil_dynamics::{
    rnea_derivatives_with_soil, rnea_with_soil, DynamicsError, SoilContext,
};
use planner_core::terrain::DefaultTerrain;
use proptest::prelude::*;

fn any_number() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -4.0..4.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop::num::f64::ANY,
        1 => -1e300..1e300f64,
    ]
}

fn vec4() -> impl Strategy<Value = [f64; 4]> {
    [any_number(), any_number(), any_number(), any_number()]
}

/// Joint angles: mostly inside each joint's range, so that the `Ok` branches
/// below (finite results from finite, in-range angles with garbage rates,
/// accelerations and forces) are exercised; `vec4()` alone lands all four
/// angles in range in about 1 case of 3000.
fn joint_angles() -> impl Strategy<Value = [f64; 4]> {
    let lim = common::machine().limits();
    let angle = |j: usize| {
        prop_oneof![
            4 => lim[j].q_min..=lim[j].q_max,
            1 => any_number(),
        ]
    };
    [angle(0), angle(1), angle(2), angle(3)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn algorithms_never_panic(q in joint_angles(), qd in vec4(), qdd in vec4(), f in [any_number(), any_number(), any_number()]) {
        let model = common::model();
        let mut d = Data::new(&model);
        let ext = ExternalWrench::Tip { force: f, moment: [0.0, 1.0, 0.0] };
        let in_range = model.check_position(&q).is_ok();
        match forward_kinematics(&model, &mut d, &q) {
            Ok(()) => prop_assert!(d.tip.translation.iter().all(|x| x.is_finite())),
            Err(e) => {
                let typed = matches!(e, StateError::NonFinite { .. } | StateError::OutOfRange { .. });
                prop_assert!(!in_range && typed);
            }
        }
        if let Ok(t) = rnea(&model, &mut d, &q, &qd, &qdd, &ext) {
            prop_assert!(t.iter().all(|x| x.is_finite()));
        }
        if let Ok(m) = crba(&model, &mut d, &q) {
            prop_assert!(m.iter().all(|x| x.is_finite()));
        }
        if let Ok(der) = rnea_derivatives(&model, &mut d, &q, &qd, &qdd, &ext) {
            prop_assert!(der.dtau_dq.iter().all(|x| x.is_finite()));
        }
        let cfg = excavator_config::Config::load_default().unwrap();
        let soil = SoilModel::new(cfg.soils["hard"], SoilSmoothing::default(), 9.81).unwrap();
        let el = BucketElements::<40>::new(&cfg.machine.bucket_shape, 10).unwrap();
        let terrain = DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).unwrap();
        let ctx = SoilContext { soil: &soil, surface: &terrain, elements: &el };
        match rnea_with_soil(&model, &mut d, &ctx, &q, &qd, &qdd) {
            Ok((t, load)) => prop_assert!(t.iter().chain(load.base.f.iter()).all(|x| x.is_finite())),
            Err(DynamicsError::State(_)) | Err(DynamicsError::Soil(_)) => {}
        }
        if let Ok((der, _)) = rnea_derivatives_with_soil(&model, &mut d, &ctx, &q, &qd, &qdd) {
            prop_assert!(der.dtau_dqd.iter().all(|x| x.is_finite()));
        }
    }
}

#[test]
fn out_of_range_and_nan_are_named() {
    let model = common::model();
    let mut d = Data::new(&model);
    let e = forward_kinematics(&model, &mut d, &[0.0, 0.3, -3.0, -0.8]).unwrap_err();
    assert!(matches!(e, StateError::OutOfRange { joint: 2, .. }));
    assert!(format!("{e}").contains("stick"), "{e}");
    let e = rnea(
        &model,
        &mut d,
        &[0.0, 0.3, -1.2, -0.8],
        &[1e300; 4],
        &[0.0; 4],
        &ExternalWrench::None,
    )
    .unwrap_err();
    assert_eq!(e, StateError::Overflow);
}
