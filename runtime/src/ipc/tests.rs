//! In-process round trips: publisher and subscriber in one test.

use core::time::Duration;

use super::*;

/// A service prefix no other test (or concurrent test run) uses.
fn prefix(test: &str) -> String {
    format!("excavator-test-{}-{test}", std::process::id())
}

/// A plan with a distinct value in every field, so a swapped or shifted
/// field cannot compare equal.
fn full_plan(sequence: u64) -> PlanPayload {
    let mut p = PlanPayload {
        sequence,
        cycle: 3,
        mode: mode::SMOOTH,
        status: plan_status::MAX_ITERATIONS,
        feasible: 1,
        n_keypoints: MAX_KEYPOINTS as u32,
        n_intervals: MAX_INTERVALS as u32,
        n_tip_path: MAX_PATH_SAMPLES as u32,
        torque_cost: 1.25e9,
        total_time: 4.5,
        swept_volume: 0.75,
        iterations: 42,
        solve_time_us: 12_345,
        max_violation: 1e-7,
        ..PlanPayload::default()
    };
    for (i, k) in p.keypoints.iter_mut().enumerate() {
        for (j, v) in k.iter_mut().enumerate() {
            *v = 0.1 * i as f64 - 0.01 * j as f64;
        }
    }
    for (i, v) in p.intervals.iter_mut().enumerate() {
        *v = 0.4 + 0.01 * i as f64;
    }
    for (i, rz) in p.tip_path.iter_mut().enumerate() {
        *rz = [5.0 + 1e-3 * i as f64, -1.0 - 2e-3 * i as f64];
    }
    for (i, t) in p.torques.iter_mut().enumerate() {
        for (j, v) in t.iter_mut().enumerate() {
            *v = 1e4 * (j as f64 + 1.0) + i as f64;
        }
    }
    p
}

fn full_state(sequence: u64) -> StatePayload {
    StatePayload {
        sequence,
        time_s: 12.34,
        supervisor_state: supervisor::HOLD,
        _pad0: [0; 7],
        setpoint_q: [0.1, 0.2, 0.3, 0.4],
        setpoint_qd: [1.1, 1.2, 1.3, 1.4],
        setpoint_tau: [2.1e4, 2.2e4, 2.3e4, 2.4e4],
        feedback_q: [0.11, 0.21, 0.31, 0.41],
        feedback_qd: [1.11, 1.21, 1.31, 1.41],
        feedback_age_us: 777,
        tracking_error: 0.012,
    }
}

fn full_status(sequence: u64) -> StatusPayload {
    let mut s = StatusPayload {
        sequence,
        cold_plans: 1,
        warm_plans: 4,
        cold_plan_time_us: [900_000, 900_000, 900_000],
        warm_plan_time_us: [120_000, 130_000, 150_000],
        deadline_misses: 2,
        periods: 6000,
        period_error_p50_us: 3.5,
        period_error_p99_us: 41.0,
        period_error_max_us: 130.0,
        retried_plans: 1,
        retried_plan_time_us: [1_040_000, 1_040_000, 1_040_000],
        ..StatusPayload::default()
    };
    for (i, row) in s.e2e.iter_mut().enumerate() {
        for (j, c) in row.iter_mut().enumerate() {
            *c = (100 * i + j) as u64;
        }
    }
    for (i, b) in s.jitter_histogram.iter_mut().enumerate() {
        *b = 1000 >> i;
    }
    s
}

#[test]
fn every_field_of_every_payload_survives_the_round_trip() {
    let ipc = Ipc::open(&prefix("fields")).unwrap();
    let (plan_sub, state_sub, status_sub) = (
        ipc.plan_subscriber().unwrap(),
        ipc.state_subscriber().unwrap(),
        ipc.status_subscriber().unwrap(),
    );
    let (plan_pub, state_pub, status_pub) = (
        ipc.plan_publisher().unwrap(),
        ipc.state_publisher().unwrap(),
        ipc.status_publisher().unwrap(),
    );
    assert_eq!(plan_pub.service(), format!("{}/plan", prefix("fields")));

    for seq in 1..=3 {
        assert_eq!(plan_pub.publish(&full_plan(seq)).unwrap(), 1);
        assert_eq!(state_pub.publish(&full_state(seq)).unwrap(), 1);
        assert_eq!(status_pub.publish(&full_status(seq)).unwrap(), 1);

        let plan = plan_sub.receive().unwrap().expect("a plan");
        assert_eq!(plan.sequence, seq);
        assert_eq!(*plan, full_plan(seq));
        assert_eq!(plan.skipped, 0);
        let state = state_sub.receive().unwrap().expect("a state");
        assert_eq!(*state, full_state(seq));
        let status = status_sub.receive().unwrap().expect("a status");
        assert_eq!(*status, full_status(seq));
    }
    assert!(plan_sub.receive().unwrap().is_none());
    assert_eq!(plan_sub.received(), 3);
    assert_eq!(
        (plan_sub.skipped(), plan_sub.lost(), plan_sub.rewinds()),
        (0, 0, 0)
    );
}

#[test]
fn receive_returns_the_newest_sample_and_counts_skipped_sequence_numbers() {
    let ipc = Ipc::open(&prefix("skips")).unwrap();
    let sub = ipc.state_subscriber().unwrap();
    let publisher = ipc.state_publisher().unwrap();

    publisher.publish(&full_state(1)).unwrap();
    assert_eq!(
        sub.receive().unwrap().map(|s| (s.sequence, s.skipped)),
        Some((1, 0))
    );

    // 2 and 3 wait in the buffer behind 4: the newest wins, two skipped.
    for seq in 2..=4 {
        publisher.publish(&full_state(seq)).unwrap();
    }
    let newest = sub.receive().unwrap().expect("sample 4");
    assert_eq!((newest.sequence, newest.skipped), (4, 2));
    assert_eq!(sub.lost(), 0, "2 and 3 reached the buffer");

    // 5 and 6 never sent: skipped and lost.
    publisher.publish(&full_state(7)).unwrap();
    let after_gap = sub.receive().unwrap().expect("sample 7");
    assert_eq!((after_gap.sequence, after_gap.skipped), (7, 2));
    assert_eq!((sub.skipped(), sub.lost(), sub.received()), (4, 2, 5));

    // A restarted publisher counts as a rewind, not as skipped.
    publisher.publish(&full_state(1)).unwrap();
    assert_eq!(sub.receive().unwrap().map(|s| s.skipped), Some(0));
    assert_eq!((sub.skipped(), sub.rewinds()), (4, 1));
}

#[test]
fn sequence_jumps_of_a_garbage_publisher_saturate_the_counters() {
    // A foreign publisher on the service may send any sequence number: two
    // jumps to u64::MAX (with a restart between them) add more than u64
    // holds. The counters stop at u64::MAX instead of wrapping to a small,
    // plausible-looking count (or panicking in a debug build).
    let ipc = Ipc::open(&prefix("garbage-seq")).unwrap();
    let sub = ipc.state_subscriber().unwrap();
    let publisher = ipc.state_publisher().unwrap();
    for seq in [1, u64::MAX, 1, u64::MAX] {
        publisher.publish(&full_state(seq)).unwrap();
        let got = sub.receive().unwrap().expect("the sample");
        assert_eq!(got.sequence, seq);
    }
    assert_eq!(sub.rewinds(), 1);
    assert_eq!(sub.lost(), u64::MAX);
    assert_eq!(sub.skipped(), u64::MAX);
    assert_eq!(sub.received(), 4);
}

#[test]
fn overflowing_the_buffer_is_counted_as_lost() {
    let ipc = Ipc::open(&prefix("overflow")).unwrap();
    let sub = ipc.status_subscriber().unwrap();
    let publisher = ipc.status_publisher().unwrap();
    publisher.publish(&full_status(1)).unwrap();
    assert_eq!(sub.receive().unwrap().map(|s| s.sequence), Some(1));
    // 5 more than the buffer holds: 2..=6 are overwritten by 7..=22.
    let last = SUBSCRIBER_BUFFER as u64 + 6;
    for seq in 2..=last {
        publisher.publish(&full_status(seq)).unwrap();
    }
    let newest = sub.receive().unwrap().expect("newest");
    assert_eq!((newest.sequence, newest.skipped), (last, last - 2));
    assert_eq!(sub.lost(), 5, "the oldest samples were overwritten");
    assert_eq!(sub.received(), 1 + SUBSCRIBER_BUFFER as u64);
}

#[test]
fn receive_timeout_wakes_on_the_event_and_returns_none_without_data() {
    let ipc = Ipc::open(&prefix("event")).unwrap();
    let sub = ipc.plan_subscriber().unwrap();
    assert!(sub
        .receive_timeout(Duration::from_millis(20))
        .unwrap()
        .is_none());
    let publisher = ipc.plan_publisher().unwrap();
    publisher.publish(&full_plan(9)).unwrap();
    let got = sub.receive_timeout(Duration::from_secs(5)).unwrap();
    assert_eq!(got.map(|p| p.sequence), Some(9));
}

#[test]
fn a_late_subscriber_gets_the_newest_sample_from_history() {
    let ipc = Ipc::open(&prefix("history")).unwrap();
    let publisher = ipc.plan_publisher().unwrap();
    publisher.publish(&full_plan(1)).unwrap();
    publisher.publish(&full_plan(2)).unwrap();
    let late = ipc.plan_subscriber().unwrap();
    // History reaches a new subscriber with the publisher's next send.
    publisher.publish(&full_plan(3)).unwrap();
    assert_eq!(
        late.receive().unwrap().map(|p| (p.sequence, p.skipped)),
        Some((3, 0))
    );
    assert_eq!(late.received(), 2, "sample 2 from history, then 3");
}

fn command(sequence: u64, command: u32) -> CommandPayload {
    CommandPayload {
        sequence,
        command,
        sender_pid: 4242,
    }
}

#[test]
fn every_command_is_received_in_order_and_none_from_history() {
    let ipc = Ipc::open(&prefix("command")).unwrap();
    let publisher = ipc.command_publisher().unwrap();
    // Sent before anyone listened: a process that starts later must not act on it.
    publisher.publish(&command(1, operator::STOP)).unwrap();
    let sub = ipc.command_subscriber().unwrap();
    let sent = [operator::STOP, operator::RESUME, operator::RESET];
    for (i, &c) in sent.iter().enumerate() {
        assert_eq!(publisher.publish(&command(2 + i as u64, c)).unwrap(), 1);
    }
    let mut got = Vec::new();
    assert_eq!(sub.receive_each(|c| got.push(*c)).unwrap(), 3);
    let want: Vec<CommandPayload> = (0..3).map(|i| command(2 + i as u64, sent[i])).collect();
    assert_eq!(got, want, "all three, oldest first, none from history");
    assert_eq!((sub.received(), sub.skipped()), (3, 0));
    assert_eq!(sub.receive_each(|_| panic!("drained")).unwrap(), 0);
}

#[test]
fn command_names_round_trip_and_unknown_names_are_none() {
    for (i, name) in operator::NAMES.iter().enumerate().skip(1) {
        assert_eq!(operator::from_name(name), Some(i as u32));
    }
    assert_eq!(operator::from_name("none"), None);
    assert_eq!(operator::from_name("halt"), None);
}

#[test]
fn a_name_used_by_another_payload_type_is_an_error_naming_the_service() {
    let shared = format!("{}/shared", prefix("clash"));
    let names = ServiceNames {
        plan: shared.clone(),
        state: shared.clone(),
        status: format!("{}/status", prefix("clash")),
        command: format!("{}/command", prefix("clash")),
    };
    let ipc = Ipc::with_names(names).unwrap();
    let _plans = ipc.plan_publisher().unwrap();
    let err = ipc.state_subscriber().unwrap_err();
    assert!(matches!(err, IpcError::Service { .. }), "{err:?}");
    assert_eq!(err.service(), shared);
    assert!(err.to_string().contains(&shared), "{err}");
}

#[test]
fn an_invalid_service_name_is_an_error_not_a_panic() {
    let ipc = Ipc::with_names(ServiceNames {
        plan: String::new(),
        ..ServiceNames::default()
    })
    .unwrap();
    let err = ipc.plan_publisher().unwrap_err();
    assert!(
        matches!(err, IpcError::InvalidServiceName { .. }),
        "{err:?}"
    );
}

#[test]
fn default_names_and_type_names_match_the_documented_ones() {
    let n = ServiceNames::default();
    assert_eq!(
        (n.plan.as_str(), n.state.as_str(), n.status.as_str()),
        ("excavator/plan", "excavator/state", "excavator/status")
    );
    assert_eq!(
        ServiceNames::with_prefix("a/b/"),
        ServiceNames::with_prefix("a/b")
    );
    #[allow(unsafe_code)]
    // SAFETY: `type_name` is unsafe only because implementors promise layout
    // stability; calling it reads a static string.
    let names = unsafe {
        [
            PlanPayload::type_name(),
            StatePayload::type_name(),
            StatusPayload::type_name(),
        ]
    };
    assert_eq!(
        names,
        [
            "excavator::PlanPayload",
            "excavator::StatePayload",
            "excavator::StatusPayload"
        ]
    );
}
