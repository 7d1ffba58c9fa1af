//! Streaming a planned trajectory to the plant and measuring the tracking
//! (problem.md Exp IV: the paper's simulator validation).
//!
//! [`track`] builds a trajectory from keypoints + intervals + interpolation
//! mode (the planner's output format: the SQP's plan drops in unchanged),
//! starts the plant at rest at the first keypoint, and in lock-step over the
//! in-process bus streams `Trajectory::sample(t)` at 100 Hz as setpoints
//! (with the planner's torque as feed-forward), then holds the last keypoint
//! for `settle` seconds and sends a `CycleMarker` `End` (the plant lowers its
//! terrain and reports the volume dug).
//!
//! The planner's torques are `rnea_with_soil` at the planned state with the
//! planner's soil; the plant's are its actuator torques (pressure force
//! minus friction, through the moment arm). Figures, all over the planned
//! duration `[0, T]` at the 100 Hz samples:
//!
//! - tip-path error: RMS and max of `|tip_plant(t) - tip_plan(t)|` in the
//!   excavation plane;
//! - torque NRMS per joint: `RMS(tau_plant - tau_plan) / max(range(tau_plan), 5 % tau_max)`
//!   (the range of the planned torque; the floor keeps a joint that is not
//!   loaded, e.g. the swing, from dividing by ~0);
//! - arrival lag: how long after `T` the tip comes within 5 cm of the last keypoint's tip;
//! - safety: highest `|tau_plant| / tau_max` per joint, relief openings, highest pressure.

use can_io::{Addresses, CycleEvent};
use planner_core::kinematics::forward_kinematics;
use planner_core::model::{Data, Model};
use planner_core::params::{MachineParams, SoilParams, SoilSmoothing, NJ};
use planner_core::soil::{bucket_soil, DefaultBucketElements, SoilModel};
use planner_core::soil_dynamics::{rnea_with_soil, SoilContext};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{InterpolationMode, Trajectory};

use crate::plant::{Plant, PlantError};
use crate::rig::LockStep;
use crate::settings::PlantSettings;
use crate::stream::SetpointStreamer;

/// Setpoint period, control periods (10 ms = 100 Hz).
pub const SETPOINT_EVERY: u64 = 10;

/// What to track.
#[derive(Debug, Clone)]
pub struct TrackingSpec<'a> {
    /// The machine.
    pub machine: &'a MachineParams,
    /// The soil the plant digs.
    pub plant_soil: SoilParams,
    /// The soil the planner assumed (for its torques).
    pub planner_soil: SoilParams,
    /// Terrain profile `[r, z]`.
    pub terrain: &'a [[f64; 2]],
    /// Keypoints, rad.
    pub keypoints: &'a [[f64; NJ]],
    /// Intervals between keypoints, s.
    pub intervals: &'a [f64],
    /// Interpolation mode.
    pub mode: InterpolationMode,
    /// Hold time after the plan ends, s.
    pub settle: f64,
}

/// One 100 Hz sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackSample {
    /// Time, s.
    pub t: f64,
    /// Planned joint angles, rad.
    pub q_plan: [f64; NJ],
    /// Plant joint angles, rad.
    pub q_plant: [f64; NJ],
    /// Planned torques (planner's soil), N m.
    pub tau_plan: [f64; NJ],
    /// Plant actuator torques, N m.
    pub tau_plant: [f64; NJ],
    /// Planned tip (r, z), m.
    pub tip_plan: [f64; 2],
    /// Plant tip (r, z), m.
    pub tip_plant: [f64; 2],
    /// Pump flow, m^3/s.
    pub pump_flow: f64,
}

/// The measured figures (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingReport {
    /// The samples (planned part and the settle time).
    pub samples: Vec<TrackSample>,
    /// Planned duration `T`, s.
    pub duration: f64,
    /// Tip-path RMS error over `[0, T]`, m.
    pub tip_rms: f64,
    /// Largest tip error over `[0, T]`, m.
    pub tip_max: f64,
    /// Torque NRMS per joint.
    pub torque_nrms: [f64; NJ],
    /// Torque RMS difference per joint, N m.
    pub torque_rms: [f64; NJ],
    /// Highest `|tau_plant| / tau_max` per joint (whole run).
    pub torque_ratio_max: [f64; NJ],
    /// Time after `T` until the tip is within 5 cm of the final planned tip, s (None: never).
    pub arrival_lag: Option<f64>,
    /// Plant sub-steps with a port relief open.
    pub relief_steps: u64,
    /// Oil through the port reliefs, m^3.
    pub relief_volume: f64,
    /// Highest chamber pressure, Pa.
    pub max_pressure: f64,
    /// Fraction of sub-steps at the pump's flow limit.
    pub pump_limited_fraction: f64,
    /// Volume dug in the cycle, m^3.
    pub volume_dug: f64,
    /// Setpoints the ECUs clamped to their ranges.
    pub clamped_setpoints: u64,
}

/// Why tracking could not run.
#[derive(Debug, Clone, PartialEq)]
pub enum TrackingError {
    /// Bad keypoints / intervals.
    Trajectory(String),
    /// The plant failed.
    Plant(PlantError),
    /// Planner model or soil set-up failed.
    Setup(String),
    /// A setpoint could not be sent.
    Stream(String),
}

impl core::fmt::Display for TrackingError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TrackingError::Trajectory(e) => write!(f, "trajectory: {e}"),
            TrackingError::Plant(e) => write!(f, "plant: {e}"),
            TrackingError::Setup(e) => write!(f, "set-up: {e}"),
            TrackingError::Stream(e) => write!(f, "stream: {e}"),
        }
    }
}

impl std::error::Error for TrackingError {}

impl From<PlantError> for TrackingError {
    fn from(e: PlantError) -> Self {
        TrackingError::Plant(e)
    }
}

/// The planner's view: model, soil and terrain for its torques and tip.
struct Planner {
    model: Model,
    data: Data,
    soil: SoilModel,
    elements: DefaultBucketElements,
    terrain: DefaultTerrain,
}

impl Planner {
    fn new(spec: &TrackingSpec<'_>) -> Result<Self, TrackingError> {
        let setup = |e: String| TrackingError::Setup(e);
        let model = Model::new(spec.machine).map_err(|e| setup(format!("{e:?}")))?;
        let (soil, elements) =
            bucket_soil(spec.machine, spec.planner_soil, SoilSmoothing::default())
                .map_err(|e| setup(e.to_string()))?;
        Ok(Self {
            data: Data::new(&model),
            soil,
            elements,
            terrain: DefaultTerrain::new(spec.terrain).map_err(|e| setup(e.to_string()))?,
            model,
        })
    }

    /// Torques and tip at a planned state (zeros / NaN-free fallback if out of range).
    fn eval(&mut self, q: &[f64; NJ], qd: &[f64; NJ], qdd: &[f64; NJ]) -> ([f64; NJ], [f64; 2]) {
        let ctx = SoilContext {
            soil: &self.soil,
            surface: &self.terrain,
            elements: &self.elements,
        };
        let tau = rnea_with_soil(&self.model, &mut self.data, &ctx, q, qd, qdd)
            .map(|(t, _)| t)
            .unwrap_or([0.0; NJ]);
        let tip = match forward_kinematics(&self.model, &mut self.data, q) {
            Ok(()) => {
                let p = self.data.tip.translation;
                [p.x.hypot(p.y), p.z]
            }
            Err(_) => [f64::NAN; 2],
        };
        (tau, tip)
    }
}

fn dist(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Tip and torque errors of samples against their plan (the module doc's
/// measures).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingErrors {
    /// Tip RMS error in the excavation plane, m.
    pub tip_rms: f64,
    /// Largest tip error, m.
    pub tip_max: f64,
    /// Torque RMS difference per joint, N m.
    pub torque_rms: [f64; NJ],
    /// Torque NRMS per joint: `RMS(tau_plant - tau_plan) /
    /// max(range(tau_plan), 5 % tau_max)`.
    pub torque_nrms: [f64; NJ],
}

impl TrackingErrors {
    /// The errors over `samples` (`tau_max` per joint, N m); all zero
    /// without samples.
    pub fn of(samples: &[&TrackSample], tau_max: &[f64; NJ]) -> Self {
        let n = samples.len().max(1) as f64;
        let tip_err: Vec<f64> = samples
            .iter()
            .map(|s| dist(&s.tip_plan, &s.tip_plant))
            .collect();
        let tip_rms = (tip_err.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        let tip_max = tip_err.iter().copied().fold(0.0, f64::max);
        let mut torque_rms = [0.0; NJ];
        let mut torque_nrms = [0.0; NJ];
        for j in 0..NJ {
            let rms = (samples
                .iter()
                .map(|s| (s.tau_plant[j] - s.tau_plan[j]).powi(2))
                .sum::<f64>()
                / n)
                .sqrt();
            let hi = samples
                .iter()
                .map(|s| s.tau_plan[j])
                .fold(f64::MIN, f64::max);
            let lo = samples
                .iter()
                .map(|s| s.tau_plan[j])
                .fold(f64::MAX, f64::min);
            torque_rms[j] = rms;
            torque_nrms[j] = rms / (hi - lo).max(0.05 * tau_max[j]);
        }
        Self {
            tip_rms,
            tip_max,
            torque_rms,
            torque_nrms,
        }
    }
}

/// Runs the experiment (see the module doc).
pub fn track(spec: &TrackingSpec<'_>) -> Result<TrackingReport, TrackingError> {
    let traj = Trajectory::new(spec.mode, 10, spec.keypoints, spec.intervals)
        .map_err(|e| TrackingError::Trajectory(e.to_string()))?;
    let total = traj.total_time();
    let mut planner = Planner::new(spec)?;
    let q0 = spec.keypoints[0];
    let plant = Plant::new(
        spec.machine,
        spec.plant_soil,
        spec.terrain,
        q0,
        PlantSettings::default(),
    )?;
    let acts = *plant.actuators();
    let tau_max = *plant.torque_max();
    let mut ls = LockStep::new(plant);
    let mut rt = SetpointStreamer::new(ls.connect("runtime"), acts, Addresses::DEFAULT);
    let n_plan = (total * 1000.0).round() as u64;
    let n_all = n_plan + (spec.settle.max(0.0) * 1000.0).round() as u64;
    let mut samples = Vec::with_capacity((n_all / SETPOINT_EVERY + 1) as usize);
    let mut ratio = [0.0f64; NJ];
    let (q_end, _, _) = traj
        .sample(total)
        .map_err(|e| TrackingError::Trajectory(e.to_string()))?;
    let (_, tip_end) = planner.eval(&q_end, &[0.0; NJ], &[0.0; NJ]);
    let mut arrival = None;
    let mut pending = None;
    let stream = |e: crate::stream::StreamError| TrackingError::Stream(format!("{e:?}"));
    for k in 0..=n_all {
        let t = (k as f64 * 1e-3).min(total);
        if k % SETPOINT_EVERY == 0 {
            let (q, qd, qdd) = traj
                .sample(t)
                .map_err(|e| TrackingError::Trajectory(e.to_string()))?;
            let (qd, qdd) = if k > n_plan {
                ([0.0; NJ], [0.0; NJ])
            } else {
                (qd, qdd)
            };
            let (tau, tip) = planner.eval(&q, &qd, &qdd);
            rt.send(&q, &qd, &tau).map_err(stream)?;
            pending = Some((q, tau, tip));
        }
        if k == n_all {
            rt.cycle_marker(CycleEvent::End, 0, k as f64 * 1e-3)
                .map_err(stream)?;
        }
        ls.step()?;
        let p = &ls.rig.plant;
        if let Some((q, tau, tip)) = pending.take() {
            // The plant's side one control period after the setpoint went out.
            samples.push(TrackSample {
                t: k as f64 * 1e-3,
                q_plan: q,
                q_plant: p.state().q,
                tau_plan: tau,
                tau_plant: p.outputs().tau_actuator,
                tip_plan: tip,
                tip_plant: p.outputs().tip,
                pump_flow: p.outputs().pump_flow,
            });
        }
        for j in 0..NJ {
            ratio[j] = ratio[j].max(p.outputs().tau_actuator[j].abs() / tau_max[j]);
        }
        if k >= n_plan && arrival.is_none() && dist(&p.outputs().tip, &tip_end) < 0.05 {
            arrival = Some((k - n_plan) as f64 * 1e-3);
        }
    }
    // Let the cycle marker arrive and end the cycle.
    ls.run(2)?;
    let plan: Vec<&TrackSample> = samples.iter().filter(|s| s.t <= total + 1e-9).collect();
    let errors = TrackingErrors::of(&plan, &tau_max);
    let rig = &ls.rig;
    let st = rig.plant.stats();
    Ok(TrackingReport {
        samples,
        duration: total,
        tip_rms: errors.tip_rms,
        tip_max: errors.tip_max,
        torque_nrms: errors.torque_nrms,
        torque_rms: errors.torque_rms,
        torque_ratio_max: ratio,
        arrival_lag: arrival,
        relief_steps: st.relief_steps,
        relief_volume: st.relief_volume,
        max_pressure: st.max_pressure,
        pump_limited_fraction: st.pump_limited_steps as f64 / st.steps.max(1) as f64,
        volume_dug: rig.cycles.iter().map(|c| c.volume).sum(),
        clamped_setpoints: rig.ecus.iter().map(|e| e.stats().clamped).sum(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(tip_plant: [f64; 2], tau_plan: f64, tau_plant: f64) -> TrackSample {
        TrackSample {
            t: 0.0,
            q_plan: [0.0; NJ],
            q_plant: [0.0; NJ],
            tau_plan: [tau_plan; NJ],
            tau_plant: [tau_plant; NJ],
            tip_plan: [0.0, 0.0],
            tip_plant,
            pump_flow: 0.0,
        }
    }

    #[test]
    fn errors_are_rms_max_and_range_normalised() {
        // Tip errors 3 and 4 m (RMS sqrt(12.5), max 4); torque
        // errors 10 and 30 N m over a planned range of 100 N m.
        let a = sample([3.0, 0.0], 0.0, 10.0);
        let b = sample([0.0, 4.0], 100.0, 130.0);
        let e = TrackingErrors::of(&[&a, &b], &[1000.0; NJ]);
        assert!((e.tip_rms - (12.5_f64).sqrt()).abs() < 1e-12);
        assert_eq!(e.tip_max, 4.0);
        let rms = (500.0_f64).sqrt();
        assert!((e.torque_rms[2] - rms).abs() < 1e-12);
        assert!((e.torque_nrms[2] - rms / 100.0).abs() < 1e-12);
        // A flat plan is normalised by 5 % of the limit instead of 0.
        let flat = TrackingErrors::of(&[&a], &[1000.0; NJ]);
        assert!((flat.torque_nrms[0] - 10.0 / 50.0).abs() < 1e-12);
        assert_eq!(TrackingErrors::of(&[], &[1000.0; NJ]).tip_rms, 0.0);
    }
}
