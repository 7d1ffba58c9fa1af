//! The 14 constraint families of `problem.md` as rows `lower <= g(x) <= upper`
//! with exact dense Jacobians with respect to the decision variables.
//!
//! # Decision variables ([`VariableLayout`])
//!
//! `x = [k_0[0..4], k_1[0..4], .., k_M[0..4], T_0 .. T_{M-1}]`: keypoint `m`,
//! joint `j` is column `4 m + j`, interval `l` is column `4 (M + 1) + l`; at
//! most [`MAX_VARIABLES`] `= 49` columns. Every row carries the full row; the
//! SQP pins the swing column and fixed intervals itself.
//!
//! # Where each family is evaluated
//!
//! Keypoint families use the tip, heel, pin and heading of the bucket in the
//! excavation plane `(r, z)` at the keypoint's own swing angle (`r` = the
//! point's component along the swing direction `(cos q0, sin q0, 0)`, which
//! equals the horizontal distance from the swing axis for points in front of
//! it). The keypoints `a, b, c, d` are `k0, k1, k2, k4` (problem.md default),
//! so at least 5 keypoints are needed.
//!
//! | family | rows |
//! |---|---|
//! | 1 swept volume | `W * area(a, b, c, d)` in `[V_min, V_max]`; the shoelace area is signed, positive for the clockwise (dig) order a -> b -> c -> d |
//! | 2 depth | tip at b, c: `s(r) - z` in `[Z1, Z2]`; heel at b, c: `s(r) - z <= Z2` |
//! | 3 on surface | `z - s(r)` in `[-0.01, 0.01]` m at a (entry) and d (exit) |
//! | 4 entry heading | `d_h . n1 <= 0`, `d_h . n2 <= 0` at a (cone around `-n(r_a)`) |
//! | 5 lift heading | the same pair around `+z` at each lift keypoint |
//! | 6 penetration | `(p(k1) - p(k0)) . n(r_a) <= 0`, m |
//! | 7 monotonic | `(d_h,i x d_h,i+1) f <= 0` (`= d_h,i+1 . R90 d_h,i` up to a right angle) for every consecutive pair; `(d_t,i x d_t,i+1) f <= 0` (m^2: the cross product, times a factor `f` that is 1 up to a right angle and grows without bound towards a reversal, which the cross product alone lets pass) for i = 0..2, and the same for `(d_t,i, d_t,i+2)`, i = 0, 1, where `d_t,i+1` is shorter than 2 mm (the checker measures the turn across a still tip; free rows elsewhere) |
//! | 8 velocity | `qd_j` in `[-v_max, v_max]` at every state |
//! | 9 torque | `tau_j` in `[-tau_max, tau_max]` at every state |
//! | 10 joint limits | `q_j` in `[q_min, q_max]` at every keypoint (paper) / every waypoint (smooth) |
//! | 11 interval bounds | `T_l` in `[T_min, T_max]` |
//! | 12 pump flow | `sum_j A_j abs(sdot_j) <= Q_max` at every state (switchable) |
//! | 13 dig zone | tip `r` of k0..k4 in `dig_zone_r` |
//! | 14 lift clearance | `z - s(r) >= 0` for tip, heel and pin at each lift keypoint |
//!
//! "Every state" is every state of [`Trajectory`]: the waypoints (outgoing
//! velocity), the final keypoint and, in paper mode, every keypoint with its
//! incoming velocity and junction acceleration, so each junction is evaluated
//! with both adjacent velocities. The cone hyperplanes for a cone of
//! half-angle `alpha` around the unit axis `u` are
//! `n1 = R90 Rot(alpha) u` and `n2 = -R90 Rot(-alpha) u`
//! (`R90 (r, z) = (-z, r)`); their intersection is exactly the cone.
//!
//! # Streaming
//!
//! [`evaluate`] calls a visitor once per row with a borrowed
//! [`ConstraintRow`]; nothing is stored (a 7-keypoint, Q = 50 trajectory has
//! about 2800 dynamic rows). [`Summary`] folds rows into the worst margin per
//! family. [`state_torque`] exposes the per-state torque and its Jacobian
//! (and `d weight / dT`) for the SQP's cost.
//!
//! # Terrain derivatives
//!
//! The normal `n(r)` depends on `s''(r)`, which [`Surface`] does not give; it
//! is taken as the central difference of the slope with step
//! [`CURVATURE_STEP`]. That is exact for piecewise linear and piecewise
//! quadratic surfaces (the true terrain and [`crate::terrain::SmoothedTerrain`])
//! except within the step of a breakpoint.

mod dynamic;
mod geometry;
mod kinematic;

use core::fmt;

use crate::error::StateError;
use crate::linkage::Linkage;
use crate::model::{Data, Model};
use crate::params::{ScenarioParams, MAX_KEYPOINTS, NJ};
use crate::soil::{BucketElements, SoilError, SoilModel};
use crate::soil_dynamics::DynamicsError;
use crate::terrain::{Surface, TerrainError};
use crate::trajectory::{Trajectory, TrajectoryError, TrajectoryState, MAX_SEGMENTS};

pub use dynamic::{state_torque, StateTorque};
pub use geometry::{keypoint_geometry, KeypointGeometry, PlanePoint};

/// Most decision variables: `4 * MAX_KEYPOINTS + MAX_SEGMENTS` = 49.
pub const MAX_VARIABLES: usize = NJ * MAX_KEYPOINTS + MAX_SEGMENTS;

/// Half-width of the entry / exit band of family 3, m.
pub const SURFACE_BAND: f64 = 0.01;

/// Step of the slope difference that gives `s''(r)`, m.
pub const CURVATURE_STEP: f64 = 1e-6;

/// A task's `volume_min` above this many bucket capacities is rejected.
pub const CAPACITY_FACTOR: f64 = 1.25;

/// Keypoint indices of a, b, c, d.
pub const DIG_KEYPOINTS: [usize; 4] = [0, 1, 2, 4];

/// Keypoints needed by the dig families (a .. d = k0 .. k4).
pub const MIN_KEYPOINTS: usize = 5;

/// The decision-variable layout, defined once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VariableLayout {
    n_keypoints: usize,
}

impl VariableLayout {
    /// Layout for `n_keypoints` keypoints (`M + 1`) and `M` intervals.
    pub const fn new(n_keypoints: usize) -> Self {
        Self { n_keypoints }
    }
    /// `M + 1`.
    pub const fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }
    /// `M`.
    pub const fn n_intervals(&self) -> usize {
        self.n_keypoints.saturating_sub(1)
    }
    /// Column of keypoint `m`, joint `j`.
    pub const fn keypoint(&self, m: usize, j: usize) -> usize {
        NJ * m + j
    }
    /// Column of interval `T_l`.
    pub const fn interval(&self, l: usize) -> usize {
        NJ * self.n_keypoints + l
    }
    /// Number of columns, `4 (M + 1) + M`.
    pub const fn len(&self) -> usize {
        NJ * self.n_keypoints + self.n_intervals()
    }
    /// No columns (never for a valid trajectory).
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Packs keypoints and intervals into `x` (first `len()` entries).
    pub fn pack(&self, keypoints: &[[f64; NJ]], intervals: &[f64]) -> [f64; MAX_VARIABLES] {
        let mut x = [0.0; MAX_VARIABLES];
        for (m, k) in keypoints.iter().take(self.n_keypoints).enumerate() {
            for j in 0..NJ {
                x[self.keypoint(m, j)] = k[j];
            }
        }
        for (l, t) in intervals.iter().take(self.n_intervals()).enumerate() {
            x[self.interval(l)] = *t;
        }
        x
    }
    /// Unpacks `x` into keypoints and intervals.
    pub fn unpack(
        &self,
        x: &[f64],
    ) -> (
        heapless::Vec<[f64; NJ], MAX_KEYPOINTS>,
        heapless::Vec<f64, MAX_SEGMENTS>,
    ) {
        let mut k = heapless::Vec::new();
        let mut t = heapless::Vec::new();
        for m in 0..self.n_keypoints.min(MAX_KEYPOINTS) {
            let v =
                core::array::from_fn(|j| x.get(self.keypoint(m, j)).copied().unwrap_or(f64::NAN));
            let _ = k.push(v);
        }
        for l in 0..self.n_intervals().min(MAX_SEGMENTS) {
            let _ = t.push(x.get(self.interval(l)).copied().unwrap_or(f64::NAN));
        }
        (k, t)
    }
}

/// The 14 constraint families of problem.md, in its order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Family {
    /// 1: swept volume window.
    SweptVolume,
    /// 2: depth window of b and c (tip), heel depth.
    Depth,
    /// 3: entry and exit on the surface.
    OnSurface,
    /// 4: heading cone at entry.
    EntryHeading,
    /// 5: heading cone while lifting.
    LiftHeading,
    /// 6: penetration goes into the soil.
    PenetrationDirection,
    /// 7a: the heading turns one way (clockwise).
    HeadingMonotonic,
    /// 7b: the tip motion turns one way inside the soil.
    TranslationMonotonic,
    /// 8: joint speed.
    Velocity,
    /// 9: joint torque.
    Torque,
    /// 10: joint position range.
    JointLimits,
    /// 11: interval bounds.
    IntervalBounds,
    /// 12: pump flow.
    PumpFlow,
    /// 13: dig zone (tip radius of k0..k4).
    DigZone,
    /// 14: lift clearance (tip, heel, pin above the terrain).
    LiftClearance,
}

/// Number of [`Family`] variants (constraint 7 has two: heading, translation).
pub const N_FAMILIES: usize = 15;

impl Family {
    /// Every family, in problem.md order.
    pub const ALL: [Family; N_FAMILIES] = [
        Family::SweptVolume,
        Family::Depth,
        Family::OnSurface,
        Family::EntryHeading,
        Family::LiftHeading,
        Family::PenetrationDirection,
        Family::HeadingMonotonic,
        Family::TranslationMonotonic,
        Family::Velocity,
        Family::Torque,
        Family::JointLimits,
        Family::IntervalBounds,
        Family::PumpFlow,
        Family::DigZone,
        Family::LiftClearance,
    ];

    /// Index in [`Family::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// Name as in the scenario README (`on_surface` covers
    /// `entry_on_surface` and `exit_on_surface`, see [`Location::name`]).
    pub fn name(self) -> &'static str {
        match self {
            Family::SweptVolume => "swept_volume",
            Family::Depth => "depth",
            Family::OnSurface => "on_surface",
            Family::EntryHeading => "entry_heading",
            Family::LiftHeading => "lift_heading",
            Family::PenetrationDirection => "penetration_direction",
            Family::HeadingMonotonic => "heading_monotonic",
            Family::TranslationMonotonic => "translation_monotonic",
            Family::Velocity => "velocity",
            Family::Torque => "torque",
            Family::JointLimits => "joint_limits",
            Family::IntervalBounds => "interval_bounds",
            Family::PumpFlow => "pump_flow",
            Family::DigZone => "dig_zone",
            Family::LiftClearance => "lift_clearance",
        }
    }

    /// Unit of the row values.
    pub fn unit(self) -> &'static str {
        match self {
            Family::SweptVolume => "m^3",
            Family::Depth | Family::OnSurface | Family::PenetrationDirection => "m",
            Family::DigZone | Family::LiftClearance => "m",
            Family::EntryHeading | Family::LiftHeading | Family::HeadingMonotonic => "1",
            Family::TranslationMonotonic => "m^2",
            Family::Velocity => "rad/s",
            Family::Torque => "N m",
            Family::JointLimits => "rad",
            Family::IntervalBounds => "s",
            Family::PumpFlow => "m^3/s",
        }
    }

    /// Whether the family needs the dynamics / hydraulics (evaluated per state).
    pub fn is_dynamic(self) -> bool {
        matches!(self, Family::Velocity | Family::Torque | Family::PumpFlow)
    }

    /// Feasibility tolerance for a row of this family whose active bound is
    /// `limit` (problem.md): 0.1 % of the limit for velocity, torque and pump
    /// flow; `1e-6 * max(|limit|, 1)` for everything else.
    pub fn tolerance(self, limit: f64) -> f64 {
        if self.is_dynamic() {
            1e-3 * libm::fabs(limit)
        } else {
            1e-6 * libm::fabs(limit).max(1.0)
        }
    }
}

impl Family {
    /// `margin` in units of the tolerance at `limit` (below -1: violated);
    /// comparable across joints with different limits.
    pub fn normalized_margin(self, margin: f64, limit: f64) -> f64 {
        let m = margin / self.tolerance(limit);
        if m.is_nan() {
            f64::NEG_INFINITY
        } else {
            m
        }
    }
}

impl fmt::Display for Family {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Which bucket point or sub-row a row is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Nothing more specific.
    None,
    /// The tooth tip.
    Tip,
    /// The heel.
    Heel,
    /// The bucket pin.
    Pin,
    /// Cone hyperplane 1 or 2.
    Hyperplane(u8),
}

impl Part {
    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            Part::None => "",
            Part::Tip => "tip",
            Part::Heel => "heel",
            Part::Pin => "pin",
            Part::Hyperplane(1) => "hyperplane 1",
            Part::Hyperplane(_) => "hyperplane 2",
        }
    }
}

/// Where a row (or a checked value) is evaluated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Location {
    /// Keypoint (for pairs: the first of the pair; intervals: `l`).
    pub keypoint: Option<usize>,
    /// Trajectory state index (dynamic rows).
    pub state: Option<usize>,
    /// Joint.
    pub joint: Option<usize>,
    /// Time from the start, s.
    pub time: f64,
    /// Bucket point or sub-row.
    pub part: Part,
}

impl Location {
    /// At keypoint `k` (time `t`).
    pub const fn keypoint(k: usize, t: f64, part: Part) -> Self {
        Self {
            keypoint: Some(k),
            state: None,
            joint: None,
            time: t,
            part,
        }
    }

    /// The scenario-README name of a row of `family` here: family 3 splits
    /// into `entry_on_surface` (keypoint 0) and `exit_on_surface`.
    pub fn name(&self, family: Family) -> &'static str {
        match (family, self.keypoint) {
            (Family::OnSurface, Some(0)) => "entry_on_surface",
            (Family::OnSurface, _) => "exit_on_surface",
            _ => family.name(),
        }
    }
}

/// One row `lower <= value <= upper` with its Jacobian.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstraintRow {
    /// Family.
    pub family: Family,
    /// Where.
    pub location: Location,
    /// `g(x)`.
    pub value: f64,
    /// Lower bound (`-inf` if none).
    pub lower: f64,
    /// Upper bound (`+inf` if none).
    pub upper: f64,
    /// `dg/dx` in [`VariableLayout`] order; entries beyond `layout.len()` are
    /// zero; all zero when Jacobians were not asked for.
    pub jacobian: [f64; MAX_VARIABLES],
}

impl ConstraintRow {
    fn new(family: Family, location: Location, value: f64, lower: f64, upper: f64) -> Self {
        Self {
            family,
            location,
            value,
            lower,
            upper,
            jacobian: [0.0; MAX_VARIABLES],
        }
    }

    /// `min(value - lower, upper - value)`: negative when violated.
    pub fn margin(&self) -> f64 {
        (self.value - self.lower).min(self.upper - self.value)
    }

    /// The bound nearer to the value (the one that is or would be active).
    pub fn limit(&self) -> f64 {
        if self.value - self.lower <= self.upper - self.value {
            self.lower
        } else {
            self.upper
        }
    }

    /// Within problem.md's tolerance of its bounds.
    pub fn satisfied(&self) -> bool {
        self.margin() >= -self.family.tolerance(self.limit())
    }
}

/// Switches of the constraint set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Settings {
    /// Constraint 12 (pump flow); off to reproduce the paper.
    pub pump_flow: bool,
    /// Paper mode only: emit velocity rows only where the velocity is new
    /// (the first waypoint of each segment); the other states repeat the
    /// same `v_i` exactly, so nothing is lost and the QP gets `4 M` instead
    /// of `4 (M Q + M + 2)` velocity rows. Off by default (every state).
    pub distinct_velocity_rows_only: bool,
    /// With `pump_flow`: also emit, at every state, one pump-flow row per
    /// cylinder with that cylinder's flow counted for the opposite
    /// direction, `total - flow_k - A_k(opposite) |sdot_k|` (location joint
    /// `k`). Each is a lower bound of the true flow, so the limit implies
    /// it; it exists for linearisations: where a cylinder is about to
    /// reverse, `|sdot_k|` has a kink and the ordinary row's gradient says
    /// the flow falls through the reversal, while on the far side it rises
    /// again. The SQP turns this on; off by default.
    pub pump_flow_reversal_rows: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            pump_flow: true,
            distinct_velocity_rows_only: false,
            pump_flow_reversal_rows: false,
        }
    }
}

/// Why constraints could not be evaluated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConstraintError {
    /// Task sanity: `volume_min` above [`CAPACITY_FACTOR`] x the bucket
    /// capacity; the task cannot be filled (family: swept volume).
    TaskInfeasible {
        /// Always [`Family::SweptVolume`].
        family: Family,
        /// The task's `volume_min`, m^3.
        volume_min: f64,
        /// The bucket's capacity, m^3.
        capacity: f64,
    },
    /// Fewer keypoints than the dig families need.
    TooFewKeypoints {
        /// Keypoints given.
        count: usize,
        /// Needed ([`MIN_KEYPOINTS`]).
        needed: usize,
    },
    /// A lift keypoint index beyond the trajectory.
    LiftKeypoint {
        /// The index.
        index: usize,
        /// Keypoints in the trajectory.
        count: usize,
    },
    /// A scenario number is not finite or not ordered; `what` names it.
    InvalidScenario {
        /// The field.
        what: &'static str,
    },
    /// The trajectory was refused.
    Trajectory(TrajectoryError),
    /// The terrain was refused.
    Terrain(TerrainError),
    /// Soil model or bucket elements could not be built.
    Soil(SoilError),
    /// A keypoint was refused by the model (non-finite).
    Keypoint {
        /// Keypoint index.
        keypoint: usize,
        /// Why.
        error: StateError,
    },
    /// The dynamics refused a state (e.g. outside the joint range).
    Dynamics {
        /// Trajectory state index.
        state: usize,
        /// Why.
        error: DynamicsError,
    },
}

impl From<TrajectoryError> for ConstraintError {
    fn from(e: TrajectoryError) -> Self {
        ConstraintError::Trajectory(e)
    }
}

impl From<TerrainError> for ConstraintError {
    fn from(e: TerrainError) -> Self {
        ConstraintError::Terrain(e)
    }
}

impl From<SoilError> for ConstraintError {
    fn from(e: SoilError) -> Self {
        ConstraintError::Soil(e)
    }
}

impl fmt::Display for ConstraintError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConstraintError::TaskInfeasible {
                family,
                volume_min,
                capacity,
            } => write!(
                f,
                "task infeasible ({family}): volume_min {volume_min} m^3 exceeds {CAPACITY_FACTOR} x the bucket capacity {capacity} m^3"
            ),
            ConstraintError::TooFewKeypoints { count, needed } => write!(
                f,
                "the dig constraints need at least {needed} keypoints (a, b, c, rotation, d), got {count}"
            ),
            ConstraintError::LiftKeypoint { index, count } => write!(
                f,
                "lift keypoint {index} is beyond the {count} keypoints of the trajectory"
            ),
            ConstraintError::InvalidScenario { what } => write!(f, "scenario: {what}"),
            ConstraintError::Trajectory(e) => write!(f, "trajectory: {e}"),
            ConstraintError::Terrain(e) => write!(f, "terrain: {e}"),
            ConstraintError::Soil(e) => write!(f, "{e}"),
            ConstraintError::Keypoint { keypoint, error } => {
                write!(f, "keypoint {keypoint}: {error}")
            }
            ConstraintError::Dynamics { state, error } => {
                write!(f, "dynamics at trajectory state {state}: {error}")
            }
        }
    }
}

impl core::error::Error for ConstraintError {}

/// Task sanity (problem.md): rejects a `volume_min` above 1.25 x the bucket
/// capacity, naming the swept-volume family and the capacity.
pub fn check_task(model: &Model, scenario: &ScenarioParams) -> Result<(), ConstraintError> {
    let capacity = model.bucket.capacity;
    let vmin = scenario.task.volume_min;
    if vmin.is_nan() || vmin > CAPACITY_FACTOR * capacity {
        return Err(ConstraintError::TaskInfeasible {
            family: Family::SweptVolume,
            volume_min: vmin,
            capacity,
        });
    }
    Ok(())
}

/// Checks the scenario numbers the constraints use for finiteness and order.
pub(crate) fn check_scenario(scenario: &ScenarioParams) -> Result<(), ConstraintError> {
    let t = &scenario.task;
    let c = &scenario.constraints;
    let tm = &scenario.timing;
    let pairs = [
        (
            t.volume_min,
            t.volume_max,
            "volume_min <= volume_max, finite",
        ),
        (t.depth_min, t.depth_max, "depth_min <= depth_max, finite"),
        (
            c.dig_zone_r[0],
            c.dig_zone_r[1],
            "dig_zone_r ordered, finite",
        ),
        (
            tm.interval_min,
            tm.interval_max,
            "interval_min <= interval_max, finite",
        ),
    ];
    for (lo, hi, what) in pairs {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(ConstraintError::InvalidScenario { what });
        }
    }
    for (a, what) in [
        (
            c.entry_heading_tolerance,
            "entry_heading_tolerance in [0, pi/2)",
        ),
        (
            c.lift_heading_tolerance,
            "lift_heading_tolerance in [0, pi/2)",
        ),
    ] {
        if !(0.0..core::f64::consts::FRAC_PI_2).contains(&a) {
            return Err(ConstraintError::InvalidScenario { what });
        }
    }
    Ok(())
}

/// Everything the rows depend on besides the trajectory.
///
/// `surface` is the ground for the geometric families and the soil wrench:
/// the true [`crate::terrain::Terrain`] or the solver's
/// [`crate::terrain::SmoothedTerrain`] (any [`Surface`]).
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a, S: Surface + ?Sized, const E: usize> {
    /// The machine.
    pub model: &'a Model,
    /// Task, windows, cones, lift keypoints, dig zone, interval bounds.
    pub scenario: &'a ScenarioParams,
    /// The ground.
    pub surface: &'a S,
    /// The scenario's soil.
    pub soil: &'a SoilModel,
    /// The bucket elements.
    pub elements: &'a BucketElements<E>,
    /// Cylinders and pump (constraint 12).
    pub linkage: &'a Linkage,
    /// Switches.
    pub settings: Settings,
}

/// Scratch for [`evaluate`] and [`state_torque`] (no heap; ~10 KB).
#[derive(Debug, Clone)]
pub struct Workspace {
    pub(crate) data: Data,
    pub(crate) geometry: [KeypointGeometry; MAX_KEYPOINTS],
    pub(crate) torque: StateTorque,
    pub(crate) row: ConstraintRow,
}

impl Workspace {
    /// Scratch for `model`.
    pub fn new(model: &Model) -> Self {
        Self {
            data: Data::new(model),
            geometry: [KeypointGeometry::default(); MAX_KEYPOINTS],
            torque: StateTorque::new(),
            row: ConstraintRow::new(
                Family::SweptVolume,
                Location::keypoint(0, 0.0, Part::None),
                0.0,
                0.0,
                0.0,
            ),
        }
    }

    /// The keypoint geometry of the last [`evaluate`] (keypoint `m`).
    pub fn geometry(&self, m: usize) -> Option<&KeypointGeometry> {
        self.geometry.get(m)
    }
}

/// Whether rows carry Jacobians.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Jacobians {
    /// Values and Jacobians.
    Yes,
    /// Values only (Jacobian entries left zero).
    No,
}

fn validate<S: Surface + ?Sized, const E: usize>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
) -> Result<(), ConstraintError> {
    // A NaN window is bad input, not an infeasible task: look at the
    // numbers before judging the task by them.
    check_scenario(problem.scenario)?;
    check_task(problem.model, problem.scenario)?;
    let n = trajectory.n_keypoints();
    if n < MIN_KEYPOINTS {
        return Err(ConstraintError::TooFewKeypoints {
            count: n,
            needed: MIN_KEYPOINTS,
        });
    }
    for &k in problem.scenario.constraints.lift_keypoints.iter() {
        if k >= n {
            return Err(ConstraintError::LiftKeypoint { index: k, count: n });
        }
    }
    Ok(())
}

/// Evaluates every row of every family on `trajectory` (its mode decides
/// paper or smooth), calling `visit` once per row. Order: task sanity
/// first, then the keypoint families (1-7, 10 in paper mode, 11, 13, 14),
/// then per state velocity, torque, pump flow (and joint limits in smooth
/// mode). Stops at the first error.
pub fn evaluate<S: Surface + ?Sized, const E: usize, F: FnMut(&ConstraintRow)>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    ws: &mut Workspace,
    jacobians: Jacobians,
    mut visit: F,
) -> Result<(), ConstraintError> {
    let layout = prepare(problem, trajectory, ws, jacobians)?;
    keypoint_rows(problem, trajectory, &layout, ws, jacobians, &mut visit);
    let all = 0..trajectory.n_states();
    state_rows(
        problem,
        trajectory,
        &layout,
        ws,
        jacobians,
        [all, 0..0],
        visit,
    )
}

/// The first part of [`evaluate`]: the sanity checks and the keypoint
/// geometry (kept in `ws`). After it, [`keypoint_rows`] and [`state_rows`]
/// may run in any split, each half on its own workspace (the keypoint rows
/// on this one).
pub(crate) fn prepare<S: Surface + ?Sized, const E: usize>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    ws: &mut Workspace,
    jacobians: Jacobians,
) -> Result<VariableLayout, ConstraintError> {
    validate(problem, trajectory)?;
    clear_row_jacobian(ws, jacobians);
    geometry::compute_all(problem, trajectory, ws)?;
    Ok(VariableLayout::new(trajectory.n_keypoints()))
}

/// Values only: the shared row's Jacobian is zeroed once per call and no
/// family writes it (a per-row fill cost a tenth of a values pass).
fn clear_row_jacobian(ws: &mut Workspace, jacobians: Jacobians) {
    if jacobians == Jacobians::No {
        ws.row.jacobian.fill(0.0);
    }
}

/// The keypoint families' rows, on the geometry [`prepare`] left in `ws`.
pub(crate) fn keypoint_rows<S: Surface + ?Sized, const E: usize, F: FnMut(&ConstraintRow)>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    layout: &VariableLayout,
    ws: &mut Workspace,
    jacobians: Jacobians,
    mut visit: F,
) {
    kinematic::rows(problem, trajectory, layout, ws, jacobians, &mut visit);
}

/// The per-state rows (velocity, torque, pump flow, smooth-mode joint
/// limits) of the states in `states` (two index ranges, in that order).
/// Needs no [`prepare`] on `ws`: it touches only its dynamics scratch.
pub(crate) fn state_rows<S: Surface + ?Sized, const E: usize, F: FnMut(&ConstraintRow)>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    layout: &VariableLayout,
    ws: &mut Workspace,
    jacobians: Jacobians,
    states: [core::ops::Range<usize>; 2],
    mut visit: F,
) -> Result<(), ConstraintError> {
    clear_row_jacobian(ws, jacobians);
    for range in states {
        dynamic::rows(
            problem, trajectory, range, layout, ws, jacobians, &mut visit,
        )?;
    }
    Ok(())
}

/// The worst row of a family.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorstRow {
    /// Value.
    pub value: f64,
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
    /// `min(value - lower, upper - value)` (NaN value: `-inf`).
    pub margin: f64,
    /// The nearer bound.
    pub limit: f64,
    /// Where.
    pub location: Location,
}

/// Row count and worst row of one family: the smallest margin relative to
/// the tolerance ([`Family::normalized_margin`]), so a joint with a small
/// limit does not hide another joint's violation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FamilySummary {
    /// Family.
    pub family: Family,
    /// Rows seen.
    pub rows: usize,
    /// The row with the smallest margin.
    pub worst: Option<WorstRow>,
}

impl FamilySummary {
    /// Largest violation (>= 0) in the family's units.
    pub fn max_violation(&self) -> f64 {
        self.worst.map_or(0.0, |w| (-w.margin).max(0.0))
    }
    /// Every row within tolerance.
    pub fn satisfied(&self) -> bool {
        self.worst
            .is_none_or(|w| w.margin >= -self.family.tolerance(w.limit))
    }
}

/// Per-family summaries of a stream of rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Indexed by [`Family::index`].
    pub families: [FamilySummary; N_FAMILIES],
}

impl Default for Summary {
    fn default() -> Self {
        Self::new()
    }
}

impl Summary {
    /// No rows yet.
    pub fn new() -> Self {
        Self {
            families: core::array::from_fn(|i| FamilySummary {
                family: Family::ALL[i],
                rows: 0,
                worst: None,
            }),
        }
    }

    /// Folds one row in (a NaN value counts as the worst).
    pub fn record(&mut self, row: &ConstraintRow) {
        let s = &mut self.families[row.family.index()];
        s.rows += 1;
        let margin = row.margin();
        let margin = if margin.is_nan() {
            f64::NEG_INFINITY
        } else {
            margin
        };
        let limit = row.limit();
        let score = row.family.normalized_margin(margin, limit);
        if s.worst
            .is_none_or(|w| score < row.family.normalized_margin(w.margin, w.limit))
        {
            s.worst = Some(WorstRow {
                value: row.value,
                lower: row.lower,
                upper: row.upper,
                margin,
                limit,
                location: row.location,
            });
        }
    }

    /// The summary of `family`.
    pub fn get(&self, family: Family) -> &FamilySummary {
        &self.families[family.index()]
    }

    /// Every family within tolerance.
    pub fn feasible(&self) -> bool {
        self.families.iter().all(|f| f.satisfied())
    }
}

/// [`evaluate`] without Jacobians, folded into a [`Summary`].
pub fn summarize<S: Surface + ?Sized, const E: usize>(
    problem: &Problem<'_, S, E>,
    trajectory: &Trajectory,
    ws: &mut Workspace,
) -> Result<Summary, ConstraintError> {
    let mut s = Summary::new();
    evaluate(problem, trajectory, ws, Jacobians::No, |r| s.record(r))?;
    Ok(s)
}

/// Location of a trajectory state.
pub(crate) fn state_location(index: usize, st: &TrajectoryState, joint: Option<usize>) -> Location {
    use crate::trajectory::StateKind;
    let keypoint = match st.kind {
        StateKind::Waypoint { j: 0 } => Some(st.segment),
        StateKind::Waypoint { .. } => None,
        StateKind::Final => Some(st.segment + 1),
        StateKind::JunctionIncoming { keypoint } => Some(keypoint),
    };
    Location {
        keypoint,
        state: Some(index),
        joint,
        time: st.time,
        part: Part::None,
    }
}
