//! The SQP loop: convexify, trust-region steps, penalty increases.

use super::rows::{pass, Measure, PassError, Target};
use super::settings::{Clock, IterationRecord, Phase, SqpOutcome, SqpSettings, SqpStatus};
use super::workspace::SqpWorkspace;
use crate::constraints::{
    check_task, ConstraintError, Family, Problem, Settings, VariableLayout, MAX_VARIABLES,
};
use crate::params::{IntervalMode, NJ};
use crate::qp::{self, QpSettings, WarmStart};
use crate::terrain::Surface;
use crate::trajectory::{InterpolationMode, Trajectory, TrajectoryError};

/// Entries of the stall test's ring of merits (window + 1 at most).
const MERIT_RING: usize = 8;

/// Restoration steps tried when the merit has converged with rows still violated.
const RESTORATION_STEPS: usize = 3;
/// Penalty on the scaled rows in a restoration step (against a unit proximal term).
const RESTORATION_PENALTY: f64 = 1e2;
/// Largest restoration step per variable, rad or s.
const RESTORATION_RADIUS: f64 = 0.01;
/// A step whose actual / predicted merit decrease is below this, with the
/// violation grown, gets a second-order correction.
const SOC_BELOW_RATIO: f64 = 0.75;
/// Relative torque-cost increase a restoration step may cause.
const RESTORATION_COST_SLACK: f64 = 1e-3;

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

struct Run<'s, C: Clock> {
    phase: Phase,
    settings: &'s SqpSettings,
    clock: &'s C,
    start_us: u64,
    iterations: usize,
    qp_solves: usize,
    qp_iterations: usize,
    warm_started: bool,
}

impl<C: Clock> Run<'_, C> {
    fn out_of_time(&self) -> bool {
        self.settings
            .time_budget_us
            .is_some_and(|b| self.clock.now_us().saturating_sub(self.start_us) >= b)
    }
}

/// Plans from `keypoints` (rad) and `intervals` (s): see the module
/// documentation for the method. `waypoints_per_segment` is `Q`; `warm`
/// reuses the QP point and penalty of the previous solve in
/// `ws` (the caller moves the previous plan onto the new terrain first, see
/// [`super::shift_onto_terrain`]). The swing angle of every keypoint is held,
/// and so are the intervals when the scenario fixes them.
///
/// Never panics and never allocates; every outcome carries the best plan
/// found (for `InvalidInput`, the input), the per-iteration history stays in
/// `ws` ([`SqpWorkspace::history`]).
#[allow(clippy::too_many_arguments)]
pub fn solve<S: Surface + ?Sized, const E: usize, const M: usize, C: Clock>(
    problem: &Problem<'_, S, E>,
    mode: InterpolationMode,
    waypoints_per_segment: usize,
    keypoints: &[[f64; NJ]],
    intervals: &[f64],
    warm: bool,
    settings: &SqpSettings,
    ws: &mut SqpWorkspace<M>,
    clock: &C,
) -> SqpOutcome {
    let start_us = clock.now_us();
    ws.history.clear();
    // The reversal rows keep the pump-flow linearisation honest where a
    // cylinder is about to reverse (see `Settings::pump_flow_reversal_rows`).
    let problem = &Problem {
        settings: Settings {
            pump_flow_reversal_rows: true,
            ..problem.settings
        },
        ..*problem
    };
    let mut run = Run {
        phase: Phase::Final,
        settings,
        clock,
        start_us,
        iterations: 0,
        qp_solves: 0,
        qp_iterations: 0,
        warm_started: false,
    };
    let mut out = SqpOutcome {
        status: SqpStatus::InvalidInput(""),
        keypoints: keypoints
            .iter()
            .take(crate::params::MAX_KEYPOINTS)
            .copied()
            .collect(),
        intervals: intervals
            .iter()
            .take(crate::trajectory::MAX_SEGMENTS)
            .copied()
            .collect(),
        torque_cost: f64::NAN,
        iterations: 0,
        qp_solves: 0,
        qp_iterations: 0,
        max_violation: f64::NAN,
        worst_family: None,
        penalty: f64::NAN,
        trust_radius: f64::NAN,
        warm_started: false,
        solve_time_us: 0,
    };
    // Continuation (cold solves): converge on coarser soils first, coarsest
    // first, each level starting from the previous one's plan.
    let mut start_k: heapless::Vec<[f64; NJ], { crate::params::MAX_KEYPOINTS }> = keypoints
        .iter()
        .take(crate::params::MAX_KEYPOINTS)
        .copied()
        .collect();
    let mut start_t: heapless::Vec<f64, { crate::trajectory::MAX_SEGMENTS }> = intervals
        .iter()
        .take(crate::trajectory::MAX_SEGMENTS)
        .copied()
        .collect();
    let mut phase_warm = warm;
    // A level's resolution: its own `Q` if set, never above the solve's.
    let level_q = |q: usize| match q {
        0 => waypoints_per_segment,
        q => q.min(waypoints_per_segment),
    };
    let levels = settings
        .continuation_eps_v
        .iter()
        .copied()
        .zip(settings.continuation_waypoints_per_segment.iter().copied())
        .filter(|(e, _)| !warm && *e > problem.soil.eps_v());
    for (eps_v, q) in levels {
        let soil = problem.soil.with_coarser_velocity_smoothing(eps_v);
        let coarse_problem = Problem {
            soil: &soil,
            ..*problem
        };
        run.phase = Phase::Continuation;
        let (k_in, t_in) = (start_k.clone(), start_t.clone());
        match solve_inner(
            &coarse_problem,
            mode,
            level_q(q),
            &k_in,
            &t_in,
            phase_warm,
            ws,
            &mut run,
        ) {
            Ok((SqpStatus::TimeLimit, ..)) | Err(_) => break,
            Ok((_, x, ..)) => {
                let layout = VariableLayout::new(keypoints.len());
                let (k, t) = layout.unpack(&x[..layout.len()]);
                start_k = k;
                start_t = t;
                phase_warm = true;
            }
        }
    }
    run.phase = Phase::Final;
    let status = match solve_inner(
        problem,
        mode,
        waypoints_per_segment,
        &start_k,
        &start_t,
        phase_warm,
        ws,
        &mut run,
    ) {
        Ok((status, x, measure, penalty, radius)) => {
            let layout = VariableLayout::new(keypoints.len());
            let (k, t) = layout.unpack(&x[..layout.len()]);
            out.keypoints = k;
            out.intervals = t;
            out.torque_cost = measure.cost;
            out.max_violation = measure.max_normalized;
            out.worst_family = measure.worst;
            out.penalty = penalty;
            out.trust_radius = radius;
            status
        }
        Err(status) => status,
    };
    out.status = status;
    out.iterations = run.iterations;
    out.qp_solves = run.qp_solves;
    out.qp_iterations = run.qp_iterations;
    // The final phase of a cold solve starts from the continuation's QP
    // point; only a caller's warm start counts.
    out.warm_started = warm && run.warm_started;
    out.solve_time_us = clock.now_us().saturating_sub(start_us);
    out
}

type Solved = (SqpStatus, [f64; MAX_VARIABLES], Measure, f64, f64);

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

#[allow(clippy::too_many_arguments)]
fn solve_inner<S: Surface + ?Sized, const E: usize, const M: usize, C: Clock>(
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
    check_task(problem.model, problem.scenario)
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
    let mut measure = pass(
        problem,
        traj,
        rows,
        slots,
        scratch,
        margin,
        Target::<MAX_VARIABLES, M>::Merit,
    )
    .map_err(pass_status)?;
    if !measure.cost.is_finite() {
        return Err(SqpStatus::InvalidInput("keypoints: torque cost not finite"));
    }
    let cost_scale = 1.0 / measure.cost.max(1.0);
    // A warm start keeps the penalty but not the radius: the last radius is
    // the one the previous solve converged in, while the new terrain (or the
    // next continuation level) moves the optimum by far more than that; a
    // kept radius made the warm replan crawl (34 iterations against 13).
    let penalty_start = match (*last_penalty, warm) {
        (Some(p), true) => p.max(settings.initial_penalty),
        _ => settings.initial_penalty,
    };
    let (mut penalty, mut radius) = (penalty_start, settings.initial_trust_radius);
    if !warm {
        qp_ws.clear_warm_start();
    }
    quasi.reset();
    let mut increases = 0usize;
    let qp_settings = QpSettings {
        max_iterations: settings.max_qp_iterations,
        feasibility_tolerance: 1e-7,
        gap_tolerance: 1e-7,
        ..QpSettings::default()
    };
    let feasible = |m: &Measure| m.max_normalized <= settings.feasibility_fraction;
    let mut first_qp = true;
    // Merits of the last accepted iterates (stall test); a rejection or a
    // penalty change restarts the window.
    let mut merits = [0.0; MERIT_RING];
    let mut accepted_count = 0usize;
    // Whether the current model was restarted at the last convergence.
    let mut fresh_model = false;
    // Whether a step was accepted since the model was last restarted (a
    // restart with nothing learnt since would repeat the same QPs).
    let mut accepted_since_reset = false;
    // Whether `qp_data` holds the convexification at `x` for `penalty`.
    let mut qp_current = false;
    let mut base = measure;

    let status = 'outer: loop {
        if run.iterations >= settings.max_iterations {
            break SqpStatus::IterationLimit;
        }
        if run.out_of_time() {
            break SqpStatus::TimeLimit;
        }
        run.iterations += 1;
        let phi = measure.merit(cost_scale, penalty);
        // After an iteration that accepted nothing, the iterate, the penalty
        // and the model are those of the QP already built: only the trust
        // region changes.
        if !qp_current {
            base = pass(
                problem,
                traj,
                rows,
                slots,
                scratch,
                margin,
                Target::Qp {
                    qp: qp_data,
                    cost_scale,
                    penalty,
                    gauss_newton: !settings.quasi_newton || !quasi.has_matrix(),
                },
            )
            .map_err(pass_status)?;
            measure = base;
            scratch.keep_iterate_values();
            if settings.quasi_newton {
                quasi.apply(qp_data, &x, slots.keypoint_rows());
            }
            qp_current = true;
        }
        let model_zero = penalty * base.violation;
        let mut accepted = false;
        let mut converged_here = false;
        let mut qp_its = 0usize;
        let mut last_ratio = f64::NAN;
        let mut stalled = false;
        let mut timed_out = false;
        for _ in 0..settings.max_trust_steps {
            if run.out_of_time() {
                timed_out = true;
                break;
            }
            for c in 0..n {
                let is_interval = c >= layout.interval(0);
                let r = if is_interval {
                    radius * settings.interval_trust_scale
                } else {
                    radius
                };
                qp_data.x_lower[c] = (lo[c] - x[c]).max(-r).min(0.0);
                qp_data.x_upper[c] = (hi[c] - x[c]).min(r).max(0.0);
            }
            let start = if first_qp && !warm {
                WarmStart::Cold
            } else {
                WarmStart::FromWorkspace
            };
            run.qp_solves += 1;
            let sol = qp::solve(qp_data, qp_ws, &qp_settings, start);
            let sol = match sol {
                Ok(s) => s,
                Err(_) => {
                    radius *= 0.3;
                    qp_ws.clear_warm_start();
                    if radius < settings.min_trust_radius {
                        converged_here = true;
                        break;
                    }
                    continue;
                }
            };
            if first_qp {
                run.warm_started = sol.warm_started;
            }
            first_qp = false;
            qp_its += sol.iterations;
            run.qp_iterations += sol.iterations;
            let predicted = model_zero - sol.objective;
            let enough = predicted > settings.improvement_tolerance * (1.0 + libm::fabs(phi));
            if !enough {
                converged_here = true;
                break;
            }
            let (mut xt, mut step) = take_step(&x, qp_ws.x(), &lo, &hi, &layout, settings);
            let (kt, tt) = layout.unpack(&xt[..n]);
            let trial_measure = match trial.update(&kt, &tt) {
                Ok(()) => pass(
                    problem,
                    trial,
                    rows,
                    slots,
                    scratch,
                    margin,
                    Target::<MAX_VARIABLES, M>::Merit,
                )
                .ok(),
                Err(_) => None,
            };
            let Some(mut tm) =
                trial_measure.filter(|m| m.cost.is_finite() && m.violation.is_finite())
            else {
                radius *= 0.3;
                continue;
            };
            let mut phi_t = tm.merit(cost_scale, penalty);
            let mut ratio = (phi - phi_t) / predicted;
            if settings.second_order_correction
                && mode == InterpolationMode::Paper
                && ratio < SOC_BELOW_RATIO
                && tm.violation > base.violation
                && !run.out_of_time()
            {
                let mut corrected = false;
                if let Some((xc, mc, sc)) = second_order_correction(
                    problem,
                    &layout,
                    &lo,
                    &hi,
                    &x,
                    trial,
                    rows,
                    slots,
                    scratch,
                    margin,
                    qp_data,
                    qp_ws,
                    &qp_settings,
                    run,
                    settings,
                ) {
                    let phi_c = mc.merit(cost_scale, penalty);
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
                    let (kt, tt) = layout.unpack(&xt[..n]);
                    if trial.update(&kt, &tt).is_err() {
                        radius *= 0.3;
                        continue;
                    }
                }
            }
            last_ratio = ratio;
            if ratio > settings.accept_ratio {
                quasi.accepted(qp_ws.row_multipliers());
                x = xt;
                core::mem::swap(traj, trial);
                measure = tm;
                accepted = true;
                accepted_since_reset = true;
                qp_current = false;
                if ratio > 0.75 && step > 0.9 * radius {
                    radius = (radius * 2.0).min(settings.max_trust_radius);
                } else if ratio < 0.25 {
                    radius *= 0.5;
                }
                if phi - phi_t <= settings.improvement_tolerance * (1.0 + libm::fabs(phi))
                    && feasible(&measure)
                {
                    converged_here = true;
                }
                break;
            }
            // At a feasible iterate, a rejected step whose model promised
            // less than the stall test's tolerance ends the solve: smaller
            // regions promise less still, and the stall test would accept
            // that little progress anyway. (Without this, the tail of a
            // solve spent up to three iterations of six rejected QPs each
            // against the curvature of the rows.)
            if feasible(&measure) && predicted < settings.stall_tolerance * (1.0 + libm::fabs(phi))
            {
                stalled = true;
                break;
            }
            // Shrink below the rejected step: when the step was inside the
            // region, shrinking only the radius would give the same QP
            // solution again.
            radius = 0.3 * radius.min(step);
            if radius < settings.min_trust_radius {
                converged_here = true;
                break;
            }
        }
        record(
            history,
            &measure,
            cost_scale,
            penalty,
            radius,
            qp_its,
            (accepted, last_ratio),
            run.phase,
            false,
        );
        if timed_out {
            break 'outer SqpStatus::TimeLimit;
        }
        if accepted {
            merits[run.iterations % MERIT_RING] = measure.merit(cost_scale, penalty);
            accepted_count += 1;
            let w = settings.stall_window.min(MERIT_RING - 1);
            if w > 0 && accepted_count > w && feasible(&measure) {
                let now = merits[run.iterations % MERIT_RING];
                let then = merits[(run.iterations + MERIT_RING - w) % MERIT_RING];
                if then - now < settings.stall_tolerance * (1.0 + libm::fabs(now)) {
                    break SqpStatus::Converged;
                }
            }
        } else {
            accepted_count = 0;
        }
        if stalled {
            break SqpStatus::Converged;
        }
        if !converged_here {
            continue;
        }
        // A secant matrix that overstates the curvature predicts too little
        // decrease: before stopping, look once more with a fresh
        // Gauss-Newton model and the starting radius.
        if settings.quasi_newton && !fresh_model && accepted_since_reset {
            fresh_model = true;
            accepted_since_reset = false;
            quasi.reset();
            qp_current = false;
            radius = radius.max(settings.initial_trust_radius);
            continue;
        }
        fresh_model = false;
        // Restoration rebuilds the QP, a penalty increase reweights it.
        qp_current = false;
        if !feasible(&measure) {
            restore(
                problem,
                &layout,
                &lo,
                &hi,
                &mut x,
                traj,
                trial,
                rows,
                slots,
                scratch,
                margin,
                qp_data,
                qp_ws,
                &qp_settings,
                &mut measure,
                history,
                run,
                cost_scale,
                penalty,
                radius,
            )?;
        }
        if feasible(&measure) {
            break SqpStatus::Converged;
        }
        if increases >= settings.max_penalty_increases {
            break SqpStatus::Infeasible(measure.worst.unwrap_or(Family::SweptVolume));
        }
        increases += 1;
        accepted_count = 0;
        penalty *= settings.penalty_factor;
        radius = radius.max(settings.initial_trust_radius * 0.1);
    };
    if status == SqpStatus::IterationLimit && !feasible(&measure) {
        restore(
            problem,
            &layout,
            &lo,
            &hi,
            &mut x,
            traj,
            trial,
            rows,
            slots,
            scratch,
            margin,
            qp_data,
            qp_ws,
            &qp_settings,
            &mut measure,
            history,
            run,
            cost_scale,
            penalty,
            radius,
        )?;
    }
    *last_penalty = Some(penalty);
    Ok((status, x, measure, penalty, radius))
}

/// `x + d` within the variable bounds, and the step's size in units of the
/// trust radius (intervals have their own scale).
fn take_step(
    x: &[f64; MAX_VARIABLES],
    d: &[f64],
    lo: &[f64; MAX_VARIABLES],
    hi: &[f64; MAX_VARIABLES],
    layout: &VariableLayout,
    settings: &SqpSettings,
) -> ([f64; MAX_VARIABLES], f64) {
    let mut xt = *x;
    let mut step = 0.0_f64;
    for c in 0..layout.len() {
        let dc = d.get(c).copied().unwrap_or(0.0);
        xt[c] = (x[c] + dc).clamp(lo[c], hi[c]);
        let unit = if c < layout.interval(0) {
            1.0
        } else {
            settings.interval_trust_scale
        };
        step = step.max(libm::fabs(dc) / unit);
    }
    (xt, step)
}

/// Second-order correction (Nocedal & Wright 18.3): when a step `d` loses
/// to the curvature of the keypoint rows (the swept volume, the surface
/// contact), solve the QP again with those rows shifted by what the
/// linearisation missed at `x + d`, `c(x + d) - c(x) - J d`, so that the
/// new step lands on the curved rows instead of beside them. The grouped
/// per-state rows keep their linearisation (their worst state may differ
/// at `x + d`). Returns the corrected point, its measure and its step in
/// radius units; leaves the QP's row bounds as they were.
#[allow(clippy::too_many_arguments)]
fn second_order_correction<S: Surface + ?Sized, const E: usize, const M: usize, C: Clock>(
    problem: &Problem<'_, S, E>,
    layout: &VariableLayout,
    lo: &[f64; MAX_VARIABLES],
    hi: &[f64; MAX_VARIABLES],
    x: &[f64; MAX_VARIABLES],
    trial: &mut Trajectory,
    rows: &mut crate::constraints::Workspace,
    slots: &mut super::rows::Slots,
    scratch: &mut super::rows::PassScratch<M>,
    margin: f64,
    qp_data: &mut crate::qp::QpProblem<MAX_VARIABLES, M>,
    qp_ws: &mut crate::qp::QpWorkspace<MAX_VARIABLES, M>,
    qp_settings: &QpSettings,
    run: &mut Run<'_, C>,
    settings: &SqpSettings,
) -> Option<([f64; MAX_VARIABLES], Measure, f64)> {
    let n = layout.len();
    let kp = slots.keypoint_rows().min(M);
    let mut saved = [(0.0, 0.0); M];
    {
        let d = qp_ws.x();
        for s in 0..kp {
            saved[s] = (qp_data.row_lower[s], qp_data.row_upper[s]);
            let mut jd = 0.0;
            for c in 0..n {
                jd += qp_data.rows[s][c] * d.get(c).copied().unwrap_or(0.0);
            }
            let missed = scratch.value_change(s) - jd;
            qp_data.row_lower[s] -= missed;
            qp_data.row_upper[s] -= missed;
        }
    }
    run.qp_solves += 1;
    let solved = qp::solve(qp_data, qp_ws, qp_settings, WarmStart::FromWorkspace);
    for (s, (l, u)) in saved.iter().enumerate().take(kp) {
        qp_data.row_lower[s] = *l;
        qp_data.row_upper[s] = *u;
    }
    let sol = solved.ok()?;
    run.qp_iterations += sol.iterations;
    let (xt, step) = take_step(x, qp_ws.x(), lo, hi, layout, settings);
    let (kt, tt) = layout.unpack(&xt[..n]);
    trial.update(&kt, &tt).ok()?;
    let m = pass(
        problem,
        trial,
        rows,
        slots,
        scratch,
        margin,
        Target::<MAX_VARIABLES, M>::Merit,
    )
    .ok()?;
    (m.cost.is_finite() && m.violation.is_finite()).then_some((xt, m, step))
}

/// Restoration: near a solution the rows are smooth but the cost (the
/// soil's sign-like normal force) may not be, so project onto the
/// linearised rows with a unit proximal term instead of the cost, at most
/// [`RESTORATION_STEPS`] times, keeping a step only if it lowers the worst
/// violation without raising the cost by more than
/// [`RESTORATION_COST_SLACK`].
#[allow(clippy::too_many_arguments)]
fn restore<S: Surface + ?Sized, const E: usize, const M: usize, C: Clock>(
    problem: &Problem<'_, S, E>,
    layout: &VariableLayout,
    lo: &[f64; MAX_VARIABLES],
    hi: &[f64; MAX_VARIABLES],
    x: &mut [f64; MAX_VARIABLES],
    traj: &mut Trajectory,
    trial: &mut Trajectory,
    rows: &mut crate::constraints::Workspace,
    slots: &mut super::rows::Slots,
    scratch: &mut super::rows::PassScratch<M>,
    margin: f64,
    qp_data: &mut crate::qp::QpProblem<MAX_VARIABLES, M>,
    qp_ws: &mut crate::qp::QpWorkspace<MAX_VARIABLES, M>,
    qp_settings: &QpSettings,
    measure: &mut Measure,
    history: &mut heapless::Vec<IterationRecord, { super::settings::MAX_HISTORY }>,
    run: &mut Run<'_, C>,
    cost_scale: f64,
    penalty: f64,
    radius: f64,
) -> Result<(), SqpStatus> {
    let n = layout.len();
    let feasible = |m: &Measure| m.max_normalized <= run.settings.feasibility_fraction;
    // Restoration: near a solution the rows are smooth but the cost
    // (the soil's sign-like normal force) may not be, so project onto
    // the linearised rows with a proximal term instead of the cost.
    for _ in 0..RESTORATION_STEPS {
        if run.out_of_time() {
            break;
        }
        pass(
            problem,
            traj,
            rows,
            slots,
            scratch,
            margin,
            Target::Qp {
                qp: qp_data,
                cost_scale,
                penalty: RESTORATION_PENALTY,
                gauss_newton: false,
            },
        )
        .map_err(pass_status)?;
        for i in 0..n {
            qp_data.gradient[i] = 0.0;
            for j in 0..n {
                qp_data.hessian[i][j] = if i == j { 1.0 } else { 0.0 };
            }
            qp_data.x_lower[i] = (lo[i] - x[i]).clamp(-RESTORATION_RADIUS, 0.0);
            qp_data.x_upper[i] = (hi[i] - x[i]).clamp(0.0, RESTORATION_RADIUS);
        }
        run.qp_solves += 1;
        let Ok(sol) = qp::solve(qp_data, qp_ws, qp_settings, WarmStart::Cold) else {
            break;
        };
        run.qp_iterations += sol.iterations;
        let d = qp_ws.x();
        let mut xt = *x;
        for c in 0..n {
            xt[c] = (x[c] + d.get(c).copied().unwrap_or(0.0)).clamp(lo[c], hi[c]);
        }
        let (kt, tt) = layout.unpack(&xt[..n]);
        let tm = match trial.update(&kt, &tt) {
            Ok(()) => pass(
                problem,
                trial,
                rows,
                slots,
                scratch,
                margin,
                Target::<MAX_VARIABLES, M>::Merit,
            )
            .ok(),
            Err(_) => None,
        };
        let Some(tm) = tm else {
            break;
        };
        if !(tm.max_normalized < measure.max_normalized
            && tm.cost <= measure.cost * (1.0 + RESTORATION_COST_SLACK))
        {
            record(
                history,
                &tm,
                cost_scale,
                penalty,
                radius,
                sol.iterations,
                (false, f64::NAN),
                run.phase,
                true,
            );
            break;
        }
        *x = xt;
        core::mem::swap(traj, trial);
        *measure = tm;
        record(
            history,
            measure,
            cost_scale,
            penalty,
            radius,
            sol.iterations,
            (true, f64::NAN),
            run.phase,
            true,
        );
        if feasible(measure) {
            break;
        }
    }

    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn record<const H: usize>(
    history: &mut heapless::Vec<IterationRecord, H>,
    m: &Measure,
    cost_scale: f64,
    penalty: f64,
    radius: f64,
    qp_iterations: usize,
    (accepted, ratio): (bool, f64),
    phase: Phase,
    restoration: bool,
) {
    let _ = history.push(IterationRecord {
        cost: m.cost,
        merit: m.merit(cost_scale, penalty),
        max_violation: m.family_max,
        trust_radius: radius,
        penalty,
        qp_iterations,
        accepted,
        ratio,
        phase,
        restoration,
    });
}
