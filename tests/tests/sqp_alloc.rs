//! A whole solve (cold with its continuation phase, then warm after the
//! terrain was lowered, with the shift and the dug profile in between)
//! makes no heap allocation. The workspace is allocated before counting.
use excavator_tests::alloc::{allocations_in, Counting};
use excavator_tests::plan::Fixture;
use planner_core::model::Data;
use planner_core::sqp::{
    self, dug_profile, shift_onto_terrain, DefaultSqpWorkspace, NoClock, SqpSettings, SqpStatus,
};
use planner_core::trajectory::{InterpolationMode, Trajectory};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn cold_and_warm_solves_allocate_nothing() {
    let mut f = Fixture::new("exp1_constraint_satisfaction");
    let mut ws = Box::new(DefaultSqpWorkspace::new(&f.model));
    let mut data = Data::new(&f.model);
    let k0: heapless::Vec<[f64; 4], 10> = f.scenario.initial_keypoints.clone();
    let t0 = [f.scenario.timing.initial_interval; 6];
    let settings = SqpSettings::default();
    let mode = InterpolationMode::Smooth;
    let q = f.q;
    let mut statuses = [SqpStatus::IterationLimit; 2];
    let n = allocations_in(|| {
        let cold = sqp::solve(
            &f.problem(true),
            mode,
            q,
            &k0,
            &t0,
            false,
            &settings,
            &mut ws,
            &NoClock,
        );
        statuses[0] = cold.status;
        let traj = Trajectory::new(mode, q, &cold.keypoints, &cold.intervals).unwrap();
        let cut = dug_profile(&f.model, &mut data, &traj).unwrap();
        let old = f.terrain;
        f.terrain.lower(&cut).unwrap();
        let k = shift_onto_terrain(&f.model, &mut data, &old, &f.terrain, &cold.keypoints).unwrap();
        let warm = sqp::solve(
            &f.problem(true),
            mode,
            q,
            &k,
            &cold.intervals,
            true,
            &settings,
            &mut ws,
            &NoClock,
        );
        statuses[1] = warm.status;
    });
    assert_eq!(statuses, [SqpStatus::Converged; 2]);
    assert_eq!(n, 0, "{n} heap allocations");
}
