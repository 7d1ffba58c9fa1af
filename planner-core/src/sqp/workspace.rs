//! Everything a solve touches, allocated once by the caller.

use core::mem::size_of;

use super::hessian::QuasiNewton;
use super::rows::{HalfScratch, PassScratch, Slots};
use super::settings::{IterationRecord, MAX_HISTORY};
use crate::constraints::{Workspace, MAX_VARIABLES};
use crate::model::Model;
use crate::qp::{QpProblem, QpWorkspace};
use crate::trajectory::Trajectory;

/// QP rows of [`DefaultSqpWorkspace`]: the keypoint rows (about 40 for 7
/// keypoints) plus two per (family, segment, joint) group (velocity,
/// torque, pump flow and its three cylinder reversal rows, smooth-mode
/// joint limits: at most `(4 + 4 + 4 + 4)` groups per segment, 96 for 6
/// segments, 144 for the 9 of [`crate::params::MAX_KEYPOINTS`]).
/// The 7-keypoint scenarios use 228 rows in smooth mode and 180 in paper
/// mode with the pump-flow limit (180 and 132 without it); 10 keypoints
/// with every keypoint after the exit a lift keypoint need more than 336
/// and at most 352 (tested). 384 leaves 32 rows of margin over that.
pub const SQP_ROWS: usize = 384;

/// The workspace for up to [`crate::params::MAX_KEYPOINTS`] keypoints.
pub type DefaultSqpWorkspace = SqpWorkspace<SQP_ROWS>;

/// The SQP's memory for QPs of up to `M` rows (and
/// [`MAX_VARIABLES`] columns): the QP data and its interior-point workspace,
/// the constraint evaluator's scratch (twice: the second half of each pass
/// has its own, with its own gradient and Gauss-Newton matrix), two
/// trajectories (iterate and trial), the row map and the iteration
/// history. [`SqpWorkspace::BYTES`] is its exact size; nothing else is
/// allocated during a solve (the stack holds a few kilobytes).
///
/// It is large (about 0.7 MB for `M` = 384): on a host, build it once with
/// `Box::new(SqpWorkspace::new(&model))` and reuse it for every solve; warm
/// starts need the same workspace.
#[derive(Clone)]
pub struct SqpWorkspace<const M: usize> {
    pub(crate) qp: QpProblem<MAX_VARIABLES, M>,
    pub(crate) qp_ws: QpWorkspace<MAX_VARIABLES, M>,
    pub(crate) rows: Workspace,
    /// The second half of each pass ([`crate::fork::Fork`]).
    pub(crate) half: HalfScratch<MAX_VARIABLES>,
    pub(crate) traj: Option<Trajectory>,
    pub(crate) trial: Option<Trajectory>,
    pub(crate) slots: Slots,
    pub(crate) scratch: PassScratch<M>,
    pub(crate) history: heapless::Vec<IterationRecord, MAX_HISTORY>,
    /// Penalty at the end of the last solve (warm start).
    pub(crate) last_penalty: Option<f64>,
    /// Damped BFGS state.
    pub(crate) quasi: QuasiNewton,
}

impl<const M: usize> SqpWorkspace<M> {
    /// Exact size in bytes.
    pub const BYTES: usize = size_of::<Self>();

    /// A workspace for `model`.
    pub fn new(model: &Model) -> Self {
        Self {
            qp: QpProblem::zeroed(),
            qp_ws: QpWorkspace::new(),
            rows: Workspace::new(model),
            half: HalfScratch::new(model),
            traj: None,
            trial: None,
            slots: Slots::new(),
            scratch: PassScratch::new(),
            history: heapless::Vec::new(),
            last_penalty: None,
            quasi: QuasiNewton::new(),
        }
    }

    /// Per-iteration history of the last solve, oldest first.
    pub fn history(&self) -> &[IterationRecord] {
        &self.history
    }

    /// Forgets the warm start (QP point and penalty).
    pub fn clear_warm_start(&mut self) {
        self.qp_ws.clear_warm_start();
        self.last_penalty = None;
    }

    /// Whether a previous solve left a warm start.
    pub fn has_warm_start(&self) -> bool {
        self.last_penalty.is_some()
    }
}

impl<const M: usize> core::fmt::Debug for SqpWorkspace<M> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SqpWorkspace")
            .field("bytes", &Self::BYTES)
            .field("rows", &self.slots.len)
            .field("history", &self.history.len())
            .field("warm_start", &self.last_penalty.is_some())
            .finish()
    }
}
