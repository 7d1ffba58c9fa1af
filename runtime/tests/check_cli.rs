//! `excavator check` end to end: the scenario claims, plans from JSON, options, errors.
use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

const SCENARIOS: [&str; 6] = [
    "exp1_constraint_satisfaction",
    "exp2_variable_time",
    "exp3_soft_soil",
    "exp3_hard_soil",
    "slope_bank_15deg",
    "trench_near_edge",
];

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("excavator-check-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn excavator(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_excavator"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn check_json(args: &[&str], name: &str) -> (String, Value) {
    let path = tmp(name);
    let p = path.to_str().unwrap();
    let mut all = args.to_vec();
    all.extend(["--json", p]);
    let (ok, stdout, stderr) = excavator(&all);
    assert!(ok, "{args:?}: {stderr}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    (stdout, v)
}

fn family<'a>(v: &'a Value, name: &str) -> &'a Value {
    v["families"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["family"] == name)
        .unwrap()
}

#[test]
fn initial_trajectories_agree_with_the_scenario_claims() {
    let cfg = excavator_config::Config::load_default().unwrap();
    for name in SCENARIOS {
        let sc = cfg.scenario(name).unwrap();
        let (stdout, v) = check_json(&["check", "--scenario", name], &format!("{name}.json"));
        let kinematic: Vec<&str> = v["violated"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap())
            .filter(|n| *n != "torque" && *n != "pump_flow")
            .collect();
        let claimed: Vec<&str> = sc.initial.violates.iter().map(String::as_str).collect();
        assert_eq!(kinematic, claimed, "{name}");
        // Torque and pump flow fit on every initial trajectory (paper mode).
        for f in ["torque", "pump_flow", "velocity"] {
            assert_eq!(family(&v, f)["satisfied"], true, "{name} {f}");
        }
        assert!(v["torque_cost"].as_f64().unwrap() > 1e10);
        // The table names every family and the verdict.
        for f in [
            "swept_volume",
            "depth",
            "entry_heading",
            "pump_flow",
            "lift_clearance",
            "torque cost J",
        ] {
            assert!(stdout.contains(f), "{name}: table lacks {f}\n{stdout}");
        }
        let verdict = if claimed.is_empty() {
            "FEASIBLE"
        } else {
            "INFEASIBLE: swept_volume"
        };
        assert!(stdout.contains(verdict), "{name}\n{stdout}");
    }
}

#[test]
fn a_plan_report_smooth_mode_and_pump_switch() {
    let cfg = excavator_config::Config::load_default().unwrap();
    let sc = cfg.scenario("exp3_soft_soil").unwrap();
    // Twice as fast: the pump cannot keep up; paper mode.
    let plan = serde_json::json!({
        "keypoints": sc.params.initial_keypoints.to_vec(),
        "intervals": vec![0.5; 6],
    });
    let path = tmp("fast_plan.json");
    std::fs::write(&path, plan.to_string()).unwrap();
    let p = path.to_str().unwrap();
    let (stdout, v) = check_json(
        &["check", "--scenario", "exp3_soft_soil", "--plan", p],
        "fast.json",
    );
    assert_eq!(v["feasible"], false);
    let violated: Vec<&str> = v["violated"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap())
        .collect();
    assert!(
        violated.contains(&"pump_flow") && violated.contains(&"interval_bounds"),
        "{violated:?}"
    );
    assert!(stdout.contains("VIOLATED"));
    // Pump flow off: still reported, no longer counted.
    let (_, off) = check_json(
        &[
            "check",
            "--scenario",
            "exp3_soft_soil",
            "--plan",
            p,
            "--pump-flow",
            "off",
        ],
        "fast_off.json",
    );
    assert_eq!(family(&off, "pump_flow")["enforced"], false);
    assert_eq!(family(&off, "pump_flow")["satisfied"], false);
    assert!(!off["violated"]
        .as_array()
        .unwrap()
        .iter()
        .any(|x| x == "pump_flow"));
    // A scenario file path works as well as a name; smooth mode.
    let file = cfg.dir.join("scenarios/trench_near_edge.toml");
    let (_, sm) = check_json(
        &[
            "check",
            "--scenario",
            file.to_str().unwrap(),
            "--mode",
            "smooth",
        ],
        "trench_smooth.json",
    );
    assert_eq!(sm["mode"], "smooth");
    // The spline overshoots the bucket's lower stop.
    assert_eq!(family(&sm, "joint_limits")["satisfied"], false);
}

#[test]
fn bad_input_is_an_error_message_not_a_panic() {
    let bad = tmp("bad_plan.json");
    for (text, needle) in [
        ("{\"keypoints\": [[0,0,0]], \"intervals\": []}", "entries"),
        ("{\"intervals\": [1]}", "keypoints"),
        ("not json", "not JSON"),
        (
            "{\"keypoints\": [[0,0.35,-1.45,-0.14],[0,0.31,-1.43,-0.5],[0,0.26,-1.43,-0.85],[0,0.25,-1.43,-1.2],[0,0.2,-1.43,-1.6]], \"intervals\": [1, 0, 1, 1]}",
            "interval",
        ),
    ] {
        std::fs::write(&bad, text).unwrap();
        let (ok, _, stderr) = excavator(&["check", "--scenario", "exp1_constraint_satisfaction", "--plan", bad.to_str().unwrap()]);
        assert!(!ok, "{text}");
        assert!(stderr.contains(needle) && !stderr.contains("panicked"), "{text}: {stderr}");
    }
    let (ok, _, stderr) = excavator(&["check", "--scenario", "no_such_scenario"]);
    assert!(!ok && !stderr.contains("panicked"), "{stderr}");
}
