//! The transfer moves between the dump pose and a dig: a straight joint
//! move where that clears the ground, else two, lifted over it.
//!
//! A straight joint line from the dump pose down to an entry at the bottom
//! of a pit swings the bucket through the pit's rim: a demo run once had a
//! valid fifth plan whose move would have taken the heel 0.96 m into it,
//! and the cycle fell back on the last plan, digging next to nothing. An
//! operator would lift the bucket out of the pit before swinging, and lower
//! it in after. So when the straight move fails [`check_transfer`],
//! [`plan_transfer`] tries two moves through the pit end's pose with the
//! boom raised by each of [`BOOM_LIFTS`] in turn: a rotation of the whole
//! arm about the boom foot, which moves the bucket up out of the pit (or
//! down into it) with its shape unchanged. The first pair whose moves both
//! clear the ground wins; if none does, the straight move's error stands.
//! Each move starts and ends at rest.

use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{JointLimits, NJ};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::Trajectory;

use crate::clearance::check_transfer;
use crate::stream::motion::joint_move;

/// The boom joint's index.
const BOOM: usize = planner_core::params::joint::BOOM;

/// Boom raises tried over the pit end, rad, smallest first: at the
/// reference machine's reach of 6-8 m, 0.15 rad lifts the bucket by about
/// 1 m, 0.6 rad by about 4 m.
pub const BOOM_LIFTS: [f64; 4] = [0.15, 0.3, 0.45, 0.6];

/// Which end of a transfer move lies in or at the pit: the one the boom is
/// raised over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PitEnd {
    /// The move starts there (the dig's end, or a stop, to the dump pose).
    From,
    /// The move ends there (the dump pose to the entry).
    To,
}

impl PitEnd {
    /// The pose at this end, as the messages name it.
    pub fn pose(self) -> &'static str {
        match self {
            PitEnd::From => "starts from",
            PitEnd::To => "ends at",
        }
    }
}

/// A transfer move as streamed: one straight move, or two through a pose
/// lifted over the pit end.
#[derive(Debug, Clone)]
pub struct Transfer {
    /// The moves, in order: one or two.
    pub legs: Vec<Trajectory>,
    /// The boom raise of the pose between two moves, rad (None: one move).
    pub lift: Option<f64>,
}

/// What a transfer move is planned with.
pub struct TransferLimits<'a> {
    /// The arm, for the ground clearance.
    pub model: &'a Model,
    /// Joint ranges and velocity limits.
    pub limits: &'a [JointLimits; NJ],
    /// The pump-flow limit.
    pub linkage: &'a Linkage,
    /// Of each joint's velocity limit (`cycle.transfer_speed_fraction`).
    pub speed_fraction: f64,
}

impl TransferLimits<'_> {
    fn straight(&self, a: &[f64; NJ], b: &[f64; NJ]) -> Result<Trajectory, String> {
        joint_move(a, b, self.limits, self.linkage, self.speed_fraction).map_err(|e| e.to_string())
    }
}

/// `q` with the boom raised by `lift` rad (the sign that raises the tip at
/// `q`), or None if that leaves the boom's range.
fn raised(
    model: &Model,
    data: &mut Data,
    limits: &[JointLimits; NJ],
    q: &[f64; NJ],
    lift: f64,
) -> Option<[f64; NJ]> {
    let tip_z = |data: &mut Data, q: &[f64; NJ]| {
        planner_core::constraints::keypoint_geometry(model, data, q)
            .tip
            .z
    };
    let mut up = *q;
    up[BOOM] += 0.01;
    let sign = if tip_z(data, &up) >= tip_z(data, q) {
        1.0
    } else {
        -1.0
    };
    let mut v = *q;
    v[BOOM] += sign * lift;
    let l = &limits[BOOM];
    (v[BOOM] >= l.q_min && v[BOOM] <= l.q_max).then_some(v)
}

/// The move `from -> to` (called `what` in an error), checked against
/// `ground` (see the module doc).
pub fn plan_transfer(
    limits: &TransferLimits<'_>,
    data: &mut Data,
    ground: &DefaultTerrain,
    from: &[f64; NJ],
    to: &[f64; NJ],
    pit: PitEnd,
    what: &str,
) -> Result<Transfer, String> {
    let direct = limits.straight(from, to)?;
    let Err(cut) = check_transfer(limits.model, data, ground, what, &direct) else {
        return Ok(Transfer {
            legs: vec![direct],
            lift: None,
        });
    };
    let over = match pit {
        PitEnd::From => from,
        PitEnd::To => to,
    };
    // The error says what was tried: the largest lift checked against the
    // ground, else why none was.
    let mut checked = None;
    let mut unplanned = None;
    for lift in BOOM_LIFTS {
        let Some(via) = raised(limits.model, data, limits.limits, over, lift) else {
            break;
        };
        let (a, b) = match (limits.straight(from, &via), limits.straight(&via, to)) {
            (Ok(a), Ok(b)) => (a, b),
            (Err(e), _) | (_, Err(e)) => {
                unplanned = Some(e);
                continue;
            }
        };
        checked = Some(lift);
        let clear = |data: &mut Data, leg: &Trajectory| {
            check_transfer(limits.model, data, ground, what, leg).is_ok()
        };
        if clear(data, &a) && clear(data, &b) {
            return Ok(Transfer {
                legs: vec![a, b],
                lift: Some(lift),
            });
        }
    }
    let pose = pit.pose();
    Err(match (checked, unplanned) {
        (Some(lift), _) => format!(
            "{cut}; lifted over the pose it {pose} with the boom raised by up to {lift} rad, it cuts the ground too"
        ),
        (None, Some(e)) => format!("{cut}; no lifted move over the pose it {pose} could be planned: {e}"),
        (None, None) => format!(
            "{cut}; the boom has no room at the pose it {pose} to lift it over (its range ends within {} rad)",
            BOOM_LIFTS[0]
        ),
    })
}

/// Flat ground with a narrow heap halfway between the tips at `from` and
/// `to` (which must lie more than 0.3 m apart in r), `height` m above the tip at
/// `from`: the test ground of this module's and the cycle loop's tests.
#[cfg(test)]
pub(crate) fn spoil_heap(
    model: &Model,
    from: &[f64; NJ],
    to: &[f64; NJ],
    height: f64,
) -> DefaultTerrain {
    let mut data = Data::new(model);
    let mut tip = |q: &[f64; NJ]| {
        planner_core::constraints::keypoint_geometry(model, &mut data, q)
            .tip
            .rz()
    };
    let (from, to) = (tip(from), tip(to));
    assert!((from[0] - to[0]).abs() > 0.3, "{from:?} {to:?}");
    let r = 0.5 * (from[0] + to[0]);
    DefaultTerrain::new(&[
        [3.0, 0.0],
        [r - 0.05, 0.0],
        [r, from[1] + height],
        [r + 0.05, 0.0],
        [12.0, 0.0],
    ])
    .expect("heap")
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner_core::constraints::keypoint_geometry;

    /// What the moves are planned with, the dump pose and Exp I's entry.
    struct Setup {
        model: Model,
        limits: [JointLimits; NJ],
        linkage: Linkage,
        fraction: f64,
        dump: [f64; NJ],
        entry: [f64; NJ],
    }

    fn setup() -> Setup {
        let cfg = excavator_config::Config::load_default().expect("config/");
        let rt = cfg.runtime().expect("runtime.toml");
        let sc = cfg
            .scenario("exp1_constraint_satisfaction")
            .expect("scenario");
        Setup {
            model: Model::new(&cfg.machine).expect("model"),
            limits: cfg.machine.limits(),
            linkage: Linkage::new(&cfg.machine.hydraulics),
            fraction: rt.cycle.transfer_speed_fraction,
            dump: rt.cycle.dump_pose,
            entry: sc.params.initial_keypoints[0],
        }
    }

    impl Setup {
        fn limits(&self) -> TransferLimits<'_> {
            TransferLimits {
                model: &self.model,
                limits: &self.limits,
                linkage: &self.linkage,
                speed_fraction: self.fraction,
            }
        }

        /// Flat ground with a narrow heap halfway between the dump pose's
        /// tip and the entry's, `height` m above the dump pose's tip (6 m
        /// is more than any lift clears).
        fn heap(&self, height: f64) -> DefaultTerrain {
            spoil_heap(&self.model, &self.dump, &self.entry, height)
        }
    }

    /// Whether `leg` clears `ground` ([`check_transfer`]).
    fn clears(s: &Setup, ground: &DefaultTerrain, leg: &Trajectory) -> bool {
        let mut data = Data::new(&s.model);
        check_transfer(&s.model, &mut data, ground, "a leg", leg).is_ok()
    }

    fn ends(leg: &Trajectory) -> ([f64; NJ], [f64; NJ]) {
        let k = leg.keypoints();
        (k[0], k[k.len() - 1])
    }

    #[test]
    fn a_move_that_clears_the_ground_stays_one_straight_move() {
        let s = setup();
        let mut data = Data::new(&s.model);
        let flat = DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).expect("flat");
        let t = plan_transfer(
            &s.limits(),
            &mut data,
            &flat,
            &s.dump,
            &s.entry,
            PitEnd::To,
            "m",
        )
        .expect("clears");
        assert_eq!((t.legs.len(), t.lift), (1, None));
        assert_eq!(ends(&t.legs[0]), (s.dump, s.entry));
    }

    #[test]
    fn a_move_that_would_cut_a_pits_far_wall_is_lifted_over_its_pit_end() {
        let s = setup();
        // The entry (tip at r = 7.37 m on the floor, heel at 7.79 m) on the
        // floor of a pit whose far wall rises 2.5 m at r = 8.02 m: the
        // straight move swings the heel out to r = 8.06 m on its way down
        // from the dump pose (tip at 7.90 m, 2.90 m up) and into the wall.
        let pit =
            DefaultTerrain::new(&[[3.0, 0.0], [8.0, 0.0], [8.02, 2.5], [12.0, 2.5]]).expect("pit");
        let straight = s.limits().straight(&s.dump, &s.entry).expect("move");
        assert!(!clears(&s, &pit, &straight), "the wall must be in the way");
        for (from, to, end_in_pit) in [
            (s.dump, s.entry, PitEnd::To),
            (s.entry, s.dump, PitEnd::From),
        ] {
            let mut data = Data::new(&s.model);
            let t = plan_transfer(&s.limits(), &mut data, &pit, &from, &to, end_in_pit, "m")
                .expect("lifted over the wall");
            let lift = t.lift.expect("lifted");
            assert!(BOOM_LIFTS.contains(&lift));
            let [a, b] = <[Trajectory; 2]>::try_from(t.legs).expect("two legs");
            let (start, via) = ends(&a);
            let (via_b, end) = ends(&b);
            assert_eq!((start, via_b, end), (from, via, to));
            // The pose between them is the entry (the pit end) with the boom
            // raised, the bucket higher.
            let mut raised = s.entry;
            raised[BOOM] = via[BOOM];
            assert_eq!(via, raised);
            assert!(((via[BOOM] - s.entry[BOOM]).abs() - lift).abs() < 1e-12);
            let mut z = |q: &[f64; NJ]| keypoint_geometry(&s.model, &mut data, q).tip.z;
            assert!(z(&via) > z(&s.entry) + 0.5, "{via:?}");
            assert!(clears(&s, &pit, &a) && clears(&s, &pit, &b));
        }
    }

    #[test]
    fn a_move_that_cuts_the_ground_even_lifted_is_refused_with_the_straight_moves_cut() {
        let s = setup();
        let mut data = Data::new(&s.model);
        let tall = s.heap(6.0);
        let e = plan_transfer(
            &s.limits(),
            &mut data,
            &tall,
            &s.dump,
            &s.entry,
            PitEnd::To,
            "the move to the entry",
        )
        .expect_err("too tall to lift over");
        assert!(
            e.starts_with("the move to the entry would take the bucket "),
            "{e}"
        );
        assert!(
            e.ends_with("; lifted over the pose it ends at with the boom raised by up to 0.6 rad, it cuts the ground too"),
            "{e}"
        );
    }

    #[test]
    fn a_cut_with_no_room_to_lift_the_boom_says_so_not_that_a_lift_was_tried() {
        let s = setup();
        let mut data = Data::new(&s.model);
        let tall = s.heap(6.0);
        let mut entry = s.entry;
        entry[BOOM] = s.limits[BOOM].q_max - 0.01;
        let e = plan_transfer(
            &s.limits(),
            &mut data,
            &tall,
            &s.dump,
            &entry,
            PitEnd::To,
            "the move to the entry",
        )
        .expect_err("cuts the heap, and the boom is at its top");
        assert!(
            e.ends_with("; the boom has no room at the pose it ends at to lift it over (its range ends within 0.15 rad)"),
            "{e}"
        );
    }

    #[test]
    fn a_lift_beyond_the_booms_range_is_not_tried() {
        let s = setup();
        let mut data = Data::new(&s.model);
        let mut top = s.entry;
        top[BOOM] = s.limits[BOOM].q_max - 0.01;
        assert_eq!(raised(&s.model, &mut data, &s.limits, &top, 0.15), None);
        let mut bottom = s.entry;
        bottom[BOOM] = s.limits[BOOM].q_min;
        let up = raised(&s.model, &mut data, &s.limits, &bottom, 0.15).expect("in range");
        assert!(up[BOOM] > bottom[BOOM]);
    }
}
