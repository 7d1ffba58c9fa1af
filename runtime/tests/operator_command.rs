//! `excavator command` against a running `excavator run --can inproc
//! --operator-wait 60`: the operator's stop holds the machine before its
//! first dig, a reset is refused in Hold, a resume sends the machine to the
//! dump pose and the cycle then digs (a reset then has nothing to do and is
//! not sent); another user's command does not reach it (run as root: the
//! check runs `excavator command` as `nobody`); and a command with no
//! runtime listening is an error that names the service.

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use excavator_tests::scratch_dir;
use serde_json::Value;

fn command(prefix: &str, what: &str, timeout_ms: u64) -> Output {
    Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args(["command", what, "--ipc-prefix", prefix, "--timeout-ms"])
        .arg(timeout_ms.to_string())
        .output()
        .expect("run excavator command")
}

/// `excavator command` as user `nobody` (uid and gid 65534), or `None`
/// when this test does not run as root and so cannot change user.
fn command_as_nobody(prefix: &str, what: &str) -> Option<Output> {
    use std::os::unix::fs::MetadataExt;
    use std::os::unix::process::CommandExt;
    // /proc/self belongs to the effective user.
    if std::fs::metadata("/proc/self").ok()?.uid() != 0 {
        return None;
    }
    let o = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args([
            "command",
            what,
            "--ipc-prefix",
            prefix,
            "--timeout-ms",
            "500",
        ])
        .current_dir("/")
        .uid(65534)
        .gid(65534)
        .output()
        .expect("run excavator command as nobody");
    Some(o)
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn a_command_without_a_runtime_names_the_state_service() {
    let prefix = format!("excavator-nobody-{}", std::process::id());
    let o = command(&prefix, "resume", 300);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(
        t.contains(&format!("no runtime publishes on {prefix}/state")),
        "{t}"
    );
}

#[test]
fn stop_reset_and_resume_reach_the_supervisor_of_a_running_excavator_run() {
    if cfg!(debug_assertions) {
        println!("SKIPPED: needs an optimised build (cargo test --release)");
        return;
    }
    let dir = scratch_dir("operator_command");
    let summary = dir.join("run.json");
    let prefix = format!("excavator-operator-ci-{}", std::process::id());
    let mut run = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args([
            "run",
            "--can",
            "inproc",
            "--cycles",
            "1",
            "--operator-wait",
            "60",
        ])
        .args(["--ipc-prefix", &prefix, "--json"])
        .arg(&summary)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start excavator run");
    // The run builds its planner before it publishes anything; the stop
    // then lands as soon as the self test has passed, while the first
    // plan is made, before anything moves.
    let until = Instant::now() + Duration::from_secs(60);
    let stop = loop {
        let o = command(&prefix, "stop", 2000);
        if o.status.success() || Instant::now() > until {
            break o;
        }
        assert!(text(&o).contains("no runtime publishes"), "{}", text(&o));
    };
    assert!(stop.status.success(), "{}", text(&stop));
    assert!(text(&stop).contains("-> hold (stop)"), "{}", text(&stop));
    // Another user cannot reach the services at all (iceoryx2's files are
    // their creator's), and is told why; the hold stays (the reset below
    // still finds it) and the command never arrives (3 received in all).
    match command_as_nobody(&prefix, "resume") {
        Some(o) => {
            assert!(!o.status.success(), "{}", text(&o));
            assert!(
                text(&o).contains("is not readable by this user"),
                "{}",
                text(&o)
            );
        }
        None => println!("not root: the other-user check is skipped"),
    }
    // Hold is left by resume, not reset.
    let reset = command(&prefix, "reset", 500);
    assert!(!reset.status.success());
    assert!(
        text(&reset).contains("supervisor still hold") && text(&reset).contains("refused"),
        "{}",
        text(&reset)
    );
    let resume = command(&prefix, "resume", 5000);
    assert!(resume.status.success(), "{}", text(&resume));
    assert!(
        text(&resume).contains("supervisor hold -> "),
        "{}",
        text(&resume)
    );
    // Running again: a reset has nothing to do and is not sent.
    let idle = command(&prefix, "reset", 2000);
    assert!(idle.status.success(), "{}", text(&idle));
    assert!(
        text(&idle).contains("nothing to reset, not sent"),
        "{}",
        text(&idle)
    );
    let status = run.wait().expect("excavator run");
    assert!(status.success(), "excavator run failed: {status}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&summary).expect("run.json"))
        .expect("run JSON");
    assert!(v["stopped"].is_null(), "{v}");
    let cycle = &v["cycles"][0];
    assert!(
        cycle["area_dug_runtime_m2"].as_f64().unwrap_or(0.0) > 0.1,
        "{cycle}"
    );
    let events: Vec<&str> = cycle["supervisor_events"]
        .as_array()
        .expect("events")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let at = |needle: &str| {
        events
            .iter()
            .position(|e| e.contains(needle))
            .unwrap_or_else(|| panic!("no {needle:?} in {events:?}"))
    };
    let held = at("-> hold (operator stop)");
    let refused = at("refused: reset");
    let resumed = at("hold -> ready (resume)");
    let to_dump = at("resumed after hold: to the dump pose");
    assert!(
        held < refused && refused < resumed && resumed < to_dump,
        "{events:?}"
    );
    assert_eq!(
        v["stream"]["operator_commands"],
        serde_json::json!({"received": 3, "ignored": 0}),
        "{v}"
    );
}
