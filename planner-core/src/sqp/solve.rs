//! A solve: the continuation levels of a cold start, then the final level
//! at the problem's own soil smoothing and `Q` (each level in `level.rs`),
//! and the outcome with the best plan found.

use super::level::{solve_level, Run};
use super::settings::{Clock, Phase, SqpOutcome, SqpSettings, SqpStatus};
use super::workspace::SqpWorkspace;
use crate::constraints::{Problem, Settings, VariableLayout};
use crate::fork::{Fork, Sequential};
use crate::params::NJ;
use crate::terrain::Surface;
use crate::trajectory::InterpolationMode;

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
///
/// One thread; [`solve_forked`] evaluates the two halves of each pass
/// through a [`Fork`] (the same plan, bit for bit).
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
    solve_forked(
        problem,
        mode,
        waypoints_per_segment,
        keypoints,
        intervals,
        warm,
        settings,
        ws,
        clock,
        &Sequential,
    )
}

/// [`solve`], with every evaluation pass over the trajectory's states split
/// in two halves that `fork` may run at the same time (on a host, one of
/// them on a second thread). The plan does not depend on the `Fork`.
#[allow(clippy::too_many_arguments)]
pub fn solve_forked<S: Surface + ?Sized, const E: usize, const M: usize, C: Clock>(
    problem: &Problem<'_, S, E>,
    mode: InterpolationMode,
    waypoints_per_segment: usize,
    keypoints: &[[f64; NJ]],
    intervals: &[f64],
    warm: bool,
    settings: &SqpSettings,
    ws: &mut SqpWorkspace<M>,
    clock: &C,
    fork: &dyn Fork,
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
        fork,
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
    // The levels below copy at most this many; a longer plan must not be
    // cut short silently (its layout would then index past the copy).
    if keypoints.len() > crate::params::MAX_KEYPOINTS {
        out.status = SqpStatus::InvalidInput("keypoints: count");
        return out;
    }
    if intervals.len() > crate::trajectory::MAX_SEGMENTS {
        out.status = SqpStatus::InvalidInput("intervals: count (keypoints - 1)");
        return out;
    }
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
        match solve_level(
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
    let status = match solve_level(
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
