//! ECU behaviour on the in-process bus in lock-step: safe state on setpoint
//! timeout, E2E errors and emergency stop; clamped setpoints are flagged
//! and give no acceleration; the force feed-forward spans the cylinders'
//! forces and does not kick the arm when tracking starts.

mod common;

use can_io::transport::inproc::BusNode;
use can_io::{
    decode, encode, Addresses, Axis, AxisStatus, CanTransport, CycleEvent, Inbound, Inbox, Message,
    Node, Rx, Setpoint, SetpointMode,
};
use common::*;
use hil_sim::rig::LockStep;
use hil_sim::stream::SetpointStreamer;

fn rig() -> (LockStep, SetpointStreamer<BusNode>, Inbox) {
    let cfg = config();
    let p = plant(&cfg, "soft", MID);
    let acts = *p.actuators();
    let ls = LockStep::new(p);
    let rt = SetpointStreamer::new(ls.connect("runtime"), acts, Addresses::DEFAULT);
    let inbox = Inbox::for_node(Node::Runtime, Addresses::DEFAULT, 50_000, ls.bus.now());
    (ls, rt, inbox)
}

/// Latest boom AxisFeedback status seen by the runtime node.
fn boom_status(rt: &mut SetpointStreamer<BusNode>, inbox: &mut Inbox) -> Option<AxisStatus> {
    let mut last = None;
    while let Ok(Some(r)) = rt.transport_mut().try_recv() {
        if let Rx::Frame(f) = r.rx {
            let x = inbox.receive(&f, r.at);
            if let Ok(Inbound::Message {
                message: Message::AxisFeedback(fb),
                ..
            }) = x
            {
                if fb.axis == can_io::Axis::Boom {
                    last = Some(fb.status);
                }
            }
        }
    }
    last
}

/// Streams setpoints that raise the boom for `ms` control periods.
fn stream(ls: &mut LockStep, rt: &mut SetpointStreamer<BusNode>, ms: u64, boom_target: f32) {
    for k in 0..ms {
        if k % 10 == 0 {
            let mut sps = rt.setpoints(&MID, &[0.0; 4], &[0.0; 4]);
            sps[1].position = boom_target;
            for sp in sps {
                rt.send_message(&Message::Setpoint(sp)).unwrap();
            }
        }
        ls.step().unwrap();
    }
}

#[test]
fn setpoint_timeout_centres_the_spool_and_holds_the_load() {
    let (mut ls, mut rt, mut inbox) = rig();
    let s0 = ls.rig.plant.actuators()[1].displacement(MID[1]).s as f32;
    stream(&mut ls, &mut rt, 300, s0 + 0.3);
    assert!(!ls.rig.ecus[1].in_safe_state());
    assert!(
        ls.rig.plant.state().axes[1].spool.abs() > 0.1,
        "boom moving"
    );
    ls.run(60).unwrap(); // 60 ms of silence > 50 ms timeout
    assert!(ls.rig.ecus[1].in_safe_state());
    let st = boom_status(&mut rt, &mut inbox).expect("feedback");
    assert!(st.contains(AxisStatus::SETPOINT_TIMEOUT));
    ls.run(500).unwrap();
    let q = ls.rig.plant.state().q[1];
    ls.run(1000).unwrap();
    assert_eq!(ls.rig.plant.spool_commands()[1], 0.0);
    assert!(ls.rig.plant.state().axes[1].spool.abs() < 1e-6);
    assert!((ls.rig.plant.state().q[1] - q).abs() < 1e-3, "load held");
    // A new setpoint stream resumes tracking.
    stream(&mut ls, &mut rt, 50, s0);
    assert!(!ls.rig.ecus[1].in_safe_state());
}

#[test]
fn emergency_stop_latches_every_ecu() {
    let (mut ls, mut rt, mut inbox) = rig();
    let s0 = ls.rig.plant.actuators()[1].displacement(MID[1]).s as f32;
    stream(&mut ls, &mut rt, 200, s0 + 0.3);
    rt.emergency_stop().unwrap();
    stream(&mut ls, &mut rt, 300, s0 + 0.3); // setpoints keep coming
    for e in &ls.rig.ecus {
        assert!(e.estop_latched() && e.in_safe_state());
    }
    assert_eq!(ls.rig.plant.spool_commands(), [0.0; 4]);
    let st = boom_status(&mut rt, &mut inbox).expect("feedback");
    assert!(st.contains(AxisStatus::ESTOP_LATCHED));
}

#[test]
fn emergency_stop_with_an_unknown_reason_latches_every_ecu() {
    let (mut ls, mut rt, _) = rig();
    let s0 = ls.rig.plant.actuators()[1].displacement(MID[1]).s as f32;
    stream(&mut ls, &mut rt, 200, s0 + 0.3);
    assert!(!ls.rig.ecus[1].in_safe_state());
    // A runtime e-stop whose Reason (byte 1) is 9: not in the table (0..=5),
    // e.g. from a newer sender. Active alone must latch it.
    let stop = can_io::EmergencyStop {
        sender: Node::Runtime,
        active: true,
        reason: can_io::StopReason::Operator,
        counter: 1,
    };
    let f = can_io::encode(&Message::EmergencyStop(stop), &Addresses::DEFAULT).unwrap();
    let mut d = *f.data8();
    d[1] = 9;
    let f = can_io::Frame::with_data8(embedded_can::ExtendedId::new(f.raw_id()).unwrap(), d);
    rt.transport_mut().send(&f).unwrap();
    stream(&mut ls, &mut rt, 100, s0 + 0.3); // setpoints keep coming
    for e in &ls.rig.ecus {
        assert!(e.estop_latched() && e.in_safe_state(), "{:?}", e.axis());
        assert_eq!(e.rejected_frames(), 0, "{:?}", e.axis());
    }
    assert_eq!(ls.rig.plant.spool_commands(), [0.0; 4]);
}

#[test]
fn corrupted_setpoints_hold_until_a_good_one() {
    let (mut ls, mut rt, _) = rig();
    let s0 = ls.rig.plant.actuators()[1].displacement(MID[1]).s as f32;
    stream(&mut ls, &mut rt, 100, s0);
    let sp = rt.setpoints(&MID, &[0.0; 4], &[0.0; 4])[1];
    let f = can_io::encode(&Message::Setpoint(sp), &Addresses::DEFAULT).unwrap();
    let mut data = *f.data8();
    data[3] ^= 0x10; // bit error the CAN CRC missed
    let bad = can_io::Frame::with_data8(embedded_can::ExtendedId::new(f.raw_id()).unwrap(), data);
    rt.transport_mut().send(&bad).unwrap();
    ls.run(2).unwrap();
    assert!(ls.rig.ecus[1].in_safe_state(), "E2E error -> safe state");
    assert_eq!(ls.rig.ecus[1].stats().e2e_discarded, 1);
    stream(&mut ls, &mut rt, 20, s0);
    assert!(
        !ls.rig.ecus[1].in_safe_state(),
        "next good setpoint resumes"
    );
}

/// `f` with signal `signal` set to `raw` and its E2E CRC recomputed: what
/// a faulty sender that seals whatever it sends puts on the bus.
fn resealed(f: &can_io::Frame, signal: &str, raw: i64) -> can_io::Frame {
    can_io::resealed_with_raw(f, &Addresses::DEFAULT, signal, raw).unwrap()
}

#[test]
fn undecodable_setpoints_with_a_good_crc_time_out_like_silence() {
    let (mut ls, mut rt, mut inbox) = rig();
    let s0 = ls.rig.plant.actuators()[1].displacement(MID[1]).s as f32;
    stream(&mut ls, &mut rt, 300, s0 + 0.3);
    assert!(!ls.rig.ecus[1].in_safe_state());
    assert!(
        ls.rig.plant.state().axes[1].spool.abs() > 0.1,
        "boom moving"
    );
    let rejected0 = ls.rig.ecus[1].rejected_frames();
    // 1 s of boom setpoints with Mode = 2 (undefined), counter running on
    // and the CRC intact, still asking for s0 + 0.3.
    let mut q = None;
    for k in 0..1000 {
        if k % 10 == 0 {
            let mut sps = rt.setpoints(&MID, &[0.0; 4], &[0.0; 4]);
            sps[1].position = s0 + 0.3;
            for (j, sp) in sps.into_iter().enumerate() {
                let f = can_io::encode(&Message::Setpoint(sp), &Addresses::DEFAULT).unwrap();
                let f = if j == 1 { resealed(&f, "Mode", 2) } else { f };
                rt.transport_mut().send(&f).unwrap();
            }
        }
        ls.step().unwrap();
        if k == 60 {
            // 60 ms > the 50 ms setpoint timeout
            assert!(ls.rig.ecus[1].in_safe_state(), "timed out");
            let st = boom_status(&mut rt, &mut inbox).expect("feedback");
            assert!(st.contains(AxisStatus::SETPOINT_TIMEOUT));
        }
        if k >= 300 {
            // The spool has closed (it lags its command by its own dynamics).
            let q1 = ls.rig.plant.state().q[1];
            let (lo, hi) = q.unwrap_or((q1, q1));
            q = Some((lo.min(q1), hi.max(q1)));
        }
    }
    assert!(ls.rig.ecus[1].in_safe_state());
    assert!(!ls.rig.ecus[0].in_safe_state(), "the other axes track on");
    assert_eq!(ls.rig.plant.spool_commands()[1], 0.0);
    // Held: only the sway of the other axes, which keep tracking, moves it
    // (the reviewer saw it driven from 0.46 to 0.73 rad before the fix).
    let (lo, hi) = q.unwrap();
    assert!(hi - lo < 5e-3, "load held: boom within [{lo}, {hi}] rad");
    assert_eq!(ls.rig.ecus[1].rejected_frames() - rejected0, 100);
    // Good setpoints resume tracking.
    stream(&mut ls, &mut rt, 50, s0);
    assert!(!ls.rig.ecus[1].in_safe_state());
}

#[test]
fn a_stream_of_corrupted_setpoints_is_flagged_as_a_timeout() {
    let (mut ls, mut rt, mut inbox) = rig();
    let s0 = ls.rig.plant.actuators()[1].displacement(MID[1]).s as f32;
    stream(&mut ls, &mut rt, 100, s0);
    assert!(!ls.rig.ecus[1].in_safe_state());
    // 100 ms of boom setpoints that all fail the CRC, one per 1 ms ECU tick,
    // so that every cycle has a frame; the other axes get good ones at 100 Hz.
    let send = |rt: &mut SetpointStreamer<BusNode>, sp, corrupt: bool| {
        let f = can_io::encode(&Message::Setpoint(sp), &Addresses::DEFAULT).unwrap();
        let mut d = *f.data8();
        if corrupt {
            d[4] ^= 0x01;
        }
        let f = can_io::Frame::with_data8(embedded_can::ExtendedId::new(f.raw_id()).unwrap(), d);
        rt.transport_mut().send(&f).unwrap();
    };
    let mut boom = None;
    for k in 0..100 {
        if k % 10 == 0 {
            let sps = rt.setpoints(&MID, &[0.0; 4], &[0.0; 4]);
            boom = Some(sps[1]);
            for sp in [sps[0], sps[2], sps[3]] {
                send(&mut rt, sp, false);
            }
        }
        send(&mut rt, boom.unwrap(), true);
        ls.step().unwrap();
    }
    assert!(ls.rig.ecus[1].in_safe_state());
    // (the last one may still be on the wire)
    assert!(ls.rig.ecus[1].stats().e2e_discarded >= 99);
    let st = boom_status(&mut rt, &mut inbox).expect("feedback");
    assert!(st.contains(AxisStatus::SETPOINT_E2E_ERROR));
    assert!(
        st.contains(AxisStatus::SETPOINT_TIMEOUT),
        "no accepted setpoint for 100 ms > 50 ms: {st:?}"
    );
    assert!(
        !ls.rig.ecus[0].in_safe_state(),
        "swing's setpoints are fine"
    );
}

#[test]
fn out_of_range_setpoints_are_clamped_and_flagged() {
    let (mut ls, mut rt, mut inbox) = rig();
    // 3.2 m is a valid CAN value but beyond the boom's stroke over its range.
    stream(&mut ls, &mut rt, 3000, 3.2);
    let e = &ls.rig.ecus[1];
    assert!(e.stats().clamped > 0);
    let st = boom_status(&mut rt, &mut inbox).expect("feedback");
    assert!(st.contains(AxisStatus::SATURATED));
    let q = ls.rig.plant.state().q[1];
    let (_, hi) = ls.rig.plant.ranges()[1];
    println!("boom driven to the clamped target: q1 = {q:.4}, range max {hi}");
    assert!(
        q <= hi + 0.01 && q > hi - 0.02,
        "at the end of the range, not beyond"
    );
}

/// A clamped setpoint holds its velocity as 0, so the acceleration the
/// ECU reads from the next one must not be that velocity's jump: along a
/// stream at a constant 0.05 m/s with one setpoint beyond the stroke, every
/// setpoint reads no acceleration (the one after the clamped one read
/// 5 m/s^2, 0.05 m/s over 10 ms, and led the spool by it).
#[test]
fn the_setpoint_after_a_clamped_one_reads_no_acceleration() {
    let (mut ls, mut rt, _) = rig();
    let s0 = ls.rig.plant.actuators()[1].displacement(MID[1]).s as f32;
    let v = 0.05f32;
    let mut read = Vec::new();
    for k in 0..200u32 {
        if k % 10 == 0 {
            let n = k / 10;
            let mut sps = rt.setpoints(&MID, &[0.0; 4], &[0.0; 4]);
            sps[1].position = if n == 10 {
                3.2
            } else {
                s0 + v * 0.01 * n as f32
            };
            sps[1].velocity = v;
            for sp in sps {
                rt.send_message(&Message::Setpoint(sp)).unwrap();
            }
        }
        ls.step().unwrap();
        if k % 10 == 5 {
            read.push(ls.rig.ecus[1].setpoint_acceleration());
        }
    }
    assert_eq!(ls.rig.ecus[1].stats().clamped, 1);
    println!("accelerations read: {read:.3?}");
    for (n, a) in read.iter().enumerate().skip(1) {
        assert!(a.abs() < 1e-3, "setpoint {n} reads {a} m/s^2: {read:?}");
    }
}

/// Every ECU receives the runtime's cycle markers: each `End` ends one
/// work cycle of the plant, and no ECU keeps them after the tick (the
/// swing, stick and bucket ECUs kept every marker for as long as the rig ran).
#[test]
fn cycle_markers_end_one_work_cycle_each_and_pile_up_nowhere() {
    let (mut ls, mut rt, _) = rig();
    for cycle in 0..3 {
        rt.cycle_marker(CycleEvent::Start, cycle, 0.0).unwrap();
        ls.run(5).unwrap();
        rt.cycle_marker(CycleEvent::End, cycle, 0.5).unwrap();
        ls.run(5).unwrap();
    }
    assert_eq!(ls.rig.cycles.len(), 3, "one work cycle per End");
    for (j, ecu) in ls.rig.ecus.iter_mut().enumerate() {
        assert!(ecu.take_cycle_events().is_empty(), "ECU {j} keeps markers");
    }
}

/// The force feed-forward's signal spans what each cylinder exerts at the
/// relief pressure, both ways: the boom's two give 1.21 MN, which the
/// 20 N scale (+-0.6 MN) clipped without a word.
#[test]
fn the_force_feed_forward_spans_every_cylinder_at_the_relief_pressure() {
    let cfg = config();
    let p = plant(&cfg, "soft", MID);
    let a = Addresses::DEFAULT;
    for (j, axis) in [(1, Axis::Boom), (2, Axis::Stick), (3, Axis::Bucket)] {
        let force = p.actuators()[j].area_a * p.relief_pressure();
        for f in [force, -force] {
            let sp = Setpoint {
                axis,
                counter: 0,
                mode: SetpointMode::Track,
                position: 1.0,
                velocity: 0.0,
                feed_forward: f as f32,
            };
            let frame = encode(&Message::Setpoint(sp), &a).unwrap();
            let Ok(Message::Setpoint(back)) = decode(&frame, &a) else {
                panic!("{axis:?}: the setpoint does not decode")
            };
            let got = f64::from(back.feed_forward);
            assert!(
                (got - f).abs() <= 25.0 + 1e-6 * f.abs(),
                "{axis:?}: {f:.0} N is sent as {got:.0} N"
            );
        }
    }
}

/// The first setpoint after a hold carries the boom's whole gravity load as
/// force feed-forward (about 100 bar of predicted load pressure). The ECU
/// takes that prediction off the measured pressure before the pressure
/// feedback's high-pass, so without a re-seed of the filter the step would
/// pass the high-pass as a 0.2 m/s stroke-speed command for ~50 ms. Streamed
/// at the held pose, the arm must stay put.
#[test]
fn a_gravity_feed_forward_does_not_kick_the_arm_when_tracking_starts() {
    use planner_core::dynamics::gravity_torque;
    use planner_core::model::{Data, Model};
    let (mut ls, mut rt, _) = rig();
    let cfg = config();
    let model = Model::new(&cfg.machine).unwrap();
    let mut data = Data::new(&model);
    let g = gravity_torque(&model, &mut data, &MID).unwrap();
    let sps = rt.setpoints(&MID, &[0.0; 4], &g);
    let p: [f64; 4] =
        core::array::from_fn(|j| sps[j].feed_forward as f64 / ls.rig.plant.actuators()[j].area_a);
    println!("predicted load pressures {p:.0?} Pa");
    assert!(p[1] > 2e6, "the boom's gravity load is {} Pa", p[1]);
    ls.run(300).unwrap(); // no setpoint yet: held in the safe state
    let q0 = ls.rig.plant.state().q;
    let mut drift = 0.0f64;
    for k in 0..500 {
        if k % 10 == 0 {
            rt.send(&MID, &[0.0; 4], &g).unwrap();
        }
        ls.step().unwrap();
        let q = ls.rig.plant.state().q;
        for j in 0..4 {
            drift = drift.max((q[j] - q0[j]).abs());
        }
    }
    println!("largest joint drift {:.3} mrad", drift * 1e3);
    assert!(!ls.rig.ecus[1].in_safe_state());
    assert!(
        drift < 1e-3,
        "the arm moved {drift} rad as tracking started"
    );
}

/// The setpoint timeout follows the commissioned period: the DBC's 50 ms
/// at 100 Hz, five periods for slower streams (at 10 Hz a 50 ms timeout
/// would fire between every two frames) and at most 14 for faster ones,
/// so that a silence the 4-bit alive counter wraps across times out.
#[test]
fn the_setpoint_timeout_follows_the_commissioned_period() {
    use hil_sim::ecu::{setpoint_timeout_us, EcuConfig, DBC_SETPOINT_PERIOD_US};
    assert_eq!(DBC_SETPOINT_PERIOD_US, 10_000);
    assert_eq!(setpoint_timeout_us(10_000), 50_000);
    assert_eq!(setpoint_timeout_us(100_000), 500_000);
    assert_eq!(setpoint_timeout_us(20_000), 100_000);
    assert_eq!(setpoint_timeout_us(1_000), 14_000);
    assert_eq!(setpoint_timeout_us(2_000), 28_000);
    assert_eq!(setpoint_timeout_us(u64::MAX), u64::MAX);
    for period_us in [1_000, 2_000, 3_571, 5_000, 10_000, 40_000, 100_000] {
        let t = setpoint_timeout_us(period_us);
        assert!(
            t >= 5 * period_us && t < 16 * period_us,
            "{period_us} us: {t}"
        );
    }
    let c = EcuConfig::new(can_io::Axis::Boom).with_setpoint_period(40_000);
    assert_eq!(
        (c.setpoint_period_us, c.setpoint_timeout_us),
        (40_000, 200_000)
    );
    assert_eq!(
        EcuConfig::new(can_io::Axis::Boom).setpoint_timeout_us,
        50_000
    );
}
