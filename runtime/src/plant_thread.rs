//! The simulated machine for `run --can inproc` and `demo`: hil-sim's plant
//! and four valve ECUs on the in-process bus, paced to the wall clock in
//! their own thread, recording the plant every 10 ms (monotonic time, joint
//! angles, actuator torques, tip) for the demo's tracking figures if asked
//! (88 bytes a sample, 32 MB an hour: `run` does not ask), and an optional
//! whole-bus candump recorder thread.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use can_io::candump::format_line;
use can_io::transport::inproc::InProcessBus;
use can_io::CanTransport;
use hil_sim::dig::DigResult;
use hil_sim::{Plant, Rig};
use planner_core::params::NJ;

use crate::stream::deadline::now_ns;

/// One plant sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantSample {
    /// Monotonic time, ns (the streaming thread's clock).
    pub t_ns: u64,
    /// Joint angles, rad.
    pub q: [f64; NJ],
    /// Actuator torques, N m.
    pub tau: [f64; NJ],
    /// Tip (r, z), m.
    pub tip: [f64; 2],
}

/// What the plant thread returns.
#[derive(Debug, Clone)]
pub struct PlantRun {
    /// Samples every 10 ms (empty unless `run_plant` was asked to keep them).
    pub samples: Vec<PlantSample>,
    /// Volumes dug, one per cycle marker `End`.
    pub cycles: Vec<DigResult>,
    /// Ticks that started more than a period late.
    pub late_ticks: u64,
    /// Ticks run.
    pub ticks: u64,
    /// Highest chamber pressure, Pa.
    pub max_pressure: f64,
    /// Sub-steps with a relief open.
    pub relief_steps: u64,
}

/// Runs `plant` and four ECU nodes on `bus` until `stop`, keeping a
/// [`PlantSample`] every 10 ms if `keep_samples`. The ECUs are
/// commissioned for the runtime's setpoint period, `setpoint_period_ns`
/// (`stream.rate_hz`), as a machine's valve controllers are set to the
/// stream they are given: their timeout and acceleration lead follow it.
pub fn run_plant(
    plant: Plant,
    bus: &InProcessBus,
    stop: &AtomicBool,
    keep_samples: bool,
    setpoint_period_ns: u64,
) -> Result<PlantRun, String> {
    let nodes = ["swing", "boom", "stick", "bucket"].map(|n| bus.connect(&format!("ecu-{n}")));
    let mut rig = Rig::with_setpoint_period(plant, nodes, setpoint_period_ns / 1000);
    let mut samples = Vec::with_capacity(if keep_samples { 1 << 16 } else { 0 });
    let mut ticks = 0u64;
    rig.run_paced(Duration::MAX, |r| {
        ticks += 1;
        if keep_samples && ticks.is_multiple_of(10) {
            let o = r.plant.outputs();
            samples.push(PlantSample {
                t_ns: now_ns(),
                q: r.plant.state().q,
                tau: o.tau_actuator,
                tip: o.tip,
            });
        }
        !stop.load(Ordering::Acquire)
    })
    .map_err(|e| format!("plant: {e}"))?;
    let st = rig.plant.stats();
    Ok(PlantRun {
        samples,
        cycles: rig.cycles.clone(),
        late_ticks: rig.overruns,
        ticks,
        max_pressure: st.max_pressure,
        relief_steps: st.relief_steps,
    })
}

/// Records every frame on `bus` (a listening node) in candump format to
/// `out` until `stop`; returns the lines written.
pub fn record_bus(
    bus: &InProcessBus,
    mut out: impl Write,
    stop: &AtomicBool,
) -> Result<u64, String> {
    let mut node = bus.connect("candump");
    let mut lines = 0u64;
    while !stop.load(Ordering::Acquire) {
        match node.recv_timeout(Duration::from_millis(20)) {
            Ok(Some(r)) => {
                writeln!(out, "{}", format_line("inproc", &r))
                    .map_err(|e| format!("--can-log: {e}"))?;
                lines += 1;
            }
            Ok(None) => {}
            Err(e) => return Err(format!("--can-log: bus: {e:?}")),
        }
    }
    // What is still queued.
    while let Ok(Some(r)) = node.try_recv() {
        writeln!(out, "{}", format_line("inproc", &r)).map_err(|e| format!("--can-log: {e}"))?;
        lines += 1;
    }
    out.flush().map_err(|e| format!("--can-log: {e}"))?;
    Ok(lines)
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_io::transport::inproc::BusConfig;
    use excavator_config::Config;
    use hil_sim::PlantSettings;

    fn run_for(keep_samples: bool, ms: u64) -> PlantRun {
        let config = Config::load_default().expect("config/");
        let sc = config
            .scenario("exp1_constraint_satisfaction")
            .expect("scenario");
        let plant = Plant::new(
            &config.machine,
            sc.params.soil,
            &sc.params.terrain,
            sc.params.initial_keypoints[0],
            PlantSettings::default(),
        )
        .expect("plant");
        let bus = InProcessBus::new(BusConfig::default());
        let stop = AtomicBool::new(false);
        std::thread::scope(|s| {
            let h = s.spawn(|| run_plant(plant, &bus, &stop, keep_samples, 10_000_000));
            std::thread::sleep(Duration::from_millis(ms));
            stop.store(true, Ordering::Release);
            h.join().expect("plant thread")
        })
        .expect("plant runs")
    }

    #[test]
    fn the_plant_keeps_samples_only_when_asked() {
        let kept = run_for(true, 200);
        assert!(kept.ticks >= 10, "{} ticks", kept.ticks);
        assert_eq!(kept.samples.len() as u64, kept.ticks / 10);
        let not_kept = run_for(false, 200);
        assert!(not_kept.ticks >= 10, "{} ticks", not_kept.ticks);
        assert!(not_kept.samples.is_empty());
        assert_eq!(not_kept.samples.capacity(), 0);
    }
}
