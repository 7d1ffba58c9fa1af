//! Keypoints and intervals -> the states the planner evaluates.
//!
//! A trajectory is `M + 1` keypoints `k_0 .. k_M` (joint vectors, rad) and
//! `M` time intervals `T_0 .. T_{M-1}` (s) between them, `2 <= M + 1 <=`
//! [`MAX_KEYPOINTS`]. Each segment is sampled with the same number `Q`
//! ([`Trajectory::waypoints_per_segment`], `1 ..=` [`MAX_WAYPOINTS_PER_SEGMENT`])
//! of waypoints, step `h_i = T_i / Q`; keypoint `i` is reached at
//! `t_i = T_0 + .. + T_{i-1}`.
//!
//! # Paper mode ([`InterpolationMode::Paper`])
//!
//! Exactly `problem.md`, "Trajectory between keypoints": linear interpolation,
//!
//! ```text
//! q_ij   = k_i + (j/Q)(k_{i+1} - k_i),  j = 0 .. Q-1,  t_ij = t_i + j h_i
//! v_i    = (k_{i+1} - k_i) / T_i,  qd_ij = v_i
//! qdd_ij = 0 for j >= 1
//! qdd_i0 = (v_i - v_{i-1}) / ((h_{i-1} + h_i) / 2)   junction, i >= 1
//! qdd_00 = v_0 / h_0                                  first waypoint (v_{-1} = 0)
//! final waypoint: (k_M, qd = 0, qdd = -v_{M-1} / h_{M-1}), t = t_M
//! ```
//!
//! # Smooth mode ([`InterpolationMode::Smooth`])
//!
//! Per joint a cubic spline through the keypoints at the times `t_i`, clamped
//! to zero velocity at `t_0` and `t_M`. Why this C2 scheme and not parabolic
//! blends: the spline passes *through* every keypoint (the geometric
//! constraints on `k_i` - depth, entry on the surface, heading - then hold on
//! the executed path; a blend cuts the corner and misses them), and its
//! acceleration is continuous and piecewise linear, so it is bounded and
//! has no steps that the proportional valves (spool lag `~0.05 s`) cannot
//! follow; the end conditions start and stop the machine at rest. The price:
//! the spline is global (every keypoint moves every waypoint a little) and it
//! can overshoot between keypoints, so in smooth mode joint position and
//! velocity limits must be checked at every waypoint, not only at keypoints.
//! The waypoints are the same grid as in paper mode, `t_ij = t_i + j h_i`,
//! plus the final point at `t_M`, each with the spline's own `q, qd, qdd`.
//!
//! # States, weights and their order
//!
//! [`Trajectory::state`] indexes one list:
//!
//! * `0 .. M Q`: waypoint `j` of segment `i` at index `i Q + j`
//!   ([`StateKind::Waypoint`]), cost weight `h_i` (s);
//! * `M Q`: the final keypoint `k_M` ([`StateKind::Final`]), weight `h_{M-1}`;
//! * paper mode only, `M Q + 1 + i` for `i = 0 .. M`: keypoint `k_i` with its
//!   *incoming* velocity ([`StateKind::JunctionIncoming`]), weight 0:
//!   `(k_0, 0, qdd_00)`, `(k_i, v_{i-1}, qdd_i0)` for `1 <= i < M`, and
//!   `(k_M, v_{M-1}, -v_{M-1} / h_{M-1})`. With the waypoints (which carry the
//!   outgoing velocity) every junction is thus evaluated with both adjacent
//!   velocities and its acceleration, and every segment's end state is
//!   evaluated (problem.md, "Where limits are evaluated").
//!
//! The torque cost is `J = sum_states weight ||tau||^2` (N^2 m^2 s), the same
//! rule in both modes (problem.md's objective: left-point rule per segment
//! plus the final point with `h_{M-1}`), so the reported `torque_cost` means
//! the same thing whichever mode produced it. In smooth mode the limit states
//! are just the waypoints: the spline's velocity is continuous.
//!
//! # Derivatives
//!
//! Every joint is interpolated by the same linear map, so each state is
//! `q[j] = sum_m c_m(T) k_m[j]` (likewise `qd`, `qdd`) with coefficients that
//! depend only on the intervals. [`Trajectory::state_derivatives`] returns
//! these coefficients (`d q[j] / d k_m[j]`, shared by all joints; the
//! cross-joint derivatives are zero) and the interval derivatives
//! `d q / d T_l` (a joint vector per `l`), with the index ranges outside which
//! they are zero (paper mode: 2-3 keypoints, 1-2 intervals; smooth mode: all).
//! The spline's moment map and its interval derivatives are computed once per
//! [`Trajectory::update`], so a state's derivatives cost `O(K M)`.
//!
//! Nothing here allocates or panics: bad input gives a [`TrajectoryError`].

use crate::params::{MAX_KEYPOINTS, NJ};
use core::fmt;
use core::ops::Range;

/// Most segments a trajectory may have (`MAX_KEYPOINTS - 1`).
pub const MAX_SEGMENTS: usize = MAX_KEYPOINTS - 1;
/// Most waypoints per segment, `Q`.
pub const MAX_WAYPOINTS_PER_SEGMENT: usize = 64;
/// Most states [`Trajectory::n_states`] can return:
/// `MAX_SEGMENTS * MAX_WAYPOINTS_PER_SEGMENT + 1 + MAX_KEYPOINTS`.
pub const MAX_STATES: usize = MAX_SEGMENTS * MAX_WAYPOINTS_PER_SEGMENT + 1 + MAX_KEYPOINTS;

/// How the keypoints are joined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InterpolationMode {
    /// The paper's linear interpolation with junction accelerations.
    Paper,
    /// Clamped cubic spline (C2) through the keypoints.
    Smooth,
}

/// Why a trajectory could not be built or queried.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrajectoryError {
    /// `Q` (waypoints per segment) is 0 or above [`MAX_WAYPOINTS_PER_SEGMENT`].
    WaypointsPerSegment {
        /// The rejected `Q`.
        value: usize,
    },
    /// Fewer than 2 keypoints.
    TooFewKeypoints {
        /// Keypoints given.
        count: usize,
    },
    /// More than [`MAX_KEYPOINTS`] keypoints.
    TooManyKeypoints {
        /// Keypoints given.
        count: usize,
    },
    /// The number of intervals is not the number of keypoints minus one.
    IntervalCount {
        /// Keypoints given.
        keypoints: usize,
        /// Intervals given.
        intervals: usize,
    },
    /// A keypoint coordinate is NaN or infinite (first one found, keypoint
    /// order, then joint order).
    NonFiniteKeypoint {
        /// Keypoint index.
        keypoint: usize,
        /// Joint index ([`crate::params::joint::NAMES`]).
        joint: usize,
        /// The value, rad.
        value: f64,
    },
    /// An interval is zero, negative, NaN or infinite (first one found).
    InvalidInterval {
        /// Interval index `l` of `T_l`.
        interval: usize,
        /// The value, s.
        value: f64,
    },
    /// A time, velocity or acceleration derived from otherwise valid input is
    /// not finite in `f64` (intervals far too short for the keypoint spread, or
    /// far too long to add up). The trajectory is left unchanged.
    Overflow {
        /// The keypoint (or the segment starting there) where it happened.
        keypoint: usize,
    },
    /// A state index at or beyond [`Trajectory::n_states`].
    StateIndex {
        /// Requested index.
        index: usize,
        /// [`Trajectory::n_states`].
        count: usize,
    },
    /// A sample time outside `[0, total_time]`, or NaN.
    Time {
        /// Requested time, s.
        time: f64,
        /// [`Trajectory::total_time`], s.
        total: f64,
    },
    /// A step for [`waypoints_for_step`] that is not positive and finite.
    InvalidStep {
        /// The value, s.
        value: f64,
    },
}

impl fmt::Display for TrajectoryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use crate::params::joint::NAMES;
        match *self {
            Self::WaypointsPerSegment { value } => write!(
                f,
                "waypoints per segment must be 1..={MAX_WAYPOINTS_PER_SEGMENT}, got {value}"
            ),
            Self::TooFewKeypoints { count } => {
                write!(f, "a trajectory needs at least 2 keypoints, got {count}")
            }
            Self::TooManyKeypoints { count } => {
                write!(f, "at most {MAX_KEYPOINTS} keypoints, got {count}")
            }
            Self::IntervalCount {
                keypoints,
                intervals,
            } => write!(
                f,
                "{keypoints} keypoints need {} intervals, got {intervals}",
                keypoints.saturating_sub(1)
            ),
            Self::NonFiniteKeypoint {
                keypoint,
                joint,
                value,
            } => write!(
                f,
                "keypoint {keypoint}, joint {joint} ({}): {value} is not finite",
                NAMES.get(joint).copied().unwrap_or("?")
            ),
            Self::InvalidInterval { interval, value } => write!(
                f,
                "interval T_{interval} = {value} s must be positive and finite"
            ),
            Self::Overflow { keypoint } => write!(
                f,
                "velocity or acceleration at keypoint {keypoint} overflows f64 (intervals too short?)"
            ),
            Self::StateIndex { index, count } => {
                write!(f, "state index {index} out of range 0..{count}")
            }
            Self::Time { time, total } => {
                write!(f, "time {time} s outside [0, {total}] s")
            }
            Self::InvalidStep { value } => {
                write!(f, "time step {value} s must be positive and finite")
            }
        }
    }
}

impl core::error::Error for TrajectoryError {}

/// The waypoint count `Q` whose step `T / Q` is closest to `step` for the
/// interval `interval` (both s), clamped to `1 ..= MAX_WAYPOINTS_PER_SEGMENT`.
/// problem.md's default is `waypoints_for_step(initial_interval, 0.02)`
/// (= 50 for 1 s intervals). Errors: [`TrajectoryError::InvalidInterval`]
/// (`interval: 0`) or [`TrajectoryError::InvalidStep`] for a value that is not
/// positive and finite.
pub fn waypoints_for_step(interval: f64, step: f64) -> Result<usize, TrajectoryError> {
    if !(interval.is_finite() && interval > 0.0) {
        return Err(TrajectoryError::InvalidInterval {
            interval: 0,
            value: interval,
        });
    }
    if !(step.is_finite() && step > 0.0) {
        return Err(TrajectoryError::InvalidStep { value: step });
    }
    let ratio = libm::round(interval / step);
    // NaN-free here; `as` saturates, the clamp bounds it.
    let q = if ratio >= MAX_WAYPOINTS_PER_SEGMENT as f64 {
        MAX_WAYPOINTS_PER_SEGMENT
    } else if ratio < 1.0 {
        1
    } else {
        ratio as usize
    };
    Ok(q)
}

/// `(q, qd, qdd)` at one instant: rad, rad/s, rad/s^2, joint order.
pub type Sample = ([f64; NJ], [f64; NJ], [f64; NJ]);

/// What a state is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateKind {
    /// Waypoint `j` (`0 .. Q`) of segment `segment`; `j = 0` is keypoint
    /// `k_segment` with the segment's own (outgoing) velocity.
    Waypoint {
        /// Waypoint index within the segment, `0 .. Q`.
        j: usize,
    },
    /// The final keypoint `k_M` as a waypoint (at rest: `qd = 0`).
    Final,
    /// Paper mode: keypoint `keypoint` with its incoming velocity
    /// `v_{keypoint-1}` (`0` for keypoint 0) and its junction acceleration.
    JunctionIncoming {
        /// Keypoint index, `0 ..= M`.
        keypoint: usize,
    },
}

/// One state of the trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryState {
    /// Joint positions, rad.
    pub q: [f64; NJ],
    /// Joint velocities, rad/s.
    pub qd: [f64; NJ],
    /// Joint accelerations, rad/s^2.
    pub qdd: [f64; NJ],
    /// Cost weight, s (0 for states that only carry limits).
    pub weight: f64,
    /// Time from the start, s.
    pub time: f64,
    /// Segment the state belongs to: a waypoint's own segment; `M - 1` for
    /// [`StateKind::Final`]; for [`StateKind::JunctionIncoming`] at keypoint
    /// `i` the segment it ends, `i - 1` (0 for keypoint 0).
    pub segment: usize,
    /// Which kind of state.
    pub kind: StateKind,
}

/// First derivatives of one state with respect to keypoints and intervals.
///
/// Keypoint derivatives are per coefficient: `d q[j] / d k_m[j] = dq_dk[m]` for
/// every joint `j` (the same for all joints; `d q[j] / d k_m[j'] = 0` for
/// `j' != j`), likewise `qd`, `qdd`. Interval derivatives are joint vectors:
/// `d q[j] / d T_l = dq_dt[l][j]`, units rad/s (qd: rad/s^2, qdd: rad/s^3).
/// Every entry outside `keypoints` (resp. `intervals`) is zero, and so is every
/// entry beyond the trajectory's keypoint and interval counts.
#[derive(Debug, Clone, PartialEq)]
pub struct StateDerivatives {
    /// Keypoint indices `m` whose coefficients may be nonzero.
    pub keypoints: Range<usize>,
    /// `d q / d k_m`, dimensionless.
    pub dq_dk: [f64; MAX_KEYPOINTS],
    /// `d qd / d k_m`, 1/s.
    pub dqd_dk: [f64; MAX_KEYPOINTS],
    /// `d qdd / d k_m`, 1/s^2.
    pub dqdd_dk: [f64; MAX_KEYPOINTS],
    /// Interval indices `l` whose derivatives may be nonzero.
    pub intervals: Range<usize>,
    /// `d q / d T_l`, rad/s.
    pub dq_dt: [[f64; NJ]; MAX_SEGMENTS],
    /// `d qd / d T_l`, rad/s^2.
    pub dqd_dt: [[f64; NJ]; MAX_SEGMENTS],
    /// `d qdd / d T_l`, rad/s^3.
    pub dqdd_dt: [[f64; NJ]; MAX_SEGMENTS],
    /// `d weight / d T_l`, dimensionless.
    pub dweight_dt: [f64; MAX_SEGMENTS],
}

impl Default for StateDerivatives {
    fn default() -> Self {
        Self::new()
    }
}

impl StateDerivatives {
    /// All zeros, empty ranges.
    pub const fn new() -> Self {
        Self {
            keypoints: 0..0,
            dq_dk: [0.0; MAX_KEYPOINTS],
            dqd_dk: [0.0; MAX_KEYPOINTS],
            dqdd_dk: [0.0; MAX_KEYPOINTS],
            intervals: 0..0,
            dq_dt: [[0.0; NJ]; MAX_SEGMENTS],
            dqd_dt: [[0.0; NJ]; MAX_SEGMENTS],
            dqdd_dt: [[0.0; NJ]; MAX_SEGMENTS],
            dweight_dt: [0.0; MAX_SEGMENTS],
        }
    }

    fn clear(&mut self) {
        *self = Self::new();
    }
}

/// Where a state index points.
#[derive(Debug, Clone, Copy)]
enum Loc {
    Waypoint { segment: usize, j: usize },
    Final,
    Incoming { keypoint: usize },
}

/// A keypoint trajectory in fixed-size storage (no heap; about 5 KB).
#[derive(Debug, Clone)]
pub struct Trajectory {
    mode: InterpolationMode,
    q_per_segment: usize,
    n_keypoints: usize,
    keypoints: [[f64; NJ]; MAX_KEYPOINTS],
    intervals: [f64; MAX_SEGMENTS],
    /// `t_i`, s.
    times: [f64; MAX_KEYPOINTS],
    /// Smooth mode: spline moments (accelerations at the keypoints) as a
    /// linear map of the keypoints, `m_i = sum_c moment_map[i][c] k_c`, 1/s^2.
    moment_map: [[f64; MAX_KEYPOINTS]; MAX_KEYPOINTS],
    /// Smooth mode: `m_i[joint]`, rad/s^2.
    moments: [[f64; NJ]; MAX_KEYPOINTS],
    /// Smooth mode: `d m_i[joint] / d T_l = moments_dt[l][i][joint]`, rad/s^3.
    moments_dt: [[[f64; NJ]; MAX_KEYPOINTS]; MAX_SEGMENTS],
}

/// Checks the keypoint and interval slices (see [`TrajectoryError`] for the
/// order in which problems are reported).
fn validate(keypoints: &[[f64; NJ]], intervals: &[f64]) -> Result<(), TrajectoryError> {
    let n = keypoints.len();
    if n < 2 {
        return Err(TrajectoryError::TooFewKeypoints { count: n });
    }
    if n > MAX_KEYPOINTS {
        return Err(TrajectoryError::TooManyKeypoints { count: n });
    }
    if intervals.len() != n - 1 {
        return Err(TrajectoryError::IntervalCount {
            keypoints: n,
            intervals: intervals.len(),
        });
    }
    for (keypoint, k) in keypoints.iter().enumerate() {
        for (joint, &value) in k.iter().enumerate() {
            if !value.is_finite() {
                return Err(TrajectoryError::NonFiniteKeypoint {
                    keypoint,
                    joint,
                    value,
                });
            }
        }
    }
    for (interval, &value) in intervals.iter().enumerate() {
        if !(value.is_finite() && value > 0.0) {
            return Err(TrajectoryError::InvalidInterval { interval, value });
        }
    }
    Ok(())
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The spline's tridiagonal system `A m = r` for the moments (clamped ends),
/// factored by the Thomas algorithm. Row `i`:
/// `h_{i-1} m_{i-1} + 2 (h_{i-1} + h_i) m_i + h_i m_{i+1} = 6 (d_i - d_{i-1})`
/// with `d_i = (k_{i+1} - k_i) / h_i`, `h_{-1} = h_M = 0`, `d_{-1} = d_M = 0`.
/// Strictly diagonally dominant for positive intervals, so no pivoting.
struct SplineSystem {
    n: usize,
    /// Sub-diagonal `A[i][i-1] = h_{i-1}`.
    sub: [f64; MAX_KEYPOINTS],
    /// Modified super-diagonal `c'_i`.
    sup_mod: [f64; MAX_KEYPOINTS],
    /// `1 / w_i`, the pivots' inverses.
    inv_pivot: [f64; MAX_KEYPOINTS],
}

impl SplineSystem {
    fn new(h: &[f64]) -> Self {
        let n = h.len() + 1;
        let hh = |i: isize| -> f64 {
            if i < 0 || i as usize >= h.len() {
                0.0
            } else {
                h[i as usize]
            }
        };
        let mut s = Self {
            n,
            sub: [0.0; MAX_KEYPOINTS],
            sup_mod: [0.0; MAX_KEYPOINTS],
            inv_pivot: [0.0; MAX_KEYPOINTS],
        };
        let mut prev_sup_mod = 0.0;
        for i in 0..n {
            let ii = i as isize;
            let a = hh(ii - 1);
            let b = 2.0 * (hh(ii - 1) + hh(ii));
            let c = hh(ii);
            let w = b - a * prev_sup_mod;
            s.sub[i] = a;
            s.inv_pivot[i] = 1.0 / w;
            s.sup_mod[i] = c / w;
            prev_sup_mod = s.sup_mod[i];
        }
        s
    }

    /// Solves `A x = rhs` in place (first `n` entries).
    fn solve(&self, rhs: &mut [f64; MAX_KEYPOINTS]) {
        let n = self.n;
        let mut prev = 0.0;
        for ((x, sub), inv_pivot) in rhs[..n].iter_mut().zip(&self.sub).zip(&self.inv_pivot) {
            *x = (*x - sub * prev) * inv_pivot;
            prev = *x;
        }
        for i in (0..n.saturating_sub(1)).rev() {
            rhs[i] -= self.sup_mod[i] * rhs[i + 1];
        }
    }
}

/// Smooth-mode shape factors at `u = tau / h` on a segment of length `h`:
/// `q = k_i + u (k_{i+1} - k_i) + aq m_i + bq m_{i+1}`,
/// `qd = (k_{i+1} - k_i)/h + av m_i + bv m_{i+1}`, `qdd = aa m_i + ba m_{i+1}`.
#[derive(Debug, Clone, Copy)]
struct Shape {
    aq: f64,
    bq: f64,
    av: f64,
    bv: f64,
    aa: f64,
    ba: f64,
}

impl Shape {
    fn new(u: f64, h: f64) -> Self {
        let w = 1.0 - u;
        Self {
            aq: h * h / 6.0 * (w * w * w - w),
            bq: h * h / 6.0 * (u * u * u - u),
            av: h / 6.0 * (1.0 - 3.0 * w * w),
            bv: h / 6.0 * (3.0 * u * u - 1.0),
            aa: w,
            ba: u,
        }
    }
}

/// `Ok(q)` when `q` waypoints per segment is a valid `Q`
/// (`1 ..= MAX_WAYPOINTS_PER_SEGMENT`), else
/// [`TrajectoryError::WaypointsPerSegment`]: the one range check behind
/// [`Trajectory::new`] and every tool that takes a `Q` from its user.
pub fn check_waypoints_per_segment(q: usize) -> Result<usize, TrajectoryError> {
    if (1..=MAX_WAYPOINTS_PER_SEGMENT).contains(&q) {
        Ok(q)
    } else {
        Err(TrajectoryError::WaypointsPerSegment { value: q })
    }
}

impl Trajectory {
    /// Builds a trajectory from `keypoints` (rad, `2 ..= MAX_KEYPOINTS`) and
    /// `intervals` (s, one fewer, each positive and finite) with
    /// `waypoints_per_segment` = `Q` (`1 ..= MAX_WAYPOINTS_PER_SEGMENT`).
    /// Errors, checked in this order: [`TrajectoryError::WaypointsPerSegment`],
    /// then those of [`Trajectory::update`].
    pub fn new(
        mode: InterpolationMode,
        waypoints_per_segment: usize,
        keypoints: &[[f64; NJ]],
        intervals: &[f64],
    ) -> Result<Self, TrajectoryError> {
        check_waypoints_per_segment(waypoints_per_segment)?;
        validate(keypoints, intervals)?;
        let mut t = Self {
            mode,
            q_per_segment: waypoints_per_segment,
            n_keypoints: 0,
            keypoints: [[0.0; NJ]; MAX_KEYPOINTS],
            intervals: [0.0; MAX_SEGMENTS],
            times: [0.0; MAX_KEYPOINTS],
            moment_map: [[0.0; MAX_KEYPOINTS]; MAX_KEYPOINTS],
            moments: [[0.0; NJ]; MAX_KEYPOINTS],
            moments_dt: [[[0.0; NJ]; MAX_KEYPOINTS]; MAX_SEGMENTS],
        };
        t.load(keypoints, intervals)?;
        Ok(t)
    }

    /// Replaces the keypoints and intervals in the same storage (mode and `Q`
    /// stay) and recomputes the spline maps in smooth mode.
    /// Errors, checked in this order: [`TrajectoryError::TooFewKeypoints`],
    /// [`TrajectoryError::TooManyKeypoints`], [`TrajectoryError::IntervalCount`],
    /// [`TrajectoryError::NonFiniteKeypoint`], [`TrajectoryError::InvalidInterval`],
    /// [`TrajectoryError::Overflow`]. On any error the trajectory is unchanged.
    pub fn update(
        &mut self,
        keypoints: &[[f64; NJ]],
        intervals: &[f64],
    ) -> Result<(), TrajectoryError> {
        validate(keypoints, intervals)?;
        let old_n = self.n_keypoints;
        let old_k = self.keypoints;
        let old_t = self.intervals;
        if let Err(e) = self.load(keypoints, intervals) {
            // The previous inputs were valid, so reloading them cannot fail.
            let _ = self.load(&old_k[..old_n], &old_t[..old_n.saturating_sub(1)]);
            return Err(e);
        }
        Ok(())
    }

    /// Copies validated inputs in and precomputes; `Overflow` if a derived
    /// quantity is not finite.
    fn load(&mut self, keypoints: &[[f64; NJ]], intervals: &[f64]) -> Result<(), TrajectoryError> {
        let n = keypoints.len();
        self.n_keypoints = n;
        self.keypoints[..n].copy_from_slice(keypoints);
        self.intervals[..n - 1].copy_from_slice(intervals);
        self.times[0] = 0.0;
        for (i, t) in intervals.iter().enumerate() {
            self.times[i + 1] = self.times[i] + t;
            if !self.times[i + 1].is_finite() {
                return Err(TrajectoryError::Overflow { keypoint: i + 1 });
            }
        }
        match self.mode {
            InterpolationMode::Paper => self.check_paper(),
            InterpolationMode::Smooth => self.compute_spline(),
        }
    }

    /// Paper mode: every velocity, junction acceleration and their largest
    /// derivative scales must be finite.
    fn check_paper(&self) -> Result<(), TrajectoryError> {
        let m = self.n_segments();
        let qf = self.q_per_segment as f64;
        for i in 0..=m {
            let mut ok = true;
            if i < m {
                // Bounds every derivative term: 1/T, Q/T^2, Q v/T^2 (4x margin).
                let t = self.intervals[i];
                let c = 4.0 * qf / (t * t);
                ok &= c.is_finite();
                ok &= self.velocity(i).iter().all(|v| (c * v).is_finite());
            }
            let a = self.junction_acceleration(i);
            ok &= all_finite(&a);
            let t_in = if i == 0 {
                self.intervals[0]
            } else {
                self.intervals[i - 1]
            };
            ok &= a.iter().all(|x| (x / t_in).is_finite());
            if !ok {
                return Err(TrajectoryError::Overflow { keypoint: i });
            }
        }
        Ok(())
    }

    /// Smooth mode: the moment map `S` (A S = B), the moments `m = S k` and
    /// their interval derivatives `A dm/dT_l = dr/dT_l - dA/dT_l m`.
    fn compute_spline(&mut self) -> Result<(), TrajectoryError> {
        let n = self.n_keypoints;
        let m_seg = n - 1;
        let h = &self.intervals[..m_seg];
        let sys = SplineSystem::new(h);
        // Columns of S: A x = B e_c.
        for c in 0..n {
            let mut col = [0.0; MAX_KEYPOINTS];
            if c >= 1 {
                col[c - 1] += 6.0 / h[c - 1];
                col[c] -= 6.0 / h[c - 1];
            }
            if c < m_seg {
                col[c] -= 6.0 / h[c];
                col[c + 1] += 6.0 / h[c];
            }
            sys.solve(&mut col);
            for (row, x) in self.moment_map[..n].iter_mut().zip(&col) {
                row[c] = *x;
            }
        }
        for row in self.moment_map[n..].iter_mut() {
            *row = [0.0; MAX_KEYPOINTS];
        }
        // m = S k, but solved from the differences d_i so that the rounding
        // error scales with the keypoint spread, not with |k| (S's rows sum
        // to zero only up to rounding).
        for j in 0..NJ {
            let mut rhs = [0.0; MAX_KEYPOINTS];
            let mut d_prev = 0.0;
            for (i, r) in rhs[..n].iter_mut().enumerate() {
                let d = if i < m_seg {
                    (self.keypoints[i + 1][j] - self.keypoints[i][j]) / h[i]
                } else {
                    0.0
                };
                *r = 6.0 * (d - d_prev);
                d_prev = d;
            }
            sys.solve(&mut rhs);
            for (mi, x) in self.moments[..n].iter_mut().zip(&rhs) {
                mi[j] = *x;
            }
        }
        for l in 0..m_seg {
            let hl = h[l];
            for j in 0..NJ {
                let d = (self.keypoints[l + 1][j] - self.keypoints[l][j]) / hl;
                let ml = self.moments[l][j];
                let mr = self.moments[l + 1][j];
                let mut rhs = [0.0; MAX_KEYPOINTS];
                rhs[l] = -6.0 * d / hl - 2.0 * ml - mr;
                rhs[l + 1] = 6.0 * d / hl - ml - 2.0 * mr;
                sys.solve(&mut rhs);
                for (dm, x) in self.moments_dt[l][..n].iter_mut().zip(&rhs) {
                    dm[j] = *x;
                }
            }
        }
        // Every term of a state and its derivatives on segment i is bounded
        // by one of these (shape factors are at most h^2 / 6 or h / 3 times
        // a moment); 4x margin for the sums of such terms.
        for i in 0..m_seg {
            let h = self.intervals[i];
            let scales = [4.0, 4.0 * h, 4.0 * h * h];
            let fits = |x: f64| x.is_finite() && scales.iter().all(|s| (s * x).is_finite());
            let mut ok = (4.0 / (h * h)).is_finite() && (4.0 * h * h).is_finite();
            for side in [i, i + 1] {
                ok &= self.moment_map[side][..n].iter().all(|&x| fits(x.abs()));
                ok &= self.moments[side].iter().all(|&x| fits(x.abs()));
                ok &= (0..m_seg).all(|l| self.moments_dt[l][side].iter().all(|&x| fits(x.abs())));
            }
            for j in 0..NJ {
                let dk = self.keypoints[i + 1][j] - self.keypoints[i][j];
                ok &= (4.0 * dk / (h * h)).is_finite();
            }
            if !ok {
                return Err(TrajectoryError::Overflow { keypoint: i });
            }
        }
        Ok(())
    }

    /// The interpolation mode.
    pub fn mode(&self) -> InterpolationMode {
        self.mode
    }

    /// `Q`, waypoints per segment.
    pub fn waypoints_per_segment(&self) -> usize {
        self.q_per_segment
    }

    /// `M + 1`, the number of keypoints.
    pub fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    /// `M`, the number of segments (= intervals).
    pub fn n_segments(&self) -> usize {
        self.n_keypoints - 1
    }

    /// The keypoints `k_0 .. k_M`, rad.
    pub fn keypoints(&self) -> &[[f64; NJ]] {
        &self.keypoints[..self.n_keypoints]
    }

    /// The intervals `T_0 .. T_{M-1}`, s.
    pub fn intervals(&self) -> &[f64] {
        &self.intervals[..self.n_keypoints - 1]
    }

    /// The keypoint times `t_0 = 0 .. t_M`, s.
    pub fn keypoint_times(&self) -> &[f64] {
        &self.times[..self.n_keypoints]
    }

    /// `t_M = T_0 + .. + T_{M-1}`, s.
    pub fn total_time(&self) -> f64 {
        self.times[self.n_keypoints - 1]
    }

    /// Waypoints including the final one, `M Q + 1`; they are states
    /// `0 .. n_waypoints()` and the only ones with a cost weight.
    pub fn n_waypoints(&self) -> usize {
        self.n_segments() * self.q_per_segment + 1
    }

    /// All states: `n_waypoints()` in smooth mode, `n_waypoints() + M + 1` in
    /// paper mode (the junction-incoming states follow the waypoints).
    pub fn n_states(&self) -> usize {
        match self.mode {
            InterpolationMode::Paper => self.n_waypoints() + self.n_keypoints,
            InterpolationMode::Smooth => self.n_waypoints(),
        }
    }

    /// Segment velocity `v_i`, rad/s.
    fn velocity(&self, i: usize) -> [f64; NJ] {
        let t = self.intervals[i];
        core::array::from_fn(|j| (self.keypoints[i + 1][j] - self.keypoints[i][j]) / t)
    }

    /// Paper mode: the Q-grid acceleration at keypoint `i` (`0 ..= M`), rad/s^2.
    fn junction_acceleration(&self, i: usize) -> [f64; NJ] {
        let m = self.n_segments();
        let qf = self.q_per_segment as f64;
        if i == 0 {
            let v = self.velocity(0);
            let h = self.intervals[0] / qf;
            core::array::from_fn(|j| v[j] / h)
        } else if i == m {
            let v = self.velocity(m - 1);
            let h = self.intervals[m - 1] / qf;
            core::array::from_fn(|j| -v[j] / h)
        } else {
            let (vp, vn) = (self.velocity(i - 1), self.velocity(i));
            let hm = 0.5 * (self.intervals[i - 1] + self.intervals[i]) / qf;
            core::array::from_fn(|j| (vn[j] - vp[j]) / hm)
        }
    }

    /// Paper mode: derivatives of [`Self::junction_acceleration`] at keypoint
    /// `i` into `d.dqdd_dk`, `d.dqdd_dt`.
    fn junction_acceleration_derivatives(&self, i: usize, d: &mut StateDerivatives) {
        let m = self.n_segments();
        let qf = self.q_per_segment as f64;
        let a = self.junction_acceleration(i);
        if i == 0 || i == m {
            // qdd = s Q (k_b - k_a) / T^2 with s = +1 (start) or -1 (end).
            let (l, s) = if i == 0 { (0, 1.0) } else { (m - 1, -1.0) };
            let t = self.intervals[l];
            let c = s * qf / (t * t);
            d.dqdd_dk[l] = -c;
            d.dqdd_dk[l + 1] = c;
            d.dqdd_dt[l] = core::array::from_fn(|j| -2.0 * (a[j] / t));
        } else {
            let (tp, tn) = (self.intervals[i - 1], self.intervals[i]);
            let sum = tp + tn;
            let c = 2.0 * qf / sum;
            d.dqdd_dk[i - 1] = c / tp;
            d.dqdd_dk[i] = -(c / tn + c / tp);
            d.dqdd_dk[i + 1] = c / tn;
            let (vp, vn) = (self.velocity(i - 1), self.velocity(i));
            for j in 0..NJ {
                d.dqdd_dt[i - 1][j] = c * (vp[j] / tp) - a[j] / sum;
                d.dqdd_dt[i][j] = -c * (vn[j] / tn) - a[j] / sum;
            }
        }
    }

    fn locate(&self, index: usize) -> Result<Loc, TrajectoryError> {
        let count = self.n_states();
        if index >= count {
            return Err(TrajectoryError::StateIndex { index, count });
        }
        let nw = self.n_waypoints();
        Ok(if index + 1 < nw {
            Loc::Waypoint {
                segment: index / self.q_per_segment,
                j: index % self.q_per_segment,
            }
        } else if index + 1 == nw {
            Loc::Final
        } else {
            Loc::Incoming {
                keypoint: index - nw,
            }
        })
    }

    /// State `index` (`0 .. n_states()`, order in the module doc): positions,
    /// velocities, accelerations, cost weight (s), time (s), segment, kind.
    /// Error: [`TrajectoryError::StateIndex`].
    pub fn state(&self, index: usize) -> Result<TrajectoryState, TrajectoryError> {
        self.evaluate(index, None)
    }

    /// State `index` as [`Self::state`] returns it, and its first derivatives
    /// with respect to every keypoint coordinate and interval written to `out`
    /// (cleared first; see [`StateDerivatives`]). Error:
    /// [`TrajectoryError::StateIndex`] (then `out` is untouched).
    pub fn state_derivatives(
        &self,
        index: usize,
        out: &mut StateDerivatives,
    ) -> Result<TrajectoryState, TrajectoryError> {
        self.evaluate(index, Some(out))
    }

    fn evaluate(
        &self,
        index: usize,
        der: Option<&mut StateDerivatives>,
    ) -> Result<TrajectoryState, TrajectoryError> {
        let loc = self.locate(index)?;
        Ok(match self.mode {
            InterpolationMode::Paper => self.evaluate_paper(loc, der),
            InterpolationMode::Smooth => self.evaluate_smooth(loc, der),
        })
    }

    fn evaluate_paper(&self, loc: Loc, der: Option<&mut StateDerivatives>) -> TrajectoryState {
        let m = self.n_segments();
        let qf = self.q_per_segment as f64;
        match loc {
            Loc::Waypoint { segment: i, j } => {
                let u = j as f64 / qf;
                let (ka, kb) = (self.keypoints[i], self.keypoints[i + 1]);
                let t = self.intervals[i];
                let qdd = if j == 0 {
                    self.junction_acceleration(i)
                } else {
                    [0.0; NJ]
                };
                let v = self.velocity(i);
                if let Some(d) = der {
                    d.clear();
                    d.dq_dk[i] = 1.0 - u;
                    d.dq_dk[i + 1] = u;
                    d.dqd_dk[i] = -1.0 / t;
                    d.dqd_dk[i + 1] = 1.0 / t;
                    d.dqd_dt[i] = core::array::from_fn(|jj| -v[jj] / t);
                    d.dweight_dt[i] = 1.0 / qf;
                    if j == 0 {
                        self.junction_acceleration_derivatives(i, d);
                    }
                    let lo = if j == 0 && i >= 1 { i - 1 } else { i };
                    d.keypoints = lo..i + 2;
                    d.intervals = lo..i + 1;
                }
                TrajectoryState {
                    q: core::array::from_fn(|jj| ka[jj] + u * (kb[jj] - ka[jj])),
                    qd: v,
                    qdd,
                    weight: t / qf,
                    time: self.times[i] + j as f64 * (t / qf),
                    segment: i,
                    kind: StateKind::Waypoint { j },
                }
            }
            Loc::Final => {
                if let Some(d) = der {
                    d.clear();
                    d.dq_dk[m] = 1.0;
                    d.dweight_dt[m - 1] = 1.0 / qf;
                    self.junction_acceleration_derivatives(m, d);
                    d.keypoints = m - 1..m + 1;
                    d.intervals = m - 1..m;
                }
                TrajectoryState {
                    q: self.keypoints[m],
                    qd: [0.0; NJ],
                    qdd: self.junction_acceleration(m),
                    weight: self.intervals[m - 1] / qf,
                    time: self.times[m],
                    segment: m - 1,
                    kind: StateKind::Final,
                }
            }
            Loc::Incoming { keypoint: i } => {
                let qd = if i == 0 {
                    [0.0; NJ]
                } else {
                    self.velocity(i - 1)
                };
                if let Some(d) = der {
                    d.clear();
                    d.dq_dk[i] = 1.0;
                    if i >= 1 {
                        let t = self.intervals[i - 1];
                        d.dqd_dk[i - 1] = -1.0 / t;
                        d.dqd_dk[i] = 1.0 / t;
                        d.dqd_dt[i - 1] = core::array::from_fn(|jj| -qd[jj] / t);
                    }
                    self.junction_acceleration_derivatives(i, d);
                    let lo = i.saturating_sub(1);
                    d.keypoints = lo..(i + 2).min(m + 1);
                    d.intervals = lo..(i + 1).min(m);
                }
                TrajectoryState {
                    q: self.keypoints[i],
                    qd,
                    qdd: self.junction_acceleration(i),
                    weight: 0.0,
                    time: self.times[i],
                    segment: i.saturating_sub(1),
                    kind: StateKind::JunctionIncoming { keypoint: i },
                }
            }
        }
    }

    /// Smooth-mode position, velocity, acceleration at `u = tau / T_i` on
    /// segment `i`.
    fn spline_at(&self, i: usize, u: f64) -> Sample {
        let h = self.intervals[i];
        let s = Shape::new(u, h);
        let (ka, kb) = (self.keypoints[i], self.keypoints[i + 1]);
        let (ma, mb) = (self.moments[i], self.moments[i + 1]);
        let q = core::array::from_fn(|j| ka[j] + u * (kb[j] - ka[j]) + s.aq * ma[j] + s.bq * mb[j]);
        let qd = core::array::from_fn(|j| (kb[j] - ka[j]) / h + s.av * ma[j] + s.bv * mb[j]);
        let qdd = core::array::from_fn(|j| s.aa * ma[j] + s.ba * mb[j]);
        (q, qd, qdd)
    }

    fn evaluate_smooth(&self, loc: Loc, der: Option<&mut StateDerivatives>) -> TrajectoryState {
        let n = self.n_keypoints;
        let m = n - 1;
        let qf = self.q_per_segment as f64;
        match loc {
            Loc::Waypoint { segment: i, j } => {
                let u = j as f64 / qf;
                let h = self.intervals[i];
                let (q, qd, qdd) = self.spline_at(i, u);
                if let Some(d) = der {
                    d.clear();
                    let s = Shape::new(u, h);
                    let (sa, sb) = (&self.moment_map[i], &self.moment_map[i + 1]);
                    for c in 0..n {
                        d.dq_dk[c] = s.aq * sa[c] + s.bq * sb[c];
                        d.dqd_dk[c] = s.av * sa[c] + s.bv * sb[c];
                        d.dqdd_dk[c] = s.aa * sa[c] + s.ba * sb[c];
                    }
                    d.dq_dk[i] += 1.0 - u;
                    d.dq_dk[i + 1] += u;
                    d.dqd_dk[i] -= 1.0 / h;
                    d.dqd_dk[i + 1] += 1.0 / h;
                    let (ka, kb) = (self.keypoints[i], self.keypoints[i + 1]);
                    let (ma, mb) = (self.moments[i], self.moments[i + 1]);
                    for l in 0..m {
                        let (dma, dmb) = (self.moments_dt[l][i], self.moments_dt[l][i + 1]);
                        for jj in 0..NJ {
                            d.dq_dt[l][jj] = s.aq * dma[jj] + s.bq * dmb[jj];
                            d.dqd_dt[l][jj] = s.av * dma[jj] + s.bv * dmb[jj];
                            d.dqdd_dt[l][jj] = s.aa * dma[jj] + s.ba * dmb[jj];
                        }
                    }
                    // Explicit dependence on h = T_i: aq, bq ~ h^2; av, bv ~ h.
                    for jj in 0..NJ {
                        d.dq_dt[i][jj] += 2.0 * (s.aq * ma[jj] + s.bq * mb[jj]) / h;
                        d.dqd_dt[i][jj] +=
                            -(kb[jj] - ka[jj]) / (h * h) + (s.av * ma[jj] + s.bv * mb[jj]) / h;
                    }
                    d.dweight_dt[i] = 1.0 / qf;
                    d.keypoints = 0..n;
                    d.intervals = 0..m;
                }
                TrajectoryState {
                    q,
                    qd,
                    qdd,
                    weight: h / qf,
                    time: self.times[i] + j as f64 * (h / qf),
                    segment: i,
                    kind: StateKind::Waypoint { j },
                }
            }
            // Smooth mode has no junction-incoming states (locate never
            // returns them), so only the final point remains.
            Loc::Final | Loc::Incoming { .. } => {
                if let Some(d) = der {
                    d.clear();
                    d.dq_dk[m] = 1.0;
                    d.dqdd_dk[..n].copy_from_slice(&self.moment_map[m][..n]);
                    for l in 0..m {
                        d.dqdd_dt[l] = self.moments_dt[l][m];
                    }
                    d.dweight_dt[m - 1] = 1.0 / qf;
                    d.keypoints = 0..n;
                    d.intervals = 0..m;
                }
                TrajectoryState {
                    q: self.keypoints[m],
                    qd: [0.0; NJ],
                    qdd: self.moments[m],
                    weight: self.intervals[m - 1] / qf,
                    time: self.times[m],
                    segment: m - 1,
                    kind: StateKind::Final,
                }
            }
        }
    }

    /// Positions (rad), velocities (rad/s) and accelerations (rad/s^2) at time
    /// `t` (s, `0 <= t <= total_time()`), for the fine-grid checker and for
    /// streaming setpoints. Segment `i` covers `[t_i, t_{i+1})`.
    ///
    /// Paper mode: `q` linear, `qd = v_i`, `qdd = 0` (junction accelerations
    /// are the checker's business, at the keypoints); at `t = total_time()`
    /// the machine is at rest: `(k_M, 0, 0)`. Smooth mode: the spline; at
    /// `t = total_time()`, `(k_M, 0, qdd(t_M))`.
    /// Error: [`TrajectoryError::Time`] for `t` outside the range or NaN.
    pub fn sample(&self, t: f64) -> Result<Sample, TrajectoryError> {
        let total = self.total_time();
        if !(t >= 0.0 && t <= total) {
            return Err(TrajectoryError::Time { time: t, total });
        }
        let m = self.n_segments();
        if t == total {
            let qdd = match self.mode {
                InterpolationMode::Paper => [0.0; NJ],
                InterpolationMode::Smooth => self.moments[m],
            };
            return Ok((self.keypoints[m], [0.0; NJ], qdd));
        }
        let mut i = 0;
        while i + 1 < m && t >= self.times[i + 1] {
            i += 1;
        }
        let u = ((t - self.times[i]) / self.intervals[i]).clamp(0.0, 1.0);
        Ok(match self.mode {
            InterpolationMode::Paper => {
                let (ka, kb) = (self.keypoints[i], self.keypoints[i + 1]);
                (
                    core::array::from_fn(|j| ka[j] + u * (kb[j] - ka[j])),
                    self.velocity(i),
                    [0.0; NJ],
                )
            }
            InterpolationMode::Smooth => self.spline_at(i, u),
        })
    }
}
