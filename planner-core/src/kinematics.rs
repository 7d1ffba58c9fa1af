//! Forward kinematics, the tip Jacobian and the bucket heading.
//!
//! [`forward_kinematics`] fills [`Data::link`], [`Data::tip`],
//! [`Data::screw`] and the base-frame link inertias; everything else here
//! reads those fields, so call it first.

use nalgebra::{Matrix6x4, Vector3};

use crate::error::StateError;
use crate::model::{Data, JointVector, Model};
use crate::params::NJ;
use crate::spatial::{revolute_exp, Inertia, Motion, Transform};

/// Forward kinematics of every link frame and the tip frame at `q` (rad).
///
/// Checks that `q` is finite and inside the joint range.
pub fn forward_kinematics(
    model: &Model,
    data: &mut Data,
    q: &JointVector,
) -> Result<(), StateError> {
    model.check_position(q)?;
    forward_kinematics_unchecked(model, data, q);
    Ok(())
}

/// [`forward_kinematics`] without the range check, for inner loops whose
/// states were validated already. Non-finite input gives non-finite output,
/// never a panic.
pub fn forward_kinematics_unchecked(model: &Model, data: &mut Data, q: &JointVector) {
    let mut prefix = Transform::IDENTITY;
    for i in 0..NJ {
        // S_i(q) = Ad_{E_0 .. E_{i-1}} S_i(home): the axis moved by the joints before it.
        data.screw[i] = prefix.act_motion(&model.screw_home[i]);
        prefix = prefix.compose(&revolute_exp(&model.axis[i], &model.axis_point[i], q[i]));
        let t = prefix.translated(&model.link_home[i]);
        data.inertia[i] = Inertia::from_principal(
            &t,
            model.mass[i],
            &model.com_local[i],
            &model.principal_inertia[i],
        );
        data.link[i] = t;
    }
    data.tip = prefix.translated(&model.tip_home);
}

/// Space Jacobian of the tip frame, rows `[w; v]` (v: velocity of the point
/// at the base origin); the columns are the joints' space screw axes.
pub fn tip_jacobian_space(data: &Data) -> Matrix6x4<f64> {
    let mut j = Matrix6x4::zeros();
    for (i, s) in data.screw.iter().enumerate() {
        let col = s.to_array();
        for (r, x) in col.iter().enumerate() {
            j[(r, i)] = *x;
        }
    }
    j
}

/// Body Jacobian of the tip frame B, rows `[w; v]` in B's axes (v: velocity
/// of the tip point): `J_b = Ad_{T_B^-1} J_s`.
pub fn tip_jacobian_body(data: &Data) -> Matrix6x4<f64> {
    let mut j = Matrix6x4::zeros();
    for (i, s) in data.screw.iter().enumerate() {
        let col = data.tip.inv_act_motion(s).to_array();
        for (r, x) in col.iter().enumerate() {
            j[(r, i)] = *x;
        }
    }
    j
}

/// Twist of the bucket (base frame) for joint rates `qd`: `sum S_i qd_i`.
pub fn bucket_twist(data: &Data, qd: &JointVector) -> Motion {
    let mut v = Motion::ZERO;
    for (s, &r) in data.screw.iter().zip(qd.iter()) {
        v = v.add(&s.scale(r));
    }
    v
}

/// Heading direction `d_h = R(q) d_h^B` (unit, base frame).
pub fn heading(model: &Model, data: &Data) -> Vector3<f64> {
    data.link[NJ - 1].rotation * model.heading_local
}

/// A point of the bucket frame, given as (x, z) in the bucket link frame, in
/// base coordinates.
pub fn bucket_point(data: &Data, xz: [f64; 2]) -> Vector3<f64> {
    data.link[NJ - 1].apply(&Vector3::new(xz[0], 0.0, xz[1]))
}

/// `(r, z)` of a base-frame point in the excavation plane: horizontal
/// distance from the swing axis and height.
pub fn plane_coordinates(p: &Vector3<f64>) -> [f64; 2] {
    [libm::hypot(p.x, p.y), p.z]
}

/// Position of the tooth tip in base coordinates (after FK), m.
pub fn tip_position(data: &Data) -> Vector3<f64> {
    data.tip.translation
}
