//! The SQP from the reachability-map initial trajectory on every scenario,
//! the warm-started replan after a cycle, and robustness to bad input.
use excavator_tests::plan::{Fixture, Planned};
use planner_core::constraints::Family;
use planner_core::init::{search, DefaultReachabilityMap, InitError, InitSettings};
use planner_core::model::Data;
use planner_core::sqp::{
    self, dug_profile, shift_onto_terrain, Clock, DefaultSqpWorkspace, SqpSettings, SqpStatus,
};
use planner_core::trajectory::{InterpolationMode, Trajectory};
use proptest::prelude::*;
use std::cell::Cell;

const SCENARIOS: [&str; 6] = [
    "exp1_constraint_satisfaction",
    "exp2_variable_time",
    "exp3_soft_soil",
    "exp3_hard_soil",
    "slope_bank_15deg",
    "trench_near_edge",
];

fn init(f: &Fixture, map: &DefaultReachabilityMap) -> Result<(Vec<[f64; 4]>, Vec<f64>), InitError> {
    let settings = InitSettings::for_planning(f.q);
    search(&f.problem(true), map, &settings).map(|i| (i.keypoints.to_vec(), i.intervals.to_vec()))
}

#[test]
fn every_scenario_plans_a_feasible_trajectory_from_the_search() {
    let mut ws = Box::new(DefaultSqpWorkspace::new(&Fixture::new(SCENARIOS[0]).model));
    let map = DefaultReachabilityMap::build(&Fixture::new(SCENARIOS[0]).model);
    for name in SCENARIOS {
        let f = Fixture::new(name);
        let (k, t) = init(&f, &map).unwrap_or_else(|e| panic!("{name}: init {e}"));
        for mode in [InterpolationMode::Smooth, InterpolationMode::Paper] {
            let p = f.plan_from(mode, true, &k, &t, false, &SqpSettings::default(), &mut ws);
            let violated: Vec<_> = p
                .report
                .violated()
                .map(|(n, s)| (n, s.max_violation()))
                .collect();
            assert!(
                matches!(
                    p.outcome.status,
                    SqpStatus::Converged | SqpStatus::IterationLimit
                ),
                "{name} {mode:?}: {}",
                p.outcome.status
            );
            assert!(p.report.feasible(), "{name} {mode:?}: {violated:?}");
            println!(
                "{name} {mode:?}: {} J = {:.4e} in {} iterations, {} us",
                p.outcome.status,
                p.outcome.torque_cost,
                p.outcome.iterations,
                p.outcome.solve_time_us
            );
        }
    }
}

#[test]
fn warm_replan_after_a_cycle_needs_fewer_iterations_than_cold() {
    let map = DefaultReachabilityMap::build(&Fixture::new(SCENARIOS[0]).model);
    for name in ["exp3_soft_soil", "exp1_constraint_satisfaction"] {
        let mut f = Fixture::new(name);
        let mode = InterpolationMode::Smooth;
        let mut ws = Box::new(DefaultSqpWorkspace::new(&f.model));
        let (k, t) = init(&f, &map).expect("init");
        let first = f.plan_from(mode, true, &k, &t, false, &SqpSettings::default(), &mut ws);
        assert!(first.report.feasible(), "{name}: first cycle");

        // The cycle digs: lower the terrain by the plan's tip path.
        let traj = Trajectory::new(
            mode,
            f.q,
            &first.outcome.keypoints,
            &first.outcome.intervals,
        )
        .unwrap();
        let mut data = Data::new(&f.model);
        let cut = dug_profile(&f.model, &mut data, &traj).expect("cut");
        let old = f.terrain;
        let dug = f.terrain.lower(&cut).expect("lower");
        assert!(dug > 0.1, "{name}: dug {dug} m^2");

        let shifted = shift_onto_terrain(
            &f.model,
            &mut data,
            &old,
            &f.terrain,
            &first.outcome.keypoints,
        )
        .expect("shift");
        let warm = f.plan_from(
            mode,
            true,
            &shifted,
            &first.outcome.intervals,
            true,
            &SqpSettings::default(),
            &mut ws,
        );
        let (kc, tc) = init(&f, &map).expect("init on the new terrain");
        let mut cold_ws = Box::new(DefaultSqpWorkspace::new(&f.model));
        let cold = f.plan_from(
            mode,
            true,
            &kc,
            &tc,
            false,
            &SqpSettings::default(),
            &mut cold_ws,
        );
        for (what, p) in [("warm", &warm), ("cold", &cold)] {
            let violated: Vec<_> = p
                .report
                .violated()
                .map(|(n, s)| (n, s.max_violation()))
                .collect();
            assert!(
                p.report.feasible(),
                "{name} {what}: {} {violated:?}",
                p.outcome.status
            );
        }
        assert!(
            warm.outcome.warm_started,
            "{name}: the QP did not start warm"
        );
        assert!(
            warm.outcome.iterations < cold.outcome.iterations,
            "{name}: warm {} iterations, cold {}",
            warm.outcome.iterations,
            cold.outcome.iterations
        );
        println!(
            "{name}: dug {dug:.3} m^2; warm {} iterations {} us J {:.4e}; cold {} iterations {} us J {:.4e}",
            warm.outcome.iterations,
            warm.outcome.solve_time_us,
            warm.outcome.torque_cost,
            cold.outcome.iterations,
            cold.outcome.solve_time_us,
            cold.outcome.torque_cost
        );
    }
}

/// Plans every scenario cold from the search (pump limit on) in `changed`
/// mode with `on` and with `off` and hands each pair to `compare`; in the
/// other mode, where the setting does not apply, asserts that both give
/// the same plan bit for bit.
fn compare_settings(
    on: &SqpSettings,
    off: &SqpSettings,
    changed: InterpolationMode,
    mut compare: impl FnMut(&str, &Planned, &Planned),
) {
    let unchanged = match changed {
        InterpolationMode::Smooth => InterpolationMode::Paper,
        InterpolationMode::Paper => InterpolationMode::Smooth,
    };
    let map = DefaultReachabilityMap::build(&Fixture::new(SCENARIOS[0]).model);
    let mut ws = Box::new(DefaultSqpWorkspace::new(&Fixture::new(SCENARIOS[0]).model));
    for name in SCENARIOS {
        let f = Fixture::new(name);
        let (k, t) = init(&f, &map).unwrap_or_else(|e| panic!("{name}: init {e}"));
        let a = f.plan_from(changed, true, &k, &t, false, on, &mut ws);
        let b = f.plan_from(changed, true, &k, &t, false, off, &mut ws);
        compare(name, &a, &b);
        let a = f.plan_from(unchanged, true, &k, &t, false, on, &mut ws);
        let b = f.plan_from(unchanged, true, &k, &t, false, off, &mut ws);
        let what = format!("{name} {unchanged:?}");
        assert_eq!(a.outcome.keypoints, b.outcome.keypoints, "{what}");
        assert_eq!(a.outcome.qp_solves, b.outcome.qp_solves, "{what}");
        assert_eq!(
            a.outcome.torque_cost.to_bits(),
            b.outcome.torque_cost.to_bits(),
            "{what}"
        );
    }
}

/// Smooth mode tries a rejected step scaled back to the shrunk region
/// before it solves the QP again: over the scenarios the plans need fewer
/// QP solves and stay feasible. Paper mode (second-order correction
/// instead) is the same plan bit for bit with the switch on or off.
#[test]
fn backtracking_saves_qp_solves_in_smooth_mode_only() {
    let on = SqpSettings::default();
    assert!(on.backtrack_rejected_steps, "on by default");
    let off = SqpSettings {
        backtrack_rejected_steps: false,
        ..on
    };
    let (mut qps_on, mut qps_off) = (0, 0);
    compare_settings(&on, &off, InterpolationMode::Smooth, |name, a, b| {
        assert!(a.report.feasible(), "{name}: backtracking plan infeasible");
        qps_on += a.outcome.qp_solves;
        qps_off += b.outcome.qp_solves;
        println!(
            "{name} smooth: {} QPs / {} iterations J {:.4e} with backtracking, {} / {} J {:.4e} without",
            a.outcome.qp_solves,
            a.outcome.iterations,
            a.outcome.torque_cost,
            b.outcome.qp_solves,
            b.outcome.iterations,
            b.outcome.torque_cost
        );
    });
    assert!(
        qps_on * 10 < qps_off * 9,
        "smooth mode: {qps_on} QP solves with backtracking, {qps_off} without"
    );
}

/// The second-order correction (paper mode) moves the keypoint rows
/// back onto their bounds by a least-norm step instead of a QP: over the
/// scenarios it saves iterations and QP solves against no correction,
/// and the plans stay feasible at about the same cost. Smooth mode (no
/// correction there) is the same plan bit for bit with the switch on or
/// off.
#[test]
fn the_second_order_correction_saves_paper_mode_iterations_without_a_qp() {
    let on = SqpSettings::default();
    assert!(on.second_order_correction, "on by default");
    let off = SqpSettings {
        second_order_correction: false,
        ..on
    };
    let (mut its_on, mut its_off, mut qps_on, mut qps_off) = (0, 0, 0, 0);
    let mut log_cost_ratio = 0.0;
    compare_settings(&on, &off, InterpolationMode::Paper, |name, a, b| {
        assert!(a.report.feasible(), "{name}: corrected plan infeasible");
        its_on += a.outcome.iterations;
        its_off += b.outcome.iterations;
        qps_on += a.outcome.qp_solves;
        qps_off += b.outcome.qp_solves;
        log_cost_ratio += (a.outcome.torque_cost / b.outcome.torque_cost).ln();
        println!(
            "{name} paper: {} iterations / {} QPs J {:.4e} with the correction, {} / {} J {:.4e} without",
            a.outcome.iterations,
            a.outcome.qp_solves,
            a.outcome.torque_cost,
            b.outcome.iterations,
            b.outcome.qp_solves,
            b.outcome.torque_cost
        );
    });
    let cost_ratio = (log_cost_ratio / SCENARIOS.len() as f64).exp();
    println!("cost with / without (geometric mean): {cost_ratio:.4}");
    assert!(
        its_on * 10 < its_off * 9 && qps_on < qps_off,
        "paper mode: {its_on} iterations and {qps_on} QP solves with the correction, \
         {its_off} and {qps_off} without"
    );
    assert!(
        cost_ratio < 1.02,
        "paper mode: cost {cost_ratio:.4} x without the correction"
    );
}

#[test]
fn garbage_gets_a_named_status() {
    let f = Fixture::new("exp1_constraint_satisfaction");
    let mut ws = Box::new(DefaultSqpWorkspace::new(&f.model));
    let (k, t) = f.initial();
    let s = SqpSettings::default();
    let mut nan = k.clone();
    nan[2][1] = f64::NAN;
    let out = f.plan_from_status(&nan, &t, &s, &mut ws);
    assert!(matches!(out, SqpStatus::InvalidInput(_)), "{out}");
    let out = f.plan_from_status(&k, &t[..3], &s, &mut ws);
    assert!(matches!(out, SqpStatus::InvalidInput(_)), "{out}");
    let out = f.plan_from_status(&k[..3], &t[..2], &s, &mut ws);
    assert!(matches!(out, SqpStatus::InvalidInput(_)), "{out}");
    let bad = SqpSettings {
        penalty_factor: 0.5,
        ..s
    };
    let out = f.plan_from_status(&k, &t, &bad, &mut ws);
    assert_eq!(out, SqpStatus::InvalidInput("penalty_factor (> 1)"));
    let bad = SqpSettings {
        stall_tolerance: f64::NAN,
        ..s
    };
    let out = f.plan_from_status(&k, &t, &bad, &mut ws);
    assert_eq!(
        out,
        SqpStatus::InvalidInput("stall_tolerance (finite, >= 0)")
    );

    // A volume window above what the bucket holds is rejected before solving.
    let mut big = Fixture::new("exp1_constraint_satisfaction");
    big.scenario.task.volume_min = 3.0 * big.model.bucket.capacity;
    big.scenario.task.volume_max = 4.0 * big.model.bucket.capacity;
    let out = big.plan_from_status(&k, &t, &s, &mut ws);
    assert_eq!(out, SqpStatus::Infeasible(Family::SweptVolume));
    // A NaN in the window is bad input, not an infeasible task.
    let mut nan = Fixture::new("exp1_constraint_satisfaction");
    nan.scenario.task.volume_min = f64::NAN;
    let out = nan.plan_from_status(&k, &t, &s, &mut ws);
    assert_eq!(
        out,
        SqpStatus::InvalidInput("volume_min <= volume_max, finite")
    );
    // More keypoints than a plan may have: named, not cut short (which
    // once indexed past the shortened copy and panicked).
    let long_k: Vec<_> = (0..=planner_core::params::MAX_KEYPOINTS)
        .map(|i| k[i.min(k.len() - 1)])
        .collect();
    let long_t = vec![1.0; long_k.len() - 1];
    let out = f.plan_from_status(&long_k, &long_t, &s, &mut ws);
    assert_eq!(out, SqpStatus::InvalidInput("keypoints: count"));

    // A dig zone out of reach: the search names it, and so does the SQP.
    let mut far = Fixture::new("exp1_constraint_satisfaction");
    far.scenario.constraints.dig_zone_r = [14.0, 15.0];
    let map = DefaultReachabilityMap::build(&far.model);
    match init(&far, &map) {
        Err(InitError::Unreachable { family }) => assert_eq!(family, Family::DigZone),
        other => panic!("unreachable dig zone: {other:?}"),
    }
    let out = far.plan_from_status(
        &k,
        &t,
        &SqpSettings {
            max_iterations: 30,
            ..s
        },
        &mut ws,
    );
    assert!(
        matches!(out, SqpStatus::Infeasible(_) | SqpStatus::IterationLimit),
        "{out}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    /// Random terrains, soils (0.3 x to 5 x the preset), volume windows: a
    /// status within the caps, never a panic; a feasible plan whenever the
    /// SQP says converged.
    #[test]
    fn random_tasks_end_within_the_caps(
        slope in -0.25f64..0.25,
        step in -0.4f64..0.4,
        step_at in 5.0f64..8.0,
        soil_scale in 0.3f64..5.0,
        vmin in 0.4f64..1.0,
        width in 0.1f64..0.4,
    ) {
        let mut f = Fixture::new("exp3_soft_soil");
        let pts = [[3.0, 0.0], [step_at, (step_at - 3.0) * slope], [step_at + 0.3, (step_at - 3.0) * slope + step], [12.0, (step_at - 3.0) * slope + step + (8.7 - step_at) * slope]];
        f.scenario.terrain = pts.iter().copied().collect();
        f.terrain = planner_core::terrain::DefaultTerrain::new(&pts).unwrap();
        f.scenario.soil.kp *= soil_scale;
        f.scenario.soil.kv *= soil_scale;
        f.soil = planner_core::soil::SoilModel::new(f.scenario.soil, planner_core::params::SoilSmoothing::default(), 9.81).unwrap();
        f.scenario.task.volume_min = vmin;
        f.scenario.task.volume_max = vmin + width;
        let map = DefaultReachabilityMap::build(&f.model);
        let settings = SqpSettings { max_iterations: 25, ..SqpSettings::default() };
        let mut ws = Box::new(DefaultSqpWorkspace::new(&f.model));
        let (k, t) = match init(&f, &map) {
            Ok(s) => s,
            Err(InitError::Unreachable { .. }) => return Ok(()),
            Err(e) => panic!("init: {e}"),
        };
        let p = f.plan_from(InterpolationMode::Smooth, true, &k, &t, false, &settings, &mut ws);
        prop_assert!(p.outcome.iterations <= settings.max_iterations);
        if p.outcome.status == SqpStatus::Converged {
            let violated: Vec<_> = p.report.violated().map(|(n, s)| (n, s.max_violation())).collect();
            prop_assert!(p.report.feasible(), "{:?}", violated);
        }
    }
}

/// A clock that advances 1 us per reading: a budget of `b` us runs out at
/// the `b`-th reading after the start, wherever the solve is then.
struct Ticks(Cell<u64>);

impl Clock for Ticks {
    fn now_us(&self) -> u64 {
        let t = self.0.get();
        self.0.set(t + 1);
        t
    }
}

#[test]
fn a_time_budget_ends_the_solve_wherever_it_runs_out_with_every_iteration_recorded() {
    let f = Fixture::new("exp1_constraint_satisfaction");
    let (k, t) = f.initial();
    let mut ws = Box::new(DefaultSqpWorkspace::new(&f.model));
    let problem = f.problem(true);
    // Budgets from the first iteration's top to deep inside the trust
    // steps of later ones (the clock is read at both places).
    for budget in 1..=60u64 {
        let settings = SqpSettings {
            time_budget_us: Some(budget),
            ..SqpSettings::default()
        };
        let out = sqp::solve(
            &problem,
            InterpolationMode::Paper,
            f.q,
            &k,
            &t,
            false,
            &settings,
            &mut ws,
            &Ticks(Cell::new(0)),
        );
        assert_eq!(out.status, SqpStatus::TimeLimit, "budget {budget}");
        let recorded = ws.history().iter().filter(|h| !h.restoration).count();
        assert_eq!(recorded, out.iterations, "budget {budget}");
        assert!(out
            .keypoints
            .iter()
            .flatten()
            .chain(&out.intervals)
            .all(|v| v.is_finite()));
    }
}

#[test]
fn the_default_workspace_holds_a_plan_of_the_most_keypoints_a_scenario_may_have() {
    // The configuration accepts up to MAX_KEYPOINTS keypoints; a solve on
    // the default workspace must then plan, not refuse the row count.
    let mut f = Fixture::new("exp3_soft_soil");
    let mut ws = Box::new(DefaultSqpWorkspace::new(&f.model));
    let (k, _) = f.initial();
    let mut long = k.clone();
    // Further lift keypoints above the last one: boom up, bucket curled on.
    while long.len() < planner_core::params::MAX_KEYPOINTS {
        let mut next = *long.last().unwrap();
        next[1] += 0.08;
        long.push(next);
    }
    let t = vec![1.0; long.len() - 1];
    // Every keypoint after the exit a lift keypoint: the most keypoint rows.
    f.scenario.constraints.lift_keypoints = (5..long.len()).collect();
    let settings = SqpSettings {
        max_iterations: 2,
        ..SqpSettings::default()
    };
    for mode in [InterpolationMode::Smooth, InterpolationMode::Paper] {
        for pump in [true, false] {
            let p = f.plan_from(mode, pump, &long, &t, false, &settings, &mut ws);
            assert!(
                !matches!(p.outcome.status, SqpStatus::InvalidInput(_)),
                "{mode:?}, pump {pump}: {} keypoints: {}",
                long.len(),
                p.outcome.status
            );
        }
    }
}
