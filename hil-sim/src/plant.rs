//! The plant: four hydraulic axes, the arm's forward dynamics and the soil.
//!
//! State: joint angles `q`, rates `qd`, and per axis the spool position and
//! the two chamber pressures. Input: the four spool commands (what the valve
//! controllers' coil currents ask for). One [`Plant::step`] advances by the
//! fixed sub-step `dt` of [`PlantSettings`]:
//!
//! 1. spools: exact first-order lag towards the command, `x` in [-1, 1];
//! 2. supply pressure from the pump's flow limit ([`crate::pump`]), applied
//!    to the flows step 3 passes (`Q + dQ/dp dp`, not the start-of-step `Q`);
//! 3. chamber pressures, linearly implicit in the orifice flows (and the
//!    swing motor's leakage, [`crate::actuator`]):
//!    `p+ = p + dt (beta / V) (Q - A sdot) / (1 - dt (beta / V) dQ/dp)`
//!    ([`crate::pump::Chamber::dp`]),
//!    then the port reliefs (ideal: the pressure is capped at the relief
//!    setting, the excess oil counted as relief flow) and the cavitation floor;
//! 4. arm: `(M + dt (dID/dqd + D)) dqd = dt (tau_hyd + tau_fric + tau_stop - ID(q, qd, 0, R_soil))`,
//!    i.e. `M qdd = tau - b + J^T R` with the velocity-dependent terms
//!    (Coriolis, soil, friction, the motor's torque loss, end-stop damping)
//!    taken implicitly; then `q += dt qd+`.
//!
//! The pressures use the old `sdot` and the arm the new pressures
//! (semi-implicit / symplectic Euler for the hydraulic spring), see the
//! crate doc for why this is stable at the chosen `dt`.
//!
//! ## Energy bookkeeping
//!
//! [`PlantStats`] follows the pump's energy to where it goes, with the
//! flows and forces the step actually applies, so that over any run
//!
//! ```text
//! pump in = actuator work on the arm + d(oil stored)
//!         + throttling + relief + make-up + motor leakage + motor torque loss + friction
//! actuator work on the arm + end-stop work + load work = d(kinetic energy)
//! ```
//!
//! (load work = that of gravity, soil and the Coriolis terms, i.e. `-d(potential)`
//! plus the soil's work). Each step is linearly implicit, so a flow that
//! enters the chamber equation as `Q + dQ/dp dp` is billed at that value,
//! and each chamber's energy change is `p_mid (V / beta) dp` with
//! `p_mid = p + dp / 2`: throttling across an edge is
//! `(p_port - p_mid) Q`. Two small terms stay out of the books: the linear
//! chamber model `dp/dt = beta/V (Q - dV/dt)` has no exact energy function
//! (`V p^2 / (2 beta)` changes by `p^2 dV / (2 beta)` more than the flows and
//! the piston's work give, at most `p / (2 beta)` = 1.4 % of the displacement
//! work at 343 bar), and the symplectic split (pressures with the old
//! `sdot`, the arm with the new pressures) shifts `O(omega_h dt)` of the
//! oscillating energy between steps without accumulating it.

use nalgebra::Matrix4;
use planner_core::dynamics::rnea;
use planner_core::dynamics::ExternalWrench;
use planner_core::kinematics::forward_kinematics_unchecked;
use planner_core::model::{Data, Model};
use planner_core::params::{MachineParams, SoilParams, SoilSmoothing, NJ};
use planner_core::soil::{bucket_soil, DefaultBucketElements, SoilModel};
use planner_core::soil_dynamics::{rnea_derivatives_with_soil, SoilContext};
use planner_core::terrain::DefaultTerrain;

use crate::actuator::Actuator;
use crate::dig::{DigResult, DigTracker};
use crate::pump::{supply, Chamber, Demand};
use crate::settings::PlantSettings;

/// Margin the plant's dynamics model allows beyond each joint range (the end
/// stops' spring lets the arm penetrate a little), rad.
pub const MODEL_RANGE_MARGIN: f64 = 0.25;

/// Why the plant could not be built or stepped.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantError {
    /// The machine model rejected the parameters.
    Model(String),
    /// The soil model or the bucket discretisation rejected the parameters.
    Soil(String),
    /// The terrain profile is invalid.
    Terrain(String),
    /// The arm dynamics failed at the current state (the state is unchanged).
    Dynamics(String),
    /// A step would have produced a non-finite state (the state is unchanged).
    NonFinite,
    /// A non-finite initial state.
    InvalidState,
}

impl core::fmt::Display for PlantError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PlantError::Model(e) => write!(f, "machine model: {e}"),
            PlantError::Soil(e) => write!(f, "soil model: {e}"),
            PlantError::Terrain(e) => write!(f, "terrain: {e}"),
            PlantError::Dynamics(e) => write!(f, "arm dynamics: {e}"),
            PlantError::NonFinite => write!(f, "step would produce a non-finite state"),
            PlantError::InvalidState => write!(f, "non-finite initial state"),
        }
    }
}

impl std::error::Error for PlantError {}

/// Hydraulic state of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisState {
    /// Spool position, [-1, 1].
    pub spool: f64,
    /// Chamber A (head side / motor port A) pressure, Pa gauge.
    pub p_a: f64,
    /// Chamber B (rod side / motor port B) pressure, Pa gauge.
    pub p_b: f64,
}

/// The plant's full state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// Simulated time, s.
    pub time: f64,
    /// Joint angles, rad.
    pub q: [f64; NJ],
    /// Joint rates, rad/s.
    pub qd: [f64; NJ],
    /// Per axis (swing, boom, stick, bucket).
    pub axes: [AxisState; NJ],
}

impl PlantState {
    /// Every number finite?
    pub fn is_finite(&self) -> bool {
        self.time.is_finite()
            && self.q.iter().chain(self.qd.iter()).all(|x| x.is_finite())
            && self
                .axes
                .iter()
                .all(|a| a.spool.is_finite() && a.p_a.is_finite() && a.p_b.is_finite())
    }
}

/// Quantities of the last step, for feedback, logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutputs {
    /// Supply pressure, Pa.
    pub supply_pressure: f64,
    /// True when the pump's flow limit set the supply pressure.
    pub pump_limited: bool,
    /// Flow delivered by the pump, m^3/s: what the supply edges passed in
    /// the step. The linearly implicit pressure update passes `Q + dQ/dp dp`
    /// (the flow the energy books bill), and the pump's flow limit applies
    /// to it ([`crate::pump`]).
    pub pump_flow: f64,
    /// The supply edges' `Q` at the step's supply pressure and its start's
    /// chamber pressures, m^3/s. It can exceed the pump's limit (by up to
    /// 8 % under random spools) where inlet chamber pressures fall in the step.
    pub pump_flow_at_start: f64,
    /// Actuator (hydraulic force minus friction) torque at each joint, N m.
    pub tau_actuator: [f64; NJ],
    /// Generalised piston force `p_A A_A - p_B A_B` of each axis, N (N m).
    pub piston_force: [f64; NJ],
    /// Piston speed `sdot` of each axis, m/s (rad/s).
    pub piston_speed: [f64; NJ],
    /// Soil wrench on the bucket in the base frame, N (force part).
    pub soil_force: [f64; 3],
    /// Net hydraulic power taken from the circuit, `ps Q_P - pt Q_T`, W,
    /// with the edge flows the step's implicit pressure update passed
    /// (`Q + dQ/dp dp`; the pump's part is `pump_flow`).
    pub hydraulic_power: f64,
    /// Power the pressures deliver to the pistons, `sum F_p sdot` (mid-step
    /// pressures, the step's `sdot`), W.
    pub mechanical_power: f64,
    /// Bucket tip `(r, z)` in the excavation plane, m.
    pub tip: [f64; 2],
}

/// Counters over the plant's life. The energies (J) follow the module doc's
/// balance; every loss is `>= 0` up to the integration error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantStats {
    /// Sub-steps taken.
    pub steps: u64,
    /// Energy taken from the circuit, `∫ (ps Q_P - pt Q_T) dt`, J (the
    /// pump's delivery less what the tank line takes back at tank pressure).
    pub hydraulic_energy: f64,
    /// Work of the pressures on the pistons (the motor's displacement),
    /// `∫ sum F_p sdot dt`, J.
    pub mechanical_energy: f64,
    /// Work the actuators do on the arm, `∫ sum tau_act qd dt` (after the
    /// motor's torque loss and the friction), J.
    pub actuator_energy: f64,
    /// Throttled across the valves' metering edges, `∫ sum (p_up - p_down) Q dt`, J.
    pub throttling_energy: f64,
    /// Taken out of the chambers by the port reliefs (the oil's pressure
    /// energy above the relief setting, dumped to the tank), J.
    pub relief_energy: f64,
    /// Removed from the oil by the cavitation floor (the make-up valves fill
    /// a chamber that would fall below it; negative if the floor adds energy), J.
    pub makeup_energy: f64,
    /// Lost in the swing motor's internal leakage, `∫ Q_L (p_A - p_B) dt`, J.
    pub motor_leakage_energy: f64,
    /// Lost in the swing motor's torque loss, `∫ L_t sdot dt`, J.
    pub motor_torque_loss_energy: f64,
    /// Dissipated by the actuators' viscous and Coulomb friction, `-∫ sum F_fric sdot dt`, J.
    pub friction_energy: f64,
    /// Work the end stops do on the arm, `∫ sum tau_stop qd dt` (<= 0 apart
    /// from the energy the stop springs hold), J.
    pub end_stop_energy: f64,
    /// Work gravity, the soil and the Coriolis terms do on the arm,
    /// `-∫ ID(q, qd, 0, R_soil) qd dt`, J: minus the potential energy gained,
    /// plus the soil's (negative) work.
    pub load_energy: f64,
    /// Sub-steps in which a port relief opened (a chamber reached the relief setting).
    pub relief_steps: u64,
    /// Oil through the port reliefs, m^3.
    pub relief_volume: f64,
    /// Sub-steps with the pump at its flow limit.
    pub pump_limited_steps: u64,
    /// Sub-steps in which a chamber hit the cavitation floor.
    pub cavitation_steps: u64,
    /// Highest chamber pressure seen, Pa.
    pub max_pressure: f64,
    /// Spool commands rejected as non-finite.
    pub rejected_commands: u64,
}

/// The hydraulic excavator in software (see the module doc).
#[derive(Debug, Clone)]
pub struct Plant {
    model: Model,
    data: Data,
    soil: SoilModel,
    elements: DefaultBucketElements,
    terrain: DefaultTerrain,
    actuators: [Actuator; NJ],
    ranges: [(f64, f64); NJ],
    torque_max: [f64; NJ],
    beta: f64,
    p_relief: f64,
    p_tank: f64,
    q_pump: f64,
    settings: PlantSettings,
    state: PlantState,
    command: [f64; NJ],
    last: StepOutputs,
    stats: PlantStats,
    dig: DigTracker,
    bucket_width: f64,
}

impl Plant {
    /// A plant for `machine` digging `soil` in `terrain` (`[r, z]` points),
    /// at rest at `q0` with the spools centred and the chamber pressures
    /// that hold the arm against gravity ([`Plant::hold_pressures`]).
    pub fn new(
        machine: &MachineParams,
        soil: SoilParams,
        terrain: &[[f64; 2]],
        q0: [f64; NJ],
        settings: PlantSettings,
    ) -> Result<Self, PlantError> {
        let mut wide = *machine;
        for l in [
            &mut wide.swing.limits,
            &mut wide.boom.limits,
            &mut wide.stick.limits,
            &mut wide.bucket.limits,
        ] {
            l.q_min -= MODEL_RANGE_MARGIN;
            l.q_max += MODEL_RANGE_MARGIN;
        }
        let model = Model::new(&wide).map_err(|e| PlantError::Model(format!("{e:?}")))?;
        let data = Data::new(&model);
        let smoothing = SoilSmoothing::default();
        let (soil_model, elements) =
            bucket_soil(machine, soil, smoothing).map_err(|e| PlantError::Soil(e.to_string()))?;
        let terrain =
            DefaultTerrain::new(terrain).map_err(|e| PlantError::Terrain(e.to_string()))?;
        let h = &machine.hydraulics;
        let actuators = [
            Actuator::swing(&h.swing, h, &settings),
            Actuator::cylinder(&h.boom, h, &settings),
            Actuator::cylinder(&h.stick, h, &settings),
            Actuator::cylinder(&h.bucket, h, &settings),
        ];
        let lim = machine.limits();
        let ranges = core::array::from_fn(|j| (lim[j].q_min, lim[j].q_max));
        let mut plant = Self {
            model,
            data,
            soil: soil_model,
            elements,
            terrain,
            actuators,
            ranges,
            torque_max: core::array::from_fn(|j| lim[j].torque_max),
            beta: h.bulk_modulus,
            p_relief: h.supply_pressure,
            p_tank: h.tank_pressure,
            q_pump: h.pump_flow_max,
            settings,
            state: PlantState {
                time: 0.0,
                q: q0,
                qd: [0.0; NJ],
                axes: [AxisState {
                    spool: 0.0,
                    p_a: h.tank_pressure,
                    p_b: h.tank_pressure,
                }; NJ],
            },
            command: [0.0; NJ],
            last: StepOutputs::default(),
            stats: PlantStats::default(),
            dig: DigTracker::default(),
            bucket_width: machine.bucket_shape.width,
        };
        if !q0.iter().all(|x| x.is_finite()) {
            return Err(PlantError::InvalidState);
        }
        let axes = plant.hold_pressures(&q0)?;
        plant.state.axes = axes;
        Ok(plant)
    }

    /// Chamber pressures that hold the arm still at `q` against gravity
    /// (no soil): the lower chamber at the pressure that carries the load,
    /// the other at a 2 MPa back pressure. Spools centred.
    pub fn hold_pressures(&mut self, q: &[f64; NJ]) -> Result<[AxisState; NJ], PlantError> {
        let qc = self.clamp_to_model(q);
        let g = rnea(
            &self.model,
            &mut self.data,
            &qc,
            &[0.0; NJ],
            &[0.0; NJ],
            &ExternalWrench::None,
        )
        .map_err(|e| PlantError::Dynamics(e.to_string()))?;
        let back = 2.0e6;
        Ok(core::array::from_fn(|j| {
            let a = &self.actuators[j];
            let d = a.displacement(qc[j]);
            // At rest the motor's efficiency takes nothing (its torque loss
            // is proportional to the power), so tau = ds/dq (pA AA - pB AB).
            let k = d.ds_dq;
            // tau = k (pA AA - pB AB) = g  ->  required generalised force
            let f = if k.abs() > 1e-9 { g[j] / k } else { 0.0 };
            let (p_a, p_b) = if f >= 0.0 {
                (((f + back * a.area_b) / a.area_a), back)
            } else {
                (back, ((back * a.area_a - f) / a.area_b))
            };
            let cap = |p: f64| p.clamp(self.settings.cavitation_floor, self.p_relief);
            AxisState {
                spool: 0.0,
                p_a: cap(p_a),
                p_b: cap(p_b),
            }
        }))
    }

    fn clamp_to_model(&self, q: &[f64; NJ]) -> [f64; NJ] {
        core::array::from_fn(|j| {
            let l = &self.model.limits[j];
            q[j].clamp(l.q_min, l.q_max)
        })
    }

    /// Sets the four spool commands ([-1, 1], clamped). A non-finite entry is
    /// rejected (that axis' command becomes 0, the spool centres) and counted.
    pub fn set_spool_commands(&mut self, cmd: [f64; NJ]) {
        for (c, x) in self.command.iter_mut().zip(cmd) {
            if x.is_finite() {
                *c = x.clamp(-1.0, 1.0);
            } else {
                *c = 0.0;
                self.stats.rejected_commands += 1;
            }
        }
    }

    /// Advances by `duration` seconds in whole sub-steps (rounded to the nearest count).
    pub fn advance(&mut self, duration: f64) -> Result<(), PlantError> {
        let n = (duration / self.settings.dt).round();
        let n = if n.is_finite() && n > 0.0 {
            n as u64
        } else {
            0
        };
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// One sub-step of `settings.dt` (see the module doc). On error the state is unchanged.
    pub fn step(&mut self) -> Result<(), PlantError> {
        let dt = self.settings.dt;
        let st = self.state;
        let mut next = st;
        let mut out = StepOutputs::default();
        // 1. spools
        for j in 0..NJ {
            let a = &self.actuators[j];
            let alpha = 1.0 - (-dt / a.spool_time_constant).exp();
            let x = st.axes[j].spool + alpha * (self.command[j] - st.axes[j].spool);
            next.axes[j].spool = x.clamp(-1.0, 1.0);
        }
        // 2. supply, for the flows the step's implicit pressure update will
        // pass (crate::pump module doc): each chamber's update is set up
        // first, with the old `sdot` and the motor's leak at the old pressures.
        let mut ds_dq = [0.0; NJ];
        let mut volumes = [(0.0, 0.0); NJ];
        let mut leaks = [(0.0, 0.0); NJ];
        let demands: [Demand; NJ] = core::array::from_fn(|j| {
            let a = &self.actuators[j];
            let d = a.displacement(st.q[j]);
            ds_dq[j] = d.ds_dq;
            let sdot = d.ds_dq * st.qd[j];
            let ax = st.axes[j];
            // The swing motor's cross-port leak A -> B (0 for a cylinder).
            let (q_leak, g_leak) = a.motor_leakage(ax.p_a, ax.p_b, sdot);
            leaks[j] = (q_leak, g_leak);
            let (va, vb) = a.volumes(d.s);
            volumes[j] = (va, vb);
            Demand {
                valve: a.valve,
                spool: next.axes[j].spool,
                a: Chamber {
                    p: ax.p_a,
                    c: dt * self.beta / va,
                    q_other: -q_leak - a.area_a * sdot,
                    g_other: -g_leak,
                },
                b: Chamber {
                    p: ax.p_b,
                    c: dt * self.beta / vb,
                    q_other: q_leak + a.area_b * sdot,
                    g_other: -g_leak,
                },
            }
        });
        let sup = supply(&demands, self.p_relief, self.p_tank, self.q_pump);
        out.supply_pressure = sup.pressure;
        out.pump_limited = sup.flow_limited;
        // 3. pressures
        let mut relief = false;
        let mut relief_volume = 0.0;
        let mut cavit = false;
        // Powers of this step for the energy books (W; module doc).
        let mut p_throttle = 0.0;
        let mut p_leak = 0.0;
        // Energies the reliefs and the floor take out of the oil this step, J.
        let mut e_relief = 0.0;
        let mut e_makeup = 0.0;
        for j in 0..NJ {
            let a = &self.actuators[j];
            let sdot = ds_dq[j] * st.qd[j];
            let ax = st.axes[j];
            let x = next.axes[j].spool;
            let dm = &demands[j];
            let fl = a.valve.flows(x, sup.pressure, self.p_tank, ax.p_a, ax.p_b);
            let (q_leak, g_leak) = leaks[j];
            let (va, vb) = volumes[j];
            // Pressure change, linearly implicit in the chamber's own pressure
            // (the same expression the pump's split used).
            let dpa = dm.a.dp(fl.into_a(), fl.dqa_dpa);
            let dpb = dm.b.dp(fl.into_b(), fl.dqb_dpb);
            // Books: the flows the implicit update passed, at mid-step pressure.
            // One valve edge at most is open to each chamber: P for the inlet,
            // T for the outlet (x > 0: A inlet; x < 0: B inlet).
            let (port_a, port_b) = if x > 0.0 {
                (sup.pressure, self.p_tank)
            } else {
                (self.p_tank, sup.pressure)
            };
            let valve_a = fl.into_a() + fl.dqa_dpa * dpa;
            let valve_b = fl.into_b() + fl.dqb_dpb * dpb;
            let (pm_a, pm_b) = (ax.p_a + 0.5 * dpa, ax.p_b + 0.5 * dpb);
            out.hydraulic_power += port_a * valve_a + port_b * valve_b;
            p_throttle += (port_a - pm_a) * valve_a + (port_b - pm_b) * valve_b;
            p_leak += pm_a * (q_leak + g_leak * dpa) - pm_b * (q_leak - g_leak * dpb);
            out.mechanical_power += (pm_a * a.area_a - pm_b * a.area_b) * sdot;
            let floor = self.settings.cavitation_floor;
            let mut cap = |p: f64, v: f64| {
                // Energy the cap takes out of the oil, V (p^2 - p_cap^2) / (2 beta).
                let taken = |p_cap: f64| v * (p * p - p_cap * p_cap) / (2.0 * self.beta);
                if p > self.p_relief {
                    relief = true;
                    relief_volume += (p - self.p_relief) * v / self.beta;
                    e_relief += taken(self.p_relief);
                    self.p_relief
                } else if p < floor {
                    cavit = true;
                    e_makeup += taken(floor);
                    floor
                } else {
                    p
                }
            };
            next.axes[j].p_a = cap(ax.p_a + dpa, va);
            next.axes[j].p_b = cap(ax.p_b + dpb, vb);
            out.pump_flow_at_start += fl.from_supply();
            // The inlet chamber's implicit valve flow is its supply edge's.
            out.pump_flow += if x > 0.0 {
                valve_a
            } else if x < 0.0 {
                valve_b
            } else {
                0.0
            };
            out.piston_speed[j] = sdot;
        }
        // 4. arm
        let qc = self.clamp_to_model(&st.q);
        let ctx = SoilContext {
            soil: &self.soil,
            surface: &self.terrain,
            elements: &self.elements,
        };
        let (td, load) =
            rnea_derivatives_with_soil(&self.model, &mut self.data, &ctx, &qc, &st.qd, &[0.0; NJ])
                .map_err(|e| PlantError::Dynamics(e.to_string()))?;
        let mut rhs = [0.0; NJ];
        let mut damping = Matrix4::<f64>::zeros();
        // Per axis: hydraulic force after the motor's loss, the loss, friction
        // (each at the old speed) and their slopes in sdot; end-stop torque and slope.
        let mut forces = [(0.0, 0.0, 0.0, 0.0, 0.0); NJ];
        let mut stops = [(0.0, 0.0); NJ];
        for j in 0..NJ {
            let a = &self.actuators[j];
            let sdot = out.piston_speed[j];
            let f_p = next.axes[j].p_a * a.area_a - next.axes[j].p_b * a.area_b;
            let (f_fric, c_fric) = a.friction(sdot, self.settings.coulomb_velocity);
            // The motor's torque loss opposes the motion like a friction and,
            // as friction, its slope goes into the implicit velocity update.
            let (loss, c_loss) = a.motor_torque_loss(f_p, sdot);
            let (t_stop, c_stop) = a.stop_torque(st.q[j], st.qd[j], self.ranges[j]);
            let t_act = ds_dq[j] * (f_p - loss + f_fric);
            out.piston_force[j] = f_p;
            out.tau_actuator[j] = t_act;
            rhs[j] = dt * (t_act + t_stop - td.tau[j]);
            damping[(j, j)] = ds_dq[j] * ds_dq[j] * (c_fric + c_loss) + c_stop;
            forces[j] = (f_p, loss, c_loss, f_fric, c_fric);
            stops[j] = (t_stop, c_stop);
        }
        let lhs = td.dtau_dqdd + (td.dtau_dqd + damping) * dt;
        let dqd = lhs
            .lu()
            .solve(&nalgebra::Vector4::from(rhs))
            .ok_or(PlantError::NonFinite)?;
        for j in 0..NJ {
            next.qd[j] = st.qd[j] + dqd[j];
            next.q[j] = st.q[j] + dt * next.qd[j];
        }
        next.time = st.time + dt;
        // Books of the arm: each force as the implicit update applied it
        // (linearised at the new speed), times the new speed (q moves by
        // dt qd+ in this step).
        let (mut p_act, mut p_loss, mut p_fric, mut p_stop) = (0.0, 0.0, 0.0, 0.0);
        let id_new = nalgebra::Vector4::from(td.tau) + td.dtau_dqd * dqd;
        let mut p_load = 0.0;
        for j in 0..NJ {
            let (f_p, loss, c_loss, f_fric, c_fric) = forces[j];
            let (t_stop, c_stop) = stops[j];
            let ds = ds_dq[j] * dqd[j];
            let sdot_new = ds_dq[j] * next.qd[j];
            let loss = loss + c_loss * ds;
            let fric = f_fric - c_fric * ds;
            p_act += (f_p - loss + fric) * sdot_new;
            p_loss += loss * sdot_new;
            p_fric -= fric * sdot_new;
            p_stop += (t_stop - c_stop * dqd[j]) * next.qd[j];
            p_load -= id_new[j] * next.qd[j];
        }
        let powers = [
            out.hydraulic_power,
            out.mechanical_power,
            p_throttle,
            p_leak,
            e_relief,
            e_makeup,
            p_act,
            p_loss,
            p_fric,
            p_stop,
            p_load,
        ];
        if !next.is_finite() || !powers.iter().all(|x| x.is_finite()) {
            return Err(PlantError::NonFinite);
        }
        out.soil_force = [load.base.f.x, load.base.f.y, load.base.f.z];
        let tip = self.data.tip.translation;
        out.tip = [tip.x.hypot(tip.y), tip.z];
        self.dig.record(&self.terrain, out.tip[0], out.tip[1]);
        // bookkeeping
        self.stats.steps += 1;
        self.stats.hydraulic_energy += out.hydraulic_power * dt;
        self.stats.mechanical_energy += out.mechanical_power * dt;
        self.stats.actuator_energy += p_act * dt;
        self.stats.throttling_energy += p_throttle * dt;
        self.stats.relief_energy += e_relief;
        self.stats.makeup_energy += e_makeup;
        self.stats.motor_leakage_energy += p_leak * dt;
        self.stats.motor_torque_loss_energy += p_loss * dt;
        self.stats.friction_energy += p_fric * dt;
        self.stats.end_stop_energy += p_stop * dt;
        self.stats.load_energy += p_load * dt;
        self.stats.relief_steps += relief as u64;
        self.stats.relief_volume += relief_volume;
        self.stats.cavitation_steps += cavit as u64;
        self.stats.pump_limited_steps += sup.flow_limited as u64;
        for a in &next.axes {
            self.stats.max_pressure = self.stats.max_pressure.max(a.p_a).max(a.p_b);
        }
        self.state = next;
        self.last = out;
        Ok(())
    }

    /// Ends a work cycle: lowers the terrain to the lowest tip path since the
    /// last call and returns the volume dug.
    pub fn end_cycle(&mut self) -> Result<DigResult, PlantError> {
        self.dig
            .finish(&mut self.terrain, self.bucket_width)
            .map_err(|e| PlantError::Terrain(e.to_string()))
    }

    /// Current state.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// Replaces the state (e.g. a test's initial pressures). Rejects non-finite states.
    pub fn set_state(&mut self, s: PlantState) -> Result<(), PlantError> {
        if !s.is_finite() {
            return Err(PlantError::InvalidState);
        }
        self.state = s;
        Ok(())
    }

    /// The spool commands in force.
    pub fn spool_commands(&self) -> [f64; NJ] {
        self.command
    }

    /// Outputs of the last step.
    pub fn outputs(&self) -> &StepOutputs {
        &self.last
    }

    /// Lifetime counters.
    pub fn stats(&self) -> &PlantStats {
        &self.stats
    }

    /// The actuators (swing, boom, stick, bucket).
    pub fn actuators(&self) -> &[Actuator; NJ] {
        &self.actuators
    }

    /// The joint ranges of the machine (where the end stops are).
    pub fn ranges(&self) -> &[(f64, f64); NJ] {
        &self.ranges
    }

    /// Joint torque limits of the machine, N m.
    pub fn torque_max(&self) -> &[f64; NJ] {
        &self.torque_max
    }

    /// The current terrain.
    pub fn terrain(&self) -> &DefaultTerrain {
        &self.terrain
    }

    /// Relief setting (= supply pressure at standby), Pa.
    pub fn relief_pressure(&self) -> f64 {
        self.p_relief
    }

    /// Tank pressure, Pa.
    pub fn tank_pressure(&self) -> f64 {
        self.p_tank
    }

    /// Pump flow limit, m^3/s.
    pub fn pump_flow_max(&self) -> f64 {
        self.q_pump
    }

    /// Bulk modulus, Pa.
    pub fn bulk_modulus(&self) -> f64 {
        self.beta
    }

    /// The settings.
    pub fn settings(&self) -> &PlantSettings {
        &self.settings
    }

    /// Oil compression energy stored in the chambers, `sum V p^2 / (2 beta)`, J.
    pub fn stored_energy(&self) -> f64 {
        let mut e = 0.0;
        for j in 0..NJ {
            let a = &self.actuators[j];
            let (va, vb) = a.volumes(a.displacement(self.state.q[j]).s);
            let ax = &self.state.axes[j];
            e += (va * ax.p_a * ax.p_a + vb * ax.p_b * ax.p_b) / (2.0 * self.beta);
        }
        e
    }

    /// Mass matrix at the current `q` (kg m^2).
    pub fn mass_matrix(&mut self) -> Matrix4<f64> {
        let qc = self.clamp_to_model(&self.state.q);
        forward_kinematics_unchecked(&self.model, &mut self.data, &qc);
        planner_core::dynamics::crba_pass(&mut self.data)
    }

    /// Hydraulic natural frequency of each axis at the current state,
    /// `sqrt(beta (A_A^2/V_A + A_B^2/V_B) ds/dq^2 / M_jj)`, rad/s (the joint's
    /// own inertia; the others held).
    pub fn natural_frequencies(&mut self) -> [f64; NJ] {
        let m = self.mass_matrix();
        core::array::from_fn(|j| {
            let a = &self.actuators[j];
            let d = a.displacement(self.state.q[j]);
            let m_eff = m[(j, j)] / (d.ds_dq * d.ds_dq).max(1e-12);
            a.natural_frequency(self.beta, d.s, m_eff)
        })
    }
}
