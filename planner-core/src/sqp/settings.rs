//! What a solve may do ([`SqpSettings`]), what it returns ([`SqpOutcome`])
//! and what it records per iteration ([`IterationRecord`]).

use core::fmt;

use crate::constraints::{Family, N_FAMILIES};
use crate::params::{MAX_KEYPOINTS, NJ};
use crate::trajectory::MAX_SEGMENTS;

/// Most continuation levels ([`SqpSettings::continuation_eps_v`]).
pub const MAX_CONTINUATION: usize = 3;

/// Iterations kept in the history (the newest are dropped beyond it).
pub const MAX_HISTORY: usize = 192;

/// A monotonic clock in microseconds, for the optional time budget. The
/// planner is `no_std`: the caller brings the clock.
pub trait Clock {
    /// Microseconds since an arbitrary fixed origin, never decreasing.
    fn now_us(&self) -> u64;
}

/// No clock: the time budget never expires and times read 0.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoClock;

impl Clock for NoClock {
    fn now_us(&self) -> u64 {
        0
    }
}

/// Caps, schedules and tolerances of a solve. `Default` suits the reference
/// scenarios (7 keypoints, Q = 50).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SqpSettings {
    /// Convexifications (SQP iterations), at most [`MAX_HISTORY`] are recorded.
    pub max_iterations: usize,
    /// QP solves per convexification (trust-region retries).
    pub max_trust_steps: usize,
    /// Interior-point iterations per QP.
    pub max_qp_iterations: usize,
    /// Stop with [`SqpStatus::TimeLimit`] once this many microseconds of the
    /// [`Clock`] have passed (checked before every QP solve).
    pub time_budget_us: Option<u64>,
    /// First penalty `mu` on the scaled violations (the cost is scaled to
    /// about 1).
    pub initial_penalty: f64,
    /// Factor of each penalty increase.
    pub penalty_factor: f64,
    /// Increases before the task is declared infeasible.
    pub max_penalty_increases: usize,
    /// First trust radius on the keypoints, rad.
    pub initial_trust_radius: f64,
    /// Radius below which the current penalty is considered converged, rad.
    pub min_trust_radius: f64,
    /// Largest trust radius, rad.
    pub max_trust_radius: f64,
    /// Trust radius on the intervals per radian of keypoint radius, s/rad.
    pub interval_trust_scale: f64,
    /// Accept a step when actual / predicted merit decrease exceeds this.
    pub accept_ratio: f64,
    /// Converged when the QP predicts a merit decrease below this, relative
    /// to `1 + merit`.
    pub improvement_tolerance: f64,
    /// Relative tightening of the velocity, torque and pump-flow bounds.
    pub limit_margin: f64,
    /// A row counts as met when its violation is below this fraction of the
    /// checker's tolerance (problem.md) for its family.
    pub feasibility_fraction: f64,
    /// Cold solves first converge with the soil's velocity smoothing raised
    /// to each of these in turn (m/s, coarsest first; entries not above the
    /// problem's own smoothing are skipped), then refine at the problem's own
    /// smoothing. The normal force is sign-like in `v . n` at the reference
    /// 1e-3 m/s, which keeps the models valid only in tiny trust regions far
    /// from the optimum. All zero: no continuation.
    pub continuation_eps_v: [f64; MAX_CONTINUATION],
    /// Waypoints per segment `Q` of each continuation level (0: the solve's
    /// own `Q`; never more than it). Keypoints and intervals do not depend
    /// on `Q`, so a coarse level hands its plan on unchanged, and the final
    /// level always runs at the solve's `Q`. Default 20 for both levels:
    /// most iterations of a cold solve then cost about 40 % of a pass at
    /// the default `Q = 50`. At `Q = 10` the paper-mode cost, whose junction
    /// terms scale with `1 / h`, led Exp I without the pump limit into a
    /// local optimum 28 % worse, and Exp II in smooth mode above Exp I.
    pub continuation_waypoints_per_segment: [usize; MAX_CONTINUATION],
    /// Converged (when every row is met) once the merit fell by less than
    /// `stall_tolerance * (1 + merit)` over the last `stall_window` iterations:
    /// at the reference soil smoothing, progress near an optimum is a slow
    /// crawl of ever smaller gains. Also converged: a feasible iterate whose
    /// rejected step had been predicted to gain less than `stall_tolerance
    /// * (1 + merit)` (smaller trust regions would promise still less).
    pub stall_window: usize,
    /// See [`Self::stall_window`].
    pub stall_tolerance: f64,
    /// Damped BFGS updates of the QP Hessian after the first (Gauss-Newton)
    /// iteration; `false`: Gauss-Newton throughout.
    pub quasi_newton: bool,
    /// Paper mode: before the trust region shrinks, retry a poor step once
    /// with a least-norm correction that takes the keypoint rows it
    /// violates back onto their bounds (second-order correction, no QP
    /// solve). Over the scenarios it saves about 45 % of the paper-mode
    /// iterations at the same cost; in smooth mode (not applied there) it
    /// saves iterations but leads to worse local optima.
    pub second_order_correction: bool,
    /// Smooth mode: before the QP is solved again in a region shrunk
    /// after a rejected step, try the rejected step itself scaled back to
    /// that region (x + alpha d, judged against the QP model's value at
    /// alpha d). It is the smooth-mode counterpart of the second-order
    /// correction: a values pass instead of a QP solve per rejection,
    /// which cut the QP solves of cold smooth-mode plans by about a fifth.
    /// In paper mode (not applied there) it took the warm replans 30 %
    /// more iterations.
    pub backtrack_rejected_steps: bool,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 150,
            max_trust_steps: 6,
            max_qp_iterations: 40,
            time_budget_us: None,
            initial_penalty: 10.0,
            penalty_factor: 10.0,
            max_penalty_increases: 4,
            initial_trust_radius: 0.1,
            min_trust_radius: 1e-5,
            max_trust_radius: 0.5,
            interval_trust_scale: 2.0,
            accept_ratio: 0.1,
            improvement_tolerance: 1e-4,
            limit_margin: 3e-3,
            feasibility_fraction: 0.5,
            continuation_eps_v: [1e-1, 1e-2, 0.0],
            continuation_waypoints_per_segment: [20, 20, 0],
            stall_window: 3,
            stall_tolerance: 1e-3,
            quasi_newton: true,
            second_order_correction: true,
            backtrack_rejected_steps: true,
        }
    }
}

impl SqpSettings {
    /// The first field that is out of its range, named.
    pub fn validate(&self) -> Result<(), &'static str> {
        let positive = [
            (self.initial_penalty, "initial_penalty"),
            (self.penalty_factor - 1.0, "penalty_factor (> 1)"),
            (self.initial_trust_radius, "initial_trust_radius"),
            (self.min_trust_radius, "min_trust_radius"),
            (self.max_trust_radius, "max_trust_radius"),
            (self.interval_trust_scale, "interval_trust_scale"),
            (self.improvement_tolerance, "improvement_tolerance"),
            (self.feasibility_fraction, "feasibility_fraction"),
        ];
        for (v, what) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(what);
            }
        }
        if !(self.accept_ratio > 0.0 && self.accept_ratio < 1.0) {
            return Err("accept_ratio (in (0, 1))");
        }
        // 0 switches the stall test off; NaN used to do the same, silently.
        if !(self.stall_tolerance.is_finite() && self.stall_tolerance >= 0.0) {
            return Err("stall_tolerance (finite, >= 0)");
        }
        if !(self.limit_margin >= 0.0 && self.limit_margin < 0.5) {
            return Err("limit_margin (in [0, 0.5))");
        }
        if self
            .continuation_eps_v
            .iter()
            .any(|e| !(e.is_finite() && *e >= 0.0))
        {
            return Err("continuation_eps_v (finite, >= 0)");
        }
        if self.min_trust_radius > self.max_trust_radius {
            return Err("min_trust_radius (<= max_trust_radius)");
        }
        if self.max_iterations == 0 || self.max_trust_steps == 0 || self.max_qp_iterations == 0 {
            return Err("max_iterations, max_trust_steps, max_qp_iterations (>= 1)");
        }
        Ok(())
    }
}

/// How a solve ended. Every status except `InvalidInput` comes with the best
/// plan found (for `InvalidInput`, the input as given).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SqpStatus {
    /// No further decrease of the merit and every row met.
    Converged,
    /// [`SqpSettings::max_iterations`] reached.
    IterationLimit,
    /// [`SqpSettings::time_budget_us`] reached.
    TimeLimit,
    /// The rows of this family could not be met at the largest penalty (or
    /// the task fails the sanity check before solving).
    Infeasible(Family),
    /// A field of the input is unusable (named).
    InvalidInput(&'static str),
}

impl SqpStatus {
    /// Short name for reports: `converged`, `iteration_limit`, `time_limit`,
    /// `infeasible`, `invalid_input`.
    pub fn name(&self) -> &'static str {
        match self {
            SqpStatus::Converged => "converged",
            SqpStatus::IterationLimit => "iteration_limit",
            SqpStatus::TimeLimit => "time_limit",
            SqpStatus::Infeasible(_) => "infeasible",
            SqpStatus::InvalidInput(_) => "invalid_input",
        }
    }
}

impl fmt::Display for SqpStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SqpStatus::Infeasible(family) => write!(f, "infeasible ({family})"),
            SqpStatus::InvalidInput(what) => write!(f, "invalid input: {what}"),
            other => f.write_str(other.name()),
        }
    }
}

/// The result of [`super::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct SqpOutcome {
    /// How it ended.
    pub status: SqpStatus,
    /// Keypoints, rad.
    pub keypoints: heapless::Vec<[f64; NJ], MAX_KEYPOINTS>,
    /// Intervals, s.
    pub intervals: heapless::Vec<f64, MAX_SEGMENTS>,
    /// Torque cost `J` (problem.md), N^2 m^2 s; NaN for `InvalidInput`.
    pub torque_cost: f64,
    /// Convexifications done, over both phases (the history also holds the
    /// restoration steps, marked).
    pub iterations: usize,
    /// QP solves done (including rejected steps).
    pub qp_solves: usize,
    /// Interior-point iterations over all QP solves.
    pub qp_iterations: usize,
    /// Largest row violation in units of the checker's tolerance for its
    /// family (<= [`SqpSettings::feasibility_fraction`]: met).
    pub max_violation: f64,
    /// The family of that row (`None` when nothing is violated).
    pub worst_family: Option<Family>,
    /// Final penalty `mu`.
    pub penalty: f64,
    /// Final trust radius, rad.
    pub trust_radius: f64,
    /// Whether the QP started from the previous solve's point.
    pub warm_started: bool,
    /// Wall time by the [`Clock`], microseconds.
    pub solve_time_us: u64,
}

/// One convexification, after its accepted (or last rejected) step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationRecord {
    /// Torque cost at the iterate, N^2 m^2 s.
    pub cost: f64,
    /// Merit `c J + mu sum viol / s` at the iterate (dimensionless).
    pub merit: f64,
    /// Largest violation per family ([`Family::index`]), in the family's
    /// units (tightened bounds for velocity, torque, pump flow).
    pub max_violation: [f64; N_FAMILIES],
    /// Trust radius after the iteration, rad.
    pub trust_radius: f64,
    /// Penalty during the iteration.
    pub penalty: f64,
    /// Interior-point iterations of this convexification's QP solves.
    pub qp_iterations: usize,
    /// Whether a step was accepted.
    pub accepted: bool,
    /// Actual over predicted merit decrease of the last step judged (the
    /// accepted one, else the last rejected one); NaN when no step was
    /// judged (the QP predicted no decrease, or a restoration step).
    pub ratio: f64,
    /// Which phase of the solve.
    pub phase: Phase,
    /// A restoration step (not counted in [`SqpOutcome::iterations`]).
    pub restoration: bool,
}

/// The phase of a solve an [`IterationRecord`] belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Cold solves: on the soil with the coarser velocity smoothing
    /// ([`SqpSettings::continuation_eps_v`]) and with the level's waypoints
    /// per segment ([`SqpSettings::continuation_waypoints_per_segment`]);
    /// its costs are those of that discretisation.
    Continuation,
    /// At the problem's own smoothing and the solve's `Q` (every warm
    /// solve is only this).
    Final,
}
