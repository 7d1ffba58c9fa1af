//! Bucket points and heading of each keypoint in the excavation plane, with
//! their derivatives with respect to the keypoint's joint angles.

use nalgebra::Vector3;

use super::{ConstraintError, Problem, Workspace, CURVATURE_STEP};
use crate::kinematics::{bucket_point, forward_kinematics_unchecked, heading};
use crate::model::{check_finite, Data, Model};
use crate::params::NJ;
use crate::terrain::Surface;
use crate::trajectory::Trajectory;

/// A point (or direction) `(r, z)` of the excavation plane and its gradient
/// with respect to the keypoint's `q` (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlanePoint {
    /// Radial coordinate, m (direction: dimensionless).
    pub r: f64,
    /// Height, m.
    pub z: f64,
    /// `dr / dq_j`.
    pub dr: [f64; NJ],
    /// `dz / dq_j`.
    pub dz: [f64; NJ],
}

impl PlanePoint {
    /// `(r, z)`.
    pub fn rz(&self) -> [f64; 2] {
        [self.r, self.z]
    }
}

/// Tip, heel, pin and heading direction at one keypoint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KeypointGeometry {
    /// Tooth tip.
    pub tip: PlanePoint,
    /// Heel.
    pub heel: PlanePoint,
    /// Bucket pin.
    pub pin: PlanePoint,
    /// Heading `d_h` (unit direction).
    pub heading: PlanePoint,
}

/// Projects a base-frame point `p` (position if `is_point`, else a direction)
/// with per-joint velocities `dp[j]` onto the plane of swing angle `q0`.
fn project(p: &Vector3<f64>, dp: &[Vector3<f64>; NJ], q0: f64) -> PlanePoint {
    let (s, c) = libm::sincos(q0);
    let er = Vector3::new(c, s, 0.0);
    let der = Vector3::new(-s, c, 0.0);
    let mut out = PlanePoint {
        r: p.dot(&er),
        z: p.z,
        ..Default::default()
    };
    for j in 0..NJ {
        out.dr[j] = dp[j].dot(&er);
        out.dz[j] = dp[j].z;
    }
    // The plane turns with the swing: the explicit term of d(p . e_r)/dq0.
    out.dr[0] += p.dot(&der);
    out
}

/// Geometry at `q` (finite; not range-checked: a keypoint outside the joint
/// range still has a pose, and family 10 reports the range).
pub fn keypoint_geometry(model: &Model, data: &mut Data, q: &[f64; NJ]) -> KeypointGeometry {
    forward_kinematics_unchecked(model, data, q);
    let point = |p: Vector3<f64>| {
        let dp = core::array::from_fn(|j| data.screw[j].point_velocity(&p));
        project(&p, &dp, q[0])
    };
    let tip = point(data.tip.translation);
    let heel = point(bucket_point(data, model.bucket.heel));
    let pin = point(data.link[NJ - 1].translation);
    let d = heading(model, data);
    let dd = core::array::from_fn(|j| data.screw[j].w.cross(&d));
    KeypointGeometry {
        tip,
        heel,
        pin,
        heading: project(&d, &dd, q[0]),
    }
}

/// Fills `ws.geometry` for every keypoint.
pub(crate) fn compute_all<S: Surface + ?Sized, const E: usize>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    ws: &mut Workspace,
) -> Result<(), ConstraintError> {
    for (m, k) in trajectory.keypoints().iter().enumerate() {
        check_finite(k, crate::error::StateQuantity::Position)
            .map_err(|error| ConstraintError::Keypoint { keypoint: m, error })?;
        ws.geometry[m] = keypoint_geometry(problem.model, &mut ws.data, k);
    }
    Ok(())
}

/// `(s, s', s'')` at `r`; `s''` by the central difference of the slope.
pub(crate) fn surface_at<S: Surface + ?Sized>(surface: &S, r: f64) -> (f64, f64, f64) {
    let (s, ds) = surface.height_slope(r);
    let (_, dp) = surface.height_slope(r + CURVATURE_STEP);
    let (_, dm) = surface.height_slope(r - CURVATURE_STEP);
    (s, ds, (dp - dm) / (2.0 * CURVATURE_STEP))
}

/// Upward unit normal `n(r) = (-s', 1) / sqrt(1 + s'^2)` and `dn/dr`.
pub(crate) fn normal_at<S: Surface + ?Sized>(surface: &S, r: f64) -> ([f64; 2], [f64; 2]) {
    let (_, ds, dds) = surface_at(surface, r);
    let l = libm::sqrt(1.0 + ds * ds);
    let l3 = l * l * l;
    ([-ds / l, 1.0 / l], [-dds / l3, -ds * dds / l3])
}
