//! Input validation, elimination of pinned variables and Ruiz equilibration.
//!
//! After [`load`] the workspace holds the reduced, scaled problem
//! `min 0.5 y'Py + q'y  s.t.  G y + s = b, s in K` over `y = (x_free, t)`
//! (see the module doc of [`super`]); nothing of the caller's problem is
//! read again until the objective is evaluated in original units.

use super::kkt::max_abs;
use super::problem::{dist, QpProblem, INFINITY_BOUND};
use super::workspace::{QpWorkspace, EQ, HAS_L, HAS_U, SOFT};
use super::{QpError, QpSettings};

/// Scaling factors are clamped to this range per Ruiz pass (as OSQP does).
const SCALE_MIN: f64 = 1e-4;
const SCALE_MAX: f64 = 1e4;

fn finite(v: f64) -> bool {
    v.is_finite()
}

/// Checks sizes, finiteness, bound order and penalties, in this order.
pub(crate) fn validate<const N: usize, const M: usize>(p: &QpProblem<N, M>) -> Result<(), QpError> {
    let (n, m) = (p.n, p.m);
    if n > N {
        return Err(QpError::DimensionTooLarge {
            what: "n",
            value: n,
            capacity: N,
        });
    }
    if m > M {
        return Err(QpError::DimensionTooLarge {
            what: "m",
            value: m,
            capacity: M,
        });
    }
    for i in 0..n {
        for j in 0..n {
            if !finite(p.hessian[i][j]) {
                return Err(QpError::NonFinite {
                    what: "hessian",
                    index: i * n + j,
                });
            }
        }
        if !finite(p.gradient[i]) {
            return Err(QpError::NonFinite {
                what: "gradient",
                index: i,
            });
        }
    }
    for i in 0..m {
        for j in 0..n {
            if !finite(p.rows[i][j]) {
                return Err(QpError::NonFinite {
                    what: "rows",
                    index: i * n + j,
                });
            }
        }
        let w = p.row_penalty[i];
        if !finite(w) {
            return Err(QpError::NonFinite {
                what: "row_penalty",
                index: i,
            });
        }
        if w < 0.0 {
            return Err(QpError::NegativePenalty { index: i });
        }
        check_interval("row_lower", "row_upper", p.row_lower[i], p.row_upper[i], i)?;
    }
    for j in 0..n {
        check_interval("x_lower", "x_upper", p.x_lower[j], p.x_upper[j], j)?;
    }
    Ok(())
}

fn check_interval(
    lo_name: &'static str,
    hi_name: &'static str,
    lo: f64,
    hi: f64,
    index: usize,
) -> Result<(), QpError> {
    if lo.is_nan() {
        return Err(QpError::NonFinite {
            what: lo_name,
            index,
        });
    }
    if hi.is_nan() {
        return Err(QpError::NonFinite {
            what: hi_name,
            index,
        });
    }
    if lo >= INFINITY_BOUND || hi <= -INFINITY_BOUND || lo > hi {
        return Err(QpError::InconsistentBounds {
            what: lo_name,
            index,
        });
    }
    Ok(())
}

/// What [`load`] found before any iteration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Presolve {
    /// The reduced, scaled problem is in the workspace.
    Ready,
    /// A hard row with no free variable in it (every coefficient zero, or
    /// on pinned variables only) lies outside its bounds by more than
    /// [`QpSettings::feasibility_tolerance`] relative to its value: no
    /// point satisfies it.
    Infeasible,
}

/// Validates `p` and writes the reduced, scaled problem into `ws.p`.
///
/// A hard row with no free variable in it is a constant: satisfied or not
/// whatever the interior point does. One that is violated has no slack
/// the interior point could keep positive (its multiplier grows without
/// bound while `tau` shrinks), so it is settled here: beyond the
/// tolerance the problem is infeasible, within it the row is dropped as
/// met. A satisfied one is kept as it is.
pub(crate) fn load<const N: usize, const M: usize>(
    p: &QpProblem<N, M>,
    ws: &mut QpWorkspace<N, M>,
    st: &QpSettings,
) -> Result<Presolve, QpError> {
    validate(p)?;
    let (n, m) = (p.n, p.m);
    let sp = &mut ws.p;
    sp.n = n;
    sp.m = m;
    // Pinned variables are substituted; the rest are compacted.
    let mut nf = 0;
    for j in 0..n {
        if p.x_upper[j] - p.x_lower[j] > 0.0 {
            sp.free[nf] = j;
            nf += 1;
        }
    }
    sp.nf = nf;
    let mut verdict = Presolve::Ready;
    for (fi, &oi) in sp.free[..nf].iter().enumerate() {
        let mut qi = p.gradient[oi];
        for j in 0..n {
            if p.x_upper[j] - p.x_lower[j] <= 0.0 {
                qi += 0.5 * (p.hessian[oi][j] + p.hessian[j][oi]) * p.x_lower[j];
            }
        }
        sp.q[fi] = qi;
        for (fk, &ok) in sp.free[..nf].iter().enumerate() {
            sp.h[fi][fk] = 0.5 * (p.hessian[oi][ok] + p.hessian[ok][oi]);
        }
        sp.dcol[fi] = 1.0;
        let (lo, hi) = (p.x_lower[oi], p.x_upper[oi]);
        let mut fl = 0;
        sp.b.xu[fi] = 0.0;
        sp.b.xl[fi] = 0.0;
        if hi < INFINITY_BOUND {
            fl |= HAS_U;
            sp.b.xu[fi] = hi;
        }
        if lo > -INFINITY_BOUND {
            fl |= HAS_L;
            sp.b.xl[fi] = -lo;
        }
        sp.xflag[fi] = fl;
    }
    for i in 0..m {
        let mut shift = 0.0;
        for j in 0..n {
            if p.x_upper[j] - p.x_lower[j] <= 0.0 {
                shift += p.rows[i][j] * p.x_lower[j];
            }
        }
        for (fk, &ok) in sp.free[..nf].iter().enumerate() {
            sp.a[i][fk] = p.rows[i][ok];
        }
        let (lo, hi, w) = (p.row_lower[i], p.row_upper[i], p.row_penalty[i]);
        let mut fl = 0;
        sp.b.u[i] = 0.0;
        sp.b.l[i] = 0.0;
        sp.b.t[i] = 0.0;
        if w == 0.0 && lo == hi {
            fl = EQ;
            sp.b.u[i] = hi - shift;
        } else {
            if hi < INFINITY_BOUND {
                fl |= HAS_U;
                sp.b.u[i] = hi - shift;
            }
            if lo > -INFINITY_BOUND {
                fl |= HAS_L;
                sp.b.l[i] = -(lo - shift);
            }
            if fl != 0 && w > 0.0 {
                fl |= SOFT;
            }
        }
        if w == 0.0 && sp.a[i][..nf].iter().all(|&a| a == 0.0) {
            let off = if fl == EQ {
                libm::fabs(shift - hi)
            } else {
                dist(shift, lo, hi)
            };
            if off > st.feasibility_tolerance * (1.0 + libm::fabs(shift)) {
                verdict = Presolve::Infeasible;
            } else if off > 0.0 {
                fl = 0;
                sp.b.u[i] = 0.0;
                sp.b.l[i] = 0.0;
            }
        }
        sp.rflag[i] = fl;
        sp.w[i] = if fl & SOFT != 0 { w } else { 0.0 };
        sp.erow[i] = 1.0;
    }
    equilibrate(ws, st.scaling_iterations);
    let sp = &mut ws.p;
    let mut ncone = 0;
    for i in 0..m {
        let fl = sp.rflag[i];
        ncone += usize::from(fl & HAS_U != 0) + usize::from(fl & HAS_L != 0);
        ncone += usize::from(fl & SOFT != 0);
    }
    for j in 0..nf {
        ncone += usize::from(sp.xflag[j] & HAS_U != 0) + usize::from(sp.xflag[j] & HAS_L != 0);
    }
    sp.ncone = ncone;
    Ok(verdict)
}

/// Ruiz equilibration of `[H A'; A 0]` on the free variables, then a cost
/// scaling so that the Hessian and gradient are of order one. Applies the
/// scaling to every slot right-hand side and penalty.
fn equilibrate<const N: usize, const M: usize>(ws: &mut QpWorkspace<N, M>, passes: usize) {
    let sp = &mut ws.p;
    let (nf, m) = (sp.nf, sp.m);
    for _ in 0..passes {
        // Scratch: the Cholesky buffer's first row for the column factors,
        // the normal-matrix weights for the row factors (both are written
        // again before the interior point reads them).
        let delta = &mut ws.k.u[0];
        let row_factor = &mut ws.k.erw;
        // Column maxima (H is symmetric: its row maxima), and the row
        // maxima of A in the same sweep: both are of the matrix as this
        // pass found it.
        for j in 0..nf {
            delta[j] = sp.h[j][..nf].iter().fold(0.0, |c, v| max_abs(c, *v));
        }
        for i in 0..m {
            if sp.rflag[i] == 0 {
                continue;
            }
            let mut rm: f64 = 0.0;
            for (d, a) in delta[..nf].iter_mut().zip(&sp.a[i][..nf]) {
                *d = max_abs(*d, *a);
                rm = max_abs(rm, *a);
            }
            row_factor[i] = factor(rm);
        }
        for d in delta[..nf].iter_mut() {
            *d = factor(*d);
        }
        for i in 0..m {
            if sp.rflag[i] == 0 {
                continue;
            }
            let e = row_factor[i];
            sp.erow[i] *= e;
            for (a, d) in sp.a[i][..nf].iter_mut().zip(&delta[..nf]) {
                *a *= e * d;
            }
        }
        for j in 0..nf {
            sp.dcol[j] *= delta[j];
            for k in 0..nf {
                sp.h[j][k] *= delta[j] * delta[k];
            }
        }
    }
    // Cost scaling from the scaled Hessian's mean column norm and gradient.
    let mut hmean = 0.0;
    let mut qmax: f64 = 0.0;
    for j in 0..nf {
        let mut cm: f64 = 0.0;
        for k in 0..nf {
            cm = max_abs(cm, sp.h[j][k]);
        }
        hmean += cm;
        qmax = max_abs(qmax, sp.q[j] * sp.dcol[j]);
    }
    if nf > 0 {
        hmean /= nf as f64;
    }
    let mut c = 1.0;
    let ref_scale = hmean.max(qmax);
    if ref_scale > 0.0 && ref_scale.is_finite() {
        c = (1.0 / ref_scale).clamp(SCALE_MIN, SCALE_MAX);
    }
    sp.cost = c;
    for j in 0..nf {
        let d = sp.dcol[j];
        sp.q[j] *= c * d;
        for k in 0..nf {
            sp.h[j][k] *= c;
        }
        sp.b.xu[j] /= d;
        sp.b.xl[j] /= d;
    }
    for i in 0..m {
        let e = sp.erow[i];
        sp.b.u[i] *= e;
        sp.b.l[i] *= e;
        sp.w[i] *= c / e;
    }
}

/// Ruiz factor `1 / sqrt(max)` clamped, or 1 for an empty column or row.
fn factor(max: f64) -> f64 {
    if max > 0.0 && max.is_finite() {
        (1.0 / libm::sqrt(max)).clamp(SCALE_MIN, SCALE_MAX)
    } else {
        1.0
    }
}
