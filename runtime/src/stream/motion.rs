//! What the streaming thread executes: a [`Motion`] is a short sequence of
//! trajectory segments (return to the entry, dig, settle, move to the dump
//! pose, dwell), each a planner-core [`Trajectory`] sampled at the
//! streaming rate, plus the ground the motion runs over (for the soil
//! force in the feed-forward torque). Fixed size, `Copy`-free but plain data: it moves
//! through the lock-free hand-over queue by value, no heap.
//!
//! Also here: joint-space transfer moves within the velocity and pump-flow
//! limits, and the controlled stop ([`StopRamp`]) that decelerates every
//! joint within its limit and then holds.

use planner_core::linkage::Linkage;
use planner_core::params::{JointLimits, NJ};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{InterpolationMode, Sample, Trajectory, TrajectoryError};

/// Most segments per motion: a cycle's is the move to the entry, a
/// settle, the dig, a settle, the move to the dump pose and the dwell, and
/// each move can be two when it is lifted over the ground
/// ([`crate::transfer`]).
pub const MAX_SEGMENTS: usize = 8;

/// What a segment is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentKind {
    /// Joint-space move to the dig's entry pose.
    ToEntry,
    /// The planned dig of a cycle.
    Dig,
    /// Standing still after the dig.
    Settle,
    /// Joint-space move to the dump pose.
    ToDump,
    /// Standing at the dump pose.
    Dwell,
    /// Out of the ground after a stop in a dig: back along the cut.
    Retreat,
}

impl SegmentKind {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            SegmentKind::ToEntry => "to-entry",
            SegmentKind::Dig => "dig",
            SegmentKind::Settle => "settle",
            SegmentKind::ToDump => "to-dump",
            SegmentKind::Dwell => "dwell",
            SegmentKind::Retreat => "retreat",
        }
    }
}

/// One segment: a trajectory played forwards, or backwards from a time
/// on it to its start (the way back along a cut).
#[derive(Debug, Clone)]
pub struct Segment {
    /// Purpose.
    pub kind: SegmentKind,
    /// The path in time.
    pub trajectory: Trajectory,
    /// `Some(t)`: played from `t` (s on `trajectory`) back to 0.
    backwards_from: Option<f64>,
}

impl Segment {
    /// `trajectory` from start to end.
    pub fn forward(kind: SegmentKind, trajectory: Trajectory) -> Self {
        Self {
            kind,
            trajectory,
            backwards_from: None,
        }
    }

    /// `trajectory` from `from_s` (clamped to its span) back to its start,
    /// at the same speed: every pose it passes, it passed before.
    pub fn backwards(kind: SegmentKind, trajectory: Trajectory, from_s: f64) -> Self {
        let from_s = if from_s.is_finite() {
            from_s.clamp(0.0, trajectory.total_time())
        } else {
            0.0
        };
        Self {
            kind,
            trajectory,
            backwards_from: Some(from_s),
        }
    }

    /// Duration, s.
    pub fn duration(&self) -> f64 {
        self.backwards_from
            .unwrap_or_else(|| self.trajectory.total_time())
    }

    /// Pose, velocity and acceleration `t` s into the segment.
    pub fn sample(&self, t: f64) -> Result<Sample, TrajectoryError> {
        match self.backwards_from {
            None => self.trajectory.sample(t),
            Some(from) => {
                // Time reversed: the velocity changes sign, the acceleration does not.
                let (q, qd, qdd) = self.trajectory.sample((from - t).max(0.0))?;
                Ok((q, qd.map(|v| -v), qdd))
            }
        }
    }

    /// First pose, rad.
    pub fn first(&self) -> [f64; NJ] {
        match self.backwards_from {
            None => self.trajectory.keypoints()[0],
            Some(from) => self
                .trajectory
                .sample(from)
                .map_or(self.trajectory.keypoints()[0], |(q, _, _)| q),
        }
    }

    /// Last pose, rad.
    pub fn last(&self) -> [f64; NJ] {
        match self.backwards_from {
            None => self.trajectory.keypoints()[self.trajectory.n_keypoints() - 1],
            Some(_) => self.trajectory.keypoints()[0],
        }
    }
}

/// A sequence of segments for one dig cycle.
#[derive(Debug, Clone)]
pub struct Motion {
    /// Identifier (increasing).
    pub id: u64,
    /// Dig cycle.
    pub cycle: u32,
    /// Segments in order.
    pub segments: heapless::Vec<Segment, MAX_SEGMENTS>,
    /// The ground the motion runs over, m: the streaming thread's
    /// feed-forward torque includes the soil force on the bucket below it.
    /// A cycle's own plan: the terrain it was planned on (the runtime's
    /// current one); a fallback (the last valid plan run again) and the
    /// moves after a stop: the runtime's current terrain.
    pub terrain: DefaultTerrain,
}

impl Motion {
    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(Segment::duration).sum()
    }

    /// First pose, rad.
    pub fn start(&self) -> Option<[f64; NJ]> {
        self.segments.first().map(Segment::first)
    }
}

/// Why a motion could not be built.
#[derive(Debug, Clone, PartialEq)]
pub enum MotionError {
    /// A trajectory was refused.
    Trajectory(TrajectoryError),
    /// More than [`MAX_SEGMENTS`] segments.
    TooManySegments,
    /// A segment does not start where the previous one ended.
    Discontinuous {
        /// Index of the segment.
        segment: usize,
        /// Largest joint gap, rad.
        gap: f64,
    },
    /// A pose outside the joint range.
    OutOfRange {
        /// Joint.
        joint: usize,
        /// Value, rad.
        value: f64,
    },
}

impl core::fmt::Display for MotionError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MotionError::Trajectory(e) => write!(f, "trajectory: {e}"),
            MotionError::TooManySegments => write!(f, "more than {MAX_SEGMENTS} segments"),
            MotionError::Discontinuous { segment, gap } => {
                write!(
                    f,
                    "segment {segment} starts {gap:.4} rad from the previous end"
                )
            }
            MotionError::OutOfRange { joint, value } => {
                write!(f, "joint {joint} pose {value} rad is outside its range")
            }
        }
    }
}

/// Duration of the transfer move from `a` to `b` (a two-keypoint smooth
/// trajectory, zero end velocities), s, at least 0.2 s: its peak joint speed
/// `1.5 |dq| / T` stays within `fraction` of every joint's limit, and its
/// peak pump flow within `fraction` of `linkage.pump_flow_max`. The pump
/// bound matters when boom, stick and bucket move together: each within its
/// own speed limit, their flows add up beyond what the pump delivers, the
/// cylinders lag the setpoints and the supervisor holds on the tracking
/// error (a to-entry move did, at 300 mm).
pub fn move_duration(
    a: &[f64; NJ],
    b: &[f64; NJ],
    limits: &[JointLimits; NJ],
    linkage: &Linkage,
    fraction: f64,
) -> f64 {
    let mut t: f64 = 0.2;
    for j in 0..NJ {
        let v = fraction * limits[j].velocity_max;
        if v > 0.0 {
            t = t.max(1.5 * (b[j] - a[j]).abs() / v);
        }
    }
    // The flow along a fixed path scales with 1 / T: stretch the move by
    // the ratio of its peak flow to the allowed one.
    let allowed = fraction * linkage.pump_flow_max;
    match peak_pump_flow(a, b, t, linkage) {
        Some(peak) if allowed > 0.0 && peak > allowed => t * peak / allowed,
        _ => t,
    }
}

/// Samples per transfer move for its peak pump flow.
const FLOW_SAMPLES: usize = 64;

/// Largest pump flow of the transfer move `a -> b` of duration `t`, m^3/s.
fn peak_pump_flow(a: &[f64; NJ], b: &[f64; NJ], t: f64, linkage: &Linkage) -> Option<f64> {
    let tr = Trajectory::new(InterpolationMode::Smooth, 8, &[*a, *b], &[t]).ok()?;
    let mut peak: f64 = 0.0;
    for i in 0..=FLOW_SAMPLES {
        let (q, qd, _) = tr.sample(t * i as f64 / FLOW_SAMPLES as f64).ok()?;
        peak = peak.max(linkage.pump_flow(&q, &qd).total);
    }
    Some(peak)
}

/// A joint-space move `a -> b` within `fraction` of the velocity limits and
/// of the pump flow ([`move_duration`]).
pub fn joint_move(
    a: &[f64; NJ],
    b: &[f64; NJ],
    limits: &[JointLimits; NJ],
    linkage: &Linkage,
    fraction: f64,
) -> Result<Trajectory, MotionError> {
    for (j, l) in limits.iter().enumerate() {
        for v in [a[j], b[j]] {
            if !(v >= l.q_min - 1e-9 && v <= l.q_max + 1e-9) {
                return Err(MotionError::OutOfRange { joint: j, value: v });
            }
        }
    }
    let t = move_duration(a, b, limits, linkage, fraction);
    Trajectory::new(InterpolationMode::Smooth, 8, &[*a, *b], &[t]).map_err(MotionError::Trajectory)
}

/// Standing still at `q` for `seconds`.
pub fn dwell(q: &[f64; NJ], seconds: f64) -> Result<Trajectory, MotionError> {
    Trajectory::new(
        InterpolationMode::Smooth,
        1,
        &[*q, *q],
        &[seconds.max(1e-3)],
    )
    .map_err(MotionError::Trajectory)
}

/// Builds a motion, checking continuity (1 mrad) between segments.
pub fn motion(
    id: u64,
    cycle: u32,
    terrain: DefaultTerrain,
    segments: impl IntoIterator<Item = Segment>,
) -> Result<Motion, MotionError> {
    let mut v: heapless::Vec<Segment, MAX_SEGMENTS> = heapless::Vec::new();
    for s in segments {
        if let Some(prev) = v.last() {
            let end = prev.last();
            let start = s.first();
            let gap = (0..NJ)
                .map(|j| (end[j] - start[j]).abs())
                .fold(0.0, f64::max);
            if gap > 1e-3 {
                return Err(MotionError::Discontinuous {
                    segment: v.len(),
                    gap,
                });
            }
        }
        v.push(s).map_err(|_| MotionError::TooManySegments)?;
    }
    Ok(Motion {
        id,
        cycle,
        segments: v,
        terrain,
    })
}

/// Controlled stop: from the current setpoint `(q, qd)` every joint
/// decelerates at its rate until it stands, then holds.
///
/// Where that rate would carry a joint past the end of its range, it
/// decelerates at `v^2 / (2 d)` instead (`d`: what is left of the range in
/// the direction of motion), the least deceleration that stops it at the
/// end; a joint at the end of its range gets velocity 0. The setpoint stays
/// physically consistent: the position moves as the velocity says (clamping
/// the position alone pinned it within a period while the velocity ramped
/// down for a second, and the ramp did not end).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopRamp {
    /// Setpoint position, rad.
    pub q: [f64; NJ],
    /// Setpoint velocity, rad/s.
    pub qd: [f64; NJ],
    decel: [f64; NJ],
}

impl StopRamp {
    /// Starts at `(q, qd)` with decelerations `decel` (rad/s^2).
    pub fn new(q: [f64; NJ], qd: [f64; NJ], decel: [f64; NJ]) -> Self {
        Self { q, qd, decel }
    }

    /// Whether every joint has come to rest.
    pub fn stands(&self) -> bool {
        self.qd.iter().all(|&v| v == 0.0)
    }

    /// Advances by `dt`; returns the acceleration used per joint (rad/s^2).
    pub fn step(&mut self, dt: f64, limits: &[JointLimits; NJ]) -> [f64; NJ] {
        let mut a = [0.0; NJ];
        for j in 0..NJ {
            let (lo, hi) = (limits[j].q_min, limits[j].q_max);
            let (q0, v0) = (self.q[j], self.qd[j]);
            // Range left in the direction of motion.
            let left = if v0 > 0.0 { hi - q0 } else { q0 - lo };
            let mut v1 = if v0 == 0.0 || left <= 0.0 {
                0.0
            } else {
                let decel = self.decel[j].max(v0 * v0 / (2.0 * left));
                let dv = (decel * dt).min(v0.abs());
                v0 - dv * v0.signum()
            };
            let q1 = (q0 + 0.5 * (v0 + v1) * dt).clamp(lo, hi);
            if (v1 > 0.0 && q1 >= hi) || (v1 < 0.0 && q1 <= lo) {
                v1 = 0.0;
            }
            a[j] = (v1 - v0) / dt;
            self.q[j] = q1;
            self.qd[j] = v1;
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use excavator_config::Config;

    fn limits() -> [JointLimits; NJ] {
        Config::load_default().unwrap().machine.limits()
    }

    fn linkage() -> Linkage {
        Linkage::new(&Config::load_default().unwrap().machine.hydraulics)
    }

    #[test]
    fn a_segment_played_backwards_passes_the_same_poses_in_reverse() {
        let kp = [
            [0.0, 0.3, -1.4, -2.3],
            [0.1, 0.5, -1.2, -2.0],
            [0.2, 0.4, -1.0, -1.6],
        ];
        let tr = Trajectory::new(InterpolationMode::Smooth, 8, &kp, &[1.5, 2.0]).unwrap();
        let back = Segment::backwards(SegmentKind::Retreat, tr.clone(), 2.2);
        assert_eq!(back.duration(), 2.2);
        assert_eq!(back.first(), tr.sample(2.2).unwrap().0);
        assert_eq!(back.last(), kp[0]);
        for i in 0..=22 {
            let t = 0.1 * i as f64;
            let (q, qd, qdd) = back.sample(t).unwrap();
            let (fq, fqd, fqdd) = tr.sample((2.2 - t).max(0.0)).unwrap();
            assert_eq!(q, fq, "t = {t}");
            assert_eq!(qd, fqd.map(|v| -v), "t = {t}");
            assert_eq!(qdd, fqdd, "t = {t}");
        }
        // Past the end, or not a time: clamped, never a panic.
        let long = Segment::backwards(SegmentKind::Retreat, tr.clone(), 99.0);
        assert_eq!(long.duration(), tr.total_time());
        let nan = Segment::backwards(SegmentKind::Retreat, tr.clone(), f64::NAN);
        assert_eq!((nan.duration(), nan.first()), (0.0, kp[0]));
        // Forwards is the trajectory itself.
        let fwd = Segment::forward(SegmentKind::Dig, tr.clone());
        assert_eq!(fwd.duration(), tr.total_time());
        assert_eq!((fwd.first(), fwd.last()), (kp[0], kp[2]));
    }

    #[test]
    fn joint_move_stays_within_the_velocity_fraction() {
        let l = limits();
        let a = [0.0, 0.3, -1.4, -2.3];
        let b = [1.2, 0.45, -1.2, -2.2];
        let tr = joint_move(&a, &b, &l, &linkage(), 0.4).unwrap();
        let n = 2000;
        for i in 0..=n {
            let t = tr.total_time() * i as f64 / n as f64;
            let (_, qd, _) = tr.sample(t).unwrap();
            for j in 0..NJ {
                assert!(
                    qd[j].abs() <= 0.4 * l[j].velocity_max * (1.0 + 1e-9),
                    "joint {j} at {t}: {}",
                    qd[j]
                );
            }
        }
        let (q_end, qd_end, _) = tr.sample(tr.total_time()).unwrap();
        assert_eq!(q_end, b);
        assert_eq!(qd_end, [0.0; NJ]);
        assert!(matches!(
            joint_move(&a, &[9.0, 0.0, -1.0, 0.0], &l, &linkage(), 0.4),
            Err(MotionError::OutOfRange { joint: 0, .. })
        ));
    }

    #[test]
    fn joint_move_of_three_cylinders_stays_within_the_pump_fraction() {
        // Boom, stick and bucket together: each alone within half its
        // speed limit, together beyond half the pump.
        let (l, k) = (limits(), linkage());
        let a = [0.0, 0.1, -2.2, -2.2];
        let b = [0.0, 0.9, -0.8, -0.4];
        let tr = joint_move(&a, &b, &l, &k, 0.5).unwrap();
        let by_speed = {
            let mut t: f64 = 0.2;
            for j in 0..NJ {
                t = t.max(1.5 * (b[j] - a[j]).abs() / (0.5 * l[j].velocity_max));
            }
            t
        };
        assert!(
            tr.total_time() > by_speed * 1.05,
            "the pump did not lengthen the move: {} s vs {by_speed} s",
            tr.total_time()
        );
        let n = 2000;
        let mut peak: f64 = 0.0;
        for i in 0..=n {
            let t = tr.total_time() * i as f64 / n as f64;
            let (q, qd, _) = tr.sample(t).unwrap();
            peak = peak.max(k.pump_flow(&q, &qd).total);
        }
        assert!(
            peak <= 0.5 * k.pump_flow_max * 1.01,
            "peak flow {peak} vs {}",
            0.5 * k.pump_flow_max
        );
    }

    #[test]
    fn motion_segments_must_connect() {
        let l = limits();
        let a = [0.0, 0.3, -1.4, -2.3];
        let b = [0.5, 0.3, -1.4, -2.3];
        let terrain = DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).unwrap();
        let ok = motion(
            1,
            0,
            terrain,
            [
                Segment::forward(
                    SegmentKind::ToDump,
                    joint_move(&a, &b, &l, &linkage(), 0.5).unwrap(),
                ),
                Segment::forward(SegmentKind::Dwell, dwell(&b, 0.5).unwrap()),
            ],
        )
        .unwrap();
        assert!((ok.duration() - (move_duration(&a, &b, &l, &linkage(), 0.5) + 0.5)).abs() < 1e-12);
        let bad = motion(
            2,
            0,
            terrain,
            [
                Segment::forward(
                    SegmentKind::ToDump,
                    joint_move(&a, &b, &l, &linkage(), 0.5).unwrap(),
                ),
                Segment::forward(SegmentKind::Dwell, dwell(&a, 0.5).unwrap()),
            ],
        );
        assert!(matches!(
            bad,
            Err(MotionError::Discontinuous { segment: 1, .. })
        ));
    }

    #[test]
    fn controlled_stop_decelerates_within_limits_then_holds() {
        let l = limits();
        let mut r = StopRamp::new([0.0, 0.3, -1.4, -2.0], [0.3, -0.5, 0.0, 0.785], [1.0; NJ]);
        let dt = 0.01;
        let mut steps = 0;
        let mut prev = r.qd;
        while r.qd.iter().any(|v| *v != 0.0) {
            let a = r.step(dt, &l);
            for j in 0..NJ {
                assert!(a[j].abs() <= 1.0 + 1e-9);
                assert!(r.qd[j].abs() <= prev[j].abs() + 1e-12, "speed grew");
                assert!(r.qd[j].abs() <= l[j].velocity_max);
            }
            prev = r.qd;
            steps += 1;
            assert!(steps < 1000);
        }
        // 0.785 rad/s at 1 rad/s^2: 0.785 s.
        assert!((steps as f64 * dt - 0.79).abs() < 0.011, "{steps}");
        let q = r.q;
        r.step(dt, &l);
        assert_eq!(r.q, q, "holds once stopped");
        // Bucket moved v^2 / 2a = 0.308 rad.
        assert!(
            (q[3] - (-2.0 + 0.785f64.powi(2) / 2.0)).abs() < 0.01,
            "{}",
            q[3]
        );
    }

    #[test]
    fn a_stop_near_the_end_of_a_joints_range_stops_at_the_end() {
        let l = limits();
        let dt = 0.01;
        // The boom at 0.7 rad/s, 0.05 rad short of its upper end: at 1 rad/s^2
        // it would need 0.245 rad. The stick moves away from its end and
        // stops at its own rate; the bucket starts exactly at its lower end,
        // moving towards it.
        let q0 = [0.0, l[1].q_max - 0.05, l[2].q_max - 0.01, l[3].q_min];
        let v0 = [0.0, 0.7, -0.3, -0.4];
        let mut r = StopRamp::new(q0, v0, [1.0; NJ]);
        let needed = 0.7f64.powi(2) / (2.0 * 0.05);
        let mut steps = 0;
        while !r.stands() {
            let (q, qd) = (r.q, r.qd);
            let a = r.step(dt, &l);
            for j in 0..NJ {
                let (lo, hi) = (l[j].q_min, l[j].q_max);
                assert!(r.q[j] >= lo && r.q[j] <= hi, "joint {j} left its range");
                assert!(r.qd[j].abs() <= qd[j].abs(), "joint {j}: speed grew");
                assert!(
                    r.qd[j] == 0.0 || r.qd[j].signum() == qd[j].signum(),
                    "joint {j} reversed"
                );
                assert!((a[j] - (r.qd[j] - qd[j]) / dt).abs() < 1e-9);
                // The position moves as the commanded velocity says ...
                let dq = 0.5 * (qd[j] + r.qd[j]) * dt;
                let at_end = r.q[j] == lo || r.q[j] == hi;
                assert!(
                    (r.q[j] - q[j] - dq).abs() < 1e-12 || (at_end && r.qd[j] == 0.0),
                    "joint {j}: moved {} rad, the velocity says {dq}",
                    r.q[j] - q[j]
                );
                // ... and the velocity is 0 at the end of the range.
                if at_end && q[j] == r.q[j] {
                    assert_eq!(r.qd[j], 0.0, "joint {j} commands speed at its end");
                }
            }
            // The boom decelerates at the least rate that stops it at its end.
            if r.qd[1] > 0.0 {
                assert!(
                    (-a[1] - needed).abs() < 1e-6 * needed,
                    "boom deceleration {} vs {needed}",
                    -a[1]
                );
            } else {
                assert!(-a[1] <= needed * (1.0 + 1e-9), "boom {}", -a[1]);
            }
            assert!(a[2].abs() <= 1.0 + 1e-9, "stick {}", a[2]);
            steps += 1;
            assert!(steps <= 35, "not at rest after {steps} steps: {:?}", r.qd);
        }
        // 0.7 rad/s at 4.9 rad/s^2: 15 periods; the stick's 0.3 rad/s at its
        // own 1 rad/s^2: 30.
        assert!((29..=31).contains(&steps), "{steps}");
        assert_eq!(r.q[1], l[1].q_max, "the boom stops at its end");
        assert_eq!(r.q[3], l[3].q_min, "the bucket stays at its end");
        assert!(
            (r.q[2] - (q0[2] - 0.3f64.powi(2) / 2.0)).abs() < 0.01,
            "{}",
            r.q[2]
        );
    }
}
