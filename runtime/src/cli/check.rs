//! `excavator check`: the independent fine-grid feasibility check of a
//! scenario's initial trajectory or of a plan report, as a table (and JSON).

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use excavator_config::Config;
use planner_core::checker::{check, CheckReport, CheckSettings, Clearance};
use planner_core::constraints::{Family, FamilySummary, Location};
use planner_core::model::{Data, Model};
use planner_core::params::{joint::NAMES, NJ};
use planner_core::trajectory::{waypoints_for_step, InterpolationMode};
use serde_json::{json, Value};

/// Interpolation mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// The paper's linear interpolation with junction accelerations.
    Paper,
    /// Clamped cubic spline.
    Smooth,
}

/// On or off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Switch {
    /// Enforced.
    On,
    /// Reported only.
    Off,
}

/// `excavator check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Scenario file, or a name in config/scenarios.
    #[arg(long)]
    scenario: String,
    /// Plan report JSON with `keypoints` (rad, list of `[4]`) and `intervals`
    /// (s); optional `mode` and `waypoints_per_segment`. Default: the
    /// scenario's initial trajectory at its initial intervals.
    #[arg(long)]
    plan: Option<PathBuf>,
    /// Interpolation mode (default: the plan's `mode`, else paper).
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// Whether the pump-flow constraint counts for feasibility.
    #[arg(long, value_enum, default_value = "on")]
    pump_flow: Switch,
    /// Waypoints per segment Q (default: the plan's, else a step of about
    /// 0.02 s at the scenario's initial interval).
    #[arg(long)]
    waypoints: Option<usize>,
    /// Also write the result as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

struct Plan {
    keypoints: Vec<[f64; NJ]>,
    intervals: Vec<f64>,
    mode: Option<Mode>,
    waypoints: Option<usize>,
    source: String,
}

fn numbers(v: &Value, what: &str) -> Result<Vec<f64>, String> {
    let a = v
        .as_array()
        .ok_or_else(|| format!("plan: {what} must be a list of numbers"))?;
    a.iter()
        .enumerate()
        .map(|(i, x)| {
            x.as_f64()
                .ok_or_else(|| format!("plan: {what}[{i}] is not a number"))
        })
        .collect()
}

fn read_plan(path: &PathBuf) -> Result<Plan, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let v: Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: not JSON: {e}", path.display()))?;
    let kp = v
        .get("keypoints")
        .and_then(Value::as_array)
        .ok_or_else(|| format!("{}: no `keypoints` list", path.display()))?;
    let mut keypoints = Vec::new();
    for (i, k) in kp.iter().enumerate() {
        let q = numbers(k, &format!("keypoints[{i}]"))?;
        let q: [f64; NJ] = q.try_into().map_err(|q: Vec<f64>| {
            format!("plan: keypoints[{i}] has {} entries, not {NJ}", q.len())
        })?;
        keypoints.push(q);
    }
    let intervals = numbers(
        v.get("intervals")
            .ok_or_else(|| format!("{}: no `intervals` list", path.display()))?,
        "intervals",
    )?;
    // Optional, but a value that is there must mean something: a `mode`
    // that is not a string or a Q that is not a whole number is an error,
    // not silently the default.
    let mode = match v.get("mode") {
        None | Some(Value::Null) => None,
        Some(m) => match m.as_str() {
            Some("paper") => Some(Mode::Paper),
            Some("smooth") => Some(Mode::Smooth),
            _ => return Err(format!("plan: mode {m} is not \"paper\" or \"smooth\"")),
        },
    };
    let waypoints = match v.get("waypoints_per_segment") {
        None | Some(Value::Null) => None,
        Some(q) => Some(
            q.as_u64()
                .ok_or_else(|| format!("plan: waypoints_per_segment {q} is not a whole number"))?
                as usize,
        ),
    };
    Ok(Plan {
        keypoints,
        intervals,
        mode,
        waypoints,
        source: path.display().to_string(),
    })
}

/// How a family's checked value is shown: unit and scale from the checker's SI value.
pub(super) fn display_unit(f: Family) -> (&'static str, f64) {
    match f {
        Family::SweptVolume => ("m^3", 1.0),
        Family::EntryHeading | Family::LiftHeading => ("deg", 180.0 / std::f64::consts::PI),
        Family::HeadingMonotonic | Family::TranslationMonotonic => {
            ("deg turn", 180.0 / std::f64::consts::PI)
        }
        Family::Velocity => ("rad/s", 1.0),
        Family::Torque => ("kN m", 1e-3),
        Family::JointLimits => ("rad", 1.0),
        Family::IntervalBounds => ("s", 1.0),
        Family::PumpFlow => ("l/s", 1e3),
        _ => ("m", 1.0),
    }
}

fn where_text(l: &Location) -> String {
    let mut parts = Vec::new();
    if let Some(k) = l.keypoint {
        parts.push(format!("k{k}"));
    }
    if let Some(s) = l.state {
        parts.push(format!("waypoint {s}"));
    }
    if let Some(j) = l.joint {
        parts.push(NAMES.get(j).copied().unwrap_or("?").to_string());
    }
    let p = l.part.name();
    if !p.is_empty() {
        parts.push(p.to_string());
    }
    parts.push(format!("t={:.3} s", l.time));
    parts.join(" ")
}

fn status(f: &FamilySummary, enforced: bool) -> &'static str {
    match (f.worst.is_some(), f.satisfied(), enforced) {
        (false, _, _) => "-",
        (_, true, _) => "ok",
        (_, false, true) => "VIOLATED",
        (_, false, false) => "over (off)",
    }
}

fn bound(x: f64, scale: f64) -> String {
    if x.is_finite() {
        format!("{:.4}", x * scale)
    } else {
        "-".into()
    }
}

fn table(r: &CheckReport, title: &str) -> String {
    let mut out = format!("{title}\n");
    out.push_str(&format!(
        "{:<24} {:>10} {:>10} {:>10} {:>10}  {:<9} {:<10} {:>6}  where\n",
        "family", "value", "lower", "upper", "margin", "unit", "status", "n"
    ));
    for (f, &on) in r.families.iter().zip(r.enforced.iter()) {
        let (unit, s) = display_unit(f.family);
        // On-surface covers a and d; the worst one names the row.
        let name = f
            .worst
            .map_or(f.family.name(), |w| w.location.name(f.family));
        match f.worst {
            Some(w) => out.push_str(&format!(
                "{:<24} {:>10.4} {:>10} {:>10} {:>10.4}  {:<9} {:<10} {:>6}  {}\n",
                name,
                w.value * s,
                bound(w.lower, s),
                bound(w.upper, s),
                w.margin * s,
                unit,
                status(f, on),
                f.rows,
                where_text(&w.location)
            )),
            None => out.push_str(&format!("{name:<24} (nothing to check)\n")),
        }
    }
    let clearance = |c: &Option<Clearance>| match c {
        Some(c) => format!("{:.3} m at t={:.3} s, r={:.3} m", c.clearance, c.time, c.r),
        None => "never outside the dig zone".into(),
    };
    out.push_str(&format!(
        "torque cost J = {}\n",
        r.torque_cost.map_or(
            "n/a (a waypoint is outside the joint range)".into(),
            |c| format!("{c:.6e} N^2 m^2 s")
        )
    ));
    out.push_str(&format!(
        "boom clearance outside the dig zone: {}\nstick clearance outside the dig zone: {}\n",
        clearance(&r.boom_clearance),
        clearance(&r.stick_clearance)
    ));
    out.push_str(&format!(
        "{} fine-grid points, {} states outside the joint range, duration {:.3} s\n",
        r.grid_points, r.out_of_range_states, r.duration
    ));
    let violated: Vec<&str> = r.violated().map(|(n, _)| n).collect();
    if violated.is_empty() {
        out.push_str("FEASIBLE\n");
    } else {
        out.push_str(&format!("INFEASIBLE: {}\n", violated.join(", ")));
    }
    out
}

fn location_json(l: &Location) -> Value {
    json!({
        "keypoint": l.keypoint,
        "state": l.state,
        "joint": l.joint.map(|j| NAMES.get(j).copied().unwrap_or("?")),
        "part": if l.part.name().is_empty() { Value::Null } else { json!(l.part.name()) },
        "time": l.time,
    })
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

fn report_json(r: &CheckReport, scenario: &str, source: &str, q: usize) -> Value {
    let families: Vec<Value> = r
        .families
        .iter()
        .zip(r.enforced.iter())
        .map(|(f, &on)| {
            let w = f.worst.map(|w| {
                json!({
                    "value": finite_or_null(w.value),
                    "lower": finite_or_null(w.lower),
                    "upper": finite_or_null(w.upper),
                    "limit": finite_or_null(w.limit),
                    "margin": finite_or_null(w.margin),
                    "where": location_json(&w.location),
                    "name": w.location.name(f.family),
                })
            });
            json!({
                "family": f.family.name(),
                "unit": "SI (rad for angles, m^3/s for pump flow)",
                "checked": f.rows,
                "enforced": on,
                "satisfied": f.satisfied(),
                "max_violation": f.max_violation(),
                "worst": w,
            })
        })
        .collect();
    let clearance = |c: &Option<Clearance>| {
        c.map(|c| json!({"clearance": c.clearance, "time": c.time, "r": c.r}))
    };
    json!({
        "scenario": scenario,
        "plan": source,
        "mode": match r.mode { InterpolationMode::Paper => "paper", InterpolationMode::Smooth => "smooth" },
        "waypoints_per_segment": q,
        "feasible": r.feasible(),
        "violated": r.violated().map(|(n, _)| n).collect::<Vec<_>>(),
        "torque_cost": r.torque_cost,
        "families": families,
        "boom_clearance": clearance(&r.boom_clearance),
        "stick_clearance": clearance(&r.stick_clearance),
        "grid_points": r.grid_points,
        "out_of_range_states": r.out_of_range_states,
        "duration": r.duration,
    })
}

/// Runs `check`.
pub fn run(config: &Config, a: CheckArgs) -> Result<(), String> {
    let sc = config.scenario(&a.scenario).map_err(|e| e.to_string())?;
    let model = Model::new(&config.machine).map_err(|e| e.to_string())?;
    let plan = match &a.plan {
        Some(p) => read_plan(p)?,
        None => Plan {
            keypoints: sc.params.initial_keypoints.to_vec(),
            intervals: vec![
                sc.params.timing.initial_interval;
                sc.params.initial_keypoints.len().saturating_sub(1)
            ],
            mode: None,
            waypoints: None,
            source: "initial".into(),
        },
    };
    let mode = match a.mode.or(plan.mode).unwrap_or(Mode::Paper) {
        Mode::Paper => InterpolationMode::Paper,
        Mode::Smooth => InterpolationMode::Smooth,
    };
    let q = match a.waypoints.or(plan.waypoints) {
        Some(q) => q,
        None => waypoints_for_step(sc.params.timing.initial_interval, 0.02)
            .map_err(|e| e.to_string())?,
    };
    let mut settings = CheckSettings::new(mode, q);
    settings.pump_flow = a.pump_flow == Switch::On;
    let mut data = Data::new(&model);
    let r = check(
        &model,
        &mut data,
        &sc.params,
        &plan.keypoints,
        &plan.intervals,
        &settings,
    )
    .map_err(|e| e.to_string())?;
    let title = format!(
        "{} - {} trajectory, {:?} mode, Q = {q}, pump flow {}",
        sc.name,
        plan.source,
        mode,
        if settings.pump_flow { "on" } else { "off" }
    );
    print!("{}", table(&r, &title));
    if let Some(path) = &a.json {
        let v = report_json(&r, &sc.name, &plan.source, q);
        let text = serde_json::to_string_pretty(&v).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan_file(name: &str, extra: &str) -> PathBuf {
        let path = std::env::temp_dir().join(format!(
            "excavator-check-{}-{name}.json",
            std::process::id()
        ));
        let text = format!(
            r#"{{"keypoints": [[0, 0.5, -1.5, -1], [0, 0.4, -1.4, -1]], "intervals": [1.0]{extra}}}"#
        );
        std::fs::write(&path, text).expect("temp file");
        path
    }

    #[test]
    fn a_plan_whose_mode_or_q_is_malformed_is_an_error_not_the_default() {
        for (name, extra, what) in [
            (
                "q-float",
                r#", "waypoints_per_segment": 20.0"#,
                "waypoints_per_segment",
            ),
            (
                "q-negative",
                r#", "waypoints_per_segment": -20"#,
                "waypoints_per_segment",
            ),
            (
                "q-string",
                r#", "waypoints_per_segment": "20""#,
                "waypoints_per_segment",
            ),
            ("mode-number", r#", "mode": 1"#, "mode"),
            ("mode-name", r#", "mode": "cubic""#, "mode"),
        ] {
            let path = plan_file(name, extra);
            let r = read_plan(&path);
            let _ = std::fs::remove_file(&path);
            let e = r.err().unwrap_or_else(|| panic!("{name}: accepted"));
            assert!(e.contains(what), "{name}: {e}");
        }
        let path = plan_file("ok", r#", "waypoints_per_segment": 20, "mode": "smooth""#);
        let r = read_plan(&path);
        let _ = std::fs::remove_file(&path);
        let plan = r.expect("a well-formed plan");
        assert_eq!(plan.waypoints, Some(20));
        assert_eq!(plan.mode, Some(Mode::Smooth));
        let path = plan_file("absent", "");
        let r = read_plan(&path);
        let _ = std::fs::remove_file(&path);
        let plan = r.expect("mode and Q are optional");
        assert_eq!((plan.waypoints, plan.mode), (None, None));
    }
}
