//! A checked [`CyclePlan`] as the `excavator/plan` payload: keypoints,
//! intervals, the tip path and the planned torques (soil on the plan's
//! terrain) at up to 640 samples, cost, volume and solver figures.

use planner_core::kinematics::{forward_kinematics, plane_coordinates, tip_position};
use planner_core::model::{Data, Model};
use planner_core::params::NJ;
use planner_core::soil::{DefaultBucketElements, SoilModel};
use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};
use planner_core::sqp::SqpStatus;
use planner_core::trajectory::{InterpolationMode, Trajectory};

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
    let Ok(traj) = Trajectory::new(
        plan.mode,
        plan.waypoints_per_segment,
        &plan.keypoints,
        &plan.intervals,
    ) else {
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
        let Ok((q, qd, qdd)) = traj.sample(t) else {
            continue;
        };
        if forward_kinematics(model, data, &q).is_ok() {
            p.tip_path[i] = plane_coordinates(&tip_position(data));
        }
        p.torques[i] = rnea_with_soil(model, data, &ctx, &q, &qd, &qdd)
            .map(|(tau, _)| tau)
            .unwrap_or([0.0; NJ]);
    }
    p.n_tip_path = n as u32;
    p
}
