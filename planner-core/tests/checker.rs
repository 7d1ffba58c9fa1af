//! The independent fine-grid checker: the scenarios' own claims, drawn cases.
mod common;

use planner_core::checker::{check, CheckError, CheckReport, CheckSettings};
use planner_core::constraints::Family;
use planner_core::model::{Data, Model};
use planner_core::params::{MachineParams, ScenarioParams};
use planner_core::trajectory::{waypoints_for_step, InterpolationMode};

const SCENARIOS: [&str; 6] = [
    "exp1_constraint_satisfaction",
    "exp2_variable_time",
    "exp3_soft_soil",
    "exp3_hard_soil",
    "slope_bank_15deg",
    "trench_near_edge",
];

fn run(model: &Model, sc: &ScenarioParams, mode: InterpolationMode) -> CheckReport {
    let q = waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap();
    let intervals = vec![sc.timing.initial_interval; sc.initial_keypoints.len() - 1];
    let mut data = Data::new(model);
    check(
        model,
        &mut data,
        sc,
        &sc.initial_keypoints,
        &intervals,
        &CheckSettings::new(mode, q),
    )
    .unwrap()
}

/// Families the scenario README counts as kinematic (the `[initial]` claim).
fn kinematic(f: Family) -> bool {
    !matches!(f, Family::Torque | Family::PumpFlow)
}

fn print(name: &str, r: &CheckReport) {
    for f in r.families.iter() {
        if let Some(w) = f.worst {
            eprintln!(
                "{name} {:?} {:24} n={:6} value={:12.6} limit={:12.6} margin={:12.6} at {:?}",
                r.mode,
                f.family.name(),
                f.rows,
                w.value,
                w.limit,
                w.margin,
                w.location
            );
        }
    }
    eprintln!(
        "{name} {:?} cost {:?} boom {:?} stick {:?} out of range {}",
        r.mode, r.torque_cost, r.boom_clearance, r.stick_clearance, r.out_of_range_states
    );
}

#[test]
fn initial_trajectories_match_the_scenario_claims() {
    // The claims are about the keypoints joined as in the paper (README:
    // "evaluated on the keypoints"), so paper mode; exp1 = exp2 violate the
    // swept volume only, the other four are kinematically feasible.
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    for name in SCENARIOS {
        let sc = cfg.scenario(name).unwrap();
        let r = run(&model, &sc.params, InterpolationMode::Paper);
        print(name, &r);
        let violated: Vec<&str> = r
            .violated()
            .filter(|(_, f)| kinematic(f.family))
            .map(|(n, _)| n)
            .collect();
        let claimed: Vec<&str> = sc.initial.violates.iter().map(String::as_str).collect();
        assert_eq!(violated, claimed, "{name}");
        assert_eq!(sc.initial.feasible, claimed.is_empty());
        // The stated swept volume and depths.
        if let Some(st) = &sc.initial.stated {
            let v = r.get(Family::SweptVolume).worst.unwrap().value;
            assert!(
                (v - st.swept_volume).abs() < 1e-3,
                "{name}: V {v} vs {}",
                st.swept_volume
            );
        }
        // README: every initial trajectory fits the pump (peak 5.9-6.8 of 7 l/s).
        let pump = r.get(Family::PumpFlow).worst.unwrap();
        assert!(
            pump.value > 5.8e-3 && pump.value < 7.0e-3,
            "{name}: pump {}",
            pump.value
        );
        assert!(r.torque_cost.unwrap() > 0.0);
        assert_eq!(r.out_of_range_states, 0);
    }
}

#[test]
fn smooth_mode_initial_trajectories_are_reported() {
    // The spline through the same keypoints overshoots: reported, not claimed.
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let sc = cfg.scenario("trench_near_edge").unwrap();
    let r = run(&model, &sc.params, InterpolationMode::Smooth);
    print("trench_near_edge", &r);
    // The bucket swings past its lower stop between k5 and k6.
    let jl = r.get(Family::JointLimits).worst.unwrap();
    assert!(jl.value < -2.4 && jl.location.joint == Some(3), "{jl:?}");
    assert!(r.out_of_range_states > 0);
    assert!(r.torque_cost.is_none());
    assert!(!r.feasible());
}

#[test]
fn pump_flow_off_is_reported_but_not_enforced() {
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let sc = cfg.scenario("exp3_soft_soil").unwrap();
    let q = waypoints_for_step(1.0, 0.02).unwrap();
    let mut data = Data::new(&model);
    let mut s = CheckSettings::new(InterpolationMode::Paper, q);
    // Twice as fast: the pump cannot keep up.
    let t = vec![0.5; 6];
    let on = check(
        &model,
        &mut data,
        &sc.params,
        &sc.params.initial_keypoints,
        &t,
        &s,
    )
    .unwrap();
    assert!(!on.get(Family::PumpFlow).satisfied());
    s.pump_flow = false;
    let off = check(
        &model,
        &mut data,
        &sc.params,
        &sc.params.initial_keypoints,
        &t,
        &s,
    )
    .unwrap();
    assert_eq!(on.get(Family::PumpFlow), off.get(Family::PumpFlow));
    assert!(off.violated().all(|(n, _)| n != "pump_flow"));
}

#[test]
fn junctions_use_the_q_grid_acceleration_not_the_1ms_grid() {
    // Short intervals make the junction accelerations dominate the torque.
    // The checker evaluates each junction with a_i on the plan's Q grid:
    // its peak grows with Q and stays far below the dv / 1 ms artefact.
    use planner_core::soil::{BucketElements, SoilModel};
    use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};
    use planner_core::terrain::DefaultTerrain;
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let sc = cfg.scenario("exp3_hard_soil").unwrap();
    let k = sc.params.initial_keypoints.clone();
    let t = vec![0.4; 6];
    let mut data = Data::new(&model);
    let peak = |q: usize, data: &mut Data| {
        let s = CheckSettings::new(InterpolationMode::Paper, q);
        let r = check(&model, data, &sc.params, &k, &t, &s).unwrap();
        let w = r.get(Family::Torque).worst.unwrap();
        (w.value.abs(), w.location)
    };
    let (p5, _) = peak(5, &mut data);
    let (p20, loc) = peak(20, &mut data);
    assert!(p20 > 1.5 * p5, "{p20} vs {p5}");
    let i = loc.keypoint.expect("peak at a junction");
    let j = loc.joint.unwrap();
    // The same junction with dv / 1 ms instead.
    let v = |s: usize| -> [f64; 4] { std::array::from_fn(|c| (k[s + 1][c] - k[s][c]) / t[s]) };
    let (vin, vout) = (
        if i == 0 { [0.0; 4] } else { v(i - 1) },
        if i == 6 { [0.0; 4] } else { v(i) },
    );
    let a: [f64; 4] = std::array::from_fn(|c| (vout[c] - vin[c]) / 1e-3);
    let soil = SoilModel::new(sc.params.soil, Default::default(), cfg.machine.gravity).unwrap();
    let el = BucketElements::<40>::new(&cfg.machine.bucket_shape, 10).unwrap();
    let terrain = DefaultTerrain::new(&sc.params.terrain).unwrap();
    let ctx = SoilContext {
        soil: &soil,
        surface: &terrain,
        elements: &el,
    };
    let (tau, _) = rnea_with_soil(&model, &mut data, &ctx, &k[i], &vout, &a).unwrap();
    assert!(tau[j].abs() > 2.0 * p20, "{} vs {p20}", tau[j]);
}

#[test]
fn bad_plans_and_terrains_are_typed_errors() {
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let sc = cfg.scenario("exp1_constraint_satisfaction").unwrap();
    let mut data = Data::new(&model);
    let s = CheckSettings::new(InterpolationMode::Paper, 10);
    let k = sc.params.initial_keypoints.clone();
    let mut bad = k.clone();
    bad[2][1] = f64::NAN;
    assert!(matches!(
        check(&model, &mut data, &sc.params, &bad, &[1.0; 6], &s),
        Err(CheckError::Trajectory(_))
    ));
    for t in [0.0, -1.0] {
        let mut iv = vec![1.0; 6];
        iv[3] = t;
        assert!(matches!(
            check(&model, &mut data, &sc.params, &k, &iv, &s),
            Err(CheckError::Trajectory(_))
        ));
    }
    let mut p = sc.params.clone();
    p.terrain.clear();
    assert!(matches!(
        check(&model, &mut data, &p, &k, &[1.0; 6], &s),
        Err(CheckError::Terrain(_))
    ));
    let mut p = sc.params.clone();
    p.terrain[1][0] = p.terrain[0][0];
    assert!(matches!(
        check(&model, &mut data, &p, &k, &[1.0; 6], &s),
        Err(CheckError::Terrain(_))
    ));
    let mut p = sc.params.clone();
    p.task.volume_min = f64::NAN;
    let e = check(&model, &mut data, &p, &k, &[1.0; 6], &s).unwrap_err();
    assert!(matches!(e, CheckError::Scenario { .. }), "{e:?}");
    assert!(e.to_string().contains("volume_min"), "{e}");
    let mut p = sc.params.clone();
    p.constraints.dig_zone_r = [8.0, 5.0];
    assert!(matches!(
        check(&model, &mut data, &p, &k, &[1.0; 6], &s),
        Err(CheckError::Scenario { what }) if what.contains("dig_zone_r")
    ));
    let mut p = sc.params.clone();
    p.task.volume_min = 10.0;
    p.task.volume_max = 12.0;
    let e = check(&model, &mut data, &p, &k, &[1.0; 6], &s).unwrap_err();
    assert!(matches!(
        e,
        CheckError::TaskInfeasible {
            family: Family::SweptVolume,
            ..
        }
    ));
    assert!(e.to_string().contains("capacity"));
    let mut s2 = s;
    s2.grid_step = 0.0;
    assert!(matches!(
        check(&model, &mut data, &sc.params, &k, &[1.0; 6], &s2),
        Err(CheckError::GridStep { .. })
    ));
}

mod garbage {
    use super::*;
    use planner_core::constraints::{summarize, Problem, Settings, Workspace};
    use planner_core::linkage::Linkage;
    use planner_core::params::SoilSmoothing;
    use planner_core::soil::{BucketElements, SoilModel};
    use planner_core::terrain::DefaultTerrain;
    use planner_core::trajectory::Trajectory;
    use proptest::prelude::*;

    fn value() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => -3.0..3.0f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(-1e300),
            1 => Just(0.0),
            1 => -1.0..0.0f64,
        ]
    }

    fn interval() -> impl Strategy<Value = f64> {
        prop_oneof![
            40 => 0.3..2.0f64,
            1 => Just(0.0),
            1 => -2.0..0.0f64,
            1 => Just(f64::NAN),
            1 => Just(1e-300),
            1 => Just(1e300),
        ]
    }

    fn terrain() -> impl Strategy<Value = Vec<[f64; 2]>> {
        prop_oneof![
            3 => Just(vec![[3.0, 0.0], [12.0, 0.0]]),
            1 => Just(vec![]),
            1 => Just(vec![[3.0, 0.0]]),
            1 => Just(vec![[3.0, 0.0], [2.0, 0.0]]),
            1 => prop::collection::vec([value(), value()], 0..6),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn garbage_gives_typed_errors_never_a_panic(
            n in prop_oneof![4 => Just(7usize), 1 => 0usize..11],
            corrupt in prop::collection::vec((0usize..40, value()), 0..3),
            jitter in prop::collection::vec(-0.3..0.3f64, 40),
            t in prop::collection::vec(interval(), 0..11),
            kill in 0usize..4,
            ter in terrain(),
            smooth in any::<bool>(),
            q in 0usize..70,
        ) {
            let cfg = excavator_config::Config::load_default().unwrap();
            let model = Model::new(&cfg.machine).unwrap();
            let mut sc = cfg.scenario("exp1_constraint_satisfaction").unwrap().params;
            // Near the initial keypoints (often outside the joint range), a few entries garbage.
            let base = sc.initial_keypoints.clone();
            let mut k: Vec<[f64; 4]> = (0..n)
                .map(|i| {
                    let mut q = base[i % base.len()];
                    for j in 1..4 {
                        q[j] += jitter[4 * i + j];
                    }
                    q
                })
                .collect();
            for (at, v) in corrupt.into_iter().take(kill) {
                if at / 4 < k.len() {
                    k[at / 4][at % 4] = v;
                }
            }
            // Mostly the right number of intervals.
            let t: Vec<f64> = if t.len() % 5 == 0 { t } else { (0..n.saturating_sub(1)).map(|i| t.get(i).copied().unwrap_or(1.0)).collect() };
            sc.terrain.clear();
            for p in ter.iter().take(64) {
                sc.terrain.push(*p).unwrap();
            }
            let mode = if smooth { InterpolationMode::Smooth } else { InterpolationMode::Paper };
            let mut s = CheckSettings::new(mode, q);
            s.grid_step = 0.01;
            let mut data = Data::new(&model);
            let r = check(&model, &mut data, &sc, &k, &t, &s);
            // Every failure is typed; a valid plan on a valid terrain is checked.
            let plan_ok = Trajectory::new(mode, q, &k, &t).is_ok();
            let terrain_ok = DefaultTerrain::new(&sc.terrain).is_ok();
            match &r {
                Err(CheckError::Trajectory(_)) => prop_assert!(!plan_ok),
                Err(CheckError::Terrain(_)) => prop_assert!(plan_ok && !terrain_ok),
                Err(CheckError::Keypoints { .. }) => prop_assert!(k.len() < 7),
                Err(CheckError::GridStep { .. }) => {} // plans longer than 1000 s at 10 ms
                Err(e) => prop_assert!(false, "unexpected {e}"),
                Ok(_) => prop_assert!(plan_ok && terrain_ok),
            }
            // The constraint rows on the same input: Ok or a typed error.
            if let (Ok(traj), Ok(terrain)) = (Trajectory::new(mode, q.clamp(1, 8), &k, &t), DefaultTerrain::new(&sc.terrain)) {
                let soil = SoilModel::new(sc.soil, SoilSmoothing::default(), cfg.machine.gravity).unwrap();
                let el = BucketElements::<40>::new(&cfg.machine.bucket_shape, 10).unwrap();
                let linkage = Linkage::new(&cfg.machine.hydraulics);
                let p = Problem { model: &model, scenario: &sc, surface: &terrain, soil: &soil, elements: &el, linkage: &linkage, settings: Settings::default() };
                let mut ws = Workspace::new(&model);
                let _ = summarize(&p, &traj, &mut ws).map(|s| s.feasible());
            }
        }
    }
}

#[test]
fn a_still_tip_has_no_direction_and_the_turn_is_measured_across_it() {
    use planner_core::init::PlanarArm;
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let arm = PlanarArm::new(&model);
    let mut sc = cfg.scenario("exp3_hard_soil").unwrap().params;
    let translation = |sc: &ScenarioParams| {
        let r = run(&model, sc, InterpolationMode::Paper);
        *r.get(Family::TranslationMonotonic)
    };
    assert_eq!(translation(&sc).rows, 3);
    let at = |k: &[f64; 4], tip: [f64; 2]| {
        let heading = arm.pose(k).heading;
        let q = arm.solve(tip, heading).unwrap();
        [k[0], q[0], q[1], q[2]]
    };
    let tip = |k: &[f64; 4]| arm.pose(k).tip;
    let kp = sc.initial_keypoints.clone();
    let (b, c, d) = (tip(&kp[1]), tip(&kp[2]), tip(&kp[4]));
    // The bucket turns about its standing tip from c to k3: two turns, the
    // second from b->c to k3->d, clockwise as in the scenario.
    sc.initial_keypoints[3] = at(&kp[3], c);
    let still = translation(&sc);
    assert_eq!(still.rows, 2);
    let bc = [c[0] - b[0], c[1] - b[1]];
    let cd = [d[0] - c[0], d[1] - c[1]];
    let across = (bc[0] * cd[1] - bc[1] * cd[0]).atan2(bc[0] * cd[0] + bc[1] * cd[1]);
    assert!(across < 0.0, "{across}");
    assert!(still.satisfied(), "{still:?}");
    // From the standing tip back along the drag: a reversal, pi.
    sc.initial_keypoints[4] = at(&kp[4], [c[0] - 0.5 * bc[0], c[1] - 0.5 * bc[1]]);
    let back = translation(&sc);
    assert_eq!(back.rows, 2);
    assert!(
        (back.max_violation() - std::f64::consts::PI).abs() < 1e-6,
        "{back:?}"
    );
}

/// exp3_hard_soil's initial plan with the boom's lower stop moved to
/// `1e-7` rad above k4's boom angle (the lowest of the plan): k4 is then
/// outside the range by far less than the joint-limit tolerance (1e-6 rad),
/// so the plan still meets constraint 10, and every other state stays in
/// range. Returns the machine, the scenario and the junction state at k4
/// (incoming and outgoing velocity, Q-grid acceleration).
fn hard_soil_with_boom_stop_at_k4() -> (MachineParams, ScenarioParams, [f64; 4], [f64; 4], [f64; 4])
{
    let cfg = excavator_config::Config::load_default().unwrap();
    let sc = cfg.scenario("exp3_hard_soil").unwrap().params;
    let k = &sc.initial_keypoints;
    let lowest = (0..k.len())
        .min_by(|&a, &b| k[a][1].total_cmp(&k[b][1]))
        .unwrap();
    assert_eq!(lowest, 4);
    let mut mp = cfg.machine;
    mp.boom.limits.q_min = k[4][1] + 1e-7;
    // The junction at k4 as the checker evaluates it (Q = 50, T = 1 s).
    let qf = 50.0;
    let t = sc.timing.initial_interval;
    let vin: [f64; 4] = std::array::from_fn(|j| (k[4][j] - k[3][j]) / t);
    let vout: [f64; 4] = std::array::from_fn(|j| (k[5][j] - k[4][j]) / t);
    let a: [f64; 4] = std::array::from_fn(|j| (vout[j] - vin[j]) / (t / qf));
    (mp, sc, vin, vout, a)
}

#[test]
fn checker_evaluates_torque_at_keypoints_within_the_joint_limit_tolerance() {
    use planner_core::soil::{BucketElements, SoilModel};
    use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};
    use planner_core::terrain::DefaultTerrain;
    let (mut mp, sc, vin, vout, a) = hard_soil_with_boom_stop_at_k4();
    let k = sc.initial_keypoints.clone();
    // The boom torque at the k4 junction, on the original machine.
    let mdl0 = Model::new(&excavator_config::Config::load_default().unwrap().machine).unwrap();
    let mut data = Data::new(&mdl0);
    let soil = SoilModel::new(sc.soil, Default::default(), mp.gravity).unwrap();
    let el = BucketElements::<40>::new(&mp.bucket_shape, 10).unwrap();
    let terrain = DefaultTerrain::new(&sc.terrain).unwrap();
    let ctx = SoilContext {
        soil: &soil,
        surface: &terrain,
        elements: &el,
    };
    let peak = [vin, vout]
        .iter()
        .map(|v| {
            rnea_with_soil(&mdl0, &mut data, &ctx, &k[4], v, &a)
                .unwrap()
                .0[1]
                .abs()
        })
        .fold(0.0, f64::max);
    // A boom torque limit 2 % below that junction torque.
    mp.boom.limits.torque_max = peak / 1.02;
    let intervals = vec![sc.timing.initial_interval; k.len() - 1];
    let settings = CheckSettings::new(InterpolationMode::Paper, 50);
    let mdl = Model::new(&mp).unwrap();
    let r = check(&mdl, &mut data, &sc, &k, &intervals, &settings).unwrap();
    // Constraint 10 holds within its tolerance ...
    let jl = r.get(Family::JointLimits);
    assert!(jl.satisfied(), "{jl:?}");
    // ... so the state at k4 is a legal state, and its torque (2 % over
    // the limit: twenty times the 0.1 % tolerance) must be checked.
    let tq = r.get(Family::Torque);
    eprintln!(
        "torque: {tq:?}\nout of range states: {}",
        r.out_of_range_states
    );
    assert!(
        !tq.satisfied(),
        "torque over its limit at k4 passed: {tq:?}"
    );
    assert_eq!(tq.worst.unwrap().location.keypoint, Some(4));
    assert!(!r.feasible());
    assert!(
        r.torque_cost.is_some(),
        "a plan within its limits has a cost"
    );
    assert_eq!(r.out_of_range_states, 0);
}
