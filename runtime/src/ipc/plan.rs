//! `PlanPayload`: one finished plan on `excavator/plan`.

use iceoryx2::prelude::ZeroCopySend;

/// Most keypoints a plan carries.
pub const MAX_KEYPOINTS: usize = 10;
/// Most intervals (one fewer than keypoints).
pub const MAX_INTERVALS: usize = MAX_KEYPOINTS - 1;
/// Most tip-path / torque samples.
pub const MAX_PATH_SAMPLES: usize = 640;

/// `PlanPayload::mode`: how keypoints are interpolated.
pub mod mode {
    /// The paper's interpolation.
    pub const PAPER: u8 = 0;
    /// The smooth interpolation.
    pub const SMOOTH: u8 = 1;
}

/// `PlanPayload::status`: how the solver finished.
pub mod status {
    /// Converged within tolerances.
    pub const SOLVED: u8 = 0;
    /// Stopped at the iteration limit.
    pub const MAX_ITERATIONS: u8 = 1;
    /// Stopped at the time budget.
    pub const TIME_LIMIT: u8 = 2;
    /// The problem is infeasible.
    pub const INFEASIBLE: u8 = 3;
    /// Numerical failure.
    pub const NUMERICAL_ERROR: u8 = 4;
    /// Not produced by the solver (initial guess, demo data).
    pub const NOT_SOLVED: u8 = 5;
}

/// A plan as it travels through shared memory. Layout (byte offset, type,
/// unit) is documented per field and pinned by compile-time assertions below;
/// size 31 192 bytes, alignment 8. Unused tail entries of the arrays are zero.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("excavator::PlanPayload")]
pub struct PlanPayload {
    /// @0 u64: publisher's sequence number, +1 per published plan.
    pub sequence: u64,
    /// @8 u32: dig cycle this plan is for.
    pub cycle: u32,
    /// @12 u8: interpolation mode, [`mode`].
    pub mode: u8,
    /// @13 u8: solver status, [`status`].
    pub status: u8,
    /// @14 u8: 1 when the checker found every constraint satisfied, else 0.
    pub feasible: u8,
    /// @15 u8: padding, zero.
    pub _pad0: u8,
    /// @16 u32: valid rows of `keypoints` (<= 10).
    pub n_keypoints: u32,
    /// @20 u32: valid entries of `intervals` (<= 9).
    pub n_intervals: u32,
    /// @24 u32: valid rows of `tip_path` and `torques` (<= 640).
    pub n_tip_path: u32,
    /// @28 u32: padding, zero.
    pub _pad1: u32,
    /// @32 [[f64; 4]; 10]: joint keypoints (swing, boom, arm, bucket), rad.
    pub keypoints: [[f64; 4]; MAX_KEYPOINTS],
    /// @352 [f64; 9]: time between consecutive keypoints, s.
    pub intervals: [f64; MAX_INTERVALS],
    /// @424 [[f64; 2]; 640]: bucket tip path (r, z), m, at `n_tip_path`
    /// samples evenly spaced in time (sample `i` at
    /// `total_time * i / (n_tip_path - 1)`); NaN at a sample outside the
    /// joint range.
    pub tip_path: [[f64; 2]; MAX_PATH_SAMPLES],
    /// @10664 [[f64; 4]; 640]: joint torques at the tip-path samples, N m;
    /// NaN where they cannot be evaluated (outside the joint range).
    pub torques: [[f64; 4]; MAX_PATH_SAMPLES],
    /// @31144 f64: integrated squared torque, N^2 m^2 s.
    pub torque_cost: f64,
    /// @31152 f64: duration of the plan, s.
    pub total_time: f64,
    /// @31160 f64: volume swept by the bucket, m^3.
    pub swept_volume: f64,
    /// @31168 u32: solver iterations.
    pub iterations: u32,
    /// @31172 u32: padding, zero.
    pub _pad2: u32,
    /// @31176 u64: solver wall time, us.
    pub solve_time_us: u64,
    /// @31184 f64: the solver's largest constraint-row violation in units
    /// of the checker's tolerance for the row's family (dimensionless; the
    /// solver counts the plan as meeting its constraints at or below
    /// `SqpSettings::feasibility_fraction`, 0.5). Not the checker's verdict,
    /// which is `feasible`: a feasible plan may carry a small non-zero value.
    pub max_violation: f64,
}

impl Default for PlanPayload {
    fn default() -> Self {
        Self {
            sequence: 0,
            cycle: 0,
            mode: mode::PAPER,
            status: status::NOT_SOLVED,
            feasible: 0,
            _pad0: 0,
            n_keypoints: 0,
            n_intervals: 0,
            n_tip_path: 0,
            _pad1: 0,
            keypoints: [[0.0; 4]; MAX_KEYPOINTS],
            intervals: [0.0; MAX_INTERVALS],
            tip_path: [[0.0; 2]; MAX_PATH_SAMPLES],
            torques: [[0.0; 4]; MAX_PATH_SAMPLES],
            torque_cost: 0.0,
            total_time: 0.0,
            swept_volume: 0.0,
            iterations: 0,
            _pad2: 0,
            solve_time_us: 0,
            max_violation: 0.0,
        }
    }
}

impl super::Topic for PlanPayload {
    fn service(names: &super::ServiceNames) -> &str {
        &names.plan
    }
    fn sequence(&self) -> u64 {
        self.sequence
    }
}

const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<PlanPayload>() == 31_192);
    assert!(align_of::<PlanPayload>() == 8);
    assert!(offset_of!(PlanPayload, sequence) == 0);
    assert!(offset_of!(PlanPayload, cycle) == 8);
    assert!(offset_of!(PlanPayload, mode) == 12);
    assert!(offset_of!(PlanPayload, status) == 13);
    assert!(offset_of!(PlanPayload, feasible) == 14);
    assert!(offset_of!(PlanPayload, _pad0) == 15);
    assert!(offset_of!(PlanPayload, n_keypoints) == 16);
    assert!(offset_of!(PlanPayload, n_intervals) == 20);
    assert!(offset_of!(PlanPayload, n_tip_path) == 24);
    assert!(offset_of!(PlanPayload, _pad1) == 28);
    assert!(offset_of!(PlanPayload, keypoints) == 32);
    assert!(offset_of!(PlanPayload, intervals) == 352);
    assert!(offset_of!(PlanPayload, tip_path) == 424);
    assert!(offset_of!(PlanPayload, torques) == 10_664);
    assert!(offset_of!(PlanPayload, torque_cost) == 31_144);
    assert!(offset_of!(PlanPayload, total_time) == 31_152);
    assert!(offset_of!(PlanPayload, swept_volume) == 31_160);
    assert!(offset_of!(PlanPayload, iterations) == 31_168);
    assert!(offset_of!(PlanPayload, _pad2) == 31_172);
    assert!(offset_of!(PlanPayload, solve_time_us) == 31_176);
    assert!(offset_of!(PlanPayload, max_violation) == 31_184);
};
