//! How well the simulated machine executed each dig: the plant's samples
//! over the dig segment against the executed plan at the same instants
//! (hil-sim's Exp IV measures): bucket-tip RMS error in the excavation
//! plane, torque NRMS per joint `RMS(tau_plant - tau_plan) /
//! max(range(tau_plan), 5 % tau_max)`, with the planned torque from
//! `rnea_with_soil` on the ground the cycle's motion ran over
//! ([`CycleRecord::ground`]): the terrain the plan was made for when the
//! cycle ran its own plan, the ground as it was then for a fallback. The
//! streaming thread's feed-forward is evaluated on that ground, and so is
//! the plant's soil; the fallback plan's own terrain still holds the soil
//! the last dig removed, and scoring against it charged the plant for a
//! cut that was not there.

use hil_sim::tracking::{TrackSample, TrackingErrors, TrackingReport};
use planner_core::kinematics::{forward_kinematics, plane_coordinates, tip_position};
use planner_core::model::{Data, Model};
use planner_core::params::NJ;
use planner_core::soil::{DefaultBucketElements, SoilModel};
use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};

use planner_core::terrain::DefaultTerrain;

use crate::cycle::CycleRecord;
use crate::planner::CyclePlan;
use crate::plant_thread::PlantSample;
use crate::stream::handover::DigRecord;

/// Tracking of one dig.
#[derive(Debug, Clone)]
pub struct DigTracking {
    /// Tip RMS error, m.
    pub tip_rms: f64,
    /// Largest tip error, m.
    pub tip_max: f64,
    /// Torque NRMS per joint.
    pub torque_nrms: [f64; NJ],
    /// The samples as hil-sim's report (for its Fig. 7 plot).
    pub report: TrackingReport,
}

/// The plan cycle `i` of `records` executed: its own when valid, the
/// fallback's (the cycle it names) otherwise; None when neither is there.
pub fn executed_plan(records: &[CycleRecord], i: usize) -> Option<&CyclePlan> {
    let c = records.get(i)?;
    match c.fallback {
        Some(f) => records
            .iter()
            .find(|r| r.cycle == f)
            .and_then(|r| r.plan.as_ref()),
        None => c.plan.as_ref().filter(|p| p.valid()),
    }
}

/// Tracking of cycle `i`'s dig ([`dig_tracking`]): the plan it executed
/// ([`executed_plan`]) on the ground its motion ran over. None without a
/// dig, a plan or a motion (no ground), or samples.
pub fn cycle_tracking(
    records: &[CycleRecord],
    i: usize,
    start_ns: u64,
    samples: &[PlantSample],
    model: &Model,
    soil: &SoilModel,
    elements: &DefaultBucketElements,
) -> Option<DigTracking> {
    let c = records.get(i)?;
    let (plan, ground, dig) = (
        executed_plan(records, i)?,
        c.ground.as_ref()?,
        c.dig.as_ref()?,
    );
    dig_tracking(plan, ground, dig, start_ns, samples, model, soil, elements)
}

/// Compares the plant samples during `dig` (loop time; the loop started at
/// monotonic `start_ns`) with `plan` run over `ground` (the ground its
/// motion carried, see the module doc), up to the dig's end (a stop's, when
/// it was cut short). None without samples in the window.
#[allow(clippy::too_many_arguments)]
pub fn dig_tracking(
    plan: &CyclePlan,
    ground: &DefaultTerrain,
    dig: &DigRecord,
    start_ns: u64,
    samples: &[PlantSample],
    model: &Model,
    soil: &SoilModel,
    elements: &DefaultBucketElements,
) -> Option<DigTracking> {
    let traj = plan.trajectory().ok()?;
    // A dig a stop cut short is judged up to the stop: after it the
    // machine stood (or left along the cut) while the plan went on.
    let total = if dig.complete {
        traj.total_time()
    } else {
        (dig.end_s - dig.start_s).clamp(0.0, traj.total_time())
    };
    let t0 = start_ns as f64 * 1e-9 + dig.start_s;
    let mut data = Data::new(model);
    let ctx = SoilContext {
        soil,
        surface: ground,
        elements,
    };
    let tau_max: [f64; NJ] = core::array::from_fn(|j| model.limits[j].torque_max);
    let mut out = Vec::new();
    for s in samples {
        let t = s.t_ns as f64 * 1e-9 - t0;
        if !(0.0..=total).contains(&t) {
            continue;
        }
        let (q, qd, qdd) = traj.sample(t).ok()?;
        let tau = rnea_with_soil(model, &mut data, &ctx, &q, &qd, &qdd)
            .map(|(t, _)| t)
            .unwrap_or([0.0; NJ]);
        forward_kinematics(model, &mut data, &q).ok()?;
        let tip = plane_coordinates(&tip_position(&data));
        out.push(TrackSample {
            t,
            q_plan: q,
            q_plant: s.q,
            tau_plan: tau,
            tau_plant: s.tau,
            tip_plan: tip,
            tip_plant: s.tip,
            pump_flow: 0.0,
        });
    }
    if out.is_empty() {
        return None;
    }
    let errors = TrackingErrors::of(&out.iter().collect::<Vec<_>>(), &tau_max);
    let ratio = core::array::from_fn(|j| {
        out.iter()
            .map(|s| s.tau_plant[j].abs() / tau_max[j])
            .fold(0.0, f64::max)
    });
    Some(DigTracking {
        tip_rms: errors.tip_rms,
        tip_max: errors.tip_max,
        torque_nrms: errors.torque_nrms,
        report: TrackingReport {
            samples: out,
            duration: total,
            tip_rms: errors.tip_rms,
            tip_max: errors.tip_max,
            torque_nrms: errors.torque_nrms,
            torque_rms: errors.torque_rms,
            torque_ratio_max: ratio,
            arrival_lag: None,
            relief_steps: 0,
            relief_volume: 0.0,
            max_pressure: 0.0,
            pump_limited_fraction: 0.0,
            volume_dug: 0.0,
            clamped_setpoints: 0,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use excavator_config::Config;
    use planner_core::params::SoilSmoothing;
    use planner_core::soil::bucket_soil;
    use planner_core::sqp::SqpStatus;
    use planner_core::trajectory::InterpolationMode;

    #[test]
    fn a_dig_cut_short_is_judged_up_to_its_stop_not_against_the_plan_after_it() {
        let config = Config::load_default().expect("config");
        let rt = config.runtime().expect("runtime.toml");
        let scenario = config.scenario(&rt.planner.scenario).expect("scenario");
        let model = Model::new(&config.machine).expect("model");
        let (soil, elements) = bucket_soil(
            &config.machine,
            scenario.params.soil,
            SoilSmoothing::default(),
        )
        .expect("soil");
        let keypoints = scenario.params.initial_keypoints.clone();
        let plan = CyclePlan {
            cycle: 0,
            warm: false,
            status: SqpStatus::Converged,
            feasible: true,
            violated: None,
            mode: InterpolationMode::Smooth,
            waypoints_per_segment: 8,
            intervals: (1..keypoints.len()).map(|_| 1.0).collect(),
            keypoints,
            torque_cost: 1.0,
            iterations: 1,
            max_violation: 0.0,
            swept_volume: 1.0,
            plan_time_us: 1,
            solve_time_us: 1,
            terrain: DefaultTerrain::new(&scenario.params.terrain).expect("terrain"),
            alternative: None,
        };
        let traj = plan.trajectory().expect("trajectory");
        let total = traj.total_time();
        // The plant follows the plan exactly until a stop halfway through
        // the dig, then stands where it stopped until the session ends.
        let (start_s, stop) = (2.0, 0.5 * total);
        let mut data = Data::new(&model);
        let samples: Vec<PlantSample> = (0..=((total + 3.0) * 100.0) as u64)
            .map(|i| {
                let t = i as f64 * 0.01;
                let (q, _, _) = traj.sample(t.min(stop)).expect("sample");
                forward_kinematics(&model, &mut data, &q).expect("fk");
                PlantSample {
                    t_ns: ((start_s + t) * 1e9) as u64,
                    q,
                    tau: [0.0; NJ],
                    tip: plane_coordinates(&tip_position(&data)),
                }
            })
            .collect();
        let mut dig = DigRecord::new(1, 0, start_s);
        dig.end_s = start_s + stop;
        assert!(!dig.complete);
        let tr = dig_tracking(
            &plan,
            &plan.terrain,
            &dig,
            0,
            &samples,
            &model,
            &soil,
            &elements,
        )
        .expect("samples in the dig");
        assert!(tr.tip_rms < 1e-9, "tip RMS {} m", tr.tip_rms);
        assert!(
            tr.report.samples.iter().all(|s| s.t <= stop + 1e-9),
            "a sample after the stop"
        );
        assert!(tr.report.duration <= stop + 1e-9);
    }
}
