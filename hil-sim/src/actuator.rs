//! One axis' actuator: a (pair of) cylinder(s) through the triangle linkage,
//! or the swing motor through its reduction, with its valve and chambers.
//!
//! Both are written as a "generalised piston": a displacement `s(q)` with
//! `ds/dq`, areas `A_A`, `A_B` per unit of `s`, and the force
//! `F_p = p_A A_A - p_B A_B` on it, which gives the joint torque
//! `tau = ds/dq (F_p - L_t + F_fric)` (`L_t` = the motor's torque loss, 0 for
//! a cylinder).
//!
//! | | cylinder | swing motor |
//! |---|---|---|
//! | `s` | `l(q) - l_min` (stroke, m) | `q0` (rad) |
//! | `ds/dq` | `sign m(q)` (planner_core::linkage) | 1 |
//! | `A_A`, `A_B` | head, annulus area x count | `D i` (m^3/rad) both |
//! | `V_A`, `V_B` | `V0 + A_A s`, `V0 + A_B (stroke - s)` | port volume |
//!
//! Chamber pressures follow `dp/dt = beta / V (Q - A sdot)` (plus the motor's
//! leakage, below).
//!
//! ## Swing motor efficiency
//!
//! `machine.toml` gives one efficiency `e` for torque and flow: a motoring
//! motor (the oil drives the load, `W = F_p sdot > 0`) gives the torque
//! `e dp D i` and takes the flow `D i w / e`; a pumping one (the load's
//! inertia drives the motor against the pressure, `W < 0`) needs the torque
//! `dp D i / e` and delivers `e D i w`. Whichever way the power flows, the
//! mechanical and hydraulic sides each lose their share and neither creates
//! energy. In the generalised-piston form (`F_p = dp D i`):
//!
//! - **torque loss** `L_t = F_p b(t; 1 - e, 1/e - 1)`: the shaft gets `F_p - L_t`
//!   = `e F_p` motoring, `F_p / e` pumping;
//! - **leakage**, chosen as *internal* (cross-port, A -> B) and proportional
//!   to the speed, `Q_L = D i sdot b(t; 1/e - 1, 1 - e)`: port A takes
//!   `D i sdot + Q_L` and port B gives the same back, i.e. `D i w / e`
//!   motoring and `e D i w` pumping. Cross-port keeps the efficiency in terms
//!   of `dp` (as `machine.toml` states it) and sends the leak from the high
//!   to the low port, never the other way; a case-drain leak would lose
//!   `p_high Q_L` instead of `dp Q_L` and make the two ports' flows differ.
//!   Proportional to the speed, the motor does not creep at standstill (the
//!   swing has a parking brake; a pressure-driven leak would need a
//!   conductance `machine.toml` does not give).
//!
//! `t = tanh(W / W_s)` (`W_s` = [`PlantSettings::motor_power_scale`], 100 W)
//! blends motoring (`t = 1`) and pumping (`t = -1`) smoothly, with
//! `b(t; c_m, c_p) = t (sigma c_m + (1 - sigma) c_p)`, `sigma = (1 + t) / 2`:
//! `b` has the sign of `t`, so both losses, `L_t sdot = W b` and
//! `Q_L dp = W b`, are `>= 0` at every `(dp, w)`, and no switch at zero
//! speed or zero power jolts the integrator. `b` is increasing in `t` for
//! `e > 1/3` (a real motor is above 0.8), so the torque loss acts like a
//! friction whose slope `dL_t/dsdot` the velocity update takes implicitly,
//! and the leak like an orifice whose slope `dQ_L/d dp` the pressure update
//! takes implicitly. The blend band, `|W| < W_s`, is ~0.5 % of the swing's
//! working power (tens of kW); at `dp` = 100 bar it is 2 mrad/s wide, like
//! the Coulomb friction's `v_s`.

use planner_core::linkage::Cylinder;
use planner_core::params::{CylinderParams, HydraulicParams, SwingMotorParams};

use crate::settings::PlantSettings;
use crate::valve::Valve;

/// What drives the axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Cylinder(s) through the triangle linkage.
    Cylinder(Cylinder),
    /// Hydraulic motor and gear: `D i` (m^3 per swing rad, the actuator's
    /// areas) with its efficiency (see the module doc).
    Motor {
        /// Torque and volumetric efficiency `e` (`machine.toml`), (0, 1].
        efficiency: f64,
        /// Power scale `W_s` of the motoring/pumping blend, W.
        power_scale: f64,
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
                power_scale: st.motor_power_scale,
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

    /// Torque per unit of generalised force while motoring (1, or the
    /// motor's efficiency `e`): the factor that turns a wanted joint torque
    /// into the generalised force the ECU should see, `F = tau / (ds/dq k)`.
    /// The plant applies the efficiency with the direction of the power flow
    /// ([`Actuator::motor_torque_loss`]); at standstill it is 1.
    pub fn torque_factor(&self) -> f64 {
        match self.drive {
            Drive::Cylinder(_) => 1.0,
            Drive::Motor { efficiency, .. } => efficiency,
        }
    }

    /// Volumetric efficiency `e` of the drive, (0, 1]: the motor takes
    /// `D i w / e` motoring and delivers `e D i w` pumping (module doc); 1
    /// for a cylinder. A value outside (0, 1] (not from a validated
    /// `machine.toml`) gives 1, so a feed-forward never divides by 0.
    pub fn volumetric_efficiency(&self) -> f64 {
        match self.drive {
            Drive::Cylinder(_) => 1.0,
            Drive::Motor { efficiency, .. } if efficiency > 0.0 && efficiency <= 1.0 => efficiency,
            Drive::Motor { .. } => 1.0,
        }
    }

    /// The motor's torque loss `L_t` on `s` (N m) at generalised force `f_p`
    /// (`dp D i`, N m) and speed `sdot` (rad/s), and its slope
    /// `dL_t/dsdot >= 0` (N m s/rad): the shaft torque is `f_p - L_t`
    /// (`e f_p` motoring, `f_p / e` pumping; see the module doc). `L_t` has
    /// the sign of `sdot`, so it only ever takes power. `(0, 0)` for a cylinder.
    pub fn motor_torque_loss(&self, f_p: f64, sdot: f64) -> (f64, f64) {
        match self.drive {
            Drive::Cylinder(_) => (0.0, 0.0),
            Drive::Motor {
                efficiency,
                power_scale,
            } => {
                let e = efficiency;
                blended_loss(f_p, sdot, power_scale, 1.0 - e, 1.0 / e - 1.0)
            }
        }
    }

    /// The motor's internal leakage from port A to port B, `Q_L` (m^3/s), at
    /// the port pressures `p_a`, `p_b` (Pa) and speed `sdot` (rad/s), and its
    /// slope `dQ_L / d(p_A - p_B) >= 0` (m^3/(s Pa)): it makes port A take
    /// `D i w / e` motoring and give `e D i w` pumping (see the module doc).
    /// `Q_L (p_A - p_B) >= 0`: it flows from the high to the low port. `(0, 0)`
    /// for a cylinder.
    pub fn motor_leakage(&self, p_a: f64, p_b: f64, sdot: f64) -> (f64, f64) {
        match self.drive {
            Drive::Cylinder(_) => (0.0, 0.0),
            Drive::Motor {
                efficiency,
                power_scale,
            } => {
                let e = efficiency;
                let q = self.area_a * sdot;
                blended_loss(q, p_a - p_b, power_scale, 1.0 / e - 1.0, 1.0 - e)
            }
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

/// Motoring/pumping blend `t = tanh(W / W_s)` of the power `W` (W) and
/// `dt/dW` (1/W). A scale that is not positive and finite falls back to a
/// tiny one (a sharp but still finite switch) rather than dividing by zero.
fn blend(w: f64, w_s: f64) -> (f64, f64) {
    let w_s = if w_s.is_finite() && w_s > 0.0 {
        w_s
    } else {
        1e-9
    };
    let t = (w / w_s).tanh();
    (t, (1.0 - t * t) / w_s)
}

/// A loss `x b(t)` on the power `W = x y` (W), blended with [`blend`] over
/// `w_s` and shaped by [`loss_shape`] with `c_m`, `c_p`, and its slope in
/// `y`, `x db/dt dt/dW dW/dy = x^2 db/dt dt/dW` (clamped at 0): the torque
/// loss with `(x, y) = (F_p, sdot)`, the leak with `(D i sdot, dp)`.
fn blended_loss(x: f64, y: f64, w_s: f64, c_m: f64, c_p: f64) -> (f64, f64) {
    let (t, dt_dw) = blend(x * y, w_s);
    let (b, db) = loss_shape(t, c_m, c_p);
    (x * b, (x * x * db * dt_dw).max(0.0))
}

/// `b(t) = t (sigma c_m + (1 - sigma) c_p)`, `sigma = (1 + t) / 2`, and
/// `db/dt`: the loss coefficient `c_m` at `t = 1` (motoring), `-c_p` at
/// `t = -1` (pumping), with the sign of `t` in between (`c_m, c_p >= 0`).
fn loss_shape(t: f64, c_m: f64, c_p: f64) -> (f64, f64) {
    let sigma = 0.5 * (1.0 + t);
    let c = sigma * c_m + (1.0 - sigma) * c_p;
    (t * c, c + 0.5 * t * (c_m - c_p))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motor(e: f64) -> Actuator {
        let v = Valve::new(0.62, 2e-4, 870.0, 2e5);
        Actuator {
            drive: Drive::Motor {
                efficiency: e,
                power_scale: 100.0,
            },
            valve: v,
            area_a: 4.3e-3,
            area_b: 4.3e-3,
            stroke: 0.0,
            dead_volume: 4e-3,
            spool_time_constant: 0.05,
            friction_viscous: 0.0,
            friction_coulomb: 0.0,
            stop_stiffness: 0.0,
            stop_damping: 0.0,
        }
    }

    /// Far from the blend: motoring `e F_p` and `D i w / e`, pumping `F_p / e`
    /// and `e D i w` (torque loss and leak as the module doc gives them).
    #[test]
    fn motor_losses_follow_the_power_flow() {
        let e = 0.9;
        let m = motor(e);
        let di = m.area_a;
        let (dp, w) = (1e7, 0.5);
        let f_p = dp * di;
        // motoring: dp > 0, w > 0
        let (loss, _) = m.motor_torque_loss(f_p, w);
        assert!((f_p - loss - e * f_p).abs() < 1e-9 * f_p);
        let (q_l, _) = m.motor_leakage(dp, 0.0, w);
        assert!((di * w + q_l - di * w / e).abs() < 1e-12);
        // pumping: dp > 0, w < 0 (the load drives the motor into port A)
        let (loss, _) = m.motor_torque_loss(f_p, -w);
        assert!((f_p - loss - f_p / e).abs() < 1e-9 * f_p);
        let (q_l, _) = m.motor_leakage(dp, 0.0, -w);
        assert!(
            (di * w - q_l - e * di * w).abs() < 1e-12,
            "A gains e D i |w|"
        );
    }

    /// Over the whole `(dp, w)` plane, through the blend: both losses take
    /// power (never give it), their slopes are `>= 0`, and they are
    /// continuous through zero speed.
    #[test]
    fn motor_losses_never_create_energy() {
        for e in [0.5, 0.9, 1.0] {
            let m = motor(e);
            for dp in [-3e7, -1e5, -1e3, 0.0, 1e3, 1e5, 3e7] {
                for w in [-1.0, -1e-3, -1e-6, 0.0, 1e-6, 1e-3, 1.0] {
                    let f_p = dp * m.area_a;
                    let (loss, c) = m.motor_torque_loss(f_p, w);
                    let (q_l, g) = m.motor_leakage(dp, 0.0, w);
                    assert!(loss * w >= 0.0 && q_l * dp >= 0.0, "e {e} dp {dp} w {w}");
                    assert!(c >= 0.0 && g >= 0.0);
                    assert!(loss.is_finite() && c.is_finite() && q_l.is_finite() && g.is_finite());
                }
            }
            let f_p = 1e7 * m.area_a;
            let (a, _) = m.motor_torque_loss(f_p, 1e-12);
            let (b, _) = m.motor_torque_loss(f_p, -1e-12);
            assert!((a - b).abs() < 1e-3, "continuous at w = 0: {a} vs {b}");
        }
        // A bad power scale does not make NaN.
        let mut m = motor(0.9);
        m.drive = Drive::Motor {
            efficiency: 0.9,
            power_scale: 0.0,
        };
        let (l, c) = m.motor_torque_loss(4e4, 0.0);
        assert!(l.is_finite() && c.is_finite());
    }
}
