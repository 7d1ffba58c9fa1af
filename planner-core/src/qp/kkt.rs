//! The reduced KKT system of one interior-point iteration.
//!
//! `K = [P G'; G -W]` over `(y, z)` with `y = (x, t)`. The duals are
//! eliminated with the regularised `D = (W + delta)^-1` and the elastic
//! variables `t` (diagonal block) by a Schur complement, leaving the dense
//! normal matrix
//!
//! `H + eps I + sum_i e_i a_i a_i' + diag(d_xu + d_xl)`,
//! `e_i = d_u + d_l` (hard), `1/delta` (equality),
//! `((d_u + d_l) d_t + 4 d_u d_l) / (d_u + d_l + d_t)` (soft),
//!
//! factorised by Cholesky (pivots below `1e-13` raised to `2e-7`, as
//! Clarabel's dynamic regularisation). The solution is refined against the
//! unregularised `K` (iterative refinement), so `eps` and `delta` do not
//! bias the result.

use super::workspace::{KVec, Kkt, QpWorkspace, Scaled, Slots, EQ, HAS_L, HAS_U, SOFT};
use super::QpError;

/// Static regularisation of the Hessian block and the slot block.
const EPS_P: f64 = 1e-9;
const DELTA_W: f64 = 1e-9;
/// Dynamic regularisation: pivots below `PIVOT_MIN` become `PIVOT_BUMP`.
const PIVOT_MIN: f64 = 1e-13;
const PIVOT_BUMP: f64 = 2e-7;
/// Iterative refinement: relative tolerance, step cap, stall ratio.
const IR_TOL: f64 = 1e-10;
pub(crate) const IR_MAX: usize = 8;

/// Checks that the scaled Hessian is positive semi-definite by a Cholesky
/// factorisation of `H + 1e-9 max(diag H) I` (into the factor buffer).
pub(crate) fn check_convex<const N: usize, const M: usize>(
    ws: &mut QpWorkspace<N, M>,
) -> Result<(), QpError> {
    let nf = ws.p.nf;
    let mut dmax: f64 = 0.0;
    for j in 0..nf {
        dmax = dmax.max(ws.p.h[j][j]);
    }
    let shift = 1e-9 * dmax.max(1e-30);
    let u = &mut ws.k.u;
    for j in 0..nf {
        for k in j..nf {
            u[j][k] = ws.p.h[j][k];
        }
        u[j][j] += shift;
    }
    for j in 0..nf {
        let piv = u[j][j];
        if piv.is_nan() || piv <= 0.0 {
            let index = ws.p.free[j];
            return Err(QpError::NotConvex { index });
        }
        let r = libm::sqrt(piv);
        u[j][j] = r;
        for k in j + 1..nf {
            u[j][k] /= r;
        }
        let (head, tail) = u.split_at_mut(j + 1);
        let uj = &head[j];
        for (ii, row) in tail[..nf - j - 1].iter_mut().enumerate() {
            let i = j + 1 + ii;
            let f = uj[i];
            for k in i..nf {
                row[k] -= f * uj[k];
            }
        }
    }
    Ok(())
}

/// Sets `W = s / z` (0 for equalities), `D = 1 / (W + delta)` and the
/// per-row elimination weights from the current slacks and duals.
pub(crate) fn set_weights<const N: usize, const M: usize>(
    p: &Scaled<N, M>,
    k: &mut Kkt<N, M>,
    s: &Slots<N, M>,
    z: &Slots<N, M>,
) {
    for i in 0..p.m {
        let fl = p.rflag[i];
        let (mut du, mut dl, mut dt) = (0.0, 0.0, 0.0);
        k.w.u[i] = 0.0;
        k.w.l[i] = 0.0;
        k.w.t[i] = 0.0;
        if fl & EQ != 0 {
            du = 1.0 / DELTA_W;
        }
        if fl & HAS_U != 0 {
            k.w.u[i] = s.u[i] / z.u[i];
            du = 1.0 / (k.w.u[i] + DELTA_W);
        }
        if fl & HAS_L != 0 {
            k.w.l[i] = s.l[i] / z.l[i];
            dl = 1.0 / (k.w.l[i] + DELTA_W);
        }
        if fl & SOFT != 0 {
            k.w.t[i] = s.t[i] / z.t[i];
            dt = 1.0 / (k.w.t[i] + DELTA_W);
            let htt = du + dl + dt;
            k.htt[i] = htt;
            k.cpl[i] = dl - du;
            k.erw[i] = ((du + dl) * dt + 4.0 * du * dl) / htt;
        } else {
            k.htt[i] = 1.0;
            k.cpl[i] = 0.0;
            k.erw[i] = du + dl;
        }
        k.d.u[i] = du;
        k.d.l[i] = dl;
        k.d.t[i] = dt;
    }
    for j in 0..p.nf {
        let fl = p.xflag[j];
        k.w.xu[j] = 0.0;
        k.w.xl[j] = 0.0;
        k.d.xu[j] = 0.0;
        k.d.xl[j] = 0.0;
        if fl & HAS_U != 0 {
            k.w.xu[j] = s.xu[j] / z.xu[j];
            k.d.xu[j] = 1.0 / (k.w.xu[j] + DELTA_W);
        }
        if fl & HAS_L != 0 {
            k.w.xl[j] = s.xl[j] / z.xl[j];
            k.d.xl[j] = 1.0 / (k.w.xl[j] + DELTA_W);
        }
    }
}

/// Identity scaling `W = 1` on every cone slot (for the cold start);
/// `tmp` is scratch.
pub(crate) fn set_identity_weights<const N: usize, const M: usize>(
    p: &Scaled<N, M>,
    k: &mut Kkt<N, M>,
    tmp: &mut Slots<N, M>,
) {
    tmp.fill(1.0);
    set_weights(p, k, tmp, tmp);
}

/// Assembles the normal matrix into `k.u` and factorises it.
pub(crate) fn factor<const N: usize, const M: usize>(p: &Scaled<N, M>, k: &mut Kkt<N, M>) {
    let nf = p.nf;
    for j in 0..nf {
        k.u[j][j..nf].copy_from_slice(&p.h[j][j..nf]);
        k.u[j][j] += EPS_P + k.d.xu[j] + k.d.xl[j];
    }
    // Rank-4 updates: one pass over the matrix per four rows.
    let mut buf = [0usize; 4];
    let mut nb = 0;
    for i in 0..p.m {
        if p.rflag[i] == 0 || k.erw[i] == 0.0 {
            continue;
        }
        buf[nb] = i;
        nb += 1;
        if nb == 4 {
            rank4(p, k, buf);
            nb = 0;
        }
    }
    for &i in &buf[..nb] {
        let e = k.erw[i];
        let a = &p.a[i];
        for j in 0..nf {
            let v = e * a[j];
            if v == 0.0 {
                continue;
            }
            for (r, ak) in k.u[j][j..nf].iter_mut().zip(&a[j..nf]) {
                *r += v * ak;
            }
        }
    }
    k.bumped = 0;
    let u = &mut k.u;
    for j in 0..nf {
        let mut piv = u[j][j];
        if piv.is_nan() || piv < PIVOT_MIN {
            piv = PIVOT_BUMP;
            k.bumped += 1;
        }
        let r = libm::sqrt(piv);
        u[j][j] = r;
        let inv = 1.0 / r;
        for v in u[j][j + 1..nf].iter_mut() {
            *v *= inv;
        }
        let (head, tail) = u.split_at_mut(j + 1);
        let uj = &head[j];
        for (ii, row) in tail[..nf - j - 1].iter_mut().enumerate() {
            let i = j + 1 + ii;
            let f = uj[i];
            if f == 0.0 {
                continue;
            }
            for (rv, uv) in row[i..nf].iter_mut().zip(&uj[i..nf]) {
                *rv -= f * uv;
            }
        }
    }
}

/// `U += sum_r e_r a_r a_r'` (upper triangle) for the four rows in `rows`.
fn rank4<const N: usize, const M: usize>(p: &Scaled<N, M>, k: &mut Kkt<N, M>, rows: [usize; 4]) {
    let nf = p.nf;
    let [i0, i1, i2, i3] = rows;
    let (a0, a1, a2, a3) = (&p.a[i0], &p.a[i1], &p.a[i2], &p.a[i3]);
    let (e0, e1, e2, e3) = (k.erw[i0], k.erw[i1], k.erw[i2], k.erw[i3]);
    for j in 0..nf {
        let (v0, v1, v2, v3) = (e0 * a0[j], e1 * a1[j], e2 * a2[j], e3 * a3[j]);
        let row = &mut k.u[j][j..nf];
        let it = row
            .iter_mut()
            .zip(&a0[j..nf])
            .zip(&a1[j..nf])
            .zip(&a2[j..nf])
            .zip(&a3[j..nf]);
        for ((((r, x0), x1), x2), x3) in it {
            *r += v0 * x0 + v1 * x1 + v2 * x2 + v3 * x3;
        }
    }
}

/// One solve with the regularised factorisation: `out = K_reg^-1 rhs`.
fn solve_reg<const N: usize, const M: usize>(
    p: &Scaled<N, M>,
    k: &Kkt<N, M>,
    rhs: &KVec<N, M>,
    out: &mut KVec<N, M>,
) {
    let nf = p.nf;
    let d = &k.d;
    let rz = &rhs.z;
    // Reduced right-hand side for x; the t part is kept in out.t.
    out.x[..nf].copy_from_slice(&rhs.x[..nf]);
    for j in 0..nf {
        out.x[j] += d.xu[j] * rz.xu[j] - d.xl[j] * rz.xl[j];
    }
    for i in 0..p.m {
        let fl = p.rflag[i];
        if fl == 0 {
            continue;
        }
        let mut beta = d.u[i] * rz.u[i] - d.l[i] * rz.l[i];
        if fl & SOFT != 0 {
            let rt = rhs.t[i] - (d.u[i] * rz.u[i] + d.l[i] * rz.l[i] + d.t[i] * rz.t[i]);
            out.t[i] = rt;
            beta -= k.cpl[i] * rt / k.htt[i];
        }
        if beta != 0.0 {
            for (o, a) in out.x[..nf].iter_mut().zip(&p.a[i][..nf]) {
                *o += beta * a;
            }
        }
    }
    // U'U dx = r.
    let u = &k.u;
    for j in 0..nf {
        let yj = out.x[j] / u[j][j];
        out.x[j] = yj;
        for (o, uv) in out.x[j + 1..nf].iter_mut().zip(&u[j][j + 1..nf]) {
            *o -= uv * yj;
        }
    }
    for j in (0..nf).rev() {
        let mut acc = out.x[j];
        for (o, uv) in out.x[j + 1..nf].iter().zip(&u[j][j + 1..nf]) {
            acc -= uv * o;
        }
        out.x[j] = acc / u[j][j];
    }
    // Back out t and z.
    for i in 0..p.m {
        let fl = p.rflag[i];
        out.t[i] = 0.0;
        out.z.u[i] = 0.0;
        out.z.l[i] = 0.0;
        out.z.t[i] = 0.0;
        if fl == 0 {
            continue;
        }
        let ax = dot(&p.a[i][..nf], &out.x[..nf]);
        let mut dt = 0.0;
        if fl & SOFT != 0 {
            let rt = rhs.t[i] - (d.u[i] * rz.u[i] + d.l[i] * rz.l[i] + d.t[i] * rz.t[i]);
            dt = (rt - k.cpl[i] * ax) / k.htt[i];
            out.t[i] = dt;
            out.z.t[i] = d.t[i] * (-dt - rz.t[i]);
        }
        if fl & (HAS_U | EQ) != 0 {
            out.z.u[i] = d.u[i] * (ax - dt - rz.u[i]);
        }
        if fl & HAS_L != 0 {
            out.z.l[i] = d.l[i] * (-ax - dt - rz.l[i]);
        }
    }
    for j in 0..nf {
        let fl = p.xflag[j];
        out.z.xu[j] = if fl & HAS_U != 0 {
            d.xu[j] * (out.x[j] - rz.xu[j])
        } else {
            0.0
        };
        out.z.xl[j] = if fl & HAS_L != 0 {
            d.xl[j] * (-out.x[j] - rz.xl[j])
        } else {
            0.0
        };
    }
}

/// `out = rhs - K v` with the unregularised `K`; returns `||out||_inf`.
fn residual<const N: usize, const M: usize>(
    p: &Scaled<N, M>,
    k: &Kkt<N, M>,
    rhs: &KVec<N, M>,
    v: &KVec<N, M>,
    out: &mut KVec<N, M>,
) -> f64 {
    let nf = p.nf;
    let mut nrm: f64 = 0.0;
    out.t[..p.m].fill(0.0);
    out.z.u[..p.m].fill(0.0);
    out.z.l[..p.m].fill(0.0);
    out.z.t[..p.m].fill(0.0);
    out.z.xu[..nf].fill(0.0);
    out.z.xl[..nf].fill(0.0);
    for j in 0..nf {
        let hv = dot(&p.h[j][..nf], &v.x[..nf]);
        out.x[j] = rhs.x[j] - hv - (v.z.xu[j] - v.z.xl[j]);
    }
    for i in 0..p.m {
        let fl = p.rflag[i];
        if fl == 0 {
            continue;
        }
        let zi = v.z.u[i] - v.z.l[i];
        if zi != 0.0 {
            for (o, a) in out.x[..nf].iter_mut().zip(&p.a[i][..nf]) {
                *o -= zi * a;
            }
        }
        let ax = dot(&p.a[i][..nf], &v.x[..nf]);
        let t = if fl & SOFT != 0 { v.t[i] } else { 0.0 };
        if fl & SOFT != 0 {
            out.t[i] = rhs.t[i] + v.z.u[i] + v.z.l[i] + v.z.t[i];
            out.z.t[i] = rhs.z.t[i] + t + k.w.t[i] * v.z.t[i];
            nrm = max_abs(max_abs(nrm, out.t[i]), out.z.t[i]);
        }
        if fl & (HAS_U | EQ) != 0 {
            out.z.u[i] = rhs.z.u[i] - (ax - t) + k.w.u[i] * v.z.u[i];
            nrm = max_abs(nrm, out.z.u[i]);
        }
        if fl & HAS_L != 0 {
            out.z.l[i] = rhs.z.l[i] - (-ax - t) + k.w.l[i] * v.z.l[i];
            nrm = max_abs(nrm, out.z.l[i]);
        }
    }
    for j in 0..nf {
        let fl = p.xflag[j];
        if fl & HAS_U != 0 {
            out.z.xu[j] = rhs.z.xu[j] - v.x[j] + k.w.xu[j] * v.z.xu[j];
            nrm = max_abs(nrm, out.z.xu[j]);
        }
        if fl & HAS_L != 0 {
            out.z.xl[j] = rhs.z.xl[j] + v.x[j] + k.w.xl[j] * v.z.xl[j];
            nrm = max_abs(nrm, out.z.xl[j]);
        }
        nrm = max_abs(nrm, out.x[j]);
    }
    nrm
}

fn norm_inf<const N: usize, const M: usize>(p: &Scaled<N, M>, v: &KVec<N, M>) -> f64 {
    let mut r: f64 = 0.0;
    for j in 0..p.nf {
        r = max_abs(max_abs(max_abs(r, v.x[j]), v.z.xu[j]), v.z.xl[j]);
    }
    for i in 0..p.m {
        r = max_abs(
            max_abs(max_abs(max_abs(r, v.t[i]), v.z.u[i]), v.z.l[i]),
            v.z.t[i],
        );
    }
    r
}

/// `out = K^-1 rhs`: regularised solve plus iterative refinement against
/// the true `K` (at most `refine` steps). `r` and `c` are scratch vectors.
pub(crate) fn solve<const N: usize, const M: usize>(
    p: &Scaled<N, M>,
    k: &Kkt<N, M>,
    rhs: &KVec<N, M>,
    out: &mut KVec<N, M>,
    r: &mut KVec<N, M>,
    c: &mut KVec<N, M>,
    refine: usize,
) {
    solve_reg(p, k, rhs, out);
    if refine == 0 {
        return;
    }
    let tol = IR_TOL * (1.0 + norm_inf(p, rhs));
    let mut prev = residual(p, k, rhs, out, r);
    for _ in 0..refine.min(IR_MAX) {
        if prev.is_nan() || prev <= tol {
            break;
        }
        solve_reg(p, k, r, c);
        // Try the corrected solution; keep it only if the residual drops.
        add_into(p, out, c, 1.0);
        let now = residual(p, k, rhs, out, r);
        if now.is_nan() || now >= 0.5 * prev {
            if now.is_nan() || now >= prev {
                add_into(p, out, c, -1.0);
            }
            break;
        }
        prev = now;
    }
}

/// `out += a c` on every used entry.
pub(crate) fn add_into<const N: usize, const M: usize>(
    p: &Scaled<N, M>,
    out: &mut KVec<N, M>,
    c: &KVec<N, M>,
    a: f64,
) {
    for j in 0..p.nf {
        out.x[j] += a * c.x[j];
        out.z.xu[j] += a * c.z.xu[j];
        out.z.xl[j] += a * c.z.xl[j];
    }
    for i in 0..p.m {
        out.t[i] += a * c.t[i];
        out.z.u[i] += a * c.z.u[i];
        out.z.l[i] += a * c.z.l[i];
        out.z.t[i] += a * c.z.t[i];
    }
}

/// `max(c, |v|)` for `c >= 0`: a NaN `v` is ignored, as `f64::max` does,
/// but this form compiles to a plain `maxsd`/`maxpd` (`f64::max` adds a NaN
/// blend to every call; in the norms and the equilibration that took about
/// 8 % of a solve of the QP benchmark).
#[inline]
pub(crate) fn max_abs(c: f64, v: f64) -> f64 {
    let a = libm::fabs(v);
    if a > c {
        a
    } else {
        c
    }
}

/// Dot product of two equally long slices.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s += x * y;
    }
    s
}

#[cfg(test)]
mod tests {
    use super::max_abs;

    /// `max_abs` replaces `c.max(v.abs())` in the norms and the
    /// equilibration; it must agree with it, NaN included.
    #[test]
    fn max_abs_is_f64_max_of_the_absolute_value() {
        let values = [
            0.0,
            -0.0,
            1.5,
            -2.5,
            f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
        ];
        for c in [0.0, 1.0, 2.5, 3.0, f64::INFINITY] {
            for v in values {
                let want = c.max(libm::fabs(v));
                assert_eq!(max_abs(c, v).to_bits(), want.to_bits(), "c = {c}, v = {v}");
            }
        }
    }
}
