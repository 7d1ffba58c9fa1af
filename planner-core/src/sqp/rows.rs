//! The QP rows and the merit, with the per-state rows grouped.
//!
//! Keypoint rows (volume, depth, surface, cones, direction, monotonic, dig
//! zone, lift clearance) each get their own QP row. Rows evaluated at every
//! trajectory state (velocity, torque, pump flow, smooth-mode joint limits)
//! are grouped by (family, segment, joint); a group contributes its worst
//! state only, to the QP and to the merit alike, so the QP model and the
//! merit it is judged by agree at `d = 0`. Joint limits of keypoints and the
//! interval bounds are bounds of the QP, not rows.
//!
//! A pass takes its rows through a [`Sink`]; after the first pass of a
//! level it uses two, one per half of the states ([`split`]), which a
//! [`Fork`] may run at the same time: their QP rows are disjoint slices
//! (slots are assigned in state order), and the second half's sums are
//! added to the first's once both are done.

use core::ops::Range;

use crate::constraints::{
    keypoint_rows, prepare, state_rows, ConstraintError, ConstraintRow, Family, Jacobians, Problem,
    VariableLayout, Workspace, MAX_VARIABLES, N_FAMILIES,
};
use crate::fork::Fork;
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

/// The slot map of a half that gets no rows (the assigning pass has one).
static EMPTY_SLOTS: Slots = Slots::new();

/// QP rows per group: its worst states. One is not enough: where a limit is
/// active over a stretch of a segment (pump flow, a velocity plateau), the
/// state that is worst changes with the step and a single row lets the
/// others overshoot, which collapses the trust region.
pub(crate) const GROUP_ROWS: usize = 2;

/// Cone and turn rows count as met at 1/50 of the checker's tolerance: the
/// checker measures them as angles, e.g. `row / (|d_i| |d_i+1|)` for a turn,
/// which is up to ~20 x the row value for the shortest segments.
const ANGLE_STRICTNESS: f64 = 50.0;

/// Where each row goes in the QP; built on the first pass of a level.
#[derive(Debug, Clone)]
pub(crate) struct Slots {
    group: [[[u16; NJ]; MAX_SEGMENTS]; GROUPED.len()],
    /// Keypoint rows (they come first, in the order `evaluate` emits them).
    keypoint_rows: usize,
    /// Slots in use.
    pub len: usize,
    /// Family of each slot's row.
    pub family: [Family; Slots::CAPACITY],
}

const _: () = assert!(Slots::CAPACITY >= super::SQP_ROWS);

impl Slots {
    /// Most slots: at least [`super::SQP_ROWS`] (a const assertion below
    /// keeps them in step), so the default workspace's rows all get one.
    pub const CAPACITY: usize = 512;

    pub const fn new() -> Self {
        Self {
            group: [[[NO_SLOT; NJ]; MAX_SEGMENTS]; GROUPED.len()],
            keypoint_rows: 0,
            len: 0,
            family: [Family::SweptVolume; Slots::CAPACITY],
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

fn scaled(row: &ConstraintRow, margin: f64, joint_margin: f64) -> Scaled {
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
            lower: row.lower + joint_margin,
            upper: row.upper - joint_margin,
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

/// Margin on the joint ranges of the waypoints (smooth mode) at a waypoint
/// step of [`JOINT_MARGIN_STEP`] or less, rad.
const JOINT_MARGIN: f64 = 2e-4;

/// Waypoint step up to which [`JOINT_MARGIN`] holds, s. The spline bulges
/// between two waypoints by up to about `|qdd| h^2 / 8`; beyond this step
/// the margin grows as `h^2` ([`joint_margin`]).
const JOINT_MARGIN_STEP: f64 = 0.02;

/// The joint-range margin at waypoint step `h` (s), rad: [`JOINT_MARGIN`]
/// times `max(1, (h / JOINT_MARGIN_STEP)^2)`, i.e. the bulge `|qdd| h^2 /
/// 8` of the accelerations (4 rad/s^2) that the fixed margin covers at
/// the default 0.02 s step. At the onboard `Q = 20` and 1 s intervals
/// (`h` = 0.05 s) it is 1.25e-3 rad: with 2e-4 rad there, converged plans
/// overshot a joint limit between waypoints by up to 1e-4 rad.
fn joint_margin(h: f64) -> f64 {
    let x = h / JOINT_MARGIN_STEP;
    if x > 1.0 {
        JOINT_MARGIN * x * x
    } else {
        JOINT_MARGIN
    }
}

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
    /// The rows differ from the first pass of this level.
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

/// What the second half of a split pass owns: its own constraint scratch
/// and its own cost model, added to the first half's after both ran.
#[derive(Clone)]
pub(crate) struct HalfScratch<const N: usize> {
    rows: Workspace,
    gradient: [f64; N],
    hessian: [[f64; N]; N],
}

impl<const N: usize> HalfScratch<N> {
    pub fn new(model: &crate::model::Model) -> Self {
        Self {
            rows: Workspace::new(model),
            gradient: [0.0; N],
            hessian: [[0.0; N]; N],
        }
    }
}

/// How a pass divides the states: the first half (with the keypoint rows)
/// takes the segments below `M / 2`, the second the rest, each with its own
/// QP slots (`first_slot` on). In paper mode the junction-incoming states,
/// which follow the waypoints, go with the half of their segment.
struct Split {
    first: [Range<usize>; 2],
    second: [Range<usize>; 2],
    first_slot: usize,
}

/// The split of `traj`'s states by segment, or `None` where the slots do not
/// divide there (they are assigned in state order, so they always do once
/// assigned; fewer than two segments are not split).
fn split(traj: &Trajectory, slots: &Slots) -> Option<Split> {
    let segments = traj.n_segments();
    if segments < 2 || slots.len == 0 {
        return None;
    }
    let half = segments / 2;
    let (mut below_max, mut above_min) = (None::<usize>, usize::MAX);
    for code in &slots.group {
        for (seg, joints) in code.iter().enumerate() {
            for &cell in joints.iter().filter(|c| **c != NO_SLOT) {
                let cell = cell as usize;
                if seg < half {
                    below_max = Some(below_max.map_or(cell, |m: usize| m.max(cell)));
                } else {
                    above_min = above_min.min(cell);
                }
            }
        }
    }
    if above_min == usize::MAX
        || above_min < slots.keypoint_rows
        || below_max.is_some_and(|m| m + GROUP_ROWS > above_min)
    {
        return None;
    }
    let q = traj.waypoints_per_segment();
    let (waypoints, states) = (traj.n_waypoints(), traj.n_states());
    // Junction-incoming state of keypoint i: segment max(i - 1, 0).
    let junction = (waypoints + half + 1).min(states);
    Some(Split {
        first: [0..half * q, waypoints.min(states)..junction],
        second: [half * q..waypoints, junction..states],
        first_slot: above_min,
    })
}

/// The QP part one half of a pass writes: its slots `[base, base + len)`
/// and a cost model to add to.
struct QpPart<'a, const N: usize> {
    rows: &'a mut [[f64; N]],
    row_lower: &'a mut [f64],
    row_upper: &'a mut [f64],
    row_penalty: &'a mut [f64],
    gradient: &'a mut [f64; N],
    hessian: &'a mut [[f64; N]; N],
    cost_scale: f64,
    penalty: f64,
    gauss_newton: bool,
}

/// The slot map: assigned by the first pass of a level, read by the rest.
enum SlotMap<'a> {
    Assign(&'a mut Slots),
    Fixed(&'a Slots),
}

/// One half of a pass: takes the rows of its states one at a time.
struct Sink<'a, const N: usize> {
    traj: &'a Trajectory,
    layout: VariableLayout,
    margin: f64,
    slots: SlotMap<'a>,
    /// First slot of `score` (and of the QP part's rows).
    base: usize,
    /// Rows the QP and the slot map hold.
    capacity: usize,
    score: &'a mut [f64],
    /// Keypoint rows' scaled values (the first half only).
    value: &'a mut [f64],
    qp: Option<QpPart<'a, N>>,
    measure: Measure,
    keypoint_ordinal: usize,
    state: Option<(usize, TrajectoryState)>,
    failure: Option<PassError>,
    /// A torque row's nonzero columns and their entries.
    nz: [usize; MAX_VARIABLES],
    dr: [f64; MAX_VARIABLES],
}

impl<const N: usize> Sink<'_, N> {
    fn visit(&mut self, row: &ConstraintRow) {
        if self.failure.is_some() {
            return;
        }
        let traj = self.traj;
        if let Some(i) = row.location.state {
            if self.state.map(|(k, _)| k) != Some(i) {
                self.state = traj.state(i).ok().map(|st| (i, st));
            }
        }
        let st = match (row.location.state, self.state.as_ref()) {
            (Some(i), Some((k, st))) if *k == i => Some(*st),
            _ => None,
        };
        // Only the per-waypoint joint-limit rows need the waypoint step (a
        // division per row on the hot path otherwise).
        let joint = match st {
            Some(s) if row.family == Family::JointLimits => {
                let t = traj.intervals().get(s.segment).copied().unwrap_or(0.0);
                joint_margin(t / traj.waypoints_per_segment() as f64)
            }
            _ => JOINT_MARGIN,
        };
        let sc = scaled(row, self.margin, joint);
        let n = self.layout.len();

        // Torque cost and its Gauss-Newton model on r = sqrt(w) tau.
        if row.family == Family::Torque {
            if let Some(st) = st.filter(|s| s.weight > 0.0) {
                let w = st.weight;
                let tau = row.value;
                self.measure.cost += w * tau * tau;
                if let Some(part) = self.qp.as_mut() {
                    let (nz, dr) = (&mut self.nz, &mut self.dr);
                    let sw = libm::sqrt(w);
                    let t_col = self.layout.interval(st.segment);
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
                    let c2 = 2.0 * part.cost_scale;
                    for a in 0..k {
                        let ca = nz[a];
                        part.gradient[ca] += c2 * r * dr[a];
                        if part.gauss_newton {
                            for b in 0..k {
                                part.hessian[ca][nz[b]] += c2 * dr[a] * dr[b];
                            }
                        }
                    }
                }
            }
        }

        let (slot, grouped) = match kind(row, st.as_ref()) {
            Kind::Bound => return,
            Kind::Keypoint => {
                let s = self.keypoint_ordinal;
                self.keypoint_ordinal += 1;
                match &mut self.slots {
                    SlotMap::Assign(slots) => slots.keypoint_rows = self.keypoint_ordinal,
                    SlotMap::Fixed(slots) if s >= slots.keypoint_rows => {
                        self.failure = Some(PassError::Structure);
                        return;
                    }
                    SlotMap::Fixed(_) => {}
                }
                (s, false)
            }
            Kind::Group(code, seg, joint) => match &mut self.slots {
                SlotMap::Assign(slots) => {
                    let next = slots.keypoint_rows.max(slots.len);
                    let cell = &mut slots.group[code][seg][joint];
                    if *cell == NO_SLOT {
                        *cell = next as u16;
                    }
                    (*cell as usize, true)
                }
                SlotMap::Fixed(slots) => match slots.group[code][seg][joint] {
                    NO_SLOT => {
                        self.failure = Some(PassError::Structure);
                        return;
                    }
                    cell => (cell as usize, true),
                },
            },
        };
        let width = if grouped { GROUP_ROWS } else { 1 };
        if slot + width > self.capacity {
            self.failure = Some(PassError::TooManyRows);
            return;
        }
        if slot < self.base || slot + width > self.base + self.score.len() {
            // Not this half's slot: the split does not match the slot map.
            self.failure = Some(PassError::Structure);
            return;
        }
        if let SlotMap::Assign(slots) = &mut self.slots {
            slots.len = slots.len.max(slot + width);
            for f in &mut slots.family[slot..slot + width] {
                *f = row.family;
            }
        }
        self.measure.record(row, &sc);
        let score = (row.value - sc.upper).max(sc.lower - row.value) / sc.scale;
        let score = if score.is_nan() { f64::INFINITY } else { score };
        let local = slot - self.base;
        // A group keeps its GROUP_ROWS worst states (in no order): a worse
        // state replaces the least bad one in place.
        let at = if grouped {
            let weakest = (local..local + width)
                .min_by(|&a, &b| self.score[a].total_cmp(&self.score[b]))
                .unwrap_or(local);
            if score <= self.score[weakest] {
                return;
            }
            weakest
        } else {
            self.measure.violation += dist(row.value, sc.lower, sc.upper) / sc.scale;
            if let Some(v) = self.value.get_mut(slot) {
                *v = row.value / sc.scale;
            }
            local
        };
        self.score[at] = score;
        if let Some(part) = self.qp.as_mut() {
            let inv = 1.0 / sc.scale;
            for c in 0..n {
                part.rows[at][c] = row.jacobian[c] * inv;
            }
            part.row_lower[at] = (sc.lower - row.value) * inv;
            part.row_upper[at] = (sc.upper - row.value) * inv;
            part.row_penalty[at] = part.penalty;
        }
    }
}

impl Measure {
    /// Adds the measure of the states after this one's, as if their rows
    /// had been recorded here in order.
    fn merge(&mut self, later: &Measure) {
        self.cost += later.cost;
        self.violation += later.violation;
        for (mine, theirs) in self.family_max.iter_mut().zip(later.family_max) {
            if theirs > *mine || theirs.is_nan() {
                *mine = theirs;
            }
        }
        // `record` lets every NaN replace the worst, and anything larger.
        if later.max_normalized.is_nan()
            || (!self.max_normalized.is_nan() && later.max_normalized > self.max_normalized)
        {
            self.max_normalized = later.max_normalized;
            self.worst = later.worst;
        }
    }
}

/// The QP parts of the two halves: rows `[0, at)` and the QP's own cost
/// model for the first; for a split pass (`split`) rows `[at, M)` and the
/// given cost model (zeroed here) for the second.
#[allow(clippy::type_complexity)]
fn qp_parts<'a, const N: usize, const M: usize>(
    target: &'a mut Target<'_, N, M>,
    gradient: &'a mut [f64; N],
    hessian: &'a mut [[f64; N]; N],
    at: usize,
    n: usize,
    split: bool,
) -> (Option<QpPart<'a, N>>, Option<QpPart<'a, N>>) {
    let Target::Qp {
        qp,
        cost_scale,
        penalty,
        gauss_newton,
    } = target
    else {
        return (None, None);
    };
    let (cost_scale, penalty, gauss_newton) = (*cost_scale, *penalty, *gauss_newton);
    if split {
        gradient[..n].fill(0.0);
        if gauss_newton {
            for r in &mut hessian[..n] {
                r[..n].fill(0.0);
            }
        }
    }
    let (rows_a, rows_b) = qp.rows.split_at_mut(at);
    let (lower_a, lower_b) = qp.row_lower.split_at_mut(at);
    let (upper_a, upper_b) = qp.row_upper.split_at_mut(at);
    let (penalty_a, penalty_b) = qp.row_penalty.split_at_mut(at);
    let first = QpPart {
        rows: rows_a,
        row_lower: lower_a,
        row_upper: upper_a,
        row_penalty: penalty_a,
        gradient: &mut qp.gradient,
        hessian: &mut qp.hessian,
        cost_scale,
        penalty,
        gauss_newton,
    };
    let second = split.then_some(QpPart {
        rows: rows_b,
        row_lower: lower_b,
        row_upper: upper_b,
        row_penalty: penalty_b,
        gradient,
        hessian,
        cost_scale,
        penalty,
        gauss_newton,
    });
    (Some(first), second)
}

/// Evaluates every row at `traj` and returns the merit's parts; with
/// [`Target::Qp`] also fills the QP's cost model and rows (bounds are left to
/// the caller). On the first pass of a level (`slots.len == 0`) the slots are
/// assigned, in one sweep over the states; later passes take the states in
/// two halves ([`split`]) through `fork`, the second on `half`'s scratch,
/// and add the second's sums to the first's.
#[allow(clippy::too_many_arguments)]
pub(crate) fn pass<S: Surface + ?Sized, const E: usize, const N: usize, const M: usize>(
    problem: &Problem<'_, S, E>,
    traj: &Trajectory,
    ws: &mut Workspace,
    half: &mut HalfScratch<N>,
    fork: &dyn Fork,
    slots: &mut Slots,
    scratch: &mut PassScratch<M>,
    margin: f64,
    mut target: Target<'_, N, M>,
) -> Result<Measure, PassError> {
    let jac = match target {
        Target::Merit => Jacobians::No,
        Target::Qp { .. } => Jacobians::Yes,
    };
    let layout = prepare(problem, traj, ws, jac)?;
    let n = layout.len();
    let assign = slots.len == 0;
    if assign {
        slots.clear();
    }
    if let Target::Qp { ref mut qp, .. } = target {
        qp.reset(n, slots.len.min(M));
    }
    scratch.score.fill(f64::NEG_INFINITY);
    let halves = if assign { None } else { split(traj, slots) };
    let all = [0..traj.n_states(), 0..0];
    let (first_states, second_states, at) = match &halves {
        Some(h) => (h.first.clone(), h.second.clone(), h.first_slot.min(M)),
        None => (all, [0..0, 0..0], M),
    };
    let (score_a, score_b) = scratch.score.split_at_mut(at);
    let (part_a, part_b) = qp_parts(
        &mut target,
        &mut half.gradient,
        &mut half.hessian,
        at,
        n,
        halves.is_some(),
    );
    let (map_a, map_b) = if assign {
        (SlotMap::Assign(slots), SlotMap::Fixed(&EMPTY_SLOTS))
    } else {
        (SlotMap::Fixed(&*slots), SlotMap::Fixed(&*slots))
    };
    let sink = |slots, base, score, value, qp| Sink {
        traj,
        layout,
        margin,
        slots,
        base,
        capacity: M.min(Slots::CAPACITY),
        score,
        value,
        qp,
        measure: Measure::new(),
        keypoint_ordinal: 0,
        state: None,
        failure: None,
        nz: [0; MAX_VARIABLES],
        dr: [0.0; MAX_VARIABLES],
    };
    let mut a = sink(map_a, 0, score_a, &mut scratch.value[..], part_a);
    let mut b = sink(map_b, at, score_b, &mut [][..], part_b);
    let (mut result_a, mut result_b) = (Ok(()), Ok(()));
    let mut first = || {
        keypoint_rows(problem, traj, &layout, ws, jac, |r| a.visit(r));
        result_a = state_rows(problem, traj, &layout, ws, jac, first_states.clone(), |r| {
            a.visit(r)
        });
    };
    if halves.is_some() {
        let rows_b = &mut half.rows;
        let mut second = || {
            result_b = state_rows(
                problem,
                traj,
                &layout,
                rows_b,
                jac,
                second_states.clone(),
                |r| b.visit(r),
            );
        };
        fork.join(&mut first, &mut second);
    } else {
        first();
    }
    // Errors in row order: the first half's rows come first.
    result_a?;
    if let Some(e) = a.failure {
        return Err(e);
    }
    result_b?;
    if let Some(e) = b.failure {
        return Err(e);
    }
    let mut m = a.measure;
    m.merge(&b.measure);
    if !assign && a.keypoint_ordinal != slots.keypoint_rows {
        return Err(PassError::Structure);
    }
    for s in slots.keypoint_rows..slots.len {
        if scratch.score[s] > 0.0 {
            m.violation += scratch.score[s];
        }
    }
    if let Target::Qp {
        qp, gauss_newton, ..
    } = target
    {
        if halves.is_some() {
            for c in 0..n {
                qp.gradient[c] += half.gradient[c];
            }
            if gauss_newton {
                for (r, h) in qp.hessian[..n].iter_mut().zip(&half.hessian[..n]) {
                    for c in 0..n {
                        r[c] += h[c];
                    }
                }
            }
        }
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

#[cfg(test)]
mod tests {
    use super::joint_margin;

    #[test]
    fn the_joint_margin_grows_with_the_square_of_the_waypoint_step_beyond_20_ms() {
        assert_eq!(joint_margin(0.01), 2e-4);
        assert_eq!(joint_margin(0.02), 2e-4);
        assert!((joint_margin(0.05) - 1.25e-3).abs() < 1e-15);
        assert!((joint_margin(0.04) - 8e-4).abs() < 1e-15);
    }
}
