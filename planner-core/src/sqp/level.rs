//! One level of a solve (a continuation level or the final one): convexify
//! at the iterate, trust-region steps on that QP, penalty increases, and
//! restoration when the merit has converged with rows still violated.

use super::hessian::QuasiNewton;
use super::rows::{pass, HalfScratch, Measure, PassError, PassScratch, Slots, Target};
use super::settings::{Clock, IterationRecord, Phase, SqpSettings, SqpStatus, MAX_HISTORY};
use super::workspace::SqpWorkspace;
use crate::constraints::{
    check_scenario, check_task, ConstraintError, Family, Problem, VariableLayout, Workspace,
    MAX_VARIABLES,
};
use crate::fork::Fork;
use crate::params::{IntervalMode, NJ};
use crate::qp::{self, QpProblem, QpSettings, QpWorkspace, WarmStart};
use crate::terrain::Surface;
use crate::trajectory::{InterpolationMode, Trajectory, TrajectoryError};

/// Entries of the stall test's ring of merits (window + 1 at most).
const MERIT_RING: usize = 8;
/// A step whose actual / predicted merit decrease is below this, with the
/// violation grown, gets a second-order correction.
const SOC_BELOW_RATIO: f64 = 0.75;

/// What the levels of one solve share: caps, clock and counters.
pub(super) struct Run<'s, C: Clock> {
    pub(super) phase: Phase,
    pub(super) settings: &'s SqpSettings,
    pub(super) clock: &'s C,
    /// The clock at the solve's start, us.
    pub(super) start_us: u64,
    /// Convexifications so far, over all levels.
    pub(super) iterations: usize,
    pub(super) qp_solves: usize,
    pub(super) qp_iterations: usize,
    /// The latest level's first QP started from the workspace's point.
    pub(super) warm_started: bool,
    /// Runs the two halves of each pass.
    pub(super) fork: &'s dyn Fork,
}

impl<C: Clock> Run<'_, C> {
    /// The time budget, if any, is used up.
    pub(super) fn out_of_time(&self) -> bool {
        self.settings
            .time_budget_us
            .is_some_and(|b| self.clock.now_us().saturating_sub(self.start_us) >= b)
    }

    /// Every row of `m` is met (within the checker-tolerance fraction).
    pub(super) fn feasible(&self, m: &Measure) -> bool {
        m.max_normalized <= self.settings.feasibility_fraction
    }
}

/// A level's result: status, variables, their measure, final penalty and
/// trust radius.
pub(super) type Solved = (SqpStatus, [f64; MAX_VARIABLES], Measure, f64, f64);

/// The iterate of a level with its penalty and trust radius (rad on the
/// keypoints).
pub(super) struct Iterate {
    pub(super) x: [f64; MAX_VARIABLES],
    pub(super) measure: Measure,
    pub(super) penalty: f64,
    pub(super) radius: f64,
}

/// A level's fixed data and the parts of the workspace it holds for its
/// whole run.
pub(super) struct Level<'a, 'p, S: Surface + ?Sized, const E: usize, const M: usize> {
    pub(super) problem: &'a Problem<'p, S, E>,
    pub(super) mode: InterpolationMode,
    pub(super) layout: VariableLayout,
    /// Variable bounds, rad and s.
    pub(super) lo: [f64; MAX_VARIABLES],
    pub(super) hi: [f64; MAX_VARIABLES],
    pub(super) margin: f64,
    pub(super) qp_settings: QpSettings,
    /// Scales the torque cost to about 1 at the level's start.
    pub(super) cost_scale: f64,
    /// A caller's warm start (or the previous level's): the first QP starts
    /// from the workspace's point.
    pub(super) warm: bool,
    /// No QP of this level solved yet.
    pub(super) first_qp: bool,
    pub(super) qp: &'a mut QpProblem<MAX_VARIABLES, M>,
    pub(super) qp_ws: &'a mut QpWorkspace<MAX_VARIABLES, M>,
    pub(super) rows: &'a mut Workspace,
    /// The second half's scratch of each pass.
    pub(super) half: &'a mut HalfScratch<MAX_VARIABLES>,
    /// The solve's [`Run::fork`].
    pub(super) fork: &'a dyn Fork,
    /// The iterate's trajectory.
    pub(super) traj: &'a mut Trajectory,
    /// The trial point's trajectory.
    pub(super) trial: &'a mut Trajectory,
    pub(super) slots: &'a mut Slots,
    pub(super) scratch: &'a mut PassScratch<M>,
    pub(super) history: &'a mut heapless::Vec<IterationRecord, MAX_HISTORY>,
    pub(super) quasi: &'a mut QuasiNewton,
}

/// How the trust-region steps on one QP ended.
struct Steps {
    accepted: bool,
    /// Nothing more to gain at this penalty: the QP predicts too little,
    /// the region collapsed, or an accepted step gained too little at a
    /// feasible iterate.
    converged: bool,
    /// A feasible iterate's rejected step was promised less than the stall
    /// tolerance.
    stalled: bool,
    timed_out: bool,
    qp_iterations: usize,
    /// Actual / predicted decrease of the last judged step (NaN: none).
    ratio: f64,
}

impl<S: Surface + ?Sized, const E: usize, const M: usize> Level<'_, '_, S, E, M> {
    /// The merit's parts at `xt`, evaluated on the trial trajectory; `None`
    /// when `xt` makes no trajectory, the pass fails or its cost or
    /// violation is not finite (a step to such a point is rejected).
    pub(super) fn trial_measure(&mut self, xt: &[f64; MAX_VARIABLES]) -> Option<Measure> {
        let (kt, tt) = self.layout.unpack(&xt[..self.layout.len()]);
        self.trial.update(&kt, &tt).ok()?;
        pass(
            self.problem,
            self.trial,
            self.rows,
            self.half,
            self.fork,
            self.slots,
            self.scratch,
            self.margin,
            Target::<MAX_VARIABLES, M>::Merit,
        )
        .ok()
        .filter(|m| m.cost.is_finite() && m.violation.is_finite())
    }

    /// Builds the QP at the iterate for `penalty` and returns the merit's
    /// parts there.
    pub(super) fn convexify(
        &mut self,
        penalty: f64,
        gauss_newton: bool,
    ) -> Result<Measure, SqpStatus> {
        pass(
            self.problem,
            self.traj,
            self.rows,
            self.half,
            self.fork,
            self.slots,
            self.scratch,
            self.margin,
            Target::Qp {
                qp: self.qp,
                cost_scale: self.cost_scale,
                penalty,
                gauss_newton,
            },
        )
        .map_err(pass_status)
    }

    /// Makes the trial point (whose trajectory was evaluated last) the
    /// iterate.
    pub(super) fn accept(&mut self, it: &mut Iterate, xt: [f64; MAX_VARIABLES], m: Measure) {
        it.x = xt;
        core::mem::swap(self.traj, self.trial);
        it.measure = m;
    }

    /// Accepts the trial point `xt` (measure `m`; the merit falls from
    /// `phi` to `phi_t`): the quasi-Newton pair, the iterate, and the stall
    /// test at a feasible point.
    fn take<C: Clock>(
        &mut self,
        it: &mut Iterate,
        xt: [f64; MAX_VARIABLES],
        m: Measure,
        (phi, phi_t): (f64, f64),
        run: &Run<'_, C>,
        out: &mut Steps,
    ) {
        self.quasi.accepted(self.qp_ws.row_multipliers());
        self.accept(it, xt, m);
        out.accepted = true;
        if phi - phi_t <= run.settings.improvement_tolerance * (1.0 + libm::fabs(phi))
            && run.feasible(&it.measure)
        {
            out.converged = true;
        }
    }

    /// Appends a history record for the measure `m` (the newest records are
    /// dropped once the history is full).
    pub(super) fn record(
        &mut self,
        m: &Measure,
        it: &Iterate,
        qp_iterations: usize,
        (accepted, ratio): (bool, f64),
        phase: Phase,
        restoration: bool,
    ) {
        let _ = self.history.push(IterationRecord {
            cost: m.cost,
            merit: m.merit(self.cost_scale, it.penalty),
            max_violation: m.family_max,
            trust_radius: it.radius,
            penalty: it.penalty,
            qp_iterations,
            accepted,
            ratio,
            phase,
            restoration,
        });
    }

    /// Up to `max_trust_steps` QP solves on the model built at the iterate
    /// (`base` its measure, `phi` its merit), shrinking the region after
    /// each rejected step; accepts the first step that earns enough of its
    /// predicted decrease and adjusts the radius.
    fn trust_steps<C: Clock>(
        &mut self,
        it: &mut Iterate,
        base: &Measure,
        phi: f64,
        run: &mut Run<'_, C>,
    ) -> Steps {
        let settings = run.settings;
        let n = self.layout.len();
        let model_zero = it.penalty * base.violation;
        let mut out = Steps {
            accepted: false,
            converged: false,
            stalled: false,
            timed_out: false,
            qp_iterations: 0,
            ratio: f64::NAN,
        };
        for _ in 0..settings.max_trust_steps {
            if run.out_of_time() {
                out.timed_out = true;
                break;
            }
            for c in 0..n {
                let is_interval = c >= self.layout.interval(0);
                let r = if is_interval {
                    it.radius * settings.interval_trust_scale
                } else {
                    it.radius
                };
                self.qp.x_lower[c] = (self.lo[c] - it.x[c]).max(-r).min(0.0);
                self.qp.x_upper[c] = (self.hi[c] - it.x[c]).min(r).max(0.0);
            }
            let start = if self.first_qp && !self.warm {
                WarmStart::Cold
            } else {
                WarmStart::FromWorkspace
            };
            run.qp_solves += 1;
            let sol = match qp::solve(self.qp, self.qp_ws, &self.qp_settings, start) {
                Ok(s) => s,
                Err(_) => {
                    it.radius *= 0.3;
                    self.qp_ws.clear_warm_start();
                    if it.radius < settings.min_trust_radius {
                        out.converged = true;
                        break;
                    }
                    continue;
                }
            };
            if self.first_qp {
                run.warm_started = sol.warm_started;
            }
            self.first_qp = false;
            out.qp_iterations += sol.iterations;
            run.qp_iterations += sol.iterations;
            let predicted = model_zero - sol.objective;
            let enough = predicted > settings.improvement_tolerance * (1.0 + libm::fabs(phi));
            if !enough {
                out.converged = true;
                break;
            }
            let (mut xt, mut step) = self.take_step(&it.x, settings);
            let Some(mut tm) = self.trial_measure(&xt) else {
                it.radius *= 0.3;
                continue;
            };
            let mut phi_t = tm.merit(self.cost_scale, it.penalty);
            let mut ratio = (phi - phi_t) / predicted;
            if settings.second_order_correction
                && self.mode == InterpolationMode::Paper
                && ratio < SOC_BELOW_RATIO
                && tm.violation > base.violation
                && !run.out_of_time()
            {
                let mut corrected = false;
                if let Some((xc, mc, sc)) = self.second_order_correction(&it.x, run) {
                    let phi_c = mc.merit(self.cost_scale, it.penalty);
                    let ratio_c = (phi - phi_c) / predicted;
                    if ratio_c > ratio {
                        xt = xc;
                        tm = mc;
                        phi_t = phi_c;
                        ratio = ratio_c;
                        step = sc;
                        corrected = true;
                    }
                }
                // The correction moved the trial trajectory; it must hold
                // the kept `xt` again.
                if !corrected {
                    let (kt, tt) = self.layout.unpack(&xt[..n]);
                    if self.trial.update(&kt, &tt).is_err() {
                        it.radius *= 0.3;
                        continue;
                    }
                }
            }
            out.ratio = ratio;
            if ratio > settings.accept_ratio {
                let radius = it.radius;
                self.take(it, xt, tm, (phi, phi_t), run, &mut out);
                if ratio > 0.75 && step > 0.9 * radius {
                    it.radius = (radius * 2.0).min(settings.max_trust_radius);
                } else if ratio < 0.25 {
                    it.radius = 0.5 * radius;
                }
                break;
            }
            // At a feasible iterate, a rejected step whose model promised
            // less than the stall test's tolerance ends the solve: smaller
            // regions promise less still, and the stall test would accept
            // that little progress anyway. (Without this, the tail of a
            // solve spent up to three iterations of six rejected QPs each
            // against the curvature of the rows.)
            if run.feasible(&it.measure)
                && predicted < settings.stall_tolerance * (1.0 + libm::fabs(phi))
            {
                out.stalled = true;
                break;
            }
            // Shrink below the rejected step: when the step was inside the
            // region, shrinking only the radius would give the same QP
            // solution again.
            it.radius = 0.3 * it.radius.min(step);
            if it.radius < settings.min_trust_radius {
                out.converged = true;
                break;
            }
            if !(settings.backtrack_rejected_steps
                && self.mode == InterpolationMode::Smooth
                && !run.out_of_time())
            {
                continue;
            }
            if let Some((xs, ms, ratio_s)) =
                self.backtrack(it, &xt, step, model_zero, phi, settings)
            {
                out.ratio = ratio_s;
                if ratio_s > settings.accept_ratio {
                    let phi_s = ms.merit(self.cost_scale, it.penalty);
                    self.take(it, xs, ms, (phi, phi_s), run, &mut out);
                    break;
                }
                // Rejected too: the next QP gets a region below this step.
                it.radius *= 0.3;
                if it.radius < settings.min_trust_radius {
                    out.converged = true;
                    break;
                }
            }
        }
        out
    }
}

/// Runs one level from `keypoints` (rad) and `intervals` (s) at `Q =
/// q_per_segment`: iterations until convergence, a cap, the time budget or
/// an infeasible verdict.
#[allow(clippy::too_many_arguments)]
pub(super) fn solve_level<S: Surface + ?Sized, const E: usize, const M: usize, C: Clock>(
    problem: &Problem<'_, S, E>,
    mode: InterpolationMode,
    q_per_segment: usize,
    keypoints: &[[f64; NJ]],
    intervals: &[f64],
    warm: bool,
    ws: &mut SqpWorkspace<M>,
    run: &mut Run<'_, C>,
) -> Result<Solved, SqpStatus> {
    let settings = run.settings;
    settings.validate().map_err(SqpStatus::InvalidInput)?;
    check_scenario(problem.scenario)
        .and_then(|()| check_task(problem.model, problem.scenario))
        .map_err(|e| pass_status(PassError::Constraints(e)))?;
    let traj = Trajectory::new(mode, q_per_segment, keypoints, intervals)
        .map_err(|e| SqpStatus::InvalidInput(trajectory_field(&e)))?;
    if keypoints.len() < crate::constraints::MIN_KEYPOINTS {
        return Err(SqpStatus::InvalidInput("keypoints: fewer than 5"));
    }
    let layout = VariableLayout::new(keypoints.len());
    let n = layout.len();
    let mut x = layout.pack(keypoints, intervals);
    let (lo, hi) = variable_bounds(problem, &layout, &x);
    for c in 0..n {
        if lo[c].is_nan() || hi[c].is_nan() || lo[c] > hi[c] {
            return Err(SqpStatus::InvalidInput(
                "scenario: interval bounds or joint limits",
            ));
        }
        x[c] = x[c].clamp(lo[c], hi[c]);
    }
    let (k0, t0) = layout.unpack(&x[..n]);
    ws.traj = Some(traj);
    ws.trial = ws.traj.clone();
    let SqpWorkspace {
        qp: qp_data,
        qp_ws,
        rows,
        half,
        traj,
        trial,
        slots,
        scratch,
        history,
        last_penalty,
        quasi,
    } = ws;
    let (Some(traj), Some(trial)) = (traj.as_mut(), trial.as_mut()) else {
        return Err(SqpStatus::InvalidInput("keypoints"));
    };
    traj.update(&k0, &t0)
        .map_err(|e| SqpStatus::InvalidInput(trajectory_field(&e)))?;

    let margin = settings.limit_margin;
    slots.len = 0;
    let measure = pass(
        problem,
        traj,
        rows,
        half,
        run.fork,
        slots,
        scratch,
        margin,
        Target::<MAX_VARIABLES, M>::Merit,
    )
    .map_err(pass_status)?;
    if !measure.cost.is_finite() {
        return Err(SqpStatus::InvalidInput("keypoints: torque cost not finite"));
    }
    // A warm start keeps the penalty but not the radius: the last radius is
    // the one the previous solve converged in, while the new terrain (or the
    // next continuation level) moves the optimum by far more than that; a
    // kept radius made the warm replan crawl (34 iterations against 13).
    let penalty = match (*last_penalty, warm) {
        (Some(p), true) => p.max(settings.initial_penalty),
        _ => settings.initial_penalty,
    };
    if !warm {
        qp_ws.clear_warm_start();
    }
    quasi.reset();
    let mut lv = Level {
        problem,
        mode,
        layout,
        lo,
        hi,
        margin,
        qp_settings: QpSettings {
            max_iterations: settings.max_qp_iterations,
            feasibility_tolerance: 1e-7,
            gap_tolerance: 1e-7,
            ..QpSettings::default()
        },
        cost_scale: 1.0 / measure.cost.max(1.0),
        warm,
        first_qp: true,
        qp: qp_data,
        qp_ws,
        rows,
        half,
        fork: run.fork,
        traj,
        trial,
        slots,
        scratch,
        history,
        quasi,
    };
    let mut it = Iterate {
        x,
        measure,
        penalty,
        radius: settings.initial_trust_radius,
    };
    let status = iterate(&mut lv, &mut it, run)?;
    if status == SqpStatus::IterationLimit && !run.feasible(&it.measure) {
        lv.restore(&mut it, run)?;
    }
    *last_penalty = Some(it.penalty);
    Ok((status, it.x, it.measure, it.penalty, it.radius))
}

/// The iterations of a level, from `it` at the level's start.
fn iterate<S: Surface + ?Sized, const E: usize, const M: usize, C: Clock>(
    lv: &mut Level<'_, '_, S, E, M>,
    it: &mut Iterate,
    run: &mut Run<'_, C>,
) -> Result<SqpStatus, SqpStatus> {
    let settings = run.settings;
    let mut increases = 0usize;
    // Merits of the last accepted iterates (stall test); a rejection or a
    // penalty change restarts the window.
    let mut merits = [0.0; MERIT_RING];
    let mut accepted_count = 0usize;
    // Whether the current model was restarted at the last convergence.
    let mut fresh_model = false;
    // Whether a step was accepted since the model was last restarted (a
    // restart with nothing learnt since would repeat the same QPs).
    let mut accepted_since_reset = false;
    // Whether the QP holds the convexification at the iterate for its
    // penalty.
    let mut qp_current = false;
    let mut base = it.measure;

    loop {
        if run.iterations >= settings.max_iterations {
            return Ok(SqpStatus::IterationLimit);
        }
        if run.out_of_time() {
            return Ok(SqpStatus::TimeLimit);
        }
        run.iterations += 1;
        let phi = it.measure.merit(lv.cost_scale, it.penalty);
        // After an iteration that accepted nothing, the iterate, the penalty
        // and the model are those of the QP already built: only the trust
        // region changes.
        if !qp_current {
            let gauss_newton = !settings.quasi_newton || !lv.quasi.has_matrix();
            base = lv.convexify(it.penalty, gauss_newton)?;
            it.measure = base;
            lv.scratch.keep_iterate_values();
            if settings.quasi_newton {
                lv.quasi.apply(lv.qp, &it.x, lv.slots.keypoint_rows());
            }
            qp_current = true;
        }
        let steps = lv.trust_steps(it, &base, phi, run);
        if steps.accepted {
            accepted_since_reset = true;
            qp_current = false;
        }
        lv.record(
            &it.measure,
            it,
            steps.qp_iterations,
            (steps.accepted, steps.ratio),
            run.phase,
            false,
        );
        if steps.timed_out {
            return Ok(SqpStatus::TimeLimit);
        }
        if steps.accepted {
            merits[run.iterations % MERIT_RING] = it.measure.merit(lv.cost_scale, it.penalty);
            accepted_count += 1;
            let w = settings.stall_window.min(MERIT_RING - 1);
            if w > 0 && accepted_count > w && run.feasible(&it.measure) {
                let now = merits[run.iterations % MERIT_RING];
                let then = merits[(run.iterations + MERIT_RING - w) % MERIT_RING];
                if then - now < settings.stall_tolerance * (1.0 + libm::fabs(now)) {
                    return Ok(SqpStatus::Converged);
                }
            }
        } else {
            accepted_count = 0;
        }
        if steps.stalled {
            return Ok(SqpStatus::Converged);
        }
        if !steps.converged {
            continue;
        }
        // A secant matrix that overstates the curvature predicts too little
        // decrease: before stopping, look once more with a fresh
        // Gauss-Newton model and the starting radius.
        if settings.quasi_newton && !fresh_model && accepted_since_reset {
            fresh_model = true;
            accepted_since_reset = false;
            lv.quasi.reset();
            qp_current = false;
            it.radius = it.radius.max(settings.initial_trust_radius);
            continue;
        }
        fresh_model = false;
        // Restoration rebuilds the QP, a penalty increase reweights it.
        qp_current = false;
        if !run.feasible(&it.measure) {
            lv.restore(it, run)?;
        }
        if run.feasible(&it.measure) {
            return Ok(SqpStatus::Converged);
        }
        if increases >= settings.max_penalty_increases {
            return Ok(SqpStatus::Infeasible(
                it.measure.worst.unwrap_or(Family::SweptVolume),
            ));
        }
        increases += 1;
        accepted_count = 0;
        it.penalty *= settings.penalty_factor;
        it.radius = it.radius.max(settings.initial_trust_radius * 0.1);
    }
}

/// The input field a constraint error blames, for `InvalidInput`.
fn error_field(e: &ConstraintError) -> &'static str {
    match e {
        ConstraintError::TaskInfeasible { .. } => "task: volume_min",
        ConstraintError::TooFewKeypoints { .. } => "keypoints: fewer than 5",
        ConstraintError::LiftKeypoint { .. } => "scenario: lift_keypoints",
        ConstraintError::InvalidScenario { what } => what,
        ConstraintError::Trajectory(_) => "keypoints or intervals",
        ConstraintError::Terrain(_) => "terrain",
        ConstraintError::Soil(_) => "soil",
        ConstraintError::Keypoint { .. } => "keypoints: not finite",
        ConstraintError::Dynamics { .. } => "keypoints: dynamics overflow",
    }
}

/// The input field a trajectory error blames, for `InvalidInput`.
fn trajectory_field(e: &TrajectoryError) -> &'static str {
    match e {
        TrajectoryError::WaypointsPerSegment { .. } => "waypoints_per_segment",
        TrajectoryError::TooFewKeypoints { .. } | TrajectoryError::TooManyKeypoints { .. } => {
            "keypoints: count"
        }
        TrajectoryError::IntervalCount { .. } => "intervals: count (keypoints - 1)",
        TrajectoryError::NonFiniteKeypoint { .. } => "keypoints: not finite",
        TrajectoryError::InvalidInterval { .. } => "intervals: not positive and finite",
        _ => "keypoints or intervals",
    }
}

/// Bounds of the decision variables: joint ranges (swing pinned), interval
/// bounds (pinned when the scenario's intervals are fixed).
fn variable_bounds<S: Surface + ?Sized, const E: usize>(
    problem: &Problem<'_, S, E>,
    layout: &VariableLayout,
    x0: &[f64; MAX_VARIABLES],
) -> ([f64; MAX_VARIABLES], [f64; MAX_VARIABLES]) {
    let mut lo = [0.0; MAX_VARIABLES];
    let mut hi = [0.0; MAX_VARIABLES];
    let limits = &problem.model.limits;
    for m in 0..layout.n_keypoints() {
        for j in 0..NJ {
            let c = layout.keypoint(m, j);
            if j == 0 {
                lo[c] = x0[c];
                hi[c] = x0[c];
            } else {
                lo[c] = limits[j].q_min;
                hi[c] = limits[j].q_max;
            }
        }
    }
    let timing = &problem.scenario.timing;
    for l in 0..layout.n_intervals() {
        let c = layout.interval(l);
        if timing.mode == IntervalMode::Fixed {
            lo[c] = x0[c];
            hi[c] = x0[c];
        } else {
            lo[c] = timing.interval_min;
            hi[c] = timing.interval_max;
        }
    }
    (lo, hi)
}

/// The status a failed row pass ends the solve with.
fn pass_status(e: PassError) -> SqpStatus {
    match e {
        PassError::Constraints(ConstraintError::TaskInfeasible { family, .. }) => {
            SqpStatus::Infeasible(family)
        }
        PassError::Constraints(e) => SqpStatus::InvalidInput(error_field(&e)),
        PassError::TooManyRows => {
            SqpStatus::InvalidInput("keypoints: more constraint rows than the SQP workspace holds")
        }
        PassError::Structure => SqpStatus::InvalidInput("scenario: rows changed during the solve"),
    }
}
