//! In-process bus: broadcast semantics, arbitration and timing (simulated
//! clock, so every assertion on time is exact bus arithmetic, not a wall
//! clock measurement), and each injected fault.

use can_io::transport::inproc::{
    frame_bits, BusConfig, BusNode, Faults, InProcError, InProcessBus,
};
use can_io::{
    classify, decode, encode, Addresses, Axis, BusEvent, CanTransport, DecodeError, E2eReceiver,
    E2eSender, E2eStatus, Frame, Message, Rx, Setpoint, SetpointMode, Timestamp,
};
use embedded_can::ExtendedId;
use std::time::Duration;

const FRAME_US: u64 = 320; // 160 worst-case bits of an 8-byte extended frame at 500 kbit/s

fn ext(id: u32) -> Frame {
    Frame::with_data8(ExtendedId::new(id).unwrap(), [id as u8; 8])
}

fn setpoint(tx: &mut E2eSender) -> Frame {
    let sp = Setpoint {
        axis: Axis::Stick,
        counter: tx.next_counter(),
        mode: SetpointMode::Track,
        position: 1.5,
        velocity: 0.2,
        feed_forward: 1000.0,
    };
    encode(&Message::Setpoint(sp), &Addresses::DEFAULT).unwrap()
}

fn frames(node: &mut BusNode) -> Vec<(Timestamp, Frame)> {
    let mut out = Vec::new();
    while let Some(r) = node.try_recv().unwrap() {
        if let Rx::Frame(f) = r.rx {
            out.push((r.at, f));
        }
    }
    out
}

fn sim() -> (InProcessBus, BusNode, BusNode, BusNode) {
    let bus = InProcessBus::new(BusConfig::simulated());
    let a = bus.connect("a");
    let b = bus.connect("b");
    let c = bus.connect("c");
    (bus, a, b, c)
}

#[test]
fn frame_length_model() {
    assert_eq!(frame_bits(&ext(1)), 160);
    assert_eq!(FRAME_US, frame_bits(&ext(1)) * 1_000_000 / 500_000);
}

#[test]
fn every_node_but_the_sender_sees_every_frame() {
    let (bus, mut a, mut b, mut c) = sim();
    a.send(&ext(0x100)).unwrap();
    b.send(&ext(0x200)).unwrap();
    bus.advance(10_000);
    let ids = |v: Vec<(Timestamp, Frame)>| v.iter().map(|(_, f)| f.raw_id()).collect::<Vec<_>>();
    assert_eq!(ids(frames(&mut a)), vec![0x200]);
    assert_eq!(ids(frames(&mut b)), vec![0x100]);
    assert_eq!(ids(frames(&mut c)), vec![0x100, 0x200]);
}

#[test]
fn arbitration_orders_contending_frames_by_id_and_time() {
    let (bus, mut a, mut b, mut c) = sim();
    let t0 = bus.now().as_micros();
    a.send(&ext(0x18FF_0000)).unwrap(); // takes the idle bus at once
    a.send(&ext(0x1CFF_0000)).unwrap(); // waits ...
    b.send(&ext(0x04FF_0000)).unwrap(); // ... and loses to this one
    bus.advance(5_000);
    let got: Vec<(u64, u32)> = frames(&mut c)
        .iter()
        .map(|(t, f)| (t.as_micros() - t0, f.raw_id()))
        .collect();
    assert_eq!(
        got,
        vec![
            (FRAME_US, 0x18FF_0000),
            (2 * FRAME_US, 0x04FF_0000),
            (3 * FRAME_US, 0x1CFF_0000)
        ]
    );
}

#[test]
fn simulated_recv_timeout_consumes_simulated_time() {
    let (bus, mut a, mut b, _c) = sim();
    let t0 = bus.now();
    assert_eq!(b.recv_timeout(Duration::from_millis(2)).unwrap(), None);
    assert_eq!(bus.now().micros_since(t0), 2_000);
    a.send(&ext(0x42)).unwrap();
    let r = b.recv_timeout(Duration::from_millis(5)).unwrap().unwrap();
    assert_eq!(r.at.micros_since(t0), 2_000 + FRAME_US);
    assert_eq!(r.rx, Rx::Frame(ext(0x42)));
}

#[test]
fn drop_rate_loses_frames_and_e2e_counts_them() {
    let (bus, mut a, mut b, _c) = sim();
    let mut tx = E2eSender::new();
    let mut rx = E2eReceiver::new(0x0A12, 1_000_000, bus.now());
    // One clean frame first: a loss before the first reception is invisible.
    a.send(&setpoint(&mut tx)).unwrap();
    bus.advance(1_000);
    assert_eq!(
        rx.check(Some(frames(&mut b)[0].1.data8()), bus.now()),
        E2eStatus::Ok
    );
    bus.set_faults(
        a.id(),
        Faults {
            drop_rate: 0.3,
            ..Faults::default()
        },
    );
    for _ in 0..1000 {
        a.send(&setpoint(&mut tx)).unwrap();
        bus.advance(1_000);
        for (t, f) in frames(&mut b) {
            let st = rx.check(Some(f.data8()), t);
            assert!(
                matches!(st, E2eStatus::Ok | E2eStatus::WrongSequence { .. }),
                "{st:?}"
            );
        }
    }
    // One clean frame at the end, so that trailing losses become visible too.
    bus.set_faults(a.id(), Faults::default());
    a.send(&setpoint(&mut tx)).unwrap();
    bus.advance(1_000);
    for (t, f) in frames(&mut b) {
        assert!(rx.check(Some(f.data8()), t).is_usable());
    }
    let dropped = bus.stats().dropped;
    assert!(
        dropped > 200 && dropped < 400,
        "dropped {dropped} of 1000 at rate 0.3"
    );
    // Runs of 7+ lost frames would be OutOfOrder (jump beyond
    // MAX_DELTA_COUNTER; with a sane timeout, the timeout's job); at rate 0.3
    // they do not occur in this seeded run, so the sums agree.
    assert_eq!(u64::from(rx.counters().lost_frames), dropped);
    assert_eq!(
        u64::from(rx.counters().ok + rx.counters().wrong_sequence),
        1002 - dropped
    );
}

#[test]
fn dropping_everything_leads_to_timeout() {
    let (bus, mut a, _b, mut c) = sim();
    bus.set_faults(
        a.id(),
        Faults {
            drop_rate: 1.0,
            ..Faults::default()
        },
    );
    let mut tx = E2eSender::new();
    let mut rx = E2eReceiver::new(0x0A12, 30_000, bus.now());
    let mut last = E2eStatus::Ok;
    for _ in 0..10 {
        a.send(&setpoint(&mut tx)).unwrap();
        bus.advance(10_000);
        assert!(frames(&mut c).is_empty());
        last = rx.check(None, bus.now());
    }
    assert_eq!(last, E2eStatus::Timeout);
    assert_eq!(bus.stats().dropped, 10);
}

#[test]
fn corruption_is_caught_by_the_e2e_crc() {
    let (bus, mut a, mut b, _c) = sim();
    bus.set_faults(
        a.id(),
        Faults {
            corrupt_rate: 1.0,
            ..Faults::default()
        },
    );
    let mut tx = E2eSender::new();
    let mut rx = E2eReceiver::new(0x0A12, 1_000_000, bus.now());
    for _ in 0..200 {
        let sent = setpoint(&mut tx);
        a.send(&sent).unwrap();
        bus.advance(1_000);
        let got = frames(&mut b);
        assert_eq!(got.len(), 1);
        let (t, f) = got[0];
        let flipped: u32 = f
            .data8()
            .iter()
            .zip(sent.data8())
            .map(|(x, y)| (x ^ y).count_ones())
            .sum();
        assert_eq!(flipped, 1);
        assert_eq!(rx.check(Some(f.data8()), t), E2eStatus::CrcError);
        assert!(matches!(
            decode(&f, &Addresses::DEFAULT),
            Err(DecodeError::CrcMismatch { .. })
        ));
    }
    assert_eq!(bus.stats().corrupted, 200);
    assert_eq!(rx.counters().crc_error, 200);
}

#[test]
fn delay_and_jitter_postpone_delivery() {
    let (bus, mut a, mut b, _c) = sim();
    bus.set_faults(
        a.id(),
        Faults {
            delay_us: 5_000,
            jitter_us: 2_000,
            ..Faults::default()
        },
    );
    for i in 0..50 {
        let t0 = bus.now();
        a.send(&ext(0x100 + i)).unwrap();
        assert_eq!(b.recv_timeout(Duration::from_micros(4_000)).unwrap(), None);
        let r = b.recv_timeout(Duration::from_millis(10)).unwrap().unwrap();
        let dt = r.at.micros_since(t0);
        assert!(
            (5_000 + FRAME_US..=7_000 + FRAME_US).contains(&dt),
            "delivered after {dt} µs"
        );
        bus.advance(10_000);
    }
}

#[test]
fn an_absurd_delay_holds_the_frame_back_instead_of_overflowing() {
    let (bus, mut a, mut b, _c) = sim();
    for faults in [
        Faults {
            delay_us: u64::MAX,
            ..Faults::default()
        },
        Faults {
            jitter_us: u64::MAX,
            delay_us: u64::MAX / 2,
            ..Faults::default()
        },
    ] {
        bus.set_faults(a.id(), faults);
        a.send(&ext(0x100)).unwrap();
        assert_eq!(b.recv_timeout(Duration::from_millis(50)).unwrap(), None);
    }
    // The held-back frames lose nothing else: a fault-free sender still
    // gets through, and the bus clock keeps running.
    bus.set_faults(a.id(), Faults::default());
    let t0 = bus.now();
    a.send(&ext(0x200)).unwrap();
    let r = b.recv_timeout(Duration::from_millis(10)).unwrap().unwrap();
    assert_eq!(r.rx, Rx::Frame(ext(0x200)));
    assert_eq!(r.at.micros_since(t0), FRAME_US);
}

#[test]
fn babbling_node_starves_lower_priority_traffic_until_it_stops() {
    let (bus, mut a, mut b, c) = sim();
    let mut tx = E2eSender::new();
    let mut rx = E2eReceiver::new(0x0A12, 30_000, bus.now());
    // Babbling with a higher-priority (lower) ID than the setpoints.
    bus.set_babbling(c.id(), Some(ext(0x0000_0001)));
    let mut queue_full = false;
    let mut statuses = Vec::new();
    for _ in 0..100 {
        match a.send(&setpoint(&mut tx)) {
            Ok(()) => {}
            Err(InProcError::TxQueueFull) => queue_full = true,
            Err(e) => panic!("{e}"),
        }
        bus.advance(10_000);
        let ours: Vec<_> = frames(&mut b)
            .into_iter()
            .filter(|(_, f)| f.raw_id() != 1)
            .collect();
        assert!(ours.is_empty(), "a setpoint got through a babbling idiot");
        statuses.push(rx.check(None, bus.now()));
    }
    assert!(queue_full, "the sender's queue never filled");
    assert_eq!(statuses.last(), Some(&E2eStatus::Timeout));
    assert!(bus.stats().babbled > 1000);
    // Babble stops: the queued setpoints drain and the stream recovers.
    bus.set_babbling(c.id(), None);
    bus.advance(100_000);
    let ours: Vec<_> = frames(&mut b)
        .into_iter()
        .filter(|(_, f)| f.raw_id() != 1)
        .collect();
    assert!(!ours.is_empty());
    // The timeout was reported, so the first frame restarts the sequence.
    assert_eq!(rx.check(Some(ours[0].1.data8()), ours[0].0), E2eStatus::Ok);
    for (t, f) in &ours[1..] {
        assert!(rx.check(Some(f.data8()), *t).is_usable());
    }
}

#[test]
fn babbling_with_a_lower_priority_id_loses_arbitration() {
    let (bus, mut a, mut b, c) = sim();
    bus.set_babbling(c.id(), Some(ext(0x1FFF_FFFF)));
    let mut tx = E2eSender::new();
    for _ in 0..20 {
        a.send(&setpoint(&mut tx)).unwrap();
        bus.advance(2_000);
    }
    let ours = frames(&mut b)
        .into_iter()
        .filter(|(_, f)| f.raw_id() != 0x1FFF_FFFF)
        .count();
    assert_eq!(ours, 20);
}

#[test]
fn bus_off_node_is_off_the_bus_until_restarted() {
    let (bus, mut a, mut b, mut c) = sim();
    bus.set_bus_off(a.id(), true);
    let ev = a.try_recv().unwrap().unwrap();
    assert_eq!(ev.rx, Rx::Bus(BusEvent::BusOff));
    assert_eq!(a.send(&ext(0x10)), Err(InProcError::BusOff));
    b.send(&ext(0x20)).unwrap();
    bus.advance(5_000);
    assert!(frames(&mut a).is_empty(), "a bus-off node received a frame");
    assert_eq!(frames(&mut c).len(), 1);
    bus.set_bus_off(a.id(), false);
    assert_eq!(
        a.try_recv().unwrap().unwrap().rx,
        Rx::Bus(BusEvent::Restarted)
    );
    a.send(&ext(0x30)).unwrap();
    bus.advance(5_000);
    assert_eq!(frames(&mut b).len(), 1);
}

#[test]
fn injected_controller_events_are_delivered() {
    let (bus, a, _b, _c) = sim();
    let mut a = a;
    bus.inject_event(a.id(), BusEvent::ErrorPassive);
    assert_eq!(
        a.try_recv().unwrap().unwrap().rx,
        Rx::Bus(BusEvent::ErrorPassive)
    );
    assert_eq!(a.try_recv().unwrap(), None);
}

#[test]
fn full_receive_queue_overflows_and_counts() {
    let bus = InProcessBus::new(BusConfig {
        rx_capacity: 5,
        ..BusConfig::simulated()
    });
    let mut a = bus.connect("a");
    let mut b = bus.connect("b");
    for i in 0..20 {
        a.send(&ext(i)).unwrap();
    }
    bus.advance(100_000);
    assert_eq!(frames(&mut b).len(), 5);
    assert_eq!(bus.stats().rx_overflows, 15);
}

#[test]
fn disconnected_nodes_receive_nothing_and_are_skipped() {
    let (bus, mut a, b, mut c) = sim();
    drop(b);
    a.send(&ext(0x55)).unwrap();
    bus.advance(1_000);
    assert_eq!(frames(&mut c).len(), 1);
}

#[test]
fn wall_clock_bus_delivers_across_threads() {
    let bus = InProcessBus::new(BusConfig::default());
    let mut a = bus.connect("runtime");
    let mut b = bus.connect("ecu");
    let handle = std::thread::spawn(move || {
        // Generous timeout: it only bounds a failing run, nothing is timed.
        let r = b.recv_timeout(Duration::from_secs(5)).unwrap();
        r.map(|r| r.rx)
    });
    let mut tx = E2eSender::new();
    let f = setpoint(&mut tx);
    a.send(&f).unwrap();
    assert_eq!(handle.join().unwrap(), Some(Rx::Frame(f)));
    assert!(classify(&f, &Addresses::DEFAULT).is_ok());
}
