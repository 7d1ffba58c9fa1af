//! The SQP's evaluation passes split over two threads: the same plan bit
//! for bit as on one, and halves that add up to the whole.
use std::time::Instant;

use excavator_tests::plan::Fixture;
use plan_threads::PlanThreads;
use planner_core::constraints::{evaluate, Family, Jacobians, Workspace};
use planner_core::fork::{Fork, Sequential};
use planner_core::sqp::{self, Clock, DefaultSqpWorkspace, SqpOutcome, SqpSettings};
use planner_core::trajectory::{InterpolationMode, Trajectory};

/// The second half on a scoped thread of its own, started for every pass
/// (the runtime uses `plan_threads`' spinning helper; this is a second,
/// independent implementation of the trait).
struct ScopedThread;

impl Fork for ScopedThread {
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send)) {
        std::thread::scope(|s| {
            let second = s.spawn(b);
            a();
            second.join().expect("the second half panicked");
        });
    }
}

struct Wall(Instant);

impl Clock for Wall {
    fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
}

fn solve(f: &Fixture, mode: InterpolationMode, fork: &dyn Fork) -> (SqpOutcome, Vec<f64>) {
    let (k, t) = f.initial();
    let mut ws = Box::new(DefaultSqpWorkspace::new(&f.model));
    let out = sqp::solve_forked(
        &f.problem(true),
        mode,
        f.q,
        &k,
        &t,
        false,
        &SqpSettings::default(),
        &mut ws,
        &Wall(Instant::now()),
        fork,
    );
    let merits = ws.history().iter().map(|h| h.merit).collect();
    (out, merits)
}

#[test]
fn two_threads_plan_the_same_as_one_bit_for_bit() {
    let f = Fixture::new("exp1_constraint_satisfaction");
    for mode in [InterpolationMode::Paper, InterpolationMode::Smooth] {
        let (one, one_merits) = solve(&f, mode, &Sequential);
        let helper = PlanThreads::new(2).unwrap();
        for (two, two_merits) in [
            solve(&f, mode, &ScopedThread),
            helper.run(|fork| solve(&f, mode, fork)),
        ] {
            same_plan(mode, (&one, &one_merits), (&two, &two_merits));
        }
        assert!(
            one.iterations > 3,
            "{mode:?}: {} iterations",
            one.iterations
        );
    }
}

/// The same plan bit for bit: status, counts, keypoints, intervals, cost
/// and every iteration's merit.
fn same_plan(mode: InterpolationMode, one: (&SqpOutcome, &[f64]), two: (&SqpOutcome, &[f64])) {
    let ((one, one_merits), (two, two_merits)) = (one, two);
    assert_eq!(one.status, two.status, "{mode:?}");
    assert_eq!(one.iterations, two.iterations, "{mode:?}");
    assert_eq!(one.qp_iterations, two.qp_iterations, "{mode:?}");
    assert_eq!(one.keypoints, two.keypoints, "{mode:?}");
    assert_eq!(one.intervals, two.intervals, "{mode:?}");
    assert_eq!(
        one.torque_cost.to_bits(),
        two.torque_cost.to_bits(),
        "{mode:?}"
    );
    let bits = |v: &[f64]| v.iter().map(|m| m.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(one_merits), bits(two_merits), "{mode:?}: merits");
}

#[test]
fn the_halves_torque_costs_add_up_to_the_whole_trajectorys() {
    let f = Fixture::new("exp2_variable_time");
    for mode in [InterpolationMode::Paper, InterpolationMode::Smooth] {
        let (out, _) = solve(&f, mode, &ScopedThread);
        // The same sum in one sweep over every state, in state order.
        let traj = Trajectory::new(mode, f.q, &out.keypoints, &out.intervals).unwrap();
        let mut ws = Workspace::new(&f.model);
        let mut cost = 0.0;
        let mut rows = 0;
        evaluate(&f.problem(true), &traj, &mut ws, Jacobians::No, |row| {
            if row.family == Family::Torque {
                let weight = row
                    .location
                    .state
                    .and_then(|i| traj.state(i).ok())
                    .map_or(0.0, |st| st.weight);
                cost += weight * row.value * row.value;
                rows += 1;
            }
        })
        .unwrap();
        assert!(
            rows > 4 * traj.n_waypoints() - 1,
            "{mode:?}: {rows} torque rows"
        );
        let rel = (out.torque_cost - cost).abs() / cost;
        assert!(
            rel < 1e-12,
            "{mode:?}: solver {:.15e}, one sweep {cost:.15e}",
            out.torque_cost
        );
    }
}
