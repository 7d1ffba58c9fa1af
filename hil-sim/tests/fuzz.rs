//! No NaN ever enters the plant state: random setpoint streams (valid,
//! extreme, out of range) mixed with garbage frames (random IDs and bytes,
//! setpoint IDs with random payloads) over the in-process bus. Every frame
//! is accounted for by every ECU, and garbage never gives an ECU a target.

mod common;

use can_io::{
    classify, decode, Addresses, CanTransport, DecodeError, Frame, Message, MessageKind, Node,
    Setpoint, SetpointMode,
};
use common::*;
use hil_sim::ecu::ValveEcu;
use hil_sim::rig::LockStep;
use hil_sim::stream::{SetpointStreamer, AXES};
use proptest::prelude::*;

#[derive(Debug, Clone)]
enum Action {
    Setpoint {
        axis: usize,
        position: f32,
        velocity: f32,
        force: f32,
        hold: bool,
    },
    Raw {
        id: u32,
        data: [u8; 8],
    },
    SetpointIdGarbage {
        axis: usize,
        data: [u8; 8],
    },
    /// Random bytes on the ID of any message of the protocol (feedback,
    /// heartbeat, e-stop, cycle marker, ...), `can_io::INSTANCES[inst]`.
    KnownIdGarbage {
        inst: usize,
        data: [u8; 8],
    },
    Silence,
}

fn action() -> impl Strategy<Value = Action> {
    prop_oneof![
        4 => (0usize..4, -4.0f32..4.0, -3.0f32..3.0, -1e6f32..1e6, any::<bool>()).prop_map(
            |(axis, position, velocity, force, hold)| Action::Setpoint { axis, position, velocity, force, hold }
        ),
        2 => (0u32..(1 << 29), any::<[u8; 8]>()).prop_map(|(id, data)| Action::Raw { id, data }),
        2 => (0usize..4, any::<[u8; 8]>()).prop_map(|(axis, data)| Action::SetpointIdGarbage { axis, data }),
        1 => (0usize..can_io::INSTANCES.len(), any::<[u8; 8]>()).prop_map(|(inst, data)| Action::KnownIdGarbage { inst, data }),
        1 => Just(Action::Silence),
    ]
}

/// What one ECU has counted: (rejected frames, E2E-discarded setpoints,
/// accepted setpoints).
fn counts<T: CanTransport>(e: &ValveEcu<T>) -> (u64, u64, u64) {
    (
        u64::from(e.rejected_frames()),
        e.stats().e2e_discarded,
        e.stats().setpoints,
    )
}

/// What ECU `axis` must count for `frame`, from the protocol's own
/// `classify` / `decode` (the bus delivers every frame to every ECU, so a
/// frame is accounted for by each of them): `Some(c)` = exactly the counts
/// `c`; `None` = a well-formed setpoint of its own stream, which its E2E
/// receiver either accepts or discards (counter), exactly one of the two.
///
/// - An ID of no message, or a frame that does not decode: rejected, except
/// - a CRC mismatch on the ECU's own setpoint stream: E2E-discarded (the
///   E2E receiver's `CrcError`; it puts the ECU in the safe state);
/// - a frame that decodes, of a stream the ECU does not watch: nothing (a
///   valid message for someone else).
///
/// Garbage (a frame that does not decode) is never accepted.
fn expected(frame: &Frame, axis: usize, addrs: &Addresses) -> Option<(u64, u64, u64)> {
    let Ok(inst) = classify(frame, addrs) else {
        return Some((1, 0, 0));
    };
    let own = inst.kind == MessageKind::Setpoint && inst.is_received_by(Node::Ecu(AXES[axis]));
    match (own, decode(frame, addrs)) {
        (true, Ok(_)) => None,
        (true, Err(DecodeError::CrcMismatch { .. })) => Some((0, 1, 0)),
        (_, Err(_)) => Some((1, 0, 0)),
        (false, Ok(_)) => Some((0, 0, 0)),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn no_nan_enters_the_plant(actions in proptest::collection::vec(action(), 20..60)) {
        let cfg = config();
        let p = plant(&cfg, "hard", MID);
        let acts = *p.actuators();
        let relief = p.relief_pressure();
        let mut ls = LockStep::new(p);
        let mut rt = SetpointStreamer::new(ls.connect("fuzzer"), acts, Addresses::DEFAULT);
        let addrs = Addresses::DEFAULT;
        let mut counter = [0u8; 4];
        let (mut garbage, mut garbage_discarded, mut crc_garbage) = (0u32, 0u32, 0u32);
        for a in &actions {
            // The frame this action puts on the bus (None: nothing sent), and
            // whether it is garbage (a random payload or ID).
            let mut sent: Option<(Frame, bool)> = None;
            match *a {
                Action::Setpoint { axis, position, velocity, force, hold } => {
                    counter[axis] = (counter[axis] + 1) % 16;
                    let sp = Setpoint {
                        axis: AXES[axis], counter: counter[axis],
                        mode: if hold { SetpointMode::Hold } else { SetpointMode::Track },
                        position, velocity, feed_forward: force,
                    };
                    // Out-of-range positions are rejected by the encoder (typed error), not sent.
                    if let Ok(f) = can_io::encode(&Message::Setpoint(sp), &addrs) {
                        if rt.transport_mut().send(&f).is_ok() {
                            sent = Some((f, false));
                        }
                    }
                }
                Action::Raw { id, data } => {
                    if let Some(eid) = embedded_can::ExtendedId::new(id) {
                        let f = Frame::with_data8(eid, data);
                        if rt.transport_mut().send(&f).is_ok() {
                            sent = Some((f, true));
                        }
                    }
                }
                Action::SetpointIdGarbage { axis, data } => {
                    let sp = rt.setpoints(&MID, &[0.0; 4], &[0.0; 4])[axis];
                    let f = can_io::encode(&Message::Setpoint(sp), &addrs).unwrap();
                    if let Some(eid) = embedded_can::ExtendedId::new(f.raw_id()) {
                        let f = Frame::with_data8(eid, data);
                        if rt.transport_mut().send(&f).is_ok() {
                            sent = Some((f, true));
                        }
                    }
                }
                Action::KnownIdGarbage { inst, data } => {
                    let f = Frame::with_data8(can_io::INSTANCES[inst].id(&addrs), data);
                    if rt.transport_mut().send(&f).is_ok() {
                        sent = Some((f, true));
                    }
                }
                Action::Silence => {}
            }
            let before: Vec<_> = ls.rig.ecus.iter().map(counts).collect();
            let estop_before: Vec<_> = ls.rig.ecus.iter().map(|e| e.estop_latched()).collect();
            for _ in 0..10 {
                ls.step().unwrap();
                let st = ls.rig.plant.state();
                prop_assert!(st.is_finite(), "non-finite state {:?}", st);
                for ax in &st.axes {
                    prop_assert!(ax.p_a >= 0.0 && ax.p_a <= relief && ax.p_b >= 0.0 && ax.p_b <= relief);
                    prop_assert!(ax.spool.abs() <= 1.0);
                }
            }
            // Every ECU's counters moved by this action's frame alone (the
            // ECUs' own feedback and heartbeats decode and are not counted).
            for (j, e) in ls.rig.ecus.iter().enumerate() {
                let (b, n) = (before[j], counts(e));
                let delta = (n.0 - b.0, n.1 - b.1, n.2 - b.2);
                let Some((f, is_garbage)) = &sent else {
                    prop_assert_eq!(delta, (0, 0, 0), "ECU {} counted a frame nobody sent", j);
                    continue;
                };
                match expected(f, j, &addrs) {
                    Some(c) => prop_assert_eq!(delta, c, "ECU {} on {:?}", j, f),
                    None => prop_assert!(
                        delta == (0, 1, 0) || delta == (0, 0, 1),
                        "ECU {} on its own well-formed setpoint {:?}: {:?}", j, f, delta
                    ),
                }
                // A discarded setpoint puts the ECU in the safe state: its
                // spool command is centred (the next good setpoint ends it,
                // and none came in these 10 ms). Garbage never latches an e-stop.
                if delta.1 == 1 {
                    garbage_discarded += (*is_garbage && decode(f, &addrs).is_err()) as u32;
                    prop_assert!(e.in_safe_state(), "ECU {} discarded {:?} but is not safe", j, f);
                    prop_assert_eq!(ls.rig.plant.spool_commands()[j], 0.0, "ECU {} moves its spool after a discarded setpoint", j);
                }
                if *is_garbage && decode(f, &addrs).is_err() {
                    prop_assert_eq!(e.estop_latched(), estop_before[j], "garbage latched an e-stop on ECU {}", j);
                }
            }
            if let Some((f, true)) = &sent {
                garbage += 1;
                let setpoint_id = classify(f, &addrs).is_ok_and(|i| i.kind == MessageKind::Setpoint);
                crc_garbage += (setpoint_id && matches!(decode(f, &addrs), Err(DecodeError::CrcMismatch { .. }))) as u32;
            }
        }
        // Every garbage frame went out, and each one on a setpoint ID whose
        // CRC fails was E2E-discarded by the ECU of that axis.
        let n_garbage = actions
            .iter()
            .filter(|a| matches!(a, Action::Raw { .. } | Action::SetpointIdGarbage { .. } | Action::KnownIdGarbage { .. }))
            .count();
        prop_assert_eq!(garbage as usize, n_garbage, "every garbage frame was sent");
        prop_assert_eq!(garbage_discarded, crc_garbage, "setpoint-ID garbage E2E-discarded");
    }
}

#[test]
fn non_finite_spool_commands_are_rejected() {
    let cfg = config();
    let mut p = plant(&cfg, "soft", MID);
    p.set_spool_commands([f64::NAN, f64::INFINITY, 0.5, f64::NEG_INFINITY]);
    assert_eq!(p.spool_commands(), [0.0, 0.0, 0.5, 0.0]);
    assert_eq!(p.stats().rejected_commands, 3);
    p.advance(0.1).unwrap();
    assert!(p.state().is_finite());
    let mut bad = *p.state();
    bad.axes[2].p_a = f64::NAN;
    assert_eq!(p.set_state(bad), Err(hil_sim::PlantError::InvalidState));
    assert!(p.state().is_finite());
}
