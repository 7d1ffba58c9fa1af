//! Analytic planar inverse kinematics of the arm (boom, stick, bucket).
//!
//! In the excavation plane the arm is a planar 3R chain from the boom foot
//! pin: `p_tip = foot + L1 u(phi1) + L2 u(phi2) + L3 u(phi3)` with the link
//! angles `phi1 = q1`, `phi2 = q1 + q2`, `phi3 = q1 + q2 + q3` and
//! `u(phi) = (cos phi, sin phi)` (`config/machine.toml`). The bucket's
//! heading `d_h` is the bucket-frame direction `d_h^B` turned by `phi3`, so
//! its angle is `phi3 + beta` with `beta = atan2(d_h^B_z, d_h^B_x)`. Given the
//! tip and the heading, `phi3` and the bucket pin follow directly; the pin is
//! then the end of a two-link triangle (boom, stick) from the foot. The
//! machine's stick always folds down (`q2 < 0`: its range is
//! `[-2.75, -0.55]` rad), which fixes the elbow branch.

use crate::model::Model;
use crate::params::NJ;

/// Why a pose has no joint solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IkError {
    /// A NaN or infinite input.
    NonFinite,
    /// The bucket pin is farther from (or closer to) the boom foot than the
    /// boom and stick can reach.
    OutOfReach,
    /// The solution leaves joint `joint`'s position range.
    JointLimit {
        /// Joint index (0 swing .. 3 bucket).
        joint: usize,
    },
}

impl core::fmt::Display for IkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            IkError::NonFinite => write!(f, "inverse kinematics: non-finite input"),
            IkError::OutOfReach => write!(f, "inverse kinematics: bucket pin out of reach"),
            IkError::JointLimit { joint } => write!(
                f,
                "inverse kinematics: joint {} ({}) outside its range",
                joint,
                crate::params::joint::NAMES
                    .get(*joint)
                    .copied()
                    .unwrap_or("?")
            ),
        }
    }
}

impl core::error::Error for IkError {}

/// The planar arm as numbers, taken once from a [`Model`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarArm {
    /// Boom foot pin (r, z), m.
    pub foot: [f64; 2],
    /// Boom, stick and bucket (pin to tooth tip) lengths, m.
    pub lengths: [f64; 3],
    /// Angle of `d_h^B` in the bucket frame, rad.
    pub beta: f64,
    /// Heel (x, z) in the bucket frame, m.
    pub heel: [f64; 2],
}

/// A bucket pose in the excavation plane: tip, heel, pin (r, z) and heading
/// angle (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanePose {
    /// Tooth tip, m.
    pub tip: [f64; 2],
    /// Heel, m.
    pub heel: [f64; 2],
    /// Bucket pin, m.
    pub pin: [f64; 2],
    /// Heading angle of `d_h` from +r towards +z, rad (in `(-pi, pi]`).
    pub heading: f64,
}

impl PlanarArm {
    /// From the model's parameters (the same numbers its home frames use).
    pub fn new(model: &Model) -> Self {
        let p = &model.params;
        let h = model.heading_local;
        Self {
            foot: p.boom_foot,
            lengths: [p.boom.length, p.stick.length, p.bucket.length],
            beta: libm::atan2(h.z, h.x),
            heel: model.bucket.heel,
        }
    }

    /// Planar forward kinematics of `q` (swing ignored).
    pub fn pose(&self, q: &[f64; NJ]) -> PlanePose {
        let [l1, l2, l3] = self.lengths;
        let p1 = q[1];
        let p2 = p1 + q[2];
        let p3 = p2 + q[3];
        let (s1, c1) = libm::sincos(p1);
        let (s2, c2) = libm::sincos(p2);
        let (s3, c3) = libm::sincos(p3);
        let pin = [
            self.foot[0] + l1 * c1 + l2 * c2,
            self.foot[1] + l1 * s1 + l2 * s2,
        ];
        let tip = [pin[0] + l3 * c3, pin[1] + l3 * s3];
        let heel = [
            pin[0] + c3 * self.heel[0] - s3 * self.heel[1],
            pin[1] + s3 * self.heel[0] + c3 * self.heel[1],
        ];
        PlanePose {
            tip,
            heel,
            pin,
            heading: wrap_pi(p3 + self.beta),
        }
    }

    /// Heel and pin relative to the tip for a heading angle: `(heel - tip,
    /// pin - tip)`, m.
    pub fn offsets(&self, heading: f64) -> ([f64; 2], [f64; 2]) {
        let p3 = heading - self.beta;
        let (s3, c3) = libm::sincos(p3);
        let l3 = self.lengths[2];
        let pin = [-l3 * c3, -l3 * s3];
        let heel = [
            pin[0] + c3 * self.heel[0] - s3 * self.heel[1],
            pin[1] + s3 * self.heel[0] + c3 * self.heel[1],
        ];
        (heel, pin)
    }

    /// Joint angles `[q1, q2, q3]` for the tip at `tip` with heading angle
    /// `heading`, without the range check (the branch with `q2 <= 0`).
    pub fn solve(&self, tip: [f64; 2], heading: f64) -> Result<[f64; 3], IkError> {
        if !(tip[0].is_finite() && tip[1].is_finite() && heading.is_finite()) {
            return Err(IkError::NonFinite);
        }
        let [l1, l2, l3] = self.lengths;
        let p3 = heading - self.beta;
        let (s3, c3) = libm::sincos(p3);
        let dx = tip[0] - l3 * c3 - self.foot[0];
        let dz = tip[1] - l3 * s3 - self.foot[1];
        let d2 = dx * dx + dz * dz;
        let c = (d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        // Rounding at full stretch / full fold.
        const SLACK: f64 = 1e-12;
        if !(-1.0 - SLACK..=1.0 + SLACK).contains(&c) {
            return Err(IkError::OutOfReach);
        }
        let q2 = -libm::acos(c.clamp(-1.0, 1.0));
        let (s2, c2) = libm::sincos(q2);
        let q1 = wrap_pi(libm::atan2(dz, dx) - libm::atan2(l2 * s2, l1 + l2 * c2));
        let q3 = wrap_pi(p3 - q1 - q2);
        Ok([q1, q2, q3])
    }
}

/// `x` wrapped into `(-pi, pi]`.
pub(crate) fn wrap_pi(x: f64) -> f64 {
    use core::f64::consts::{PI, TAU};
    let mut y = libm::fmod(x, TAU);
    if y > PI {
        y -= TAU;
    } else if y <= -PI {
        y += TAU;
    }
    y
}

/// Joint vector `[swing, boom, stick, bucket]` that puts the bucket tooth tip
/// at `tip = (r, z)` (m) in the excavation plane at swing angle `swing`, with
/// the heading `d_h` at angle `heading` (rad, from +r towards +z; any
/// multiple of 2 pi).
///
/// Errors: [`IkError::NonFinite`] for a NaN or infinite input,
/// [`IkError::OutOfReach`] when the bucket pin is beyond the boom-stick
/// triangle, [`IkError::JointLimit`] when the (unique, stick-down) solution
/// leaves a joint's range (the first such joint, in joint order).
pub fn planar_ik(
    model: &Model,
    swing: f64,
    tip: [f64; 2],
    heading: f64,
) -> Result<[f64; NJ], IkError> {
    if !swing.is_finite() {
        return Err(IkError::NonFinite);
    }
    let arm = PlanarArm::new(model);
    let [q1, q2, q3] = arm.solve(tip, heading)?;
    let q = [swing, q1, q2, q3];
    check_limits(model, &q)?;
    Ok(q)
}

/// The first joint of `q` outside its range.
pub(crate) fn check_limits(model: &Model, q: &[f64; NJ]) -> Result<(), IkError> {
    for (j, (x, l)) in q.iter().zip(model.limits.iter()).enumerate() {
        if !(*x >= l.q_min && *x <= l.q_max) {
            return Err(IkError::JointLimit { joint: j });
        }
    }
    Ok(())
}
