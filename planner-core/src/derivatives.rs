//! Exact derivatives of the inverse dynamics: `d tau / d q`, `d tau / d qd`
//! and `d tau / d qdd = M(q)`.
//!
//! Analytic, in the spirit of Carpentier and Mansard (2018), derived for
//! the base-frame recursion of [`crate::dynamics`]. A change of joint `j`
//! rigidly moves every link after it, so each base-frame quantity of those
//! links changes by a Lie bracket with the joint's screw axis `S_j`:
//!
//! ```text
//! dS_k/dq_j  = S_j x S_k                                   (k > j)
//! dV_i/dq_j  = S_j x (V_i - V_j)                           (i >= j)
//! dA_i/dq_j  = S_j x (A_i - A_j) + Psi_j x (V_i - V_j)     Psi_j = V_j x S_j
//! dI_i/dq_j  X = S_j x* (I_i X) - I_i (S_j x X)
//! dV_i/dqd_j = S_j,   dA_i/dqd_j = Psi_j + S_j x (V_i - V_j)
//! ```
//!
//! and `tau_k = S_k . (sum_{i >= k} F_i - W)` is differentiated term by
//! term. `W`, the external wrench in the base frame, contributes its own
//! derivative: a tip wrench fixed in the bucket frame moves with the bucket
//! (`dW/dq_j = S_j x* W`); the soil wrench brings its derivatives from
//! [`crate::soil_dynamics`]. The cost is O(n^2) in the joints: with n = 4 it
//! is a few times one RNEA.

use nalgebra::Matrix4;

use crate::dynamics::{all_finite, check_state, crba_pass, rnea_pass, ExternalWrench};
use crate::error::StateError;
use crate::kinematics::forward_kinematics_unchecked;
use crate::model::{Data, JointVector, Model};
use crate::params::NJ;
use crate::spatial::Force;

/// Torques and their exact partial derivatives at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueDerivatives {
    /// `tau`, N m.
    pub tau: JointVector,
    /// `d tau / d q`, entry (i, j) = d tau_i / d q_j, N m/rad.
    pub dtau_dq: Matrix4<f64>,
    /// `d tau / d qd`, N m s/rad.
    pub dtau_dqd: Matrix4<f64>,
    /// `d tau / d qdd = M(q)`, kg m^2.
    pub dtau_dqdd: Matrix4<f64>,
}

/// Inverse dynamics and its derivatives with respect to `q`, `qd`, `qdd`.
pub fn rnea_derivatives(
    model: &Model,
    data: &mut Data,
    q: &JointVector,
    qd: &JointVector,
    qdd: &JointVector,
    ext: &ExternalWrench,
) -> Result<TorqueDerivatives, StateError> {
    check_state(model, q, qd, qdd, ext)?;
    forward_kinematics_unchecked(model, data, q);
    let w = ext.to_base(data);
    for j in 0..NJ {
        data.dext_dq[j] = match ext {
            // A wrench fixed in the tip frame turns with the bucket.
            ExternalWrench::Tip { .. } => data.screw[j].cross_force(&w),
            ExternalWrench::None | ExternalWrench::Base(_) => Force::ZERO,
        };
        data.dext_dqd[j] = Force::ZERO;
    }
    derivatives_after_fk(model, data, qd, qdd, &w)
}

/// RNEA, its derivative pass and CRBA after forward kinematics, with the
/// external wrench `w` (base frame) and its derivatives already in
/// `data.dext_dq` / `data.dext_dqd`.
pub(crate) fn derivatives_after_fk(
    model: &Model,
    data: &mut Data,
    qd: &JointVector,
    qdd: &JointVector,
    w: &Force,
) -> Result<TorqueDerivatives, StateError> {
    let tau = rnea_pass(model, data, qd, qdd, w);
    derivative_pass(data);
    let m = crba_pass(data);
    let out = TorqueDerivatives {
        tau,
        dtau_dq: data.dtau_dq,
        dtau_dqd: data.dtau_dqd,
        dtau_dqdd: m,
    };
    out.check()?;
    Ok(out)
}

impl TorqueDerivatives {
    /// [`StateError::Overflow`] unless every entry is finite.
    pub(crate) fn check(&self) -> Result<(), StateError> {
        let finite = all_finite(&self.tau)
            && all_finite(self.dtau_dq.as_slice())
            && all_finite(self.dtau_dqd.as_slice())
            && all_finite(self.dtau_dqdd.as_slice());
        if finite {
            Ok(())
        } else {
            Err(StateError::Overflow)
        }
    }
}

/// The derivative recursion after [`rnea_pass`], with `data.dext_dq` and
/// `data.dext_dqd` holding the external wrench's derivatives. Fills
/// `data.dtau_dq` and `data.dtau_dqd`.
pub fn derivative_pass(data: &mut Data) {
    for j in 0..NJ {
        let sj = data.screw[j];
        let vj = data.velocity[j];
        let aj = data.acceleration[j];
        let psij = data.screw_rate[j];

        // Position derivative: sum over the moved links of dF_i/dq_j, from the tip down.
        let mut dfc_q = data.dext_dq[j].scale(-1.0);
        let mut dfc_qd = data.dext_dqd[j].scale(-1.0);
        let mut dfc_q_at = [Force::ZERO; NJ];
        let mut dfc_qd_at = [Force::ZERO; NJ];
        // Independent of the link i: the parts of the brackets that involve joint j alone.
        let sj_x_vj = sj.cross(&vj);
        let sj_x_aj = sj.cross(&aj);
        for i in (j..NJ).rev() {
            let inertia = &data.inertia[i];
            let vi = data.velocity[i];
            let hi = data.momentum[i];
            let rel_v = vi.sub(&vj);
            let dv = sj.cross(&rel_v);
            // I_i A_i without another inertia product: F_i = I_i A_i + V_i x* h_i.
            let ia = data.link_force[i].sub(&vi.cross_force(&hi));
            // dI A + I dA = S_j x* (I A) + I (dA - S_j x A)
            //             = S_j x* (I A) + I (Psi_j x (V_i - V_j) - S_j x A_j).
            let di_a_plus_i_da = sj
                .cross_force(&ia)
                .add(&inertia.mul_motion(&psij.cross(&rel_v).sub(&sj_x_aj)));
            // dh = dI V + I dV = S_j x* h_i - I (S_j x V_j).
            let dh = sj.cross_force(&hi).sub(&inertia.mul_motion(&sj_x_vj));
            let df = di_a_plus_i_da
                .add(&dv.cross_force(&hi))
                .add(&vi.cross_force(&dh));
            dfc_q = dfc_q.add(&df);
            dfc_q_at[i] = dfc_q;

            // Velocity derivative: dA = Psi_j + S_j x (V_i - V_j), dh = I S_j.
            let df_v = inertia
                .mul_motion(&psij.add(&dv))
                .add(&sj.cross_force(&hi))
                .add(&vi.cross_force(&inertia.mul_motion(&sj)));
            dfc_qd = dfc_qd.add(&df_v);
            dfc_qd_at[i] = dfc_qd;
        }
        // Links before j do not move, but carry the whole subtree's change.
        for k in 0..j {
            dfc_q_at[k] = dfc_q;
            dfc_qd_at[k] = dfc_qd;
        }
        for k in 0..NJ {
            let sk = data.screw[k];
            let mut d = sk.dot(&dfc_q_at[k]);
            if k > j {
                d += sj.cross(&sk).dot(&data.joint_force[k]);
            }
            data.dtau_dq[(k, j)] = d;
            data.dtau_dqd[(k, j)] = sk.dot(&dfc_qd_at[k]);
        }
    }
}
