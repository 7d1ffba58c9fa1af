//! Recursive Newton-Euler inverse dynamics on SE(3) and the mass matrix.
//!
//! `tau = ID(q, qd, qdd, R) = M(q) qdd + C(q, qd) qd + g(q) - J^T R`, with
//! `R` the wrench the environment (the soil) exerts on the bucket.
//!
//! The recursion (Park, Bobrow and Ploen 1995; Lynch and Park ch. 8) runs in
//! the base frame: with the space screw axes `S_i(q)` of the joints,
//!
//! ```text
//! V_i = V_{i-1} + S_i qd_i
//! A_i = A_{i-1} + S_i qdd_i + (V_i x S_i) qd_i        A_{-1} = (0, -g)
//! F_i = I_i A_i + V_i x* (I_i V_i)
//! tau_i = S_i . (sum_{k >= i} F_k - R)
//! ```
//!
//! Gravity enters as an upward acceleration of the base, so it costs nothing
//! extra.

use nalgebra::{Matrix4, Vector3};

use crate::error::{StateError, StateQuantity};
use crate::kinematics::forward_kinematics_unchecked;
use crate::model::{check_finite, Data, JointVector, Model};
use crate::params::NJ;
use crate::spatial::{Force, Motion};

/// A wrench acting on the bucket, as the environment exerts it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum ExternalWrench {
    /// No external load.
    #[default]
    None,
    /// Force and moment at the tip frame B, in B's axes (moment about the tip),
    /// N and N m. The same numbers move with the bucket.
    Tip {
        /// Force on the bucket, N.
        force: [f64; 3],
        /// Moment on the bucket about the tip, N m.
        moment: [f64; 3],
    },
    /// A wrench in the base frame, moment about the base origin.
    Base(Force),
}

impl ExternalWrench {
    fn check(&self) -> Result<(), StateError> {
        let bad = |v: &[f64]| v.iter().position(|x| !x.is_finite());
        let idx = match self {
            ExternalWrench::None => None,
            ExternalWrench::Tip { force, moment } => {
                bad(force).or_else(|| bad(moment).map(|i| i + 3))
            }
            ExternalWrench::Base(f) => {
                bad(f.f.as_slice()).or_else(|| bad(f.m.as_slice()).map(|i| i + 3))
            }
        };
        match idx {
            Some(joint) => Err(StateError::NonFinite {
                quantity: StateQuantity::Wrench,
                joint,
            }),
            None => Ok(()),
        }
    }

    /// The wrench in the base frame (after forward kinematics).
    pub fn to_base(&self, data: &Data) -> Force {
        match self {
            ExternalWrench::None => Force::ZERO,
            ExternalWrench::Tip { force, moment } => data.tip.act_force(&Force {
                m: Vector3::from(*moment),
                f: Vector3::from(*force),
            }),
            ExternalWrench::Base(f) => *f,
        }
    }
}

/// Validates a full state: `q` finite and in range, `qd`, `qdd` and the wrench finite.
pub fn check_state(
    model: &Model,
    q: &JointVector,
    qd: &JointVector,
    qdd: &JointVector,
    ext: &ExternalWrench,
) -> Result<(), StateError> {
    model.check_position(q)?;
    check_finite(qd, StateQuantity::Velocity)?;
    check_finite(qdd, StateQuantity::Acceleration)?;
    ext.check()
}

/// Inverse dynamics: joint torques (N m) that produce `qdd` at `(q, qd)`
/// against gravity and the external wrench `ext` on the bucket.
///
/// Also leaves the link frames, twists, accelerations and joint wrenches in
/// `data`, which [`crate::derivatives::rnea_derivatives`] reuses.
pub fn rnea(
    model: &Model,
    data: &mut Data,
    q: &JointVector,
    qd: &JointVector,
    qdd: &JointVector,
    ext: &ExternalWrench,
) -> Result<JointVector, StateError> {
    check_state(model, q, qd, qdd, ext)?;
    forward_kinematics_unchecked(model, data, q);
    let w = ext.to_base(data);
    finite_result(rnea_pass(model, data, qd, qdd, &w))
}

/// `Ok(x)` if every entry is finite, else [`StateError::Overflow`].
pub(crate) fn finite_result<const K: usize>(x: [f64; K]) -> Result<[f64; K], StateError> {
    if all_finite(&x) {
        Ok(x)
    } else {
        Err(StateError::Overflow)
    }
}

/// The RNEA recursion after forward kinematics, with the external wrench
/// already in the base frame. No checks.
pub fn rnea_pass(
    model: &Model,
    data: &mut Data,
    qd: &JointVector,
    qdd: &JointVector,
    external: &Force,
) -> JointVector {
    let mut v_prev = Motion::ZERO;
    let mut a_prev = Motion::new(Vector3::zeros(), -model.gravity);
    for i in 0..NJ {
        let s = data.screw[i];
        let v = v_prev.add(&s.scale(qd[i]));
        let psi = v.cross(&s);
        let a = a_prev.add(&s.scale(qdd[i])).add(&psi.scale(qd[i]));
        let inertia = &data.inertia[i];
        let h = inertia.mul_motion(&v);
        data.link_force[i] = inertia.mul_motion(&a).add(&v.cross_force(&h));
        data.momentum[i] = h;
        data.velocity[i] = v;
        data.acceleration[i] = a;
        data.screw_rate[i] = psi;
        v_prev = v;
        a_prev = a;
    }
    data.external = *external;
    let mut fc = external.scale(-1.0);
    for i in (0..NJ).rev() {
        fc = fc.add(&data.link_force[i]);
        data.joint_force[i] = fc;
        data.tau[i] = data.screw[i].dot(&fc);
    }
    data.tau
}

/// Joint-space mass matrix `M(q)` (kg m^2, symmetric positive definite) by
/// the composite-rigid-body algorithm.
pub fn crba(model: &Model, data: &mut Data, q: &JointVector) -> Result<Matrix4<f64>, StateError> {
    model.check_position(q)?;
    forward_kinematics_unchecked(model, data, q);
    Ok(crba_pass(data))
}

/// CRBA after forward kinematics: `M_ij = S_i . (sum_{k >= max(i, j)} I_k) S_j`.
pub fn crba_pass(data: &mut Data) -> Matrix4<f64> {
    let mut m = Matrix4::zeros();
    for j in 0..NJ {
        let s = data.screw[j];
        let mut f = Force::ZERO;
        for k in j..NJ {
            f = f.add(&data.inertia[k].mul_motion(&s));
        }
        for i in 0..=j {
            let x = data.screw[i].dot(&f);
            m[(i, j)] = x;
            m[(j, i)] = x;
        }
    }
    data.mass_matrix = m;
    m
}

/// Bias torques `C(q, qd) qd + g(q)` (N m): inverse dynamics at zero acceleration.
pub fn bias_torque(
    model: &Model,
    data: &mut Data,
    q: &JointVector,
    qd: &JointVector,
) -> Result<JointVector, StateError> {
    rnea(model, data, q, qd, &[0.0; NJ], &ExternalWrench::None)
}

/// Gravity torques `g(q)` (N m): the torques that hold the arm still.
pub fn gravity_torque(
    model: &Model,
    data: &mut Data,
    q: &JointVector,
) -> Result<JointVector, StateError> {
    rnea(
        model,
        data,
        q,
        &[0.0; NJ],
        &[0.0; NJ],
        &ExternalWrench::None,
    )
}

/// Kinetic energy `1/2 sum V_i . I_i V_i` of the last RNEA's state, J.
pub fn kinetic_energy(data: &Data) -> f64 {
    0.5 * data
        .velocity
        .iter()
        .zip(data.momentum.iter())
        .map(|(v, h)| v.dot(h))
        .sum::<f64>()
}

/// Potential energy `sum m_i g z_com,i` at the last FK, J.
pub fn potential_energy(model: &Model, data: &Data) -> f64 {
    data.inertia
        .iter()
        .map(|i| -i.mass * model.gravity.dot(&i.com))
        .sum()
}

/// Whether every entry is finite, branch-free: `x * 0` is 0 for a finite `x`
/// and NaN for an infinite or NaN one, and NaN survives the sum.
#[inline]
pub(crate) fn all_finite(x: &[f64]) -> bool {
    x.iter().fold(0.0, |acc, v| acc + v * 0.0) == 0.0
}
