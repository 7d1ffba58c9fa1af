//! `excavator run --can inproc` publishes what it does: the Python monitor
//! (tools/monitor/monitor.py, PyPI iceoryx2) and `excavator monitor` (Rust)
//! subscribe while it digs two cycles, and what they received is checked
//! against the run's own JSON summary. The Python half prints `SKIPPED:`
//! without the package unless `EXCAVATOR_REQUIRE_PEERS=1`.

use std::process::{Command, Stdio};

use excavator_tests::{peer_available, python, repo_root, scratch_dir};
use serde_json::Value;

#[test]
fn python_and_rust_monitors_read_a_running_excavator_run() {
    if cfg!(debug_assertions) {
        // The plant must run in real time next to the SQP: optimised builds only.
        println!("SKIPPED: run_monitors needs an optimised build (cargo test --release)");
        return;
    }
    let python_ok = peer_available(&["iceoryx2"]);
    let dir = scratch_dir("run_monitors");
    let summary = dir.join("run.json");
    let prefix = format!("excavator-run-ci-{}", std::process::id());
    let mut run = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args([
            "run",
            "--can",
            "inproc",
            "--cycles",
            "2",
            "--ipc-prefix",
            &prefix,
        ])
        .arg("--json")
        .arg(&summary)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start excavator run");

    // Rust: 4 s of the live view as JSON.
    let rust = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args([
            "monitor",
            "--prefix",
            &prefix,
            "--count",
            "40",
            "--refresh-ms",
            "100",
            "--json",
        ])
        .stderr(Stdio::null())
        .output()
        .expect("run excavator monitor");
    let python_out = python_ok.then(|| {
        Command::new(python())
            .arg(repo_root().join("tools/monitor/monitor.py"))
            .args([
                "--prefix",
                &prefix,
                "--count",
                "2",
                "--timeout",
                "120",
                "--json",
            ])
            .stderr(Stdio::inherit())
            .output()
            .expect("run monitor.py")
    });
    let status = run.wait().expect("excavator run");
    assert!(status.success(), "excavator run failed: {status}");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("run.json"))
            .expect("run JSON");
    let cycles = summary["cycles"].as_array().expect("cycles");
    assert_eq!(cycles.len(), 2, "{summary}");

    let r: Value = serde_json::from_slice(&rust.stdout).expect("monitor JSON");
    assert!(rust.status.success(), "{r}");
    let received = r["state"]["received"].as_u64().unwrap();
    assert!(received >= 100, "40 refreshes at 100 Hz: {received} states");
    assert_eq!(r["state"]["missing"], 0, "{r}");
    assert_eq!(r["state"]["rewinds"], 0, "{r}");
    assert!(r["status"]["received"].as_u64().unwrap() >= 10, "{r}");
    let sup = r["last_state"]["supervisor"].as_str().unwrap();
    assert!(["ready", "active"].contains(&sup), "{r}");

    let Some(py) = python_out else {
        return;
    };
    let stdout = String::from_utf8_lossy(&py.stdout);
    assert!(py.status.success(), "monitor.py failed: {stdout}");
    let got: Value = serde_json::from_str(&stdout).expect("monitor.py JSON");
    let plans = got["plans"].as_array().expect("plans");
    let states = got["states"].as_array().expect("states");
    assert!(plans.len() >= 2 && states.len() >= 2, "{got}");
    for p in plans {
        let cycle = p["cycle"].as_u64().unwrap() as usize;
        let c = &cycles[cycle];
        assert_eq!(
            p["torque_cost"].as_f64(),
            c["torque_cost"].as_f64(),
            "cycle {cycle}"
        );
        assert_eq!(
            p["feasible"].as_bool(),
            c["feasible"].as_bool(),
            "cycle {cycle}"
        );
        assert_eq!(
            p["iterations"].as_u64(),
            c["iterations"].as_u64(),
            "cycle {cycle}"
        );
        assert_eq!(p["mode"], "smooth");
        assert!(p["n_tip_path"].as_u64().unwrap() > 100);
    }
    let mut previous = 0;
    for s in states {
        let seq = s["sequence"].as_u64().unwrap();
        assert!(seq > previous, "state sequence numbers must increase");
        previous = seq;
        let name = s["supervisor_state"].as_str().expect("known state name");
        assert!(["init", "ready", "active"].contains(&name), "{s}");
    }
}
