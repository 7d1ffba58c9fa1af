//! The message and signal tables: the single source of truth.
//!
//! [`crate::codec`] packs and unpacks frames with these tables, the DBC
//! renderer (`dbc` module, feature `std`) writes `config/excavator.dbc` from
//! them, and the tests compare that file against the tables with `can-dbc`
//! and decode our frames with Python `cantools`. Change a signal here and the
//! tests tell you to regenerate the DBC (`cargo run -p can-io --example write_dbc`).

use crate::addr::{Addresses, Axis, Node};
use crate::j1939::{J1939Id, PGN_PROPRIETARY_A};
use crate::signal::{Policy, SignalSpec};
use embedded_can::ExtendedId;

/// Every frame of this protocol has 8 data bytes: one DLC to check, and the
/// E2E CRC always covers bytes 1..8.
pub const DLC: usize = 8;

/// Message types.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MessageKind {
    /// Stop all motion now. Priority 0, the numerically lowest IDs on the bus.
    EmergencyStop,
    /// Runtime -> one ECU: position, velocity and feed-forward target.
    Setpoint,
    /// ECU -> all: measured position, velocity, mode echo, status flags.
    AxisFeedback,
    /// ECU -> all: chamber pressures, spool position, fault flags.
    ValveFeedback,
    /// Any node -> all: operating state and receive-error counters.
    Heartbeat,
    /// Runtime -> all: start/end/abort of a work (dig-dump-return) cycle.
    CycleMarker,
    /// Runtime -> all: supervisor state, hold reason, speed scale.
    SupervisorStatus,
}

impl MessageKind {
    /// All kinds.
    pub const ALL: [MessageKind; 7] = [
        MessageKind::EmergencyStop,
        MessageKind::Setpoint,
        MessageKind::AxisFeedback,
        MessageKind::ValveFeedback,
        MessageKind::Heartbeat,
        MessageKind::CycleMarker,
        MessageKind::SupervisorStatus,
    ];

    /// DBC message-name prefix.
    pub const fn name(self) -> &'static str {
        match self {
            MessageKind::EmergencyStop => "EmergencyStop",
            MessageKind::Setpoint => "Setpoint",
            MessageKind::AxisFeedback => "AxisFeedback",
            MessageKind::ValveFeedback => "ValveFeedback",
            MessageKind::Heartbeat => "Heartbeat",
            MessageKind::CycleMarker => "CycleMarker",
            MessageKind::SupervisorStatus => "SupervisorStatus",
        }
    }

    /// J1939 priority (0 = highest).
    pub const fn priority(self) -> u8 {
        match self {
            MessageKind::EmergencyStop => 0,
            MessageKind::CycleMarker => 1,
            MessageKind::Setpoint | MessageKind::AxisFeedback => 2,
            MessageKind::ValveFeedback | MessageKind::SupervisorStatus => 3,
            MessageKind::Heartbeat => 4,
        }
    }

    /// PDU format byte: 0xEF (Proprietary A, PDU1) for setpoints, 0xFF
    /// (Proprietary B, PDU2) for the rest.
    pub const fn pf(self) -> u8 {
        match self {
            MessageKind::Setpoint => (PGN_PROPRIETARY_A >> 8) as u8,
            _ => 0xFF,
        }
    }

    /// Group extension (PS byte) of the PDU2 kinds; setpoints carry the
    /// destination there instead.
    pub const fn group_extension(self) -> Option<u8> {
        match self {
            MessageKind::EmergencyStop => Some(0x00),
            MessageKind::Setpoint => None,
            MessageKind::AxisFeedback => Some(0x10),
            MessageKind::ValveFeedback => Some(0x11),
            MessageKind::Heartbeat => Some(0x20),
            MessageKind::CycleMarker => Some(0x30),
            MessageKind::SupervisorStatus => Some(0x40),
        }
    }

    /// Carries alive counter + CRC-8 and is checked by an
    /// [`E2eReceiver`](crate::e2e::E2eReceiver).
    pub const fn is_protected(self) -> bool {
        matches!(
            self,
            MessageKind::Setpoint | MessageKind::AxisFeedback | MessageKind::ValveFeedback
        )
    }

    /// Nominal transmit period in ms (0 = on event). Documentation and DBC
    /// `GenMsgCycleTime`; the runtime owns the actual schedule.
    pub const fn period_ms(self) -> u16 {
        match self {
            MessageKind::EmergencyStop => 20,
            MessageKind::Setpoint | MessageKind::AxisFeedback => 10,
            MessageKind::ValveFeedback => 20,
            MessageKind::Heartbeat | MessageKind::SupervisorStatus => 100,
            MessageKind::CycleMarker => 0,
        }
    }

    /// One-line description.
    pub const fn comment(self) -> &'static str {
        match self {
            MessageKind::EmergencyStop => {
                "Emergency stop, highest priority; repeated while active, latched by receivers"
            }
            MessageKind::Setpoint => {
                "Axis setpoint from the runtime to one valve controller, E2E protected"
            }
            MessageKind::AxisFeedback => {
                "Measured axis motion and status from a valve controller, E2E protected"
            }
            MessageKind::ValveFeedback => {
                "Chamber pressures, spool and faults from a valve controller, E2E protected"
            }
            MessageKind::Heartbeat => "Operating state and receive-error counters of a node",
            MessageKind::CycleMarker => "Start, end or abort of a work cycle (dig-dump-return)",
            MessageKind::SupervisorStatus => "Safety supervisor state, hold reason and speed scale",
        }
    }
}

/// One concrete message on the bus: a kind and the node it is about
/// (the destination axis for setpoints, the sender otherwise). Each instance
/// has its own CAN ID and DBC entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Instance {
    /// Message kind.
    pub kind: MessageKind,
    /// Destination ECU (setpoints) or sender (everything else).
    pub node: Node,
}

const fn ecu(a: Axis) -> Node {
    Node::Ecu(a)
}

const fn inst(kind: MessageKind, node: Node) -> Instance {
    Instance { kind, node }
}

/// Every message instance of the protocol, in DBC order.
pub const INSTANCES: [Instance; 24] = {
    use MessageKind as K;
    const R: Node = Node::Runtime;
    [
        inst(K::EmergencyStop, R),
        inst(K::EmergencyStop, ecu(Axis::Swing)),
        inst(K::EmergencyStop, ecu(Axis::Boom)),
        inst(K::EmergencyStop, ecu(Axis::Stick)),
        inst(K::EmergencyStop, ecu(Axis::Bucket)),
        inst(K::Setpoint, ecu(Axis::Swing)),
        inst(K::Setpoint, ecu(Axis::Boom)),
        inst(K::Setpoint, ecu(Axis::Stick)),
        inst(K::Setpoint, ecu(Axis::Bucket)),
        inst(K::AxisFeedback, ecu(Axis::Swing)),
        inst(K::AxisFeedback, ecu(Axis::Boom)),
        inst(K::AxisFeedback, ecu(Axis::Stick)),
        inst(K::AxisFeedback, ecu(Axis::Bucket)),
        inst(K::ValveFeedback, ecu(Axis::Swing)),
        inst(K::ValveFeedback, ecu(Axis::Boom)),
        inst(K::ValveFeedback, ecu(Axis::Stick)),
        inst(K::ValveFeedback, ecu(Axis::Bucket)),
        inst(K::Heartbeat, R),
        inst(K::Heartbeat, ecu(Axis::Swing)),
        inst(K::Heartbeat, ecu(Axis::Boom)),
        inst(K::Heartbeat, ecu(Axis::Stick)),
        inst(K::Heartbeat, ecu(Axis::Bucket)),
        inst(K::CycleMarker, R),
        inst(K::SupervisorStatus, R),
    ]
};

impl core::fmt::Display for Instance {
    /// The DBC message name, e.g. `Setpoint_Boom`, `Heartbeat_Runtime`,
    /// `CycleMarker` (kinds only the runtime sends carry no suffix).
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.kind {
            MessageKind::CycleMarker | MessageKind::SupervisorStatus => {
                f.write_str(self.kind.name())
            }
            _ => write!(f, "{}_{}", self.kind.name(), self.node.name()),
        }
    }
}

impl Instance {
    /// The signal table of this instance (swing differs from the cylinders).
    pub fn signals(&self) -> &'static [SignalSpec] {
        let rotary = matches!(self.node, Node::Ecu(a) if a.is_rotary());
        match (self.kind, rotary) {
            (MessageKind::EmergencyStop, _) => &EMERGENCY_STOP,
            (MessageKind::Setpoint, false) => &SETPOINT_LINEAR,
            (MessageKind::Setpoint, true) => &SETPOINT_ROTARY,
            (MessageKind::AxisFeedback, false) => &AXIS_FEEDBACK_LINEAR,
            (MessageKind::AxisFeedback, true) => &AXIS_FEEDBACK_ROTARY,
            (MessageKind::ValveFeedback, _) => &VALVE_FEEDBACK,
            (MessageKind::Heartbeat, _) => &HEARTBEAT,
            (MessageKind::CycleMarker, _) => &CYCLE_MARKER,
            (MessageKind::SupervisorStatus, _) => &SUPERVISOR_STATUS,
        }
    }

    /// The node that transmits this instance.
    pub const fn sender(&self) -> Node {
        match self.kind {
            MessageKind::Setpoint => Node::Runtime,
            _ => self.node,
        }
    }

    /// Whether `n` consumes this instance (DBC receivers).
    pub fn is_received_by(&self, n: Node) -> bool {
        match self.kind {
            MessageKind::Setpoint => n == self.node,
            MessageKind::AxisFeedback | MessageKind::ValveFeedback => n == Node::Runtime,
            MessageKind::CycleMarker | MessageKind::SupervisorStatus => n != Node::Runtime,
            MessageKind::EmergencyStop | MessageKind::Heartbeat => n != self.node,
        }
    }

    /// The J1939 fields of this instance's identifier.
    pub fn j1939(&self, addrs: &Addresses) -> J1939Id {
        let (ps, sa) = match self.kind.group_extension() {
            Some(ge) => (ge, addrs.of(self.node)),
            None => (addrs.of(self.node), addrs.runtime()),
        };
        J1939Id {
            priority: self.kind.priority(),
            page: 0,
            pf: self.kind.pf(),
            ps,
            sa,
        }
    }

    /// The 29-bit CAN identifier.
    pub fn id(&self, addrs: &Addresses) -> ExtendedId {
        self.j1939(addrs).to_id()
    }

    /// The E2E data ID (protected kinds only), see [`data_id`].
    pub fn data_id(&self) -> Option<u16> {
        match self.node {
            Node::Ecu(a) => data_id(self.kind, a),
            Node::Runtime => None,
        }
    }

    /// Finds the instance a raw identifier belongs to. Exact match: the
    /// priority, page and group extension must be ours too.
    pub fn from_id(raw: u32, addrs: &Addresses) -> Option<Instance> {
        let j = J1939Id::from_raw(raw);
        let kind = if j.pf == MessageKind::Setpoint.pf() {
            MessageKind::Setpoint
        } else {
            *MessageKind::ALL
                .iter()
                .find(|k| k.pf() == j.pf && k.group_extension() == Some(j.ps))?
        };
        let node = match kind.group_extension() {
            None => addrs.node_at(j.ps)?,
            Some(_) => addrs.node_at(j.sa)?,
        };
        let candidate = Instance { kind, node };
        // Only the 24 instances exist (e.g. no setpoint to the runtime, no
        // feedback from it), and the full ID must match, SA and priority too.
        (INSTANCES.contains(&candidate) && candidate.j1939(addrs) == j).then_some(candidate)
    }
}

/// The E2E data ID of a protected stream: 0x0A00 | kind << 4 | axis.
///
/// All data IDs share the high byte 0x0A, so any two differ only within the
/// low byte, which makes a mix-up a guaranteed CRC mismatch (see
/// [`crate::crc::e2e_crc`]). `None` for unprotected kinds.
pub const fn data_id(kind: MessageKind, axis: Axis) -> Option<u16> {
    let k: u16 = match kind {
        MessageKind::Setpoint => 1,
        MessageKind::AxisFeedback => 2,
        MessageKind::ValveFeedback => 3,
        _ => return None,
    };
    Some(0x0A00 | (k << 4) | axis.index() as u16)
}

// ---------------------------------------------------------------------------
// Signal tables. Keep `start` ascending; the codec relies only on the fields,
// the DBC renderer on the order.

#[allow(clippy::too_many_arguments)]
const fn scaled(
    name: &'static str,
    start: u8,
    len: u8,
    signed: bool,
    factor: f64,
    raw: (i64, i64),
    unit: &'static str,
    policy: Policy,
    comment: &'static str,
) -> SignalSpec {
    SignalSpec {
        name,
        start,
        len,
        signed,
        factor,
        offset: 0.0,
        raw_min: raw.0,
        raw_max: raw.1,
        unit,
        policy,
        comment,
        choices: &[],
    }
}

const fn int(
    name: &'static str,
    start: u8,
    len: u8,
    max: i64,
    policy: Policy,
    comment: &'static str,
) -> SignalSpec {
    scaled(name, start, len, false, 1.0, (0, max), "", policy, comment)
}

const fn choice(
    name: &'static str,
    start: u8,
    len: u8,
    choices: &'static [(i64, &'static str)],
    comment: &'static str,
) -> SignalSpec {
    let mut s = int(
        name,
        start,
        len,
        choices.len() as i64 - 1,
        Policy::Reject,
        comment,
    );
    s.choices = choices;
    s
}

const fn flag(name: &'static str, start: u8, comment: &'static str) -> SignalSpec {
    int(name, start, 1, 1, Policy::ByType, comment)
}

const CRC: SignalSpec = int(
    "E2eCrc",
    0,
    8,
    255,
    Policy::ByType,
    "CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over data ID (LE) + bytes 1..7",
);
const COUNTER: SignalSpec = int(
    "E2eCounter",
    8,
    4,
    15,
    Policy::Reject,
    "Alive counter, +1 mod 16 per frame",
);

/// Setpoint modes (`SetpointMode`).
pub const MODE_CHOICES: [(i64, &str); 2] = [(0, "Hold"), (1, "Track")];
/// Node states (`NodeState`).
pub const STATE_CHOICES: [(i64, &str); 5] = [
    (0, "Init"),
    (1, "Ready"),
    (2, "Active"),
    (3, "Hold"),
    (4, "Fault"),
];

const fn mode(start: u8, comment: &'static str) -> SignalSpec {
    choice("Mode", start, 4, &MODE_CHOICES, comment)
}

// Linear (cylinder) motion: stroke 0..3.2 m at 50 µm; velocity ±2 m/s at 0.1 mm/s.
const STROKE_SP: SignalSpec = scaled(
    "Stroke",
    16,
    16,
    false,
    0.00005,
    (0, 64000),
    "m",
    Policy::Reject,
    "Cylinder stroke target from fully retracted",
);
const STROKE_VEL_SP: SignalSpec = scaled(
    "StrokeVelocity",
    32,
    16,
    true,
    0.0001,
    (-20000, 20000),
    "m/s",
    Policy::Saturate,
    "Stroke velocity feed-forward, + = extending",
);
// Rotary (swing) motion: angle ±π at 0.1 mrad (wrap before encoding); ±2 rad/s.
const ANGLE_SP: SignalSpec = scaled(
    "Angle",
    16,
    16,
    true,
    0.0001,
    (-31416, 31416),
    "rad",
    Policy::Reject,
    "Swing angle target, wrapped to [-pi, pi], + = counter-clockwise from above",
);
const ANGLE_VEL_SP: SignalSpec = scaled(
    "AngularVelocity",
    32,
    16,
    true,
    0.0001,
    (-20000, 20000),
    "rad/s",
    Policy::Saturate,
    "Swing angular velocity feed-forward",
);

/// Setpoint for boom, stick and bucket cylinders.
pub const SETPOINT_LINEAR: [SignalSpec; 6] = [
    CRC,
    COUNTER,
    mode(
        12,
        "Hold: close the valve and hold; Track: follow the targets",
    ),
    STROKE_SP,
    STROKE_VEL_SP,
    scaled(
        "Force",
        48,
        16,
        true,
        // 50 N: +-1.5 MN covers the boom's two cylinders at the relief
        // pressure (1.21 MN); at 20 N it clipped at 0.6 MN.
        50.0,
        (-30000, 30000),
        "N",
        Policy::Saturate,
        "Cylinder force feed-forward, + = extending",
    ),
];

/// Setpoint for the swing motor.
pub const SETPOINT_ROTARY: [SignalSpec; 6] = [
    CRC,
    COUNTER,
    mode(
        12,
        "Hold: close the valve and hold; Track: follow the targets",
    ),
    ANGLE_SP,
    ANGLE_VEL_SP,
    scaled(
        "Torque",
        48,
        16,
        true,
        10.0,
        (-30000, 30000),
        "N.m",
        Policy::Saturate,
        "Swing torque feed-forward",
    ),
];

const STATUS_FLAGS: [SignalSpec; 8] = [
    flag(
        "InPosition",
        48,
        "Within the position tolerance of the setpoint",
    ),
    flag(
        "AtLimitLow",
        49,
        "At the low travel limit (retracted end stop / swing soft limit)",
    ),
    flag(
        "AtLimitHigh",
        50,
        "At the high travel limit (extended end stop / swing soft limit)",
    ),
    flag(
        "SetpointTimeout",
        51,
        "No valid setpoint within the timeout: holding",
    ),
    flag("SetpointE2eError", 52, "Last setpoint failed the E2E check"),
    flag("EStopLatched", 53, "Emergency stop received and latched"),
    flag(
        "Saturated",
        54,
        "Flow or force limit active: tracking is limited",
    ),
    flag("ValveFault", 55, "A fault flag of ValveFeedback is set"),
];

macro_rules! feedback_table {
    ($pos:expr, $vel:expr) => {
        [
            CRC,
            COUNTER,
            mode(12, "Mode the controller is executing"),
            $pos,
            $vel,
            STATUS_FLAGS[0],
            STATUS_FLAGS[1],
            STATUS_FLAGS[2],
            STATUS_FLAGS[3],
            STATUS_FLAGS[4],
            STATUS_FLAGS[5],
            STATUS_FLAGS[6],
            STATUS_FLAGS[7],
        ]
    };
}

const fn measured(mut s: SignalSpec, policy: Policy, comment: &'static str) -> SignalSpec {
    s.policy = policy;
    s.comment = comment;
    s
}

/// Axis feedback of the cylinders. Sensor values saturate: a reading
/// beyond the table range is reported at the range end.
pub const AXIS_FEEDBACK_LINEAR: [SignalSpec; 13] = feedback_table!(
    measured(STROKE_SP, Policy::Saturate, "Measured cylinder stroke"),
    measured(STROKE_VEL_SP, Policy::Saturate, "Measured stroke velocity")
);

/// Axis feedback of the swing. The angle is rejected when out of range (the
/// ECU must wrap it; clamping an angle would report a wrong position).
pub const AXIS_FEEDBACK_ROTARY: [SignalSpec; 13] = feedback_table!(
    measured(
        ANGLE_SP,
        Policy::Reject,
        "Measured swing angle, wrapped to [-pi, pi]"
    ),
    measured(
        ANGLE_VEL_SP,
        Policy::Saturate,
        "Measured swing angular velocity"
    )
);

/// Valve feedback (all axes): 0..50 MPa at 20 kPa, spool -1..1 at 0.001.
pub const VALVE_FEEDBACK: [SignalSpec; 13] = [
    CRC,
    COUNTER,
    scaled(
        "PressureA",
        16,
        12,
        false,
        20000.0,
        (0, 2500),
        "Pa",
        Policy::Saturate,
        "Chamber A (cap side / motor port A) pressure, gauge",
    ),
    scaled(
        "PressureB",
        28,
        12,
        false,
        20000.0,
        (0, 2500),
        "Pa",
        Policy::Saturate,
        "Chamber B (rod side / motor port B) pressure, gauge",
    ),
    scaled(
        "Spool",
        40,
        12,
        true,
        0.001,
        (-1000, 1000),
        "",
        Policy::Saturate,
        "Spool position, fraction of full travel, + = flow to chamber A",
    ),
    flag(
        "PressureSensorAFault",
        52,
        "Chamber A pressure sensor out of range or broken",
    ),
    flag(
        "PressureSensorBFault",
        53,
        "Chamber B pressure sensor out of range or broken",
    ),
    flag("PositionSensorFault", 54, "Stroke or angle sensor fault"),
    flag("SpoolFault", 55, "Spool position deviates from its command"),
    flag(
        "OverPressure",
        56,
        "A chamber pressure is at the relief setting",
    ),
    flag("SupplyPressureLow", 57, "Pump supply pressure too low"),
    flag(
        "OverTemperature",
        58,
        "Valve driver or oil over temperature",
    ),
    flag(
        "BusErrorPassive",
        59,
        "The ECU's CAN controller is error-passive",
    ),
];

/// Heartbeat (any node).
pub const HEARTBEAT: [SignalSpec; 8] = [
    choice("State", 0, 4, &STATE_CHOICES, "Operating state of the node"),
    int(
        "HeartbeatCounter",
        8,
        8,
        255,
        Policy::ByType,
        "+1 mod 256 per heartbeat: a frozen node repeats it",
    ),
    int(
        "CanRxErrorCounter",
        16,
        8,
        255,
        Policy::ByType,
        "CAN controller receive error counter (REC)",
    ),
    int(
        "CanTxErrorCounter",
        24,
        8,
        255,
        Policy::ByType,
        "CAN controller transmit error counter (TEC)",
    ),
    int(
        "E2eCrcErrors",
        32,
        8,
        255,
        Policy::Saturate,
        "E2E CRC errors since start, saturating at 255",
    ),
    int(
        "E2eSequenceErrors",
        40,
        8,
        255,
        Policy::Saturate,
        "E2E repeated, wrong-sequence and out-of-order frames since start, saturating at 255",
    ),
    int(
        "E2eTimeouts",
        48,
        8,
        255,
        Policy::Saturate,
        "E2E timeouts since start, saturating",
    ),
    int(
        "RejectedFrames",
        56,
        8,
        255,
        Policy::Saturate,
        "Frames rejected for unknown ID, DLC or range, saturating",
    ),
];

/// Emergency-stop reasons (`StopReason`).
pub const STOP_REASON_CHOICES: [(i64, &str); 6] = [
    (0, "Unspecified"),
    (1, "Operator"),
    (2, "Supervisor"),
    (3, "CommunicationLoss"),
    (4, "EcuFault"),
    (5, "Remote"),
];

/// Emergency stop (any node).
pub const EMERGENCY_STOP: [SignalSpec; 3] = [
    flag(
        "Active",
        0,
        "1 = stop asserted; 0 = sender releases its request",
    ),
    choice(
        "Reason",
        8,
        8,
        &STOP_REASON_CHOICES,
        "Why the stop was requested",
    ),
    int(
        "EStopCounter",
        16,
        8,
        255,
        Policy::ByType,
        "+1 mod 256 per frame",
    ),
];

/// Cycle events (`CycleEvent`).
pub const CYCLE_EVENT_CHOICES: [(i64, &str); 3] = [(0, "Start"), (1, "End"), (2, "Abort")];

/// Work-cycle marker (runtime).
pub const CYCLE_MARKER: [SignalSpec; 3] = [
    choice(
        "Event",
        0,
        8,
        &CYCLE_EVENT_CHOICES,
        "Start, end or abort of the cycle",
    ),
    int(
        "CycleNumber",
        8,
        32,
        u32::MAX as i64,
        Policy::ByType,
        "Work-cycle number, wraps",
    ),
    scaled(
        "Elapsed",
        40,
        24,
        false,
        0.001,
        // Not the full 24 bits: an f32 holds 1 ms resolution only below
        // 2^22 ms (see the table test `scaled_signals_fit_f32`).
        (0, 4_000_000),
        "s",
        Policy::Saturate,
        "Time since the cycle started (0 at Start), up to 4000 s",
    ),
];

/// Hold reasons (`HoldReason`).
pub const HOLD_REASON_CHOICES: [(i64, &str); 9] = [
    (0, "None"),
    (1, "FeedbackTimeout"),
    (2, "E2eError"),
    (3, "BusOff"),
    (4, "TrackingError"),
    (5, "TorqueLimit"),
    (6, "Operator"),
    (7, "EmergencyStop"),
    (8, "PlannerNotReady"),
];

/// Axis of a hold reason (`Option<Axis>`).
pub const REASON_AXIS_CHOICES: [(i64, &str); 5] = [
    (0, "None"),
    (1, "Swing"),
    (2, "Boom"),
    (3, "Stick"),
    (4, "Bucket"),
];

/// Supervisor status (runtime).
pub const SUPERVISOR_STATUS: [SignalSpec; 6] = [
    choice("State", 0, 4, &STATE_CHOICES, "Supervisor state"),
    flag("EStopLatched", 4, "An emergency stop is latched"),
    choice(
        "HoldReason",
        8,
        8,
        &HOLD_REASON_CHOICES,
        "Why the machine holds or stopped",
    ),
    choice(
        "ReasonAxis",
        16,
        4,
        &REASON_AXIS_CHOICES,
        "Axis the hold reason refers to",
    ),
    scaled(
        "SpeedScale",
        24,
        8,
        false,
        0.005,
        (0, 200),
        "",
        Policy::Saturate,
        "Override applied to planned velocities, 0..1",
    ),
    int(
        "StatusCounter",
        32,
        8,
        255,
        Policy::ByType,
        "+1 mod 256 per frame",
    ),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_signals_fit_f32() {
        // Scaled values travel as f32 fields: every raw step must stay
        // distinguishable, i.e. |raw| < 2^22 (half an ulp below half a step).
        for inst in INSTANCES {
            for s in inst
                .signals()
                .iter()
                .filter(|s| s.factor != 1.0 || !s.unit.is_empty())
            {
                assert!(
                    s.raw_max.abs().max(s.raw_min.abs()) < 1 << 22,
                    "{inst}.{}",
                    s.name
                );
            }
        }
    }

    #[test]
    fn signals_fit_their_bits_and_do_not_overlap() {
        for inst in INSTANCES {
            let mut used = 0u64;
            for s in inst.signals() {
                let (lo, hi) = if s.signed {
                    (-(1i64 << (s.len - 1)), (1i64 << (s.len - 1)) - 1)
                } else {
                    (0, (1i64 << s.len) - 1)
                };
                assert!(
                    s.raw_min >= lo && s.raw_max <= hi && s.raw_min <= s.raw_max,
                    "{inst}.{}",
                    s.name
                );
                let mask = ((1u64 << s.len) - 1) << s.start;
                assert!(
                    u32::from(s.start) + u32::from(s.len) <= 64,
                    "{inst}.{}",
                    s.name
                );
                assert_eq!(used & mask, 0, "{inst}.{} overlaps", s.name);
                used |= mask;
            }
        }
    }

    #[test]
    fn ids_are_unique_and_round_trip_for_default_and_other_addresses() {
        let other = Addresses::new(0x80, [0x01, 0x02, 0x7F, 0x33]).unwrap();
        for addrs in [Addresses::DEFAULT, other] {
            for (i, a) in INSTANCES.iter().enumerate() {
                let raw = a.id(&addrs).as_raw();
                assert_eq!(Instance::from_id(raw, &addrs), Some(*a));
                for b in &INSTANCES[i + 1..] {
                    assert_ne!(raw, b.id(&addrs).as_raw(), "{a} and {b}");
                }
            }
        }
    }

    #[test]
    fn emergency_stop_wins_arbitration_against_everything() {
        let addrs = Addresses::DEFAULT;
        let max_estop = INSTANCES
            .iter()
            .filter(|i| i.kind == MessageKind::EmergencyStop)
            .map(|i| i.id(&addrs).as_raw())
            .max()
            .unwrap();
        for i in INSTANCES
            .iter()
            .filter(|i| i.kind != MessageKind::EmergencyStop)
        {
            assert!(i.id(&addrs).as_raw() > max_estop, "{i}");
        }
    }

    #[test]
    fn setpoints_are_pdu1_addressed_to_their_ecu() {
        let addrs = Addresses::DEFAULT;
        for a in Axis::ALL {
            let j = Instance {
                kind: MessageKind::Setpoint,
                node: Node::Ecu(a),
            }
            .j1939(&addrs);
            assert!(j.is_pdu1());
            assert_eq!(j.destination(), Some(addrs.ecu(a)));
            assert_eq!(j.sa, addrs.runtime());
            assert_eq!(j.pgn(), PGN_PROPRIETARY_A);
        }
    }

    #[test]
    fn data_ids_differ_only_in_the_low_byte() {
        let ids: Vec<u16> = INSTANCES.iter().filter_map(|i| i.data_id()).collect();
        assert_eq!(ids.len(), 12);
        for (i, a) in ids.iter().enumerate() {
            for b in &ids[i + 1..] {
                assert_ne!(a, b);
                assert_eq!(a >> 8, b >> 8);
            }
        }
    }
}
