//! The QP's Hessian: Gauss-Newton at the first iteration of a phase, then
//! damped BFGS updates of the Lagrangian's Hessian.
//!
//! Gauss-Newton (`2 J'J` of the torque residuals) drops `2 sum tau_j
//! grad^2 tau_j`, which is not small here: the torques are dominated by
//! gravity, whose second derivative is of the order of the torque itself. The
//! model then overestimates the curvature and the SQP crawls with short
//! steps. The secant updates learn the missing curvature (and that of the
//! bilinear volume and turn rows, through the QP's multipliers); Powell's
//! damping keeps the matrix positive definite, as the QP requires.

use crate::constraints::MAX_VARIABLES;
use crate::qp::QpProblem;

/// Keypoint rows whose curvature enters the Lagrangian (the grouped
/// per-state rows change state between iterations and are left out).
pub(crate) const MAX_CURVED_ROWS: usize = 64;

const N: usize = MAX_VARIABLES;

/// The quasi-Newton state.
#[derive(Clone)]
pub(crate) struct QuasiNewton {
    b: [[f64; N]; N],
    has_b: bool,
    /// The iterate the last convexification was at: x, cost gradient, rows.
    x: [f64; N],
    g: [f64; N],
    rows: [[f64; N]; MAX_CURVED_ROWS],
    /// Multipliers of the accepted step's QP (keypoint rows).
    lambda: [f64; MAX_CURVED_ROWS],
    k: usize,
    /// Whether `x, g, rows, lambda` describe the previous accepted iterate.
    has_prev: bool,
}

impl QuasiNewton {
    pub const fn new() -> Self {
        Self {
            b: [[0.0; N]; N],
            has_b: false,
            x: [0.0; N],
            g: [0.0; N],
            rows: [[0.0; N]; MAX_CURVED_ROWS],
            lambda: [0.0; MAX_CURVED_ROWS],
            k: 0,
            has_prev: false,
        }
    }

    /// Whether a matrix exists (else the next [`Self::apply`] takes the
    /// Gauss-Newton one from the QP).
    pub fn has_matrix(&self) -> bool {
        self.has_b
    }

    /// Forgets everything (a new phase: the cost scale changes).
    pub fn reset(&mut self) {
        self.has_b = false;
        self.has_prev = false;
    }

    /// After the convexification at `x` (the QP holds the Gauss-Newton
    /// Hessian, the cost gradient and the rows): updates the matrix from the
    /// previous accepted iterate and writes it into the QP.
    pub fn apply<const M: usize>(
        &mut self,
        qp: &mut QpProblem<N, M>,
        x: &[f64; N],
        keypoint_rows: usize,
    ) {
        let n = qp.n.min(N);
        let k = keypoint_rows.min(MAX_CURVED_ROWS);
        if !self.has_b {
            for i in 0..n {
                self.b[i][..n].copy_from_slice(&qp.hessian[i][..n]);
            }
            self.has_b = true;
        } else if self.has_prev && self.k == k {
            let mut s = [0.0; N];
            let mut y = [0.0; N];
            for c in 0..n {
                s[c] = x[c] - self.x[c];
                y[c] = qp.gradient[c] - self.g[c];
            }
            for r in 0..k {
                let l = self.lambda[r];
                if l != 0.0 {
                    for c in 0..n {
                        y[c] += l * (qp.rows[r][c] - self.rows[r][c]);
                    }
                }
            }
            self.update(n, &s, &y);
        }
        for i in 0..n {
            qp.hessian[i][..n].copy_from_slice(&self.b[i][..n]);
        }
        self.x = *x;
        self.g[..n].copy_from_slice(&qp.gradient[..n]);
        for r in 0..k {
            self.rows[r][..n].copy_from_slice(&qp.rows[r][..n]);
        }
        self.k = k;
        self.has_prev = false;
    }

    /// The step from the last convexification was accepted with these row
    /// multipliers (the QP's, keypoint rows first).
    pub fn accepted(&mut self, multipliers: &[f64]) {
        for r in 0..self.k {
            self.lambda[r] = multipliers.get(r).copied().unwrap_or(0.0);
        }
        self.has_prev = true;
    }

    /// Damped BFGS (Powell): `r = theta y + (1 - theta) B s` with theta such
    /// that `s'r >= 0.2 s'Bs`, then `B += r r'/(s'r) - Bs s'B/(s'Bs)`.
    fn update(&mut self, n: usize, s: &[f64; N], y: &[f64; N]) {
        let mut bs = [0.0; N];
        for i in 0..n {
            bs[i] = (0..n).map(|j| self.b[i][j] * s[j]).sum();
        }
        let sbs: f64 = (0..n).map(|i| s[i] * bs[i]).sum();
        let sy: f64 = (0..n).map(|i| s[i] * y[i]).sum();
        if !(sbs > 1e-300 && sbs.is_finite() && sy.is_finite()) {
            return;
        }
        let theta = if sy >= 0.2 * sbs {
            1.0
        } else {
            0.8 * sbs / (sbs - sy)
        };
        let mut r = [0.0; N];
        for i in 0..n {
            r[i] = theta * y[i] + (1.0 - theta) * bs[i];
        }
        let sr: f64 = (0..n).map(|i| s[i] * r[i]).sum();
        if !(sr > 0.0 && sr.is_finite()) {
            return;
        }
        for i in 0..n {
            for j in 0..n {
                self.b[i][j] += r[i] * r[j] / sr - bs[i] * bs[j] / sbs;
            }
        }
    }
}
