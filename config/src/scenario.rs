//! `soils.toml` and `scenarios/*.toml` -> [`SoilParams`] and [`ScenarioParams`].

use std::collections::BTreeMap;
use std::path::Path;

use planner_core::params::{
    ConstraintParams, IntervalMode, ScenarioParams, SoilParams, TaskParams, TimingParams,
    MAX_KEYPOINTS, MAX_TERRAIN_POINTS, NJ,
};
use serde::Deserialize;

use crate::check::Checker;
use crate::{parse_toml, read, ConfigError};

/// Soil presets by name (`soft`, `hard`, ...).
pub type Soils = BTreeMap<String, SoilParams>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
struct RawSoil {
    rho: f64,
    Kp: f64,
    Kv: f64,
    Ks: f64,
}

/// Reads and validates `soils.toml`.
pub fn load_soils(path: &Path) -> Result<Soils, ConfigError> {
    let text = read(path)?;
    parse_soils(&text, &path.display().to_string())
}

/// Parses and validates the text of a `soils.toml`.
pub fn parse_soils(text: &str, file: &str) -> Result<Soils, ConfigError> {
    let raw: BTreeMap<String, RawSoil> = parse_toml(text, file)?;
    let c = Checker { file };
    let mut out = Soils::new();
    for (name, s) in raw {
        out.insert(
            name.clone(),
            SoilParams {
                rho: c.positive(&format!("{name}.rho"), s.rho)?,
                kp: c.non_negative(&format!("{name}.Kp"), s.Kp)?,
                kv: c.non_negative(&format!("{name}.Kv"), s.Kv)?,
                ks: c.non_negative(&format!("{name}.Ks"), s.Ks)?,
            },
        );
    }
    if out.is_empty() {
        return Err(c.invalid("(top level)", "no tables", "at least one soil preset"));
    }
    Ok(out)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    description: String,
    paper: Option<String>,
    soil: String,
    terrain: RawTerrain,
    task: RawTask,
    constraints: RawConstraints,
    timing: RawTiming,
    initial: RawInitial,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTerrain {
    points: Vec<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    volume_min: f64,
    volume_max: f64,
    depth_min: f64,
    depth_max: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConstraints {
    entry_heading_tolerance_deg: f64,
    lift_heading_tolerance_deg: f64,
    lift_keypoints: Vec<i64>,
    dig_zone_r: [f64; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTiming {
    intervals: String,
    initial_interval: f64,
    interval_min: f64,
    interval_max: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInitial {
    feasible: bool,
    violates: Vec<String>,
    same_as: Option<String>,
    keypoints: Vec<[f64; NJ]>,
    stated: Option<RawStated>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawStated {
    tip: Vec<[f64; 2]>,
    heading_deg: Vec<f64>,
    swept_volume: f64,
    depth_b: f64,
    depth_c: f64,
}

/// Forward-kinematics values a scenario states for checking.
#[derive(Debug, Clone, PartialEq)]
pub struct StatedValues {
    /// Tip (r, z) per keypoint, m.
    pub tip: Vec<[f64; 2]>,
    /// Heading angle of d_h from +r per keypoint, deg.
    pub heading_deg: Vec<f64>,
    /// Swept volume of the initial keypoints, m^3.
    pub swept_volume: f64,
    /// Depth of b below the terrain, m.
    pub depth_b: f64,
    /// Depth of c below the terrain, m.
    pub depth_c: f64,
}

/// What a scenario claims about its initial trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct InitialClaim {
    /// Kinematically feasible as given.
    pub feasible: bool,
    /// Constraint families it breaks (scenario README names).
    pub violates: Vec<String>,
    /// Scenario with the same task and keypoints, if any.
    pub same_as: Option<String>,
    /// Stated FK values, if given.
    pub stated: Option<StatedValues>,
}

/// A loaded scenario: the numbers for the planner plus the host-side text.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// File stem.
    pub name: String,
    /// One-paragraph description.
    pub description: String,
    /// Which part of the paper it reproduces, if any.
    pub paper: Option<String>,
    /// Soil preset name.
    pub soil_name: String,
    /// Numbers for planner-core.
    pub params: ScenarioParams,
    /// Claims about the initial trajectory.
    pub initial: InitialClaim,
}

/// Initial-trajectory constraint family names a scenario may list in `violates`.
pub const FAMILY_NAMES: [&str; 11] = [
    "swept_volume",
    "depth",
    "entry_heading",
    "penetration_direction",
    "heading_monotonic",
    "translation_monotonic",
    "lift_heading",
    "joint_limits",
    "velocity",
    "entry_on_surface",
    "exit_on_surface",
];

/// Reads and validates a scenario; `soils` resolves its `soil` preset.
pub fn load_scenario(path: &Path, soils: &Soils) -> Result<Scenario, ConfigError> {
    let text = read(path)?;
    let scenario = parse_scenario(&text, &path.display().to_string(), soils)?;
    if let Some(stem) = path.file_stem().and_then(|s| s.to_str()) {
        if stem != scenario.name {
            return Err(ConfigError::Invalid {
                file: path.display().to_string(),
                key: "name".into(),
                value: format!("{:?}", scenario.name),
                allowed: format!("the file stem {stem:?}"),
            });
        }
    }
    Ok(scenario)
}

/// Parses and validates the text of a scenario file.
pub fn parse_scenario(text: &str, file: &str, soils: &Soils) -> Result<Scenario, ConfigError> {
    let raw: RawScenario = parse_toml(text, file)?;
    let c = Checker { file };

    let soil = *soils.get(&raw.soil).ok_or_else(|| {
        let names: Vec<&str> = soils.keys().map(|s| s.as_str()).collect();
        c.invalid(
            "soil",
            format!("{:?}", raw.soil),
            &format!("one of {names:?}"),
        )
    })?;

    let pts = &raw.terrain.points;
    if pts.len() < 2 || pts.len() > MAX_TERRAIN_POINTS {
        return Err(c.invalid(
            "terrain.points",
            format!("{} points", pts.len()),
            &format!("2..={MAX_TERRAIN_POINTS} points"),
        ));
    }
    let mut terrain = heapless::Vec::new();
    for (i, p) in pts.iter().enumerate() {
        c.finite_array(&format!("terrain.points[{i}]"), *p)?;
        if i > 0 && p[0] <= pts[i - 1][0] {
            return Err(c.invalid(
                &format!("terrain.points[{i}][0]"),
                p[0],
                &format!(
                    "> terrain.points[{}][0] = {} (r strictly increasing)",
                    i - 1,
                    pts[i - 1][0]
                ),
            ));
        }
        // Capacity checked above.
        let _ = terrain.push(*p);
    }

    let t = &raw.task;
    c.ordered(
        "task.volume_min",
        t.volume_min,
        "task.volume_max",
        t.volume_max,
    )?;
    c.positive("task.volume_min", t.volume_min)?;
    c.ordered("task.depth_min", t.depth_min, "task.depth_max", t.depth_max)?;
    c.non_negative("task.depth_min", t.depth_min)?;
    let task = TaskParams {
        volume_min: t.volume_min,
        volume_max: t.volume_max,
        depth_min: t.depth_min,
        depth_max: t.depth_max,
    };

    let k = &raw.initial.keypoints;
    if k.len() < 5 || k.len() > MAX_KEYPOINTS {
        return Err(c.invalid(
            "initial.keypoints",
            format!("{} keypoints", k.len()),
            &format!("5..={MAX_KEYPOINTS} keypoints (a, b, c, rotation, d, lifts)"),
        ));
    }
    let mut initial_keypoints = heapless::Vec::new();
    for (i, q) in k.iter().enumerate() {
        c.finite_array(&format!("initial.keypoints[{i}]"), *q)?;
        let _ = initial_keypoints.push(*q);
    }

    let cs = &raw.constraints;
    // A cone of half-angle 90 degrees is a half-space: the planner's rows
    // need the cone's axis to stay inside it, so 90 itself is refused.
    let tol_key = "constraints.entry_heading_tolerance_deg";
    c.within_half_open(tol_key, cs.entry_heading_tolerance_deg, 0.0, 90.0)?;
    let tol_key = "constraints.lift_heading_tolerance_deg";
    c.within_half_open(tol_key, cs.lift_heading_tolerance_deg, 0.0, 90.0)?;
    let mut lift_keypoints: heapless::Vec<usize, MAX_KEYPOINTS> = heapless::Vec::new();
    for (i, &idx) in cs.lift_keypoints.iter().enumerate() {
        let key = format!("constraints.lift_keypoints[{i}]");
        if idx < 5 || idx as usize >= k.len() {
            return Err(c.invalid(
                &key,
                idx,
                &format!("a keypoint index after d: 5..{}", k.len() - 1),
            ));
        }
        if lift_keypoints.contains(&(idx as usize)) {
            return Err(c.invalid(&key, idx, "a keypoint index not listed before"));
        }
        // Distinct indices below k.len() <= MAX_KEYPOINTS always fit.
        if lift_keypoints.push(idx as usize).is_err() {
            return Err(c.invalid(&key, idx, "at most one entry per keypoint"));
        }
    }
    c.ordered(
        "constraints.dig_zone_r[0]",
        cs.dig_zone_r[0],
        "constraints.dig_zone_r[1]",
        cs.dig_zone_r[1],
    )?;
    // r is a distance from the swing axis.
    c.non_negative("constraints.dig_zone_r[0]", cs.dig_zone_r[0])?;
    let constraints = ConstraintParams {
        entry_heading_tolerance: cs.entry_heading_tolerance_deg.to_radians(),
        lift_heading_tolerance: cs.lift_heading_tolerance_deg.to_radians(),
        lift_keypoints,
        dig_zone_r: cs.dig_zone_r,
    };

    let tm = &raw.timing;
    let mode = match tm.intervals.as_str() {
        "fixed" => IntervalMode::Fixed,
        "variable" => IntervalMode::Variable,
        other => {
            return Err(c.invalid(
                "timing.intervals",
                format!("{other:?}"),
                "\"fixed\" or \"variable\"",
            ))
        }
    };
    // A dig cycle lasts 15-20 s; an interval of minutes is a typo, and one of
    // 1e300 s would overflow the planner's waypoint arithmetic.
    let t0 = c.within_interval("timing.initial_interval", tm.initial_interval)?;
    let tlo = c.within_interval("timing.interval_min", tm.interval_min)?;
    let thi = c.within_interval("timing.interval_max", tm.interval_max)?;
    if tlo > thi {
        return Err(c.invalid(
            "timing.interval_min",
            tlo,
            &format!("<= timing.interval_max = {thi}"),
        ));
    }
    if !(tlo..=thi).contains(&t0) {
        return Err(c.invalid(
            "timing.initial_interval",
            t0,
            &format!("[{tlo}, {thi}] (the interval bounds)"),
        ));
    }
    if mode == IntervalMode::Fixed && (tlo != t0 || thi != t0) {
        return Err(c.invalid(
            "timing.interval_min",
            tlo,
            &format!("= timing.initial_interval = {t0} (fixed intervals)"),
        ));
    }
    let timing = TimingParams {
        mode,
        initial_interval: t0,
        interval_min: tlo,
        interval_max: thi,
    };

    for (i, v) in raw.initial.violates.iter().enumerate() {
        if !FAMILY_NAMES.contains(&v.as_str()) {
            return Err(c.invalid(
                &format!("initial.violates[{i}]"),
                format!("{v:?}"),
                &format!("one of {FAMILY_NAMES:?}"),
            ));
        }
    }
    if raw.initial.feasible != raw.initial.violates.is_empty() {
        return Err(c.invalid(
            "initial.feasible",
            raw.initial.feasible,
            "true exactly when initial.violates is empty",
        ));
    }
    let stated = match raw.initial.stated.clone() {
        None => None,
        Some(s) => {
            // Checked like the keypoints: monitors publish these as stated.
            let n = k.len();
            for (key, len) in [
                ("initial.stated.tip", s.tip.len()),
                ("initial.stated.heading_deg", s.heading_deg.len()),
            ] {
                if len != n {
                    return Err(c.invalid(
                        key,
                        format!("{len} entries"),
                        &format!("one per keypoint ({n})"),
                    ));
                }
            }
            for (i, p) in s.tip.iter().enumerate() {
                c.finite_array(&format!("initial.stated.tip[{i}]"), *p)?;
            }
            for (i, h) in s.heading_deg.iter().enumerate() {
                c.finite(&format!("initial.stated.heading_deg[{i}]"), *h)?;
            }
            c.non_negative("initial.stated.swept_volume", s.swept_volume)?;
            c.finite("initial.stated.depth_b", s.depth_b)?;
            c.finite("initial.stated.depth_c", s.depth_c)?;
            Some(StatedValues {
                tip: s.tip,
                heading_deg: s.heading_deg,
                swept_volume: s.swept_volume,
                depth_b: s.depth_b,
                depth_c: s.depth_c,
            })
        }
    };

    Ok(Scenario {
        name: raw.name,
        description: raw.description,
        paper: raw.paper,
        soil_name: raw.soil,
        params: ScenarioParams {
            soil,
            terrain,
            task,
            constraints,
            timing,
            initial_keypoints,
        },
        initial: InitialClaim {
            feasible: raw.initial.feasible,
            violates: raw.initial.violates,
            same_as: raw.initial.same_as,
            stated,
        },
    })
}
