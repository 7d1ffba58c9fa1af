//! `excavator plan` end to end: the Exp. I plan, its JSON read back by
//! `excavator check`, the figures, iteration limits and bad input.
use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("excavator-plan-cli-{}", std::process::id()));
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

fn read_json(path: &PathBuf) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn assert_svg(path: &PathBuf) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        text.starts_with("<svg") || text.contains("<svg"),
        "{}",
        path.display()
    );
    assert!(
        text.contains("<polyline") || text.contains("<path"),
        "{}: no lines",
        path.display()
    );
    assert!(
        text.len() > 5_000,
        "{}: only {} bytes",
        path.display(),
        text.len()
    );
}

#[test]
fn exp1_paper_plan_is_feasible_and_its_json_passes_check() {
    let json = tmp("exp1.json");
    let svg = tmp("exp1_svg");
    let (ok, stdout, stderr) = excavator(&[
        "plan",
        "--scenario",
        "exp1_constraint_satisfaction",
        "--json",
        json.to_str().unwrap(),
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}\n{stderr}");
    for needle in [
        "status",
        "feasible",
        "torque cost",
        "swept volume",
        "max depth",
        "solve time",
    ] {
        assert!(stdout.contains(needle), "summary lacks {needle}:\n{stdout}");
    }
    let v = read_json(&json);
    assert_eq!(v["feasible"], true, "{stdout}");
    assert_eq!(v["mode"], "paper");
    assert_eq!(v["pump_flow"], true);
    assert_eq!(v["init"], "scenario");
    let vol = v["swept_volume"].as_f64().unwrap();
    assert!((0.8..=1.0).contains(&vol), "swept volume {vol}");
    let q = v["waypoints_per_segment"].as_u64().unwrap() as usize;
    let kp = v["keypoints"].as_array().unwrap();
    let n_wp = 6 * q + 1;
    assert_eq!(kp.len(), 7);
    assert_eq!(v["intervals"].as_array().unwrap().len(), 6);
    assert!((v["total_time"].as_f64().unwrap() - 6.0).abs() < 1e-9);
    for key in [
        "tip_path",
        "torques",
        "velocities",
        "pump_flow_series",
        "times",
    ] {
        assert_eq!(v[key].as_array().unwrap().len(), n_wp, "{key}");
    }
    assert_eq!(v["torques"][0].as_array().unwrap().len(), 4);
    assert!(v["torque_cost"].as_f64().unwrap() > 1e9);
    assert!(v["max_depth"].as_f64().unwrap() >= 0.2);
    assert!(v["iterations"].as_u64().unwrap() >= 1);
    assert!(v["qp_solves"].as_u64().unwrap() >= v["iterations"].as_u64().unwrap());
    let history = v["history"].as_array().unwrap();
    // One record per iteration, plus at most one per solver phase (soil continuation).
    let its = v["iterations"].as_u64().unwrap() as usize;
    assert!(
        (its..=its + 2).contains(&history.len()),
        "{} records, {its} iterations",
        history.len()
    );
    // Fig. 4b: the cost falls from the first iteration to the plan (the
    // first step may already meet the volume window, so the violation of
    // the start is not necessarily in the history).
    let first_cost = history[0]["cost"].as_f64().unwrap();
    let final_cost = v["torque_cost"].as_f64().unwrap();
    assert!(
        first_cost > final_cost,
        "first {first_cost:.4e}, final {final_cost:.4e}"
    );
    assert_ne!(v["initial_keypoints"], v["keypoints"]);
    assert!(v["violations"]["swept_volume"].as_f64().unwrap() <= 1e-6);
    assert_eq!(v["smoothing"]["terrain_smoothing"], 0.0);
    // A cold solve: `warm_started` only reports the solver's own
    // continuation phases.
    assert!(v["warm_started"].is_boolean());

    // The independent checker agrees.
    let checked = tmp("exp1_checked.json");
    let (ok, stdout, stderr) = excavator(&[
        "check",
        "--scenario",
        "exp1_constraint_satisfaction",
        "--plan",
        json.to_str().unwrap(),
        "--json",
        checked.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("FEASIBLE") && !stdout.contains("INFEASIBLE"),
        "{stdout}"
    );
    let c = read_json(&checked);
    assert_eq!(c["feasible"], true);
    assert_eq!(c["waypoints_per_segment"].as_u64().unwrap() as usize, q);

    for f in ["path.svg", "history.svg", "dynamics.svg"] {
        assert_svg(&svg.join(f));
    }
}

#[test]
fn one_iteration_is_an_iteration_limit_and_still_writes_the_json() {
    let json = tmp("limit.json");
    let (ok, stdout, stderr) = excavator(&[
        "plan",
        "--scenario",
        "exp1_constraint_satisfaction",
        "--max-iterations",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("iteration_limit"), "{stdout}");
    let v = read_json(&json);
    assert_eq!(v["status"], "iteration_limit");
    assert_eq!(v["iterations"], 1);
    // One record per phase at most (the solver's soil continuation).
    let h = v["history"].as_array().unwrap().len();
    assert!((1..=2).contains(&h), "{h} history records");
    assert!(v["keypoints"].as_array().unwrap().len() == 7);
}

#[test]
fn an_expired_time_budget_is_a_time_limit_with_the_start_as_the_plan() {
    let json = tmp("budget.json");
    let (ok, stdout, stderr) = excavator(&[
        "plan",
        "--scenario",
        "exp1_constraint_satisfaction",
        "--time-budget-ms",
        "0",
        "--json",
        json.to_str().unwrap(),
        "--svg",
        tmp("budget_svg").to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let v = read_json(&json);
    assert_eq!(v["status"], "time_limit", "{stdout}");
    assert_eq!(v["feasible"], false);
    assert!(v["violations"]["swept_volume"].as_f64().unwrap() > 0.2);
    assert_eq!(v["violated"][0], "swept_volume");
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    let cfg = excavator_config::Config::load_default().unwrap();
    let exp1 = cfg.dir.join("scenarios/exp1_constraint_satisfaction.toml");
    let text = std::fs::read_to_string(exp1).unwrap();
    let nan_keypoint = text.replacen("[0.00000, 0.31660,", "[0.00000, nan,", 1);
    assert_ne!(nan_keypoint, text);
    let nan_terrain = text.replacen("[12.0, 0.0]", "[12.0, nan]", 1);
    assert_ne!(nan_terrain, text);
    let cases = [
        ("malformed.toml", "this is [not a scenario".to_string()),
        ("nan_keypoint.toml", nan_keypoint),
        ("nan_terrain.toml", nan_terrain),
    ];
    for (name, body) in cases {
        let path = tmp(name);
        std::fs::write(&path, body).unwrap();
        let json = tmp(&format!("{name}.json"));
        let (ok, stdout, stderr) = excavator(&[
            "plan",
            "--scenario",
            path.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ]);
        assert!(!ok, "{name}: accepted\n{stdout}");
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        assert!(stderr.trim().len() > 10, "{name}: no message");
    }
    for args in [
        &["plan", "--scenario", "no_such_scenario"][..],
        &[
            "plan",
            "--scenario",
            "exp1_constraint_satisfaction",
            "--waypoints",
            "0",
        ],
        &[
            "plan",
            "--scenario",
            "exp1_constraint_satisfaction",
            "--max-iterations",
            "0",
        ],
        &["plan"],
    ] {
        let (ok, _, stderr) = excavator(args);
        assert!(
            !ok && !stderr.contains("panicked") && !stderr.is_empty(),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn an_unwritable_json_path_fails_before_any_work() {
    // The report used to be written only at the end: after a solve, or
    // after a whole session of digging whose summary was then lost.
    let bad = "/nonexistent-excavator-dir/report.json";
    for args in [
        &[
            "plan",
            "--scenario",
            "exp1_constraint_satisfaction",
            "--json",
            bad,
        ][..],
        &["plan", "--compare", "exp2", "--svg", "/tmp", "--json", bad],
        &["run", "--cycles", "1", "--no-ipc", "--json", bad],
        &["demo", "--cycles", "1", "--json", bad],
    ] {
        let (ok, stdout, stderr) = excavator(args);
        assert!(!ok, "{args:?}: accepted\n{stdout}");
        assert!(
            stderr.contains("--json") && stderr.contains(bad),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        // Nothing was planned or dug: no summary, no cycle table.
        assert!(stdout.trim().is_empty(), "{args:?}: {stdout}");
    }
}

#[test]
fn comparison_figures() {
    let dir = tmp("compare");
    for (which, file) in [("exp2", "fig5_exp2.svg"), ("exp3", "fig6_exp3.svg")] {
        let json = tmp(&format!("{which}.json"));
        let (ok, stdout, stderr) = excavator(&[
            "plan",
            "--compare",
            which,
            "--svg",
            dir.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ]);
        assert!(ok, "{which}: {stderr}");
        assert!(stdout.contains(if which == "exp2" { "Exp II" } else { "Exp III" }));
        assert_svg(&dir.join(file));
        let v = read_json(&json);
        assert_eq!(v["plans"].as_array().unwrap().len(), 2);
    }
}

#[test]
fn init_search_starts_from_the_searched_trajectory() {
    let json = tmp("search.json");
    let (ok, stdout, stderr) = excavator(&[
        "plan",
        "--scenario",
        "exp1_constraint_satisfaction",
        "--init",
        "search",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("init search"), "{stdout}");
    let v = read_json(&json);
    assert_eq!(v["init"], "search");
    assert!(v["init_time_us"].as_u64().is_some());
    // The reference scenario's start meets the limits: the strict pass.
    assert_eq!(v["init_relaxed"], false);
    assert_eq!(v["feasible"], true, "{stdout}");
    let vol = v["swept_volume"].as_f64().unwrap();
    assert!((0.8..=1.0).contains(&vol), "swept volume {vol}");
    // Not the scenario's own start.
    let cfg = excavator_config::Config::load_default().unwrap();
    let sc = cfg.scenario("exp1_constraint_satisfaction").unwrap();
    let start: Vec<[f64; 4]> = serde_json::from_value(v["initial_keypoints"].clone()).unwrap();
    assert_ne!(start, sc.params.initial_keypoints.to_vec());
}
