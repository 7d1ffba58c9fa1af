//! Shared memory left by killed runs must not break the next run: each
//! publisher below is SIGKILLed while it holds its ports, more often than the
//! service has publisher slots (2), and a final run on the same service names
//! must still publish. That works only because dead nodes' resources are
//! cleaned up when a node or service is opened.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn publisher(prefix: &str, count: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_excavator"));
    c.args([
        "ipc-publish",
        "--count",
        count,
        "--period-ms",
        "20",
        "--json",
    ])
    .args(["--prefix", prefix])
    .stdout(Stdio::piped())
    .stderr(Stdio::inherit());
    c
}

#[test]
fn killed_publishers_do_not_block_the_next_run() {
    let prefix = format!("excavator-stale-{}", std::process::id());
    for run in 0..3 {
        let mut child = publisher(&prefix, "100000").spawn().expect("spawn");
        let mut first = String::new();
        BufReader::new(child.stdout.take().expect("stdout"))
            .read_line(&mut first)
            .expect("first line");
        assert!(first.contains("\"sequence\":1"), "run {run}: {first}");
        child.kill().expect("SIGKILL");
        child.wait().expect("reap");
    }
    let last = publisher(&prefix, "3").output().expect("final run");
    let out = String::from_utf8_lossy(&last.stdout);
    assert!(last.status.success(), "final run failed: {out}");
    assert_eq!(out.lines().count(), 3, "{out}");
    assert!(
        out.lines().last().unwrap().contains("\"sequence\":3"),
        "{out}"
    );
}
