//! The QP rows and the merit, with the per-state rows grouped.
//!
//! Keypoint rows (volume, depth, surface, cones, direction, monotonic, dig
//! zone, lift clearance) each get their own QP row. Rows evaluated at every
//! trajectory state (velocity, torque, pump flow, smooth-mode joint limits)
//! are grouped by (family, segment, joint); a group contributes its worst
//! state only, to the QP and to the merit alike, so the QP model and the
//! merit it is judged by agree at `d = 0`. Joint limits of keypoints and the
//! interval bounds are bounds of the QP, not rows.

use crate::constraints::{
    evaluate, ConstraintError, ConstraintRow, Family, Jacobians, Problem, VariableLayout,
    Workspace, MAX_VARIABLES, N_FAMILIES,
};
use crate::params::NJ;
use crate::qp::QpProblem;
use crate::terrain::Surface;
use crate::trajectory::{Trajectory, TrajectoryState, MAX_SEGMENTS};

/// Families whose rows are grouped per (segment, joint).
const GROUPED: [Family; 4] = [
    Family::Velocity,
    Family::Torque,
    Family::PumpFlow,
    Family::JointLimits,
];

const NO_SLOT: u16 = u16::MAX;

/// QP rows per group: its worst states. One is not enough: where a limit is
/// active over a stretch of a segment (pump flow, a velocity plateau), the
/// state that is worst changes with the step and a single row lets the
/// others overshoot, which collapses the trust region.
pub(crate) const GROUP_ROWS: usize = 2;

/// Cone and turn rows count as met at 1/50 of the checker's tolerance: the
/// checker measures them as angles, e.g. `row / (|d_i| |d_i+1|)` for a turn,
/// which is up to ~20 x the row value for the shortest segments.
const ANGLE_STRICTNESS: f64 = 50.0;

/// Where each row goes in the QP; built on the first pass of a solve.
#[derive(Debug, Clone)]
pub(crate) struct Slots {
    group: [[[u16; NJ]; MAX_SEGMENTS]; GROUPED.len()],
    /// Keypoint rows (they come first, in the order `evaluate` emits them).
    keypoint_rows: usize,
    /// Slots in use.
    pub len: usize,
    /// Family of each slot's row.
    pub family: [Family; 256],
}

impl Slots {
    pub const fn new() -> Self {
        Self {
            group: [[[NO_SLOT; NJ]; MAX_SEGMENTS]; GROUPED.len()],
            keypoint_rows: 0,
            len: 0,
            family: [Family::SweptVolume; 256],
        }
    }

    fn clear(&mut self) {
        *self = Self::new();
    }

    /// Keypoint rows (the first slots).
    pub fn keypoint_rows(&self) -> usize {
        self.keypoint_rows
    }
}

/// What a row is to the SQP.
enum Kind {
    /// A bound of the QP (keypoint joint limits, interval bounds).
    Bound,
    /// Its own row.
    Keypoint,
    /// Grouped: (family code, segment, joint).
    Group(usize, usize, usize),
}

fn kind(row: &ConstraintRow, state: Option<&TrajectoryState>) -> Kind {
    match row.family {
        Family::IntervalBounds => Kind::Bound,
        Family::JointLimits if row.location.state.is_none() => Kind::Bound,
        f => match (GROUPED.iter().position(|g| *g == f), state) {
            (Some(code), Some(st)) => Kind::Group(
                code,
                st.segment.min(MAX_SEGMENTS - 1),
                row.location.joint.unwrap_or(0),
            ),
            _ => Kind::Keypoint,
        },
    }
}

/// A row's scale, its bounds as the SQP enforces them (dynamic limits
/// tightened by `margin`) and its scaled violation.
#[derive(Clone, Copy)]
struct Scaled {
    scale: f64,
    lower: f64,
    upper: f64,
}

fn scaled(row: &ConstraintRow, margin: f64) -> Scaled {
    if row.family.is_dynamic() {
        let limit = [row.lower, row.upper]
            .iter()
            .filter(|v| v.is_finite())
            .fold(0.0_f64, |a, v| a.max(libm::fabs(*v)));
        let shrink = 1.0 - margin;
        Scaled {
            scale: if limit > 0.0 { limit } else { 1.0 },
            lower: row.lower * shrink,
            upper: row.upper * shrink,
        }
    } else if row.family == Family::JointLimits {
        // Per-state (smooth-mode) joint limits: the spline may bulge between
        // waypoints by about qdd h^2 / 8, which the 1 ms checker sees.
        Scaled {
            scale: 1.0,
            lower: row.lower + JOINT_MARGIN,
            upper: row.upper - JOINT_MARGIN,
        }
    } else {
        Scaled {
            scale: 1.0,
            lower: row.lower,
            upper: row.upper,
        }
    }
}

/// A grouped row enters the QP when its worst state is within this
/// fraction of its scale (the limit) of its bounds.
const ACTIVE_BAND: f64 = 0.25;

/// Margin on the joint ranges of the waypoints (smooth mode), rad.
const JOINT_MARGIN: f64 = 2e-4;

fn dist(v: f64, lo: f64, hi: f64) -> f64 {
    if v < lo {
        lo - v
    } else if v > hi {
        v - hi
    } else if v.is_nan() {
        f64::INFINITY
    } else {
        0.0
    }
}

/// The merit's parts and the violations at one iterate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Measure {
    /// Torque cost J, N^2 m^2 s.
    pub cost: f64,
    /// Sum of scaled violations (groups: their worst state).
    pub violation: f64,
    /// Largest violation in units of the checker's tolerance.
    pub max_normalized: f64,
    /// Its family.
    pub worst: Option<Family>,
    /// Largest violation per family, in the family's units.
    pub family_max: [f64; N_FAMILIES],
}

impl Measure {
    fn new() -> Self {
        Self {
            cost: 0.0,
            violation: 0.0,
            max_normalized: 0.0,
            worst: None,
            family_max: [0.0; N_FAMILIES],
        }
    }

    fn record(&mut self, row: &ConstraintRow, s: &Scaled) {
        let v = dist(row.value, s.lower, s.upper);
        let f = row.family.index();
        if v > self.family_max[f] || v.is_nan() {
            self.family_max[f] = v;
        }
        let limit = if row.value <= s.lower {
            s.lower
        } else {
            s.upper
        };
        let tol = row
            .family
            .tolerance(if limit.is_finite() { limit } else { 1.0 });
        // The checker measures cones and turns as angles, which a short
        // segment magnifies: those rows are held 50 x tighter.
        let strictness = match row.family {
            Family::EntryHeading
            | Family::LiftHeading
            | Family::HeadingMonotonic
            | Family::TranslationMonotonic => ANGLE_STRICTNESS,
            _ => 1.0,
        };
        let norm = v * strictness / tol;
        if norm > self.max_normalized || norm.is_nan() {
            self.max_normalized = norm;
            self.worst = Some(row.family);
        }
    }

    /// Merit `c J + mu V`.
    pub fn merit(&self, cost_scale: f64, penalty: f64) -> f64 {
        cost_scale * self.cost + penalty * self.violation
    }
}

/// Scratch of one pass: the worst score per slot, and the scaled value of
/// every keypoint row (for the second-order correction).
#[derive(Clone)]
pub(crate) struct PassScratch<const M: usize> {
    score: [f64; M],
    value: [f64; M],
    /// `value` as it was at the iterate (see [`Self::keep_iterate_values`]).
    iterate_value: [f64; M],
}

impl<const M: usize> PassScratch<M> {
    pub const fn new() -> Self {
        Self {
            score: [f64::NEG_INFINITY; M],
            value: [0.0; M],
            iterate_value: [0.0; M],
        }
    }

    /// Remembers this pass's keypoint-row values as the iterate's.
    pub fn keep_iterate_values(&mut self) {
        self.iterate_value = self.value;
    }

    /// Keypoint row `slot`'s scaled value at the last pass minus its value
    /// at the iterate.
    pub fn value_change(&self, slot: usize) -> f64 {
        match (self.value.get(slot), self.iterate_value.get(slot)) {
            (Some(now), Some(then)) => now - then,
            _ => 0.0,
        }
    }
}

/// Why a pass failed.
pub(crate) enum PassError {
    Constraints(ConstraintError),
    /// More rows than the QP holds.
    TooManyRows,
    /// The rows differ from the first pass of this solve.
    Structure,
}

impl From<ConstraintError> for PassError {
    fn from(e: ConstraintError) -> Self {
        PassError::Constraints(e)
    }
}

/// Where a pass writes.
pub(crate) enum Target<'a, const N: usize, const M: usize> {
    /// Values only (the merit of a trial point).
    Merit,
    /// The QP at this iterate: cost model (scaled by `cost_scale`), rows
    /// (shifted by their value, scaled) with `penalty`.
    Qp {
        qp: &'a mut QpProblem<N, M>,
        cost_scale: f64,
        penalty: f64,
        /// Accumulate the Gauss-Newton Hessian (else it is left zero: the
        /// quasi-Newton matrix or the restoration's replaces it).
        gauss_newton: bool,
    },
}

/// Evaluates every row at `traj` and returns the merit's parts; with
/// [`Target::Qp`] also fills the QP's cost model and rows (bounds are left to
/// the caller). On the first pass of a solve (`slots.len == 0`) the slots are
/// assigned.
#[allow(clippy::too_many_arguments)]
pub(crate) fn pass<S: Surface + ?Sized, const E: usize, const N: usize, const M: usize>(
    problem: &Problem<'_, S, E>,
    traj: &Trajectory,
    ws: &mut Workspace,
    slots: &mut Slots,
    scratch: &mut PassScratch<M>,
    margin: f64,
    mut target: Target<'_, N, M>,
) -> Result<Measure, PassError> {
    let layout = VariableLayout::new(traj.n_keypoints());
    let n = layout.len();
    let assign = slots.len == 0;
    if assign {
        slots.clear();
    }
    let jac = match target {
        Target::Merit => Jacobians::No,
        Target::Qp { .. } => Jacobians::Yes,
    };
    if let Target::Qp { ref mut qp, .. } = target {
        qp.reset(n, slots.len.min(M));
    }
    scratch.score.fill(f64::NEG_INFINITY);
    let mut m = Measure::new();
    let mut keypoint_ordinal = 0usize;
    let mut state: Option<(usize, TrajectoryState)> = None;
    let mut failure: Option<PassError> = None;
    let mut nz = [0usize; MAX_VARIABLES];
    let mut dr = [0.0; MAX_VARIABLES];

    evaluate(problem, traj, ws, jac, |row| {
        if failure.is_some() {
            return;
        }
        if let Some(i) = row.location.state {
            if state.map(|(k, _)| k) != Some(i) {
                state = traj.state(i).ok().map(|st| (i, st));
            }
        }
        let st = match (row.location.state, state.as_ref()) {
            (Some(i), Some((k, st))) if *k == i => Some(st),
            _ => None,
        };
        let sc = scaled(row, margin);

        // Torque cost and its Gauss-Newton model on r = sqrt(w) tau.
        if row.family == Family::Torque {
            if let Some(st) = st.filter(|s| s.weight > 0.0) {
                let w = st.weight;
                let tau = row.value;
                m.cost += w * tau * tau;
                if let Target::Qp {
                    ref mut qp,
                    cost_scale,
                    gauss_newton,
                    ..
                } = target
                {
                    let sw = libm::sqrt(w);
                    let t_col = layout.interval(st.segment);
                    let mut k = 0;
                    for c in 0..n {
                        let mut v = sw * row.jacobian[c];
                        if c == t_col {
                            // d sqrt(w) / dT = sqrt(w) / (2 T): w = T / Q.
                            v += tau * sw / (2.0 * traj.intervals()[st.segment]);
                        }
                        if v != 0.0 {
                            nz[k] = c;
                            dr[k] = v;
                            k += 1;
                        }
                    }
                    let r = sw * tau;
                    for a in 0..k {
                        let ca = nz[a];
                        qp.gradient[ca] += 2.0 * cost_scale * r * dr[a];
                        if gauss_newton {
                            for b in 0..k {
                                qp.hessian[ca][nz[b]] += 2.0 * cost_scale * dr[a] * dr[b];
                            }
                        }
                    }
                }
            }
        }

        let (slot, grouped) = match kind(row, st) {
            Kind::Bound => return,
            Kind::Keypoint => {
                let s = keypoint_ordinal;
                keypoint_ordinal += 1;
                if assign {
                    slots.keypoint_rows = keypoint_ordinal;
                } else if s >= slots.keypoint_rows {
                    failure = Some(PassError::Structure);
                    return;
                }
                (s, false)
            }
            Kind::Group(code, seg, joint) => {
                let cell = &mut slots.group[code][seg][joint];
                if *cell == NO_SLOT {
                    if !assign {
                        failure = Some(PassError::Structure);
                        return;
                    }
                    let next = slots.keypoint_rows.max(slots.len);
                    *cell = next as u16;
                }
                (*cell as usize, true)
            }
        };
        let width = if grouped { GROUP_ROWS } else { 1 };
        if slot + width > M || slot + width > slots.family.len() {
            failure = Some(PassError::TooManyRows);
            return;
        }
        if assign {
            slots.len = slots.len.max(slot + width);
            for f in &mut slots.family[slot..slot + width] {
                *f = row.family;
            }
        }
        m.record(row, &sc);
        let score = (row.value - sc.upper).max(sc.lower - row.value) / sc.scale;
        let score = if score.is_nan() { f64::INFINITY } else { score };
        // A group keeps its GROUP_ROWS worst states (in no order): a worse
        // state replaces the least bad one in place.
        let at = if grouped {
            let weakest = (slot..slot + width)
                .min_by(|&a, &b| scratch.score[a].total_cmp(&scratch.score[b]))
                .unwrap_or(slot);
            if score <= scratch.score[weakest] {
                return;
            }
            weakest
        } else {
            m.violation += dist(row.value, sc.lower, sc.upper) / sc.scale;
            scratch.value[slot] = row.value / sc.scale;
            slot
        };
        scratch.score[at] = score;
        if let Target::Qp {
            ref mut qp,
            penalty,
            ..
        } = target
        {
            let inv = 1.0 / sc.scale;
            for c in 0..n {
                qp.rows[at][c] = row.jacobian[c] * inv;
            }
            qp.row_lower[at] = (sc.lower - row.value) * inv;
            qp.row_upper[at] = (sc.upper - row.value) * inv;
            qp.row_penalty[at] = penalty;
        }
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    if !assign && keypoint_ordinal != slots.keypoint_rows {
        return Err(PassError::Structure);
    }
    for s in slots.keypoint_rows..slots.len {
        if scratch.score[s] > 0.0 {
            m.violation += scratch.score[s];
        }
    }
    if let Target::Qp { qp, .. } = target {
        qp.m = slots.len;
        // Grouped rows far inside their bounds are left out of this QP (free
        // rows cost nothing in its factorisation); the trust region and the
        // merit test catch a step that would reach them.
        for s in slots.keypoint_rows..slots.len.min(M) {
            if scratch.score[s] < -ACTIVE_BAND {
                qp.row_lower[s] = f64::NEG_INFINITY;
                qp.row_upper[s] = f64::INFINITY;
                qp.row_penalty[s] = 0.0;
            }
        }
    }
    Ok(m)
}
