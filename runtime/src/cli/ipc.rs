//! `excavator ipc-publish`: demo publisher of the iceoryx2 plan, state and
//! status services, for trying a monitor (tools/monitor/monitor.py) without
//! running the onboard loop.
//!
//! The plan is the scenario's initial keypoints joined by straight lines in
//! joint space (not a solved plan, status `NOT_SOLVED`): tip path by forward
//! kinematics and torques by inverse dynamics at 64 samples per segment, cost
//! the integral of the squared torques. State samples walk along that path;
//! status samples carry this command's own period-error statistics.

use std::time::{Duration, Instant};

use clap::Args;
use excavator_config::Config;
use planner_core::dynamics::{rnea, ExternalWrench};
use planner_core::kinematics::{plane_coordinates, tip_position};
use planner_core::model::{Data, Model};
use serde_json::json;

use crate::ipc::{
    jitter_bin, mode, plan_status, supervisor, Ipc, PlanPayload, StatePayload, StatusPayload,
    MAX_INTERVALS, MAX_KEYPOINTS, MAX_PATH_SAMPLES,
};

/// Samples per segment of the demo tip path.
const SAMPLES_PER_SEGMENT: usize = 64;

/// Arguments of `excavator ipc-publish`.
#[derive(Debug, Args)]
pub struct IpcPublishArgs {
    /// Samples to publish on each service.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    count: u64,
    /// Period between samples, ms.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    period_ms: u64,
    /// Service-name prefix: publishes `<prefix>/plan`, `<prefix>/state`, `<prefix>/status`.
    #[arg(long, default_value = crate::ipc::DEFAULT_PREFIX)]
    prefix: String,
    /// Scenario whose initial keypoints make the demo plan.
    #[arg(long, default_value = "exp1_constraint_satisfaction")]
    scenario: String,
    /// Print one JSON object per published round instead of text.
    #[arg(long)]
    json: bool,
}

/// The demo plan of a scenario (sequence and cycle left at 0).
fn demo_plan(config: &Config, scenario: &str) -> Result<PlanPayload, String> {
    let sc = config.scenario(scenario).map_err(|e| e.to_string())?;
    let keypoints = &sc.params.initial_keypoints;
    if keypoints.len() < 2 || keypoints.len() > MAX_KEYPOINTS {
        return Err(format!(
            "scenario {scenario}: {} keypoints, expected 2..={MAX_KEYPOINTS}",
            keypoints.len()
        ));
    }
    let model = Model::new(&config.machine).map_err(|e| e.to_string())?;
    let mut data = Data::new(&model);
    let segments = keypoints.len() - 1;
    let interval = sc.params.timing.initial_interval;
    let mut plan = PlanPayload {
        mode: mode::PAPER,
        status: plan_status::NOT_SOLVED,
        n_keypoints: keypoints.len() as u32,
        n_intervals: segments as u32,
        total_time: interval * segments as f64,
        swept_volume: sc.initial.stated.as_ref().map_or(0.0, |s| s.swept_volume),
        ..PlanPayload::default()
    };
    for (row, k) in plan.keypoints.iter_mut().zip(keypoints.iter()) {
        *row = *k;
    }
    plan.intervals[..segments.min(MAX_INTERVALS)].fill(interval);
    let n = (segments * SAMPLES_PER_SEGMENT).min(MAX_PATH_SAMPLES);
    let dt = interval / SAMPLES_PER_SEGMENT as f64;
    let mut cost = 0.0;
    for i in 0..n {
        let (seg, j) = (i / SAMPLES_PER_SEGMENT, i % SAMPLES_PER_SEGMENT);
        let s = j as f64 / SAMPLES_PER_SEGMENT as f64;
        let (a, b) = (keypoints[seg], keypoints[seg + 1]);
        let q: [f64; 4] = core::array::from_fn(|m| a[m] + s * (b[m] - a[m]));
        let qd: [f64; 4] = core::array::from_fn(|m| (b[m] - a[m]) / interval);
        let tau = rnea(&model, &mut data, &q, &qd, &[0.0; 4], &ExternalWrench::None)
            .map_err(|e| format!("scenario {scenario}, sample {i}: {e}"))?;
        plan.tip_path[i] = plane_coordinates(&tip_position(&data));
        plan.torques[i] = tau;
        cost += tau.iter().map(|t| t * t).sum::<f64>() * dt;
    }
    plan.n_tip_path = n as u32;
    plan.torque_cost = cost;
    Ok(plan)
}

/// Period-error statistics of the publishing loop itself.
#[derive(Debug, Default)]
struct Jitter {
    errors_us: Vec<f64>,
    histogram: [u64; crate::ipc::JITTER_BINS],
    misses: u64,
}

impl Jitter {
    fn record(&mut self, error_us: f64, period_us: f64) {
        self.errors_us.push(error_us.abs());
        self.histogram[jitter_bin(error_us)] += 1;
        if error_us > period_us {
            self.misses += 1;
        }
    }

    fn percentile(sorted: &[f64], p: f64) -> f64 {
        if sorted.is_empty() {
            return 0.0;
        }
        let i = ((sorted.len() - 1) as f64 * p).round() as usize;
        sorted[i.min(sorted.len() - 1)]
    }

    fn fill(&self, s: &mut StatusPayload) {
        let mut sorted = self.errors_us.clone();
        sorted.sort_by(f64::total_cmp);
        s.periods = sorted.len() as u64;
        s.jitter_histogram = self.histogram;
        s.deadline_misses = self.misses;
        s.period_error_p50_us = Self::percentile(&sorted, 0.5);
        s.period_error_p99_us = Self::percentile(&sorted, 0.99);
        s.period_error_max_us = sorted.last().copied().unwrap_or(0.0);
    }
}

/// The deterministic state sample `k` (1-based) of `count`, `period_s` apart.
fn demo_state(plan: &PlanPayload, k: u64, count: u64, period_s: f64) -> StatePayload {
    let t = (k - 1) as f64 * period_s;
    let n = plan.n_tip_path.max(1) as usize;
    let i = ((t / plan.total_time.max(1e-9)) * n as f64) as usize % n;
    let q = plan.keypoints[(i / SAMPLES_PER_SEGMENT).min(plan.n_keypoints as usize - 1)];
    StatePayload {
        sequence: k,
        time_s: t,
        supervisor_state: match k {
            1 => supervisor::INIT,
            2 => supervisor::READY,
            _ if k == count && count > 3 => supervisor::HOLD,
            _ => supervisor::ACTIVE,
        },
        setpoint_q: q,
        setpoint_tau: plan.torques[i],
        feedback_q: q,
        ..StatePayload::default()
    }
}

/// Runs `excavator ipc-publish`.
pub fn run(config: &Config, a: IpcPublishArgs) -> Result<(), String> {
    let started = Instant::now();
    let base = demo_plan(config, &a.scenario)?;
    let plan_time_us = started.elapsed().as_micros() as u64;

    let ipc = Ipc::open(&a.prefix).map_err(|e| e.to_string())?;
    let plans = ipc.plan_publisher().map_err(|e| e.to_string())?;
    let states = ipc.state_publisher().map_err(|e| e.to_string())?;
    let statuses = ipc.status_publisher().map_err(|e| e.to_string())?;
    if !a.json {
        println!(
            "publishing {} samples every {} ms on {}, {}, {} (scenario {}; {} dead nodes cleaned)",
            a.count,
            a.period_ms,
            plans.service(),
            states.service(),
            statuses.service(),
            a.scenario,
            ipc.dead_nodes_cleaned()
        );
    }

    let period = Duration::from_millis(a.period_ms);
    let period_us = period.as_secs_f64() * 1e6;
    let mut jitter = Jitter::default();
    let mut plan = base;
    let t0 = Instant::now();
    for k in 1..=a.count {
        let deadline = t0 + period * (k - 1) as u32;
        let now = Instant::now();
        if deadline > now && !ipc.wait(deadline - now) {
            return Err("interrupted".into());
        }
        if k > 1 {
            let late = Instant::now().saturating_duration_since(deadline);
            jitter.record(late.as_secs_f64() * 1e6, period_us);
        }
        plan.sequence = k;
        plan.cycle = (k - 1) as u32;
        let state = demo_state(&plan, k, a.count, period.as_secs_f64());
        let mut status = StatusPayload {
            sequence: k,
            cold_plans: 1,
            warm_plans: k - 1,
            cold_plan_time_us: [plan_time_us; 3],
            ..StatusPayload::default()
        };
        jitter.fill(&mut status);
        let to = |e: crate::ipc::IpcError| e.to_string();
        let n_plan = plans.publish(&plan).map_err(to)?;
        let n_state = states.publish(&state).map_err(to)?;
        statuses.publish(&status).map_err(to)?;
        let sup = supervisor::NAMES[state.supervisor_state as usize];
        if a.json {
            let line = json!({
                "sequence": k,
                "cycle": plan.cycle,
                "torque_cost": plan.torque_cost,
                "keypoint0": plan.keypoints[0],
                "supervisor_state": sup,
                "time_s": state.time_s,
                "subscribers": {"plan": n_plan, "state": n_state},
            });
            println!("{line}");
        } else {
            println!(
                "seq {k:4}  plan cycle {} cost {:.6e} N^2 m^2 s ({n_plan} subscribers)  state t {:.3} s {sup}  status misses {}",
                plan.cycle, plan.torque_cost, state.time_s, status.deadline_misses
            );
        }
    }
    Ok(())
}
