//! One axis' actuator: a (pair of) cylinder(s) through the triangle linkage,
//! or the swing motor through its reduction, with its valve and chambers.
//!
//! Both are written as a "generalised piston": a displacement `s(q)` with
//! `ds/dq`, areas `A_A`, `A_B` per unit of `s`, and the force
//! `F = p_A A_A - p_B A_B` on it, which gives the joint torque
//! `tau = e ds/dq F` (`e` = 1 for a cylinder, the torque efficiency for the
//! motor).
//!
//! | | cylinder | swing motor |
//! |---|---|---|
//! | `s` | `l(q) - l_min` (stroke, m) | `q0` (rad) |
//! | `ds/dq` | `sign m(q)` (planner_core::linkage) | 1 |
//! | `A_A`, `A_B` | head, annulus area x count | `D i` (m^3/rad) both |
//! | `V_A`, `V_B` | `V0 + A_A s`, `V0 + A_B (stroke - s)` | port volume |
//!
//! Chamber pressures follow `dp/dt = beta / V (Q - A sdot)`.

use planner_core::linkage::Cylinder;
use planner_core::params::{CylinderParams, HydraulicParams, SwingMotorParams};

use crate::settings::PlantSettings;
use crate::valve::Valve;

/// What drives the axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Cylinder(s) through the triangle linkage.
    Cylinder(Cylinder),
    /// Hydraulic motor and gear: `D i` (m^3 per swing rad) and torque efficiency.
    Motor {
        /// Torque efficiency applied to `dp D i`.
        efficiency: f64,
    },
}

/// Fixed data of one axis' actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// Cylinder or motor.
    pub drive: Drive,
    /// The spool valve.
    pub valve: Valve,
    /// Area on the A side per unit `s` (m^2, or m^3/rad for the motor).
    pub area_a: f64,
    /// Area on the B side.
    pub area_b: f64,
    /// Stroke, m (unused for the motor).
    pub stroke: f64,
    /// Chamber dead volume (cylinder) or port volume (motor), m^3.
    pub dead_volume: f64,
    /// Spool first-order lag, s.
    pub spool_time_constant: f64,
    /// Viscous friction on `s`, N s/m (N m s/rad).
    pub friction_viscous: f64,
    /// Coulomb friction on `s`, N (N m).
    pub friction_coulomb: f64,
    /// End-stop stiffness on `s`.
    pub stop_stiffness: f64,
    /// End-stop damping on `s`.
    pub stop_damping: f64,
}

/// Position of the generalised piston at `q`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Displacement {
    /// `s`, m (rad).
    pub s: f64,
    /// `ds/dq`.
    pub ds_dq: f64,
}

impl Actuator {
    /// A cylinder axis from its parameters.
    pub fn cylinder(c: &CylinderParams, h: &HydraulicParams, st: &PlantSettings) -> Self {
        let cyl = Cylinder::new(*c);
        Self {
            drive: Drive::Cylinder(cyl),
            valve: Valve::new(
                h.discharge_coefficient,
                c.valve_area_max,
                h.oil_density,
                st.orifice_transition,
            ),
            area_a: cyl.head_area,
            area_b: cyl.annulus_area,
            stroke: c.length_max - c.length_min,
            dead_volume: st.dead_volume,
            spool_time_constant: c.spool_time_constant,
            friction_viscous: c.friction_viscous * c.count as f64,
            friction_coulomb: c.friction_coulomb * c.count as f64,
            stop_stiffness: st.end_stop_stiffness * c.count as f64,
            stop_damping: st.end_stop_damping * c.count as f64,
        }
    }

    /// The swing motor. The valve is sized like the boom's (the swing
    /// section of the main valve).
    pub fn swing(m: &SwingMotorParams, h: &HydraulicParams, st: &PlantSettings) -> Self {
        let di = m.displacement * m.gear_ratio;
        Self {
            drive: Drive::Motor {
                efficiency: m.efficiency,
            },
            valve: Valve::new(
                h.discharge_coefficient,
                h.boom.valve_area_max,
                h.oil_density,
                st.orifice_transition,
            ),
            area_a: di,
            area_b: di,
            stroke: 0.0,
            dead_volume: st.motor_port_volume,
            spool_time_constant: h.boom.spool_time_constant,
            friction_viscous: st.swing_friction_viscous,
            friction_coulomb: st.swing_friction_coulomb,
            stop_stiffness: st.swing_stop_stiffness,
            stop_damping: st.swing_stop_damping,
        }
    }

    /// `s(q)` and `ds/dq`.
    pub fn displacement(&self, q: f64) -> Displacement {
        match &self.drive {
            Drive::Cylinder(c) => {
                let g = c.at(q);
                Displacement {
                    s: g.length - c.params.length_min,
                    ds_dq: c.params.sign * g.moment_arm,
                }
            }
            Drive::Motor { .. } => Displacement { s: q, ds_dq: 1.0 },
        }
    }

    /// Torque per unit of generalised force (1, or the motor's efficiency).
    pub fn torque_factor(&self) -> f64 {
        match self.drive {
            Drive::Cylinder(_) => 1.0,
            Drive::Motor { efficiency } => efficiency,
        }
    }

    /// Chamber volumes `(V_A, V_B)` at displacement `s`, m^3 (never below the dead volume).
    pub fn volumes(&self, s: f64) -> (f64, f64) {
        match self.drive {
            Drive::Cylinder(_) => {
                let s = s.clamp(0.0, self.stroke);
                (
                    self.dead_volume + self.area_a * s,
                    self.dead_volume + self.area_b * (self.stroke - s),
                )
            }
            Drive::Motor { .. } => (self.dead_volume, self.dead_volume),
        }
    }

    /// Friction force on `s` at `sdot` (viscous + regularised Coulomb
    /// `Fc tanh(sdot / v_s)`, opposing the motion) and its derivative with
    /// respect to `sdot` (>= 0: the damping the integrator treats implicitly).
    pub fn friction(&self, sdot: f64, v_s: f64) -> (f64, f64) {
        let th = (sdot / v_s).tanh();
        let f = -self.friction_viscous * sdot - self.friction_coulomb * th;
        let c = self.friction_viscous + self.friction_coulomb * (1.0 - th * th) / v_s;
        (f, c)
    }

    /// End-stop torque at joint angle `q`, rate `qd` (N m) and its damping
    /// `-d tau / d qd` (>= 0). The stops sit at the joint range, where the
    /// cylinder strokes end (`machine.toml`: the strokes cover the range with
    /// 1-2 cm to spare; the bucket's equivalent triangle cannot even reach its
    /// retracted length), as a stiff spring-damper acting through the moment
    /// arm at the limit: `K = k_stop m^2`, `C = c_stop m^2`.
    pub fn stop_torque(&self, q: f64, qd: f64, q_range: (f64, f64)) -> (f64, f64) {
        let (lim, pen) = if q < q_range.0 {
            (q_range.0, q - q_range.0)
        } else if q > q_range.1 {
            (q_range.1, q - q_range.1)
        } else {
            return (0.0, 0.0);
        };
        let m = self.displacement(lim).ds_dq;
        let m2 = m * m;
        (
            -self.stop_stiffness * m2 * pen - self.stop_damping * m2 * qd,
            self.stop_damping * m2,
        )
    }

    /// Hydraulic natural frequency `sqrt(beta (A_A^2 / V_A + A_B^2 / V_B) / m)`
    /// (rad/s) of the axis at displacement `s` for a mass `m_eff` on `s`.
    pub fn natural_frequency(&self, beta: f64, s: f64, m_eff: f64) -> f64 {
        let (va, vb) = self.volumes(s);
        let k = beta * (self.area_a * self.area_a / va + self.area_b * self.area_b / vb);
        (k / m_eff).sqrt()
    }
}
