//! A checked [`CyclePlan`] as the `excavator/plan` payload: keypoints,
//! intervals, the tip path and the planned torques (soil on the plan's
//! terrain) at up to 640 samples evenly spaced over the plan (sample `i`
//! at `total_time * i / (n_tip_path - 1)`; NaN where the sample is outside
//! the joint range), cost, volume and solver figures.

use planner_core::kinematics::{forward_kinematics, plane_coordinates, tip_position};
use planner_core::model::{Data, Model};
use planner_core::params::NJ;
use planner_core::soil::{DefaultBucketElements, SoilModel};
use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};
use planner_core::sqp::SqpStatus;
use planner_core::trajectory::InterpolationMode;

use crate::ipc::{mode, plan_status, PlanPayload, MAX_INTERVALS, MAX_KEYPOINTS, MAX_PATH_SAMPLES};
use crate::planner::CyclePlan;

/// Samples per second of plan in the payload's tip path (capped at 640).
pub const SAMPLES_PER_SECOND: f64 = 100.0;

/// The payload for `plan` with sequence number `sequence`.
pub fn plan_payload(
    plan: &CyclePlan,
    sequence: u64,
    model: &Model,
    data: &mut Data,
    soil: &SoilModel,
    elements: &DefaultBucketElements,
) -> PlanPayload {
    let mut p = PlanPayload {
        sequence,
        cycle: plan.cycle,
        mode: match plan.mode {
            InterpolationMode::Paper => mode::PAPER,
            InterpolationMode::Smooth => mode::SMOOTH,
        },
        status: match plan.status {
            SqpStatus::Converged => plan_status::SOLVED,
            SqpStatus::IterationLimit => plan_status::MAX_ITERATIONS,
            SqpStatus::TimeLimit => plan_status::TIME_LIMIT,
            SqpStatus::Infeasible(_) => plan_status::INFEASIBLE,
            SqpStatus::InvalidInput(_) => plan_status::NUMERICAL_ERROR,
        },
        feasible: u8::from(plan.feasible),
        n_keypoints: plan.keypoints.len().min(MAX_KEYPOINTS) as u32,
        n_intervals: plan.intervals.len().min(MAX_INTERVALS) as u32,
        torque_cost: plan.torque_cost,
        total_time: plan.intervals.iter().sum(),
        swept_volume: plan.swept_volume,
        iterations: plan.iterations as u32,
        solve_time_us: plan.solve_time_us,
        max_violation: plan.max_violation,
        ..PlanPayload::default()
    };
    for (row, k) in p.keypoints.iter_mut().zip(plan.keypoints.iter()) {
        *row = *k;
    }
    for (row, t) in p.intervals.iter_mut().zip(plan.intervals.iter()) {
        *row = *t;
    }
    let Ok(traj) = plan.trajectory() else {
        return p;
    };
    let total = traj.total_time();
    let n = ((total * SAMPLES_PER_SECOND) as usize + 1).clamp(2, MAX_PATH_SAMPLES);
    let ctx = SoilContext {
        soil,
        surface: &plan.terrain,
        elements,
    };
    for i in 0..n {
        let t = total * i as f64 / (n - 1) as f64;
        // A sample that cannot be evaluated (outside the joint range) is
        // NaN: zero would read as a tip at the machine's origin and no load.
        p.tip_path[i] = [f64::NAN; 2];
        p.torques[i] = [f64::NAN; NJ];
        let Ok((q, qd, qdd)) = traj.sample(t) else {
            continue;
        };
        if forward_kinematics(model, data, &q).is_ok() {
            p.tip_path[i] = plane_coordinates(&tip_position(data));
        }
        if let Ok((tau, _)) = rnea_with_soil(model, data, &ctx, &q, &qd, &qdd) {
            p.torques[i] = tau;
        }
    }
    p.n_tip_path = n as u32;
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use excavator_config::Config;
    use planner_core::params::SoilSmoothing;
    use planner_core::soil::bucket_soil;
    use planner_core::terrain::DefaultTerrain;

    /// Exp I's initial trajectory with the stick at k2 pushed past its
    /// lower stop: the samples around k2 are outside the joint range, where
    /// neither the tip nor the torques can be evaluated.
    fn plan_through_a_stop(model: &Model) -> CyclePlan {
        let config = Config::load_default().expect("config/");
        let sc = config
            .scenario("exp1_constraint_satisfaction")
            .expect("scenario");
        let mut keypoints = heapless::Vec::new();
        for k in sc.params.initial_keypoints.iter() {
            keypoints.push(*k).expect("fits");
        }
        keypoints[2][2] = model.limits[2].q_min - 0.3;
        let mut intervals = heapless::Vec::new();
        for _ in 1..keypoints.len() {
            intervals.push(1.0).expect("fits");
        }
        CyclePlan {
            cycle: 1,
            warm: false,
            status: SqpStatus::IterationLimit,
            feasible: false,
            violated: Some("joint_limits"),
            mode: InterpolationMode::Paper,
            waypoints_per_segment: 50,
            keypoints,
            intervals,
            torque_cost: 1e11,
            iterations: 3,
            max_violation: 5.0,
            swept_volume: 0.5,
            plan_time_us: 1,
            solve_time_us: 1,
            terrain: DefaultTerrain::new(&sc.params.terrain).expect("terrain"),
            alternative: None,
        }
    }

    #[test]
    fn samples_outside_the_joint_range_are_nan_not_a_tip_at_the_origin() {
        let config = Config::load_default().expect("config/");
        let model = Model::new(&config.machine).expect("model");
        let mut data = Data::new(&model);
        let sc = config
            .scenario("exp1_constraint_satisfaction")
            .expect("scenario");
        let (soil, elements) =
            bucket_soil(&config.machine, sc.params.soil, SoilSmoothing::default()).expect("soil");
        let plan = plan_through_a_stop(&model);
        let p = plan_payload(&plan, 7, &model, &mut data, &soil, &elements);
        let n = p.n_tip_path as usize;
        assert_eq!(n, 601, "6 s at 100 samples per second");
        let traj = plan.trajectory().expect("trajectory");
        let mut outside = 0;
        for i in 0..n {
            let t = 6.0 * i as f64 / (n - 1) as f64;
            let (q, _, _) = traj.sample(t).expect("sample");
            if forward_kinematics(&model, &mut data, &q).is_ok() {
                let rz = plane_coordinates(&tip_position(&data));
                assert_eq!(p.tip_path[i], rz, "sample {i}");
                assert!(p.torques[i].iter().all(|x| x.is_finite()), "sample {i}");
            } else {
                outside += 1;
                assert!(
                    p.tip_path[i].iter().all(|x| x.is_nan()),
                    "sample {i} at t = {t} s is outside the joint range: {:?}",
                    p.tip_path[i]
                );
                assert!(
                    p.torques[i].iter().all(|x| x.is_nan()),
                    "sample {i} at t = {t} s is outside the joint range: {:?}",
                    p.torques[i]
                );
            }
        }
        assert!(outside > 10, "{outside} samples outside the joint range");
        // The unused tail stays zero.
        assert!(p.tip_path[n..].iter().all(|r| *r == [0.0; 2]));
        assert!(p.torques[n..].iter().all(|r| *r == [0.0; NJ]));
    }
}
