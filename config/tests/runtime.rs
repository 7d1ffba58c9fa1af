//! `runtime.toml`: the shipped file loads; every bad value names file, key,
//! value and the allowed range.
use excavator_config::{parse_runtime, CanInterface, Config, ConfigError, PlanMode};

fn text() -> String {
    std::fs::read_to_string(excavator_config::default_config_dir().join("runtime.toml")).unwrap()
}

/// Replaces the line starting with `key =` inside `[section]`.
fn set(text: &str, section: &str, key: &str, value: &str) -> String {
    let mut out = String::new();
    let mut in_sec = false;
    let mut done = false;
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with('[') {
            in_sec = t.starts_with(&format!("[{section}]"));
        }
        if in_sec && !done && t.starts_with(&format!("{key} ")) {
            out.push_str(&format!("{key} = {value}\n"));
            done = true;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(done, "{section}.{key} not found");
    out
}

fn err(section: &str, key: &str, value: &str) -> ConfigError {
    let cfg = Config::load_default().unwrap();
    let t = set(&text(), section, key, value);
    match parse_runtime(&t, "runtime.toml", &cfg.machine) {
        Ok(_) => panic!("{section}.{key} = {value} was accepted"),
        Err(e) => e,
    }
}

#[test]
fn shipped_runtime_toml_loads() {
    let cfg = Config::load_default().unwrap();
    let rt = cfg.runtime().unwrap();
    assert_eq!(rt.can.interface, CanInterface::InProcess);
    assert_eq!(rt.can.runtime_address, 0x10);
    assert_eq!(rt.can.ecu_addresses, [0x21, 0x22, 0x23, 0x24]);
    assert_eq!(rt.stream.rate_hz, 100.0);
    assert_eq!(rt.stream.period_ns(), 10_000_000);
    assert_eq!(rt.supervisor.feedback_timeout, 0.1);
    assert_eq!(rt.planner.mode, PlanMode::Smooth);
    assert_eq!(rt.planner.threads, 2);
    assert!(rt.planner.compare_cold);
    assert_eq!(rt.ipc.state_service, "excavator/state");
    assert_eq!(rt.ipc.command_service, "excavator/command");
    // A stop ends the run unless the operator's wait is configured.
    assert_eq!(rt.cycle.operator_wait, 0.0);
}

#[test]
fn out_of_range_values_name_key_value_and_range() {
    let cases: &[(&str, &str, &str, &str, &str)] = &[
        // section, key, value, expected dotted key, expected allowed text
        (
            "stream",
            "rate_hz",
            "5000.0",
            "stream.rate_hz",
            "[10, 1000]",
        ),
        ("stream", "rate_hz", "nan", "stream.rate_hz", "[10, 1000]"),
        (
            "stream",
            "realtime_priority",
            "120",
            "stream.realtime_priority",
            "[0, 99]",
        ),
        (
            "stream",
            "status_every",
            "0",
            "stream.status_every",
            "[1, 10000]",
        ),
        ("can", "bitrate", "5", "can.bitrate", "[10000, 1000000]"),
        (
            "can",
            "runtime_address",
            "0xFF",
            "can.runtime_address",
            "[0x00, 0xFD]",
        ),
        (
            "can",
            "ecu_addresses",
            "[0x21, 0x21, 0x23, 0x24]",
            "can.ecu_addresses[1]",
            "no other node",
        ),
        (
            "can",
            "ecu_addresses",
            "[0x10, 0x22, 0x23, 0x24]",
            "can.ecu_addresses[0]",
            "no other node",
        ),
        (
            "can",
            "interface",
            "\"this-name-is-far-too-long\"",
            "can.interface",
            "inproc",
        ),
        (
            "supervisor",
            "feedback_timeout_ms",
            "1.0",
            "supervisor.feedback_timeout_ms",
            "[30, 1000]",
        ),
        (
            "supervisor",
            "startup_timeout_ms",
            "10.0",
            "supervisor.startup_timeout_ms",
            "[100, 60000]",
        ),
        (
            "supervisor",
            "e2e_error_limit",
            "0",
            "supervisor.e2e_error_limit",
            "[1, 100000]",
        ),
        (
            "supervisor",
            "tracking_error_limit_m",
            "-0.1",
            "supervisor.tracking_error_limit_m",
            "[0.01, 2]",
        ),
        (
            "supervisor",
            "stop_deceleration",
            "[1.0, 1.0, 0.0, 1.0]",
            "supervisor.stop_deceleration[2]",
            "[0.05, 20]",
        ),
        (
            "planner",
            "mode",
            "\"spline\"",
            "planner.mode",
            "\"paper\" or \"smooth\"",
        ),
        (
            "planner",
            "waypoints_per_segment",
            "0",
            "planner.waypoints_per_segment",
            "[1, 64]",
        ),
        (
            "planner",
            "cold_time_budget_ms",
            "0.0",
            "planner.cold_time_budget_ms",
            "[1, 600000]",
        ),
        ("planner", "threads", "3", "planner.threads", "[1, 2]"),
        (
            "cycle",
            "dump_pose",
            "[1.2, 2.0, -1.2, -2.2]",
            "cycle.dump_pose[1]",
            "[-0.86, 1.05]",
        ),
        (
            "cycle",
            "transfer_speed_fraction",
            "1.5",
            "cycle.transfer_speed_fraction",
            "(0, 1]",
        ),
        (
            "ipc",
            "plan_service",
            "\"has space\"",
            "ipc.plan_service",
            "printable ASCII",
        ),
        (
            "ipc",
            "status_service",
            "\"excavator/plan\"",
            "ipc.status_service",
            "different",
        ),
        (
            "ipc",
            "command_service",
            "\"excavator/state\"",
            "ipc.command_service",
            "different",
        ),
        (
            "cycle",
            "operator_wait_s",
            "-1.0",
            "cycle.operator_wait_s",
            "[0, 86400]",
        ),
    ];
    for &(section, key, value, want_key, allowed) in cases {
        let e = err(section, key, value);
        assert_eq!(e.key(), Some(want_key), "{section}.{key} = {value}: {e}");
        let msg = e.to_string();
        assert!(msg.starts_with("runtime.toml: "), "{msg}");
        assert!(
            msg.contains(allowed),
            "{section}.{key} = {value}: {msg} lacks {allowed:?}"
        );
    }
}

#[test]
fn unknown_and_missing_keys_are_parse_errors_naming_the_key() {
    let cfg = Config::load_default().unwrap();
    let t = text().replace("rate_hz = 100.0", "rate_hz = 100.0\nrate_hx = 3");
    let e = parse_runtime(&t, "runtime.toml", &cfg.machine).unwrap_err();
    assert!(matches!(e, ConfigError::Parse { .. }), "{e}");
    assert!(e.to_string().contains("rate_hx"), "{e}");
    let t = text().replace("lock_memory = true", "");
    let e = parse_runtime(&t, "runtime.toml", &cfg.machine).unwrap_err();
    assert!(e.to_string().contains("lock_memory"), "{e}");
    // A flag of the wrong type names its key too.
    let t = text().replace("compare_cold = true", "compare_cold = \"yes\"");
    assert_ne!(t, text());
    let e = parse_runtime(&t, "runtime.toml", &cfg.machine).unwrap_err();
    assert!(e.to_string().contains("compare_cold"), "{e}");
}
