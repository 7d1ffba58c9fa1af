//! The soil wrench on the bucket at a joint state, carried into the inverse
//! dynamics and its exact derivatives.
//!
//! Each bucket element `e` sits at `p_e = T_bucket(q) c_e` with normal
//! `n_e = R_bucket(q) n_e^B` and moves at `v_e = V_bucket @ p_e`, the point
//! velocity of the bucket twist `V_bucket = sum_i S_i(q) qd_i`. The element
//! forces of [`crate::soil`] add up to the base-frame wrench
//! `W = sum_e (p_e x f_e, f_e)`, which enters the RNEA as the external load
//! on the bucket (`tau = ... - J^T R`). Its derivatives follow from the
//! element partials by the chain rule, with `u_j = S_j @ p_e` the element's
//! velocity per unit rate of joint `j`:
//!
//! ```text
//! dp_e/dq_j = u_j,   dn_e/dq_j = w_j x n_e,   dv_e/dqd_j = u_j,
//! dv_e/dq_j = (S_j x (V_bucket - V_j)) @ p_e + w_bucket x u_j.
//! ```

use core::fmt;

use nalgebra::Vector3;

use crate::derivatives::{derivatives_after_fk, TorqueDerivatives};
use crate::dynamics::{check_state, finite_result, rnea_pass, ExternalWrench};
use crate::error::StateError;
use crate::kinematics::forward_kinematics_unchecked;
use crate::model::{Data, JointVector, Model};
use crate::params::NJ;
use crate::soil::{BucketElements, SoilError, SoilModel};
use crate::spatial::{Force, Motion};
use crate::terrain::Surface;

/// Why a state with soil could not be evaluated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DynamicsError {
    /// The joint state is non-finite or out of range.
    State(StateError),
    /// The soil model refused (non-finite intermediate, bad parameters).
    Soil(SoilError),
}

impl From<StateError> for DynamicsError {
    fn from(e: StateError) -> Self {
        DynamicsError::State(e)
    }
}

impl From<SoilError> for DynamicsError {
    fn from(e: SoilError) -> Self {
        DynamicsError::Soil(e)
    }
}

impl fmt::Display for DynamicsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DynamicsError::State(e) => write!(f, "{e}"),
            DynamicsError::Soil(e) => write!(f, "soil model: {e:?}"),
        }
    }
}

/// Everything the soil wrench needs besides the joint state.
#[derive(Debug, Clone, Copy)]
pub struct SoilContext<'a, S: Surface + ?Sized, const E: usize> {
    /// Coefficients, smoothing and gravity.
    pub soil: &'a SoilModel,
    /// The ground (a terrain, or a smoothed view of it for the solver).
    pub surface: &'a S,
    /// The bucket's discretisation.
    pub elements: &'a BucketElements<E>,
}

/// The soil wrench in the two frames people read it in.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SoilLoad {
    /// Base frame, moment about the base origin.
    pub base: Force,
    /// Tip frame B: force in B's axes, moment about the tip in B's axes
    /// (the paper's `R = (F, M)` at `B-xyz`).
    pub tip: Force,
}

fn twists(data: &Data, qd: &JointVector) -> [Motion; NJ] {
    let mut out = [Motion::ZERO; NJ];
    let mut v = Motion::ZERO;
    for i in 0..NJ {
        v = v.add(&data.screw[i].scale(qd[i]));
        out[i] = v;
    }
    out
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn mat_vec(m: &[[f64; 3]; 3], x: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(
        m[0][0] * x.x + m[0][1] * x.y + m[0][2] * x.z,
        m[1][0] * x.x + m[1][1] * x.y + m[1][2] * x.z,
        m[2][0] * x.x + m[2][1] * x.y + m[2][2] * x.z,
    )
}

/// Whether the whole bucket (at the last FK) is higher above the ground
/// than the soil's reach, so that every element force and partial is
/// exactly zero. Bounds the elements by their hull triangle: its lowest
/// corner for the height; for the radius, the farthest corner (the radius
/// is convex) and the nearest corner less the longest edge. The states of
/// the lift, dump and return segments, with the bucket well above the
/// ground, skip the 40 element evaluations this way.
fn clear_of_ground<S: Surface + ?Sized, const E: usize>(
    data: &Data,
    ctx: &SoilContext<'_, S, E>,
) -> bool {
    let bucket = &data.link[NJ - 1];
    let corners = ctx
        .elements
        .hull()
        .map(|[x, z]| bucket.apply(&Vector3::new(x, 0.0, z)));
    let radius = |p: &Vector3<f64>| libm::sqrt(p.x * p.x + p.y * p.y);
    let mut edge = 0.0_f64;
    for i in 0..3 {
        edge = edge.max((corners[i] - corners[(i + 1) % 3]).norm());
    }
    let (mut r_near, mut r_far, mut z_low) = (f64::INFINITY, 0.0_f64, f64::INFINITY);
    for c in &corners {
        r_near = r_near.min(radius(c));
        r_far = r_far.max(radius(c));
        z_low = z_low.min(c.z);
    }
    let ground = ctx.surface.max_height((r_near - edge).max(0.0), r_far);
    z_low - ground > ctx.soil.reach()
}

/// The soil wrench at the state of the last FK with joint rates `qd`.
pub fn soil_load<S: Surface + ?Sized, const E: usize>(
    data: &Data,
    ctx: &SoilContext<'_, S, E>,
    qd: &JointVector,
) -> Result<SoilLoad, SoilError> {
    let bucket = &data.link[NJ - 1];
    let twist = twists(data, qd)[NJ - 1];
    let mut w = Force::ZERO;
    let elements = if clear_of_ground(data, ctx) {
        &[]
    } else {
        ctx.elements.elements()
    };
    for e in elements {
        let p = bucket.apply(&v3(e.centre_3d()));
        let n = bucket.rotation * v3(e.normal_3d());
        let v = twist.point_velocity(&p);
        let f = v3(ctx
            .soil
            .force(ctx.surface, p.into(), v.into(), n.into(), e.area)?);
        w = w.add(&Force::at_point(&f, &p));
    }
    Ok(SoilLoad {
        base: w,
        tip: data.tip.inv_act_force(&w),
    })
}

/// Like [`soil_load`], and also writes the wrench's derivatives with respect
/// to `q` and `qd` into `data` for [`derivative_pass`].
fn soil_load_and_derivatives<S: Surface + ?Sized, const E: usize>(
    data: &mut Data,
    ctx: &SoilContext<'_, S, E>,
    qd: &JointVector,
) -> Result<SoilLoad, SoilError> {
    let bucket = data.link[NJ - 1];
    let tw = twists(data, qd);
    let vb = tw[NJ - 1];
    // (S_j x (V_bucket - V_j)): how the bucket twist changes with q_j.
    let mut dvb = [Motion::ZERO; NJ];
    for j in 0..NJ {
        dvb[j] = data.screw[j].cross(&vb.sub(&tw[j]));
    }
    let mut w = Force::ZERO;
    let mut dq = [Force::ZERO; NJ];
    let mut dqd = [Force::ZERO; NJ];
    let elements = if clear_of_ground(data, ctx) {
        &[]
    } else {
        ctx.elements.elements()
    };
    for e in elements {
        let p = bucket.apply(&v3(e.centre_3d()));
        let n = bucket.rotation * v3(e.normal_3d());
        let v = vb.point_velocity(&p);
        let ef = ctx
            .soil
            .force_and_partials(ctx.surface, p.into(), v.into(), n.into(), e.area)?;
        let f = v3(ef.force);
        w = w.add(&Force::at_point(&f, &p));
        if f == Vector3::zeros() && ef.d_dv == [[0.0; 3]; 3] {
            // Above the ground: no force and no sensitivity.
            continue;
        }
        for j in 0..NJ {
            let s = &data.screw[j];
            let u = s.point_velocity(&p);
            let dv = dvb[j].point_velocity(&p) + vb.w.cross(&u);
            let dn = s.w.cross(&n);
            let df_q = mat_vec(&ef.d_dp, &u) + mat_vec(&ef.d_dv, &dv) + mat_vec(&ef.d_dn, &dn);
            let df_qd = mat_vec(&ef.d_dv, &u);
            dq[j] = dq[j].add(&Force {
                m: u.cross(&f) + p.cross(&df_q),
                f: df_q,
            });
            dqd[j] = dqd[j].add(&Force {
                m: p.cross(&df_qd),
                f: df_qd,
            });
        }
    }
    data.dext_dq = dq;
    data.dext_dqd = dqd;
    Ok(SoilLoad {
        base: w,
        tip: data.tip.inv_act_force(&w),
    })
}

/// Inverse dynamics with the soil wrench: torques (N m) and the load.
pub fn rnea_with_soil<S: Surface + ?Sized, const E: usize>(
    model: &Model,
    data: &mut Data,
    ctx: &SoilContext<'_, S, E>,
    q: &JointVector,
    qd: &JointVector,
    qdd: &JointVector,
) -> Result<(JointVector, SoilLoad), DynamicsError> {
    check_state(model, q, qd, qdd, &ExternalWrench::None)?;
    forward_kinematics_unchecked(model, data, q);
    let load = soil_load(data, ctx, qd)?;
    let tau = finite_result(rnea_pass(model, data, qd, qdd, &load.base))?;
    Ok((tau, load))
}

/// Inverse dynamics with the soil wrench and its exact derivatives.
pub fn rnea_derivatives_with_soil<S: Surface + ?Sized, const E: usize>(
    model: &Model,
    data: &mut Data,
    ctx: &SoilContext<'_, S, E>,
    q: &JointVector,
    qd: &JointVector,
    qdd: &JointVector,
) -> Result<(TorqueDerivatives, SoilLoad), DynamicsError> {
    check_state(model, q, qd, qdd, &ExternalWrench::None)?;
    forward_kinematics_unchecked(model, data, q);
    let load = soil_load_and_derivatives(data, ctx, qd)?;
    let out = derivatives_after_fk(model, data, qd, qdd, &load.base)?;
    Ok((out, load))
}
