//! The plant and its four ECUs, wired together and driven in time.
//!
//! [`Rig::tick`] is one control period (1 ms): each ECU reads its sensors
//! (from the plant state) and the frames that arrived, sets its spool
//! command and sends what is due; then the plant integrates the period in
//! sub-steps. A `CycleMarker` `End` received by the boom ECU ends the
//! plant's work cycle (terrain lowered, volume dug recorded); the markers
//! the other three ECUs receive are dropped each tick.
//!
//! - **Lock-step** ([`LockStep`]): an in-process bus on a simulated clock;
//!   `step()` ticks the rig and then advances the bus clock by the period, so
//!   plant time and bus time move together, deterministically. Tests use it.
//! - **Paced** ([`Rig::run_paced`]): ticks against the wall clock, for a
//!   real CAN interface (one transport per ECU) or an in-process bus on the
//!   wall clock (`excavator sim`).

use std::time::{Duration, Instant};

use can_io::transport::inproc::{BusConfig, BusNode, InProcessBus};
use can_io::{CanTransport, CycleEvent};
use planner_core::params::NJ;

use crate::dig::DigResult;
use crate::ecu::{EcuConfig, Measurement, ValveEcu};
use crate::plant::{Plant, PlantError};
use crate::stream::AXES;

/// Control period of the ECUs, s.
pub const CONTROL_PERIOD: f64 = 1e-3;
/// Control period, µs.
pub const CONTROL_PERIOD_US: u64 = 1000;

/// The plant and four ECUs.
#[derive(Debug)]
pub struct Rig<T: CanTransport> {
    /// The plant.
    pub plant: Plant,
    /// ECUs, joint order (swing, boom, stick, bucket).
    pub ecus: [ValveEcu<T>; NJ],
    /// Volumes dug by the cycles ended so far.
    pub cycles: Vec<DigResult>,
    /// Paced mode: ticks that started late by more than one period.
    pub overruns: u64,
}

/// Each axis' position range (stroke or swing angle) over the joint range, sorted.
pub fn position_ranges(plant: &Plant) -> [(f64, f64); NJ] {
    core::array::from_fn(|j| {
        let (lo, hi) = plant.ranges()[j];
        let a = plant.actuators()[j].displacement(lo).s;
        let b = plant.actuators()[j].displacement(hi).s;
        (a.min(b), a.max(b))
    })
}

impl<T: CanTransport> Rig<T> {
    /// Wires `plant` to four ECUs with the default [`EcuConfig`], on `transports` (joint order).
    pub fn new(plant: Plant, transports: [T; NJ]) -> Self {
        Self::with_setpoint_period(plant, transports, crate::ecu::DBC_SETPOINT_PERIOD_US)
    }

    /// As [`Rig::new`], the ECUs commissioned for a setpoint stream of
    /// `period_us` µs ([`EcuConfig::with_setpoint_period`]).
    pub fn with_setpoint_period(plant: Plant, transports: [T; NJ], period_us: u64) -> Self {
        let ranges = position_ranges(&plant);
        let acts = *plant.actuators();
        let mut it = transports.into_iter();
        let ecus = core::array::from_fn(|j| {
            // from_fn calls in order 0..NJ, and `it` has exactly NJ items
            let t = it.next().unwrap_or_else(|| unreachable!());
            let cfg = EcuConfig::new(AXES[j]).with_setpoint_period(period_us);
            ValveEcu::new(cfg, acts[j], ranges[j], t)
        });
        Self {
            plant,
            ecus,
            cycles: Vec::new(),
            overruns: 0,
        }
    }

    /// What each ECU's sensors read now.
    pub fn measurements(&self) -> [Measurement; NJ] {
        let st = self.plant.state();
        let out = self.plant.outputs();
        let relief = self.plant.relief_pressure();
        core::array::from_fn(|j| {
            let a = &self.plant.actuators()[j];
            let d = a.displacement(st.q[j]);
            let ax = st.axes[j];
            Measurement {
                position: d.s,
                velocity: d.ds_dq * st.qd[j],
                p_a: ax.p_a,
                p_b: ax.p_b,
                p_supply: if out.supply_pressure > 0.0 {
                    out.supply_pressure
                } else {
                    relief
                },
                p_tank: self.plant_tank(),
                spool: ax.spool,
                over_pressure: ax.p_a >= relief * 0.999 || ax.p_b >= relief * 0.999,
            }
        })
    }

    fn plant_tank(&self) -> f64 {
        self.plant.tank_pressure()
    }

    /// One control period: ECUs, then the plant.
    pub fn tick(&mut self) -> Result<(), PlantError> {
        let m = self.measurements();
        let mut cmd = [0.0; NJ];
        for j in 0..NJ {
            cmd[j] = self.ecus[j].tick(&m[j], CONTROL_PERIOD);
        }
        self.plant.set_spool_commands(cmd);
        self.plant.advance(CONTROL_PERIOD)?;
        // Every ECU receives the broadcast markers; the boom's end the work
        // cycle, and the others' are dropped here too, or they would pile
        // up for as long as the rig runs.
        let mut ends = 0;
        for (j, ecu) in self.ecus.iter_mut().enumerate() {
            let markers = ecu.take_cycle_events();
            if j == 1 {
                ends = markers
                    .iter()
                    .filter(|c| c.event == CycleEvent::End)
                    .count();
            }
        }
        for _ in 0..ends {
            let r = self.plant.end_cycle()?;
            self.cycles.push(r);
        }
        Ok(())
    }

    /// Runs paced to the wall clock for `duration`, calling `each` after every
    /// tick (return `false` to stop early). Late ticks are counted, not skipped.
    pub fn run_paced(
        &mut self,
        duration: Duration,
        mut each: impl FnMut(&Rig<T>) -> bool,
    ) -> Result<(), PlantError> {
        let start = Instant::now();
        let period = Duration::from_micros(CONTROL_PERIOD_US);
        let mut k: u32 = 0;
        while start.elapsed() < duration {
            self.tick()?;
            if !each(self) {
                break;
            }
            k = k.saturating_add(1);
            let due = start + period * k;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            } else if now - due > period {
                self.overruns += 1;
            }
        }
        Ok(())
    }
}

/// The rig on an in-process bus with a simulated clock, plus a spare node
/// for the test's "runtime".
#[derive(Debug)]
pub struct LockStep {
    /// The bus (its clock is the simulation's).
    pub bus: InProcessBus,
    /// Plant and ECUs.
    pub rig: Rig<BusNode>,
}

impl LockStep {
    /// Connects four ECU nodes to a new simulated bus.
    pub fn new(plant: Plant) -> Self {
        Self::with_setpoint_period(plant, crate::ecu::DBC_SETPOINT_PERIOD_US)
    }

    /// As [`LockStep::new`], the ECUs commissioned for a setpoint stream
    /// of `period_us` µs ([`Rig::with_setpoint_period`]).
    pub fn with_setpoint_period(plant: Plant, period_us: u64) -> Self {
        let bus = InProcessBus::new(BusConfig::simulated());
        let nodes = AXES.map(|a| bus.connect(&format!("ecu-{a:?}").to_lowercase()));
        Self {
            rig: Rig::with_setpoint_period(plant, nodes, period_us),
            bus,
        }
    }

    /// A further node on the same bus (the runtime stand-in, a fuzzer, ...).
    pub fn connect(&self, name: &str) -> BusNode {
        self.bus.connect(name)
    }

    /// One control period: rig tick, then the bus clock moves by the period.
    pub fn step(&mut self) -> Result<(), PlantError> {
        self.rig.tick()?;
        self.bus.advance(CONTROL_PERIOD_US);
        Ok(())
    }

    /// `n` control periods.
    pub fn run(&mut self, n: u64) -> Result<(), PlantError> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }
}
