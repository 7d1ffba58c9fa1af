//! One onboard session: the streaming thread on a CAN transport and the
//! dig-cycle loop with the SQP planner on the calling thread, sharing the
//! lock-free hand-over; plans published on `excavator/plan` from the cycle
//! thread, state and status from the streaming thread. `run` and `demo` are
//! thin shells over [`run_session`].

use std::sync::Arc;
use std::time::Duration;

use can_io::{Addresses, CanTransport};
use excavator_config::{Config, RuntimeConfig, Scenario};
use hil_sim::actuator::Actuator;
use hil_sim::PlantSettings;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use planner_core::terrain::DefaultTerrain;

use crate::cycle::{CycleLoop, LoopReport, LoopSettings};
use crate::ipc::{Ipc, ServiceNames};
use crate::plan_payload::plan_payload;
use crate::planner::{CyclePlanner, SqpPlanner};
use crate::stop_flag::SetOnDrop;
use crate::stream::handover::Handover;
use crate::stream::{Shared, StreamReport, StreamSetup, Streamer};

/// What a session returns.
#[derive(Debug)]
pub struct SessionResult {
    /// The cycle loop's view.
    pub cycles: LoopReport,
    /// The streaming thread's figures.
    pub stream: StreamReport,
    /// Monotonic time (ns) of the streaming loop's start: its `time_s = 0`.
    pub start_ns: u64,
}

/// How far the loop got, for an error that has no session result: the
/// cycles it began, those that dug, and why it stopped.
fn loop_summary(report: &LoopReport) -> String {
    let begun = report.earlier.count + report.cycles.len() as u64;
    let dug = report.earlier.dug + report.cycles.iter().filter(|c| c.dig.is_some()).count() as u64;
    format!(
        "the cycle loop began {begun} {}, {dug} of them dug, and ended: {}",
        if begun == 1 { "cycle" } else { "cycles" },
        report.stopped.as_deref().unwrap_or("all cycles done")
    )
}

/// The service names of `rt`.
pub fn service_names(rt: &RuntimeConfig) -> ServiceNames {
    ServiceNames {
        plan: rt.ipc.plan_service.clone(),
        state: rt.ipc.state_service.clone(),
        status: rt.ipc.status_service.clone(),
        command: rt.ipc.command_service.clone(),
    }
}

/// The machine's actuators and joint ranges as the ECUs use them.
pub fn actuators(config: &Config) -> ([Actuator; 4], [(f64, f64); 4]) {
    let h = &config.machine.hydraulics;
    let s = PlantSettings::default();
    let acts = [
        Actuator::swing(&h.swing, h, &s),
        Actuator::cylinder(&h.boom, h, &s),
        Actuator::cylinder(&h.stick, h, &s),
        Actuator::cylinder(&h.bucket, h, &s),
    ];
    let lim = config.machine.limits();
    (acts, core::array::from_fn(|j| (lim[j].q_min, lim[j].q_max)))
}

/// Wraps the session's SQP planner (tests: a planner that fails on cue).
pub type PlannerHook<'a> = &'a mut dyn FnMut(SqpPlanner) -> Box<dyn CyclePlanner>;

/// Runs `cycles` dig cycles on `transport` (see the module doc).
/// `progress` gets a short status line whenever the loop moves on;
/// `hook`, if given, wraps the planner the loop uses.
#[allow(clippy::too_many_arguments)]
pub fn run_session<T: CanTransport + Send>(
    config: &Config,
    rt: &RuntimeConfig,
    scenario: &Scenario,
    transport: T,
    cycles: u32,
    publish: bool,
    progress: &mut dyn FnMut(&str),
    hook: Option<PlannerHook<'_>>,
) -> Result<SessionResult, String> {
    let addresses = Addresses::new(rt.can.runtime_address, rt.can.ecu_addresses)
        .map_err(|e| format!("runtime.toml: can addresses: {e:?}"))?;
    let (acts, ranges) = actuators(config);
    let names = service_names(rt);
    let setup = StreamSetup {
        period_ns: rt.stream.period_ns(),
        status_every: rt.stream.status_every,
        realtime_priority: rt.stream.realtime_priority,
        lock_memory: rt.stream.lock_memory,
        supervisor: rt.supervisor.clone(),
        addresses,
        machine: config.machine,
        soil: scenario.params.soil,
        actuators: acts,
        ranges,
        ipc: publish.then(|| names.clone()),
        max_periods: None,
    };
    progress("building the planner (reachability map)");
    let sqp = SqpPlanner::new(&config.machine, scenario.params.clone(), rt.planner.clone())?;
    let mut planner: Box<dyn CyclePlanner> = match hook {
        Some(wrap) => wrap(sqp),
        None => Box::new(sqp),
    };
    let terrain =
        DefaultTerrain::new(&scenario.params.terrain).map_err(|e| format!("terrain: {e}"))?;
    // For the plan payloads (tip path, torques) and the transfer moves.
    let model = Model::new(&config.machine).map_err(|e| format!("model: {e:?}"))?;
    let mut data = Data::new(&model);
    let (soil, elements) = bucket_soil(
        &config.machine,
        scenario.params.soil,
        SoilSmoothing::default(),
    )
    .map_err(|e| format!("soil: {e}"))?;
    let ipc = if publish {
        Some(Ipc::with_names(names).map_err(|e| e.to_string())?)
    } else {
        None
    };
    let plan_pub = match &ipc {
        Some(i) => Some(i.plan_publisher().map_err(|e| e.to_string())?),
        None => None,
    };
    let shared = Arc::new(Shared::default());
    let mut handover = Handover::new();
    let (mut cycle_end, stream_end) = handover.split();
    let streamer = Streamer::new(setup, transport, stream_end, Arc::clone(&shared))
        .map_err(|e| e.to_string())?;
    let settings = LoopSettings {
        cycles,
        cycle: rt.cycle.clone(),
        limits: config.machine.limits(),
        linkage: planner_core::linkage::Linkage::new(&config.machine.hydraulics),
        bucket_width: config.machine.bucket_shape.width,
        model: model.clone(),
        ready_timeout: Duration::from_secs_f64(rt.supervisor.startup_timeout + 1.0),
        stop_time: crate::cycle::stop_time(
            &config.machine.limits(),
            &rt.supervisor.stop_deceleration,
        ),
        kept_cycles: crate::cycle::KEPT_CYCLES,
    };
    let mut seq = 0u64;
    let mut publish_plan = |p: &crate::planner::CyclePlan| {
        if let Some(publisher) = &plan_pub {
            seq += 1;
            let payload = plan_payload(p, seq, &model, &mut data, &soil, &elements);
            if let Err(e) = publisher.publish(&payload) {
                log::warn!(target: "runtime::ipc", "plan not published: {e}");
            }
        }
    };
    let wait = |d: Duration| match &ipc {
        Some(i) => i.wait(d),
        None => {
            std::thread::sleep(d);
            true
        }
    };
    let (report, stream) = std::thread::scope(|s| {
        let h = std::thread::Builder::new()
            .name("stream".into())
            .spawn_scoped(s, || streamer.run())
            .map_err(|e| format!("streaming thread: {e}"));
        let h = match h {
            Ok(h) => h,
            Err(e) => return Err(e),
        };
        // Ends the streaming thread also when the loop unwinds (a defect).
        let stop_streaming = SetOnDrop(&shared.stop);
        let lp = CycleLoop::new(
            &mut cycle_end,
            &shared,
            settings,
            terrain,
            &wait,
            &mut publish_plan,
            progress,
        );
        let report = lp.run(planner.as_mut());
        drop(stop_streaming);
        // Without the streaming thread's figures there is no session result,
        // but the error says how far the loop got.
        let stream = h
            .join()
            .map_err(|p| {
                let why = crate::planner_guard::thread_panicked("streaming")(p);
                format!("{why}; {}", loop_summary(&report))
            })?
            .map_err(|e| format!("{e}; {}", loop_summary(&report)))?;
        Ok((report, stream))
    })?;
    Ok(SessionResult {
        cycles: report,
        start_ns: shared.start_ns.load(core::sync::atomic::Ordering::Acquire),
        stream,
    })
}
