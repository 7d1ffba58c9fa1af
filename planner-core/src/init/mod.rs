//! The initial trajectory: a reachability map and a kinematic search
//! (the paper's initialisation, after Yang et al. 2019).
//!
//! * [`ik`]: analytic planar IK of the arm ([`planar_ik`]): tip `(r, z)` and
//!   heading angle -> `[swing, boom, stick, bucket]`.
//! * [`reach`]: [`ReachabilityMap`], a bit grid over `(r, z, heading)` built
//!   once from the model, with the reachable heading range per `(r, z)`.
//! * [`mod@search`]: [`search()`], which places the seven keypoints (a, b, c,
//!   rotation, d, two lift points) on the task's terrain and returns the
//!   first candidate that meets every constraint family of problem.md with
//!   the scenario's initial intervals.
//!
//! # Method
//!
//! A cut is a chord from the entry `a` (on the surface, in the dig zone)
//! back towards the machine to the exit `d` (on the surface), with b, c and
//! the rotation point at fixed fractions of the chord and fixed offsets
//! below it (a convex bowl, so the tip turns clockwise); fixed chord
//! lengths first, then, for a zone between two of them, the whole zone. The swept area is
//! linear in the offsets' common scale, so the scale that puts `W * area`
//! at the aimed volume is solved for directly. Headings run from inside the
//! entry cone (clockwise of `-n`) to an exit heading below the chord and
//! on to the lift cone, monotonically. The lift points sit just above the
//! exit, at the lowest height that clears tip, heel and pin; where that
//! needs more oil than the pump gives in one interval for every cut, a
//! second pass tries the lift poses that need the least oil from each exit
//! (`lift.rs`). Every keypoint
//! is pruned by the map and solved by the IK. Cheap checks come first (dig
//! zone, volume, depth, penetration, turn direction, joint limits, heel
//! depth, joint speed and pump flow per segment), then the torques on the
//! plan's own states ([`crate::constraints::summarize`]), then the
//! independent [`crate::checker::check`] (paper mode, pump flow on). The
//! candidates (shape x chord length x position x volume aim x entry heading
//! x exit heading, then the lift options) are tried in a fixed order with
//! fixed bounds ([`InitSettings`]).
//!
//! # Guarantees
//!
//! An `Ok` result passed the checker (with `verify`, the default) for the
//! given `Q`; the planning pipelines skip that run
//! ([`InitSettings::for_planning`]), since they check the SQP's plan
//! instead, and where the speed, pump and torque limits stopped every
//! candidate they search again at 1.6 x those limits, then at 2 x
//! ([`InitSettings::dynamic_relaxations`], the start's factor in
//! [`InitialTrajectory::relaxation`]) for the SQP to repair. An `Err` is [`InitError::InvalidInput`] (NaN, empty or
//! unordered input) or [`InitError::Unreachable`] naming the family that
//! stopped the candidate that got furthest. No panics, no heap; memory: the
//! map ([`ReachabilityMap::BYTES`], 18 KiB for the default map) and the
//! search's stack (a constraint workspace, a trajectory, model data and the
//! checker's, about 20 KB).

pub mod ik;
mod lift;
pub mod reach;
pub mod search;

pub use ik::{planar_ik, IkError, PlanarArm, PlanePose};
pub use reach::{DefaultReachabilityMap, HeadingRange, ReachabilityMap, HEADING_START};
pub use search::{search, InitError, InitSettings, InitialTrajectory, N_KEYPOINTS, RELAXED_PASSES};
