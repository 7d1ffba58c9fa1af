//! `excavator sim`: the hydraulic plant and its four valve-controller ECUs
//! (hil-sim) on a CAN interface, paced to the wall clock.
//!
//! `--can vcan0` (or any SocketCAN interface) opens one socket per ECU, so a
//! runtime process on the same interface drives the simulated machine.
//! `--can inproc` runs on an in-process bus on which nobody sends
//! setpoints: the ECUs time out (after 50 ms at 100 Hz) and stay in their safe state
//! (spools centred, load held by the trapped oil), so the arm holds its pose;
//! this demonstrates the safe state and the plant's static balance.

use std::path::PathBuf;
use std::time::Duration;

use can_io::transport::inproc::{BusConfig, InProcessBus};
use can_io::CanTransport;
use clap::Args;
use excavator_config::Config;
use hil_sim::{Plant, PlantSettings, Rig};
use serde_json::json;

/// `sim` arguments.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// CAN interface (e.g. vcan0) or `inproc` for an in-process bus.
    #[arg(long)]
    can: String,
    /// Write the plant state every 10 ms to this CSV file.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Soil preset of soils.toml the plant digs (default: the scenario's).
    #[arg(long)]
    soil: Option<String>,
    /// Run time, s (default: until killed).
    #[arg(long)]
    duration: Option<f64>,
    /// Scenario for the terrain and the initial pose (its first keypoint).
    #[arg(long, default_value = "exp3_soft_soil")]
    scenario: String,
    /// Integration sub-step, ms (default 0.25). Up to 1 ms (one sub-step per
    /// control tick) keeps `omega_h dt` = 0.19 < 2: a cheaper plant for
    /// emulated CPUs (the QEMU VM of tools/hil-vm) at some loss of fidelity.
    #[arg(long)]
    substep_ms: Option<f64>,
    /// Setpoint rate the ECUs are commissioned for, Hz (default:
    /// runtime.toml's `stream.rate_hz`, the rate a runtime on the same
    /// config streams at): their setpoint timeout and acceleration lead
    /// follow its period.
    #[arg(long)]
    setpoint_rate_hz: Option<f64>,
}

/// Runs `sim`.
pub fn run(config: &Config, a: SimArgs) -> Result<(), String> {
    let sc = config.scenario(&a.scenario).map_err(|e| e.to_string())?;
    let soil_name = a.soil.clone().unwrap_or_else(|| sc.soil_name.clone());
    let soil = *config.soils.get(&soil_name).ok_or_else(|| {
        format!(
            "--soil: {soil_name:?} is not in soils.toml ({:?})",
            config.soils.keys().collect::<Vec<_>>()
        )
    })?;
    // `Duration::from_secs_f64` panics above u64::MAX s (1e300 is finite):
    // the checked conversion makes that an error like any other bad value.
    let duration = match a.duration {
        Some(d) if d.is_finite() && d > 0.0 => Duration::try_from_secs_f64(d)
            .map_err(|_| format!("--duration: {d} s is too long to represent"))?,
        Some(d) => {
            return Err(format!(
                "--duration: {d} is not a positive number of seconds"
            ))
        }
        None => Duration::MAX,
    };
    // The runtime's own range: ECUs commissioned for a rate no runtime
    // streams at would test nothing.
    let rate_hz = match a.setpoint_rate_hz {
        Some(r) => super::stream_rate_hz("--setpoint-rate-hz", r)?,
        None => config.runtime().map_err(|e| e.to_string())?.stream.rate_hz,
    };
    let setpoint_period_us = (1e6 / rate_hz).round() as u64;
    let mut settings = PlantSettings::default();
    match a.substep_ms {
        Some(ms) if ms.is_finite() && ms > 0.0 && ms <= 1.0 => settings.dt = ms * 1e-3,
        Some(ms) => return Err(format!("--substep-ms: {ms} is not in (0, 1] ms")),
        None => {}
    }
    let q0 = sc.params.initial_keypoints[0];
    let plant = Plant::new(&config.machine, soil, &sc.params.terrain, q0, settings)
        .map_err(|e| e.to_string())?;
    let mut log = match &a.log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| format!("--log {}: {e}", p.display()))?,
        )),
        None => None,
    };
    if a.can == "inproc" {
        let bus = InProcessBus::new(BusConfig::default());
        let nodes = ["swing", "boom", "stick", "bucket"].map(|n| bus.connect(&format!("ecu-{n}")));
        drive(
            Rig::with_setpoint_period(plant, nodes, setpoint_period_us),
            duration,
            log.as_mut(),
            &a,
            &soil_name,
            rate_hz,
        )
    } else {
        open_socketcan(&a.can).and_then(|t| {
            let rig = Rig::with_setpoint_period(plant, t, setpoint_period_us);
            drive(rig, duration, log.as_mut(), &a, &soil_name, rate_hz)
        })
    }
}

#[cfg(target_os = "linux")]
fn open_socketcan(
    iface: &str,
) -> Result<[can_io::transport::socketcan::SocketCanTransport; 4], String> {
    use can_io::transport::socketcan::SocketCanTransport;
    let open = || SocketCanTransport::open(iface).map_err(|e| format!("--can {iface}: {e:?}"));
    Ok([open()?, open()?, open()?, open()?])
}

#[cfg(not(target_os = "linux"))]
fn open_socketcan(iface: &str) -> Result<[can_io::transport::inproc::BusNode; 4], String> {
    Err(format!(
        "--can {iface}: SocketCAN needs Linux; use --can inproc"
    ))
}

const HEADER: &str = "t,q0,q1,q2,q3,qd0,qd1,qd2,qd3,spool0,spool1,spool2,spool3,\
pa0,pa1,pa2,pa3,pb0,pb1,pb2,pb3,p_supply,pump_flow,tau0,tau1,tau2,tau3,tip_r,tip_z,\
safe0,safe1,safe2,safe3";

fn csv_line<T: CanTransport>(rig: &Rig<T>) -> String {
    let st = rig.plant.state();
    let o = rig.plant.outputs();
    let mut v: Vec<String> = vec![format!("{:.4}", st.time)];
    v.extend(st.q.iter().map(|x| format!("{x:.6}")));
    v.extend(st.qd.iter().map(|x| format!("{x:.6}")));
    v.extend(st.axes.iter().map(|a| format!("{:.4}", a.spool)));
    v.extend(st.axes.iter().map(|a| format!("{:.0}", a.p_a)));
    v.extend(st.axes.iter().map(|a| format!("{:.0}", a.p_b)));
    v.push(format!("{:.0}", o.supply_pressure));
    v.push(format!("{:.6}", o.pump_flow));
    v.extend(o.tau_actuator.iter().map(|x| format!("{x:.1}")));
    v.push(format!("{:.4}", o.tip[0]));
    v.push(format!("{:.4}", o.tip[1]));
    v.extend(
        rig.ecus
            .iter()
            .map(|e| (e.in_safe_state() as u8).to_string()),
    );
    v.join(",")
}

fn drive<T: CanTransport>(
    mut rig: Rig<T>,
    duration: Duration,
    mut log: Option<&mut std::io::BufWriter<std::fs::File>>,
    a: &SimArgs,
    soil: &str,
    setpoint_rate_hz: f64,
) -> Result<(), String> {
    use std::io::Write;
    let mut io_error = None;
    if let Some(w) = log.as_mut() {
        if let Err(e) = writeln!(w, "{HEADER}") {
            io_error = Some(e.to_string());
        }
    }
    let mut ticks: u64 = 0;
    let mut until_log: u32 = 0;
    let q0 = rig.plant.state().q;
    rig.run_paced(duration, |r| {
        ticks += 1;
        until_log = until_log.checked_sub(1).unwrap_or(9);
        if until_log == 0 && io_error.is_none() {
            if let Some(w) = log.as_mut() {
                if let Err(e) = writeln!(w, "{}", csv_line(r)) {
                    io_error = Some(e.to_string());
                }
            }
        }
        true
    })
    .map_err(|e| e.to_string())?;
    if let Some(w) = log.as_mut() {
        if let Err(e) = w.flush() {
            io_error.get_or_insert(e.to_string());
        }
    }
    if let Some(e) = io_error {
        return Err(format!("--log: {e}"));
    }
    let st = rig.plant.state();
    let stats = rig.plant.stats();
    let out = json!({
        "can": a.can,
        "soil": soil,
        "scenario": a.scenario,
        "setpoint_rate_hz": setpoint_rate_hz,
        "simulated_time_s": st.time,
        "ticks": ticks,
        "late_ticks": rig.overruns,
        "q_start": q0,
        "q_end": st.q,
        "drift_rad": (0..4).map(|j| st.q[j] - q0[j]).collect::<Vec<_>>(),
        "ecus_in_safe_state": rig.ecus.iter().map(|e| e.in_safe_state()).collect::<Vec<_>>(),
        "estop_latched": rig.ecus.iter().map(|e| e.estop_latched()).collect::<Vec<_>>(),
        "setpoints_received": rig.ecus.iter().map(|e| e.stats().setpoints).collect::<Vec<_>>(),
        "rejected_frames": rig.ecus.iter().map(|e| e.rejected_frames()).collect::<Vec<_>>(),
        "relief_steps": stats.relief_steps,
        "max_pressure_pa": stats.max_pressure,
        "volumes_dug_m3": rig.cycles.iter().map(|c| c.volume).collect::<Vec<_>>(),
        "log": a.log.as_ref().map(|p| p.display().to_string()),
    });
    super::print_json(&out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        sim: SimArgs,
    }

    fn sim(args: &[&str]) -> Result<(), String> {
        let config = Config::load_default().expect("config/");
        let cli = Cli::try_parse_from(std::iter::once("sim").chain(args.iter().copied()))
            .expect("the arguments parse");
        run(&config, cli.sim)
    }

    #[test]
    fn a_duration_too_long_for_a_duration_is_an_error_not_a_panic() {
        for d in ["1e300", "1e20"] {
            let e = sim(&["--can", "inproc", &format!("--duration={d}")]).unwrap_err();
            assert!(e.starts_with("--duration: "), "{e}");
        }
        for d in ["nan", "inf", "-1", "0"] {
            let e = sim(&["--can", "inproc", &format!("--duration={d}")]).unwrap_err();
            assert!(e.contains("not a positive number"), "{d}: {e}");
        }
    }

    #[test]
    fn a_setpoint_rate_outside_the_runtimes_range_is_an_error() {
        for r in ["nan", "inf", "5", "1001", "-100"] {
            let e = sim(&[
                "--can",
                "inproc",
                "--duration=0.05",
                &format!("--setpoint-rate-hz={r}"),
            ])
            .unwrap_err();
            let shown = r.parse::<f64>().expect("a number");
            assert_eq!(e, format!("--setpoint-rate-hz {shown}: allowed [10, 1000]"));
        }
        sim(&[
            "--can",
            "inproc",
            "--duration=0.05",
            "--setpoint-rate-hz=25",
        ])
        .expect("25 Hz runs");
    }
}
