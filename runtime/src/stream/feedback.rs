//! The runtime's view of the machine from the CAN feedback: per axis the
//! newest usable `AxisFeedback` turned back into joint angle and rate
//! (inverse of the setpoint conversion through the linkage), its age, the
//! fault bits of `ValveFeedback` and theirs, and the E2E status counts per
//! stream.

use can_io::{AxisFeedback, AxisStatus, E2eStatus, StreamStatus, Timestamp, ValveFeedback};
use hil_sim::actuator::Actuator;
use planner_core::params::NJ;

use crate::ipc::{e2e, E2E_COUNTERS, E2E_STREAMS};

/// Joint angle whose actuator position is `s` (stroke, m; swing: rad), by
/// bisection over the joint range `(lo, hi)`; `s(q)` is monotonic there.
/// Outside the reachable strokes the nearer range end is returned.
pub fn joint_from_position(act: &Actuator, range: (f64, f64), s: f64) -> f64 {
    let (mut lo, mut hi) = range;
    let s_lo = act.displacement(lo).s;
    let s_hi = act.displacement(hi).s;
    let increasing = s_hi >= s_lo;
    if !s.is_finite() {
        return lo;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        let sm = act.displacement(mid).s;
        if (sm < s) == increasing {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// One axis' newest feedback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisView {
    /// Joint angle, rad.
    pub q: f64,
    /// Joint rate, rad/s.
    pub qd: f64,
    /// Status bits of the AxisFeedback.
    pub status: AxisStatus,
    /// When the newest usable AxisFeedback arrived (None: never).
    pub at: Option<Timestamp>,
    /// Valve fault bits of the newest ValveFeedback.
    pub valve_faults: u8,
    /// When the newest usable ValveFeedback arrived (None: never). Its
    /// fault bits are only as fresh as this.
    pub valve_at: Option<Timestamp>,
}

/// The machine as the feedback shows it.
#[derive(Debug, Clone)]
pub struct FeedbackView {
    actuators: [Actuator; NJ],
    ranges: [(f64, f64); NJ],
    /// Per axis, joint order.
    pub axes: [AxisView; NJ],
    /// E2E counts: row = stream (axis feedback 0..3, valve feedback 4..7),
    /// columns as `StatusPayload::e2e`.
    pub e2e: [[u64; E2E_COUNTERS]; E2E_STREAMS],
}

impl FeedbackView {
    /// For the machine's `actuators` over its joint `ranges`.
    pub fn new(actuators: [Actuator; NJ], ranges: [(f64, f64); NJ]) -> Self {
        Self {
            actuators,
            ranges,
            axes: [AxisView {
                q: 0.0,
                qd: 0.0,
                status: AxisStatus::EMPTY,
                at: None,
                valve_faults: 0,
                valve_at: None,
            }; NJ],
            e2e: [[0; E2E_COUNTERS]; E2E_STREAMS],
        }
    }

    /// A usable AxisFeedback received at `at`.
    pub fn axis_feedback(&mut self, fb: &AxisFeedback, at: Timestamp) {
        let j = fb.axis as usize;
        if j >= NJ {
            return;
        }
        let s = f64::from(fb.position);
        let (q, qd) = if j == 0 {
            (s, f64::from(fb.velocity))
        } else {
            let q = joint_from_position(&self.actuators[j], self.ranges[j], s);
            let d = self.actuators[j].displacement(q);
            let qd = if d.ds_dq.abs() > 1e-9 {
                f64::from(fb.velocity) / d.ds_dq
            } else {
                0.0
            };
            (q, qd)
        };
        self.axes[j].q = q;
        self.axes[j].qd = qd;
        self.axes[j].status = fb.status;
        self.axes[j].at = Some(at);
    }

    /// A usable ValveFeedback received at `at`.
    pub fn valve_feedback(&mut self, vf: &ValveFeedback, at: Timestamp) {
        let j = vf.axis as usize;
        if j < NJ {
            self.axes[j].valve_faults = vf.faults.bits();
            self.axes[j].valve_at = Some(at);
        }
    }

    /// Counts one stream's status; returns how many E2E errors it is for the
    /// supervisor's threshold: a CRC error or a repeated frame 1, a wrong
    /// sequence its lost frames. Timeouts are not counted here: missing
    /// feedback is the feedback timeout's business (one stalled sender would
    /// otherwise count once per stream).
    pub fn count_e2e(&mut self, s: &StreamStatus) -> u32 {
        let row = match (s.instance.kind, s.instance.node) {
            (can_io::MessageKind::AxisFeedback, can_io::Node::Ecu(a)) => Some(a as usize),
            (can_io::MessageKind::ValveFeedback, can_io::Node::Ecu(a)) => Some(4 + a as usize),
            _ => None,
        };
        let Some(row) = row.filter(|&r| r < E2E_STREAMS) else {
            return 0;
        };
        let c = &mut self.e2e[row];
        match s.status {
            E2eStatus::Ok => c[e2e::OK] += 1,
            E2eStatus::Repeated | E2eStatus::OutOfOrder => c[e2e::REPEATED] += 1,
            E2eStatus::WrongSequence { lost } => {
                c[e2e::WRONG_SEQUENCE] += 1;
                c[e2e::LOST] += u64::from(lost);
            }
            E2eStatus::CrcError => c[e2e::CRC_ERROR] += 1,
            E2eStatus::Timeout => c[e2e::TIMEOUT] += 1,
            E2eStatus::NoNewData => c[e2e::NO_NEW_DATA] += 1,
        }
        match s.status {
            E2eStatus::CrcError | E2eStatus::Repeated | E2eStatus::OutOfOrder => 1,
            E2eStatus::WrongSequence { lost } => u32::from(lost),
            _ => 0,
        }
    }

    /// Joint angles, rad.
    pub fn q(&self) -> [f64; NJ] {
        core::array::from_fn(|j| self.axes[j].q)
    }

    /// Joint rates, rad/s.
    pub fn qd(&self) -> [f64; NJ] {
        core::array::from_fn(|j| self.axes[j].qd)
    }

    /// Age of the oldest axis' newest AxisFeedback at `now`, us (u64::MAX:
    /// an axis never reported), and that axis.
    pub fn oldest(&self, now: Timestamp) -> (usize, u64) {
        oldest_of(now, self.axes.iter().map(|a| a.at))
    }

    /// The same for the ValveFeedback.
    pub fn oldest_valve(&self, now: Timestamp) -> (usize, u64) {
        oldest_of(now, self.axes.iter().map(|a| a.valve_at))
    }

    /// Every axis has sent both its feedbacks at least once.
    pub fn all_reported(&self) -> bool {
        self.axes
            .iter()
            .all(|a| a.at.is_some() && a.valve_at.is_some())
    }
}

/// The oldest of the axes' arrival times `at` (joint order) at `now`: the
/// axis and the age, us (u64::MAX: never).
fn oldest_of(now: Timestamp, at: impl Iterator<Item = Option<Timestamp>>) -> (usize, u64) {
    let mut worst = (0, 0u64);
    for (j, t) in at.enumerate() {
        let age = t.map_or(u64::MAX, |t| now.0.saturating_sub(t.0));
        if age > worst.1 {
            worst = (j, age);
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use excavator_config::Config;
    use hil_sim::{Plant, PlantSettings};

    #[test]
    fn e2e_statuses_are_counted_and_weighted() {
        let acts = crate::onboard::actuators(&Config::load_default().unwrap());
        let mut v = FeedbackView::new(acts.0, acts.1);
        let st = |kind, status| StreamStatus {
            instance: can_io::Instance {
                kind,
                node: can_io::Node::Ecu(can_io::Axis::Stick),
            },
            status,
        };
        use can_io::MessageKind::{AxisFeedback as Af, ValveFeedback as Vf};
        assert_eq!(v.count_e2e(&st(Af, E2eStatus::Ok)), 0);
        assert_eq!(v.count_e2e(&st(Af, E2eStatus::CrcError)), 1);
        assert_eq!(v.count_e2e(&st(Vf, E2eStatus::Repeated)), 1);
        assert_eq!(
            v.count_e2e(&st(Vf, E2eStatus::WrongSequence { lost: 3 })),
            3
        );
        assert_eq!(v.count_e2e(&st(Af, E2eStatus::Timeout)), 0);
        assert_eq!(v.count_e2e(&st(Af, E2eStatus::NoNewData)), 0);
        assert_eq!(v.e2e[2][e2e::OK], 1);
        assert_eq!(v.e2e[2][e2e::CRC_ERROR], 1);
        assert_eq!(v.e2e[2][e2e::TIMEOUT], 1);
        assert_eq!(v.e2e[6][e2e::REPEATED], 1);
        assert_eq!(v.e2e[6][e2e::LOST], 3);
    }

    #[test]
    fn stroke_to_joint_inverts_the_linkage() {
        let cfg = Config::load_default().unwrap();
        let sc = cfg.scenario("exp3_soft_soil").unwrap();
        let plant = Plant::new(
            &cfg.machine,
            sc.params.soil,
            &sc.params.terrain,
            sc.params.initial_keypoints[0],
            PlantSettings::default(),
        )
        .unwrap();
        for j in 1..NJ {
            let act = plant.actuators()[j];
            let (lo, hi) = plant.ranges()[j];
            for i in 0..=20 {
                let q = lo + (hi - lo) * i as f64 / 20.0;
                let s = act.displacement(q).s;
                let back = joint_from_position(&act, (lo, hi), s);
                assert!((back - q).abs() < 1e-9, "joint {j}: {q} -> {s} -> {back}");
            }
        }
    }
}
