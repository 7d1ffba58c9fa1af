//! `excavator demo --cycles 2`: completes, every cycle planned feasible and
//! tracked by the simulated machine, soil dug, figures and the candump log
//! written; and bad arguments give clear errors.

use std::process::Command;

use excavator_tests::scratch_dir;
use planner_core::terrain::{area_between, DefaultTerrain};
use serde_json::Value;

#[test]
fn demo_two_cycles_feasible_and_tracked() {
    if cfg!(debug_assertions) {
        // The plant and the SQP must keep up with the wall clock.
        println!("SKIPPED: demo test needs an optimised build (cargo test --release)");
        return;
    }
    let dir = scratch_dir("demo2");
    let json = dir.join("demo.json");
    let log = dir.join("bus.log");
    let figs = dir.join("figures");
    let out = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args(["demo", "--cycles", "2"])
        .arg("--json")
        .arg(&json)
        .arg("--can-log")
        .arg(&log)
        .arg("--out")
        .arg(&figs)
        .output()
        .expect("run demo");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "demo failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("cycle  warm status"), "no table: {stdout}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let cycles = v["cycles"].as_array().unwrap();
    assert_eq!(cycles.len(), 2);
    for (k, c) in cycles.iter().enumerate() {
        assert_eq!(c["cycle"], k as u64);
        // Cycle 1 plans warm. The plant's real dig varies from run to run,
        // and on some grounds the warm start ends infeasible (the entry
        // drifts back to the pit's 1 mm edge wall, where the on-surface row
        // cannot be linearised); the loop then retries cold on the same
        // ground, which must have happened and been recorded. A valid warm
        // replan is compared with a cold plan (`planner.compare_cold`), and
        // the cheaper valid one runs, the other recorded.
        let alternative = &c["alternative"];
        if k > 0 && c["warm"] == false {
            let why = c["cold_retry_after"].as_str().unwrap_or("");
            assert!(
                why.starts_with("warm start") || alternative["warm"] == true,
                "cycle {k}: cold without a warm attempt: {c}"
            );
        } else {
            assert_eq!(c["warm"], k > 0, "cycle {k}: {c}");
        }
        if k == 0 || c["cold_retry_after"].is_string() {
            assert!(alternative.is_null(), "cycle {k}: {c}");
        } else {
            assert_ne!(alternative["warm"], c["warm"], "cycle {k}: {c}");
            if alternative["valid"] == true {
                let (kept, other) = (&c["torque_cost"], &alternative["torque_cost"]);
                assert!(kept.as_f64() <= other.as_f64(), "cycle {k}: {c}");
            }
        }
        assert_eq!(c["feasible"], true, "cycle {k}: {c}");
        assert!(
            ["converged", "iteration_limit", "time_limit"].contains(&c["status"].as_str().unwrap()),
            "{c}"
        );
        // Bare names, as `plan` and `run` give them; the detail beside it.
        assert!(c["infeasible_family"].is_null(), "{c}");
        assert!(c["invalid_input_field"].is_null(), "{c}");
        for key in ["plan_time_ms", "torque_cost", "swept_volume_m3"] {
            assert!(c[key].as_f64().unwrap() > 0.0, "cycle {k} {key}: {c}");
        }
        assert!(c["iterations"].as_u64().unwrap() > 0);
        // Soil came out of the plant's ground.
        assert!(c["volume_dug_m3"].as_f64().unwrap() > 0.1, "cycle {k}: {c}");
        // Tracked: within the 5 cm bound of hil-sim's Exp IV test.
        let rms = c["tracking_rms_m"].as_f64().unwrap();
        assert!(rms > 0.0 && rms < 0.05, "cycle {k}: tip RMS {rms} m");
        let nrms = c["torque_nrms"].as_array().unwrap();
        assert_eq!(nrms.len(), 4);
        assert!(nrms.iter().all(|x| x.as_f64().unwrap().is_finite()));
        assert!(c["deadline_misses"].as_u64().is_some());
        assert!(c["supervisor_events"].as_array().is_some());
    }
    // Each cycle's ground is the previous one lowered by what the runtime
    // recorded as dug there; the final profile follows the last dig.
    let profile = |p: &Value| -> DefaultTerrain {
        let points: Vec<[f64; 2]> = serde_json::from_value(p.clone()).unwrap();
        DefaultTerrain::new(&points).unwrap()
    };
    let cfg = excavator_config::Config::load_default().unwrap();
    let scenario = cfg.scenario("exp3_soft_soil").unwrap();
    let ground: Vec<_> = cycles
        .iter()
        .map(|c| profile(&c["planned_on_terrain_m"]))
        .chain([profile(&v["final_terrain_m"])])
        .collect();
    assert_eq!(ground[0].points(), &scenario.params.terrain[..]);
    for (k, c) in cycles.iter().enumerate() {
        let area = c["area_dug_runtime_m2"].as_f64().unwrap();
        let between = area_between(&ground[k], &ground[k + 1]);
        assert!(
            area > 0.1 && (between - area).abs() < 1e-9,
            "cycle {k}: {between} vs {area}"
        );
    }
    // No hold, fault or e-stop.
    assert!(v["stopped"].is_null(), "{v}");
    assert_eq!(v["stream"]["final_state"], "ready");
    for c in cycles {
        for e in c["supervisor_events"].as_array().unwrap() {
            let e = e.as_str().unwrap();
            assert!(
                !e.contains("-> hold") && !e.contains("-> fault") && !e.contains("-> estop"),
                "{e}"
            );
        }
    }
    for f in ["terrain.svg", "cycle0_fig7.svg", "cycle1_fig7.svg"] {
        let text = std::fs::read_to_string(figs.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(text.starts_with("<svg"), "{f}");
    }
    // The whole bus: setpoints of the runtime (0x10) and feedback of the ECUs.
    let bus = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = bus.lines().collect();
    assert!(lines.len() > 10_000, "{} frames", lines.len());
    assert!(lines
        .iter()
        .all(|l| l.starts_with('(') && l.contains(" inproc ")));
    assert!(
        lines.iter().any(|l| l.contains("10#")),
        "no frame from the runtime"
    );
    assert!(
        lines.iter().any(|l| l.contains("22#")),
        "no frame from the boom ECU"
    );
}

#[test]
fn demo_rejects_bad_arguments_with_clear_errors() {
    let out = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args(["demo", "--cycles", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--cycles") && err.contains("0"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args([
            "run",
            "--can",
            "not a valid name!",
            "--cycles",
            "1",
            "--no-ipc",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--can") && err.contains("inproc"), "{err}");
}
