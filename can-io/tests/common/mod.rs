//! Shared test helpers: build messages from chosen raw signal values by
//! *field name* (independently of the codec's table-order mapping), seeded
//! randomness, and skip reporting.

#![allow(dead_code)]

use can_io::{
    AxisFeedback, AxisStatus, CycleEvent, CycleMarker, EmergencyStop, Heartbeat, HoldReason,
    Instance, Message, MessageKind, Node, NodeState, Setpoint, SetpointMode, SignalSpec,
    StopReason, SupervisorStatus, ValveFaults, ValveFeedback,
};
use std::io::Write;

/// Prints a skip notice that `cargo test` does not swallow (direct stderr
/// writes bypass the harness capture), or fails when peers are required.
pub fn skip(test: &str, why: &str) {
    if std::env::var("EXCAVATOR_REQUIRE_PEERS").as_deref() == Ok("1") {
        panic!("{test}: required peer missing (EXCAVATOR_REQUIRE_PEERS=1): {why}");
    }
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {why}");
}

/// splitmix64.
#[derive(Debug)]
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    pub fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % ((hi - lo) as u64 + 1)) as i64
    }
}

fn spec(inst: Instance, name: &str) -> SignalSpec {
    *inst
        .signals()
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("{inst} has no signal {name}"))
}

/// Builds the message of `inst` whose signal `s` has raw value `raw(s)`
/// (the CRC is whatever encode computes). Fields are filled by signal name.
pub fn build(inst: Instance, raw: &mut dyn FnMut(&SignalSpec) -> i64) -> Message {
    let mut r = |name: &str| raw(&spec(inst, name));
    let phys = |name: &str, v: i64| spec(inst, name).phys_from_raw(v);
    let axis = match inst.node {
        Node::Ecu(a) => Some(a),
        Node::Runtime => None,
    };
    let rotary = axis.is_some_and(|a| a.is_rotary());
    let (pos, vel) = if rotary {
        ("Angle", "AngularVelocity")
    } else {
        ("Stroke", "StrokeVelocity")
    };
    let bits = |r: &mut dyn FnMut(&str) -> i64, names: &[&str]| {
        names
            .iter()
            .enumerate()
            .fold(0u8, |acc, (i, n)| acc | ((r(n) as u8 & 1) << i))
    };
    match inst.kind {
        MessageKind::Setpoint => {
            let ff = if rotary { "Torque" } else { "Force" };
            Message::Setpoint(Setpoint {
                axis: axis.unwrap(),
                counter: r("E2eCounter") as u8,
                mode: SetpointMode::from_raw(r("Mode")).unwrap(),
                position: phys(pos, r(pos)),
                velocity: phys(vel, r(vel)),
                feed_forward: phys(ff, r(ff)),
            })
        }
        MessageKind::AxisFeedback => Message::AxisFeedback(AxisFeedback {
            axis: axis.unwrap(),
            counter: r("E2eCounter") as u8,
            mode: SetpointMode::from_raw(r("Mode")).unwrap(),
            position: phys(pos, r(pos)),
            velocity: phys(vel, r(vel)),
            status: AxisStatus::from_bits(bits(
                &mut r,
                &[
                    "InPosition",
                    "AtLimitLow",
                    "AtLimitHigh",
                    "SetpointTimeout",
                    "SetpointE2eError",
                    "EStopLatched",
                    "Saturated",
                    "ValveFault",
                ],
            )),
        }),
        MessageKind::ValveFeedback => Message::ValveFeedback(ValveFeedback {
            axis: axis.unwrap(),
            counter: r("E2eCounter") as u8,
            pressure_a: phys("PressureA", r("PressureA")),
            pressure_b: phys("PressureB", r("PressureB")),
            spool: phys("Spool", r("Spool")),
            faults: ValveFaults::from_bits(bits(
                &mut r,
                &[
                    "PressureSensorAFault",
                    "PressureSensorBFault",
                    "PositionSensorFault",
                    "SpoolFault",
                    "OverPressure",
                    "SupplyPressureLow",
                    "OverTemperature",
                    "BusErrorPassive",
                ],
            )),
        }),
        MessageKind::Heartbeat => Message::Heartbeat(Heartbeat {
            node: inst.node,
            state: NodeState::from_raw(r("State")).unwrap(),
            counter: r("HeartbeatCounter") as u8,
            can_rx_errors: r("CanRxErrorCounter") as u8,
            can_tx_errors: r("CanTxErrorCounter") as u8,
            crc_errors: r("E2eCrcErrors") as u32,
            sequence_errors: r("E2eSequenceErrors") as u32,
            timeouts: r("E2eTimeouts") as u32,
            rejected_frames: r("RejectedFrames") as u32,
        }),
        MessageKind::EmergencyStop => Message::EmergencyStop(EmergencyStop {
            sender: inst.node,
            active: r("Active") != 0,
            reason: StopReason::from_raw(r("Reason")).unwrap(),
            counter: r("EStopCounter") as u8,
        }),
        MessageKind::CycleMarker => Message::CycleMarker(CycleMarker {
            event: CycleEvent::from_raw(r("Event")).unwrap(),
            cycle: r("CycleNumber") as u32,
            elapsed: phys("Elapsed", r("Elapsed")),
        }),
        MessageKind::SupervisorStatus => Message::SupervisorStatus(SupervisorStatus {
            state: NodeState::from_raw(r("State")).unwrap(),
            estop_latched: r("EStopLatched") != 0,
            hold_reason: HoldReason::from_raw(r("HoldReason")).unwrap(),
            reason_axis: match r("ReasonAxis") {
                0 => None,
                n => can_io::Axis::from_index(n as usize - 1),
            },
            speed_scale: phys("SpeedScale", r("SpeedScale")),
            counter: r("StatusCounter") as u8,
        }),
    }
}

/// The three value sets every message is tested at: all signals at their
/// minimum, all at their maximum, and `n_random` random draws. Returns the
/// message and the raw value chosen for every signal (CRC excluded).
pub fn samples(
    inst: Instance,
    n_random: usize,
    rng: &mut Rng,
) -> Vec<(Message, Vec<(&'static str, i64)>)> {
    let mut out = Vec::new();
    for case in 0..2 + n_random {
        let mut chosen = Vec::new();
        let msg = build(inst, &mut |s: &SignalSpec| {
            let v = match case {
                0 => s.raw_min,
                1 => s.raw_max,
                _ => rng.range(s.raw_min, s.raw_max),
            };
            chosen.push((s.name, v));
            v
        });
        out.push((msg, chosen));
    }
    out
}
