//! `runtime.toml` -> [`RuntimeConfig`]: the onboard process's settings (CAN,
//! streaming, supervisor thresholds, planner budgets, dig-cycle poses,
//! iceoryx2 service names). Every value is range-checked; errors name file,
//! key, value and the allowed range.

use std::path::Path;

use planner_core::params::{MachineParams, NJ};
use serde::Deserialize;

use crate::check::Checker;
use crate::{parse_toml, read, ConfigError};

/// Where setpoints go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CanInterface {
    /// The in-process bus (the plant runs in the same process).
    InProcess,
    /// A SocketCAN interface by name (`vcan0`, `can0`).
    SocketCan(String),
}

impl CanInterface {
    /// `"inproc"` or a SocketCAN name (1..=15 ASCII letters, digits, `_`, `-`, `.`).
    pub fn parse(s: &str) -> Result<Self, String> {
        if s == "inproc" {
            return Ok(Self::InProcess);
        }
        let ok = !s.is_empty()
            && s.len() <= 15
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
        if ok {
            Ok(Self::SocketCan(s.to_string()))
        } else {
            Err("\"inproc\" or an interface name of 1..=15 characters [A-Za-z0-9_.-]".into())
        }
    }
}

impl std::fmt::Display for CanInterface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::InProcess => f.write_str("inproc"),
            Self::SocketCan(s) => f.write_str(s),
        }
    }
}

/// `[can]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CanSettings {
    /// Interface.
    pub interface: CanInterface,
    /// In-process bus bit rate, bit/s.
    pub bitrate: u32,
    /// This process's source address.
    pub runtime_address: u8,
    /// ECU addresses, joint order.
    pub ecu_addresses: [u8; NJ],
}

/// `[stream]`.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSettings {
    /// Setpoint rate, Hz.
    pub rate_hz: f64,
    /// SCHED_FIFO priority (0: none requested).
    pub realtime_priority: u8,
    /// Lock the process's memory.
    pub lock_memory: bool,
    /// Status publication every N periods.
    pub status_every: u32,
}

impl StreamSettings {
    /// Lowest `rate_hz` a configuration may ask for, Hz.
    pub const MIN_RATE_HZ: f64 = 10.0;
    /// Highest `rate_hz` a configuration may ask for, Hz.
    pub const MAX_RATE_HZ: f64 = 1000.0;

    /// The streaming period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// `[supervisor]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SupervisorSettings {
    /// Feedback timeout, s.
    pub feedback_timeout: f64,
    /// Start-up timeout (all axes must report), s.
    pub startup_timeout: f64,
    /// E2E errors per window that fault the machine.
    pub e2e_error_limit: u32,
    /// E2E window, s.
    pub e2e_window: f64,
    /// Tracking error limit, m.
    pub tracking_error_limit: f64,
    /// How long the tracking error must stay above the limit, s.
    pub tracking_error_persist: f64,
    /// Controlled-stop deceleration per joint, rad/s^2.
    pub stop_deceleration: [f64; NJ],
}

/// Interpolation of the planned trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanMode {
    /// problem.md's linear interpolation.
    Paper,
    /// Clamped cubic spline.
    Smooth,
}

/// `[planner]`.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerSettings {
    /// Scenario name (task, terrain, soil).
    pub scenario: String,
    /// Interpolation mode.
    pub mode: PlanMode,
    /// Waypoints per segment.
    pub waypoints_per_segment: usize,
    /// Cold plan: SQP iterations.
    pub cold_max_iterations: usize,
    /// Cold plan: time budget, s.
    pub cold_time_budget: f64,
    /// Warm replans: SQP iterations.
    pub warm_max_iterations: usize,
    /// Warm replans: time budget, s.
    pub warm_time_budget: f64,
    /// Threads a solve uses: 1, or 2 (each evaluation pass split in two
    /// halves; the same plan, in less time).
    pub threads: usize,
    /// After a valid warm replan, also plan cold from the search on the
    /// same ground and run the cheaper valid plan of the two.
    pub compare_cold: bool,
}

/// `[cycle]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleSettings {
    /// Dump pose, rad.
    pub dump_pose: [f64; NJ],
    /// Transfer moves' speed as a fraction of the velocity limits and of the
    /// pump flow limit.
    pub transfer_speed_fraction: f64,
    /// Dwell at the dump pose, s.
    pub dump_dwell: f64,
    /// Hold after the dig, s.
    pub settle: f64,
    /// After a supervisor stop (hold, fault, e-stop), how long to wait for
    /// the operator's resume or reset before the loop ends, s; 0: end at once.
    pub operator_wait: f64,
}

/// `[ipc]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcSettings {
    /// Plan service name.
    pub plan_service: String,
    /// State service name.
    pub state_service: String,
    /// Status service name.
    pub status_service: String,
    /// Operator command service name (subscribed to).
    pub command_service: String,
}

/// The whole of `runtime.toml`.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeConfig {
    /// `[can]`.
    pub can: CanSettings,
    /// `[stream]`.
    pub stream: StreamSettings,
    /// `[supervisor]`.
    pub supervisor: SupervisorSettings,
    /// `[planner]`.
    pub planner: PlannerSettings,
    /// `[cycle]`.
    pub cycle: CycleSettings,
    /// `[ipc]`.
    pub ipc: IpcSettings,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    can: RawCan,
    stream: RawStream,
    supervisor: RawSupervisor,
    planner: RawPlanner,
    cycle: RawCycle,
    ipc: RawIpc,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCan {
    interface: String,
    bitrate: i64,
    runtime_address: i64,
    ecu_addresses: [i64; NJ],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStream {
    rate_hz: f64,
    realtime_priority: i64,
    lock_memory: bool,
    status_every: i64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSupervisor {
    feedback_timeout_ms: f64,
    startup_timeout_ms: f64,
    e2e_error_limit: i64,
    e2e_window_ms: f64,
    tracking_error_limit_m: f64,
    tracking_error_persist_ms: f64,
    stop_deceleration: [f64; NJ],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlanner {
    scenario: String,
    mode: String,
    waypoints_per_segment: i64,
    cold_max_iterations: i64,
    cold_time_budget_ms: f64,
    warm_max_iterations: i64,
    warm_time_budget_ms: f64,
    threads: i64,
    compare_cold: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCycle {
    dump_pose: [f64; NJ],
    transfer_speed_fraction: f64,
    dump_dwell_s: f64,
    settle_s: f64,
    operator_wait_s: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawIpc {
    plan_service: String,
    state_service: String,
    status_service: String,
    command_service: String,
}

impl Checker<'_> {
    fn int_within(&self, key: &str, v: i64, lo: i64, hi: i64) -> Result<i64, ConfigError> {
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(self.invalid(key, v, &format!("an integer in [{lo}, {hi}]")))
        }
    }

    fn address(&self, key: &str, v: i64) -> Result<u8, ConfigError> {
        // J1939: 0xFE is the null address, 0xFF global.
        if (0..=0xFD).contains(&v) {
            Ok(v as u8)
        } else {
            Err(self.invalid(key, format!("{v:#x}"), "a source address in [0x00, 0xFD]"))
        }
    }

    fn service(&self, key: &str, v: &str) -> Result<String, ConfigError> {
        let ok = !v.is_empty()
            && v.len() <= 255
            && !v.starts_with('/')
            && v.bytes().all(|b| b.is_ascii_graphic());
        if ok {
            Ok(v.to_string())
        } else {
            Err(self.invalid(
                key,
                format!("{v:?}"),
                "1..=255 printable ASCII characters without spaces, not starting with '/'",
            ))
        }
    }
}

/// Reads and validates `runtime.toml`; the dump pose is checked against
/// `machine`'s joint ranges.
pub fn load_runtime(path: &Path, machine: &MachineParams) -> Result<RuntimeConfig, ConfigError> {
    let text = read(path)?;
    parse_runtime(&text, &path.display().to_string(), machine)
}

/// Parses and validates the text of a `runtime.toml`.
pub fn parse_runtime(
    text: &str,
    file: &str,
    machine: &MachineParams,
) -> Result<RuntimeConfig, ConfigError> {
    let raw: Raw = parse_toml(text, file)?;
    let c = Checker { file };

    let interface = CanInterface::parse(&raw.can.interface).map_err(|allowed| {
        c.invalid(
            "can.interface",
            format!("{:?}", raw.can.interface),
            &allowed,
        )
    })?;
    let bitrate = c.int_within("can.bitrate", raw.can.bitrate, 10_000, 1_000_000)? as u32;
    let runtime_address = c.address("can.runtime_address", raw.can.runtime_address)?;
    let mut ecu_addresses = [0u8; NJ];
    for (j, &a) in raw.can.ecu_addresses.iter().enumerate() {
        let key = format!("can.ecu_addresses[{j}]");
        ecu_addresses[j] = c.address(&key, a)?;
        let taken = ecu_addresses[..j].contains(&ecu_addresses[j]);
        if taken || ecu_addresses[j] == runtime_address {
            return Err(c.invalid(
                &key,
                format!("{a:#x}"),
                "an address no other node uses (runtime_address and the other ECUs)",
            ));
        }
    }

    let s = &raw.stream;
    let rate_hz = c.within(
        "stream.rate_hz",
        s.rate_hz,
        StreamSettings::MIN_RATE_HZ,
        StreamSettings::MAX_RATE_HZ,
    )?;
    let realtime_priority = c.int_within("stream.realtime_priority", s.realtime_priority, 0, 99)?;
    let status_every = c.int_within("stream.status_every", s.status_every, 1, 10_000)?;

    let sv = &raw.supervisor;
    let period_ms = 1e3 / rate_hz;
    // At least 1.5 periods of the slower feedback stream (ValveFeedback,
    // 20 ms; AxisFeedback is 10 ms, can-io's table): below that the
    // stream's E2E receiver would time out between two of its frames and
    // discard every one.
    let feedback_timeout_ms = c.within(
        "supervisor.feedback_timeout_ms",
        sv.feedback_timeout_ms,
        30.0,
        1000.0,
    )?;
    let startup_timeout_ms = c.within(
        "supervisor.startup_timeout_ms",
        sv.startup_timeout_ms,
        feedback_timeout_ms,
        60_000.0,
    )?;
    let e2e_error_limit =
        c.int_within("supervisor.e2e_error_limit", sv.e2e_error_limit, 1, 100_000)?;
    let e2e_window_ms = c.within(
        "supervisor.e2e_window_ms",
        sv.e2e_window_ms,
        period_ms,
        600_000.0,
    )?;
    let tracking = c.within(
        "supervisor.tracking_error_limit_m",
        sv.tracking_error_limit_m,
        0.01,
        2.0,
    )?;
    let persist = c.within(
        "supervisor.tracking_error_persist_ms",
        sv.tracking_error_persist_ms,
        0.0,
        10_000.0,
    )?;
    let mut stop_deceleration = [0.0; NJ];
    for (j, &a) in sv.stop_deceleration.iter().enumerate() {
        stop_deceleration[j] =
            c.within(&format!("supervisor.stop_deceleration[{j}]"), a, 0.05, 20.0)?;
    }

    let p = &raw.planner;
    if p.scenario.is_empty() {
        return Err(c.invalid(
            "planner.scenario",
            "\"\"",
            "a scenario name in config/scenarios",
        ));
    }
    let mode = match p.mode.as_str() {
        "paper" => PlanMode::Paper,
        "smooth" => PlanMode::Smooth,
        other => {
            return Err(c.invalid(
                "planner.mode",
                format!("{other:?}"),
                "\"paper\" or \"smooth\"",
            ))
        }
    };
    let q = c.int_within(
        "planner.waypoints_per_segment",
        p.waypoints_per_segment,
        1,
        planner_core::trajectory::MAX_WAYPOINTS_PER_SEGMENT as i64,
    )?;
    let cold_it = c.int_within(
        "planner.cold_max_iterations",
        p.cold_max_iterations,
        1,
        10_000,
    )?;
    let warm_it = c.int_within(
        "planner.warm_max_iterations",
        p.warm_max_iterations,
        1,
        10_000,
    )?;
    let threads = c.int_within("planner.threads", p.threads, 1, 2)?;
    let cold_ms = c.within(
        "planner.cold_time_budget_ms",
        p.cold_time_budget_ms,
        1.0,
        600_000.0,
    )?;
    let warm_ms = c.within(
        "planner.warm_time_budget_ms",
        p.warm_time_budget_ms,
        1.0,
        600_000.0,
    )?;

    let cy = &raw.cycle;
    let limits = machine.limits();
    let mut dump_pose = [0.0; NJ];
    for j in 0..NJ {
        let (lo, hi) = (limits[j].q_min, limits[j].q_max);
        dump_pose[j] = c.within(&format!("cycle.dump_pose[{j}]"), cy.dump_pose[j], lo, hi)?;
    }
    let fraction = cy.transfer_speed_fraction;
    if !(fraction.is_finite() && fraction > 0.0 && fraction <= 1.0) {
        return Err(c.invalid("cycle.transfer_speed_fraction", fraction, "(0, 1]"));
    }
    let dump_dwell = c.within("cycle.dump_dwell_s", cy.dump_dwell_s, 0.0, 60.0)?;
    let settle = c.within("cycle.settle_s", cy.settle_s, 0.0, 60.0)?;
    let operator_wait = c.within("cycle.operator_wait_s", cy.operator_wait_s, 0.0, 86_400.0)?;

    let ip = &raw.ipc;
    let plan_service = c.service("ipc.plan_service", &ip.plan_service)?;
    let state_service = c.service("ipc.state_service", &ip.state_service)?;
    let status_service = c.service("ipc.status_service", &ip.status_service)?;
    if state_service == plan_service {
        return Err(c.invalid(
            "ipc.state_service",
            format!("{state_service:?}"),
            "a name different from ipc.plan_service",
        ));
    }
    if status_service == plan_service || status_service == state_service {
        return Err(c.invalid(
            "ipc.status_service",
            format!("{status_service:?}"),
            "a name different from ipc.plan_service and ipc.state_service",
        ));
    }
    let command_service = c.service("ipc.command_service", &ip.command_service)?;
    if [&plan_service, &state_service, &status_service].contains(&&command_service) {
        return Err(c.invalid(
            "ipc.command_service",
            format!("{command_service:?}"),
            "a name different from ipc.plan_service, ipc.state_service and ipc.status_service",
        ));
    }

    Ok(RuntimeConfig {
        can: CanSettings {
            interface,
            bitrate,
            runtime_address,
            ecu_addresses,
        },
        stream: StreamSettings {
            rate_hz,
            realtime_priority: realtime_priority as u8,
            lock_memory: s.lock_memory,
            status_every: status_every as u32,
        },
        supervisor: SupervisorSettings {
            feedback_timeout: feedback_timeout_ms * 1e-3,
            startup_timeout: startup_timeout_ms * 1e-3,
            e2e_error_limit: e2e_error_limit as u32,
            e2e_window: e2e_window_ms * 1e-3,
            tracking_error_limit: tracking,
            tracking_error_persist: persist * 1e-3,
            stop_deceleration,
        },
        planner: PlannerSettings {
            scenario: p.scenario.clone(),
            mode,
            waypoints_per_segment: q as usize,
            cold_max_iterations: cold_it as usize,
            cold_time_budget: cold_ms * 1e-3,
            warm_max_iterations: warm_it as usize,
            warm_time_budget: warm_ms * 1e-3,
            threads: threads as usize,
            compare_cold: p.compare_cold,
        },
        cycle: CycleSettings {
            dump_pose,
            transfer_speed_fraction: fraction,
            dump_dwell,
            settle,
            operator_wait,
        },
        ipc: IpcSettings {
            plan_service,
            state_service,
            status_service,
            command_service,
        },
    })
}
