//! The paper's soil-bucket force model at element level (problem.md,
//! "Soil-bucket interaction wrench"), with its analytic partial derivatives.
//!
//! # Model
//!
//! The bucket is two plates in its link frame (bottom plate tip -> heel,
//! back plate heel -> pin), each cut into `n_e` elements of length `ds` and
//! width `W`, area `S = W ds`, represented by their centres
//! ([`BucketElements`]). For one element with world centre `p`, velocity `v`
//! and unit normal `n` (all in the base frame O, m, m/s), over a [`Surface`]
//! `s(r)` with `r = hypot(p_x, p_y)` (the profile is taken to be the same at
//! every swing angle, as the scenarios give one profile for the excavation
//! plane):
//!
//! ```text
//! d    = s(r) - p_z                         depth below the surface, m
//! h    = eps_h softplus(d / eps_h)          smoothed max(0, d), m
//! gate = sigmoid(d / eps_h)                 smoothed "submerged"
//! P    = rho g h                            Pa
//! vn   = v . n,   |vn|_s = sqrt(vn^2 + eps_v^2)
//! vt   = v - vn n, |vt|_s = sqrt(|vt|^2 + eps_v^2)
//! mag  = (kp P + kv |vn|_s) S               N
//! f    = -gate mag ((vn / |vn|_s) n + ks vt / |vt|_s)     N, world
//! ```
//!
//! The sign of `n` cancels: only `vn n = (v . n) n` and `vt` enter, so the
//! inward and the outward normal give the same force (the elements carry the
//! outward one anyway). With `n` unit, `f . v = -gate mag (vn^2/|vn|_s +
//! ks |vt|^2/|vt|_s) <= 0`: the soil never does positive work on the bucket.
//!
//! # Smoothing and the exact zero
//!
//! `eps_v` and `eps_h` come from [`SoilSmoothing`] (reference 1e-3 each).
//! Where `d / eps_h < -`[`GATE_CUTOFF`] (= 40, gate < 5e-18) the force and
//! every partial are exactly zero, so the wrench above the surface is exactly
//! zero from `40 eps_h` up (4 cm at the reference smoothing; between the
//! surface and there it is below 5e-18 relative, not zero). The surface
//! itself can be the true piecewise-linear [`crate::terrain::Terrain`] or its
//! C1 rounding [`crate::terrain::SmoothedTerrain`]; both implement
//! [`Surface`].
//!
//! # Partials
//!
//! [`SoilModel::force_and_partials`] returns `df/dp`, `df/dv`, `df/dn` (3x3,
//! row = force component, column = argument component). `p` enters only via
//! `d`: `dd/dp = (s'(r) p_x / r, s'(r) p_y / r, -1)`; on the swing axis
//! (`r = 0`) the radial part is taken as 0 (a one-sided derivative does not
//! exist there; real terrains start metres away). `df/dn` differentiates the
//! formula with `n` as a free 3-vector (no renormalisation), which is what the
//! chain rule through `n = R(q) n_B` needs. At a kink of the raw terrain the
//! slope of the segment on the left is used (see [`crate::terrain`]).
//!
//! # Bad numbers
//!
//! Every public entry point checks its inputs: a NaN or infinite position,
//! velocity, normal, area or reference point gives
//! [`SoilError::NonFinite`] naming it, a negative area
//! [`SoilError::NegativeArea`]; finite inputs so large that the arithmetic
//! overflows give `NonFinite { what: "result" }`. So an `Ok` value is always
//! finite: never a panic, never a NaN force.
//! Arrays are `[f64; 3]` (vectors) and `[[f64; 3]; 3]` (row-major matrices).

use crate::params::{BucketShape, MachineParams, SoilParams, SoilSmoothing};
use crate::terrain::Surface;

/// A 3-vector, world (base frame O) unless stated.
pub type Vec3 = [f64; 3];
/// A 3x3 matrix, row-major: `m[row][col]`.
pub type Mat3 = [[f64; 3]; 3];

/// Below `d / eps_h = -GATE_CUTOFF` the force and its partials are exactly 0.
pub const GATE_CUTOFF: f64 = 40.0;

/// Capacity of [`DefaultBucketElements`]: up to 20 elements per plate.
pub const MAX_BUCKET_ELEMENTS: usize = 40;

/// Tolerance on the stated plate lengths against `|tip - heel|` and `|heel|`,
/// m (the same as the config loader's).
pub const SHAPE_TOLERANCE: f64 = 2e-3;

/// Why a soil computation was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SoilError {
    /// An input is NaN or infinite; `what` names it (`"position"`,
    /// `"velocity"`, `"normal"`, `"area"`, `"reference"`), or `"result"`
    /// when finite but huge inputs overflowed.
    NonFinite {
        /// The offending input.
        what: &'static str,
    },
    /// An element area is negative, m^2.
    NegativeArea,
    /// A model parameter is out of range (negative, zero where a positive
    /// value is needed, or not finite); `what` names it.
    InvalidParameter {
        /// The offending parameter.
        what: &'static str,
    },
    /// The bucket shape cannot be cut into elements; `what` says why.
    InvalidShape {
        /// The offending field.
        what: &'static str,
    },
    /// `2 * elements_per_plate` exceeds the capacity `E`.
    TooManyElements {
        /// Elements asked for (both plates).
        requested: usize,
        /// The capacity `E`.
        capacity: usize,
    },
}

impl core::fmt::Display for SoilError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite { what } => write!(f, "soil: {what} is not finite"),
            Self::NegativeArea => write!(f, "soil: element area is negative"),
            Self::InvalidParameter { what } => write!(f, "soil: parameter {what} out of range"),
            Self::InvalidShape { what } => write!(f, "soil: bucket shape: {what}"),
            Self::TooManyElements {
                requested,
                capacity,
            } => write!(
                f,
                "soil: {requested} bucket elements exceed the capacity {capacity}"
            ),
        }
    }
}

/// One bucket element in the bucket link frame (x: pin to tip, z: x turned
/// +90 deg in the excavation plane; 3-D embedding `(x, 0, z)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoilElement {
    /// Centre `(x, z)`, m.
    pub centre: [f64; 2],
    /// Outward unit normal `(x, z)` (its sign does not matter, see module docs).
    pub normal: [f64; 2],
    /// Area `W ds`, m^2.
    pub area: f64,
}

impl SoilElement {
    /// The centre embedded in 3-D, `(x, 0, z)`, m.
    pub fn centre_3d(&self) -> Vec3 {
        [self.centre[0], 0.0, self.centre[1]]
    }

    /// The normal embedded in 3-D, `(x, 0, z)`.
    pub fn normal_3d(&self) -> Vec3 {
        [self.normal[0], 0.0, self.normal[1]]
    }
}

/// The bucket's elements: bottom plate first (tip -> heel), then the back
/// plate (heel -> pin), `n_e` each, at most `E` in all.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BucketElements<const E: usize> {
    elems: [SoilElement; E],
    len: usize,
    /// Pin, tip and heel `(x, z)` in the bucket frame: every element centre
    /// lies in this triangle.
    hull: [[f64; 2]; 3],
}

/// Bucket elements with room for [`MAX_BUCKET_ELEMENTS`].
pub type DefaultBucketElements = BucketElements<MAX_BUCKET_ELEMENTS>;

/// The soil model and the bucket's elements of one machine, built together
/// so that the element count always follows `smoothing.elements_per_plate`
/// and gravity is the machine's.
pub fn bucket_soil(
    machine: &MachineParams,
    soil: SoilParams,
    smoothing: SoilSmoothing,
) -> Result<(SoilModel, DefaultBucketElements), SoilError> {
    let model = SoilModel::new(soil, smoothing, machine.gravity)?;
    let elements = BucketElements::new(&machine.bucket_shape, smoothing.elements_per_plate)?;
    Ok((model, elements))
}

impl<const E: usize> BucketElements<E> {
    /// Cuts `shape`'s two plates into `elements_per_plate` elements each.
    ///
    /// Element areas use the stated plate lengths (`W bottom_length / n_e`,
    /// `W back_length / n_e`), so they sum to `W (bottom_length +
    /// back_length)`; the centres sit on the segments tip-heel and heel-pin
    /// at fractions `(i + 1/2) / n_e`. The stated lengths must agree with the
    /// geometry within [`SHAPE_TOLERANCE`].
    pub fn new(shape: &BucketShape, elements_per_plate: usize) -> Result<Self, SoilError> {
        let n = elements_per_plate;
        if n == 0 {
            return Err(SoilError::InvalidParameter {
                what: "elements_per_plate",
            });
        }
        if n > E / 2 {
            return Err(SoilError::TooManyElements {
                requested: n.saturating_mul(2),
                capacity: E,
            });
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !positive(shape.width) {
            return Err(SoilError::InvalidShape { what: "width" });
        }
        if !positive(shape.bottom_length) {
            return Err(SoilError::InvalidShape {
                what: "bottom_length",
            });
        }
        if !positive(shape.back_length) {
            return Err(SoilError::InvalidShape {
                what: "back_length",
            });
        }
        let (tip, heel) = (shape.tip, shape.heel);
        if !tip.iter().chain(heel.iter()).all(|x| x.is_finite()) {
            return Err(SoilError::InvalidShape {
                what: "tip or heel not finite",
            });
        }
        // All finite from here on. Pin (origin), tip and heel must span a triangle.
        let cross = tip[0] * heel[1] - tip[1] * heel[0];
        if libm::fabs(cross) <= 1e-9 {
            return Err(SoilError::InvalidShape {
                what: "pin, heel and tip are collinear",
            });
        }
        let bottom = libm::hypot(heel[0] - tip[0], heel[1] - tip[1]);
        if libm::fabs(bottom - shape.bottom_length) > SHAPE_TOLERANCE {
            return Err(SoilError::InvalidShape {
                what: "bottom_length differs from |tip - heel|",
            });
        }
        let back = libm::hypot(heel[0], heel[1]);
        if libm::fabs(back - shape.back_length) > SHAPE_TOLERANCE {
            return Err(SoilError::InvalidShape {
                what: "back_length differs from |heel|",
            });
        }
        // Outward normals point away from the triangle's centroid.
        let centroid = [(tip[0] + heel[0]) / 3.0, (tip[1] + heel[1]) / 3.0];
        let zero = SoilElement {
            centre: [0.0; 2],
            normal: [0.0; 2],
            area: 0.0,
        };
        let mut elems = [zero; E];
        let plates = [
            (tip, heel, bottom, shape.bottom_length),
            (heel, [0.0, 0.0], back, shape.back_length),
        ];
        for (k, (a, b, geo_len, stated_len)) in plates.into_iter().enumerate() {
            let t = [(b[0] - a[0]) / geo_len, (b[1] - a[1]) / geo_len];
            let mut normal = [t[1], -t[0]];
            let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            if normal[0] * (mid[0] - centroid[0]) + normal[1] * (mid[1] - centroid[1]) < 0.0 {
                normal = [-normal[0], -normal[1]];
            }
            let area = shape.width * stated_len / n as f64;
            for i in 0..n {
                let s = (i as f64 + 0.5) / n as f64;
                elems[k * n + i] = SoilElement {
                    centre: [a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s],
                    normal,
                    area,
                };
            }
        }
        Ok(Self {
            elems,
            len: 2 * n,
            hull: [[0.0, 0.0], tip, heel],
        })
    }

    /// Pin, tip and heel `(x, z)` in the bucket frame, m: the triangle that
    /// holds every element centre (for bounding the whole bucket at once).
    pub fn hull(&self) -> &[[f64; 2]; 3] {
        &self.hull
    }

    /// The elements, bottom plate (tip -> heel) then back plate (heel -> pin).
    pub fn elements(&self) -> &[SoilElement] {
        &self.elems[..self.len]
    }

    /// Number of elements, `2 n_e`.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false for a built value (`n_e >= 1`).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// One element's force and its partials, world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElementForce {
    /// Force on the bucket, N.
    pub force: Vec3,
    /// df/dp, N/m (row = force component).
    pub d_dp: Mat3,
    /// df/dv, N s/m.
    pub d_dv: Mat3,
    /// df/dn, N (n as a free vector).
    pub d_dn: Mat3,
}

/// World state of one element for [`SoilModel::wrench`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElementState {
    /// Centre, m.
    pub position: Vec3,
    /// Velocity of the centre, m/s.
    pub velocity: Vec3,
    /// Unit normal.
    pub normal: Vec3,
    /// Area, m^2.
    pub area: f64,
}

/// Total soil force and its moment about a reference point, world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoilWrench {
    /// Sum of the element forces, N.
    pub force: Vec3,
    /// Sum of `(p_e - reference) x f_e`, N m.
    pub moment: Vec3,
}

/// Soil coefficients, smoothing and gravity, validated once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoilModel {
    soil: SoilParams,
    eps_v: f64,
    eps_h: f64,
    gravity: f64,
}

/// Intermediate quantities shared by the value and the partials.
struct Core {
    gate: f64,
    /// `1 - gate = sigmoid(-u)`, kept separately for accuracy where gate ~ 1.
    gate_complement: f64,
    mag: f64,
    dir: Vec3,
    vn: f64,
    a: f64,
    vt: Vec3,
    b: f64,
}

impl SoilModel {
    /// Checks `rho, kp, kv, ks >= 0`, `eps_v, eps_h > 0` and `gravity >= 0`,
    /// all finite (`gravity` in m/s^2, acting along -z).
    pub fn new(
        soil: SoilParams,
        smoothing: SoilSmoothing,
        gravity: f64,
    ) -> Result<Self, SoilError> {
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let checks = [
            (nonneg(soil.rho), "rho"),
            (nonneg(soil.kp), "kp"),
            (nonneg(soil.kv), "kv"),
            (nonneg(soil.ks), "ks"),
            (positive(smoothing.eps_v), "eps_v"),
            (positive(smoothing.eps_h), "eps_h"),
            (nonneg(gravity), "gravity"),
        ];
        for (ok, what) in checks {
            if !ok {
                return Err(SoilError::InvalidParameter { what });
            }
        }
        Ok(Self {
            soil,
            eps_v: smoothing.eps_v,
            eps_h: smoothing.eps_h,
            gravity,
        })
    }

    /// The same soil with the velocity smoothing raised to `eps_v` (m/s) if
    /// that is larger (a coarser model for a continuation start).
    pub fn with_coarser_velocity_smoothing(&self, eps_v: f64) -> Self {
        let mut m = *self;
        if eps_v.is_finite() && eps_v > m.eps_v {
            m.eps_v = eps_v;
        }
        m
    }

    /// Velocity smoothing `eps_v`, m/s.
    pub fn eps_v(&self) -> f64 {
        self.eps_v
    }

    /// The soil coefficients.
    pub fn soil(&self) -> SoilParams {
        self.soil
    }

    /// Height above the surface beyond which an element feels exactly no
    /// force and has zero partials ([`GATE_CUTOFF`] depth-smoothing
    /// lengths, plus 1 um against rounding in `d / eps_h`), m.
    pub fn reach(&self) -> f64 {
        GATE_CUTOFF * self.eps_h + 1e-6
    }

    /// `(eps_v, eps_h)`, m/s and m.
    pub fn smoothing(&self) -> (f64, f64) {
        (self.eps_v, self.eps_h)
    }

    /// Force on one element, N (see the module docs for the formula).
    pub fn force<S: Surface + ?Sized>(
        &self,
        surface: &S,
        p: Vec3,
        v: Vec3,
        n: Vec3,
        area: f64,
    ) -> Result<Vec3, SoilError> {
        check(p, v, n, area)?;
        let (d, _) = depth_and_gradient(surface, p);
        let f = match self.core(d, v, n, area) {
            Some(c) => scale(c.dir, -c.gate * c.mag),
            None => [0.0; 3],
        };
        finite_result(f.iter())?;
        Ok(f)
    }

    /// Force on one element and its partials with respect to the centre
    /// position, its velocity and the normal.
    pub fn force_and_partials<S: Surface + ?Sized>(
        &self,
        surface: &S,
        p: Vec3,
        v: Vec3,
        n: Vec3,
        area: f64,
    ) -> Result<ElementForce, SoilError> {
        check(p, v, n, area)?;
        let (d, grad) = depth_and_gradient(surface, p);
        let zero = ElementForce {
            force: [0.0; 3],
            d_dp: [[0.0; 3]; 3],
            d_dv: [[0.0; 3]; 3],
            d_dn: [[0.0; 3]; 3],
        };
        let Some(c) = self.core(d, v, n, area) else {
            return Ok(zero);
        };
        let SoilParams { rho, kp, kv, ks } = self.soil;
        // d gate / dd and d mag / dd (P = rho g h, dh/dd = gate).
        let dgate = c.gate * c.gate_complement / self.eps_h;
        let dmag_dd = kp * rho * self.gravity * c.gate * area;
        // f = -gate mag dir: only gate and mag depend on p, through d.
        let d_dp = outer(c.dir, scale(grad, -(dgate * c.mag + c.gate * dmag_dd)));

        // Common pieces of df/dv and df/dn.
        let ev2 = self.eps_v * self.eps_v;
        let k_nn = ev2 / (c.a * c.a * c.a); // d(vn/|vn|_s)/d vn
        let dmag_dvn = kv * area * c.vn / c.a; // d mag / d vn
                                               // T = d(ks vt/|vt|_s)/d vt = ks/b (I - vt vt^T / b^2), symmetric.
        let mut t = outer(c.vt, scale(c.vt, -1.0 / (c.b * c.b)));
        for (i, row) in t.iter_mut().enumerate() {
            row[i] += 1.0;
            for x in row.iter_mut() {
                *x *= ks / c.b;
            }
        }
        let s = -c.gate;
        let mut d_dv = [[0.0; 3]; 3];
        let mut d_dn = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let delta = if i == j { 1.0 } else { 0.0 };
                // d vt / dv = I - n n^T ;  d vt / dn = -(n v^T + vn I).
                let mut t_dvt_dv = 0.0;
                let mut t_dvt_dn = 0.0;
                for (k, tk) in t[i].iter().enumerate() {
                    let dk = if k == j { 1.0 } else { 0.0 };
                    t_dvt_dv += tk * (dk - n[k] * n[j]);
                    t_dvt_dn -= tk * (n[k] * v[j] + c.vn * dk);
                }
                d_dv[i][j] =
                    s * (c.dir[i] * dmag_dvn * n[j] + c.mag * (k_nn * n[i] * n[j] + t_dvt_dv));
                d_dn[i][j] = s
                    * (c.dir[i] * dmag_dvn * v[j]
                        + c.mag * (k_nn * n[i] * v[j] + c.vn / c.a * delta + t_dvt_dn));
            }
        }
        let e = ElementForce {
            force: scale(c.dir, s * c.mag),
            d_dp,
            d_dv,
            d_dn,
        };
        let partials = [e.d_dp, e.d_dv, e.d_dn];
        finite_result(e.force.iter().chain(partials.iter().flatten().flatten()))?;
        Ok(e)
    }

    /// Sum of the element forces and their moment about `reference`, world.
    pub fn wrench<S: Surface + ?Sized>(
        &self,
        surface: &S,
        elements: &[ElementState],
        reference: Vec3,
    ) -> Result<SoilWrench, SoilError> {
        if !reference.iter().all(|x| x.is_finite()) {
            return Err(SoilError::NonFinite { what: "reference" });
        }
        let mut w = SoilWrench {
            force: [0.0; 3],
            moment: [0.0; 3],
        };
        for e in elements {
            let f = self.force(surface, e.position, e.velocity, e.normal, e.area)?;
            let arm = [
                e.position[0] - reference[0],
                e.position[1] - reference[1],
                e.position[2] - reference[2],
            ];
            let m = cross(arm, f);
            for i in 0..3 {
                w.force[i] += f[i];
                w.moment[i] += m[i];
            }
        }
        finite_result(w.force.iter().chain(w.moment.iter()))?;
        Ok(w)
    }

    /// Everything but the derivatives; `None` beyond the gate cutoff.
    fn core(&self, d: f64, v: Vec3, n: Vec3, area: f64) -> Option<Core> {
        let u = d / self.eps_h;
        if u < -GATE_CUTOFF {
            return None;
        }
        let SoilParams { rho, kp, kv, ks } = self.soil;
        let (gate, gate_complement, sp) = gate_and_softplus(u);
        let h = self.eps_h * sp;
        let pressure = rho * self.gravity * h;
        let vn = dot(v, n);
        let a = libm::sqrt(vn * vn + self.eps_v * self.eps_v);
        let vt = [v[0] - vn * n[0], v[1] - vn * n[1], v[2] - vn * n[2]];
        let b = libm::sqrt(dot(vt, vt) + self.eps_v * self.eps_v);
        let mag = (kp * pressure + kv * a) * area;
        let dir = [
            vn / a * n[0] + ks * vt[0] / b,
            vn / a * n[1] + ks * vt[1] / b,
            vn / a * n[2] + ks * vt[2] / b,
        ];
        Some(Core {
            gate,
            gate_complement,
            mag,
            dir,
            vn,
            a,
            vt,
            b,
        })
    }
}

/// Rejects non-finite element inputs.
fn check(p: Vec3, v: Vec3, n: Vec3, area: f64) -> Result<(), SoilError> {
    let finite = |x: &Vec3| x.iter().all(|c| c.is_finite());
    if !finite(&p) {
        return Err(SoilError::NonFinite { what: "position" });
    }
    if !finite(&v) {
        return Err(SoilError::NonFinite { what: "velocity" });
    }
    if !finite(&n) {
        return Err(SoilError::NonFinite { what: "normal" });
    }
    if !area.is_finite() {
        return Err(SoilError::NonFinite { what: "area" });
    }
    if area < 0.0 {
        return Err(SoilError::NegativeArea);
    }
    Ok(())
}

/// Overflow guard: finite inputs can still be large enough to overflow.
fn finite_result<'a>(mut values: impl Iterator<Item = &'a f64>) -> Result<(), SoilError> {
    if values.all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(SoilError::NonFinite { what: "result" })
    }
}

/// Depth `d = s(r) - p_z` and its gradient with respect to `p`.
fn depth_and_gradient<S: Surface + ?Sized>(surface: &S, p: Vec3) -> (f64, Vec3) {
    // Plain sqrt rather than hypot: the inputs are checked finite, and an
    // overflow to r = inf only puts the point beyond the last terrain point.
    let r = libm::sqrt(p[0] * p[0] + p[1] * p[1]);
    let (s, slope) = surface.height_slope(r);
    // |p_x / r| <= 1 for any r > 0, so this never blows up near the axis.
    let grad = if r > 0.0 {
        [slope * p[0] / r, slope * p[1] / r, -1.0]
    } else {
        [0.0, 0.0, -1.0]
    };
    (s - p[2], grad)
}

/// `(sigmoid(u), sigmoid(-u), softplus(u))` from one exponential, without
/// overflow for large `|u|`. Deep below the surface (`u > 40`) the gate is 1
/// and the softplus is `u` to the last bit, so no exponential is needed for
/// the value; the complement `e^-u < 5e-18` is returned as 0 there (it only
/// scales `d gate/d d`, whose contribution is then below 1e-13 of the
/// pressure term's).
fn gate_and_softplus(u: f64) -> (f64, f64, f64) {
    if u > GATE_CUTOFF {
        return (1.0, 0.0, u);
    }
    let e = libm::exp(-libm::fabs(u));
    let inv = 1.0 / (1.0 + e);
    let sp = libm::log1p(e) + if u > 0.0 { u } else { 0.0 };
    if u >= 0.0 {
        (inv, e * inv, sp)
    } else {
        (e * inv, inv, sp)
    }
}

fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn scale(a: Vec3, k: f64) -> Vec3 {
    [a[0] * k, a[1] * k, a[2] * k]
}

/// `a b^T`.
fn outer(a: Vec3, b: Vec3) -> Mat3 {
    [scale(b, a[0]), scale(b, a[1]), scale(b, a[2])]
}
