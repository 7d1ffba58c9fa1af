//! TrajOpt-style sequential convex optimisation of a dig trajectory
//! (Schulman et al. 2014), bounded and allocation-free.
//!
//! # The method
//!
//! Each iteration convexifies the problem of `problem.md` at the current
//! keypoints and intervals `x` and solves one QP for the step `d`:
//!
//! ```text
//! minimise  c (J(x) + g'd + 0.5 d' H d)  +  mu sum_rows dist(v_r + a_r'd, [l_r, u_r]) / s_r
//! subject to  joint limits of the keypoints, interval bounds        (hard bounds)
//!             |d_k| <= Delta (rad),  |d_T| <= Delta * interval_trust_scale (s)   (trust region)
//! ```
//!
//! * **Cost**: Gauss-Newton on the residuals `r = sqrt(w) tau_j` of every
//!   trajectory state, so `H = 2 sum dr dr'` is positive semi-definite and the
//!   gradient is exact (including `d w / d T`). `c = 1 / J(x_0)` scales the cost
//!   to order one.
//! * **Constraints**: every row becomes an exact l1 penalty (a soft QP row,
//!   see [`crate::qp`]), scaled by `s_r` (the limit for velocity, torque
//!   and pump flow; 1 for the geometric rows). Rows evaluated at every state
//!   (velocity, torque, pump flow, smooth-mode joint limits) are **grouped**
//!   by (family, segment, joint): only the two worst states of each group
//!   enter the QP and the merit, so a 7-keypoint plan with about 300 states
//!   has 228 QP rows (smooth mode, pump limit on) instead of about 5 000.
//!   Joint limits of keypoints and the interval bounds are hard bounds of
//!   the QP.
//! * **Trust region** with accept / reject on the true merit
//!   `phi = c J + mu sum viol / s` (the same grouping): a step is accepted when
//!   the actual decrease is at least [`SqpSettings::accept_ratio`] of the
//!   decrease the QP predicted; the radius grows after good steps and shrinks
//!   after rejected ones.
//! * **Penalty loop**: when the QP predicts no further decrease (or the radius
//!   collapses) and a row is still violated, `mu` grows by
//!   [`SqpSettings::penalty_factor`], at most
//!   [`SqpSettings::max_penalty_increases`] times; then the task is reported
//!   [`SqpStatus::Infeasible`] naming the worst family.
//! * **Margins**: velocity, torque and pump-flow bounds are tightened by
//!   [`SqpSettings::limit_margin`] so that the 1 ms checker, which also
//!   evaluates between the plan's waypoints, finds the plan feasible.
//!
//! # Bounds on the work
//!
//! At most [`SqpSettings::max_iterations`] convexifications, each with at most
//! [`SqpSettings::max_trust_steps`] QP solves of at most
//! [`SqpSettings::max_qp_iterations`] interior-point iterations, and an
//! optional wall-clock budget read from a [`Clock`] before every QP solve.
//! One convexification costs one evaluation of every row with Jacobians; one
//! trial step costs one evaluation of the values.
//!
//! # Two cores
//!
//! Those evaluations are most of a solve's time, and the states are
//! independent of each other: every pass after the first of a level takes
//! the states of the first half of the segments and those of the second
//! half separately, each half with its own scratch and its own QP rows, and
//! adds the second half's cost, gradient and Gauss-Newton matrix to the
//! first's. [`solve_forked`] hands the halves to a [`crate::fork::Fork`],
//! which may run them on two threads; [`solve`] runs them one after the
//! other. The split and the order of the sums do not depend on the `Fork`,
//! so the plan is the same bit for bit.
//!
//! # Warm start
//!
//! `warm = true` keeps the QP's primal-dual point and the penalty of the
//! previous solve in the same [`SqpWorkspace`] and skips the continuation
//! levels; the trust radius starts again at its initial value (the radius a
//! solve converged in is far smaller than the move a new terrain asks for).
//! Start it from the previous plan moved onto the new terrain by
//! [`shift_onto_terrain`].
//!
//! Files: `settings.rs` (settings, status, outcome, history), `rows.rs`
//! (row grouping, the QP's rows and the merit, the split in halves), `solve.rs` (the levels of
//! a solve and its outcome), `level.rs` (one level: set-up, variable
//! bounds, convexify, trust-region steps, penalty increases, the error
//! statuses), `correction.rs` (second-order
//! correction, restoration), `hessian.rs` (Gauss-Newton and damped BFGS),
//! `shift.rs` (warm-start shift), `workspace.rs` (memory).

mod correction;
mod hessian;
mod level;
mod rows;
mod settings;
mod shift;
mod solve;
mod workspace;

pub use settings::{
    Clock, IterationRecord, NoClock, Phase, SqpOutcome, SqpSettings, SqpStatus, MAX_CONTINUATION,
    MAX_HISTORY,
};
pub use shift::{dug_profile, shift_onto_terrain, ShiftError, CUT_BIN, MAX_CUT_POINTS};
pub use solve::{solve, solve_forked};
pub use workspace::{DefaultSqpWorkspace, SqpWorkspace, SQP_ROWS};
