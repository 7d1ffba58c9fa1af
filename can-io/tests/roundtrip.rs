//! Codec properties: every message round-trips, out-of-range values follow
//! their signal's policy, and every kind of bad input gives its typed error.

mod common;

use can_io::{
    classify, decode, encode, AddressError, Addresses, Axis, DecodeError, EmergencyStop,
    EncodeError, Frame, Heartbeat, Instance, Message, MessageKind, Node, NodeState, Policy,
    Setpoint, SetpointMode, StopReason, INSTANCES,
};
use common::{build, Rng};
use embedded_can::{ExtendedId, Frame as _, StandardId};
use proptest::prelude::*;

fn boom_setpoint() -> Setpoint {
    Setpoint {
        axis: Axis::Boom,
        counter: 3,
        mode: SetpointMode::Track,
        position: 1.0,
        velocity: 0.5,
        feed_forward: -20_000.0,
    }
}

proptest! {
    #[test]
    fn every_message_round_trips(seed in any::<u64>()) {
        let addrs = Addresses::DEFAULT;
        let mut rng = Rng(seed);
        for inst in INSTANCES {
            let msg = build(inst, &mut |s| rng.range(s.raw_min, s.raw_max));
            let frame = encode(&msg, &addrs).unwrap();
            prop_assert_eq!(classify(&frame, &addrs).unwrap(), inst);
            let back = decode(&frame, &addrs).unwrap();
            prop_assert_eq!(back, msg);
            prop_assert_eq!(encode(&back, &addrs).unwrap(), frame);
        }
    }

    #[test]
    fn round_trips_with_any_valid_address_set(rt in 0u8..0xFE, e in prop::array::uniform4(0u8..0xFE), seed in any::<u64>()) {
        let Ok(addrs) = Addresses::new(rt, e) else { return Ok(()) };
        let mut rng = Rng(seed);
        for inst in INSTANCES {
            let msg = build(inst, &mut |s| rng.range(s.raw_min, s.raw_max));
            let frame = encode(&msg, &addrs).unwrap();
            prop_assert_eq!(decode(&frame, &addrs).unwrap(), msg);
        }
    }

    #[test]
    fn scaled_values_follow_their_policy(v in any::<f32>(), inst_i in 0..INSTANCES.len(), sig_i in 0usize..16) {
        let inst = INSTANCES[inst_i];
        let Some(s) = inst.signals().get(sig_i) else { return Ok(()) };
        match s.raw_from_phys(v) {
            Ok(raw) => {
                prop_assert!(raw >= s.raw_min && raw <= s.raw_max);
                let clamped = f64::from(v).clamp(s.min(), s.max());
                let back = s.phys_from_raw_f64(raw);
                prop_assert!((back - clamped).abs() <= s.factor * 0.5 + 1e-6 * clamped.abs(),
                    "{}.{}: {} -> {} ({})", inst, s.name, v, back, raw);
                let in_range = f64::from(v) >= s.min() - s.factor / 2.0 && f64::from(v) < s.max() + s.factor / 2.0;
                prop_assert!(in_range || s.policy == Policy::Saturate);
            }
            Err(EncodeError::NotFinite { signal }) => {
                prop_assert!(v.is_nan());
                prop_assert_eq!(signal, s.name);
            }
            Err(EncodeError::OutOfRange { signal }) => {
                prop_assert_ne!(s.policy, Policy::Saturate);
                prop_assert_eq!(signal, s.name);
            }
        }
    }
}

#[test]
fn setpoint_golden_frame() {
    // By hand: ID = prio 2 | PF 0xEF | DA boom 0x22 | SA runtime 0x10;
    // byte1 = mode 1 << 4 | counter 3; stroke 1.0 m / 50 µm = 20000 = 0x4E20;
    // velocity 0.5 / 0.0001 = 5000 = 0x1388; force -20000 / 50 = -400 = 0xFE70.
    let f = encode(&Message::Setpoint(boom_setpoint()), &Addresses::DEFAULT).unwrap();
    assert_eq!(f.raw_id(), 0x08EF_2210);
    assert!(f.is_extended());
    assert_eq!(&f.data8()[1..], &[0x13, 0x20, 0x4E, 0x88, 0x13, 0x70, 0xFE]);
}

#[test]
fn heartbeat_golden_frame_and_saturating_counters() {
    let hb = Heartbeat {
        node: Node::Ecu(Axis::Stick),
        state: NodeState::Hold,
        counter: 7,
        can_rx_errors: 1,
        can_tx_errors: 2,
        crc_errors: 1000,
        sequence_errors: 4,
        timeouts: 256,
        rejected_frames: 9,
    };
    let f = encode(&Message::Heartbeat(hb), &Addresses::DEFAULT).unwrap();
    assert_eq!(f.raw_id(), 0x10FF_2023);
    assert_eq!(f.data8(), &[3, 7, 1, 2, 255, 4, 255, 9]);
    let Message::Heartbeat(back) = decode(&f, &Addresses::DEFAULT).unwrap() else {
        panic!()
    };
    assert_eq!((back.crc_errors, back.timeouts), (255, 255));
}

#[test]
fn encode_rejects_or_saturates_per_signal() {
    let a = Addresses::DEFAULT;
    let sp = |f: fn(&mut Setpoint)| {
        let mut s = boom_setpoint();
        f(&mut s);
        encode(&Message::Setpoint(s), &a)
    };
    assert_eq!(
        sp(|s| s.position = 3.5),
        Err(EncodeError::OutOfRange { signal: "Stroke" })
    );
    assert_eq!(
        sp(|s| s.position = -0.01),
        Err(EncodeError::OutOfRange { signal: "Stroke" })
    );
    assert_eq!(
        sp(|s| s.position = f32::NAN),
        Err(EncodeError::NotFinite { signal: "Stroke" })
    );
    assert_eq!(
        sp(|s| s.velocity = f32::NAN),
        Err(EncodeError::NotFinite {
            signal: "StrokeVelocity"
        })
    );
    assert_eq!(
        sp(|s| s.counter = 16),
        Err(EncodeError::OutOfRange {
            signal: "E2eCounter"
        })
    );
    let Message::Setpoint(sat) = decode(&sp(|s| s.velocity = 9.0).unwrap(), &a).unwrap() else {
        panic!()
    };
    assert_eq!(sat.velocity, 2.0);
    let Message::Setpoint(sat) =
        decode(&sp(|s| s.feed_forward = f32::NEG_INFINITY).unwrap(), &a).unwrap()
    else {
        panic!()
    };
    assert_eq!(sat.feed_forward, -1_500_000.0);
    let swing = Setpoint {
        axis: Axis::Swing,
        position: 3.2,
        ..boom_setpoint()
    };
    assert_eq!(
        encode(&Message::Setpoint(swing), &a),
        Err(EncodeError::OutOfRange { signal: "Angle" })
    );
}

fn ext(raw: u32, data: &[u8]) -> Frame {
    Frame::new(ExtendedId::new(raw).unwrap(), data).unwrap()
}

#[test]
fn bad_frames_get_typed_errors() {
    let a = Addresses::DEFAULT;
    let good = encode(&Message::Setpoint(boom_setpoint()), &a).unwrap();
    let inst = Instance {
        kind: MessageKind::Setpoint,
        node: Node::Ecu(Axis::Boom),
    };

    let std = Frame::new(StandardId::new(0x123).unwrap(), &[0; 8]).unwrap();
    assert_eq!(decode(&std, &a), Err(DecodeError::StandardId { id: 0x123 }));
    let rtr = Frame::new_remote(ExtendedId::new(good.raw_id()).unwrap(), 8).unwrap();
    assert_eq!(
        decode(&rtr, &a),
        Err(DecodeError::RemoteFrame { id: good.raw_id() })
    );
    for dlc in 0..8 {
        let short = ext(good.raw_id(), &good.data8()[..dlc]);
        assert_eq!(
            decode(&short, &a),
            Err(DecodeError::WrongDlc {
                instance: inst,
                dlc: dlc as u8
            })
        );
    }
    // Unknown: foreign PGN, a setpoint to the runtime, a wrong priority, an unknown source.
    for id in [
        0x18FE_F100,
        0x08EF_1010,
        0x0CEF_2210,
        0x08EF_2211,
        0x10FF_2099,
    ] {
        assert_eq!(
            decode(&ext(id, good.data8()), &a),
            Err(DecodeError::UnknownId { id })
        );
    }
    // Every single-bit corruption of the payload is caught by the CRC.
    for bit in 0..64 {
        let mut d = *good.data8();
        d[bit / 8] ^= 1 << (bit % 8);
        assert!(
            matches!(decode(&ext(good.raw_id(), &d), &a), Err(DecodeError::CrcMismatch { instance, .. }) if instance == inst),
            "bit {bit}"
        );
    }
    // A stick setpoint payload under the boom ID fails: different data ID.
    let stick = encode(
        &Message::Setpoint(Setpoint {
            axis: Axis::Stick,
            ..boom_setpoint()
        }),
        &a,
    )
    .unwrap();
    assert!(matches!(
        decode(&ext(good.raw_id(), stick.data8()), &a),
        Err(DecodeError::CrcMismatch { .. })
    ));
}

#[test]
fn out_of_range_raw_values_are_rejected_on_decode() {
    let a = Addresses::DEFAULT;
    // Stroke raw 65535 (> 64000) with a valid CRC.
    let inst = Instance {
        kind: MessageKind::Setpoint,
        node: Node::Ecu(Axis::Boom),
    };
    let mut d = [0u8, 0x13, 0xFF, 0xFF, 0, 0, 0, 0];
    d[0] = can_io::crc::e2e_crc(inst.data_id().unwrap(), &d[1..]);
    let f = ext(inst.id(&a).as_raw(), &d);
    assert_eq!(
        decode(&f, &a),
        Err(DecodeError::OutOfRange {
            instance: inst,
            signal: "Stroke",
            raw: 65535
        })
    );
    // Mode 5 is undefined.
    let mut d = [0u8, 0x53, 0, 0, 0, 0, 0, 0];
    d[0] = can_io::crc::e2e_crc(inst.data_id().unwrap(), &d[1..]);
    let f = ext(inst.id(&a).as_raw(), &d);
    assert_eq!(
        decode(&f, &a),
        Err(DecodeError::OutOfRange {
            instance: inst,
            signal: "Mode",
            raw: 5
        })
    );
    // Heartbeat state 9 is undefined (no CRC on heartbeats).
    let hb = Instance {
        kind: MessageKind::Heartbeat,
        node: Node::Runtime,
    };
    let f = ext(hb.id(&a).as_raw(), &[9, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(
        decode(&f, &a),
        Err(DecodeError::OutOfRange {
            instance: hb,
            signal: "State",
            raw: 9
        })
    );
}

#[test]
fn an_estop_with_an_unknown_reason_still_decodes_as_a_stop() {
    let a = Addresses::DEFAULT;
    let stops: Vec<Instance> = INSTANCES
        .iter()
        .copied()
        .filter(|i| i.kind == MessageKind::EmergencyStop)
        .collect();
    assert_eq!(stops.len(), 5, "runtime and four ECUs");
    for inst in stops {
        let id = inst.id(&a).as_raw();
        for reason in 0..=255u8 {
            for active in [1u8, 0] {
                // Active = bit 0, Reason = byte 1, EStopCounter = byte 2.
                let f = ext(id, &[active, reason, 42, 0, 0, 0, 0, 0]);
                let want = StopReason::from_raw(reason.into()).unwrap_or(StopReason::Unspecified);
                assert_eq!(
                    decode(&f, &a),
                    Ok(Message::EmergencyStop(EmergencyStop {
                        sender: inst.node,
                        active: active == 1,
                        reason: want,
                        counter: 42,
                    })),
                    "{inst} active {active} reason {reason}"
                );
            }
        }
        // Only the reason is lenient: the frame's shape is still checked.
        let short = ext(id, &[1, 9, 42]);
        assert_eq!(
            decode(&short, &a),
            Err(DecodeError::WrongDlc {
                instance: inst,
                dlc: 3
            })
        );
        let rtr = Frame::new_remote(ExtendedId::new(id).unwrap(), 8).unwrap();
        assert_eq!(decode(&rtr, &a), Err(DecodeError::RemoteFrame { id }));
    }
    // And every other enum stays strict, e.g. the supervisor's hold reason.
    let sup = Instance {
        kind: MessageKind::SupervisorStatus,
        node: Node::Runtime,
    };
    let f = ext(sup.id(&a).as_raw(), &[0, 9, 0, 0, 0, 0, 0, 0]);
    assert_eq!(
        decode(&f, &a),
        Err(DecodeError::OutOfRange {
            instance: sup,
            signal: "HoldReason",
            raw: 9
        })
    );
}

#[test]
fn address_sets_are_validated() {
    assert_eq!(
        Addresses::new(0x10, [0x21, 0x22, 0x10, 0x24]),
        Err(AddressError::Duplicate {
            a: Node::Runtime,
            b: Node::Ecu(Axis::Stick),
            address: 0x10
        })
    );
    assert_eq!(
        Addresses::new(0xFE, [0x21, 0x22, 0x23, 0x24]),
        Err(AddressError::Reserved {
            node: Node::Runtime,
            address: 0xFE
        })
    );
    let a = Addresses::new(0x05, [0x06, 0x07, 0x08, 0x09]).unwrap();
    assert_eq!(a.axis_at(0x08), Some(Axis::Stick));
    assert_eq!(a.node_at(0x05), Some(Node::Runtime));
    assert_eq!(a.node_at(0x10), None);
}
