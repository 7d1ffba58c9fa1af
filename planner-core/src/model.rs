//! The immutable machine [`Model`] and its mutable scratch [`Data`].
//!
//! Following Pinocchio's split, a `Model` is built once from
//! [`MachineParams`] and never changes; every algorithm writes its results
//! into a caller-owned `Data` (a few kilobytes, no heap), so the same model
//! serves many threads, each with its own `Data`.
//!
//! Kinematics use the product of exponentials: joint `i` has the space screw
//! axis `S_i = (w_i, -w_i x p_i)` at the home pose (all angles zero, the arm
//! stretched out horizontally) and link `i` the home frame `M_i`, so
//! `T_i(q) = exp([S_0] q_0) ... exp([S_i] q_i) M_i`.

use nalgebra::{Matrix4, Vector3};

use crate::error::{ModelError, StateError, StateQuantity};
use crate::params::{BucketShape, JointLimits, MachineParams, MassProperties, NJ};
use crate::spatial::{Force, Inertia, Motion, Transform};

/// A joint-space vector `[swing, boom, stick, bucket]` (rad, rad/s, rad/s^2 or N m).
pub type JointVector = [f64; NJ];

/// The machine: screw axes, home frames, mass properties, limits, bucket.
#[derive(Debug, Clone)]
pub struct Model {
    /// Unit joint axes at home, base frame.
    pub(crate) axis: [Vector3<f64>; NJ],
    /// A point on each joint axis at home, base frame, m.
    pub(crate) axis_point: [Vector3<f64>; NJ],
    /// Space screw axes at home.
    pub(crate) screw_home: [Motion; NJ],
    /// Home frames of the links (swing, boom, stick, bucket). Every link
    /// frame is aligned with O at home, so a home frame is its origin.
    pub(crate) link_home: [Vector3<f64>; NJ],
    /// Origin of the bucket tip frame B at home.
    pub(crate) tip_home: Vector3<f64>,
    pub(crate) mass: [f64; NJ],
    pub(crate) com_local: [Vector3<f64>; NJ],
    /// Principal moments of inertia about the COM, along the link axes.
    pub(crate) principal_inertia: [Vector3<f64>; NJ],
    /// Gravity vector (0, 0, -g), m/s^2.
    pub(crate) gravity: Vector3<f64>,
    /// Heading direction d_h^B in the bucket frame (unit).
    pub(crate) heading_local: Vector3<f64>,
    /// Joint limits in joint order.
    pub limits: [JointLimits; NJ],
    /// Bucket geometry (bucket link frame).
    pub bucket: BucketShape,
    /// The parameters the model was built from.
    pub params: MachineParams,
}

/// Slack on the joint range when a state is validated, rad (rounding only).
pub const RANGE_TOLERANCE: f64 = 1e-9;

impl Model {
    /// Builds the model; rejects non-finite or non-physical parameters.
    pub fn new(p: &MachineParams) -> Result<Self, ModelError> {
        check_mass("swing", &p.swing.mass)?;
        check_mass("boom", &p.boom.mass)?;
        check_mass("stick", &p.stick.mass)?;
        check_mass("bucket", &p.bucket.mass)?;
        for (name, l) in [
            ("boom", p.boom.length),
            ("stick", p.stick.length),
            ("bucket", p.bucket.length),
        ] {
            if !(l.is_finite() && l > 0.0) {
                return Err(ModelError::InvalidParameter {
                    name,
                    what: "length must be finite and > 0",
                });
            }
        }
        if !(p.gravity.is_finite() && p.gravity > 0.0) {
            return Err(ModelError::InvalidParameter {
                name: "gravity",
                what: "must be finite and > 0",
            });
        }
        let limits = p.limits();
        for l in &limits {
            let ok = l.q_min.is_finite()
                && l.q_max.is_finite()
                && l.q_min < l.q_max
                && l.velocity_max.is_finite()
                && l.velocity_max > 0.0
                && l.torque_max.is_finite()
                && l.torque_max > 0.0;
            if !ok {
                return Err(ModelError::InvalidParameter {
                    name: "limits",
                    what: "need finite q_min < q_max, velocity_max > 0, torque_max > 0",
                });
            }
        }
        let h = p.bucket_shape.heading;
        let hn = libm::hypot(h[0], h[1]);
        if !(hn.is_finite() && hn > 1e-9) {
            return Err(ModelError::InvalidParameter {
                name: "bucket.heading",
                what: "must be a finite non-zero vector",
            });
        }

        let foot = Vector3::new(p.boom_foot[0], 0.0, p.boom_foot[1]);
        let stick_pin = foot + Vector3::new(p.boom.length, 0.0, 0.0);
        let bucket_pin = stick_pin + Vector3::new(p.stick.length, 0.0, 0.0);
        let tip = bucket_pin + Vector3::new(p.bucket.length, 0.0, 0.0);
        // Arm joints turn about -y: a positive angle lifts +x towards +z.
        let arm_axis = Vector3::new(0.0, -1.0, 0.0);
        let axis = [Vector3::z(), arm_axis, arm_axis, arm_axis];
        let axis_point = [Vector3::zeros(), foot, stick_pin, bucket_pin];
        let mut screw_home = [Motion::ZERO; NJ];
        for i in 0..NJ {
            screw_home[i] = Motion::new(axis[i], -axis[i].cross(&axis_point[i]));
        }
        let link_home = [Vector3::zeros(), foot, stick_pin, bucket_pin];
        let masses = [&p.swing.mass, &p.boom.mass, &p.stick.mass, &p.bucket.mass];
        let mut mass = [0.0; NJ];
        let mut com_local = [Vector3::zeros(); NJ];
        let mut principal_inertia = [Vector3::zeros(); NJ];
        for i in 0..NJ {
            mass[i] = masses[i].mass;
            com_local[i] = Vector3::from(masses[i].com);
            principal_inertia[i] = Vector3::from(masses[i].inertia_com);
        }
        Ok(Self {
            axis,
            axis_point,
            screw_home,
            link_home,
            tip_home: tip,
            mass,
            com_local,
            principal_inertia,
            gravity: Vector3::new(0.0, 0.0, -p.gravity),
            heading_local: Vector3::new(h[0] / hn, 0.0, h[1] / hn),
            limits,
            bucket: p.bucket_shape,
            params: *p,
        })
    }

    /// Total mass of the moving machine (upper structure and arm), kg.
    pub fn total_mass(&self) -> f64 {
        self.mass.iter().sum()
    }

    /// Gravity vector in the base frame, m/s^2.
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Space screw axis of joint `i` at the home pose `(w, v)`.
    pub fn screw_axis_home(&self, i: usize) -> Motion {
        self.screw_home[i]
    }

    /// Home frame of link `i` (0 swing .. 3 bucket).
    pub fn link_home(&self, i: usize) -> Transform {
        Transform::from_translation(self.link_home[i])
    }

    /// Home frame of the tip frame B.
    pub fn tip_home(&self) -> Transform {
        Transform::from_translation(self.tip_home)
    }

    /// Checks that a position vector is finite and inside the joint range.
    pub fn check_position(&self, q: &JointVector) -> Result<(), StateError> {
        for (j, (&x, l)) in q.iter().zip(self.limits.iter()).enumerate() {
            if !x.is_finite() {
                return Err(StateError::NonFinite {
                    quantity: StateQuantity::Position,
                    joint: j,
                });
            }
            if x < l.q_min - RANGE_TOLERANCE || x > l.q_max + RANGE_TOLERANCE {
                return Err(StateError::OutOfRange {
                    joint: j,
                    value: x,
                    min: l.q_min,
                    max: l.q_max,
                });
            }
        }
        Ok(())
    }
}

fn check_mass(name: &'static str, m: &MassProperties) -> Result<(), ModelError> {
    let finite = m
        .com
        .iter()
        .chain(m.inertia_com.iter())
        .all(|x| x.is_finite());
    if !(m.mass.is_finite() && m.mass > 0.0 && finite && m.inertia_com.iter().all(|&x| x > 0.0)) {
        return Err(ModelError::InvalidParameter {
            name,
            what: "mass and principal inertias must be finite and > 0, com finite",
        });
    }
    Ok(())
}

/// Checks that every entry of `x` is finite.
pub(crate) fn check_finite(x: &JointVector, quantity: StateQuantity) -> Result<(), StateError> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(joint) => Err(StateError::NonFinite { quantity, joint }),
        None => Ok(()),
    }
}

/// Scratch and results of the algorithms, one per thread; ~3 KiB, no heap.
///
/// Every field is overwritten by the algorithm that owns it; read them only
/// after that algorithm ran on the state you care about.
#[derive(Debug, Clone)]
pub struct Data {
    /// Link frames (swing, boom, stick, bucket) at the last FK, base frame.
    pub link: [Transform; NJ],
    /// Tip frame B at the last FK.
    pub tip: Transform,
    /// Space screw axes `S_i(q)` at the last FK (columns of the space Jacobian).
    pub screw: [Motion; NJ],
    /// Link twists `V_i` (base frame) of the last RNEA.
    pub velocity: [Motion; NJ],
    /// Link spatial accelerations `A_i` of the last RNEA, gravity included.
    pub acceleration: [Motion; NJ],
    /// `dS_i/dt = V_i x S_i` of the last RNEA.
    pub screw_rate: [Motion; NJ],
    /// Link inertias in the base frame at the last FK.
    pub inertia: [Inertia; NJ],
    /// Link momenta `I_i V_i`.
    pub(crate) momentum: [Force; NJ],
    /// Net wrench needed by each link alone, `I_i A_i + V_i x* I_i V_i`.
    pub(crate) link_force: [Force; NJ],
    /// Wrench transmitted through each joint (subtree sum, external wrench removed).
    pub joint_force: [Force; NJ],
    /// External wrench on the bucket (base frame) used by the last RNEA.
    pub external: Force,
    /// Joint torques of the last RNEA, N m.
    pub tau: JointVector,
    /// Joint-space mass matrix of the last CRBA, kg m^2.
    pub mass_matrix: Matrix4<f64>,
    /// `d tau / d q` of the last derivative pass, N m/rad; entry (i, j) = d tau_i / d q_j.
    pub dtau_dq: Matrix4<f64>,
    /// `d tau / d qd` of the last derivative pass, N m s/rad.
    pub dtau_dqd: Matrix4<f64>,
    /// `d W / d q_j` of the external wrench (base frame) for the derivative pass.
    pub(crate) dext_dq: [Force; NJ],
    /// `d W / d qd_j` of the external wrench.
    pub(crate) dext_dqd: [Force; NJ],
}

impl Data {
    /// A workspace for `model` (all zeros until an algorithm runs).
    pub fn new(_model: &Model) -> Self {
        Self {
            link: [Transform::IDENTITY; NJ],
            tip: Transform::IDENTITY,
            screw: [Motion::ZERO; NJ],
            velocity: [Motion::ZERO; NJ],
            acceleration: [Motion::ZERO; NJ],
            screw_rate: [Motion::ZERO; NJ],
            inertia: [Inertia::default(); NJ],
            momentum: [Force::ZERO; NJ],
            link_force: [Force::ZERO; NJ],
            joint_force: [Force::ZERO; NJ],
            external: Force::ZERO,
            tau: [0.0; NJ],
            mass_matrix: Matrix4::zeros(),
            dtau_dq: Matrix4::zeros(),
            dtau_dqd: Matrix4::zeros(),
            dext_dq: [Force::ZERO; NJ],
            dext_dqd: [Force::ZERO; NJ],
        }
    }
}
