//! `excavator bench-stream`: the streaming loop's timing on this machine.
//! The streaming thread (SCHED_FIFO and mlockall when permitted, iceoryx2
//! state/status publishing on) holds the machine's pose against the hil-sim
//! plant on the in-process bus for `--duration` seconds at `--rate-hz`, and
//! reports the period error (p50 / p99 / max), deadline misses and the
//! setpoint-to-CAN-write latency (deadline wake-up to the last setpoint
//! frame handed to the transport). With `--replans N` it also times N SQP
//! replans (cold, then warm on a lowered terrain) standalone and then again
//! while the loop and the plant run: replanning inside the running loop vs
//! standalone.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

use can_io::transport::inproc::{BusConfig, InProcessBus};
use can_io::Addresses;
use clap::Args;
use excavator_config::Config;
use hil_sim::{Plant, PlantSettings};
use planner_core::terrain::DefaultTerrain;
use serde_json::json;

use crate::onboard::actuators;
use crate::planner::{CyclePlanner, SqpPlanner};
use crate::planner_guard::thread_panicked;
use crate::plant_thread::run_plant;
use crate::stop_flag::SetOnDrop;
use crate::stream::handover::Handover;
use crate::stream::{Shared, StreamSetup, Streamer};

/// `bench-stream` arguments.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Streaming rate, Hz (default: runtime.toml).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// Duration, s.
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// Replans to time standalone and inside the running loop (0: none).
    #[arg(long, default_value_t = 0)]
    replans: u32,
}

fn stats(v: &mut [f64]) -> serde_json::Value {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return json!(null);
    }
    json!({
        "n": n,
        "median_ms": v[n / 2],
        "mean_ms": v.iter().sum::<f64>() / n as f64,
        "max_ms": v[n - 1],
    })
}

/// `replans` plans alternating cold / warm-on-a-lowered-terrain; times in ms.
fn replan_times(
    planner: &mut SqpPlanner,
    terrain: &DefaultTerrain,
    replans: u32,
    config: &Config,
) -> Result<(Vec<f64>, Vec<f64>), String> {
    let model = planner_core::model::Model::new(&config.machine).map_err(|e| format!("{e:?}"))?;
    let mut data = planner_core::model::Data::new(&model);
    let (mut cold, mut warm) = (Vec::new(), Vec::new());
    for k in 0..replans {
        let t0 = Instant::now();
        let p = planner.plan(k, terrain, None).map_err(|e| e.message)?;
        cold.push(t0.elapsed().as_secs_f64() * 1e3);
        // The ground after this plan's dig (the plan's own tip path).
        let mut lowered = *terrain;
        let traj = p.trajectory().map_err(|e| e.to_string())?;
        let cut =
            planner_core::sqp::dug_profile(&model, &mut data, &traj).map_err(|e| e.to_string())?;
        if lowered.lower(&cut).is_ok() {
            let t0 = Instant::now();
            planner.plan(k, &lowered, Some(&p)).map_err(|e| e.message)?;
            warm.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok((cold, warm))
}

/// Runs `bench-stream`.
pub fn run(config: &Config, a: BenchArgs) -> Result<(), String> {
    let mut rt = config.runtime().map_err(|e| e.to_string())?;
    if let Some(r) = a.rate_hz {
        rt.stream.rate_hz = super::stream_rate_hz("--rate-hz", r)?;
    }
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(format!("--duration {}: allowed (0, 3600] s", a.duration));
    }
    let scenario = config
        .scenario(&rt.planner.scenario)
        .map_err(|e| e.to_string())?;
    let terrain = DefaultTerrain::new(&scenario.params.terrain).map_err(|e| e.to_string())?;
    // The replans time one solve each: a warm replan without the cold
    // comparison of `planner.compare_cold`.
    let settings = excavator_config::PlannerSettings {
        compare_cold: false,
        ..rt.planner.clone()
    };
    let mut planner = SqpPlanner::new(&config.machine, scenario.params.clone(), settings)?;
    let (standalone_cold, standalone_warm) =
        replan_times(&mut planner, &terrain, a.replans, config)?;

    let bus = InProcessBus::new(BusConfig {
        bitrate: rt.can.bitrate,
        ..BusConfig::default()
    });
    let plant = Plant::new(
        &config.machine,
        scenario.params.soil,
        &scenario.params.terrain,
        scenario.params.initial_keypoints[0],
        PlantSettings::default(),
    )
    .map_err(|e| e.to_string())?;
    let (acts, ranges) = actuators(config);
    // Services of its own: a running `excavator run` is not disturbed.
    let names =
        crate::ipc::ServiceNames::with_prefix(&format!("excavator-bench-{}", std::process::id()));
    let periods = (a.duration * rt.stream.rate_hz).round() as u64;
    let setup = StreamSetup {
        period_ns: rt.stream.period_ns(),
        status_every: rt.stream.status_every,
        realtime_priority: rt.stream.realtime_priority,
        lock_memory: rt.stream.lock_memory,
        supervisor: rt.supervisor.clone(),
        addresses: Addresses::new(rt.can.runtime_address, rt.can.ecu_addresses)
            .map_err(|e| format!("{e:?}"))?,
        machine: config.machine,
        soil: scenario.params.soil,
        actuators: acts,
        ranges,
        ipc: Some(names),
        max_periods: Some(periods),
    };
    let shared = Arc::new(Shared::default());
    let mut handover = Handover::new();
    let (mut cycle_end, stream_end) = handover.split();
    let node = bus.connect("runtime");
    let streamer =
        Streamer::new(setup, node, stream_end, Arc::clone(&shared)).map_err(|e| e.to_string())?;
    let stop_plant = AtomicBool::new(false);
    eprintln!(
        "streaming {periods} periods at {} Hz ({} s){}",
        rt.stream.rate_hz,
        a.duration,
        if a.replans > 0 {
            format!(", {} replans alongside", a.replans)
        } else {
            String::new()
        }
    );
    let (report, plant_run, in_loop) = std::thread::scope(|s| {
        let p = s.spawn(|| run_plant(plant, &bus, &stop_plant, false, rt.stream.period_ns()));
        let h = s.spawn(|| streamer.run());
        // The plant ends also when the replans unwind (a defect).
        let stop_plant_guard = SetOnDrop(&stop_plant);
        // Replans while the loop runs (after it reached Ready).
        let mut in_loop = Ok((Vec::new(), Vec::new()));
        if a.replans > 0 {
            let t0 = Instant::now();
            while shared.state.load(Ordering::Acquire) == 0 && t0.elapsed().as_secs() < 5 {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            in_loop = replan_times(&mut planner, &terrain, a.replans, config);
        }
        let report = h.join().map_err(thread_panicked("streaming"));
        drop(stop_plant_guard);
        let plant_run = p.join().map_err(thread_panicked("plant"));
        (report, plant_run, in_loop)
    });
    let report = report?.map_err(|e| e.to_string())?;
    let plant_run = plant_run??;
    let (mut loop_cold, mut loop_warm) = in_loop?;
    let (mut sc, mut sw) = (standalone_cold, standalone_warm);
    let mut events = Vec::new();
    while let Some(e) = cycle_end.events.dequeue() {
        match e {
            crate::stream::handover::Event::Transition { transition: t, .. } => {
                events.push(format!("{:.3} s {t}", t.time_s))
            }
            crate::stream::handover::Event::Noted {
                time_s,
                trigger,
                refused,
                state,
                ..
            } => events.push(format!(
                "{time_s:.3} s {} {}",
                if refused { "refused" } else { "noted" },
                trigger.noted_in(state)
            )),
            _ => {}
        }
    }
    let out = json!({
        "rate_hz": rt.stream.rate_hz,
        "duration_s": a.duration,
        "periods": report.periods,
        "deadline_misses": report.deadline_misses,
        "period_error_us": {"p50": report.period_error_us[0], "p99": report.period_error_us[1], "max": report.period_error_us[2]},
        "setpoint_write_latency_us": {"p50": report.write_latency_us[0], "p99": report.write_latency_us[1], "max": report.write_latency_us[2]},
        "setpoints_sent": report.setpoints_sent,
        "final_state": report.final_state.name(),
        "supervisor_events": events,
        "sched_fifo": report.realtime.fifo_priority,
        "memory_locked": report.realtime.memory_locked,
        "plant_late_ticks": plant_run.late_ticks,
        "replan_standalone": {"cold": stats(&mut sc), "warm": stats(&mut sw)},
        "replan_in_loop": {"cold": stats(&mut loop_cold), "warm": stats(&mut loop_warm)},
    });
    super::print_json(&out)
}
