//! The proof that other tools can read our shared memory: `excavator
//! ipc-publish` runs as a child process, tools/monitor/monitor.py (PyPI
//! `iceoryx2`) subscribes, and what Python received is checked against what
//! the publisher printed. Skips (printing `SKIPPED:`) without the Python
//! package unless `EXCAVATOR_REQUIRE_PEERS=1`.

use std::collections::HashMap;
use std::process::{Command, Stdio};

use excavator_tests::{peer_available, python, repo_root};
use serde_json::Value;

#[test]
fn python_monitor_reads_plan_and_state_published_by_excavator() {
    if !peer_available(&["iceoryx2"]) {
        return;
    }
    // A prefix of our own: concurrent runs never share services.
    let prefix = format!("excavator-ci-{}", std::process::id());
    let mut publisher = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args([
            "ipc-publish",
            "--count",
            "200",
            "--period-ms",
            "50",
            "--json",
        ])
        .args(["--prefix", &prefix])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start excavator ipc-publish");

    let monitor = Command::new(python())
        .arg(repo_root().join("tools/monitor/monitor.py"))
        .args([
            "--prefix",
            &prefix,
            "--count",
            "5",
            "--timeout",
            "30",
            "--json",
        ])
        .stderr(Stdio::inherit())
        .output()
        .expect("run monitor.py");
    // Python has what it needs; the publisher need not run its 10 s out.
    let _ = publisher.kill();
    let published = publisher.wait_with_output().expect("publisher output");

    let stdout = String::from_utf8_lossy(&monitor.stdout);
    assert!(monitor.status.success(), "monitor.py failed: {stdout}");
    let got: Value = serde_json::from_str(&stdout).expect("monitor JSON");

    // What the publisher says it sent, by sequence number.
    let sent: HashMap<u64, Value> = String::from_utf8_lossy(&published.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .map(|v| (v["sequence"].as_u64().expect("sequence"), v))
        .collect();
    assert!(!sent.is_empty(), "publisher printed nothing");

    let plans = got["plans"].as_array().expect("plans");
    let states = got["states"].as_array().expect("states");
    assert!(plans.len() >= 5 && states.len() >= 5, "{got}");
    let mut previous = 0;
    for p in plans {
        let seq = p["sequence"].as_u64().expect("plan sequence");
        assert!(
            seq > previous,
            "plan sequence numbers must increase: {seq} after {previous}"
        );
        previous = seq;
        let s = &sent[&seq];
        assert_eq!(p["cycle"], s["cycle"], "plan {seq}");
        assert_eq!(
            p["torque_cost"].as_f64(),
            s["torque_cost"].as_f64(),
            "plan {seq}"
        );
        assert!(p["torque_cost"].as_f64().unwrap() > 0.0);
        assert_eq!(p["keypoints"][0], s["keypoint0"], "plan {seq}");
        assert_eq!(p["n_keypoints"], 7, "exp1 has 7 keypoints");
        assert_eq!(p["mode"], "paper");
    }
    // The exp1 scenario's first keypoint, boom angle (config/scenarios).
    assert_eq!(plans[0]["keypoints"][0][1].as_f64(), Some(0.35161));
    let mut previous = 0;
    for st in states {
        let seq = st["sequence"].as_u64().expect("state sequence");
        assert!(seq > previous, "state sequence numbers must increase");
        previous = seq;
        assert_eq!(
            st["supervisor_state"], sent[&seq]["supervisor_state"],
            "state {seq}"
        );
        assert_eq!(
            st["time_s"].as_f64(),
            sent[&seq]["time_s"].as_f64(),
            "state {seq}"
        );
    }
}

/// Runs `code` in tools/monitor with `import json, monitor` done, and
/// reads what it prints as JSON.
fn monitor_snippet(code: &str) -> Value {
    let out = Command::new(python())
        .current_dir(repo_root().join("tools/monitor"))
        .args(["-c", &format!("import json, monitor; {code}")])
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("strict JSON")
}

#[test]
fn python_monitor_writes_non_finite_numbers_as_null() {
    if !peer_available(&["iceoryx2"]) {
        return;
    }
    // A plan that could not be evaluated carries NaN; strict JSON has none.
    let got = monitor_snippet(
        "v = {'swept_volume': float('nan'), 'tip': [[1.5, float('inf')]], 'n': 3}; \
         print(json.dumps(monitor.json_safe(v), allow_nan=False))",
    );
    assert_eq!(
        got,
        serde_json::json!({"swept_volume": null, "tip": [[1.5, null]], "n": 3})
    );
}

#[test]
fn python_monitor_writes_a_never_feedback_age_as_null() {
    if !peer_available(&["iceoryx2"]) {
        return;
    }
    // u64::MAX is the payload's "an axis has never reported".
    let got = monitor_snippet(
        "never = monitor.state_dict(monitor.StatePayload(feedback_age_us=2**64 - 1)); \
         aged = monitor.state_dict(monitor.StatePayload(feedback_age_us=12345)); \
         print(json.dumps([never['feedback_age_us'], aged['feedback_age_us']], allow_nan=False))",
    );
    assert_eq!(got, serde_json::json!([null, 12345]));
}
