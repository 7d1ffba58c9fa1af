//! `excavator run --can vcan0|can0|inproc`: the onboard dig-cycle loop.
//!
//! On a SocketCAN interface it drives whatever valve controllers answer
//! there (e.g. `excavator sim --can vcan0` in another process). With
//! `inproc` the hil-sim plant and its four ECUs run in this process on the
//! in-process bus. Plans, state and status are published on iceoryx2 (the
//! names in runtime.toml), and operator commands taken from there
//! (`excavator command stop|resume|reset`); Ctrl-C makes a controlled stop
//! and ends.

use std::sync::atomic::AtomicBool;

use can_io::transport::inproc::{BusConfig, InProcessBus};
use clap::Args;
use excavator_config::{CanInterface, Config, RuntimeConfig, Scenario};
use hil_sim::{Plant, PlantSettings};
use serde_json::{json, Value};

use super::plan::status_detail;
use crate::cycle::CycleRecord;
use crate::onboard::{run_session, PlannerHook, SessionResult};
use crate::planner::{Alternative, CyclePlan};
use crate::planner_guard::thread_panicked;
use crate::plant_thread::{record_bus, run_plant, PlantRun};
use crate::stop_flag::SetOnDrop;

/// `excavator run` arguments.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// CAN interface: `inproc` (plant simulated in this process), `vcan0`, `can0`, ...
    /// (default: runtime.toml's can.interface).
    #[arg(long)]
    can: Option<String>,
    /// Dig cycles (default: until Ctrl-C).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    cycles: Option<u32>,
    /// Write a JSON summary to this file.
    #[arg(long)]
    json: Option<std::path::PathBuf>,
    /// Do not publish on iceoryx2 (and so take no operator commands).
    #[arg(long)]
    no_ipc: bool,
    /// After a hold, fault or e-stop, wait this long for `excavator command
    /// resume|reset` before ending, s (default: runtime.toml's cycle.operator_wait_s).
    #[arg(long, value_parser = parse_wait)]
    operator_wait: Option<f64>,
    /// Use `<prefix>/plan|state|status|command` instead of runtime.toml's names.
    #[arg(long)]
    ipc_prefix: Option<String>,
}

fn parse_wait(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("{s:?} is not a number of seconds"))?;
    if v.is_finite() && (0.0..=86_400.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s} is outside [0, 86400] s"))
    }
}

/// Replaces the service names by `<prefix>/plan|state|status|command`.
pub fn apply_prefix(rt: &mut RuntimeConfig, prefix: Option<&str>) {
    if let Some(p) = prefix {
        let n = crate::ipc::ServiceNames::with_prefix(p);
        rt.ipc.plan_service = n.plan;
        rt.ipc.state_service = n.state;
        rt.ipc.status_service = n.status;
        rt.ipc.command_service = n.command;
    }
}

/// What an in-process session records besides its report.
#[derive(Debug, Clone, Copy, Default)]
pub struct Recording<'a> {
    /// A candump log of the whole bus.
    pub can_log: Option<&'a std::path::Path>,
    /// The plant every 10 ms ([`PlantRun::samples`], for the demo's
    /// tracking figures); off for `run`, which may go on for hours.
    pub plant_samples: bool,
}

/// A session on the in-process bus with the simulated machine, and what the
/// plant recorded.
#[allow(clippy::too_many_arguments)]
pub fn inproc_session(
    config: &Config,
    rt: &RuntimeConfig,
    scenario: &Scenario,
    cycles: u32,
    publish: bool,
    recording: Recording<'_>,
    progress: &mut dyn FnMut(&str),
    hook: Option<PlannerHook<'_>>,
) -> Result<(SessionResult, PlantRun, Option<u64>), String> {
    let bus = InProcessBus::new(BusConfig {
        bitrate: rt.can.bitrate,
        ..BusConfig::default()
    });
    let log_file = match recording.can_log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| format!("--can-log {}: {e}", p.display()))?,
        )),
        None => None,
    };
    let q0 = scenario.params.initial_keypoints[0];
    let plant = Plant::new(
        &config.machine,
        scenario.params.soil,
        &scenario.params.terrain,
        q0,
        PlantSettings::default(),
    )
    .map_err(|e| e.to_string())?;
    let stop_plant = AtomicBool::new(false);
    let stop_log = AtomicBool::new(false);
    let runtime_node = bus.connect("runtime");
    std::thread::scope(|s| {
        let recorder = log_file.map(|f| {
            let bus = bus.clone();
            let stop = &stop_log;
            s.spawn(move || record_bus(&bus, f, stop))
        });
        let plant = s.spawn(|| {
            let period_ns = rt.stream.period_ns();
            run_plant(plant, &bus, &stop_plant, recording.plant_samples, period_ns)
        });
        // Both end also when the session unwinds (a defect).
        let (stop_plant_guard, stop_log_guard) = (SetOnDrop(&stop_plant), SetOnDrop(&stop_log));
        let session = run_session(
            config,
            rt,
            scenario,
            runtime_node,
            cycles,
            publish,
            progress,
            hook,
        );
        drop(stop_plant_guard);
        let plant = plant.join().map_err(thread_panicked("plant"))?;
        drop(stop_log_guard);
        let lines = match recorder {
            Some(h) => Some(h.join().map_err(thread_panicked("candump"))??),
            None => None,
        };
        Ok((session?, plant?, lines))
    })
}

/// What the cycle records a long run no longer keeps came to.
pub fn earlier_json(e: &crate::cycle::EarlierCycles) -> Value {
    json!({
        "cycles": e.count,
        "dug": e.dug,
        "area_dug_m2": e.area_dug,
        "transitions": e.transitions,
    })
}

/// The loop's per-cycle summary as JSON rows (shared with `demo`).
pub fn cycle_rows(r: &SessionResult) -> Vec<Value> {
    r.cycles.cycles.iter().map(cycle_row).collect()
}

/// The cycle's planning time, us: its plan's, else its failure's (a failed
/// planning took time too; None only when neither is there).
pub fn plan_time_us(c: &CycleRecord) -> Option<u64> {
    c.plan
        .as_ref()
        .map(|p| p.plan_time_us)
        .or(c.failure.as_ref().map(|f| f.elapsed_us))
}

/// One cycle's row of [`cycle_rows`].
pub fn cycle_row(c: &CycleRecord) -> Value {
    let p = c.plan.as_ref();
    let (family, field) = p.map_or((None, None), |p| status_detail(&p.status));
    json!({
        "cycle": c.cycle,
        "warm": p.map(|p| p.warm),
        "status": p.map(|p| p.status.name()),
        "infeasible_family": family,
        "invalid_input_field": field,
        "feasible": p.map(|p| p.feasible),
        "fallback_to_cycle": c.fallback,
        "failure": c.failure.as_ref().map(|f| &f.message),
        "failure_time_ms": c.failure.as_ref().map(|f| f.elapsed_us as f64 * 1e-3),
        "cold_retry_after": c.retry,
        "rejected_plan": c.rejected.as_ref().map(|r| json!({
            "warm": r.warm,
            "status": r.status.name(),
            "feasible": r.feasible,
            "violated_family": r.violated,
            "plan_time_ms": r.plan_time_us as f64 * 1e-3,
            "torque_cost": r.torque_cost,
        })),
        "alternative": alternative_json(p),
        "plan_time_ms": plan_time_us(c).map(|t| t as f64 * 1e-3),
        "iterations": p.map(|p| p.iterations),
        "torque_cost": p.map(|p| p.torque_cost),
        "swept_volume_m3": p.map(|p| p.swept_volume),
        "area_dug_runtime_m2": c.area_dug,
        "feedback_tracking_rms_m": c.dig.map(|d| d.tracking_rms()),
        "feedback_tracking_max_m": c.dig.map(|d| d.tracking_max),
        "deadline_misses": c.dig.map(|d| d.deadline_misses),
        "supervisor_events": c.events,
        "planned_on_terrain_m": p.map(|p| p.terrain.points().to_vec()),
    })
}

/// The plan a compared replan did not keep (`planner.compare_cold`), as
/// JSON; `null` when no comparison ran. Shared with `demo`.
pub fn alternative_json(p: Option<&CyclePlan>) -> Value {
    match p.and_then(|p| p.alternative.as_ref()) {
        None => Value::Null,
        Some(Alternative::Planned(o)) => json!({
            "warm": o.warm,
            "status": o.status.name(),
            "feasible": o.feasible,
            "valid": o.valid(),
            "torque_cost": o.torque_cost,
            "iterations": o.iterations,
            "plan_time_ms": o.plan_time_us as f64 * 1e-3,
        }),
        Some(Alternative::Failed(f)) => json!({
            "warm": false,
            "failure": f.message,
            "plan_time_ms": f.elapsed_us as f64 * 1e-3,
        }),
    }
}

/// The streaming figures as JSON.
pub fn stream_json(r: &SessionResult) -> Value {
    let s = &r.stream;
    json!({
        "periods": s.periods,
        "deadline_misses": s.deadline_misses,
        "period_error_us": {"p50": s.period_error_us[0], "p99": s.period_error_us[1], "max": s.period_error_us[2]},
        "setpoint_write_latency_us": {"p50": s.write_latency_us[0], "p99": s.write_latency_us[1], "max": s.write_latency_us[2]},
        "setpoints_sent": s.setpoints_sent,
        "send_errors": s.send_errors,
        "final_state": s.final_state.name(),
        "transitions": s.transitions,
        "events_dropped": s.events_dropped,
        "operator_commands": {"received": s.commands_received, "ignored": s.commands_ignored},
        "sched_fifo": s.realtime.fifo_priority,
        "memory_locked": s.realtime.memory_locked,
    })
}

/// Runs `run`.
pub fn run(config: &Config, a: RunArgs) -> Result<(), String> {
    let mut rt = config.runtime().map_err(|e| e.to_string())?;
    if let Some(c) = &a.can {
        rt.can.interface =
            CanInterface::parse(c).map_err(|allowed| format!("--can {c:?}: allowed {allowed}"))?;
    }
    apply_prefix(&mut rt, a.ipc_prefix.as_deref());
    if let Some(w) = a.operator_wait {
        rt.cycle.operator_wait = w;
    }
    if a.no_ipc && rt.cycle.operator_wait > 0.0 {
        log::warn!(target: "runtime::run", "--no-ipc: no operator commands can arrive, so a stop ends the run (operator wait 0)");
        rt.cycle.operator_wait = 0.0;
    }
    let scenario = config
        .scenario(&rt.planner.scenario)
        .map_err(|e| format!("runtime.toml planner.scenario: {e}"))?;
    let report = super::JsonReport::create_if(a.json.as_deref(), "--json")?;
    let cycles = a.cycles.unwrap_or(u32::MAX);
    let mut progress = |s: &str| log::info!(target: "runtime::cycle", "{s}");
    log::info!(
        "excavator run: {} at {} Hz, scenario {}, {} cycles",
        rt.can.interface,
        rt.stream.rate_hz,
        scenario.name,
        a.cycles.map_or("unlimited".to_string(), |c| c.to_string())
    );
    let (session, plant) = match &rt.can.interface {
        CanInterface::InProcess => {
            let (s, p, _) = inproc_session(
                config,
                &rt,
                &scenario,
                cycles,
                !a.no_ipc,
                Recording::default(),
                &mut progress,
                None,
            )?;
            (s, Some(p))
        }
        CanInterface::SocketCan(iface) => {
            let t = open_socketcan(iface)?;
            (
                run_session(
                    config,
                    &rt,
                    &scenario,
                    t,
                    cycles,
                    !a.no_ipc,
                    &mut progress,
                    None,
                )?,
                None,
            )
        }
    };
    let rows = cycle_rows(&session);
    for r in &rows {
        println!("{r}");
    }
    let summary = json!({
        "can": rt.can.interface.to_string(),
        "rate_hz": rt.stream.rate_hz,
        "scenario": scenario.name,
        "cycles": rows,
        // A run until stopped keeps the latest cycle records only.
        "earlier_cycles": earlier_json(&session.cycles.earlier),
        "stream": stream_json(&session),
        "stopped": session.cycles.stopped,
        "plant_volumes_dug_m3": plant.as_ref().map(|p| p.cycles.iter().map(|c| c.volume).collect::<Vec<_>>()),
        "plant_late_ticks": plant.as_ref().map(|p| p.late_ticks),
    });
    if let Some(r) = report {
        r.write(&summary)?;
    }
    super::print_json(&summary["stream"])?;
    match &session.cycles.stopped {
        Some(why) if !why.starts_with("termination signal") => Err(format!("stopped: {why}")),
        _ => Ok(()),
    }
}

#[cfg(target_os = "linux")]
fn open_socketcan(iface: &str) -> Result<can_io::transport::socketcan::SocketCanTransport, String> {
    can_io::transport::socketcan::SocketCanTransport::open(iface)
        .map_err(|e| format!("--can {iface}: {e:?}"))
}

#[cfg(not(target_os = "linux"))]
fn open_socketcan(iface: &str) -> Result<can_io::transport::inproc::BusNode, String> {
    Err(format!(
        "--can {iface}: SocketCAN needs Linux; use --can inproc"
    ))
}
