//! The independent feasibility checker (problem.md, last paragraphs).
//!
//! It re-evaluates a plan's keypoints and intervals on a fine time grid
//! (default 1 ms) and at the plan's own waypoints, on the TRUE
//! piecewise-linear terrain, and reports per family the worst value, its
//! bounds and where it occurs. It shares only the model with the solver's
//! linearisation: forward kinematics, the soil load and RNEA of
//! [`crate::soil_dynamics::rnea_with_soil`] and the linkage's
//! pump flow. None of the row code of [`crate::constraints`] is used (only its
//! [`Family`] names and summary types), and the geometric families are
//! written differently on purpose, in angles rather than hyperplanes:
//!
//! | family | checked value (unit) | bound |
//! |---|---|---|
//! | swept volume | `W` x trapezoid-rule area of a, b, c, d (m^3) | `[V_min, V_max]` |
//! | depth | `s(r) - z` of tip (b, c) and heel (b, c) (m) | `[Z1, Z2]`, heel `<= Z2` |
//! | on surface | `z - s(r)` at a, d (m) | `+-0.01` |
//! | entry heading | angle between `d_h` and `-n(r_a)` (rad) | `<= alpha_entry` |
//! | lift heading | angle between `d_h` and `+z` (rad) | `<= alpha_lift` |
//! | penetration | `(p1 - p0) . n(r_a)` (m) | `<= 0` |
//! | heading / translation monotonic | signed turn angle from one direction to the next, counter-clockwise positive (rad); a tip translation shorter than [`STILL_TIP`] (1 mm) has no direction and the turn is measured across it | `<= 0` |
//! | velocity, torque, pump flow | per grid point, per junction state, per waypoint | limits |
//! | joint limits | keypoints and every grid point / waypoint (rad) | range |
//! | interval bounds, dig zone, lift clearance | as problem.md | |
//!
//! Paper mode grid: `q` linear, `qd = v_i`, `qdd = 0` inside segments; each
//! keypoint `k_i` is checked with its Q-grid acceleration
//! `a_i = (v_i - v_{i-1}) / ((h_{i-1} + h_i) / 2)` (`v_0 / h_0` at the start,
//! `-v_{M-1} / h_{M-1}` at the end) and both adjacent velocities,
//! `(k_i, v_{i-1}, a_i)` and `(k_i, v_i, a_i)`; never `dv / 1 ms`. Smooth
//! mode: the spline itself ([`Trajectory::sample`]). Torque is not evaluated
//! at a state outside the joint range by more than constraint 10's tolerance
//! ([`Family::tolerance`]); such a state is already a joint-limit violation
//! and is counted in [`CheckReport::out_of_range_states`]. A state outside
//! the range by less than that meets constraint 10, so its torque is
//! evaluated, at the state itself.
//!
//! Also reported, not constrained: the smallest clearance of the boom and
//! the stick (11 points along each pin-to-pin line) above the terrain
//! outside the dig zone, and the torque cost `J = sum weight ||tau||^2` on
//! the plan's own waypoints (N^2 m^2 s).

use core::fmt;

use nalgebra::Vector3;

use crate::constraints::{
    check_scenario, check_task, ConstraintError, Family, FamilySummary, Location, Part, WorstRow,
    CAPACITY_FACTOR, DIG_KEYPOINTS, N_FAMILIES, SURFACE_BAND,
};
use crate::dynamics::rnea_pass;
use crate::kinematics::{bucket_point, forward_kinematics_unchecked, heading};
use crate::linkage::Linkage;
use crate::model::{Data, Model};
use crate::params::{ScenarioParams, SoilSmoothing, NJ};
use crate::soil::{bucket_soil, DefaultBucketElements, SoilError, SoilModel};
use crate::soil_dynamics::{soil_load, SoilContext};
use crate::terrain::{DefaultTerrain, TerrainError};
use crate::trajectory::{InterpolationMode, Trajectory, TrajectoryError};

/// Checker settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckSettings {
    /// Interpolation mode of the plan.
    pub mode: InterpolationMode,
    /// Waypoints per segment `Q` of the plan (its own waypoints and the
    /// junction accelerations).
    pub waypoints_per_segment: usize,
    /// Fine grid step, s (problem.md: 1 ms).
    pub grid_step: f64,
    /// Whether constraint 12 counts for feasibility (it is always reported).
    pub pump_flow: bool,
    /// Soil smoothing for the torques.
    pub smoothing: SoilSmoothing,
}

impl CheckSettings {
    /// 1 ms grid, pump flow on, reference smoothing.
    pub fn new(mode: InterpolationMode, waypoints_per_segment: usize) -> Self {
        Self {
            mode,
            waypoints_per_segment,
            grid_step: 1e-3,
            pump_flow: true,
            smoothing: SoilSmoothing::default(),
        }
    }
}

/// Why a plan could not be checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CheckError {
    /// Task sanity: `volume_min` above 1.25 x the bucket capacity (family
    /// swept volume).
    TaskInfeasible {
        /// Always [`Family::SweptVolume`].
        family: Family,
        /// The task's `volume_min`, m^3.
        volume_min: f64,
        /// The bucket's capacity, m^3.
        capacity: f64,
    },
    /// A scenario number the verdicts depend on is not finite or out of
    /// order (volume or depth window, dig zone, interval bounds, heading
    /// cones); `what` names it and its allowed range.
    Scenario {
        /// The field and its range.
        what: &'static str,
    },
    /// The keypoints, intervals or `Q` were refused.
    Trajectory(TrajectoryError),
    /// The scenario's terrain was refused (empty, r not increasing, NaN).
    Terrain(TerrainError),
    /// The soil model or bucket elements could not be built.
    Soil(SoilError),
    /// Fewer than 5 keypoints, or a lift keypoint beyond them.
    Keypoints {
        /// Keypoints given.
        count: usize,
        /// The lift keypoint index that is out of range, if that is the problem.
        lift: Option<usize>,
    },
    /// The grid step is not positive and finite, or too small for the plan
    /// (more than `MAX_GRID_POINTS` points).
    GridStep {
        /// The step, s.
        value: f64,
    },
}

/// Most grid points per check (e.g. 100 s at 1 ms).
pub const MAX_GRID_POINTS: usize = 100_000;

impl fmt::Display for CheckError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CheckError::TaskInfeasible {
                family,
                volume_min,
                capacity,
            } => write!(
                f,
                "task infeasible ({family}): volume_min {volume_min} m^3 exceeds {CAPACITY_FACTOR} x the bucket capacity {capacity} m^3"
            ),
            CheckError::Scenario { what } => write!(f, "scenario: {what}"),
            CheckError::Trajectory(e) => write!(f, "plan: {e}"),
            CheckError::Terrain(e) => write!(f, "terrain: {e}"),
            CheckError::Soil(e) => write!(f, "{e}"),
            CheckError::Keypoints { count, lift: None } => {
                write!(f, "a dig plan needs at least 5 keypoints, got {count}")
            }
            CheckError::Keypoints {
                count,
                lift: Some(l),
            } => write!(f, "lift keypoint {l} is beyond the {count} keypoints"),
            CheckError::GridStep { value } => write!(
                f,
                "grid step {value} s must be positive, finite and give at most {MAX_GRID_POINTS} points"
            ),
        }
    }
}

impl core::error::Error for CheckError {}

/// Smallest clearance of one link above the terrain outside the dig zone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// `z - s(r)` of the lowest point, m (negative: below the ground).
    pub clearance: f64,
    /// Time, s.
    pub time: f64,
    /// `r` of that point, m.
    pub r: f64,
}

/// The checker's verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    /// Mode checked.
    pub mode: InterpolationMode,
    /// Per family (index [`Family::index`]): values checked and the worst.
    pub families: [FamilySummary; N_FAMILIES],
    /// Whether each family counts for feasibility (pump flow can be off).
    pub enforced: [bool; N_FAMILIES],
    /// Torque cost on the plan's own waypoints, N^2 m^2 s (`None` if a
    /// waypoint is outside the joint range beyond its tolerance).
    pub torque_cost: Option<f64>,
    /// Boom clearance outside the dig zone (`None`: never outside it).
    pub boom_clearance: Option<Clearance>,
    /// Stick clearance outside the dig zone.
    pub stick_clearance: Option<Clearance>,
    /// Fine-grid points evaluated.
    pub grid_points: usize,
    /// States whose dynamics were not evaluated (outside the joint range
    /// by more than constraint 10's tolerance).
    pub out_of_range_states: usize,
    /// Total duration, s.
    pub duration: f64,
}

impl CheckReport {
    /// The summary of `family`.
    pub fn get(&self, family: Family) -> &FamilySummary {
        &self.families[family.index()]
    }

    /// Every enforced family within problem.md's tolerance.
    pub fn feasible(&self) -> bool {
        self.families
            .iter()
            .zip(self.enforced.iter())
            .all(|(f, &on)| !on || f.satisfied())
    }

    /// The families out of tolerance, in problem.md order (scenario-README
    /// names; on-surface split into entry / exit by keypoint, see
    /// [`Location::name`]). Only the worst row of each family is known, so
    /// `on_surface` reports one of the two.
    pub fn violated(&self) -> impl Iterator<Item = (&'static str, &FamilySummary)> + '_ {
        self.families
            .iter()
            .zip(self.enforced.iter())
            .filter(|(f, &on)| on && !f.satisfied())
            .map(|(f, _)| {
                let name = f
                    .worst
                    .map_or(f.family.name(), |w| w.location.name(f.family));
                (name, f)
            })
    }
}

struct Acc {
    families: [FamilySummary; N_FAMILIES],
}

impl Acc {
    fn new() -> Self {
        Self {
            families: core::array::from_fn(|i| FamilySummary {
                family: Family::ALL[i],
                rows: 0,
                worst: None,
            }),
        }
    }

    fn put(&mut self, family: Family, value: f64, lower: f64, upper: f64, location: Location) {
        let s = &mut self.families[family.index()];
        s.rows += 1;
        let margin = (value - lower).min(upper - value);
        let margin = if margin.is_nan() {
            f64::NEG_INFINITY
        } else {
            margin
        };
        let limit = if value - lower <= upper - value {
            lower
        } else {
            upper
        };
        let score = family.normalized_margin(margin, limit);
        if s.worst
            .is_none_or(|w| score < family.normalized_margin(w.margin, w.limit))
        {
            s.worst = Some(WorstRow {
                value,
                lower,
                upper,
                margin,
                limit,
                location,
            });
        }
    }
}

const INF: f64 = f64::INFINITY;

/// Plane `(r, z)` of a base-frame point: horizontal distance and height.
fn rz(p: &Vector3<f64>) -> [f64; 2] {
    [libm::hypot(p.x, p.y), p.z]
}

/// Tip translations between keypoints shorter than this have no direction
/// for the monotonic-translation check, m.
pub const STILL_TIP: f64 = 1e-3;

/// Signed angle from `a` to `b`, counter-clockwise (+r towards +z) positive.
/// An exact reversal is `+pi` whatever the sign of its zero cross product:
/// it has no sense of turning, and `atan2(-0, -1) = -pi` would pass it as a
/// clockwise turn while `(0, 1) -> (0, -1)` and `(0, -1) -> (0, 1)` are the
/// same reversal.
fn turn(a: [f64; 2], b: [f64; 2]) -> f64 {
    let cross = a[0] * b[1] - a[1] * b[0];
    // `-0.0 == 0.0`: both zeros become +0.
    let cross = if cross == 0.0 { 0.0 } else { cross };
    libm::atan2(cross, a[0] * b[0] + a[1] * b[1])
}

/// Unsigned angle between `a` and `b`.
fn angle(a: [f64; 2], b: [f64; 2]) -> f64 {
    libm::fabs(turn(a, b))
}

fn kp_loc(k: usize, t: f64, part: Part) -> Location {
    Location::keypoint(k, t, part)
}

fn time_loc(
    t: f64,
    joint: Option<usize>,
    keypoint: Option<usize>,
    state: Option<usize>,
) -> Location {
    Location {
        keypoint,
        state,
        joint,
        time: t,
        part: Part::None,
    }
}

struct Pose {
    tip: [f64; 2],
    heel: [f64; 2],
    pin: [f64; 2],
    heading: [f64; 2],
}

fn pose(model: &Model, data: &mut Data, q: &[f64; NJ]) -> Pose {
    forward_kinematics_unchecked(model, data, q);
    let d = heading(model, data);
    let (s, c) = libm::sincos(q[0]);
    Pose {
        tip: rz(&data.tip.translation),
        heel: rz(&bucket_point(data, model.bucket.heel)),
        pin: rz(&data.link[NJ - 1].translation),
        heading: [d.x * c + d.y * s, d.z],
    }
}

struct Env<'a> {
    model: &'a Model,
    scenario: &'a ScenarioParams,
    terrain: &'a DefaultTerrain,
    soil: &'a SoilModel,
    elements: &'a DefaultBucketElements,
    linkage: &'a Linkage,
}

struct Dyn {
    acc: Acc,
    boom: Option<Clearance>,
    stick: Option<Clearance>,
    out_of_range: usize,
}

impl Env<'_> {
    /// Inside the joint range within constraint 10's tolerance (a state the
    /// problem allows, so its torque must be checked); false for NaN.
    fn in_range(&self, q: &[f64; NJ]) -> bool {
        let tol = |limit: f64| Family::JointLimits.tolerance(limit);
        q.iter()
            .zip(self.model.limits.iter())
            .all(|(&x, l)| x >= l.q_min - tol(l.q_min) && x <= l.q_max + tol(l.q_max))
    }

    /// Velocity, joint range, torque, pump flow and link clearance at one state.
    /// Returns the torques if evaluated.
    fn state(
        &self,
        data: &mut Data,
        out: &mut Dyn,
        s: &[[f64; NJ]; 3],
        loc: Location,
    ) -> Option<[f64; NJ]> {
        let (q, qd, qdd) = (&s[0], &s[1], &s[2]);
        let lim = &self.model.limits;
        for j in 0..NJ {
            let l = Location {
                joint: Some(j),
                ..loc
            };
            out.acc.put(
                Family::Velocity,
                qd[j],
                -lim[j].velocity_max,
                lim[j].velocity_max,
                l,
            );
            out.acc
                .put(Family::JointLimits, q[j], lim[j].q_min, lim[j].q_max, l);
        }
        let pf = self.linkage.pump_flow(q, qd);
        out.acc.put(
            Family::PumpFlow,
            pf.total,
            -INF,
            self.linkage.pump_flow_max,
            loc,
        );
        // Boom and stick clearance outside the dig zone.
        forward_kinematics_unchecked(self.model, data, q);
        let zone = self.scenario.constraints.dig_zone_r;
        for (link, slot) in [(1usize, &mut out.boom), (2usize, &mut out.stick)] {
            let a = data.link[link].translation;
            let b = data.link[link + 1].translation;
            for k in 0..=10 {
                let p = a + (b - a) * (k as f64 / 10.0);
                let [r, z] = rz(&p);
                if r >= zone[0] && r <= zone[1] {
                    continue;
                }
                let c = z - self.terrain.height(r);
                if slot.is_none_or(|w| c < w.clearance) {
                    *slot = Some(Clearance {
                        clearance: c,
                        time: loc.time,
                        r,
                    });
                }
            }
        }
        if !self.in_range(q) {
            out.out_of_range += 1;
            return None;
        }
        let ctx = SoilContext {
            soil: self.soil,
            surface: self.terrain,
            elements: self.elements,
        };
        // `rnea_with_soil` without its range check (which allows only
        // rounding, not constraint 10's tolerance); FK ran above.
        let tau = soil_load(data, &ctx, qd)
            .map(|load| rnea_pass(self.model, data, qd, qdd, &load.base))
            .ok()
            .filter(|tau| qd.iter().chain(qdd).chain(tau).all(|x| x.is_finite()));
        match tau {
            Some(tau) => {
                for j in 0..NJ {
                    let l = Location {
                        joint: Some(j),
                        ..loc
                    };
                    out.acc.put(
                        Family::Torque,
                        tau[j],
                        -lim[j].torque_max,
                        lim[j].torque_max,
                        l,
                    );
                }
                Some(tau)
            }
            None => {
                // Finite in-range states never fail; an overflow counts as violated.
                let l = Location { joint: None, ..loc };
                out.acc.put(
                    Family::Torque,
                    f64::NAN,
                    -lim[0].torque_max,
                    lim[0].torque_max,
                    l,
                );
                None
            }
        }
    }
}

/// Checks a plan (`keypoints`, rad; `intervals`, s) against `scenario`.
///
/// `data` is scratch. Errors, in this order: the scenario's numbers, task
/// sanity, the plan ([`Trajectory::new`]), keypoint count and lift
/// keypoints, the terrain, the soil, the grid step.
pub fn check(
    model: &Model,
    data: &mut Data,
    scenario: &ScenarioParams,
    keypoints: &[[f64; NJ]],
    intervals: &[f64],
    settings: &CheckSettings,
) -> Result<CheckReport, CheckError> {
    check_scenario(scenario).map_err(|e| match e {
        ConstraintError::InvalidScenario { what } => CheckError::Scenario { what },
        _ => CheckError::Scenario { what: "scenario" },
    })?;
    check_task(model, scenario).map_err(|_| CheckError::TaskInfeasible {
        family: Family::SweptVolume,
        volume_min: scenario.task.volume_min,
        capacity: model.bucket.capacity,
    })?;
    let traj = Trajectory::new(
        settings.mode,
        settings.waypoints_per_segment,
        keypoints,
        intervals,
    )
    .map_err(CheckError::Trajectory)?;
    let n = keypoints.len();
    if n < 5 {
        return Err(CheckError::Keypoints {
            count: n,
            lift: None,
        });
    }
    if let Some(&l) = scenario
        .constraints
        .lift_keypoints
        .iter()
        .find(|&&l| l >= n)
    {
        return Err(CheckError::Keypoints {
            count: n,
            lift: Some(l),
        });
    }
    let terrain = DefaultTerrain::new(&scenario.terrain).map_err(CheckError::Terrain)?;
    let (soil, elements) =
        bucket_soil(&model.params, scenario.soil, settings.smoothing).map_err(CheckError::Soil)?;
    let total = traj.total_time();
    let step = settings.grid_step;
    let n_grid = total / step;
    if !(step.is_finite() && step > 0.0 && n_grid < MAX_GRID_POINTS as f64) {
        return Err(CheckError::GridStep { value: step });
    }
    let linkage = Linkage::new(&model.params.hydraulics);
    let env = Env {
        model,
        scenario,
        terrain: &terrain,
        soil: &soil,
        elements: &elements,
        linkage: &linkage,
    };
    let mut out = Dyn {
        acc: Acc::new(),
        boom: None,
        stick: None,
        out_of_range: 0,
    };
    let times = traj.keypoint_times();
    keypoint_families(&env, data, keypoints, intervals, times, &mut out.acc);

    // Fine grid.
    let m = n - 1;
    let qf = settings.waypoints_per_segment as f64;
    let v = |i: usize| -> [f64; NJ] {
        core::array::from_fn(|j| (keypoints[i + 1][j] - keypoints[i][j]) / intervals[i])
    };
    let n_steps = libm::floor(n_grid) as usize;
    let last_on_grid = n_steps as f64 * step >= total;
    let mut grid_points = 0;
    for k in 0..=n_steps + usize::from(!last_on_grid) {
        let t = if k <= n_steps {
            (k as f64 * step).min(total)
        } else {
            total
        };
        let s = match settings.mode {
            InterpolationMode::Paper => {
                if t >= total {
                    [keypoints[m], [0.0; NJ], [0.0; NJ]]
                } else {
                    let mut i = 0;
                    while i + 1 < m && t >= times[i + 1] {
                        i += 1;
                    }
                    let u = ((t - times[i]) / intervals[i]).clamp(0.0, 1.0);
                    let q = core::array::from_fn(|j| {
                        keypoints[i][j] + u * (keypoints[i + 1][j] - keypoints[i][j])
                    });
                    [q, v(i), [0.0; NJ]]
                }
            }
            InterpolationMode::Smooth => match traj.sample(t) {
                Ok((q, qd, qdd)) => [q, qd, qdd],
                Err(_) => continue,
            },
        };
        grid_points += 1;
        env.state(data, &mut out, &s, time_loc(t, None, None, None));
    }
    // Paper mode: each junction with its Q-grid acceleration and both velocities.
    if settings.mode == InterpolationMode::Paper {
        for i in 0..=m {
            let vin = if i == 0 { [0.0; NJ] } else { v(i - 1) };
            let vout = if i == m { [0.0; NJ] } else { v(i) };
            let a: [f64; NJ] = if i == 0 {
                core::array::from_fn(|j| vout[j] / (intervals[0] / qf))
            } else if i == m {
                core::array::from_fn(|j| -vin[j] / (intervals[m - 1] / qf))
            } else {
                let hm = 0.5 * (intervals[i - 1] + intervals[i]) / qf;
                core::array::from_fn(|j| (vout[j] - vin[j]) / hm)
            };
            for vel in [vin, vout] {
                env.state(
                    data,
                    &mut out,
                    &[keypoints[i], vel, a],
                    time_loc(times[i], None, Some(i), None),
                );
            }
        }
    }
    // The plan's own waypoints (and junction states) and the torque cost.
    let mut cost = Some(0.0);
    for idx in 0..traj.n_states() {
        let Ok(st) = traj.state(idx) else { continue };
        let tau = env.state(
            data,
            &mut out,
            &[st.q, st.qd, st.qdd],
            time_loc(st.time, None, None, Some(idx)),
        );
        if st.weight > 0.0 {
            cost = match (cost, tau) {
                (Some(c), Some(t)) => Some(c + st.weight * t.iter().map(|x| x * x).sum::<f64>()),
                _ => None,
            };
        }
    }
    let mut enforced = [true; N_FAMILIES];
    enforced[Family::PumpFlow.index()] = settings.pump_flow;
    Ok(CheckReport {
        mode: settings.mode,
        families: out.acc.families,
        enforced,
        torque_cost: cost,
        boom_clearance: out.boom,
        stick_clearance: out.stick,
        grid_points,
        out_of_range_states: out.out_of_range,
        duration: total,
    })
}

fn keypoint_families(
    env: &Env<'_>,
    data: &mut Data,
    keypoints: &[[f64; NJ]],
    intervals: &[f64],
    times: &[f64],
    acc: &mut Acc,
) {
    let sc = env.scenario;
    let ter = env.terrain;
    let n = keypoints.len();
    let mut poses: [Pose; crate::params::MAX_KEYPOINTS] = core::array::from_fn(|_| Pose {
        tip: [0.0; 2],
        heel: [0.0; 2],
        pin: [0.0; 2],
        heading: [0.0; 2],
    });
    for (m, q) in keypoints.iter().enumerate() {
        poses[m] = pose(env.model, data, q);
    }
    let p = &poses[..n];
    // 1. Volume: clockwise-positive area by the trapezoid rule.
    let mut area = 0.0;
    for i in 0..4 {
        let (a, b) = (p[DIG_KEYPOINTS[i]].tip, p[DIG_KEYPOINTS[(i + 1) % 4]].tip);
        area += 0.5 * (b[0] - a[0]) * (a[1] + b[1]);
    }
    acc.put(
        Family::SweptVolume,
        env.model.bucket.width * area,
        sc.task.volume_min,
        sc.task.volume_max,
        kp_loc(0, 0.0, Part::Tip),
    );
    // 2. Depth.
    for m in [1usize, 2] {
        let tip = p[m].tip;
        let heel = p[m].heel;
        acc.put(
            Family::Depth,
            ter.depth(tip[0], tip[1]),
            sc.task.depth_min,
            sc.task.depth_max,
            kp_loc(m, times[m], Part::Tip),
        );
        acc.put(
            Family::Depth,
            ter.depth(heel[0], heel[1]),
            -INF,
            sc.task.depth_max,
            kp_loc(m, times[m], Part::Heel),
        );
    }
    // 3. On the surface at a and d.
    for m in [0usize, 4] {
        let tip = p[m].tip;
        acc.put(
            Family::OnSurface,
            -ter.depth(tip[0], tip[1]),
            -SURFACE_BAND,
            SURFACE_BAND,
            kp_loc(m, times[m], Part::Tip),
        );
    }
    // 4. Entry heading: angle to -n.
    let na = ter.normal(p[0].tip[0]);
    acc.put(
        Family::EntryHeading,
        angle(p[0].heading, [-na[0], -na[1]]),
        -INF,
        sc.constraints.entry_heading_tolerance,
        kp_loc(0, times[0], Part::None),
    );
    // 5. Lift heading: angle to +z.
    for &m in sc.constraints.lift_keypoints.iter() {
        acc.put(
            Family::LiftHeading,
            angle(p[m].heading, [0.0, 1.0]),
            -INF,
            sc.constraints.lift_heading_tolerance,
            kp_loc(m, times[m], Part::None),
        );
    }
    // 6. Penetration.
    let d = [p[1].tip[0] - p[0].tip[0], p[1].tip[1] - p[0].tip[1]];
    acc.put(
        Family::PenetrationDirection,
        d[0] * na[0] + d[1] * na[1],
        -INF,
        0.0,
        kp_loc(0, times[0], Part::Tip),
    );
    // 7. Monotonic: turn angles clockwise (<= 0).
    for i in 0..n - 1 {
        acc.put(
            Family::HeadingMonotonic,
            turn(p[i].heading, p[i + 1].heading),
            -INF,
            0.0,
            kp_loc(i, times[i], Part::None),
        );
    }
    // A translation shorter than STILL_TIP has no direction (the tip stood
    // still while the bucket turned about it, e.g. from c to k3): its angle
    // would be rounding noise, so the turn is measured across it, from the
    // translation before it to the one after it (a reversal across a still
    // tip is still a turn of pi).
    let mut before: Option<(usize, [f64; 2])> = None;
    for i in 0..4 {
        let t = [p[i + 1].tip[0] - p[i].tip[0], p[i + 1].tip[1] - p[i].tip[1]];
        if libm::hypot(t[0], t[1]) < STILL_TIP {
            continue;
        }
        if let Some((k, ta)) = before {
            acc.put(
                Family::TranslationMonotonic,
                turn(ta, t),
                -INF,
                0.0,
                kp_loc(k, times[k], Part::Tip),
            );
        }
        before = Some((i, t));
    }
    // 10. Joint limits at the keypoints (the grid adds the rest).
    for (m, q) in keypoints.iter().enumerate() {
        for (j, l) in env.model.limits.iter().enumerate() {
            let mut loc = kp_loc(m, times[m], Part::None);
            loc.joint = Some(j);
            acc.put(Family::JointLimits, q[j], l.q_min, l.q_max, loc);
        }
    }
    // 11. Intervals.
    for (i, &t) in intervals.iter().enumerate() {
        acc.put(
            Family::IntervalBounds,
            t,
            sc.timing.interval_min,
            sc.timing.interval_max,
            kp_loc(i, times[i], Part::None),
        );
    }
    // 13. Dig zone.
    let zone = sc.constraints.dig_zone_r;
    for m in 0..5 {
        acc.put(
            Family::DigZone,
            p[m].tip[0],
            zone[0],
            zone[1],
            kp_loc(m, times[m], Part::Tip),
        );
    }
    // 14. Lift clearance.
    for &m in sc.constraints.lift_keypoints.iter() {
        for (part, pt) in [
            (Part::Tip, p[m].tip),
            (Part::Heel, p[m].heel),
            (Part::Pin, p[m].pin),
        ] {
            acc.put(
                Family::LiftClearance,
                -ter.depth(pt[0], pt[1]),
                0.0,
                INF,
                kp_loc(m, times[m], part),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::turn;
    use core::f64::consts::PI;

    #[test]
    fn an_exact_reversal_is_a_counter_clockwise_half_turn_whatever_the_zero_sign() {
        // (0, 1) x (0, -1) = -0.0, (0, -1) x (0, 1) = +0.0, (1, 0) x (-1, 0) = +0.0.
        assert_eq!(turn([0.0, 1.0], [0.0, -1.0]), PI);
        assert_eq!(turn([0.0, -1.0], [0.0, 1.0]), PI);
        assert_eq!(turn([1.0, 0.0], [-1.0, 0.0]), PI);
        assert_eq!(turn([-2.0, 0.0], [3.0, -0.0]), PI);
        // Not a reversal: unchanged.
        assert_eq!(turn([1.0, 0.0], [2.0, 0.0]), 0.0);
        assert!((turn([1.0, 0.0], [0.0, -1.0]) + PI / 2.0).abs() < 1e-15);
        assert!(turn([0.0, 1.0], [-1e-9, -1.0]) > 0.0);
        assert!(turn([0.0, 1.0], [1e-9, -1.0]) < 0.0);
    }
}
