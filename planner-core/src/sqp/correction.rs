//! Steps beside the plain trust-region step: the clamped step itself, the
//! second-order correction of a step that lost to the rows' curvature, and
//! the restoration that projects a converged but infeasible iterate onto
//! the linearised rows.

use super::level::{Iterate, Level, Run};
use super::rows::Measure;
use super::settings::{Clock, SqpSettings, SqpStatus};
use crate::constraints::MAX_VARIABLES;
use crate::qp::{self, WarmStart};
use crate::terrain::Surface;

/// Restoration steps tried when the merit has converged with rows still violated.
const RESTORATION_STEPS: usize = 3;
/// Penalty on the scaled rows in a restoration step (against a unit proximal term).
const RESTORATION_PENALTY: f64 = 1e2;
/// Largest restoration step per variable, rad or s.
const RESTORATION_RADIUS: f64 = 0.01;
/// Relative torque-cost increase a restoration step may cause.
const RESTORATION_COST_SLACK: f64 = 1e-3;

impl<S: Surface + ?Sized, const E: usize, const M: usize> Level<'_, '_, S, E, M> {
    /// `x + d` for the QP's step `d`, within the variable bounds, and the
    /// step's size in units of the trust radius (intervals have their own
    /// scale).
    pub(super) fn take_step(
        &self,
        x: &[f64; MAX_VARIABLES],
        settings: &SqpSettings,
    ) -> ([f64; MAX_VARIABLES], f64) {
        let d = self.qp_ws.x();
        let mut xt = *x;
        let mut step = 0.0_f64;
        for c in 0..self.layout.len() {
            let dc = d.get(c).copied().unwrap_or(0.0);
            xt[c] = (x[c] + dc).clamp(self.lo[c], self.hi[c]);
            let unit = if c < self.layout.interval(0) {
                1.0
            } else {
                settings.interval_trust_scale
            };
            step = step.max(libm::fabs(dc) / unit);
        }
        (xt, step)
    }

    /// The rejected trial point `xt` (a step of `step` radius units from
    /// the iterate) scaled back to the shrunk region `it.radius`:
    /// `x + alpha (xt - x)` with `alpha = it.radius / step`, its measure and
    /// its actual / predicted merit decrease, the prediction being the QP
    /// model's value at the scaled step (for this convex model at least
    /// `alpha` times the full step's). `None` when the scaled step is
    /// predicted to gain too little or its trajectory cannot be evaluated.
    /// Costs one values pass where solving the QP again would cost an
    /// interior-point solve and the same pass.
    pub(super) fn backtrack(
        &mut self,
        it: &Iterate,
        xt: &[f64; MAX_VARIABLES],
        step: f64,
        model_zero: f64,
        phi: f64,
        settings: &SqpSettings,
    ) -> Option<([f64; MAX_VARIABLES], Measure, f64)> {
        if step.is_nan() || step <= 0.0 {
            return None;
        }
        let n = self.layout.len();
        let alpha = (it.radius / step).min(1.0);
        let mut d = [0.0; MAX_VARIABLES];
        let mut xs = it.x;
        for c in 0..n {
            // Between x and the clamped xt: inside the variable bounds.
            d[c] = alpha * (xt[c] - it.x[c]);
            xs[c] = it.x[c] + d[c];
        }
        let predicted = model_zero - self.qp.objective(&d[..n]);
        let enough = predicted > settings.improvement_tolerance * (1.0 + libm::fabs(phi));
        if !enough {
            return None;
        }
        let m = self.trial_measure(&xs)?;
        let ratio = (phi - m.merit(self.cost_scale, it.penalty)) / predicted;
        Some((xs, m, ratio))
    }

    /// Second-order correction (Nocedal & Wright 18.3): when a step `d`
    /// loses to the curvature of the keypoint rows (the swept volume, the
    /// surface contact), solve the QP again with those rows shifted by what
    /// the linearisation missed at `x + d`, `c(x + d) - c(x) - J d`, so that
    /// the new step lands on the curved rows instead of beside them. The
    /// grouped per-state rows keep their linearisation (their worst state
    /// may differ at `x + d`). Returns the corrected point, its measure and
    /// its step in radius units; leaves the QP's row bounds as they were.
    pub(super) fn second_order_correction<C: Clock>(
        &mut self,
        x: &[f64; MAX_VARIABLES],
        run: &mut Run<'_, C>,
    ) -> Option<([f64; MAX_VARIABLES], Measure, f64)> {
        let n = self.layout.len();
        let kp = self.slots.keypoint_rows().min(M);
        let mut saved = [(0.0, 0.0); M];
        {
            let d = self.qp_ws.x();
            for s in 0..kp {
                saved[s] = (self.qp.row_lower[s], self.qp.row_upper[s]);
                let mut jd = 0.0;
                for c in 0..n {
                    jd += self.qp.rows[s][c] * d.get(c).copied().unwrap_or(0.0);
                }
                let missed = self.scratch.value_change(s) - jd;
                self.qp.row_lower[s] -= missed;
                self.qp.row_upper[s] -= missed;
            }
        }
        run.qp_solves += 1;
        let solved = qp::solve(
            self.qp,
            self.qp_ws,
            &self.qp_settings,
            WarmStart::FromWorkspace,
        );
        for (s, (l, u)) in saved.iter().enumerate().take(kp) {
            self.qp.row_lower[s] = *l;
            self.qp.row_upper[s] = *u;
        }
        let sol = solved.ok()?;
        run.qp_iterations += sol.iterations;
        let (xt, step) = self.take_step(x, run.settings);
        let m = self.trial_measure(&xt)?;
        Some((xt, m, step))
    }

    /// Restoration: near a solution the rows are smooth but the cost (the
    /// soil's sign-like normal force) may not be, so project onto the
    /// linearised rows with a unit proximal term instead of the cost, at
    /// most [`RESTORATION_STEPS`] times, keeping a step only if it lowers
    /// the worst violation without raising the cost by more than
    /// [`RESTORATION_COST_SLACK`]. Every step whose trial point has a finite
    /// merit is recorded in the history (one without ends the restoration).
    pub(super) fn restore<C: Clock>(
        &mut self,
        it: &mut Iterate,
        run: &mut Run<'_, C>,
    ) -> Result<(), SqpStatus> {
        let n = self.layout.len();
        for _ in 0..RESTORATION_STEPS {
            if run.out_of_time() {
                break;
            }
            self.convexify(RESTORATION_PENALTY, false)?;
            for i in 0..n {
                self.qp.gradient[i] = 0.0;
                for j in 0..n {
                    self.qp.hessian[i][j] = if i == j { 1.0 } else { 0.0 };
                }
                self.qp.x_lower[i] = (self.lo[i] - it.x[i]).clamp(-RESTORATION_RADIUS, 0.0);
                self.qp.x_upper[i] = (self.hi[i] - it.x[i]).clamp(0.0, RESTORATION_RADIUS);
            }
            run.qp_solves += 1;
            let Ok(sol) = qp::solve(self.qp, self.qp_ws, &self.qp_settings, WarmStart::Cold) else {
                break;
            };
            run.qp_iterations += sol.iterations;
            let d = self.qp_ws.x();
            let mut xt = it.x;
            for c in 0..n {
                xt[c] = (it.x[c] + d.get(c).copied().unwrap_or(0.0)).clamp(self.lo[c], self.hi[c]);
            }
            let Some(tm) = self.trial_measure(&xt) else {
                break;
            };
            if !(tm.max_normalized < it.measure.max_normalized
                && tm.cost <= it.measure.cost * (1.0 + RESTORATION_COST_SLACK))
            {
                self.record(&tm, it, sol.iterations, (false, f64::NAN), run.phase, true);
                break;
            }
            self.accept(it, xt, tm);
            self.record(&tm, it, sol.iterations, (true, f64::NAN), run.phase, true);
            if run.feasible(&it.measure) {
                break;
            }
        }
        Ok(())
    }
}
