//! The E2E receiver state machine: every status, its counter, and the
//! data-ID masquerade property.

use can_io::crc::e2e_crc;
use can_io::e2e::{wrap_safe_timeout_us, COUNTER_MODULUS, MAX_DELTA_COUNTER, MAX_TIMEOUT_PERIODS};
use can_io::{
    encode, Addresses, Axis, AxisFeedback, AxisStatus, E2eReceiver, E2eSender, E2eStatus, Instance,
    Message, MessageKind, Node, SetpointMode, Timestamp, INSTANCES,
};

const TIMEOUT_US: u64 = 30_000;
const PERIOD_US: u64 = 10_000;

fn frame(counter: u8) -> [u8; 8] {
    let fb = AxisFeedback {
        axis: Axis::Bucket,
        counter,
        mode: SetpointMode::Track,
        position: 0.5,
        velocity: -0.1,
        status: AxisStatus::IN_POSITION,
    };
    *encode(&Message::AxisFeedback(fb), &Addresses::DEFAULT)
        .unwrap()
        .data8()
}

fn receiver() -> E2eReceiver {
    let inst = Instance {
        kind: MessageKind::AxisFeedback,
        node: Node::Ecu(Axis::Bucket),
    };
    E2eReceiver::for_instance(inst, TIMEOUT_US, Timestamp(0)).unwrap()
}

fn t(n: u64) -> Timestamp {
    Timestamp(n * PERIOD_US)
}

#[test]
fn in_sequence_frames_are_ok_across_the_counter_wrap() {
    let mut rx = receiver();
    let mut tx = E2eSender::new();
    for i in 1..=40 {
        assert_eq!(
            rx.check(Some(&frame(tx.next_counter())), t(i)),
            E2eStatus::Ok,
            "frame {i}"
        );
    }
    assert_eq!(rx.counters().ok, 40);
    assert_eq!(rx.counters().total(), 40);
}

/// A sender at `PERIOD_US` that loses `lost` frames after 3 delivered ones:
/// the statuses of the frame after the gap and of the one after it.
fn after_a_loss(timeout_us: u64, lost: u64) -> (E2eStatus, E2eStatus) {
    let inst = Instance {
        kind: MessageKind::AxisFeedback,
        node: Node::Ecu(Axis::Bucket),
    };
    let mut rx = E2eReceiver::for_instance(inst, timeout_us, Timestamp(0)).unwrap();
    let mut tx = E2eSender::new();
    for i in 1..=3 {
        assert_eq!(
            rx.check(Some(&frame(tx.next_counter())), t(i)),
            E2eStatus::Ok
        );
    }
    for _ in 0..lost {
        tx.next_counter();
    }
    let k = 4 + lost;
    let first = rx.check(Some(&frame(tx.next_counter())), t(k));
    let second = rx.check(Some(&frame(tx.next_counter())), t(k + 1));
    (first, second)
}

#[test]
fn a_timeout_past_the_counter_wrap_hides_a_loss_and_the_wrap_safe_one_reports_it() {
    // 300 ms at 10 ms frames: 16 lost frames come back as one in sequence,
    // 20 as 4.
    assert_eq!(after_a_loss(300_000, 16).0, E2eStatus::Ok);
    assert_eq!(
        after_a_loss(300_000, 20).0,
        E2eStatus::WrongSequence { lost: 4 }
    );
    let safe = wrap_safe_timeout_us(300_000, PERIOD_US);
    assert_eq!(safe, MAX_TIMEOUT_PERIODS * PERIOD_US);
    // The gap restarts the sequence: reported as a timeout, then in order.
    for lost in [14, 15, 16, 20, 31] {
        assert_eq!(
            after_a_loss(safe, lost),
            (E2eStatus::Timeout, E2eStatus::Ok),
            "{lost} lost"
        );
    }
    // Within the bound the timeout is the one asked for.
    assert_eq!(wrap_safe_timeout_us(100_000, PERIOD_US), 100_000);
    assert_eq!(wrap_safe_timeout_us(u64::MAX, u64::MAX), u64::MAX);
}

#[test]
fn repeated_frame_is_reported_and_counted() {
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(4)), t(1)), E2eStatus::Ok);
    assert_eq!(rx.check(Some(&frame(4)), t(2)), E2eStatus::Repeated);
    assert_eq!(rx.check(Some(&frame(5)), t(3)), E2eStatus::Ok);
    assert_eq!(rx.counters().repeated, 1);
    assert!(!E2eStatus::Repeated.is_usable());
}

#[test]
fn wrong_sequence_reports_the_number_of_lost_frames() {
    assert_eq!(MAX_DELTA_COUNTER, 7);
    for lost in 1..MAX_DELTA_COUNTER {
        let mut rx = receiver();
        assert_eq!(rx.check(Some(&frame(14)), t(1)), E2eStatus::Ok);
        let next = (14 + lost + 1) % COUNTER_MODULUS;
        assert_eq!(
            rx.check(Some(&frame(next)), t(2)),
            E2eStatus::WrongSequence { lost }
        );
        // The sequence resynchronises on the new frame.
        assert_eq!(rx.check(Some(&frame((next + 1) % 16)), t(3)), E2eStatus::Ok);
        assert_eq!(rx.counters().wrong_sequence, 1);
        assert_eq!(rx.counters().lost_frames, u32::from(lost));
    }
}

#[test]
fn a_frame_one_step_behind_is_out_of_order_not_fourteen_lost() {
    // A reordering gateway (or a replay) delivers counter 4 again, 1 ms
    // after counter 5: jump 15, which must not pass for 14 lost frames.
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(4)), t(1)), E2eStatus::Ok);
    assert_eq!(rx.check(Some(&frame(5)), t(2)), E2eStatus::Ok);
    let late = Timestamp(t(2).0 + 1_000);
    assert_eq!(rx.check(Some(&frame(4)), late), E2eStatus::OutOfOrder);
    assert!(!E2eStatus::OutOfOrder.is_usable());
    // The sequence stayed on 5.
    assert_eq!(rx.check(Some(&frame(6)), t(3)), E2eStatus::Ok);
    let c = rx.counters();
    assert_eq!(
        (c.ok, c.out_of_order, c.wrong_sequence, c.lost_frames),
        (3, 1, 0, 0)
    );
    assert_eq!(c.total(), 4);
}

#[test]
fn jumps_beyond_the_maximum_are_out_of_order_and_do_not_resynchronise() {
    for delta in MAX_DELTA_COUNTER + 1..COUNTER_MODULUS {
        let mut rx = receiver();
        assert_eq!(rx.check(Some(&frame(14)), t(1)), E2eStatus::Ok);
        let odd = (14 + delta) % COUNTER_MODULUS;
        assert_eq!(
            rx.check(Some(&frame(odd)), t(2)),
            E2eStatus::OutOfOrder,
            "delta {delta}"
        );
        // Judged against 14, not against the odd frame.
        assert_eq!(
            rx.check(Some(&frame(15)), t(2)),
            E2eStatus::Ok,
            "delta {delta}"
        );
        assert_eq!(rx.counters().out_of_order, 1);
    }
}

#[test]
fn out_of_order_frames_do_not_refresh_the_timeout() {
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(0)), t(1)), E2eStatus::Ok);
    // Old frames keep arriving (counter 8..=10: jumps 8..=10 from 0).
    for (i, c) in [(2, 8), (3, 9), (4, 10)] {
        assert_eq!(rx.check(Some(&frame(c)), t(i)), E2eStatus::OutOfOrder);
    }
    // 40 ms after the last accepted frame: timed out as if silent.
    assert_eq!(rx.check(None, t(5)), E2eStatus::Timeout);
    // After the timeout any new frame restarts the sequence.
    assert_eq!(rx.check(Some(&frame(12)), t(6)), E2eStatus::Ok);
    assert_eq!(rx.check(Some(&frame(13)), t(7)), E2eStatus::Ok);
}

#[test]
fn corrupted_frame_is_a_crc_error_and_does_not_disturb_the_sequence() {
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(0)), t(1)), E2eStatus::Ok);
    let mut bad = frame(1);
    bad[5] ^= 0x10;
    assert_eq!(rx.check(Some(&bad), t(2)), E2eStatus::CrcError);
    assert_eq!(rx.check(Some(&frame(1)), t(2)), E2eStatus::Ok);
    assert_eq!(rx.counters().crc_error, 1);
}

#[test]
fn no_new_data_then_timeout_then_restart() {
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(0)), t(1)), E2eStatus::Ok);
    assert_eq!(rx.check(None, t(2)), E2eStatus::NoNewData);
    assert_eq!(rx.check(None, t(4)), E2eStatus::NoNewData); // exactly at the limit
    assert_eq!(rx.check(None, t(5)), E2eStatus::Timeout);
    assert_eq!(rx.check(None, t(6)), E2eStatus::Timeout);
    // Counter 9 after the gap: the history is void, the sequence restarts.
    assert_eq!(rx.check(Some(&frame(9)), t(7)), E2eStatus::Ok);
    assert_eq!(rx.check(Some(&frame(10)), t(8)), E2eStatus::Ok);
    let c = rx.counters();
    assert_eq!((c.no_new_data, c.timeout, c.ok), (2, 2, 3));
}

#[test]
fn never_receiving_times_out_from_construction() {
    let mut rx = receiver();
    assert_eq!(rx.check(None, t(3)), E2eStatus::NoNewData);
    assert_eq!(rx.check(None, t(4)), E2eStatus::Timeout);
}

#[test]
fn late_frame_reports_an_unobserved_timeout() {
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(0)), t(1)), E2eStatus::Ok);
    assert_eq!(rx.check(Some(&frame(1)), t(10)), E2eStatus::Timeout);
    assert_eq!(rx.check(Some(&frame(2)), t(11)), E2eStatus::Ok);
}

#[test]
fn stuck_sender_repeating_one_frame_times_out() {
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(3)), t(1)), E2eStatus::Ok);
    for i in 2..=4 {
        assert_eq!(rx.check(Some(&frame(3)), t(i)), E2eStatus::Repeated);
    }
    for i in 5..=8 {
        assert_eq!(
            rx.check(Some(&frame(3)), t(i)),
            E2eStatus::Timeout,
            "cycle {i}"
        );
    }
}

#[test]
fn unusable_frames_do_not_hold_off_the_timeout_at_the_cycle_check() {
    // Frames keep arriving every cycle, but none is accepted after the one
    // at 10 ms: corrupted or repeated. The cycle status turns Timeout 30 ms
    // later, like silence, and each frame stays counted.
    let mut corrupt = frame(1);
    corrupt[5] ^= 0x10;
    for (what, bad, frame_status) in [
        ("corrupted", corrupt, E2eStatus::CrcError),
        ("repeated", frame(0), E2eStatus::Repeated),
    ] {
        let mut rx = receiver();
        assert_eq!(rx.check(Some(&frame(0)), t(1)), E2eStatus::Ok);
        assert_eq!(rx.end_cycle(t(1)), E2eStatus::Ok);
        let mut cycle = Vec::new();
        for i in 2..=8 {
            let st = rx.check(Some(&bad), t(i));
            // A repeated frame's own check reports the timeout too.
            let expect = if frame_status == E2eStatus::Repeated && i > 4 {
                E2eStatus::Timeout
            } else {
                frame_status
            };
            assert_eq!(st, expect, "{what}, cycle {i}");
            cycle.push(rx.end_cycle(t(i)));
        }
        let (fs, to) = (frame_status, E2eStatus::Timeout);
        assert_eq!(cycle, [fs, fs, fs, to, to, to, to], "{what}");
        let c = rx.counters();
        assert_eq!(c.timeout, 4, "{what}: one timeout per cycle");
        if frame_status == E2eStatus::CrcError {
            assert_eq!(c.crc_error, 7, "every corrupted frame counted");
        } else {
            assert_eq!(c.repeated, 3);
        }
        // The timeout was reported: the next good frame restarts the sequence.
        assert_eq!(rx.check(Some(&frame(5)), t(9)), E2eStatus::Ok, "{what}");
        assert_eq!(rx.end_cycle(t(9)), E2eStatus::Ok, "{what}");
    }
}

#[test]
fn an_out_of_order_frame_does_not_hold_off_the_timeout_at_the_cycle_check() {
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(0)), t(1)), E2eStatus::Ok);
    // 29 ms after the last accepted frame: within the timeout.
    let at = Timestamp(t(1).0 + TIMEOUT_US - 1_000);
    assert_eq!(rx.check(Some(&frame(15)), at), E2eStatus::OutOfOrder);
    // The cycle ends 31 ms after it.
    let end = Timestamp(t(1).0 + TIMEOUT_US + 1_000);
    assert_eq!(rx.end_cycle(end), E2eStatus::Timeout);
    let c = rx.counters();
    assert_eq!((c.out_of_order, c.timeout), (1, 1));
    // Reported, so the next frame restarts the sequence.
    assert_eq!(rx.check(Some(&frame(4)), t(5)), E2eStatus::Ok);
}

#[test]
fn end_cycle_without_frames_is_check_none() {
    let mut rx = receiver();
    assert_eq!(rx.check(Some(&frame(0)), t(1)), E2eStatus::Ok);
    assert_eq!(rx.end_cycle(t(1)), E2eStatus::Ok);
    assert_eq!(rx.end_cycle(t(4)), E2eStatus::NoNewData);
    assert_eq!(rx.end_cycle(t(5)), E2eStatus::Timeout);
    let c = rx.counters();
    assert_eq!((c.ok, c.no_new_data, c.timeout, c.total()), (1, 1, 1, 3));
}

#[test]
fn frames_of_every_other_stream_fail_the_crc() {
    // For every pair of protected streams, a payload sealed for one fails the
    // other's check. The CRC is affine, so the CRC difference of two data
    // IDs does not depend on the payload: checking one payload per pair
    // covers them all; we check a few anyway.
    let streams: Vec<Instance> = INSTANCES
        .iter()
        .copied()
        .filter(|i| i.data_id().is_some())
        .collect();
    let payloads: [[u8; 7]; 3] = [[0; 7], [0xFF; 7], [1, 2, 3, 4, 5, 6, 7]];
    for a in &streams {
        for b in &streams {
            let (ia, ib) = (a.data_id().unwrap(), b.data_id().unwrap());
            let diff0 = e2e_crc(ia, &payloads[0]) ^ e2e_crc(ib, &payloads[0]);
            for p in &payloads {
                let mut d = [0u8; 8];
                d[1..].copy_from_slice(p);
                d[0] = e2e_crc(ia, p);
                let mut rx = E2eReceiver::new(ib, TIMEOUT_US, Timestamp(0));
                let st = rx.check(Some(&d), t(1));
                assert_eq!(st == E2eStatus::CrcError, a != b, "{a} as {b}");
                assert_eq!(e2e_crc(ia, p) ^ e2e_crc(ib, p), diff0, "affine");
            }
        }
    }
}
