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
/// Most keypoint rows in one second-order correction (more: no
/// correction). On the 24 paper-mode solves of `sqp_sweep -- both` from
/// the scenarios' starts a capacity of 16 changed no plan, one of 8 did.
pub(super) const CORRECTION_ROWS: usize = 24;
/// Ridge of the correction's Gram matrix, relative to its largest diagonal
/// entry (dependent rows, more rows than free variables).
const CORRECTION_RIDGE: f64 = 1e-8;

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
    /// surface contact), add the least-norm correction
    /// `d_c = A' (A A')^-1 delta` that moves those rows, to first order,
    /// from their values at `x + d` to where they belong, so that the new
    /// step lands on the curved rows instead of beside them. `A` holds the
    /// keypoint rows (QP scaling, free columns) that are violated at
    /// `x + d` (`delta`: back onto the violated bound) or that the QP's
    /// step holds at a bound (`delta = 0`: they stay where they are). The
    /// grouped per-state rows are left out: their worst state may differ at
    /// `x + d`. `d + d_c` is clipped to the QP's box (trust region and
    /// variable bounds). No QP is solved: the correction costs one Gram
    /// matrix and one Cholesky factorisation of at most
    /// [`CORRECTION_ROWS`] rows, then the values pass at the corrected
    /// point (the QP-based correction, the same QP with the rows shifted by
    /// what their linearisation missed, took an interior-point solve of
    /// about ten Newton steps, 35-45 % of the paper-mode Newton steps).
    /// Returns the corrected point, its measure and its step in radius
    /// units; `None` when no row needs correcting, more than
    /// [`CORRECTION_ROWS`] rows would take part, or the numbers break down.
    pub(super) fn second_order_correction<C: Clock>(
        &mut self,
        x: &[f64; MAX_VARIABLES],
        run: &mut Run<'_, C>,
    ) -> Option<([f64; MAX_VARIABLES], Measure, f64)> {
        let n = self.layout.len();
        let qp = &*self.qp;
        let mut d = [0.0; MAX_VARIABLES];
        for (dc, v) in d.iter_mut().zip(self.qp_ws.x()).take(n) {
            *dc = *v;
        }
        let free: [bool; MAX_VARIABLES] =
            core::array::from_fn(|c| c < n && qp.x_lower[c] < qp.x_upper[c]);
        let mut rows = [0usize; CORRECTION_ROWS];
        let mut delta = [0.0; CORRECTION_ROWS];
        let mut na = 0;
        for s in 0..self.slots.keypoint_rows().min(M) {
            let a = &qp.rows[s];
            let (lower, upper) = (qp.row_lower[s], qp.row_upper[s]);
            let predicted: f64 = (0..n).map(|c| a[c] * d[c]).sum();
            let actual = self.scratch.value_change(s);
            let at_bound = 1e-7 * (1.0 + libm::fabs(predicted));
            let target = if actual > upper {
                upper
            } else if actual < lower {
                lower
            } else if predicted >= upper - at_bound || predicted <= lower + at_bound {
                actual
            } else {
                continue;
            };
            if na == CORRECTION_ROWS {
                return None;
            }
            rows[na] = s;
            delta[na] = target - actual;
            na += 1;
        }
        let delta_ok = delta[..na].iter().all(|v| v.is_finite());
        if na == 0 || !delta_ok || delta[..na].iter().all(|v| *v == 0.0) {
            return None;
        }
        let y = least_norm_multipliers(qp, &rows[..na], &free, n, &delta)?;
        if y[..na].iter().all(|v| *v == 0.0) {
            return None;
        }
        let mut xt = *x;
        let mut step = 0.0_f64;
        for c in 0..n {
            let mut dc = d[c];
            if free[c] {
                for (i, &s) in rows[..na].iter().enumerate() {
                    dc += qp.rows[s][c] * y[i];
                }
                dc = dc.clamp(qp.x_lower[c], qp.x_upper[c]);
            }
            xt[c] = (x[c] + dc).clamp(self.lo[c], self.hi[c]);
            let unit = if c < self.layout.interval(0) {
                1.0
            } else {
                run.settings.interval_trust_scale
            };
            step = step.max(libm::fabs(dc) / unit);
        }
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

/// `y = (A A' + ridge I)^-1 delta` for the rows `rows` of the QP (free
/// columns only), by Cholesky on the stack (`CORRECTION_ROWS^2` floats,
/// 4.6 KB). A row with no free column to move it gets a zero
/// multiplier; `None` if a number is not finite or a pivot not positive.
fn least_norm_multipliers<const N: usize, const M: usize>(
    qp: &qp::QpProblem<N, M>,
    rows: &[usize],
    free: &[bool; MAX_VARIABLES],
    n: usize,
    delta: &[f64; CORRECTION_ROWS],
) -> Option<[f64; CORRECTION_ROWS]> {
    let k = rows.len().min(CORRECTION_ROWS);
    let mut g = [[0.0; CORRECTION_ROWS]; CORRECTION_ROWS];
    let mut largest: f64 = 0.0;
    for i in 0..k {
        for j in 0..=i {
            let (ai, aj) = (&qp.rows[rows[i]], &qp.rows[rows[j]]);
            let mut acc = 0.0;
            for c in 0..n.min(N) {
                if free[c] {
                    acc += ai[c] * aj[c];
                }
            }
            g[i][j] = acc;
        }
        largest = largest.max(g[i][i]);
    }
    if !g[..k].iter().all(|r| r[..k].iter().all(|v| v.is_finite())) {
        return None;
    }
    // A row that no free variable moves stays out: its multiplier is 0
    // (with only the ridge for a pivot it would be huge, for no step).
    let mut y = *delta;
    for i in 0..k {
        if g[i][i] <= CORRECTION_RIDGE * largest {
            g[i][..i].fill(0.0);
            for r in g[i + 1..k].iter_mut() {
                r[i] = 0.0;
            }
            g[i][i] = 1.0;
            y[i] = 0.0;
        }
    }
    let ridge = CORRECTION_RIDGE * largest;
    // Lower-triangular factor L L' in place.
    for j in 0..k {
        let mut pivot = g[j][j] + ridge;
        for p in 0..j {
            pivot -= g[j][p] * g[j][p];
        }
        if pivot.is_nan() || pivot <= 0.0 {
            return None;
        }
        let r = libm::sqrt(pivot);
        g[j][j] = r;
        for i in j + 1..k {
            let mut v = g[i][j];
            for p in 0..j {
                v -= g[i][p] * g[j][p];
            }
            g[i][j] = v / r;
        }
    }
    for i in 0..k {
        for p in 0..i {
            y[i] -= g[i][p] * y[p];
        }
        y[i] /= g[i][i];
    }
    for i in (0..k).rev() {
        for p in i + 1..k {
            y[i] -= g[p][i] * y[p];
        }
        y[i] /= g[i][i];
    }
    y.iter().all(|v| v.is_finite()).then_some(y)
}

#[cfg(test)]
mod tests {
    use super::{least_norm_multipliers, CORRECTION_ROWS};
    use crate::constraints::MAX_VARIABLES;
    use crate::qp::QpProblem;

    fn problem(rows: &[[f64; 4]]) -> QpProblem<MAX_VARIABLES, 4> {
        let mut qp = QpProblem::zeroed();
        qp.n = 4;
        qp.m = rows.len();
        for (r, row) in qp.rows.iter_mut().zip(rows) {
            r[..4].copy_from_slice(row);
        }
        qp
    }

    fn correction(qp: &QpProblem<MAX_VARIABLES, 4>, y: &[f64], free: &[bool]) -> [f64; 4] {
        core::array::from_fn(|c| {
            if !free[c] {
                return 0.0;
            }
            (0..qp.m).map(|i| qp.rows[i][c] * y[i]).sum()
        })
    }

    /// Two independent rows over three free columns (the fourth pinned):
    /// the step `A' y` meets `A d = delta` on the free columns, ignores the
    /// pinned one, and is the least-norm such step (by hand: `A A' =
    /// diag(2, 4)`, so `y = (0.15, -0.1)`).
    #[test]
    fn the_correction_is_the_least_norm_step_onto_the_rows() {
        let qp = problem(&[[1.0, 0.0, 1.0, 5.0], [0.0, 2.0, 0.0, 7.0]]);
        let mut free = [false; MAX_VARIABLES];
        free[..3].fill(true);
        let mut delta = [0.0; CORRECTION_ROWS];
        delta[..2].copy_from_slice(&[0.3, -0.4]);
        let y = least_norm_multipliers(&qp, &[0, 1], &free, 4, &delta).unwrap();
        assert!(
            (y[0] - 0.15).abs() < 1e-7 && (y[1] + 0.1).abs() < 1e-7,
            "{y:?}"
        );
        let d = correction(&qp, &y[..2], &free);
        assert_eq!(d[3], 0.0);
        for (i, want) in [0.3, -0.4].iter().enumerate() {
            let got: f64 = (0..3).map(|c| qp.rows[i][c] * d[c]).sum();
            assert!((got - want).abs() < 1e-7, "row {i}: {got} against {want}");
        }
        assert!(
            (d[0] - 0.15).abs() < 1e-7 && (d[1] + 0.2).abs() < 1e-7 && (d[2] - 0.15).abs() < 1e-7
        );
    }

    /// The same row twice (more rows than the data can tell apart) is
    /// solved through the ridge, with both rows met; a NaN gives no
    /// correction instead of a NaN step, and a row with no free column
    /// stays out of it.
    #[test]
    fn dependent_rows_are_met_and_bad_numbers_give_no_correction() {
        let qp = problem(&[[1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]]);
        let free = [true; MAX_VARIABLES];
        let mut delta = [0.0; CORRECTION_ROWS];
        delta[..2].copy_from_slice(&[0.2, 0.2]);
        let y = least_norm_multipliers(&qp, &[0, 1], &free, 4, &delta).unwrap();
        let d = correction(&qp, &y[..2], &free);
        assert!((d[0] + d[1] - 0.2).abs() < 1e-6, "{d:?}");

        let bad = problem(&[[f64::NAN, 1.0, 0.0, 0.0]]);
        assert!(least_norm_multipliers(&bad, &[0], &free, 4, &delta).is_none());
        let pinned = problem(&[[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0]]);
        let mut only_last = [false; MAX_VARIABLES];
        only_last[3] = true;
        let y = least_norm_multipliers(&pinned, &[0, 1], &only_last, 4, &delta).unwrap();
        assert_eq!(y[0], 0.0, "a row on pinned columns only stays out");
        assert!((y[1] - 0.05).abs() < 1e-7, "{y:?}");
    }
}
