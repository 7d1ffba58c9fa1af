//! The messages as Rust values, in SI units.
//!
//! Each struct maps 1:1 onto a table in [`crate::spec`]; field docs name the
//! DBC signal. Protected messages carry their alive `counter` (0..=15, take it
//! from an [`E2eSender`](crate::e2e::E2eSender)); the CRC is computed by
//! [`crate::encode`] and checked by [`crate::decode`].

use crate::addr::{Axis, Node};
use crate::spec::{Instance, MessageKind};

/// Declares a wire enum with contiguous raw values 0..N and the conversions.
macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:expr),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }

        impl $name {
            /// All values in raw order.
            pub const ALL: &'static [$name] = &[$($name::$v),+];

            /// The raw wire value.
            pub const fn to_raw(self) -> u8 {
                self as u8
            }

            /// From the raw wire value; `None` if undefined.
            pub fn from_raw(raw: i64) -> Option<Self> {
                match raw {
                    $(x if x == $n => Some($name::$v),)+
                    _ => None,
                }
            }
        }
    };
}

wire_enum!(
    /// What a valve controller does with a setpoint (signal `Mode`).
    SetpointMode {
        /// Close the valve (spool centred) and hold the load.
        Hold = 0,
        /// Follow position, velocity and feed-forward.
        Track = 1,
    }
);

wire_enum!(
    /// Operating state of a node (heartbeat and supervisor `State`).
    NodeState {
        /// Starting up, self tests.
        Init = 0,
        /// Ready, not moving.
        Ready = 1,
        /// Executing motion.
        Active = 2,
        /// Holding position after a fault or on request.
        Hold = 3,
        /// Faulted; needs an operator reset.
        Fault = 4,
    }
);

wire_enum!(
    /// Why an emergency stop was requested (signal `Reason`).
    StopReason {
        /// Not specified. Also what [`crate::decode`] makes of a raw reason
        /// outside this table: an e-stop latches on `Active` alone.
        Unspecified = 0,
        /// Operator stop button.
        Operator = 1,
        /// The runtime's safety supervisor.
        Supervisor = 2,
        /// A node lost communication.
        CommunicationLoss = 3,
        /// A valve controller faulted.
        EcuFault = 4,
        /// Remote stop (radio, site system).
        Remote = 5,
    }
);

wire_enum!(
    /// Work-cycle event (signal `Event`).
    CycleEvent {
        /// A planned dig-dump-return cycle starts executing.
        Start = 0,
        /// The cycle finished.
        End = 1,
        /// The cycle was aborted (hold, stop, replan).
        Abort = 2,
    }
);

wire_enum!(
    /// Why the supervisor holds or stopped (signal `HoldReason`).
    HoldReason {
        /// Not holding.
        None = 0,
        /// Feedback of an axis timed out.
        FeedbackTimeout = 1,
        /// E2E check of an axis failed.
        E2eError = 2,
        /// The CAN controller went bus-off.
        BusOff = 3,
        /// Tracking error above its limit.
        TrackingError = 4,
        /// Predicted torque/force above its limit.
        TorqueLimit = 5,
        /// Operator request.
        Operator = 6,
        /// Emergency stop.
        EmergencyStop = 7,
        /// No plan available yet.
        PlannerNotReady = 8,
    }
);

/// Declares a bit-set newtype over u8 whose bits are 1-bit DBC signals.
macro_rules! flags {
    ($(#[$m:meta])* $name:ident { $($(#[$fm:meta])* $f:ident = $bit:expr),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
        pub struct $name(u8);

        impl $name {
            $($(#[$fm])* pub const $f: $name = $name(1 << $bit);)+
            /// No flag set.
            pub const EMPTY: $name = $name(0);

            /// From raw bits (bit i = the i-th flag signal of the table).
            pub const fn from_bits(bits: u8) -> Self {
                $name(bits)
            }

            /// Raw bits.
            pub const fn bits(self) -> u8 {
                self.0
            }

            /// All flags of `other` set?
            pub const fn contains(self, other: $name) -> bool {
                self.0 & other.0 == other.0
            }

            /// Set or clear the flags of `other`.
            pub fn set(&mut self, other: $name, on: bool) {
                if on { self.0 |= other.0 } else { self.0 &= !other.0 }
            }
        }

        impl core::ops::BitOr for $name {
            type Output = $name;
            fn bitor(self, rhs: $name) -> $name {
                $name(self.0 | rhs.0)
            }
        }
    };
}

flags!(
    /// Axis status flags (AxisFeedback bits 48..55).
    AxisStatus {
        /// `InPosition`.
        IN_POSITION = 0,
        /// `AtLimitLow`.
        AT_LIMIT_LOW = 1,
        /// `AtLimitHigh`.
        AT_LIMIT_HIGH = 2,
        /// `SetpointTimeout`.
        SETPOINT_TIMEOUT = 3,
        /// `SetpointE2eError`.
        SETPOINT_E2E_ERROR = 4,
        /// `EStopLatched`.
        ESTOP_LATCHED = 5,
        /// `Saturated`.
        SATURATED = 6,
        /// `ValveFault`.
        VALVE_FAULT = 7,
    }
);

flags!(
    /// Valve fault flags (ValveFeedback bits 52..59).
    ValveFaults {
        /// `PressureSensorAFault`.
        PRESSURE_SENSOR_A = 0,
        /// `PressureSensorBFault`.
        PRESSURE_SENSOR_B = 1,
        /// `PositionSensorFault`.
        POSITION_SENSOR = 2,
        /// `SpoolFault`.
        SPOOL = 3,
        /// `OverPressure`.
        OVER_PRESSURE = 4,
        /// `SupplyPressureLow`.
        SUPPLY_PRESSURE_LOW = 5,
        /// `OverTemperature`.
        OVER_TEMPERATURE = 6,
        /// `BusErrorPassive`.
        BUS_ERROR_PASSIVE = 7,
    }
);

/// Runtime -> ECU target for one axis.
///
/// Units depend on the axis: boom, stick, bucket use cylinder stroke (m),
/// stroke velocity (m/s) and force (N); swing uses angle (rad), angular
/// velocity (rad/s) and torque (N·m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// Destination axis.
    pub axis: Axis,
    /// `E2eCounter`, 0..=15.
    pub counter: u8,
    /// `Mode`.
    pub mode: SetpointMode,
    /// `Stroke` (m) 0..3.2 or `Angle` (rad) -π..π. Out of range: rejected.
    pub position: f32,
    /// `StrokeVelocity` (m/s) or `AngularVelocity` (rad/s), ±2. Saturates.
    pub velocity: f32,
    /// `Force` (N) ±1.5 MN or `Torque` (N·m) ±300 kN·m. Saturates.
    pub feed_forward: f32,
}

/// ECU -> all: measured motion of one axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisFeedback {
    /// Sending axis.
    pub axis: Axis,
    /// `E2eCounter`, 0..=15.
    pub counter: u8,
    /// `Mode` the controller executes.
    pub mode: SetpointMode,
    /// `Stroke` (m) (saturates) or `Angle` (rad) (rejected out of range).
    pub position: f32,
    /// `StrokeVelocity` (m/s) or `AngularVelocity` (rad/s). Saturates.
    pub velocity: f32,
    /// Status flags.
    pub status: AxisStatus,
}

/// ECU -> all: hydraulic state of one axis' valve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValveFeedback {
    /// Sending axis.
    pub axis: Axis,
    /// `E2eCounter`, 0..=15.
    pub counter: u8,
    /// `PressureA` (Pa) 0..50 MPa. Saturates.
    pub pressure_a: f32,
    /// `PressureB` (Pa) 0..50 MPa. Saturates.
    pub pressure_b: f32,
    /// `Spool` (-) -1..1, fraction of full travel. Saturates.
    pub spool: f32,
    /// Fault flags.
    pub faults: ValveFaults,
}

/// Any node -> all: liveness, state and receive-error counters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Heartbeat {
    /// Sender.
    pub node: Node,
    /// `State`.
    pub state: NodeState,
    /// `HeartbeatCounter`, wraps at 256.
    pub counter: u8,
    /// `CanRxErrorCounter`: the CAN controller's REC.
    pub can_rx_errors: u8,
    /// `CanTxErrorCounter`: the CAN controller's TEC.
    pub can_tx_errors: u8,
    /// `E2eCrcErrors`; saturates at 255 on the wire.
    pub crc_errors: u32,
    /// `E2eSequenceErrors` (repeated + wrong sequence + out of order);
    /// saturates at 255.
    pub sequence_errors: u32,
    /// `E2eTimeouts`; saturates at 255.
    pub timeouts: u32,
    /// `RejectedFrames` (unknown ID, wrong DLC, out of range); saturates at 255.
    pub rejected_frames: u32,
}

/// Any node -> all: stop all motion. Receivers latch it; only the
/// supervisor's state change releases the machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EmergencyStop {
    /// Sender.
    pub sender: Node,
    /// `Active`: the sender requests the stop (repeat while true).
    pub active: bool,
    /// `Reason` (`Unspecified` when the received raw value is unknown).
    pub reason: StopReason,
    /// `EStopCounter`, wraps at 256.
    pub counter: u8,
}

/// Runtime -> all: a work cycle starts, ends or is aborted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleMarker {
    /// `Event`.
    pub event: CycleEvent,
    /// `CycleNumber`, wraps.
    pub cycle: u32,
    /// `Elapsed` (s) since the cycle started, 0..4000 s at 1 ms (the
    /// signal's range, where an f32 still holds 1 ms). Saturates.
    pub elapsed: f32,
}

/// Runtime -> all: the safety supervisor's view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupervisorStatus {
    /// `State`.
    pub state: NodeState,
    /// `EStopLatched`.
    pub estop_latched: bool,
    /// `HoldReason`.
    pub hold_reason: HoldReason,
    /// `ReasonAxis` (`None` = not axis specific).
    pub reason_axis: Option<Axis>,
    /// `SpeedScale` (-) 0..1 applied to planned velocities. Saturates.
    pub speed_scale: f32,
    /// `StatusCounter`, wraps at 256.
    pub counter: u8,
}

/// Any message of the protocol.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    /// See [`EmergencyStop`].
    EmergencyStop(EmergencyStop),
    /// See [`Setpoint`].
    Setpoint(Setpoint),
    /// See [`AxisFeedback`].
    AxisFeedback(AxisFeedback),
    /// See [`ValveFeedback`].
    ValveFeedback(ValveFeedback),
    /// See [`Heartbeat`].
    Heartbeat(Heartbeat),
    /// See [`CycleMarker`].
    CycleMarker(CycleMarker),
    /// See [`SupervisorStatus`].
    SupervisorStatus(SupervisorStatus),
}

impl Message {
    /// The instance (kind + node) this message is sent as.
    pub fn instance(&self) -> Instance {
        let (kind, node) = match self {
            Message::EmergencyStop(m) => (MessageKind::EmergencyStop, m.sender),
            Message::Setpoint(m) => (MessageKind::Setpoint, Node::Ecu(m.axis)),
            Message::AxisFeedback(m) => (MessageKind::AxisFeedback, Node::Ecu(m.axis)),
            Message::ValveFeedback(m) => (MessageKind::ValveFeedback, Node::Ecu(m.axis)),
            Message::Heartbeat(m) => (MessageKind::Heartbeat, m.node),
            Message::CycleMarker(_) => (MessageKind::CycleMarker, Node::Runtime),
            Message::SupervisorStatus(_) => (MessageKind::SupervisorStatus, Node::Runtime),
        };
        Instance { kind, node }
    }
}
