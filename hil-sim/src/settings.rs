//! Plant constants that `machine.toml` does not give, with their defaults.
//!
//! Everything here is an assumption about a typical 20-t machine's hydraulic
//! circuit; `machine.toml` `[hydraulics.*]` gives the rest.

/// Numerical and circuit constants of the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantSettings {
    /// Integration sub-step, s (see the crate doc's stability argument).
    pub dt: f64,
    /// Dead volume of each cylinder chamber (hose, valve port, piston end), m^3.
    pub dead_volume: f64,
    /// Volume of each swing-motor port (motor + lines), m^3.
    pub motor_port_volume: f64,
    /// Pressure difference below which the orifice's signed square root is
    /// replaced by a laminar (linear) law, Pa.
    pub orifice_transition: f64,
    /// Velocity scale of the regularised Coulomb friction `Fc tanh(v / v_s)`, m/s
    /// (rad/s for the swing motor).
    pub coulomb_velocity: f64,
    /// Lowest chamber pressure (gauge), Pa: the anti-cavitation make-up valves
    /// feed oil from the tank below it.
    pub cavitation_floor: f64,
    /// End-stop contact stiffness at the cylinder rod, N/m.
    pub end_stop_stiffness: f64,
    /// End-stop contact damping, N s/m.
    pub end_stop_damping: f64,
    /// Swing soft end stop beyond the swing joint range (torque per rad, per rad/s).
    pub swing_stop_stiffness: f64,
    /// Swing soft end-stop damping, N m s/rad.
    pub swing_stop_damping: f64,
    /// Swing-motor viscous friction at the swing joint, N m s/rad.
    pub swing_friction_viscous: f64,
    /// Swing-motor Coulomb friction at the swing joint, N m.
    pub swing_friction_coulomb: f64,
    /// Power scale over which the swing motor's efficiency blends from
    /// motoring to pumping (`crate::actuator` module doc), W. Small next to
    /// the swing's tens of kW, large enough that the blend is smooth for
    /// the integrator.
    pub motor_power_scale: f64,
}

impl Default for PlantSettings {
    fn default() -> Self {
        Self {
            dt: 2.5e-4,
            dead_volume: 1.5e-3,
            motor_port_volume: 4.0e-3,
            orifice_transition: 2.0e5,
            coulomb_velocity: 2.0e-3,
            cavitation_floor: 0.0,
            end_stop_stiffness: 5.0e7,
            end_stop_damping: 1.0e6,
            swing_stop_stiffness: 5.0e7,
            swing_stop_damping: 2.0e6,
            swing_friction_viscous: 5.0e3,
            swing_friction_coulomb: 2.0e3,
            motor_power_scale: 100.0,
        }
    }
}
