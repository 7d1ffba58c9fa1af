//! The hydraulic linkage of each axis: joint angle -> cylinder length,
//! moment arm and the oil flow a joint speed needs.
//!
//! Each arm joint is driven through the "triangle" of `machine.toml`
//! `[hydraulics.*]`: a cylinder between a pin at distance `a` from the joint
//! on the parent link and a pin at distance `b` on the child link, with the
//! triangle's angle at the joint `alpha = alpha0 + sign q`. Then
//!
//! ```text
//! l(q) = sqrt(a^2 + b^2 - 2 a b cos alpha)      cylinder length, m
//! m(q) = a b sin(alpha) / l                     moment arm, m; dl/dq = sign m
//! tau  = sign m f                               f > 0 pushes (extends)
//! sdot = sign m qd                              piston speed, m/s (> 0 extends)
//! ```
//!
//! Extending fills the head side (bore area), retracting the rod side
//! (annulus). The swing is a hydraulic motor through a reduction:
//! `Q = D i |qd0| / eta`.

use crate::params::{CylinderParams, HydraulicParams, NJ};

/// Geometry of one cylinder at one joint angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderState {
    /// Triangle angle at the joint, rad.
    pub alpha: f64,
    /// Pin-to-pin length, m.
    pub length: f64,
    /// Moment arm `m = a b sin(alpha) / l`, m (> 0 away from the toggle points).
    pub moment_arm: f64,
    /// `dm/dq`, m/rad.
    pub dmoment_arm_dq: f64,
}

/// A cylinder's triangle linkage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cylinder {
    /// The parameters.
    pub params: CylinderParams,
    /// Head-side area of all `count` cylinders, m^2.
    pub head_area: f64,
    /// Rod-side (annulus) area of all `count` cylinders, m^2.
    pub annulus_area: f64,
}

impl Cylinder {
    /// Areas from bore, rod and count.
    pub fn new(params: CylinderParams) -> Self {
        let bore = core::f64::consts::FRAC_PI_4 * params.bore * params.bore;
        let rod = core::f64::consts::FRAC_PI_4 * params.rod * params.rod;
        let n = params.count as f64;
        Self {
            params,
            head_area: n * bore,
            annulus_area: n * (bore - rod),
        }
    }

    /// Length and moment arm at joint angle `q` (rad).
    pub fn at(&self, q: f64) -> CylinderState {
        let p = &self.params;
        let alpha = p.alpha0 + p.sign * q;
        let (s, c) = libm::sincos(alpha);
        let l2 = p.a * p.a + p.b * p.b - 2.0 * p.a * p.b * c;
        let length = libm::sqrt(l2.max(0.0));
        let ab = p.a * p.b;
        let moment_arm = if length > 0.0 { ab * s / length } else { 0.0 };
        // dm/dalpha = ab cos / l - ab sin dl/dalpha / l^2 with dl/dalpha = ab sin / l.
        let dm_dalpha = if length > 0.0 {
            ab * c / length - moment_arm * moment_arm / length
        } else {
            0.0
        };
        CylinderState {
            alpha,
            length,
            moment_arm,
            dmoment_arm_dq: dm_dalpha * p.sign,
        }
    }

    /// Piston speed `sdot = sign m(q) qd`, m/s (> 0 extending).
    pub fn piston_speed(&self, q: f64, qd: f64) -> f64 {
        self.params.sign * self.at(q).moment_arm * qd
    }

    /// Oil flow into the cylinders at `(q, qd)`, m^3/s (>= 0), with its
    /// derivatives with respect to `q` and `qd`. The area switches from
    /// annulus to head when the piston speed changes sign, so the flow is
    /// continuous and differentiable except at `sdot = 0`.
    pub fn flow(&self, q: f64, qd: f64) -> (f64, f64, f64) {
        let st = self.at(q);
        let sdot = self.params.sign * st.moment_arm * qd;
        let area = if sdot >= 0.0 {
            self.head_area
        } else {
            self.annulus_area
        };
        let sgn = if sdot >= 0.0 { 1.0 } else { -1.0 };
        let flow = area * sdot * sgn;
        let dflow_dq = area * sgn * self.params.sign * st.dmoment_arm_dq * qd;
        let dflow_dqd = area * sgn * self.params.sign * st.moment_arm;
        (flow, dflow_dq, dflow_dqd)
    }

    /// Joint torque of a cylinder force `f` (N, > 0 pushing) at `q`, N m.
    pub fn torque(&self, q: f64, force: f64) -> f64 {
        self.params.sign * self.at(q).moment_arm * force
    }
}

/// The linkage of all four axes and the pump limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linkage {
    /// Boom, stick and bucket cylinders (joints 1..3).
    pub cylinders: [Cylinder; 3],
    /// Swing motor flow per swing speed, m^3/rad (`D i / eta`).
    pub swing_flow_per_rate: f64,
    /// Pump flow limit, m^3/s.
    pub pump_flow_max: f64,
}

/// Total pump flow at a state and its gradient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PumpFlow {
    /// `sum_j A_j |sdot_j|` plus the swing motor, m^3/s.
    pub total: f64,
    /// Each axis' share, m^3/s (swing, boom, stick, bucket).
    pub per_axis: [f64; NJ],
    /// d total / d q, m^3/(s rad).
    pub dq: [f64; NJ],
    /// d total / d qd, m^3/rad.
    pub dqd: [f64; NJ],
}

impl Linkage {
    /// From the hydraulic parameters.
    pub fn new(h: &HydraulicParams) -> Self {
        Self {
            cylinders: [
                Cylinder::new(h.boom),
                Cylinder::new(h.stick),
                Cylinder::new(h.bucket),
            ],
            swing_flow_per_rate: h.swing.displacement * h.swing.gear_ratio / h.swing.efficiency,
            pump_flow_max: h.pump_flow_max,
        }
    }

    /// Pump flow the state `(q, qd)` draws (problem.md constraint 12).
    pub fn pump_flow(&self, q: &[f64; NJ], qd: &[f64; NJ]) -> PumpFlow {
        let mut out = PumpFlow {
            total: 0.0,
            per_axis: [0.0; NJ],
            dq: [0.0; NJ],
            dqd: [0.0; NJ],
        };
        let sw = self.swing_flow_per_rate * libm::fabs(qd[0]);
        out.per_axis[0] = sw;
        out.dqd[0] = self.swing_flow_per_rate * if qd[0] >= 0.0 { 1.0 } else { -1.0 };
        for (i, c) in self.cylinders.iter().enumerate() {
            let (f, dq, dqd) = c.flow(q[i + 1], qd[i + 1]);
            out.per_axis[i + 1] = f;
            out.dq[i + 1] = dq;
            out.dqd[i + 1] = dqd;
        }
        out.total = out.per_axis.iter().sum();
        out
    }
}
