//! The per-node receive path: routing to E2E streams, rejection counting,
//! per-cycle status, and a runtime + four ECUs on the in-process bus.

use can_io::transport::inproc::{BusConfig, Faults, InProcessBus};
use can_io::{
    encode, Addresses, Axis, AxisFeedback, AxisStatus, CanTransport, DecodeError, E2eSender,
    E2eStatus, Frame, Heartbeat, Inbound, Inbox, Instance, Message, MessageKind, Node, NodeState,
    Rx, Setpoint, SetpointMode, Timestamp,
};
use embedded_can::{ExtendedId, Frame as _};

const TIMEOUT: u64 = 30_000;

fn feedback(axis: Axis, counter: u8) -> Frame {
    let fb = AxisFeedback {
        axis,
        counter,
        mode: SetpointMode::Track,
        position: if axis.is_rotary() { 0.3 } else { 1.1 },
        velocity: 0.0,
        status: AxisStatus::IN_POSITION,
    };
    encode(&Message::AxisFeedback(fb), &Addresses::DEFAULT).unwrap()
}

fn fb_inst(axis: Axis) -> Instance {
    Instance {
        kind: MessageKind::AxisFeedback,
        node: Node::Ecu(axis),
    }
}

#[test]
fn runtime_inbox_routes_checks_and_counts() {
    let a = Addresses::DEFAULT;
    let mut inbox = Inbox::for_node(Node::Runtime, a, TIMEOUT, Timestamp(0));
    let watched = inbox.end_cycle(Timestamp(1)).iter().flatten().count();
    assert_eq!(watched, 8, "axis + valve feedback of four axes");

    let f = feedback(Axis::Boom, 0);
    assert!(matches!(
        inbox.receive(&f, Timestamp(10)),
        Ok(Inbound::Message {
            e2e: Some(E2eStatus::Ok),
            ..
        })
    ));
    assert_eq!(
        inbox.receive(&f, Timestamp(20)),
        Ok(Inbound::Discarded {
            instance: fb_inst(Axis::Boom),
            e2e: E2eStatus::Repeated
        })
    );
    let mut bad = *feedback(Axis::Boom, 1).data8();
    bad[4] ^= 1;
    let bad = Frame::new(ExtendedId::new(f.raw_id()).unwrap(), &bad).unwrap();
    assert_eq!(
        inbox.receive(&bad, Timestamp(30)),
        Ok(Inbound::Discarded {
            instance: fb_inst(Axis::Boom),
            e2e: E2eStatus::CrcError
        })
    );
    // Malformed frames: typed error and counted.
    let unknown = Frame::new(ExtendedId::new(0x18FE_F100).unwrap(), &[0; 8]).unwrap();
    assert_eq!(
        inbox.receive(&unknown, Timestamp(40)),
        Err(DecodeError::UnknownId { id: 0x18FE_F100 })
    );
    let short = Frame::new(ExtendedId::new(f.raw_id()).unwrap(), &[0; 3]).unwrap();
    assert!(matches!(
        inbox.receive(&short, Timestamp(50)),
        Err(DecodeError::WrongDlc { dlc: 3, .. })
    ));
    // Unprotected messages pass without an E2E status.
    let hb = Heartbeat {
        node: Node::Ecu(Axis::Swing),
        state: NodeState::Ready,
        counter: 1,
        can_rx_errors: 0,
        can_tx_errors: 0,
        crc_errors: 0,
        sequence_errors: 0,
        timeouts: 0,
        rejected_frames: 0,
    };
    let hbf = encode(&Message::Heartbeat(hb), &a).unwrap();
    assert_eq!(
        inbox.receive(&hbf, Timestamp(60)),
        Ok(Inbound::Message {
            message: Message::Heartbeat(hb),
            e2e: None
        })
    );
    assert_eq!(inbox.rejected().unknown_id, 1);
    assert_eq!(inbox.rejected().wrong_dlc, 1);
    assert_eq!(inbox.heartbeat_counts(), (1, 1, 0, 2));

    // Cycle report: boom's last frame was the CRC error; the rest saw nothing.
    let report = inbox.end_cycle(Timestamp(100));
    for s in report.iter().flatten() {
        let want = if s.instance == fb_inst(Axis::Boom) {
            E2eStatus::CrcError
        } else {
            E2eStatus::NoNewData
        };
        assert_eq!(s.status, want, "{}", s.instance);
    }
    let report = inbox.end_cycle(Timestamp(100 + TIMEOUT + 1));
    assert!(report
        .iter()
        .flatten()
        .all(|s| s.status == E2eStatus::Timeout));
}

#[test]
fn ecu_inbox_watches_only_its_setpoint() {
    let a = Addresses::DEFAULT;
    let mut inbox = Inbox::for_node(Node::Ecu(Axis::Stick), a, TIMEOUT, Timestamp(0));
    let watched: Vec<Instance> = inbox
        .end_cycle(Timestamp(1))
        .iter()
        .flatten()
        .map(|s| s.instance)
        .collect();
    assert_eq!(
        watched,
        vec![Instance {
            kind: MessageKind::Setpoint,
            node: Node::Ecu(Axis::Stick)
        }]
    );
    let sp = |axis| Setpoint {
        axis,
        counter: 5,
        mode: SetpointMode::Hold,
        position: 0.2,
        velocity: 0.0,
        feed_forward: 0.0,
    };
    let own = encode(&Message::Setpoint(sp(Axis::Stick)), &a).unwrap();
    let other = encode(&Message::Setpoint(sp(Axis::Bucket)), &a).unwrap();
    assert!(matches!(
        inbox.receive(&own, Timestamp(5)),
        Ok(Inbound::Message {
            e2e: Some(E2eStatus::Ok),
            ..
        })
    ));
    assert!(matches!(
        inbox.receive(&other, Timestamp(5)),
        Ok(Inbound::Message { e2e: None, .. })
    ));
    // An unwatched protected frame is still CRC-checked by decode.
    let mut d = *other.data8();
    d[7] ^= 0x80;
    let bad = Frame::new(ExtendedId::new(other.raw_id()).unwrap(), &d).unwrap();
    assert!(matches!(
        inbox.receive(&bad, Timestamp(6)),
        Err(DecodeError::CrcMismatch { .. })
    ));
    assert_eq!(inbox.rejected().crc_mismatch, 1);
}

#[test]
fn a_late_duplicate_is_discarded_as_out_of_order_and_counted() {
    let mut inbox = Inbox::for_node(Node::Runtime, Addresses::DEFAULT, TIMEOUT, Timestamp(0));
    for (c, at) in [(0, 10_000), (1, 20_000)] {
        assert!(matches!(
            inbox.receive(&feedback(Axis::Bucket, c), Timestamp(at)),
            Ok(Inbound::Message {
                e2e: Some(E2eStatus::Ok),
                ..
            })
        ));
    }
    assert_eq!(
        inbox.receive(&feedback(Axis::Bucket, 0), Timestamp(21_000)),
        Ok(Inbound::Discarded {
            instance: fb_inst(Axis::Bucket),
            e2e: E2eStatus::OutOfOrder
        })
    );
    assert!(matches!(
        inbox.receive(&feedback(Axis::Bucket, 2), Timestamp(30_000)),
        Ok(Inbound::Message {
            e2e: Some(E2eStatus::Ok),
            ..
        })
    ));
    // Heartbeat: a sequence error, nothing rejected.
    assert_eq!(inbox.heartbeat_counts(), (0, 1, 0, 0));
}

#[test]
fn a_stream_of_corrupted_frames_is_reported_and_counted_as_timed_out() {
    // The README: Timeout = no accepted frame for longer than the timeout,
    // also while corrupted frames keep arriving.
    const PERIOD: u64 = 10_000;
    let mut inbox = Inbox::for_node(Node::Runtime, Addresses::DEFAULT, TIMEOUT, Timestamp(0));
    let boom = fb_inst(Axis::Boom);
    inbox
        .receive(&feedback(Axis::Boom, 0), Timestamp(PERIOD))
        .unwrap();
    inbox.end_cycle(Timestamp(PERIOD));
    let mut statuses = Vec::new();
    for k in 1..=6u64 {
        let at = Timestamp((k + 1) * PERIOD);
        let f = feedback(Axis::Boom, k as u8);
        let mut d = *f.data8();
        d[6] ^= 0x04;
        let bad = Frame::new(ExtendedId::new(f.raw_id()).unwrap(), &d).unwrap();
        assert_eq!(
            inbox.receive(&bad, at),
            Ok(Inbound::Discarded {
                instance: boom,
                e2e: E2eStatus::CrcError
            })
        );
        let report = inbox.end_cycle(at);
        statuses.push(
            report
                .iter()
                .flatten()
                .find(|s| s.instance == boom)
                .unwrap()
                .status,
        );
    }
    use E2eStatus::{CrcError as C, Timeout as T};
    assert_eq!(statuses, [C, C, C, T, T, T]);
    let c = *inbox.receiver(&boom).unwrap().counters();
    assert_eq!((c.crc_error, c.timeout), (6, 3));
    // Heartbeat: 6 CRC errors; timeouts of boom (3) plus the seven streams
    // that stayed silent since the start (from 40 ms: 4 cycles each).
    assert_eq!(inbox.heartbeat_counts(), (6, 0, 3 + 7 * 4, 0));
}

fn setpoint(axis: Axis, counter: u8) -> Frame {
    let sp = Setpoint {
        axis,
        counter,
        mode: SetpointMode::Track,
        position: 0.4,
        velocity: 0.05,
        feed_forward: 0.0,
    };
    encode(&Message::Setpoint(sp), &Addresses::DEFAULT).unwrap()
}

/// `f` with signal `signal` set to `raw` and the E2E CRC recomputed: a frame
/// a faulty sender sealed correctly.
fn resealed(f: &Frame, signal: &str, raw: i64) -> Frame {
    can_io::resealed_with_raw(f, &Addresses::DEFAULT, signal, raw).unwrap()
}

#[test]
fn undecodable_frames_with_a_good_crc_do_not_feed_the_e2e_receiver() {
    const PERIOD: u64 = 10_000;
    let a = Addresses::DEFAULT;
    let inst = Instance {
        kind: MessageKind::Setpoint,
        node: Node::Ecu(Axis::Stick),
    };
    let mut inbox = Inbox::for_node(Node::Ecu(Axis::Stick), a, TIMEOUT, Timestamp(0));
    assert!(matches!(
        inbox.receive(&setpoint(Axis::Stick, 0), Timestamp(PERIOD)),
        Ok(Inbound::Message {
            e2e: Some(E2eStatus::Ok),
            ..
        })
    ));
    inbox.end_cycle(Timestamp(PERIOD));
    // From now on the sender seals frames with Mode = 2 (undefined), counter
    // running on: the CRC is good, the values are not.
    let mut statuses = Vec::new();
    for k in 1..=8u64 {
        let at = Timestamp((k + 1) * PERIOD);
        let f = resealed(&setpoint(Axis::Stick, k as u8), "Mode", 2);
        assert_eq!(
            can_io::crc::e2e_crc(inst.data_id().unwrap(), &f.data8()[1..]),
            f.data8()[0]
        );
        assert_eq!(
            inbox.receive(&f, at),
            Err(DecodeError::OutOfRange {
                instance: inst,
                signal: "Mode",
                raw: 2
            })
        );
        let st = inbox.end_cycle(at);
        let st = st.iter().flatten().next().unwrap();
        assert_eq!(st.instance, inst);
        statuses.push(st.status);
    }
    // Like silence: the last accepted frame was at 10 ms, so the stream is
    // NoNewData up to 40 ms and Timeout from 50 ms on.
    let want: Vec<E2eStatus> = (1..=8u64)
        .map(|k| {
            if k * PERIOD > TIMEOUT {
                E2eStatus::Timeout
            } else {
                E2eStatus::NoNewData
            }
        })
        .collect();
    assert_eq!(statuses, want);
    assert_eq!(inbox.rejected().out_of_range, 8);
    let c = *inbox.receiver(&inst).unwrap().counters();
    assert_eq!((c.ok, c.timeout, c.no_new_data), (1, 5, 3));
    let (_, _, timeouts, rejected) = inbox.heartbeat_counts();
    assert_eq!((timeouts, rejected), (5, 8));
    // A good frame restarts the sequence.
    assert!(matches!(
        inbox.receive(&setpoint(Axis::Stick, 9), Timestamp(10 * PERIOD)),
        Ok(Inbound::Message {
            e2e: Some(E2eStatus::Ok),
            ..
        })
    ));
    // Bad CRC and bad values: the CRC is what the stream reports.
    let mut d = *resealed(&setpoint(Axis::Stick, 10), "Mode", 2).data8();
    d[0] ^= 0x01;
    let both = Frame::with_data8(ExtendedId::new(inst.id(&a).as_raw()).unwrap(), d);
    assert_eq!(
        inbox.receive(&both, Timestamp(11 * PERIOD)),
        Ok(Inbound::Discarded {
            instance: inst,
            e2e: E2eStatus::CrcError
        })
    );
    assert_eq!(inbox.rejected().out_of_range, 8);
}

#[test]
fn undecodable_feedback_times_out_on_the_runtime_side() {
    // The runtime's feedback path: an ECU sending valid-CRC axis feedback
    // with an undefined Mode must look like a silent ECU, not a live one.
    let a = Addresses::DEFAULT;
    let mut inbox = Inbox::for_node(Node::Runtime, a, TIMEOUT, Timestamp(0));
    let boom = fb_inst(Axis::Boom);
    let mut last = None;
    for k in 0..10u64 {
        let at = Timestamp((k + 1) * 10_000);
        let f = feedback(Axis::Boom, k as u8);
        let f = if k == 0 { f } else { resealed(&f, "Mode", 3) };
        let r = inbox.receive(&f, at);
        assert_eq!(r.is_ok(), k == 0, "frame {k}: {r:?}");
        last = inbox
            .end_cycle(at)
            .iter()
            .flatten()
            .find(|s| s.instance == boom)
            .map(|s| s.status);
    }
    assert_eq!(last, Some(E2eStatus::Timeout));
    assert_eq!(inbox.receiver(&boom).unwrap().counters().ok, 1);
}

#[test]
fn runtime_sees_a_lossy_ecu_on_the_bus() {
    let bus = InProcessBus::new(BusConfig::simulated());
    let mut runtime = bus.connect("runtime");
    let mut ecus: Vec<_> = Axis::ALL
        .iter()
        .map(|a| (*a, bus.connect(a.name()), E2eSender::new()))
        .collect();
    bus.set_faults(
        ecus[2].1.id(),
        Faults {
            drop_rate: 1.0,
            ..Faults::default()
        },
    ); // stick goes silent
    let mut inbox = Inbox::for_node(Node::Runtime, Addresses::DEFAULT, TIMEOUT, bus.now());
    let mut last = Vec::new();
    for _cycle in 0..10 {
        for (axis, node, tx) in ecus.iter_mut() {
            node.send(&feedback(*axis, tx.next_counter())).unwrap();
        }
        bus.advance(10_000);
        while let Some(r) = runtime.try_recv().unwrap() {
            if let Rx::Frame(f) = r.rx {
                inbox.receive(&f, r.at).unwrap();
            }
        }
        last = inbox
            .end_cycle(bus.now())
            .iter()
            .flatten()
            .copied()
            .collect();
    }
    for s in &last {
        let want = match s.instance {
            i if i == fb_inst(Axis::Stick) => E2eStatus::Timeout,
            i if i.kind == MessageKind::AxisFeedback => E2eStatus::Ok,
            _ => E2eStatus::Timeout, // no ECU sends valve feedback in this test
        };
        assert_eq!(s.status, want, "{}", s.instance);
    }
}
