//! Dense convex QP solver for the SQP subproblems: a homogeneous self-dual
//! interior point with exact l1-penalised (soft) rows, fixed size by const
//! generics, no heap, no panic.
//!
//! # Problem
//!
//! [`QpProblem`]: `min 0.5 x'Hx + g'x + sum_i w_i dist(a_i'x, [l_i, u_i])`
//! subject to the hard rows (`w_i = 0`) `l_i <= a_i'x <= u_i` and the bounds
//! `x_lower <= x <= x_upper`, with `H` positive semi-definite.
//!
//! # Why an interior point (and not Goldfarb-Idnani or ADMM)
//!
//! * `H` is a Gauss-Newton `J'J`, only semi-definite: Goldfarb-Idnani needs
//!   `H` positive definite (its first step is the unconstrained minimiser),
//!   so it would need a regularisation that makes the answer inexact.
//! * Most rows are soft. In an interior point an elastic variable
//!   `t_i >= 0` per soft row (`l_i - t_i <= a_i'x <= u_i + t_i`, cost
//!   `w_i t_i`) is exact and costs nothing: its block is diagonal and is
//!   eliminated inside the linear algebra, so the dense system stays
//!   `n x n` whatever the number of rows (see `kkt.rs`).
//! * ADMM reaches 1e-6 relative objective accuracy only slowly on problems
//!   conditioned up to 1e6; the interior point converges in 10-30 Newton
//!   steps almost independently of conditioning and of the active set.
//! * The homogeneous self-dual embedding (as in Clarabel) detects primal
//!   and dual infeasibility by certificates, without a phase one.
//!
//! Each iteration forms the normal matrix `H + sum_i e_i a_i a_i' + D_x`
//! (`m n^2 / 2` multiply-adds), factorises it by Cholesky (`n^3 / 6`) and
//! does three solves with iterative refinement (predictor, corrector and the
//! constant system of the embedding).
//!
//! Pinned variables (`x_lower = x_upper`) are substituted out; the rest is
//! Ruiz-equilibrated and cost-scaled (`prep.rs`); the Hessian is checked to be
//! positive semi-definite on the free variables ([`QpError::NotConvex`]).
//!
//! # Warm start
//!
//! [`WarmStart::FromWorkspace`] starts from the previous solve's primal
//! point and multipliers (kept in original units, so the new problem's
//! scaling may differ), recomputes the slacks for the new data and raises
//! every slack and multiplier to at least [`QpSettings::warm_start_margin`],
//! a standard interior-point warm start. If the workspace holds no solution
//! of a problem of the same `n` and `m`, the solve starts cold and says so
//! in [`QpSolution::warm_started`].
//!
//! # Memory
//!
//! Everything lives in [`QpWorkspace`]: exactly [`QpWorkspace::BYTES`]
//! bytes, on a 64-bit host `8 (2 N^2 + N M + 45 N + 60 M + 14) + ceil8(N + M)`
//! (193 944 bytes for `N = 40`, `M = 192`). The problem itself takes
//! `8 (N^2 + N M + 3 N + 3 M) + 2 size_of::<usize>()` bytes. `solve` uses a
//! few hundred bytes of stack.

#[allow(clippy::needless_range_loop)] // dense linear algebra reads best indexed
mod ipm;
#[allow(clippy::needless_range_loop)] // dense linear algebra reads best indexed
mod kkt;
#[allow(clippy::needless_range_loop)] // dense linear algebra reads best indexed
mod prep;
#[allow(clippy::needless_range_loop)] // dense linear algebra reads best indexed
mod problem;
#[allow(clippy::needless_range_loop)] // dense linear algebra reads best indexed
mod workspace;

pub use problem::{QpProblem, INFINITY_BOUND};
pub use workspace::QpWorkspace;

use workspace::{EQ, HAS_L, HAS_U};

/// Largest accepted [`QpSettings::scaling_iterations`] (each pass is
/// `O(n^2 + m n)`; more than a few tens gain nothing).
pub const MAX_SCALING_ITERATIONS: usize = 100;

/// Solver settings. The defaults suit the SQP's subproblems.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpSettings {
    /// Cap on interior-point (Newton) iterations.
    pub max_iterations: usize,
    /// Relative primal and dual residual tolerance (scaled problem).
    pub feasibility_tolerance: f64,
    /// Absolute or relative duality-gap tolerance (scaled problem).
    pub gap_tolerance: f64,
    /// Tolerance of the infeasibility certificates.
    pub infeasibility_tolerance: f64,
    /// Ruiz equilibration passes.
    pub scaling_iterations: usize,
    /// Smallest slack and multiplier of a warm start (scaled units).
    pub warm_start_margin: f64,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            feasibility_tolerance: 1e-9,
            gap_tolerance: 1e-9,
            infeasibility_tolerance: 1e-8,
            scaling_iterations: 10,
            warm_start_margin: 0.1,
        }
    }
}

/// Where the interior point starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WarmStart {
    /// Clarabel's symmetric initialisation.
    Cold,
    /// The previous solve's solution held in the workspace (cold if none).
    FromWorkspace,
}

/// Outcome of a solve that ran.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpStatus {
    /// Converged to the requested tolerances.
    Solved,
    /// Stopped making progress but meets tolerances of 1e-5.
    AlmostSolved,
    /// Iteration cap reached; `ws.x()` is the last iterate.
    IterationLimit,
    /// The hard rows and bounds admit no point (certificate found, or a
    /// hard row with no free variable in it lies outside its bounds; then
    /// after 0 iterations).
    PrimalInfeasible,
    /// The objective is unbounded below on the feasible set.
    DualInfeasible,
    /// No progress (steps below 1e-8) before any tolerance was met.
    Stalled,
}

/// Summary of a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpSolution {
    /// Verdict.
    pub status: QpStatus,
    /// Interior-point iterations taken.
    pub iterations: usize,
    /// Objective (including the soft-row penalties) at `ws.x()`, original
    /// units; NaN after an infeasibility verdict.
    pub objective: f64,
    /// Largest violation of a hard row or bound at `ws.x()`, original units.
    pub max_violation: f64,
    /// Whether the solve started from the workspace's previous solution.
    pub warm_started: bool,
}

/// Bad input or a numerical breakdown: the solve did not run to a verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpError {
    /// `n > N` or `m > M`.
    DimensionTooLarge {
        /// `"n"` or `"m"`.
        what: &'static str,
        /// The requested size.
        value: usize,
        /// The capacity.
        capacity: usize,
    },
    /// A NaN or infinite entry where a finite number is needed (bounds may be
    /// infinite, never NaN). `index` is `i * n + j` for matrices.
    NonFinite {
        /// Field name.
        what: &'static str,
        /// Entry index.
        index: usize,
    },
    /// `lower > upper`, `lower = +inf` or `upper = -inf` (row or variable).
    InconsistentBounds {
        /// `"row_lower"` or `"x_lower"`.
        what: &'static str,
        /// Row or variable index.
        index: usize,
    },
    /// `row_penalty[index] < 0`.
    NegativePenalty {
        /// Row index.
        index: usize,
    },
    /// The Hessian is not positive semi-definite on the free variables (a
    /// Cholesky pivot of `H + 1e-9 max(diag H) I` failed at this variable).
    NotConvex {
        /// Original index of the variable whose pivot failed.
        index: usize,
    },
    /// A non-finite number appeared in the iterates (data far out of range).
    NumericalFailure,
    /// A tolerance or the warm-start margin is not a positive finite number,
    /// or `scaling_iterations > MAX_SCALING_ITERATIONS`.
    InvalidSettings {
        /// Field name.
        what: &'static str,
    },
}

impl QpSettings {
    /// Checks that every tolerance and the warm-start margin are positive
    /// and finite and that the scaling passes are capped.
    pub fn validate(&self) -> Result<(), QpError> {
        let fields = [
            ("feasibility_tolerance", self.feasibility_tolerance),
            ("gap_tolerance", self.gap_tolerance),
            ("infeasibility_tolerance", self.infeasibility_tolerance),
            ("warm_start_margin", self.warm_start_margin),
        ];
        for (what, v) in fields {
            if !v.is_finite() || v <= 0.0 {
                return Err(QpError::InvalidSettings { what });
            }
        }
        if self.scaling_iterations > MAX_SCALING_ITERATIONS {
            return Err(QpError::InvalidSettings {
                what: "scaling_iterations",
            });
        }
        Ok(())
    }
}

/// Solves `p` using `ws`; the solution is read from `ws.x()`,
/// `ws.row_multipliers()` and `ws.bound_multipliers()`. Allocation-free,
/// never panics.
pub fn solve<const N: usize, const M: usize>(
    p: &QpProblem<N, M>,
    ws: &mut QpWorkspace<N, M>,
    settings: &QpSettings,
    warm_start: WarmStart,
) -> Result<QpSolution, QpError> {
    let warm = warm_start == WarmStart::FromWorkspace
        && ws.warm_valid
        && ws.warm_n == p.n
        && ws.warm_m == p.m;
    settings.validate()?;
    ws.reset_scratch();
    let presolve = prep::load(p, ws, settings)?;
    kkt::check_convex(ws)?;
    let (status, iterations) = if presolve == prep::Presolve::Infeasible {
        (QpStatus::PrimalInfeasible, 0)
    } else {
        if warm {
            ipm::init_warm(ws, settings.warm_start_margin);
        } else {
            ipm::init_cold(ws);
        }
        match ipm::run(ws, settings) {
            Ok(v) => v,
            Err(e) => {
                ws.x_out.fill(0.0);
                return Err(e);
            }
        }
    };
    let infeasible = matches!(
        status,
        QpStatus::PrimalInfeasible | QpStatus::DualInfeasible
    );
    if infeasible {
        ws.x_out.fill(0.0);
        ws.y_out.fill(0.0);
        ws.zb_out.fill(0.0);
        return Ok(QpSolution {
            status,
            iterations,
            objective: f64::NAN,
            max_violation: f64::NAN,
            warm_started: warm,
        });
    }
    unscale(p, ws);
    let objective = p.objective(&ws.x_out[..p.n]);
    let max_violation = p.max_violation(&ws.x_out[..p.n]);
    // An iterate stopped by the cap while tau shrank can hold multipliers
    // beyond f64; they are no answer and no warm start.
    let multipliers_finite = ws.y_out[..p.m].iter().all(|v| v.is_finite())
        && ws.zb_out[..p.n].iter().all(|v| v.is_finite());
    if !objective.is_finite() || !max_violation.is_finite() || !multipliers_finite {
        ws.warm_valid = false;
        return Err(QpError::NumericalFailure);
    }
    ws.warm_valid = true;
    ws.warm_n = p.n;
    ws.warm_m = p.m;
    Ok(QpSolution {
        status,
        iterations,
        objective,
        max_violation,
        warm_started: warm,
    })
}

/// Maps the scaled iterate back to original units: solution, multipliers
/// and the warm-start memory.
fn unscale<const N: usize, const M: usize>(p: &QpProblem<N, M>, ws: &mut QpWorkspace<N, M>) {
    let (sp, it) = (&ws.p, &ws.it);
    let (n, m) = (p.n, p.m);
    let ct = sp.cost * it.tau;
    for j in 0..n {
        ws.x_out[j] = p.x_lower[j];
        ws.zb_out[j] = 0.0;
        ws.wz.xu[j] = 0.0;
        ws.wz.xl[j] = 0.0;
    }
    for f in 0..sp.nf {
        let o = sp.free[f];
        let d = sp.dcol[f];
        ws.x_out[o] = d * it.v.x[f] / it.tau;
        let fl = sp.xflag[f];
        let zu = if fl & HAS_U != 0 {
            it.v.z.xu[f] / (d * ct)
        } else {
            0.0
        };
        let zl = if fl & HAS_L != 0 {
            it.v.z.xl[f] / (d * ct)
        } else {
            0.0
        };
        ws.wz.xu[o] = zu;
        ws.wz.xl[o] = zl;
        ws.zb_out[o] = zu - zl;
    }
    for i in 0..m {
        let fl = sp.rflag[i];
        let e = sp.erow[i];
        let zu = if fl & (HAS_U | EQ) != 0 {
            e * it.v.z.u[i] / ct
        } else {
            0.0
        };
        let zl = if fl & HAS_L != 0 {
            e * it.v.z.l[i] / ct
        } else {
            0.0
        };
        ws.wz.u[i] = zu;
        ws.wz.l[i] = zl;
        // A soft row's multiplier lies in [-w, w] exactly at the optimum;
        // clip the interior point's rounding.
        let w = p.row_penalty[i];
        ws.y_out[i] = if w > 0.0 {
            (zu - zl).clamp(-w, w)
        } else {
            zu - zl
        };
    }
    // Pinned variables: their multiplier is the reduced gradient.
    for j in 0..n {
        if p.x_upper[j] - p.x_lower[j] > 0.0 {
            continue;
        }
        let mut r = p.gradient[j];
        for k in 0..n {
            r += 0.5 * (p.hessian[j][k] + p.hessian[k][j]) * ws.x_out[k];
        }
        for i in 0..m {
            r += p.rows[i][j] * ws.y_out[i];
        }
        ws.zb_out[j] = -r;
    }
    ws.wx[..n].copy_from_slice(&ws.x_out[..n]);
}
