//! The shipped config loads; bad values are rejected with file, key, value and range.
use excavator_config::{parse_machine, parse_scenario, parse_soils, Config, ConfigError};

fn machine_text() -> String {
    std::fs::read_to_string(excavator_config::default_config_dir().join("machine.toml")).unwrap()
}

fn scenario_text(name: &str) -> String {
    let p = excavator_config::default_config_dir()
        .join("scenarios")
        .join(format!("{name}.toml"));
    std::fs::read_to_string(p).unwrap()
}

/// Replaces the first line starting with `key =` inside `[section]`.
fn set(text: &str, section: &str, key: &str, value: &str) -> String {
    let mut out = String::new();
    let mut in_sec = section.is_empty();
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

fn invalid_key(r: Result<impl std::fmt::Debug, ConfigError>) -> (String, String) {
    match r {
        Err(e @ ConfigError::Invalid { .. }) => (e.key().unwrap().to_string(), e.to_string()),
        other => panic!("expected an Invalid error, got {other:?}"),
    }
}

#[test]
fn shipped_config_loads() {
    let cfg = Config::load_default().expect("config/ loads");
    assert_eq!(cfg.machine.boom.length, 5.7);
    assert_eq!(cfg.machine.boom.mass.com, [0.45 * 5.7, 0.0, 0.30]);
    assert_eq!(cfg.machine.hydraulics.boom.count, 2);
    assert!(cfg.soils.contains_key("soft") && cfg.soils.contains_key("hard"));
    let paths = cfg.scenario_paths().unwrap();
    assert_eq!(paths.len(), 6, "{paths:?}");
    for p in paths {
        let s = excavator_config::load_scenario(&p, &cfg.soils).expect("scenario loads");
        assert_eq!(s.params.initial_keypoints.len(), 7);
        assert!(s.params.terrain.len() >= 2);
    }
}

#[test]
fn negative_mass_names_key_and_range() {
    let t = set(&machine_text(), "boom", "mass", "-3.0");
    let (key, msg) = invalid_key(parse_machine(&t, "machine.toml"));
    assert_eq!(key, "boom.mass");
    assert!(
        msg.contains("machine.toml") && msg.contains("-3") && msg.contains("> 0"),
        "{msg}"
    );
}

#[test]
fn q_min_not_below_q_max() {
    let t = set(&machine_text(), "stick", "q_min", "-0.5");
    let (key, msg) = invalid_key(parse_machine(&t, "machine.toml"));
    assert_eq!(key, "stick.q_min");
    assert!(msg.contains("stick.q_max"), "{msg}");
}

#[test]
fn non_finite_numbers_rejected() {
    let t = set(&machine_text(), "swing", "torque_max", "nan");
    assert_eq!(invalid_key(parse_machine(&t, "m")).0, "swing.torque_max");
    let t = set(&machine_text(), "hydraulics", "bulk_modulus", "inf");
    assert_eq!(
        invalid_key(parse_machine(&t, "m")).0,
        "hydraulics.bulk_modulus"
    );
}

#[test]
fn bucket_heel_must_form_a_triangle() {
    // Heel on the pin-tip line: no triangle.
    let t = set(&machine_text(), "bucket", "heel", "[0.725, 0.0]");
    let (key, msg) = invalid_key(parse_machine(&t, "machine.toml"));
    assert_eq!(key, "bucket.heel");
    assert!(msg.contains("triangle"), "{msg}");
}

#[test]
fn unknown_key_is_a_parse_error_naming_it() {
    let t = machine_text().replace("[limits]", "[limits]\ngravty = 9.8");
    match parse_machine(&t, "machine.toml") {
        Err(ConfigError::Parse { message, .. }) => assert!(message.contains("gravty"), "{message}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn cylinder_sign_and_rod() {
    let t = set(&machine_text(), "hydraulics.stick", "sign", "0");
    assert_eq!(
        invalid_key(parse_machine(&t, "m")).0,
        "hydraulics.stick.sign"
    );
    let t = set(&machine_text(), "hydraulics.boom", "rod", "0.2");
    assert_eq!(invalid_key(parse_machine(&t, "m")).0, "hydraulics.boom.rod");
}

#[test]
fn scenario_errors() {
    let soils = parse_soils(
        "[soft]\nrho = 1000.0\nKp = 1.0\nKv = 300.0\nKs = 0.5\n",
        "soils",
    )
    .unwrap();
    let base = scenario_text("exp3_soft_soil");
    let t = base.replace("[[3.0, 0.0], [12.0, 0.0]]", "[[3.0, 0.0], [2.0, 0.0]]");
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "terrain.points[1][0]"
    );
    let t = base.replace("points = [[3.0, 0.0], [12.0, 0.0]]", "points = []");
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "terrain.points"
    );
    let t = set(&base, "task", "volume_min", "1.5");
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "task.volume_min"
    );
    let t = base.replace("soil = \"soft\"", "soil = \"clay\"");
    assert_eq!(invalid_key(parse_scenario(&t, "s", &soils)).0, "soil");
    let t = set(&base, "timing", "intervals", "\"sometimes\"");
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "timing.intervals"
    );
    let t = base.replace(
        "[0.00000, 0.35161, -1.45451, -0.14451]",
        "[0.0, nan, 0.0, 0.0]",
    );
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "initial.keypoints[0][1]"
    );
    // The planner needs a cone's axis inside it: 90 degrees is refused.
    let t = set(&base, "constraints", "entry_heading_tolerance_deg", "90.0");
    let (key, msg) = invalid_key(parse_scenario(&t, "s", &soils));
    assert_eq!(key, "constraints.entry_heading_tolerance_deg");
    assert!(msg.contains("[0, 90)"), "{msg}");
    let t = set(&base, "constraints", "lift_heading_tolerance_deg", "90.0");
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "constraints.lift_heading_tolerance_deg"
    );
    let t = set(&base, "constraints", "dig_zone_r", "[-2.0, 8.37]");
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "constraints.dig_zone_r[0]"
    );
    // A duplicate lift keypoint used to be kept, and entries past the
    // tenth silently dropped (so keypoint 6 lost its lift rows).
    let t = set(&base, "constraints", "lift_keypoints", "[5, 5, 6]");
    let (key, msg) = invalid_key(parse_scenario(&t, "s", &soils));
    assert_eq!(key, "constraints.lift_keypoints[1]");
    assert!(msg.contains("not listed before"), "{msg}");
    let t = set(
        &base,
        "constraints",
        "lift_keypoints",
        "[5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 6]",
    );
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "constraints.lift_keypoints[1]"
    );
    for key in ["initial_interval", "interval_min", "interval_max"] {
        let t = set(&base, "timing", key, "1e300");
        let (k, msg) = invalid_key(parse_scenario(&t, "s", &soils));
        assert_eq!(k, format!("timing.{key}"));
        assert!(msg.contains("(0, 60]"), "{msg}");
    }
    let t = set(&base, "initial.stated", "swept_volume", "nan");
    assert_eq!(
        invalid_key(parse_scenario(&t, "s", &soils)).0,
        "initial.stated.swept_volume"
    );
    let t = set(&base, "initial.stated", "heading_deg", "[]");
    let (key, msg) = invalid_key(parse_scenario(&t, "s", &soils));
    assert_eq!(key, "initial.stated.heading_deg");
    assert!(msg.contains("one per keypoint (7)"), "{msg}");
    let bad_soil = parse_soils(
        "[soft]\nrho = -1.0\nKp = 1.0\nKv = 300.0\nKs = 0.5\n",
        "soils.toml",
    );
    assert_eq!(invalid_key(bad_soil).0, "soft.rho");
}
