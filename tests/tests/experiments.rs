//! The paper's experiments I-III (problem.md) as acceptance tests of the
//! SQP, in paper and smooth mode, pump-flow constraint on and off; every
//! plan is judged by the independent 1 ms checker, not by the solver.
//! Figures are printed (`-- --nocapture`) for the README.
use excavator_tests::plan::{Fixture, Planned};
use planner_core::constraints::Family;
use planner_core::sqp::SqpStatus;
use planner_core::trajectory::InterpolationMode::{self, Paper, Smooth};

const MODES: [InterpolationMode; 2] = [Paper, Smooth];
const PUMP: [bool; 2] = [true, false];

fn label(mode: InterpolationMode, pump: bool) -> String {
    format!("{mode:?}, pump {}", if pump { "on" } else { "off" })
}

fn assert_good(p: &Planned, what: &str) {
    assert_eq!(p.outcome.status, SqpStatus::Converged, "{what}: status");
    let violated: Vec<_> = p
        .report
        .violated()
        .map(|(n, f)| (n, f.max_violation()))
        .collect();
    assert!(p.report.feasible(), "{what}: checker finds {violated:?}");
    let cost = p.report.torque_cost.expect("cost on the waypoints");
    assert!(
        (cost - p.outcome.torque_cost).abs() <= 1e-9 * cost,
        "{what}: solver cost {} vs checker {cost}",
        p.outcome.torque_cost
    );
}

#[test]
fn exp1_meets_the_volume_window_with_fixed_intervals() {
    let f = Fixture::new("exp1_constraint_satisfaction");
    for mode in MODES {
        for pump in PUMP {
            let what = format!("Exp I ({})", label(mode, pump));
            let p = f.plan(mode, pump);
            assert_good(&p, &what);
            let v = p.swept_volume();
            assert!((0.8 - 1e-6..=1.0 + 1e-6).contains(&v), "{what}: V = {v}");
            assert!(
                p.outcome.intervals.iter().all(|t| *t == 1.0),
                "{what}: intervals moved"
            );
            // The start is outside the window, the history ends inside it.
            let (k, t) = f.initial();
            let start = f.check(mode, pump, &k, &t);
            assert!(!start.get(Family::SweptVolume).satisfied(), "{what}: start");
            let last = p.history.last().expect("history");
            let sv = Family::SweptVolume.index();
            assert!(last.max_violation[sv] <= 1e-6, "{what}: {last:?}");
            println!(
                "{what}: J = {:.4e} N^2 m^2 s, V = {v:.4} m^3, {} iterations, {} us, cost per iteration {:?}",
                p.outcome.torque_cost,
                p.outcome.iterations,
                p.outcome.solve_time_us,
                p.history.iter().map(|h| format!("{:.4e}", h.cost)).collect::<Vec<_>>()
            );
        }
    }
}

#[test]
fn exp2_variable_time_costs_less_and_is_faster_with_the_pump_limit() {
    let fixed = Fixture::new("exp1_constraint_satisfaction");
    let free = Fixture::new("exp2_variable_time");
    for mode in MODES {
        for pump in PUMP {
            let what = format!("Exp II ({})", label(mode, pump));
            let a = fixed.plan(mode, pump);
            let b = free.plan(mode, pump);
            assert_good(&a, &what);
            assert_good(&b, &what);
            assert!(
                b.outcome.torque_cost < a.outcome.torque_cost,
                "{what}: variable {} >= fixed {}",
                b.outcome.torque_cost,
                a.outcome.torque_cost
            );
            let total: f64 = b.outcome.intervals.iter().sum();
            if pump {
                assert!(total < 6.0, "{what}: total time {total} s");
            }
            let lo = free.scenario.timing.interval_min;
            let hi = free.scenario.timing.interval_max;
            assert!(b.outcome.intervals.iter().all(|t| (lo..=hi).contains(t)));
            println!(
                "{what}: fixed J = {:.4e} (6.000 s), variable J = {:.4e} ({total:.3} s, ratio {:.3}), intervals {:?}",
                a.outcome.torque_cost,
                b.outcome.torque_cost,
                b.outcome.torque_cost / a.outcome.torque_cost,
                b.outcome.intervals
            );
        }
    }
}

#[test]
fn exp3_hard_soil_digs_shallower_than_soft() {
    let soft = Fixture::new("exp3_soft_soil");
    let hard = Fixture::new("exp3_hard_soil");
    assert_eq!(soft.initial(), hard.initial(), "same initial trajectory");
    for mode in MODES {
        for pump in PUMP {
            let what = format!("Exp III ({})", label(mode, pump));
            let s = soft.plan(mode, pump);
            let h = hard.plan(mode, pump);
            assert_good(&s, &what);
            assert_good(&h, &what);
            let ds = soft.max_depth(mode, &s.outcome.keypoints, &s.outcome.intervals);
            let dh = hard.max_depth(mode, &h.outcome.keypoints, &h.outcome.intervals);
            assert!(
                dh < ds,
                "{what}: hard {dh} m not shallower than soft {ds} m"
            );
            println!(
                "{what}: max depth soft {ds:.3} m, hard {dh:.3} m; J soft {:.4e}, hard {:.4e}",
                s.outcome.torque_cost, h.outcome.torque_cost
            );
        }
    }
}
