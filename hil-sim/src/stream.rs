//! The runtime's side of the setpoint stream, for tests and `excavator sim`:
//! joint-space targets -> one E2E-protected `Setpoint` per axis.
//!
//! Boom, stick and bucket setpoints are cylinder quantities (stroke from
//! fully retracted, stroke speed, force), converted through the linkage:
//! `s = l(q) - l_min`, `sdot = sign m qd`, `F = tau / (sign m)`. The swing
//! gets its angle (wrapped), rate and torque.

use can_io::{
    encode, Addresses, Axis, CanTransport, CycleEvent, CycleMarker, E2eSender, EmergencyStop,
    Message, Node, Setpoint, SetpointMode, StopReason,
};
use planner_core::params::NJ;

use crate::actuator::Actuator;
use crate::ecu::wrap_angle;

/// The axes in joint order.
pub const AXES: [Axis; NJ] = [Axis::Swing, Axis::Boom, Axis::Stick, Axis::Bucket];

/// Why a setpoint could not go out.
#[derive(Debug, Clone, PartialEq)]
pub enum StreamError {
    /// The value could not be encoded (out of the signal's range, NaN).
    Encode(can_io::EncodeError),
    /// The transport refused the frame.
    Transport(String),
}

/// Sends setpoints like the runtime (see the module doc).
#[derive(Debug)]
pub struct SetpointStreamer<T: CanTransport> {
    transport: T,
    addrs: Addresses,
    senders: [E2eSender; NJ],
    actuators: [Actuator; NJ],
    estop_counter: u8,
}

impl<T: CanTransport> SetpointStreamer<T> {
    /// A streamer on `transport` for the plant's `actuators`.
    pub fn new(transport: T, actuators: [Actuator; NJ], addrs: Addresses) -> Self {
        Self {
            transport,
            addrs,
            senders: Default::default(),
            actuators,
            estop_counter: 0,
        }
    }

    /// The four setpoints for joint targets `q` (rad), `qd` (rad/s) and the
    /// torque feed-forward `tau` (N m), mode `Track`.
    pub fn setpoints(&mut self, q: &[f64; NJ], qd: &[f64; NJ], tau: &[f64; NJ]) -> [Setpoint; NJ] {
        core::array::from_fn(|j| {
            let d = self.actuators[j].displacement(q[j]);
            let k = d.ds_dq * self.actuators[j].torque_factor();
            let (position, velocity) = if j == 0 {
                (wrap_angle(q[0] as f32), qd[0] as f32)
            } else {
                (d.s as f32, (d.ds_dq * qd[j]) as f32)
            };
            Setpoint {
                axis: AXES[j],
                counter: self.senders[j].next_counter(),
                mode: SetpointMode::Track,
                position,
                velocity,
                feed_forward: if k.abs() > 1e-9 {
                    (tau[j] / k) as f32
                } else {
                    0.0
                },
            }
        })
    }

    /// Encodes and sends the four setpoints for `(q, qd, tau)`.
    pub fn send(
        &mut self,
        q: &[f64; NJ],
        qd: &[f64; NJ],
        tau: &[f64; NJ],
    ) -> Result<(), StreamError> {
        for sp in self.setpoints(q, qd, tau) {
            self.send_message(&Message::Setpoint(sp))?;
        }
        Ok(())
    }

    /// Sends any message.
    pub fn send_message(&mut self, msg: &Message) -> Result<(), StreamError> {
        let f = encode(msg, &self.addrs).map_err(StreamError::Encode)?;
        self.transport
            .send(&f)
            .map_err(|e| StreamError::Transport(format!("{e:?}")))
    }

    /// Sends an emergency stop from the runtime.
    pub fn emergency_stop(&mut self) -> Result<(), StreamError> {
        self.estop_counter = self.estop_counter.wrapping_add(1);
        self.send_message(&Message::EmergencyStop(EmergencyStop {
            sender: Node::Runtime,
            active: true,
            reason: StopReason::Operator,
            counter: self.estop_counter,
        }))
    }

    /// Sends a cycle marker.
    pub fn cycle_marker(
        &mut self,
        event: CycleEvent,
        cycle: u32,
        elapsed: f64,
    ) -> Result<(), StreamError> {
        self.send_message(&Message::CycleMarker(CycleMarker {
            event,
            cycle,
            elapsed: elapsed as f32,
        }))
    }

    /// The transport, e.g. to send raw (garbage) frames in tests.
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.transport
    }
}
