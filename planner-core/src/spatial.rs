//! Spatial (6-D) algebra on SE(3), all in one fixed frame.
//!
//! Conventions (Featherstone / Lynch and Park, "space" form):
//!
//! * a [`Motion`] (twist) is `(w, v)`: angular velocity and the velocity of
//!   the body point that is momentarily at the frame origin;
//! * a [`Force`] (wrench) is `(m, f)`: moment about the frame origin and force;
//! * `a.cross(b)` is the Lie bracket `ad_a b`; `a.cross_force(f)` is the dual
//!   action `-ad_a^T f`;
//! * `motion.dot(force)` is the power `w.m + v.f`.
//!
//! The dynamics run entirely in the base frame O (like Pinocchio's `o`
//! quantities), which keeps the derivatives of every quantity with respect
//! to a joint angle a single Lie bracket with that joint's screw axis.

use nalgebra::{Matrix3, Vector3};

/// A twist `(w, v)` in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// Angular part, rad/s.
    pub w: Vector3<f64>,
    /// Linear part (velocity of the point at the origin), m/s.
    pub v: Vector3<f64>,
}

/// A wrench `(m, f)` in the base frame (moment about the origin).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Force {
    /// Moment about the origin, N m.
    pub m: Vector3<f64>,
    /// Force, N.
    pub f: Vector3<f64>,
}

impl Motion {
    /// Zero twist.
    pub const ZERO: Motion = Motion {
        w: Vector3::new(0.0, 0.0, 0.0),
        v: Vector3::new(0.0, 0.0, 0.0),
    };

    /// Builds a twist from its parts.
    #[inline]
    pub fn new(w: Vector3<f64>, v: Vector3<f64>) -> Self {
        Self { w, v }
    }

    /// `ad_self other`: the bracket `[self, other]`.
    #[inline]
    pub fn cross(&self, o: &Motion) -> Motion {
        Motion {
            w: self.w.cross(&o.w),
            v: self.w.cross(&o.v) + self.v.cross(&o.w),
        }
    }

    /// `-ad_self^T f`: how a wrench changes when its frame moves with `self`.
    #[inline]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            m: self.w.cross(&f.m) + self.v.cross(&f.f),
            f: self.w.cross(&f.f),
        }
    }

    /// Power `w.m + v.f`, W (per unit rate).
    #[inline]
    pub fn dot(&self, f: &Force) -> f64 {
        self.w.dot(&f.m) + self.v.dot(&f.f)
    }

    /// Velocity of the body point at `p` (base frame), m/s.
    #[inline]
    pub fn point_velocity(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.v + self.w.cross(p)
    }

    /// `self * s`.
    #[inline]
    pub fn scale(&self, s: f64) -> Motion {
        Motion {
            w: self.w * s,
            v: self.v * s,
        }
    }

    /// `self + o`.
    #[inline]
    pub fn add(&self, o: &Motion) -> Motion {
        Motion {
            w: self.w + o.w,
            v: self.v + o.v,
        }
    }

    /// `self - o`.
    #[inline]
    pub fn sub(&self, o: &Motion) -> Motion {
        Motion {
            w: self.w - o.w,
            v: self.v - o.v,
        }
    }

    /// As `[w; v]`.
    pub fn to_array(&self) -> [f64; 6] {
        [self.w.x, self.w.y, self.w.z, self.v.x, self.v.y, self.v.z]
    }
}

impl Force {
    /// Zero wrench.
    pub const ZERO: Force = Force {
        m: Vector3::new(0.0, 0.0, 0.0),
        f: Vector3::new(0.0, 0.0, 0.0),
    };

    /// A pure force `f` acting at the point `p` (base frame).
    #[inline]
    pub fn at_point(f: &Vector3<f64>, p: &Vector3<f64>) -> Force {
        Force {
            m: p.cross(f),
            f: *f,
        }
    }

    /// `self + o`.
    #[inline]
    pub fn add(&self, o: &Force) -> Force {
        Force {
            m: self.m + o.m,
            f: self.f + o.f,
        }
    }

    /// `self - o`.
    #[inline]
    pub fn sub(&self, o: &Force) -> Force {
        Force {
            m: self.m - o.m,
            f: self.f - o.f,
        }
    }

    /// `self * s`.
    #[inline]
    pub fn scale(&self, s: f64) -> Force {
        Force {
            m: self.m * s,
            f: self.f * s,
        }
    }
}

/// A rigid transform (rotation, translation): maps frame-B coordinates to base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Rotation: columns are the frame's axes in base coordinates.
    pub rotation: Matrix3<f64>,
    /// Origin of the frame in base coordinates, m.
    pub translation: Vector3<f64>,
}

impl Default for Transform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Transform {
    /// The identity.
    pub const IDENTITY: Transform = Transform {
        rotation: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        translation: Vector3::new(0.0, 0.0, 0.0),
    };

    /// `self * Translation(p)`: a frame offset by `p` in this frame's axes.
    #[inline]
    pub fn translated(&self, p: &Vector3<f64>) -> Transform {
        Transform {
            rotation: self.rotation,
            translation: self.rotation * p + self.translation,
        }
    }

    /// A pure translation.
    pub fn from_translation(t: Vector3<f64>) -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: t,
        }
    }

    /// `self * o`.
    #[inline]
    pub fn compose(&self, o: &Transform) -> Transform {
        Transform {
            rotation: self.rotation * o.rotation,
            translation: self.rotation * o.translation + self.translation,
        }
    }

    /// The inverse transform.
    #[inline]
    pub fn inverse(&self) -> Transform {
        let rt = self.rotation.transpose();
        Transform {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// A point of the frame in base coordinates.
    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// `Ad_T`: a twist given in this frame, expressed in base coordinates.
    #[inline]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let w = self.rotation * m.w;
        Motion {
            w,
            v: self.rotation * m.v + self.translation.cross(&w),
        }
    }

    /// `Ad_T^{-T}`: a wrench given in this frame, expressed in base coordinates.
    #[inline]
    pub fn act_force(&self, f: &Force) -> Force {
        let ff = self.rotation * f.f;
        Force {
            m: self.rotation * f.m + self.translation.cross(&ff),
            f: ff,
        }
    }

    /// `Ad_{T^-1}`: a base-frame twist expressed in this frame.
    #[inline]
    pub fn inv_act_motion(&self, m: &Motion) -> Motion {
        let rt = self.rotation.transpose();
        Motion {
            w: rt * m.w,
            v: rt * (m.v - self.translation.cross(&m.w)),
        }
    }

    /// A base-frame wrench expressed in this frame (moment about its origin).
    #[inline]
    pub fn inv_act_force(&self, f: &Force) -> Force {
        let rt = self.rotation.transpose();
        Force {
            m: rt * (f.m - self.translation.cross(&f.f)),
            f: rt * f.f,
        }
    }
}

/// `exp([S] theta)` of a revolute screw with unit axis `w` through point `p`.
#[inline]
pub fn revolute_exp(w: &Vector3<f64>, p: &Vector3<f64>, theta: f64) -> Transform {
    let (s, c) = libm::sincos(theta);
    let r = rodrigues(w, s, c);
    Transform {
        rotation: r,
        translation: p - r * p,
    }
}

/// Rotation by angle (sin `s`, cos `c`) about the unit axis `w`:
/// Rodrigues' formula in the form `c I + s [w] + (1 - c) w w^T`.
#[inline]
pub fn rodrigues(w: &Vector3<f64>, s: f64, c: f64) -> Matrix3<f64> {
    let t = 1.0 - c;
    let (x, y, z) = (w.x, w.y, w.z);
    Matrix3::new(
        c + t * x * x,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        c + t * y * y,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        c + t * z * z,
    )
}

/// The skew-symmetric matrix with `skew(a) b = a x b`.
#[inline]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// A rigid body's spatial inertia in the base frame, kept as mass, centre of
/// mass and the rotational inertia about the COM (base axes).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Inertia {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass, m.
    pub com: Vector3<f64>,
    /// Rotational inertia about the COM in base axes, kg m^2.
    pub rot: Matrix3<f64>,
}

impl Inertia {
    /// `I * V`: the momentum `(L_origin, p)` of the body moving with twist `V`.
    #[inline]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        let vc = v.v + v.w.cross(&self.com);
        let p = vc * self.mass;
        Force {
            m: self.rot * v.w + self.com.cross(&p),
            f: p,
        }
    }

    /// The inertia of a body whose frame is `t`, given mass, local COM and
    /// the principal moments about the COM along the frame's axes.
    pub fn from_principal(
        t: &Transform,
        mass: f64,
        com: &Vector3<f64>,
        principal: &Vector3<f64>,
    ) -> Self {
        // R diag(d) R^T = sum_k d_k r_k r_k^T over the columns r_k of R.
        let r = &t.rotation;
        let mut rot = Matrix3::zeros();
        for k in 0..3 {
            let c = r.column(k);
            let d = principal[k];
            for i in 0..3 {
                let dci = d * c[i];
                for j in i..3 {
                    rot[(i, j)] += dci * c[j];
                }
            }
        }
        for i in 0..3 {
            for j in 0..i {
                rot[(i, j)] = rot[(j, i)];
            }
        }
        Self {
            mass,
            com: t.apply(com),
            rot,
        }
    }

    /// The 6x6 matrix in `(w, v)` -> `(m, f)` ordering.
    pub fn to_matrix(&self) -> nalgebra::Matrix6<f64> {
        let c = skew(&self.com);
        let m = self.mass;
        let mut out = nalgebra::Matrix6::zeros();
        let top_left = self.rot - c * c * m;
        let top_right = c * m;
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&top_left);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&top_right);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-top_right));
        out.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * m));
        out
    }
}
