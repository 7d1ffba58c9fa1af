//! # hil-sim
//!
//! The hydraulic excavator in software, for validating plans before a real
//! machine runs them: four valve-controller ECUs on the CAN bus, the
//! hydraulic valves, cylinders, swing motor and pump, the linkage, the arm's
//! forward dynamics and the soil (with its own soil parameters, which may
//! differ from the planner's).
//!
//! ## Where to start
//!
//! 1. [`plant`]: the state, one integration step, the outputs. It uses
//!    [`valve`] (orifice flows), [`pump`] (flow limit and supply pressure),
//!    [`actuator`] (cylinder / motor through `planner_core::linkage`) and
//!    [`dig`] (terrain lowered by the bucket's path).
//! 2. [`ecu`]: one valve controller: CAN receive path, position loop, safe
//!    state, feedback and heartbeats.
//! 3. [`rig`]: the plant and the four ECUs on a bus, stepped in lock-step
//!    on simulated time (tests) or paced to the wall clock (`excavator sim`);
//!    [`stream`] sends joint-space setpoints to the ECUs like the runtime does.
//! 4. [`tracking`]: stream a trajectory and measure how well the plant
//!    follows it (the Exp IV test and `excavator sim`), [`plot`] the SVG.
//!
//! ## Stability of the fixed step
//!
//! The stiff parts are the chamber pressures. Two modes matter:
//!
//! - **Orifice-chamber** (first order): `dp/dt = (beta/V) dQ/dp (p - p*)`
//!   with `dQ/dp <= 0`; at the dead volume and the regularised orifice's
//!   largest slope the rate is ~1e4 1/s, far above `1/dt`. It is integrated
//!   linearly implicitly (`(1 - dt (beta/V) dQ/dp)` in the denominator),
//!   which is unconditionally stable for it.
//! - **Hydraulic spring - arm inertia** (oscillatory):
//!   `omega_h = sqrt(beta (A_A^2/V_A + A_B^2/V_B) / m_eff)`. The pressures are
//!   updated with the old piston speed and the arm with the new pressures
//!   (symplectic Euler), which is stable for `omega_h dt < 2`. The highest
//!   `omega_h` over the joint ranges is 189 rad/s (bucket, small chamber
//!   volume, large moment arm); with `dt` = 0.25 ms, `omega_h dt` <= 0.05
//!   (40x margin, and > 100 steps per period for accuracy);
//!   `tests/plant.rs::natural_frequency_times_step_is_small` checks the
//!   bound over each joint range.
//!
//! Friction (the regularised Coulomb slope `Fc / v_s`), the soil's
//! velocity regularisation, Coriolis terms and the end-stop damping are
//! dissipative and enter the velocity update implicitly
//! (`M + dt (dID/dqd + D)`), so they do not limit the step either.
#![warn(missing_docs)]

pub mod actuator;
pub mod dig;
pub mod ecu;
pub mod plant;
pub mod plot;
pub mod pump;
pub mod rig;
pub mod settings;
pub mod stream;
pub mod tracking;
pub mod valve;

pub use plant::{AxisState, Plant, PlantError, PlantState, PlantStats, StepOutputs};
pub use rig::{LockStep, Rig};
pub use settings::PlantSettings;
