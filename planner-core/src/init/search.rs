//! The kinematic search for a feasible initial trajectory.
//!
//! See the module documentation of [`crate::init`] for the method. Every
//! loop has a fixed bound ([`InitSettings`]), nothing allocates.

use core::f64::consts::{FRAC_PI_2, PI, TAU};

use super::ik::{check_limits, PlanarArm, PlanePose};
use super::lift::{least_oil_lifts, HeadingWindow, LiftLimits, LiftPose};
use super::reach::ReachabilityMap;
use crate::checker::{check, CheckSettings};
use crate::constraints::{check_task, summarize, Family, Problem, Workspace};
use crate::model::Data;
use crate::params::{SoilSmoothing, MAX_KEYPOINTS, NJ};
use crate::terrain::{DefaultTerrain, Surface};
use crate::trajectory::{waypoints_for_step, InterpolationMode, Trajectory, MAX_SEGMENTS};

/// Keypoints of an initial trajectory: a, b, c, rotation, d, two lift points.
pub const N_KEYPOINTS: usize = 7;

/// The search result: keypoints (rad) and intervals (s, each the scenario's
/// `initial_interval`).
#[derive(Debug, Clone, PartialEq)]
pub struct InitialTrajectory {
    /// `k0 = a` entry, `k1 = b`, `k2 = c`, `k3` rotation, `k4 = d` exit,
    /// `k5`, `k6` lift; `[q0, q1, q2, q3]` each.
    pub keypoints: heapless::Vec<[f64; NJ], MAX_KEYPOINTS>,
    /// `T_0 .. T_5`, s.
    pub intervals: heapless::Vec<f64, MAX_SEGMENTS>,
    /// The factor on the speed, pump-flow and torque fractions of the pass
    /// that found the start: 1 for the strict pass, else one of
    /// [`InitSettings::dynamic_relaxations`]. Above 1 the geometry is met,
    /// but joint speeds, pump flow or torques may exceed their limits by up
    /// to that factor, for the SQP to repair.
    pub relaxation: f64,
}

impl InitialTrajectory {
    /// Found by a relaxed pass ([`Self::relaxation`] above 1).
    pub fn relaxed(&self) -> bool {
        self.relaxation > 1.0
    }
}

/// Why no initial trajectory was returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitError {
    /// A scenario or settings number is NaN, infinite, empty or out of order.
    InvalidInput {
        /// The field.
        field: &'static str,
    },
    /// No candidate met `family` (the family that stopped the candidate
    /// that got furthest through the checks).
    Unreachable {
        /// The family that could not be met.
        family: Family,
    },
}

impl core::fmt::Display for InitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            InitError::InvalidInput { field } => write!(f, "initial trajectory: invalid {field}"),
            InitError::Unreachable { family } => {
                write!(f, "initial trajectory: no candidate meets {family}")
            }
        }
    }
}

impl core::error::Error for InitError {}

/// Settings of the search (margins inside the constraint windows, bounds on
/// the work).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitSettings {
    /// Swing angle of the dig, rad.
    pub swing: f64,
    /// Waypoints per segment `Q` for the dynamic checks (at most
    /// `MAX_WAYPOINTS_PER_SEGMENT`); 0: the checker's default
    /// `waypoints_for_step(initial_interval, 0.02)`. The result is
    /// feasible for this `Q` (the junction accelerations depend on it).
    pub waypoints_per_segment: usize,
    /// Where in the volume window to aim first, 0 (min) .. 1 (max).
    pub volume_target: f64,
    /// Depth margin inside `[depth_min, depth_max]`, m (at most a quarter of
    /// the window is used).
    pub depth_margin: f64,
    /// Margin inside the dig zone, m.
    pub zone_margin: f64,
    /// Margin inside the entry and lift cones, rad.
    pub heading_margin: f64,
    /// Least clearance of tip, heel and pin above the terrain at k5, k6, m.
    pub clearance_margin: f64,
    /// Joint speeds are kept below this fraction of their limits.
    pub velocity_fraction: f64,
    /// Pump flow is kept below this fraction of the pump's limit.
    pub pump_fraction: f64,
    /// Torques are kept below this fraction of their limits.
    pub torque_fraction: f64,
    /// Most geometric candidates (dig shapes) tried.
    pub max_candidates: usize,
    /// Most candidates whose torques are evaluated ([`summarize`]).
    pub max_dynamic_checks: usize,
    /// Run the independent checker ([`check`], paper mode, pump flow on) on
    /// a candidate before returning it.
    pub verify: bool,
    /// Most checker runs.
    pub max_verifications: usize,
    /// When the candidate that got furthest was stopped by the speed,
    /// pump-flow or torque fraction, search again with those fractions
    /// multiplied by these factors, in order, until one pass finds a start.
    /// Each is in `1 ..= 2`; a 1 ends the passes, and the factors before it
    /// may not fall. The start still passes every geometric check. Only without
    /// [`Self::verify`]: such a start breaks the limits, which the SQP's
    /// penalties repair. It matters on ground a cycle has already dug,
    /// where the next cut must reach further within the same intervals,
    /// and for dig zones far out, where the lift must climb further in its
    /// interval.
    pub dynamic_relaxations: [f64; RELAXED_PASSES],
    /// Most exits given a least-oil lift search (`init/lift.rs`; at most
    /// [`MAX_LEAST_OIL_SEARCHES`], 0: none). When the fixed lift options
    /// stopped every cut at the move from the exit on its speed or pump
    /// flow, the search runs once more, and there each distinct exit whose
    /// fixed options fail tries the poses of the lift cone that need the
    /// least oil from it (about 1 ms per exit). A start the fixed options
    /// give is never changed by it.
    pub max_least_oil_lifts: usize,
}

impl Default for InitSettings {
    fn default() -> Self {
        Self {
            swing: 0.0,
            waypoints_per_segment: 0,
            volume_target: 0.5,
            depth_margin: 0.03,
            zone_margin: 0.03,
            heading_margin: PI / 180.0,
            clearance_margin: 0.03,
            velocity_fraction: 0.97,
            pump_fraction: 0.985,
            torque_fraction: 0.95,
            max_candidates: 4096,
            max_dynamic_checks: 24,
            verify: true,
            max_verifications: 4,
            dynamic_relaxations: [1.0; RELAXED_PASSES],
            max_least_oil_lifts: 16,
        }
    }
}

impl InitSettings {
    /// The settings for a start that the SQP refines, with `Q` =
    /// `waypoints_per_segment`: the defaults without the checker run
    /// ([`Self::verify`]). The SQP needs no checker-feasible start (its
    /// penalties repair a violated one) and the plan it returns is checked
    /// on its own, so the run, about 9 ms of a cold plan, buys nothing
    /// there. On the reference scenarios the verified and the unverified
    /// search return the same start (tested). Where the limits stop every
    /// candidate, a second pass allows 1.6 x them and a last one 2 x
    /// ([`Self::dynamic_relaxations`]).
    pub fn for_planning(waypoints_per_segment: usize) -> Self {
        Self {
            waypoints_per_segment,
            verify: false,
            dynamic_relaxations: PLANNING_RELAXATIONS,
            ..Self::default()
        }
    }
}

/// Most relaxed passes of one search ([`InitSettings::dynamic_relaxations`]).
pub const RELAXED_PASSES: usize = 2;

/// [`InitSettings::dynamic_relaxations`] of [`InitSettings::for_planning`].
/// On the 150 random terrains of `planner-core/tests/init.rs` (68 strict
/// starts at the time) a single pass at 1.3, 1.45, 1.6, 1.8 and 2 found
/// 24, 38, 40, 45 and 46 relaxed starts, of which the SQP made 24, 38, 40,
/// 41 and 41 feasible in smooth mode (24, 33, 35, 36, 36 in paper mode).
/// So the first pass stays at 1.6, where nearly every start plans
/// feasible, and the pass at 2 runs only where 1.6 found nothing: with 80
/// strict starts it gives 6 more starts on dig zones beginning at 6.5-6.9
/// m, of which the SQP plans 3 feasible (the other 3 end
/// `Infeasible(LiftHeading)`). Beyond 2 it is not worth a pass:
/// with the limits 4 or 10 x as large the same terrains give 16 starts,
/// and the SQP plans only 2 of them feasible (the other 14 end
/// `Infeasible(LiftHeading)`: the lift cannot reach the cone in its
/// second). On the lowered terrains of `sqp_sweep`
/// (`SQP_SWEEP_REPLAN_COLD=1`) 1.1 found a start on one of the four the
/// strict search gave up on, 1.3 and 1.6 on all four, each planned
/// feasible.
const PLANNING_RELAXATIONS: [f64; RELAXED_PASSES] = [1.6, 2.0];

/// Dig shapes: fractions of the chord length `L` from a to b, c and the
/// rotation point, and their offsets below the chord (scaled by the volume).
const SHAPES: [([f64; 3], [f64; 3]); 3] = [
    ([0.30, 0.60, 0.82], [0.75, 1.00, 0.55]),
    ([0.30, 0.58, 0.80], [1.00, 0.85, 0.45]),
    ([0.25, 0.55, 0.80], [0.80, 1.00, 0.70]),
];
/// Chord lengths a -> d, m, in the order tried.
const LENGTHS: [f64; 9] = [2.2, 1.9, 2.6, 1.6, 3.0, 1.3, 3.4, 1.0, 3.8];

/// The (shape, chord length) pairs in the order tried: every [`SHAPES`] x
/// [`LENGTHS`] pair first, so that a start they give never changes; then,
/// where the dig zone inside its margins (`span`, m) lies between two fixed
/// lengths, each shape over the whole of it. The longest cut the zone
/// allows is the shallowest for the volume, and the longest fixed length
/// that fits can fall up to 0.4 m short of it. (A zone shorter than every
/// fixed length stays [`Family::DigZone`].)
fn cuts(span: f64) -> impl Iterator<Item = (([f64; 3], [f64; 3]), f64)> {
    let fixed = SHAPES
        .into_iter()
        .flat_map(|shape| LENGTHS.into_iter().map(move |len| (shape, len)));
    let longest_fit = LENGTHS
        .into_iter()
        .filter(|&l| l <= span)
        .fold(0.0, f64::max);
    let whole = longest_fit > 0.0
        && span > longest_fit + 0.02
        && span < LENGTHS.into_iter().fold(0.0, f64::max);
    let whole_zone = SHAPES
        .into_iter()
        .filter(move |_| whole)
        .map(move |shape| (shape, span));
    fixed.chain(whole_zone)
}
/// Position of the cut in the free part of the dig zone (0: nearest the
/// machine).
const POSITIONS: [f64; 5] = [0.5, 0.3, 0.7, 0.1, 0.9];
/// Volume aims as offsets from `volume_target` in the window.
const VOLUME_SHIFTS: [f64; 3] = [0.0, -0.2, 0.2];
/// Entry heading: clockwise offset from -n as a fraction of the cone.
const ENTRY_FRACTIONS: [f64; 3] = [0.67, 0.35, 0.85];
/// Exit heading below the chord direction d -> a reversed, deg.
const EXIT_ANGLES_DEG: [f64; 4] = [25.0, 15.0, 35.0, 48.0];
/// Heading at b, c, rotation as fractions of the turn from a to d.
const HEADING_FRACTIONS: [f64; 3] = [0.26, 0.48, 0.73];
/// Lift: tip r of k5 relative to d, m.
const LIFT_R: [f64; 8] = [0.1, -0.1, 0.3, -0.4, 0.6, -0.8, -1.2, -1.6];
/// Lift: extra height of k5 above the lowest clear one, m.
const LIFT_EXTRA: [f64; 2] = [0.0, 0.4];
/// Lift: rise of k6 above k5, m.
const LIFT_RISE: [f64; 3] = [0.45, 0.25, 0.7];
/// Lift: heading turn from k5 to k6, rad.
const LIFT_TURN: [f64; 2] = [0.06, 0.12];
/// Lift: heading candidates at k5 across the usable cone.
const LIFT_HEADINGS: usize = 6;
/// Lift: least-oil poses for k5 tried when the fixed options fail.
const LEAST_OIL_LIFTS: usize = 6;
/// Capacity for [`InitSettings::max_least_oil_lifts`].
pub const MAX_LEAST_OIL_SEARCHES: usize = 32;

/// Progress of the candidate that got furthest, for the error.
struct Blocker {
    stage: u8,
    family: Family,
}

impl Blocker {
    fn note(&mut self, stage: u8, family: Family) {
        if stage > self.stage {
            self.stage = stage;
            self.family = family;
        }
    }
}

/// Signed angle from `a` to `b`, counter-clockwise positive (as the checker).
fn turn(a: [f64; 2], b: [f64; 2]) -> f64 {
    libm::atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// Clockwise-positive area of a -> b -> c -> d (trapezoid rule, as the checker).
fn area(p: [[f64; 2]; 4]) -> f64 {
    let mut s = 0.0;
    for i in 0..4 {
        let (a, b) = (p[i], p[(i + 1) % 4]);
        s += 0.5 * (b[0] - a[0]) * (a[1] + b[1]);
    }
    s
}

struct Ctx<'a, const NR: usize, const NZ: usize, const NH: usize> {
    arm: PlanarArm,
    ter: DefaultTerrain,
    map: &'a ReachabilityMap<NR, NZ, NH>,
    model: &'a crate::model::Model,
    linkage: &'a crate::linkage::Linkage,
    swing: f64,
    t: f64,
    s: InitSettings,
}

impl<const NR: usize, const NZ: usize, const NH: usize> Ctx<'_, NR, NZ, NH> {
    fn ik(&self, tip: [f64; 2], h: f64) -> Option<([f64; NJ], PlanePose)> {
        if !self.map.reachable(tip[0], tip[1], h) {
            return None;
        }
        let [q1, q2, q3] = self.arm.solve(tip, h).ok()?;
        let q = [self.swing, q1, q2, q3];
        check_limits(self.model, &q).ok()?;
        Some((q, self.arm.pose(&q)))
    }

    /// Segment `a -> b` within the speed and pump fractions (pump sampled
    /// at five points).
    fn segment_ok(&self, a: &[f64; NJ], b: &[f64; NJ]) -> Result<(), Family> {
        let v: [f64; NJ] = core::array::from_fn(|j| (b[j] - a[j]) / self.t);
        for (j, l) in self.model.limits.iter().enumerate() {
            if libm::fabs(v[j]) > self.s.velocity_fraction * l.velocity_max {
                return Err(Family::Velocity);
            }
        }
        for k in 0..=4 {
            let u = k as f64 / 4.0;
            let q: [f64; NJ] = core::array::from_fn(|j| a[j] + u * (b[j] - a[j]));
            let f = self.linkage.pump_flow(&q, &v).total;
            if f.is_nan() || f > self.s.pump_fraction * self.linkage.pump_flow_max {
                return Err(Family::PumpFlow);
            }
        }
        Ok(())
    }

    /// Lowest tip height at `r` with heading `h` that keeps tip, heel and
    /// pin `clearance_margin` above the terrain.
    fn lift_height(&self, r: f64, h: f64) -> f64 {
        let (heel, pin) = self.arm.offsets(h);
        let m = self.s.clearance_margin;
        let mut z = self.ter.height(r) + m;
        for o in [heel, pin] {
            z = z.max(self.ter.height(r + o[0]) - o[1] + m);
        }
        z
    }

    /// `k6` after `k5 = q5` (tip `t5`, heading `h5` in the cone's
    /// unwrapping): a little more curl and rise, within the speed and pump
    /// fractions; else the family that stopped the last option (`None`
    /// when no option was reachable at all).
    fn second_lift(
        &self,
        q5: &[f64; NJ],
        t5: [f64; 2],
        h5: f64,
        cone_lo: f64,
    ) -> Result<[f64; NJ], Option<Family>> {
        let mut fam = None;
        for dh6 in LIFT_TURN {
            let h6 = (h5 - dh6).max(cone_lo);
            if h6 >= h5 {
                continue;
            }
            for rise in LIFT_RISE {
                let r6 = t5[0] + 0.05;
                let t6 = [r6, self.lift_height(r6, h6).max(t5[1] + rise)];
                let Some((q6, _)) = self.ik(t6, h6) else {
                    continue;
                };
                match self.segment_ok(q5, &q6) {
                    Ok(()) => return Ok(q6),
                    Err(f) => fam = Some(f),
                }
            }
        }
        Err(fam)
    }

    /// The least-oil `k5` poses from the exit `qd` in the lift cone
    /// `[cone_lo, cone_hi]` (see [`super::lift`]), least oil first.
    fn least_oil_lifts(
        &self,
        qd: &[f64; NJ],
        cone_lo: f64,
        cone_hi: f64,
    ) -> heapless::Vec<LiftPose, LEAST_OIL_LIFTS> {
        let from = qd[1] + qd[2] + qd[3] + self.arm.beta;
        let Some(window) = HeadingWindow::clockwise_from(from, cone_lo, cone_hi, 0.02) else {
            return heapless::Vec::new();
        };
        let reach = core::array::from_fn(|j| {
            self.s.velocity_fraction * self.model.limits[j].velocity_max * self.t
        });
        let limits = LiftLimits {
            reach,
            clearance: self.s.clearance_margin,
        };
        least_oil_lifts(
            &self.arm,
            &self.ter,
            self.model,
            self.linkage,
            qd,
            window,
            &limits,
        )
    }
}

fn validate(
    sc: &crate::params::ScenarioParams,
    s: &InitSettings,
    width: f64,
) -> Result<(), InitError> {
    let bad = |field| Err(InitError::InvalidInput { field });
    let t = &sc.task;
    if !(t.volume_min.is_finite() && t.volume_min >= 0.0) {
        return bad("task.volume_min");
    }
    if !(t.volume_max.is_finite() && t.volume_max > 0.0 && t.volume_max >= t.volume_min) {
        return bad("task.volume_max");
    }
    if !(t.depth_min.is_finite() && t.depth_min >= 0.0) {
        return bad("task.depth_min");
    }
    if !(t.depth_max.is_finite() && t.depth_max > 0.0 && t.depth_max >= t.depth_min) {
        return bad("task.depth_max");
    }
    let c = &sc.constraints;
    let z = c.dig_zone_r;
    if !(z[0].is_finite() && z[1].is_finite() && z[0] < z[1] && z[0] >= 0.0) {
        return bad("constraints.dig_zone_r");
    }
    if !(0.0..FRAC_PI_2).contains(&c.entry_heading_tolerance) {
        return bad("constraints.entry_heading_tolerance");
    }
    if !(0.0..FRAC_PI_2).contains(&c.lift_heading_tolerance) {
        return bad("constraints.lift_heading_tolerance");
    }
    if c.lift_keypoints.iter().any(|&k| k != 5 && k != 6) {
        return bad("constraints.lift_keypoints");
    }
    let tm = &sc.timing;
    if !(tm.initial_interval.is_finite() && tm.initial_interval > 0.0) {
        return bad("timing.initial_interval");
    }
    if !(tm.interval_min.is_finite()
        && tm.interval_max.is_finite()
        && tm.interval_min <= tm.interval_max)
    {
        return bad("timing.interval_min/max");
    }
    if !(width.is_finite() && width > 0.0) {
        return bad("bucket.width");
    }
    let fractions = [
        s.volume_target,
        s.velocity_fraction,
        s.pump_fraction,
        s.torque_fraction,
    ];
    if !s.swing.is_finite() || fractions.iter().any(|f| !(0.0..=1.0).contains(f)) {
        return bad("settings");
    }
    if s.waypoints_per_segment > crate::trajectory::MAX_WAYPOINTS_PER_SEGMENT {
        return bad("settings.waypoints_per_segment");
    }
    let margins = [
        s.depth_margin,
        s.zone_margin,
        s.heading_margin,
        s.clearance_margin,
    ];
    if margins.iter().any(|m| !(m.is_finite() && *m >= 0.0)) {
        return bad("settings");
    }
    // A 1 ends the passes; the factors before it may not fall.
    let r = &s.dynamic_relaxations;
    let used = r.iter().position(|f| *f == 1.0).unwrap_or(r.len());
    if !r.iter().all(|f| (1.0..=2.0).contains(f)) || r[..used].windows(2).any(|w| w[1] < w[0]) {
        return bad("settings.dynamic_relaxations");
    }
    Ok(())
}

/// Searches for an initial trajectory of [`N_KEYPOINTS`] keypoints that
/// meets every constraint family of `problem` with the scenario's initial
/// intervals (see the module documentation of [`crate::init`]).
///
/// The scenario's own terrain (`problem.scenario.terrain`, the true
/// piecewise-linear profile) is used for the geometry; `problem.surface`,
/// `problem.soil` and `problem.elements` for the torques. Errors:
/// [`InitError::InvalidInput`] for NaN, empty or unordered inputs,
/// [`InitError::Unreachable`] naming the family no candidate could meet
/// (a `volume_min` above 1.25 x the bucket capacity: swept volume). When
/// the limits stopped every candidate and [`InitSettings::dynamic_relaxations`]
/// allow it, the start of the first relaxed pass that finds one (its
/// factor in [`InitialTrajectory::relaxation`]) or the strict pass's error.
pub fn search<
    S: Surface + ?Sized,
    const E: usize,
    const NR: usize,
    const NZ: usize,
    const NH: usize,
>(
    problem: &Problem<'_, S, E>,
    map: &ReachabilityMap<NR, NZ, NH>,
    settings: &InitSettings,
) -> Result<InitialTrajectory, InitError> {
    let fixed_lifts = InitSettings {
        max_least_oil_lifts: 0,
        ..*settings
    };
    let mut strict = search_pass(problem, map, &fixed_lifts, 1.0);
    // The least-oil lifts only where the fixed ones stopped every cut at
    // the lift's speed or pump flow, so that every start the fixed
    // options give stays as it is.
    if let Err(InitError::Unreachable { family }) = strict {
        if settings.max_least_oil_lifts > 0 && matches!(family, Family::Velocity | Family::PumpFlow)
        {
            strict = search_pass(problem, map, settings, 1.0)
                .map_err(|_| InitError::Unreachable { family });
        }
    }
    let Err(InitError::Unreachable { family }) = strict else {
        return strict;
    };
    if settings.verify || !matches!(family, Family::Velocity | Family::PumpFlow | Family::Torque) {
        return strict;
    }
    for relax in settings.dynamic_relaxations {
        if relax <= 1.0 {
            break;
        }
        if let Ok(start) = search_pass(problem, map, &fixed_lifts, relax) {
            return Ok(start);
        }
    }
    // The strict pass's family: the relaxed passes' would name a limit
    // that the start was allowed to break.
    strict
}

/// One pass of [`search`] with the speed, pump-flow and torque fractions
/// multiplied by `relax` (1: as set).
fn search_pass<
    S: Surface + ?Sized,
    const E: usize,
    const NR: usize,
    const NZ: usize,
    const NH: usize,
>(
    problem: &Problem<'_, S, E>,
    map: &ReachabilityMap<NR, NZ, NH>,
    settings: &InitSettings,
    relax: f64,
) -> Result<InitialTrajectory, InitError> {
    let sc = problem.scenario;
    let model = problem.model;
    let width = model.bucket.width;
    let ter = DefaultTerrain::new(&sc.terrain)
        .map_err(|_| InitError::InvalidInput { field: "terrain" })?;
    validate(sc, settings, width)?;
    let settings = &InitSettings {
        velocity_fraction: relax * settings.velocity_fraction,
        pump_fraction: relax * settings.pump_fraction,
        torque_fraction: relax * settings.torque_fraction,
        ..*settings
    };
    check_task(model, sc).map_err(|_| InitError::Unreachable {
        family: Family::SweptVolume,
    })?;
    let tm = &sc.timing;
    let t = tm.initial_interval;
    if t < tm.interval_min || t > tm.interval_max {
        return Err(InitError::Unreachable {
            family: Family::IntervalBounds,
        });
    }
    let q_wp = if settings.waypoints_per_segment == 0 {
        waypoints_for_step(t, 0.02).map_err(|_| InitError::InvalidInput {
            field: "timing.initial_interval",
        })?
    } else {
        settings.waypoints_per_segment
    };
    let ctx = Ctx {
        arm: PlanarArm::new(model),
        ter,
        map,
        model,
        linkage: problem.linkage,
        swing: settings.swing,
        t,
        s: *settings,
    };
    if !(settings.swing >= model.limits[0].q_min && settings.swing <= model.limits[0].q_max) {
        return Err(InitError::Unreachable {
            family: Family::JointLimits,
        });
    }
    let task = &sc.task;
    let cons = &sc.constraints;
    let zone = cons.dig_zone_r;
    let alpha_e = cons.entry_heading_tolerance;
    let alpha_l = cons.lift_heading_tolerance;
    let hm = settings.heading_margin;

    // Quick reach test of the entry on the surface in the dig zone.
    {
        let mut in_zone = false;
        let mut in_cone = false;
        for k in 0..=32 {
            let r = zone[0] + (zone[1] - zone[0]) * k as f64 / 32.0;
            let z = ctx.ter.height(r);
            if let Some(range) = map.heading_range(r, z) {
                in_zone = true;
                let n = ctx.ter.normal(r);
                let axis = libm::atan2(-n[1], -n[0]);
                for i in 0..=8 {
                    let h = axis - alpha_e + 2.0 * alpha_e * i as f64 / 8.0;
                    if range.contains(h) && map.reachable(r, z, h) {
                        in_cone = true;
                    }
                }
            }
        }
        if !in_zone {
            let b = map.bounds();
            let surface_reachable = (0..=64).any(|k| {
                let r = b[0] + (b[1] - b[0]) * k as f64 / 64.0;
                map.reachable_any(r, ctx.ter.height(r))
            });
            return Err(InitError::Unreachable {
                family: if surface_reachable {
                    Family::DigZone
                } else {
                    Family::OnSurface
                },
            });
        }
        if !in_cone {
            return Err(InitError::Unreachable {
                family: Family::EntryHeading,
            });
        }
    }

    let mut blocker = Blocker {
        stage: 0,
        family: Family::DigZone,
    };
    let d_margin = settings
        .depth_margin
        .min(0.25 * (task.depth_max - task.depth_min));
    let (z_lo, z_hi) = (task.depth_min + d_margin, task.depth_max - d_margin);
    let zm = settings.zone_margin;
    let mut tried = 0usize;
    let mut dynamic_checks = 0usize;
    let mut verifications = 0usize;
    let mut tried_exits: heapless::Vec<[f64; NJ], MAX_LEAST_OIL_SEARCHES> = heapless::Vec::new();
    let mut ws = Workspace::new(model);
    let mut data = Data::new(model);
    let intervals: heapless::Vec<f64, MAX_SEGMENTS> = (0..N_KEYPOINTS - 1).map(|_| t).collect();

    let span = (zone[1] - zm) - (zone[0] + zm);
    for ((fr, off), len) in cuts(span) {
        let free = span - len;
        if free < 0.0 {
            blocker.note(1, Family::DigZone);
            continue;
        }
        // A cut over the whole zone has one position.
        for u in POSITIONS
            .into_iter()
            .take(if free > 0.0 { POSITIONS.len() } else { 1 })
        {
            let ra = zone[0] + zm + len + u * free;
            let rd = ra - len;
            let a = [ra, ctx.ter.height(ra)];
            let d = [rd, ctx.ter.height(rd)];
            let chord = |r: f64| a[1] + (d[1] - a[1]) * (ra - r) / len;
            let rs = [ra - fr[0] * len, ra - fr[1] * len, ra - fr[2] * len];
            let unit = [
                a,
                [rs[0], chord(rs[0]) - off[0]],
                [rs[1], chord(rs[1]) - off[1]],
                d,
            ];
            let zero = [a, [rs[0], chord(rs[0])], [rs[1], chord(rs[1])], d];
            let a1 = width * (area(unit) - area(zero));
            for shift in VOLUME_SHIFTS {
                let f = (settings.volume_target + shift).clamp(0.05, 0.95);
                let v_aim = task.volume_min + f * (task.volume_max - task.volume_min);
                let lambda = v_aim / a1;
                if !(lambda.is_finite() && lambda > 0.0) {
                    blocker.note(2, Family::SweptVolume);
                    continue;
                }
                let p: [[f64; 2]; 5] = [
                    a,
                    [rs[0], chord(rs[0]) - lambda * off[0]],
                    [rs[1], chord(rs[1]) - lambda * off[1]],
                    [rs[2], chord(rs[2]) - lambda * off[2]],
                    d,
                ];
                let v = width * area([p[0], p[1], p[2], p[4]]);
                if !(v >= task.volume_min && v <= task.volume_max) {
                    blocker.note(2, Family::SweptVolume);
                    continue;
                }
                let depth_ok = |q: [f64; 2]| {
                    let dd = ctx.ter.depth(q[0], q[1]);
                    dd >= z_lo && dd <= z_hi
                };
                if !(depth_ok(p[1]) && depth_ok(p[2])) {
                    blocker.note(3, Family::Depth);
                    continue;
                }
                let na = ctx.ter.normal(ra);
                let pen = sub(p[1], p[0]);
                let into = pen[0] * na[0] + pen[1] * na[1];
                if into.is_nan() || into >= -1e-3 {
                    blocker.note(4, Family::PenetrationDirection);
                    continue;
                }
                let monotonic =
                    (0..3).all(|i| turn(sub(p[i + 1], p[i]), sub(p[i + 2], p[i + 1])) < -1e-3);
                if !monotonic {
                    blocker.note(4, Family::TranslationMonotonic);
                    continue;
                }
                for ef in ENTRY_FRACTIONS {
                    let axis = libm::atan2(-na[1], -na[0]);
                    let kappa = (ef * alpha_e).min((alpha_e - hm).max(0.0));
                    let ha = axis - kappa;
                    for exit_deg in EXIT_ANGLES_DEG {
                        tried += 1;
                        if tried > settings.max_candidates {
                            return Err(InitError::Unreachable {
                                family: blocker.family,
                            });
                        }
                        let back = libm::atan2(a[1] - d[1], a[0] - d[0]);
                        // Direction d -> a reversed: a -> d, about -180 deg.
                        let hd = back - PI - exit_deg * PI / 180.0;
                        let hd = hd - TAU * libm::ceil((hd - ha) / TAU);
                        if !(hd < ha - 0.3 && hd > ha - PI) {
                            blocker.note(5, Family::HeadingMonotonic);
                            continue;
                        }
                        let hs = [
                            ha,
                            ha + HEADING_FRACTIONS[0] * (hd - ha),
                            ha + HEADING_FRACTIONS[1] * (hd - ha),
                            ha + HEADING_FRACTIONS[2] * (hd - ha),
                            hd,
                        ];
                        let mut kp = [[0.0; NJ]; N_KEYPOINTS];
                        let mut poses = [None; 5];
                        let mut ok = true;
                        for i in 0..5 {
                            match ctx.ik(p[i], hs[i]) {
                                Some((q, pose)) => {
                                    kp[i] = q;
                                    poses[i] = Some(pose);
                                }
                                None => {
                                    ok = false;
                                    break;
                                }
                            }
                        }
                        if !ok {
                            blocker.note(6, Family::JointLimits);
                            continue;
                        }
                        let heel_ok = [1usize, 2].iter().all(|&i| {
                            poses[i].is_some_and(|ps| ctx.ter.depth(ps.heel[0], ps.heel[1]) <= z_hi)
                        });
                        if !heel_ok {
                            blocker.note(7, Family::Depth);
                            continue;
                        }
                        if let Err(fam) =
                            (0..4).try_for_each(|i| ctx.segment_ok(&kp[i], &kp[i + 1]))
                        {
                            blocker.note(8, fam);
                            continue;
                        }
                        // Lift: the fixed options just above the exit
                        // first, then the least-oil poses of the lift cone.
                        let mut lift = Blocker {
                            stage: 0,
                            family: Family::LiftHeading,
                        };
                        let mut found = false;
                        let cone_hi = -1.5 * PI + alpha_l - hm;
                        let cone_lo = -1.5 * PI - alpha_l + hm;
                        'lift: for k in 0..LIFT_HEADINGS {
                            let span = (cone_hi - cone_lo).max(0.0);
                            let h5 = cone_hi - span * k as f64 / (LIFT_HEADINGS - 1) as f64;
                            if !(h5 < hd - 0.02 && h5 > hd - PI + 0.02) {
                                continue;
                            }
                            for (dr5, extra) in LIFT_EXTRA
                                .iter()
                                .flat_map(|e| LIFT_R.iter().map(move |r| (*r, *e)))
                            {
                                let r5 = rd + dr5;
                                let t5 = [r5, ctx.lift_height(r5, h5) + extra];
                                let Some((q5, _)) = ctx.ik(t5, h5) else {
                                    continue;
                                };
                                if let Err(f) = ctx.segment_ok(&kp[4], &q5) {
                                    lift.note(1, f);
                                    continue;
                                }
                                match ctx.second_lift(&q5, t5, h5, cone_lo) {
                                    Ok(q6) => {
                                        kp[5] = q5;
                                        kp[6] = q6;
                                        found = true;
                                        break 'lift;
                                    }
                                    Err(Some(f)) => lift.note(2, f),
                                    Err(None) => {}
                                }
                            }
                        }
                        // The exit alone decides the least-oil poses, and
                        // many cuts share one: search each exit once.
                        if !found
                            && lift.stage < 2
                            && !tried_exits.contains(&kp[4])
                            && tried_exits.len() < settings.max_least_oil_lifts
                            && tried_exits.push(kp[4]).is_ok()
                        {
                            // Room in the cone for k6's further curl.
                            let lifts =
                                ctx.least_oil_lifts(&kp[4], cone_lo + 2.0 * LIFT_TURN[0], cone_hi);
                            for cand in &lifts {
                                if let Err(f) = ctx.segment_ok(&kp[4], &cand.q) {
                                    lift.note(1, f);
                                    continue;
                                }
                                let pose = ctx.arm.pose(&cand.q);
                                // The cone's unwrapping (about -1.5 pi) for `second_lift`.
                                let h5 = pose.heading
                                    - TAU * libm::round((pose.heading + 1.5 * PI) / TAU);
                                let q6 =
                                    ctx.second_lift(&cand.q, pose.tip, h5, cone_lo)
                                        .or_else(|f| {
                                            // The least-oil k6 from this k5: a little more curl.
                                            ctx.least_oil_lifts(&cand.q, cone_lo, cone_hi)
                                                .iter()
                                                .find(|c6| ctx.segment_ok(&cand.q, &c6.q).is_ok())
                                                .map(|c6| c6.q)
                                                .ok_or(f.unwrap_or(Family::LiftHeading))
                                        });
                                match q6 {
                                    Ok(q6) => {
                                        kp[5] = cand.q;
                                        kp[6] = q6;
                                        found = true;
                                        break;
                                    }
                                    Err(f) => lift.note(2, f),
                                }
                            }
                        }
                        if !found {
                            blocker.note(9 + lift.stage, lift.family);
                            continue;
                        }
                        // Dynamics on the plan's own states.
                        if dynamic_checks >= settings.max_dynamic_checks {
                            return Err(InitError::Unreachable {
                                family: blocker.family,
                            });
                        }
                        dynamic_checks += 1;
                        let Ok(traj) =
                            Trajectory::new(InterpolationMode::Paper, q_wp, &kp, &intervals)
                        else {
                            blocker.note(12, Family::JointLimits);
                            continue;
                        };
                        let summary = match summarize(problem, &traj, &mut ws) {
                            Ok(s) => s,
                            Err(_) => {
                                blocker.note(12, Family::Torque);
                                continue;
                            }
                        };
                        let dyn_ok = [
                            (Family::Torque, settings.torque_fraction),
                            (Family::Velocity, settings.velocity_fraction),
                            (Family::PumpFlow, settings.pump_fraction),
                        ]
                        .iter()
                        .find(|(fam, frac)| {
                            summary.get(*fam).worst.is_some_and(|w| {
                                w.margin.is_nan() || w.margin < (1.0 - frac) * libm::fabs(w.limit)
                            })
                        })
                        .map(|(fam, _)| *fam);
                        if let Some(fam) = dyn_ok {
                            blocker.note(12, fam);
                            continue;
                        }
                        if settings.verify {
                            if verifications >= settings.max_verifications {
                                return Err(InitError::Unreachable {
                                    family: blocker.family,
                                });
                            }
                            verifications += 1;
                            let (eps_v, eps_h) = problem.soil.smoothing();
                            let mut cs = CheckSettings::new(InterpolationMode::Paper, q_wp);
                            cs.smoothing = SoilSmoothing {
                                eps_v,
                                eps_h,
                                elements_per_plate: (problem.elements.len() / 2).max(1),
                            };
                            cs.pump_flow = true;
                            match check(model, &mut data, sc, &kp, &intervals, &cs) {
                                Ok(report) if report.feasible() => {}
                                Ok(report) => {
                                    let fam = report
                                        .violated()
                                        .next()
                                        .map_or(Family::Torque, |(_, f)| f.family);
                                    blocker.note(13, fam);
                                    continue;
                                }
                                Err(_) => {
                                    blocker.note(13, Family::Torque);
                                    continue;
                                }
                            }
                        }
                        let keypoints = kp.iter().copied().collect();
                        return Ok(InitialTrajectory {
                            keypoints,
                            intervals,
                            relaxation: relax,
                        });
                    }
                }
            }
        }
    }
    Err(InitError::Unreachable {
        family: blocker.family,
    })
}
