//! Homogeneous self-dual interior point (Mehrotra predictor-corrector), the
//! QP form of Clarabel's algorithm (Goulart and Chen 2024):
//!
//! ```text
//! P y + G'z + q tau = 0,   G y + s = b tau,
//! kappa + q'y + b'z + y'P y / tau = 0,   s o z = 0, tau kappa = 0
//! ```
//!
//! `tau -> 0` with `kappa > 0` yields a certificate: `b'z < 0, G'z = 0`
//! (primal infeasible) or `q'y < 0, P y = 0, G y + s = 0` (dual infeasible).

use super::kkt::{self, dot, max_abs};
use super::workspace::{QpWorkspace, Scaled, EQ, HAS_L, HAS_U, SOFT};
use super::{QpError, QpSettings, QpStatus};

/// Fraction of the distance to the cone boundary taken per step.
const STEP_FRACTION: f64 = 0.99;
/// A step shorter than this counts towards a stall.
const STALL_STEP: f64 = 1e-8;
/// Consecutive short steps before giving up.
const STALL_COUNT: usize = 3;
/// Relaxed tolerance for `AlmostSolved`.
const REDUCED_TOL: f64 = 1e-5;

/// Norms and inner products of the current iterate.
#[derive(Clone, Copy, Debug, Default)]
struct Measures {
    xpx: f64,
    qy: f64,
    bz: f64,
    r1: f64,
    r2: f64,
    px: f64,
    gtz: f64,
    gy: f64,
    gys: f64,
    y: f64,
    z: f64,
    s: f64,
    b: f64,
    q: f64,
}

/// Calls `f(slot_value_of_s, slot_value_of_z)` style loops over every cone
/// slot: `(group, index)` with group 0..5 = u, l, t, xu, xl.
macro_rules! for_cone_slots {
    ($p:expr, |$g:ident, $i:ident| $body:block) => {{
        for $i in 0..$p.m {
            let fl = $p.rflag[$i];
            if fl & HAS_U != 0 {
                let $g = 0usize;
                $body
            }
            if fl & HAS_L != 0 {
                let $g = 1usize;
                $body
            }
            if fl & SOFT != 0 {
                let $g = 2usize;
                $body
            }
        }
        for $i in 0..$p.nf {
            let fl = $p.xflag[$i];
            if fl & HAS_U != 0 {
                let $g = 3usize;
                $body
            }
            if fl & HAS_L != 0 {
                let $g = 4usize;
                $body
            }
        }
    }};
}

/// Reads slot `(group, index)` of a `Slots`.
macro_rules! get {
    ($v:expr, $g:expr, $i:expr) => {
        match $g {
            0 => $v.u[$i],
            1 => $v.l[$i],
            2 => $v.t[$i],
            3 => $v.xu[$i],
            _ => $v.xl[$i],
        }
    };
}

/// Mutable reference to slot `(group, index)`.
macro_rules! at {
    ($v:expr, $g:expr, $i:expr) => {
        match $g {
            0 => &mut $v.u[$i],
            1 => &mut $v.l[$i],
            2 => &mut $v.t[$i],
            3 => &mut $v.xu[$i],
            _ => &mut $v.xl[$i],
        }
    };
}

/// Cold start: the solution of the KKT system with `W = I`, shifted into
/// the cone (Clarabel's symmetric initialisation), `tau = kappa = 1`.
pub(crate) fn init_cold<const N: usize, const M: usize>(ws: &mut QpWorkspace<N, M>) {
    let (p, k, it) = (&ws.p, &mut ws.k, &mut ws.it);
    kkt::set_identity_weights(p, k, &mut it.ds);
    kkt::factor(p, k);
    constant_rhs(p, &mut it.rhs);
    kkt::solve(
        p,
        k,
        &it.rhs,
        &mut it.v,
        &mut it.ir_r,
        &mut it.ir_c,
        kkt::IR_MAX,
    );
    it.s.fill(0.0);
    let mut smin = f64::INFINITY;
    let mut zmin = f64::INFINITY;
    for_cone_slots!(p, |g, i| {
        let z = get!(it.v.z, g, i);
        *at!(it.s, g, i) = -z;
        smin = smin.min(-z);
        zmin = zmin.min(z);
    });
    let sshift = if smin < 1e-4 { 1.0 - smin } else { 0.0 };
    let zshift = if zmin < 1e-4 { 1.0 - zmin } else { 0.0 };
    for_cone_slots!(p, |g, i| {
        *at!(it.s, g, i) += sshift;
        *at!(it.v.z, g, i) += zshift;
    });
    it.tau = 1.0;
    it.kappa = 1.0;
}

/// Warm start from the previous solution held in original units in the
/// workspace: primal point and duals mapped into this problem's scaling,
/// slacks recomputed, then every slack and dual raised to `margin`.
pub(crate) fn init_warm<const N: usize, const M: usize>(ws: &mut QpWorkspace<N, M>, margin: f64) {
    let (p, it) = (&ws.p, &mut ws.it);
    let (wx, wz) = (&ws.wx, &ws.wz);
    let c = p.cost;
    it.v.fill(0.0);
    it.s.fill(0.0);
    for f in 0..p.nf {
        let o = p.free[f];
        it.v.x[f] = wx[o] / p.dcol[f];
        it.v.z.xu[f] = c * p.dcol[f] * wz.xu[o];
        it.v.z.xl[f] = c * p.dcol[f] * wz.xl[o];
        it.s.xu[f] = p.b.xu[f] - it.v.x[f];
        it.s.xl[f] = p.b.xl[f] + it.v.x[f];
    }
    for i in 0..p.m {
        let fl = p.rflag[i];
        if fl == 0 {
            continue;
        }
        let ax = dot(&p.a[i][..p.nf], &it.v.x[..p.nf]);
        let e = p.erow[i];
        let mut t = 0.0;
        if fl & SOFT != 0 {
            if fl & HAS_U != 0 {
                t = f64::max(t, ax - p.b.u[i]);
            }
            if fl & HAS_L != 0 {
                t = f64::max(t, -ax - p.b.l[i]);
            }
            it.v.t[i] = t;
            it.s.t[i] = t;
        }
        it.v.z.u[i] = c * wz.u[i] / e;
        it.v.z.l[i] = c * wz.l[i] / e;
        it.s.u[i] = p.b.u[i] - (ax - t);
        it.s.l[i] = p.b.l[i] + ax + t;
        if fl & SOFT != 0 {
            it.v.z.t[i] = p.w[i] - it.v.z.u[i] - it.v.z.l[i];
        }
        if fl & HAS_L == 0 {
            it.s.l[i] = 0.0;
            it.v.z.l[i] = 0.0;
        }
        if fl & HAS_U == 0 {
            it.s.u[i] = 0.0;
            if fl & EQ == 0 {
                it.v.z.u[i] = 0.0;
            }
        }
    }
    let mut mu = 0.0;
    for_cone_slots!(p, |g, i| {
        let s = get!(it.s, g, i).max(margin);
        let z = get!(it.v.z, g, i).max(margin);
        *at!(it.s, g, i) = s;
        *at!(it.v.z, g, i) = z;
        mu += s * z;
    });
    it.tau = 1.0;
    it.kappa = if p.ncone > 0 {
        (mu / p.ncone as f64).max(margin * margin)
    } else {
        margin
    };
}

/// Right-hand side `(-q, -w, b)` of the constant system.
fn constant_rhs<const N: usize, const M: usize>(
    p: &Scaled<N, M>,
    rhs: &mut super::workspace::KVec<N, M>,
) {
    rhs.fill(0.0);
    for j in 0..p.nf {
        rhs.x[j] = -p.q[j];
        if p.xflag[j] & HAS_U != 0 {
            rhs.z.xu[j] = p.b.xu[j];
        }
        if p.xflag[j] & HAS_L != 0 {
            rhs.z.xl[j] = p.b.xl[j];
        }
    }
    for i in 0..p.m {
        let fl = p.rflag[i];
        if fl & SOFT != 0 {
            rhs.t[i] = -p.w[i];
        }
        if fl & (HAS_U | EQ) != 0 {
            rhs.z.u[i] = p.b.u[i];
        }
        if fl & HAS_L != 0 {
            rhs.z.l[i] = p.b.l[i];
        }
    }
}

/// Residuals `r1`, `r2`, `r3` into `it.res` / `it.r3`, plus the measures.
fn residuals<const N: usize, const M: usize>(ws: &mut QpWorkspace<N, M>) -> Measures {
    let (p, it) = (&ws.p, &mut ws.it);
    let nf = p.nf;
    let tau = it.tau;
    let mut ms = Measures::default();
    for j in 0..nf {
        it.px[j] = dot(&p.h[j][..nf], &it.v.x[..nf]);
        ms.px = max_abs(ms.px, it.px[j]);
        ms.y = max_abs(ms.y, it.v.x[j]);
        ms.q = max_abs(ms.q, p.q[j]);
        it.res.x[j] = it.v.z.xu[j] - it.v.z.xl[j];
    }
    ms.xpx = dot(&it.px[..nf], &it.v.x[..nf]);
    ms.qy = dot(&p.q[..nf], &it.v.x[..nf]);
    for i in 0..p.m {
        let fl = p.rflag[i];
        it.res.t[i] = 0.0;
        it.res.z.u[i] = 0.0;
        it.res.z.l[i] = 0.0;
        it.res.z.t[i] = 0.0;
        if fl == 0 {
            continue;
        }
        let zi = it.v.z.u[i] - it.v.z.l[i];
        if zi != 0.0 {
            for (r, a) in it.res.x[..nf].iter_mut().zip(&p.a[i][..nf]) {
                *r += zi * a;
            }
        }
        let ax = dot(&p.a[i][..nf], &it.v.x[..nf]);
        it.ax[i] = ax;
        let mut t = 0.0;
        if fl & SOFT != 0 {
            t = it.v.t[i];
            let gt = -(it.v.z.u[i] + it.v.z.l[i] + it.v.z.t[i]);
            ms.gtz = max_abs(ms.gtz, gt);
            it.res.t[i] = gt + p.w[i] * tau;
            ms.qy += p.w[i] * t;
            ms.q = ms.q.max(p.w[i]);
            ms.y = max_abs(ms.y, t);
            ms.gy = max_abs(ms.gy, t);
            ms.gys = max_abs(ms.gys, it.s.t[i] - t);
            it.res.z.t[i] = -t + it.s.t[i];
        }
        if fl & (HAS_U | EQ) != 0 {
            let gy = ax - t;
            ms.gy = max_abs(ms.gy, gy);
            ms.gys = max_abs(ms.gys, gy + it.s.u[i]);
            it.res.z.u[i] = gy + it.s.u[i] - p.b.u[i] * tau;
            ms.bz += p.b.u[i] * it.v.z.u[i];
            ms.b = max_abs(ms.b, p.b.u[i]);
        }
        if fl & HAS_L != 0 {
            let gy = -ax - t;
            ms.gy = max_abs(ms.gy, gy);
            ms.gys = max_abs(ms.gys, gy + it.s.l[i]);
            it.res.z.l[i] = gy + it.s.l[i] - p.b.l[i] * tau;
            ms.bz += p.b.l[i] * it.v.z.l[i];
            ms.b = max_abs(ms.b, p.b.l[i]);
        }
    }
    for j in 0..nf {
        let fl = p.xflag[j];
        let x = it.v.x[j];
        it.res.z.xu[j] = 0.0;
        it.res.z.xl[j] = 0.0;
        if fl & HAS_U != 0 {
            ms.gys = max_abs(ms.gys, x + it.s.xu[j]);
            it.res.z.xu[j] = x + it.s.xu[j] - p.b.xu[j] * tau;
            ms.bz += p.b.xu[j] * it.v.z.xu[j];
            ms.b = max_abs(ms.b, p.b.xu[j]);
        }
        if fl & HAS_L != 0 {
            ms.gys = max_abs(ms.gys, -x + it.s.xl[j]);
            it.res.z.xl[j] = -x + it.s.xl[j] - p.b.xl[j] * tau;
            ms.bz += p.b.xl[j] * it.v.z.xl[j];
            ms.b = max_abs(ms.b, p.b.xl[j]);
        }
        if fl != 0 {
            ms.gy = max_abs(ms.gy, x);
        }
    }
    for j in 0..nf {
        ms.gtz = max_abs(ms.gtz, it.res.x[j]);
        it.res.x[j] += it.px[j] + p.q[j] * tau;
        ms.r1 = max_abs(ms.r1, it.res.x[j]);
    }
    for i in 0..p.m {
        ms.r1 = max_abs(ms.r1, it.res.t[i]);
        ms.r2 = max_abs(
            max_abs(max_abs(ms.r2, it.res.z.u[i]), it.res.z.l[i]),
            it.res.z.t[i],
        );
    }
    for j in 0..nf {
        ms.r2 = max_abs(max_abs(ms.r2, it.res.z.xu[j]), it.res.z.xl[j]);
    }
    for_cone_slots!(p, |g, i| {
        ms.s = ms.s.max(get!(it.s, g, i));
        ms.z = ms.z.max(get!(it.v.z, g, i));
    });
    for i in 0..p.m {
        if p.rflag[i] & EQ != 0 {
            ms.z = max_abs(ms.z, it.v.z.u[i]);
        }
    }
    it.r3 = it.kappa + ms.qy + ms.bz + ms.xpx / tau;
    ms
}

/// Convergence and infeasibility tests on the current iterate.
fn verdict(
    tau: f64,
    kappa: f64,
    ms: &Measures,
    tol_feas: f64,
    tol_gap: f64,
    tol_inf: f64,
) -> Option<QpStatus> {
    let pres = ms.r2 / tau;
    let dres = ms.r1 / tau;
    let pscale = 1.0 + ms.b.max(ms.gy / tau).max(ms.s / tau);
    let dscale = 1.0 + ms.q.max(ms.px / tau).max(ms.gtz / tau);
    let pobj = (0.5 * ms.xpx / tau + ms.qy) / tau;
    let dobj = (-0.5 * ms.xpx / tau - ms.bz) / tau;
    let gap_abs = libm::fabs(pobj - dobj);
    let gap_rel = gap_abs / libm::fabs(pobj).min(libm::fabs(dobj)).max(1.0);
    if kappa <= tau
        && pres <= tol_feas * pscale
        && dres <= tol_feas * dscale
        && (gap_abs <= tol_gap || gap_rel <= tol_gap)
    {
        return Some(QpStatus::Solved);
    }
    // Certificates, normalised to unit size so that the tests are invariant
    // to the embedding's scale (the iterates of an infeasible problem may
    // grow instead of tau shrinking): z / |z| with b'z < 0 and G'z = 0, or
    // y / |y| with q'y < 0, P y = 0 and G y + s = 0. Sound without a gate
    // on kappa / tau: for a feasible problem with a point x0,
    // b'z >= -|x0|_1 |G'z|_inf, so a false verdict needs |x0|_1 >= 1 / tol.
    // Such far-away feasible sets exist in valid data (bounds of 1e19), so
    // the embedding must also say so: kappa / tau > 10.
    if kappa > 10.0 * tau {
        let ti = tol_inf;
        if ms.z > 0.0 {
            let bz = ms.bz / ms.z;
            if bz < -ti && ms.gtz / ms.z <= -ti * bz {
                return Some(QpStatus::PrimalInfeasible);
            }
        }
        if ms.y > 0.0 {
            let qy = ms.qy / ms.y;
            if qy < -ti && ms.px / ms.y <= -ti * qy && ms.gys / ms.y <= -ti * qy {
                return Some(QpStatus::DualInfeasible);
            }
        }
    }
    None
}

/// One Newton direction for the given centring: `eta` scales the residuals,
/// the complementarity target is `-s z - corr_weight ds_aff dz_aff + sigma_mu`.
fn direction<const N: usize, const M: usize>(
    ws: &mut QpWorkspace<N, M>,
    eta: f64,
    corr_weight: f64,
    sigma_mu: f64,
    quad2: f64,
) -> Result<bool, QpError> {
    let (p, k, it) = (&ws.p, &ws.k, &mut ws.it);
    let nf = p.nf;
    let (tau, kappa) = (it.tau, it.kappa);
    // rho_y = -eta r1, rho_z = -eta r2 - rhs_s / z.
    for j in 0..nf {
        it.rhs.x[j] = -eta * it.res.x[j];
    }
    for i in 0..p.m {
        it.rhs.t[i] = -eta * it.res.t[i];
        it.rhs.z.u[i] = -eta * it.res.z.u[i];
        it.rhs.z.l[i] = -eta * it.res.z.l[i];
        it.rhs.z.t[i] = -eta * it.res.z.t[i];
    }
    for j in 0..nf {
        it.rhs.z.xu[j] = -eta * it.res.z.xu[j];
        it.rhs.z.xl[j] = -eta * it.res.z.xl[j];
    }
    for_cone_slots!(p, |g, i| {
        let s = get!(it.s, g, i);
        let z = get!(it.v.z, g, i);
        let rs = -s * z - corr_weight * get!(it.corr, g, i) + sigma_mu;
        *at!(it.rhs.z, g, i) -= rs / z;
    });
    let refine = if corr_weight == 0.0 { 0 } else { kkt::IR_MAX };
    kkt::solve(
        p,
        k,
        &it.rhs,
        &mut it.sol,
        &mut it.ir_r,
        &mut it.ir_c,
        refine,
    );
    let rk = -tau * kappa - corr_weight * it.dtau * it.dkappa + sigma_mu;
    // dtau from the third block row.
    let mut num = -eta * it.r3 - rk / tau;
    for j in 0..nf {
        num -= (p.q[j] + 2.0 * it.px[j] / tau) * it.sol.x[j];
    }
    for i in 0..p.m {
        let fl = p.rflag[i];
        if fl & SOFT != 0 {
            num -= p.w[i] * it.sol.t[i];
        }
        if fl & (HAS_U | EQ) != 0 {
            num -= p.b.u[i] * it.sol.z.u[i];
        }
        if fl & HAS_L != 0 {
            num -= p.b.l[i] * it.sol.z.l[i];
        }
    }
    for j in 0..nf {
        num -= p.b.xu[j] * it.sol.z.xu[j] + p.b.xl[j] * it.sol.z.xl[j];
    }
    let den = quad2 - kappa / tau;
    let dtau = num / den;
    if !dtau.is_finite() {
        // The embedding's tau row is singular here: no usable direction.
        return Ok(false);
    }
    it.dv.fill(0.0);
    it.ds.fill(0.0);
    for j in 0..nf {
        it.dv.x[j] = it.sol.x[j] + dtau * it.c2.x[j];
        it.dv.z.xu[j] = it.sol.z.xu[j] + dtau * it.c2.z.xu[j];
        it.dv.z.xl[j] = it.sol.z.xl[j] + dtau * it.c2.z.xl[j];
    }
    for i in 0..p.m {
        it.dv.t[i] = it.sol.t[i] + dtau * it.c2.t[i];
        it.dv.z.u[i] = it.sol.z.u[i] + dtau * it.c2.z.u[i];
        it.dv.z.l[i] = it.sol.z.l[i] + dtau * it.c2.z.l[i];
        it.dv.z.t[i] = it.sol.z.t[i] + dtau * it.c2.z.t[i];
    }
    for_cone_slots!(p, |g, i| {
        let s = get!(it.s, g, i);
        let z = get!(it.v.z, g, i);
        let rs = -s * z - corr_weight * get!(it.corr, g, i) + sigma_mu;
        *at!(it.ds, g, i) = (rs - s * get!(it.dv.z, g, i)) / z;
    });
    it.dtau = dtau;
    it.dkappa = (rk - kappa * dtau) / tau;
    Ok(true)
}

/// Largest step in `(0, 1]` keeping `s, z, tau, kappa` non-negative.
fn step_length<const N: usize, const M: usize>(ws: &QpWorkspace<N, M>) -> f64 {
    let (p, it) = (&ws.p, &ws.it);
    let mut a: f64 = 1.0;
    let mut lim = |v: f64, dv: f64| {
        if dv < 0.0 {
            a = a.min(-v / dv);
        }
    };
    lim(it.tau, it.dtau);
    lim(it.kappa, it.dkappa);
    for_cone_slots!(p, |g, i| {
        lim(get!(it.s, g, i), get!(it.ds, g, i));
        lim(get!(it.v.z, g, i), get!(it.dv.z, g, i));
    });
    a.max(0.0)
}

/// Runs the interior point from the initialised iterate. Returns the
/// verdict and the number of iterations (Newton steps taken).
pub(crate) fn run<const N: usize, const M: usize>(
    ws: &mut QpWorkspace<N, M>,
    st: &QpSettings,
) -> Result<(QpStatus, usize), QpError> {
    let mut short_steps = 0;
    let mut iter = 0;
    loop {
        let ms = residuals(ws);
        let all = ms.r1 + ms.r2 + ws.it.r3 + ms.xpx + ws.it.tau + ws.it.kappa + ms.bz;
        if !all.is_finite() || ws.it.tau.is_nan() || ws.it.tau <= 0.0 {
            return Err(QpError::NumericalFailure);
        }
        let (tau, kappa) = (ws.it.tau, ws.it.kappa);
        let (tf, tg, ti) = (
            st.feasibility_tolerance,
            st.gap_tolerance,
            st.infeasibility_tolerance,
        );
        if let Some(v) = verdict(tau, kappa, &ms, tf, tg, ti) {
            return Ok((v, iter));
        }
        if iter >= st.max_iterations || short_steps >= STALL_COUNT {
            let red = REDUCED_TOL;
            let status = match verdict(tau, kappa, &ms, red, red, red) {
                Some(QpStatus::Solved) => QpStatus::AlmostSolved,
                Some(v) => v,
                _ if iter >= st.max_iterations => QpStatus::IterationLimit,
                _ => QpStatus::Stalled,
            };
            return Ok((status, iter));
        }
        iter += 1;
        {
            let (p, k, it) = (&ws.p, &mut ws.k, &mut ws.it);
            kkt::set_weights(p, k, &it.s, &it.v.z);
            kkt::factor(p, k);
            constant_rhs(p, &mut it.rhs);
            kkt::solve(
                p,
                k,
                &it.rhs,
                &mut it.c2,
                &mut it.ir_r,
                &mut it.ir_c,
                kkt::IR_MAX,
            );
        }
        let quad2 = tau_curvature(ws);
        let mut mu = 0.0;
        {
            let (p, it) = (&ws.p, &mut ws.it);
            for_cone_slots!(p, |g, i| {
                mu += get!(it.s, g, i) * get!(it.v.z, g, i);
            });
            mu = (mu + it.tau * it.kappa) / (p.ncone as f64 + 1.0);
            it.corr.fill(0.0);
            it.dtau = 0.0;
            it.dkappa = 0.0;
        }
        // Predictor. Without a usable direction, stop as a stall (the
        // relaxed tests still run on the current iterate).
        if !direction(ws, 1.0, 0.0, 0.0, quad2)? {
            short_steps = STALL_COUNT;
            continue;
        }
        let a_aff = step_length(ws);
        let sigma = {
            let s = 1.0 - a_aff;
            (s * s * s).clamp(0.0, 1.0)
        };
        {
            let (p, it) = (&ws.p, &mut ws.it);
            for_cone_slots!(p, |g, i| {
                *at!(it.corr, g, i) = get!(it.ds, g, i) * get!(it.dv.z, g, i);
            });
        }
        // Corrector.
        if !direction(ws, 1.0 - sigma, 1.0, sigma * mu, quad2)? {
            short_steps = STALL_COUNT;
            continue;
        }
        let alpha = STEP_FRACTION * step_length(ws);
        if alpha < STALL_STEP {
            short_steps += 1;
        } else {
            short_steps = 0;
        }
        let (p, it) = (&ws.p, &mut ws.it);
        for j in 0..p.nf {
            it.v.x[j] += alpha * it.dv.x[j];
        }
        for i in 0..p.m {
            it.v.t[i] += alpha * it.dv.t[i];
            if p.rflag[i] & EQ != 0 {
                it.v.z.u[i] += alpha * it.dv.z.u[i];
            }
        }
        for_cone_slots!(p, |g, i| {
            *at!(it.s, g, i) += alpha * get!(it.ds, g, i);
            *at!(it.v.z, g, i) += alpha * get!(it.dv.z, g, i);
        });
        it.tau += alpha * it.dtau;
        it.kappa += alpha * it.dkappa;
        rescale(ws);
    }
}

/// The embedding is homogeneous: `(y, z, s, tau, kappa)` and `c (y, z, s,
/// tau, kappa)` are the same point. Keeps the iterate of order one so that
/// an infeasible problem's growing iterate cannot overflow.
fn rescale<const N: usize, const M: usize>(ws: &mut QpWorkspace<N, M>) {
    let (p, it) = (&ws.p, &mut ws.it);
    let mut big = it.tau.max(it.kappa);
    for j in 0..p.nf {
        big = big.max(libm::fabs(it.v.x[j]));
    }
    for i in 0..p.m {
        big = big.max(libm::fabs(it.v.t[i])).max(libm::fabs(it.v.z.u[i]));
    }
    for_cone_slots!(p, |g, i| {
        big = big.max(get!(it.s, g, i)).max(get!(it.v.z, g, i));
    });
    if !(big > 1e6 && big.is_finite()) {
        return;
    }
    let c = 1.0 / big;
    for j in 0..p.nf {
        it.v.x[j] *= c;
    }
    for i in 0..p.m {
        it.v.t[i] *= c;
        if p.rflag[i] & EQ != 0 {
            it.v.z.u[i] *= c;
        }
    }
    for_cone_slots!(p, |g, i| {
        *at!(it.s, g, i) *= c;
        *at!(it.v.z, g, i) *= c;
    });
    it.tau *= c;
    it.kappa *= c;
}

/// The `dtau` equation's coefficient without its `-kappa / tau` term:
/// `(q + 2 P y / tau)' u2 + b' v2 - y'P y / tau^2`, as the computed constant
/// solution gives it (consistent with the other solves even where the
/// regularisation makes them inexact). Falls back on the form that is
/// negative by construction, `-(u2 - y/tau)' P (u2 - y/tau) - v2' W v2`,
/// should rounding make the first non-negative.
fn tau_curvature<const N: usize, const M: usize>(ws: &mut QpWorkspace<N, M>) -> f64 {
    let (p, k, it) = (&ws.p, &ws.k, &mut ws.it);
    let nf = p.nf;
    let tau = it.tau;
    let mut direct = 0.0;
    let mut xpx = 0.0;
    for j in 0..nf {
        direct += (p.q[j] + 2.0 * it.px[j] / tau) * it.c2.x[j];
        direct += p.b.xu[j] * it.c2.z.xu[j] + p.b.xl[j] * it.c2.z.xl[j];
        xpx += it.px[j] * it.v.x[j];
    }
    for i in 0..p.m {
        let fl = p.rflag[i];
        if fl & SOFT != 0 {
            direct += p.w[i] * it.c2.t[i];
        }
        if fl & (HAS_U | EQ) != 0 {
            direct += p.b.u[i] * it.c2.z.u[i];
        }
        if fl & HAS_L != 0 {
            direct += p.b.l[i] * it.c2.z.l[i];
        }
    }
    direct -= xpx / (tau * tau);
    if direct < 0.0 && direct.is_finite() {
        return direct;
    }
    // Reuse ir_c.x as the difference vector.
    for j in 0..nf {
        it.ir_c.x[j] = it.c2.x[j] - it.v.x[j] / tau;
    }
    let mut q = 0.0;
    for j in 0..nf {
        q += it.ir_c.x[j] * dot(&p.h[j][..nf], &it.ir_c.x[..nf]);
    }
    let mut w = 0.0;
    for_cone_slots!(p, |g, i| {
        let v = get!(it.c2.z, g, i);
        w += get!(k.w, g, i) * v * v;
    });
    -(q.max(0.0) + w)
}
