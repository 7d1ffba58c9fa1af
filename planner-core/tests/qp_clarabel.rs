//! The QP solver against Clarabel (explicit-slack formulation of the soft
//! rows) on random QPs with the SQP's structure: feasible, primal
//! infeasible and unbounded, cold and warm-started.
//!
//! `QP_TEST_COUNT` (base problems, default 500), `QP_TEST_SEED` and
//! `QP_PERTURB` (relative size of the change to the next subproblem, default
//! 0.01) vary the run; `--nocapture` prints the statistics.
#![allow(clippy::needless_range_loop)]

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
    SupportedConeT, ZeroConeT,
};
use planner_core::qp::{solve, QpProblem, QpSettings, QpStatus, QpWorkspace, WarmStart};

const N: usize = 40;
const M: usize = 192;
type Problem = QpProblem<N, M>;

/// SplitMix64: deterministic, no dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unif(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unif()
    }
    fn int(&mut self, a: usize, b: usize) -> usize {
        a + (self.next() % (b - a + 1) as u64) as usize
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.unif().max(1e-300);
        let u2 = self.unif();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
    fn chance(&mut self, p: f64) -> bool {
        self.unif() < p
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Feasible,
    Infeasible,
    Unbounded,
}

/// A random QP shaped like a TrajOpt subproblem.
fn generate(rng: &mut Rng, kind: Kind, p: &mut Problem) {
    let n = rng.int(20, 40);
    let m = rng.int(60, 190);
    p.reset(n, m);
    // Hessian: D J'J D (+ damping), rank-deficient in about a third.
    let k = if rng.chance(0.35) {
        rng.int(n / 3, n - 1)
    } else {
        rng.int(n, 2 * n)
    };
    let cond_exp = rng.range(0.0, 3.0); // column scales 10^[-e/2, e/2]
    let col: Vec<f64> = (0..n)
        .map(|_| 10f64.powf(rng.range(-0.5, 0.5) * cond_exp))
        .collect();
    let mut j = vec![vec![0.0; n]; k];
    for row in j.iter_mut() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = if rng.chance(0.6) {
                rng.normal() * col[c]
            } else {
                0.0
            };
        }
    }
    let damping = if rng.chance(0.5) {
        0.0
    } else {
        10f64.powf(rng.range(-8.0, -2.0))
    };
    let hscale = 10f64.powf(rng.range(-2.0, 2.0));
    for a in 0..n {
        for b in 0..n {
            let mut s = 0.0;
            for row in &j {
                s += row[a] * row[b];
            }
            p.hessian[a][b] = hscale * s;
        }
        p.hessian[a][a] += damping * hscale;
    }
    // A reference point inside the box; the hard rows hold there.
    let xf: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
    for i in 0..n {
        p.gradient[i] = rng.normal() * hscale * 3.0;
        let r = rng.range(0.05, 2.0);
        if rng.chance(0.06) {
            p.x_lower[i] = xf[i];
            p.x_upper[i] = xf[i];
        } else {
            p.x_lower[i] = if rng.chance(0.05) {
                f64::NEG_INFINITY
            } else {
                xf[i] - r * rng.range(0.1, 1.0)
            };
            p.x_upper[i] = if rng.chance(0.05) {
                f64::INFINITY
            } else {
                xf[i] + r * rng.range(0.1, 1.0)
            };
        }
    }
    let hard_frac = rng.range(0.1, 0.5);
    for i in 0..m {
        let rs = 10f64.powf(rng.range(-1.0, 1.0));
        for c in 0..n {
            p.rows[i][c] = if rng.chance(0.4) {
                rng.normal() * rs
            } else {
                0.0
            };
        }
        let ax: f64 = (0..n).map(|c| p.rows[i][c] * xf[c]).sum();
        let span = rs * rng.range(0.01, 2.0);
        if rng.chance(hard_frac) {
            p.row_penalty[i] = 0.0;
            let t = rng.unif();
            if t < 0.1 && i % 7 == 0 {
                p.row_lower[i] = ax;
                p.row_upper[i] = ax;
            } else if t < 0.5 {
                p.row_lower[i] = ax - span * rng.unif();
                p.row_upper[i] = ax + span * rng.unif();
            } else if t < 0.75 {
                p.row_upper[i] = ax + span * rng.unif();
            } else {
                p.row_lower[i] = ax - span * rng.unif();
            }
        } else {
            p.row_penalty[i] = 10f64.powf(rng.range(-1.0, 2.0)) * hscale;
            // Soft rows may exclude the reference point.
            let c = ax + rng.normal() * span;
            let t = rng.unif();
            if t < 0.2 {
                p.row_lower[i] = c;
                p.row_upper[i] = c;
            } else if t < 0.6 {
                p.row_lower[i] = c - span;
                p.row_upper[i] = c + span;
            } else if t < 0.8 {
                p.row_upper[i] = c;
            } else {
                p.row_lower[i] = c;
            }
        }
    }
    match kind {
        Kind::Feasible => {}
        Kind::Infeasible => {
            // A hard row that no point of the box (or no point near the
            // other hard rows) can meet.
            let i = rng.int(0, m - 1);
            p.row_penalty[i] = 0.0;
            if rng.chance(0.5) {
                let mut sup = 0.0;
                for c in 0..n {
                    let a = p.rows[i][c];
                    let (lo, hi) = (p.x_lower[c], p.x_upper[c]);
                    let v = if a > 0.0 { a * hi } else { a * lo };
                    if a != 0.0 {
                        sup += v;
                    }
                }
                if !sup.is_finite() {
                    // Unbounded box direction: make a contradicting pair.
                    let i2 = (i + 1) % m;
                    p.rows[i2] = p.rows[i];
                    p.row_penalty[i2] = 0.0;
                    p.row_lower[i2] = f64::NEG_INFINITY;
                    p.row_upper[i2] = -1.0;
                    p.row_lower[i] = 0.5;
                    p.row_upper[i] = f64::INFINITY;
                } else {
                    p.row_lower[i] = sup + rng.range(1e-3, 1.0);
                    p.row_upper[i] = f64::INFINITY;
                }
            } else {
                let i2 = (i + 1) % m;
                p.rows[i2] = p.rows[i];
                for c in 0..n {
                    p.rows[i2][c] *= 2.0;
                }
                let ax: f64 = (0..n).map(|c| p.rows[i][c] * xf[c]).sum();
                p.row_lower[i] = ax + 0.1;
                p.row_upper[i] = ax + 0.2;
                p.row_penalty[i2] = 0.0;
                p.row_lower[i2] = f64::NEG_INFINITY;
                p.row_upper[i2] = 2.0 * ax;
            }
        }
        Kind::Unbounded => {
            // A direction d in the Hessian's null space, not blocked by any
            // bound or hard row, along which the gradient descends.
            let mut d = vec![0.0; n];
            for v in d.iter_mut() {
                *v = rng.normal();
            }
            // Rebuild H = J'J with every row of J orthogonal to d.
            let dd: f64 = d.iter().map(|v| v * v).sum();
            for row in j.iter_mut() {
                let rd: f64 = row.iter().zip(&d).map(|(a, b)| a * b).sum();
                for (a, b) in row.iter_mut().zip(&d) {
                    *a -= rd / dd * b;
                }
            }
            for a in 0..n {
                for b in 0..n {
                    p.hessian[a][b] = hscale * j.iter().map(|r| r[a] * r[b]).sum::<f64>();
                }
                p.x_lower[a] = f64::NEG_INFINITY;
                p.x_upper[a] = f64::INFINITY;
            }
            let mut pen = 0.0;
            for i in 0..m {
                let rd: f64 = (0..n).map(|c| p.rows[i][c] * d[c]).sum();
                if p.row_penalty[i] == 0.0 || rng.chance(0.5) {
                    // Project out d, moving the bounds with a'xf so that
                    // the reference point stays feasible (the problem is
                    // unbounded, not also infeasible).
                    let before: f64 = (0..n).map(|c| p.rows[i][c] * xf[c]).sum();
                    for c in 0..n {
                        p.rows[i][c] -= rd / dd * d[c];
                    }
                    let after: f64 = (0..n).map(|c| p.rows[i][c] * xf[c]).sum();
                    p.row_lower[i] += after - before;
                    p.row_upper[i] += after - before;
                } else {
                    pen += p.row_penalty[i] * rd.abs();
                }
            }
            let gd: f64 = (0..n).map(|c| p.gradient[c] * d[c]).sum();
            // Make g'd = -(pen + margin) so that the descent beats the penalties,
            // or only nearly so (then the problem is bounded).
            let target = if rng.chance(0.8) {
                -(pen + 1.0) * hscale.max(1.0)
            } else {
                -0.5 * pen
            };
            for c in 0..n {
                p.gradient[c] += (target - gd) / dd * d[c];
            }
        }
    }
}

/// A nearby problem, as the next SQP iteration would produce: gradient,
/// Hessian, row bounds and the box move a little.
fn perturb(rng: &mut Rng, p: &mut Problem, size: f64, rows_too: bool) {
    let (n, m) = (p.n, p.m);
    let gs: f64 = p.gradient[..n]
        .iter()
        .map(|v| v.abs())
        .fold(0.0, f64::max)
        .max(1e-3);
    // The Hessian stays positive semi-definite with the same null space: a
    // scalar change plus a small rank-one term `v v'` with `v = H r`.
    let hs: f64 = (0..n).map(|i| p.hessian[i][i].abs()).fold(0.0, f64::max);
    let f = 1.0 + size * rng.normal();
    let r: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
    let mut v: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|j| p.hessian[i][j] * r[j]).sum())
        .collect();
    let vn = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if vn > 0.0 {
        for x in v.iter_mut() {
            *x *= hs.sqrt() / vn;
        }
    }
    for i in 0..n {
        for j in 0..n {
            p.hessian[i][j] = f * p.hessian[i][j] + size * v[i] * v[j];
        }
    }
    for i in 0..n {
        p.gradient[i] += size * gs * rng.normal();
        let shift = size * rng.normal();
        if p.x_lower[i] < p.x_upper[i] {
            p.x_lower[i] += shift;
            p.x_upper[i] += shift;
        }
    }
    for i in 0..m {
        let rs: f64 = p.rows[i][..n].iter().map(|v| v.abs()).fold(0.0, f64::max);
        let shift = size * rs * rng.normal();
        p.row_lower[i] += shift;
        p.row_upper[i] += shift;
        if rows_too {
            for j in 0..n {
                p.rows[i][j] *= 1.0 + size * 0.1 * rng.normal();
            }
        }
    }
}

/// The explicit-slack formulation for Clarabel.
struct Reference {
    status: SolverStatus,
    objective: f64,
    iterations: u32,
}

fn clarabel(p: &Problem) -> Reference {
    let (n, m) = (p.n, p.m);
    let soft: Vec<usize> = (0..m)
        .filter(|&i| {
            p.row_penalty[i] > 0.0 && (p.row_lower[i].is_finite() || p.row_upper[i].is_finite())
        })
        .collect();
    let nv = n + soft.len();
    // Upper triangle of P.
    let mut pcols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); nv];
    for (c, col) in pcols.iter_mut().enumerate().take(n) {
        for r in 0..=c {
            let v = 0.5 * (p.hessian[r][c] + p.hessian[c][r]);
            if v != 0.0 {
                col.push((r, v));
            }
        }
    }
    let mut q = vec![0.0; nv];
    q[..n].copy_from_slice(&p.gradient[..n]);
    for (k, &i) in soft.iter().enumerate() {
        q[n + k] = p.row_penalty[i];
    }
    // Constraint rows as dense vectors over (x, t), zero cone first.
    let mut zero_rows: Vec<(Vec<f64>, f64)> = Vec::new();
    let mut nn_rows: Vec<(Vec<f64>, f64)> = Vec::new();
    for j in 0..n {
        let mut e = vec![0.0; nv];
        e[j] = 1.0;
        if p.x_lower[j] == p.x_upper[j] {
            zero_rows.push((e, p.x_lower[j]));
            continue;
        }
        if p.x_upper[j].is_finite() {
            nn_rows.push((e.clone(), p.x_upper[j]));
        }
        if p.x_lower[j].is_finite() {
            e[j] = -1.0;
            nn_rows.push((e, -p.x_lower[j]));
        }
    }
    let mut sk = 0;
    for i in 0..m {
        let (lo, hi) = (p.row_lower[i], p.row_upper[i]);
        let mut a = vec![0.0; nv];
        a[..n].copy_from_slice(&p.rows[i][..n]);
        if p.row_penalty[i] > 0.0 {
            if !(lo.is_finite() || hi.is_finite()) {
                continue;
            }
            let t = n + sk;
            sk += 1;
            if hi.is_finite() {
                let mut r = a.clone();
                r[t] = -1.0;
                nn_rows.push((r, hi));
            }
            if lo.is_finite() {
                let mut r: Vec<f64> = a.iter().map(|v| -v).collect();
                r[t] = -1.0;
                nn_rows.push((r, -lo));
            }
            let mut r = vec![0.0; nv];
            r[t] = -1.0;
            nn_rows.push((r, 0.0));
        } else if lo == hi {
            zero_rows.push((a, lo));
        } else {
            if hi.is_finite() {
                nn_rows.push((a.clone(), hi));
            }
            if lo.is_finite() {
                nn_rows.push((a.iter().map(|v| -v).collect(), -lo));
            }
        }
    }
    let nz = zero_rows.len();
    let rows: Vec<(Vec<f64>, f64)> = zero_rows.into_iter().chain(nn_rows).collect();
    let nr = rows.len();
    let b: Vec<f64> = rows.iter().map(|r| r.1).collect();
    let (mut colptr, mut rowval, mut nzval) = (vec![0], Vec::new(), Vec::new());
    for c in 0..nv {
        for (r, row) in rows.iter().enumerate() {
            if row.0[c] != 0.0 {
                rowval.push(r);
                nzval.push(row.0[c]);
            }
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(nr, nv, colptr, rowval, nzval);
    let (mut pc, mut pr, mut pv) = (vec![0], Vec::new(), Vec::new());
    for col in &pcols {
        for &(r, v) in col {
            pr.push(r);
            pv.push(v);
        }
        pc.push(pr.len());
    }
    let pm = CscMatrix::new(nv, nv, pc, pr, pv);
    let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
    if nz > 0 {
        cones.push(ZeroConeT(nz));
    }
    if nr > nz {
        cones.push(NonnegativeConeT(nr - nz));
    }
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .max_iter(200)
        .build()
        .unwrap();
    let mut solver = DefaultSolver::new(&pm, &q, &a, &b, &cones, settings).unwrap();
    solver.solve();
    Reference {
        status: solver.solution.status,
        objective: solver.solution.obj_val,
        iterations: solver.solution.iterations,
    }
}

#[derive(Default, Debug)]
struct Stats {
    compared: usize,
    max_rel: f64,
    sum_rel: f64,
    pinf_expected: usize,
    pinf_found: usize,
    dinf_expected: usize,
    dinf_found: usize,
    clarabel_unresolved: usize,
    clarabel_almost: usize,
    max_kkt: f64,
    failures: Vec<String>,
}

/// Relative stationarity of the returned multipliers,
/// `|H x + g + A' lambda + mu|_inf / (1 + max term)`, and the bounds
/// `|lambda_i| <= w_i` of the soft rows (a violation counts as infinity).
fn stationarity(p: &Problem, ws: &QpWorkspace<N, M>) -> f64 {
    let (n, m) = (p.n, p.m);
    let (x, lam, mu) = (ws.x(), ws.row_multipliers(), ws.bound_multipliers());
    for i in 0..m {
        let w = p.row_penalty[i];
        if w > 0.0 && lam[i].abs() > w * (1.0 + 1e-6) + 1e-9 {
            return f64::INFINITY;
        }
    }
    let mut worst: f64 = 0.0;
    let mut scale: f64 = 1.0;
    for j in 0..n {
        let hx: f64 = (0..n).map(|k| p.hessian[j][k] * x[k]).sum();
        let at: f64 = (0..m).map(|i| p.rows[i][j] * lam[i]).sum();
        let r = hx + p.gradient[j] + at + mu[j];
        worst = worst.max(r.abs());
        scale = scale.max(hx.abs()).max(p.gradient[j].abs()).max(at.abs());
    }
    worst / scale
}

fn compare(
    tag: &str,
    p: &Problem,
    ws: &mut QpWorkspace<N, M>,
    warm: WarmStart,
    st: &mut Stats,
) -> Option<usize> {
    let r = clarabel(p);
    let mine = solve(p, ws, &QpSettings::default(), warm);
    let sol = match mine {
        Ok(s) => s,
        Err(e) => {
            st.failures
                .push(format!("{tag}: error {e:?}, clarabel {:?}", r.status));
            return None;
        }
    };
    match r.status {
        SolverStatus::AlmostSolved => {
            // Clarabel itself is inaccurate here (ill-posed, near-unbounded
            // problems): ours must be solved, feasible and at least as good.
            st.clarabel_almost += 1;
            let scale = r.objective.abs().max(1.0);
            let ok = matches!(sol.status, QpStatus::Solved | QpStatus::AlmostSolved)
                && sol.objective <= r.objective + 1e-6 * scale
                && sol.max_violation <= 1e-6;
            if !ok {
                st.failures.push(format!(
                    "{tag}: mine {:?} obj {} viol {:e}, clarabel AlmostSolved obj {}",
                    sol.status, sol.objective, sol.max_violation, r.objective
                ));
            }
        }
        SolverStatus::Solved => {
            st.compared += 1;
            let scale = r.objective.abs().max(1.0);
            let rel = (sol.objective - r.objective).abs() / scale;
            let ok = sol.status == QpStatus::Solved && rel <= 1e-6 && sol.max_violation <= 1e-6;
            if !ok {
                st.failures.push(format!(
                    "{tag}: mine {:?} obj {} viol {:e} it {}, clarabel {:?} obj {} it {} (rel {rel:e})",
                    sol.status, sol.objective, sol.max_violation, sol.iterations, r.status, r.objective, r.iterations
                ));
            }
            st.max_rel = st
                .max_rel
                .max(if rel.is_nan() { f64::INFINITY } else { rel });
            st.sum_rel += rel;
            let kkt = stationarity(p, ws);
            st.max_kkt = st.max_kkt.max(kkt);
            if kkt.is_nan() || kkt > 1e-6 {
                st.failures.push(format!(
                    "{tag}: multipliers off, relative stationarity {kkt:e}"
                ));
            }
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            st.pinf_expected += 1;
            if sol.status == QpStatus::PrimalInfeasible {
                st.pinf_found += 1;
            } else {
                st.failures.push(format!(
                    "{tag}: clarabel primal infeasible, mine {:?} it {}",
                    sol.status, sol.iterations
                ));
            }
        }
        SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
            st.dinf_expected += 1;
            if sol.status == QpStatus::DualInfeasible {
                st.dinf_found += 1;
            } else {
                st.failures.push(format!(
                    "{tag}: clarabel dual infeasible, mine {:?} it {}",
                    sol.status, sol.iterations
                ));
            }
        }
        other => {
            st.clarabel_unresolved += 1;
            eprintln!("{tag}: clarabel {other:?}, mine {:?}", sol.status);
        }
    }
    Some(sol.iterations)
}

#[test]
fn agrees_with_clarabel_cold_and_warm() {
    let count: usize = std::env::var("QP_TEST_COUNT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(500);
    let seed: u64 = std::env::var("QP_TEST_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0x5EED_0001);
    let mut rng = Rng(seed);
    // Relative size of the change between consecutive SQP subproblems.
    let size: f64 = std::env::var("QP_PERTURB")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1e-2);
    let mut p = Box::new(Problem::zeroed());
    let mut ws = Box::new(QpWorkspace::<N, M>::new());
    let mut st = Stats::default();
    let (mut cold_it, mut warm_it, mut pairs) = (0usize, 0usize, 0usize);
    for case in 0..count {
        let kind = match case % 10 {
            0 | 1 => Kind::Infeasible,
            2 => Kind::Unbounded,
            _ => Kind::Feasible,
        };
        generate(&mut rng, kind, &mut p);
        let base_ok = compare(
            &format!("case {case} {kind:?} cold"),
            &p,
            &mut ws,
            WarmStart::Cold,
            &mut st,
        );
        let base_solved = base_ok.is_some() && ws.has_warm_start();
        // The next SQP iteration: a perturbed problem, cold and warm.
        let mut q = p.clone();
        perturb(&mut rng, &mut q, size, kind != Kind::Unbounded);
        let cold = compare(
            &format!("case {case} {kind:?} perturbed cold"),
            &q,
            &mut ws,
            WarmStart::Cold,
            &mut st,
        );
        // Warm start from the base problem's solution.
        let _ = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold);
        let warm = compare(
            &format!("case {case} {kind:?} perturbed warm"),
            &q,
            &mut ws,
            WarmStart::FromWorkspace,
            &mut st,
        );
        if kind == Kind::Feasible && base_solved {
            if let (Some(c), Some(w)) = (cold, warm) {
                cold_it += c;
                warm_it += w;
                pairs += 1;
            }
        }
    }
    let mean_cold = cold_it as f64 / pairs as f64;
    let mean_warm = warm_it as f64 / pairs as f64;
    println!(
        "compared {} solutions: max rel objective error {:.2e}, mean {:.2e}, max rel stationarity {:.2e}; primal infeasible {}/{} detected; \
         dual infeasible {}/{} detected; clarabel almost-solved {} (ours as good or better), unresolved {}; warm vs cold on {} perturbed problems: \
         mean iterations {:.2} warm vs {:.2} cold",
        st.compared,
        st.max_rel,
        st.sum_rel / st.compared.max(1) as f64,
        st.max_kkt,
        st.pinf_found,
        st.pinf_expected,
        st.dinf_found,
        st.dinf_expected,
        st.clarabel_almost,
        st.clarabel_unresolved,
        pairs,
        mean_warm,
        mean_cold
    );
    for f in st.failures.iter().take(30) {
        println!("FAIL {f}");
    }
    assert!(
        st.failures.is_empty(),
        "{} disagreements",
        st.failures.len()
    );
    assert!(st.compared + st.pinf_expected + st.dinf_expected >= count * 3 * 9 / 10);
    assert!(st.max_rel <= 1e-6);
    assert!(st.pinf_expected > 0 && st.dinf_expected > 0);
    assert!(
        mean_warm < mean_cold,
        "warm {mean_warm} vs cold {mean_cold}"
    );
}
