//! What the survey examples and the benchmarks share (included by path).

use planner_core::checker::{CheckError, CheckReport};
use planner_core::constraints::{Problem, Settings};
use planner_core::linkage::Linkage;
use planner_core::model::Model;
use planner_core::params::ScenarioParams;
use planner_core::soil::{DefaultBucketElements, SoilModel};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::check_waypoints_per_segment;

/// The scenario's task on `terrain` as the runtime poses it (one velocity
/// row per distinct velocity), with or without the pump limit.
pub fn planning_problem<'a>(
    model: &'a Model,
    scenario: &'a ScenarioParams,
    terrain: &'a DefaultTerrain,
    soil: &'a SoilModel,
    elements: &'a DefaultBucketElements,
    linkage: &'a Linkage,
    pump_flow: bool,
) -> Problem<'a, DefaultTerrain, 40> {
    Problem {
        model,
        scenario,
        surface: terrain,
        soil,
        elements,
        linkage,
        settings: Settings {
            pump_flow,
            distinct_velocity_rows_only: true,
            ..Settings::default()
        },
    }
}

/// The checker's verdict as text: "feasible", the violated families with
/// their largest violation, or the checker's error.
pub fn verdict_text(report: &Result<CheckReport, CheckError>) -> String {
    match report {
        Ok(r) if r.feasible() => "feasible".into(),
        Ok(r) => r
            .violated()
            .map(|(name, f)| format!("{name} {:.2e}", f.max_violation()))
            .collect::<Vec<_>>()
            .join(", "),
        Err(e) => format!("checker error: {e}"),
    }
}

/// `Q` from the environment variable `var` (waypoints per segment), `None`
/// when it is unset; exits with status 2 and a message naming the variable
/// when it is not a valid `Q`.
pub fn waypoints_from_env(var: &str) -> Option<usize> {
    let v = std::env::var(var).ok()?;
    match v.parse().map(check_waypoints_per_segment) {
        Ok(Ok(q)) => Some(q),
        Ok(Err(e)) => fail(&format!("{var}={v:?}: {e}")),
        Err(_) => fail(&format!("{var}={v:?}: expected waypoints per segment")),
    }
}

/// A count of at least 1 from the environment variable `var`, `default`
/// when it is unset; exits with status 2 when it is not such a count.
pub fn count_from_env(var: &str, default: usize) -> usize {
    match std::env::var(var) {
        Err(_) => default,
        Ok(v) => match v.parse() {
            Ok(n) if n >= 1 => n,
            _ => fail(&format!("{var}={v:?}: expected a count of at least 1")),
        },
    }
}

/// Prints `message` and exits with status 2 (bad input from the environment
/// or the command line).
pub fn fail(message: &str) -> ! {
    eprintln!("{message}");
    std::process::exit(2);
}
