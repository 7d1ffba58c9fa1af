//! `StatePayload`: the streamed setpoint and feedback on `excavator/state`.

use iceoryx2::prelude::ZeroCopySend;

/// `StatePayload::supervisor_state`: the safety supervisor's state.
pub mod supervisor {
    /// Starting up, no plan yet.
    pub const INIT: u8 = 0;
    /// Plan and feedback present, not moving.
    pub const READY: u8 = 1;
    /// Streaming a plan.
    pub const ACTIVE: u8 = 2;
    /// Controlled stop done, holding position.
    pub const HOLD: u8 = 3;
    /// A fault latched; needs recovery.
    pub const FAULT: u8 = 4;
    /// Emergency stop.
    pub const ESTOP: u8 = 5;
    /// Names indexed by the state value.
    pub const NAMES: [&str; 6] = ["init", "ready", "active", "hold", "fault", "estop"];
}

/// One streaming period's setpoint and feedback; size 200 bytes, alignment 8.
/// Joint order in every `[f64; 4]`: swing, boom, arm, bucket.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("excavator::StatePayload")]
pub struct StatePayload {
    /// @0 u64: publisher's sequence number, +1 per sample.
    pub sequence: u64,
    /// @8 f64: time since the loop started, s.
    pub time_s: f64,
    /// @16 u8: supervisor state, [`supervisor`].
    pub supervisor_state: u8,
    /// @17 [u8; 7]: padding, zero.
    pub _pad0: [u8; 7],
    /// @24 [f64; 4]: joint position setpoint, rad.
    pub setpoint_q: [f64; 4],
    /// @56 [f64; 4]: joint velocity setpoint, rad/s.
    pub setpoint_qd: [f64; 4],
    /// @88 [f64; 4]: joint torque feed-forward, N m.
    pub setpoint_tau: [f64; 4],
    /// @120 [f64; 4]: measured joint position, rad.
    pub feedback_q: [f64; 4],
    /// @152 [f64; 4]: measured joint velocity, rad/s.
    pub feedback_qd: [f64; 4],
    /// @184 u64: age of the stalest axis' latest AxisFeedback frame, us
    /// ([`Self::FEEDBACK_AGE_NEVER`] while an axis has never reported):
    /// the figure the feedback timeout acts on, not the newest frame's age.
    pub feedback_age_us: u64,
    /// @192 f64: bucket-tip distance between plan and feedback, m.
    pub tracking_error: f64,
}

impl StatePayload {
    /// `feedback_age_us` while an axis has never reported.
    pub const FEEDBACK_AGE_NEVER: u64 = u64::MAX;
}

impl super::Topic for StatePayload {
    fn service(names: &super::ServiceNames) -> &str {
        &names.state
    }
    fn sequence(&self) -> u64 {
        self.sequence
    }
}

const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<StatePayload>() == 200);
    assert!(align_of::<StatePayload>() == 8);
    assert!(offset_of!(StatePayload, sequence) == 0);
    assert!(offset_of!(StatePayload, time_s) == 8);
    assert!(offset_of!(StatePayload, supervisor_state) == 16);
    assert!(offset_of!(StatePayload, _pad0) == 17);
    assert!(offset_of!(StatePayload, setpoint_q) == 24);
    assert!(offset_of!(StatePayload, setpoint_qd) == 56);
    assert!(offset_of!(StatePayload, setpoint_tau) == 88);
    assert!(offset_of!(StatePayload, feedback_q) == 120);
    assert!(offset_of!(StatePayload, feedback_qd) == 152);
    assert!(offset_of!(StatePayload, feedback_age_us) == 184);
    assert!(offset_of!(StatePayload, tracking_error) == 192);
};
