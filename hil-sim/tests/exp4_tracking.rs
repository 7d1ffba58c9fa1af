//! Exp IV of problem.md: the SQP's Exp I plan (made with the pump-flow
//! constraint on, smooth mode: the mode the machine executes), streamed at
//! 100 Hz over the in-process bus in lock-step, is tracked by the hydraulic
//! plant. Constraint 12's evidence streams the SQP's Exp II plan made with
//! the pump constraint off.

mod common;

use common::*;
use hil_sim::tracking::{track, TrackingReport, TrackingSpec};
use planner_core::params::NJ;
use planner_core::trajectory::InterpolationMode;

/// The scenario the plans are made for (flat ground, soft soil).
const SCENARIO: &str = "exp1_constraint_satisfaction";

/// The SQP's plan for `scenario` in smooth mode from the scenario's initial
/// trajectory: (keypoints, intervals, mode).
fn sqp_plan(scenario: &str, pump_flow: bool) -> (Vec<[f64; NJ]>, Vec<f64>, InterpolationMode) {
    let f = excavator_tests::plan::Fixture::new(scenario);
    let p = f.plan(InterpolationMode::Smooth, pump_flow);
    assert!(
        p.report.feasible(),
        "{scenario}: the plan passes the checker"
    );
    (
        p.outcome.keypoints.to_vec(),
        p.outcome.intervals.to_vec(),
        InterpolationMode::Smooth,
    )
}

/// The plan under test: Exp I, pump-flow constraint on.
fn planned_plan() -> (Vec<[f64; NJ]>, Vec<f64>, InterpolationMode) {
    sqp_plan(SCENARIO, true)
}

/// Streams `keypoints + intervals + mode` to a plant digging `plant_soil`,
/// with the planner's torques computed for `planner_soil`.
fn run(
    keypoints: &[[f64; NJ]],
    intervals: &[f64],
    mode: InterpolationMode,
    plant_soil: &str,
    planner_soil: &str,
) -> TrackingReport {
    let cfg = config();
    let sc = scenario(&cfg, SCENARIO);
    track(&TrackingSpec {
        machine: &cfg.machine,
        plant_soil: cfg.soils[plant_soil],
        planner_soil: cfg.soils[planner_soil],
        terrain: &sc.params.terrain,
        keypoints,
        intervals,
        mode,
        settle: 1.0,
    })
    .expect("tracking runs")
}

fn print(label: &str, r: &TrackingReport) {
    println!(
        "{label}: T = {:.1} s, tip RMS {:.1} mm, tip max {:.1} mm, torque NRMS (swing, boom, stick, bucket) \
         [{:.3}, {:.3}, {:.3}, {:.3}], torque RMS [{:.0}, {:.0}, {:.0}, {:.0}] N m, \
         max |tau|/tau_max [{:.2}, {:.2}, {:.2}, {:.2}], arrival lag {:?} s, relief steps {} ({:.2e} m^3), \
         max pressure {:.1} bar, pump at limit {:.1} % of the time, volume dug {:.3} m^3, clamped setpoints {}",
        r.duration,
        r.tip_rms * 1e3,
        r.tip_max * 1e3,
        r.torque_nrms[0], r.torque_nrms[1], r.torque_nrms[2], r.torque_nrms[3],
        r.torque_rms[0], r.torque_rms[1], r.torque_rms[2], r.torque_rms[3],
        r.torque_ratio_max[0], r.torque_ratio_max[1], r.torque_ratio_max[2], r.torque_ratio_max[3],
        r.arrival_lag,
        r.relief_steps,
        r.relief_volume,
        r.max_pressure / 1e5,
        r.pump_limited_fraction * 100.0,
        r.volume_dug,
        r.clamped_setpoints,
    );
}

fn svg_path(name: &str) -> std::path::PathBuf {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/hil-sim");
    std::fs::create_dir_all(&dir).expect("target/hil-sim");
    dir.join(name)
}

/// Exp IV with the SQP's Exp I plan, soft soil in plant and planner. Bound: 5 cm tip RMS, a tenth of the bucket's 0.5 m
/// cutting-edge-to-heel scale and the order of the terrain model's own
/// resolution; the figure is reported.
#[test]
fn exp4_planned_plan_is_tracked() {
    let (kp, iv, mode) = planned_plan();
    let r = run(&kp, &iv, mode, "soft", "soft");
    print("exp4 soft/soft", &r);
    let path = svg_path("exp4_fig7.svg");
    hil_sim::plot::fig7(
        &r,
        &path,
        "Exp IV: planned vs simulated (SQP Exp I plan, pump constraint on, soft soil)",
    )
    .expect("svg");
    println!("figure: {}", path.display());
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("polyline"),
        "figure has curves"
    );
    assert!(r.tip_rms <= 0.05, "tip RMS {} m", r.tip_rms);
    for j in 1..NJ {
        assert!(
            r.torque_nrms[j] < 0.5,
            "joint {j} torque NRMS {}",
            r.torque_nrms[j]
        );
        assert!(
            r.torque_ratio_max[j] <= 1.0,
            "joint {j} above its torque limit"
        );
    }
    assert!(r.max_pressure <= 3.43e7);
    assert!(
        (0.5..=1.3).contains(&r.volume_dug),
        "volume dug {}",
        r.volume_dug
    );
    assert_eq!(r.clamped_setpoints, 0);
}

/// Hard soil in the plant, soft in the planner: tracking degrades, stays safe.
#[test]
fn exp4_hard_plant_soft_planner_degrades_but_stays_safe() {
    let (kp, iv, mode) = planned_plan();
    let soft = run(&kp, &iv, mode, "soft", "soft");
    let r = run(&kp, &iv, mode, "hard", "soft");
    print("exp4 hard plant / soft planner", &r);
    hil_sim::plot::fig7(
        &r,
        &svg_path("exp4_fig7_hard_plant.svg"),
        "Exp IV: hard soil in the plant, soft in the planner",
    )
    .expect("svg");
    println!(
        "relief opened: {}",
        if r.relief_steps > 0 { "yes" } else { "no" }
    );
    assert!(r.tip_rms <= 0.15, "tip RMS {} m", r.tip_rms);
    let worse = (1..NJ)
        .filter(|&j| r.torque_nrms[j] > soft.torque_nrms[j])
        .count();
    assert!(
        worse >= 2,
        "the torque mismatch grows with the unplanned hard soil"
    );
    for j in 0..NJ {
        assert!(
            r.torque_ratio_max[j] <= 1.0,
            "joint {j} above its torque limit: {}",
            r.torque_ratio_max[j]
        );
    }
    assert!(r.max_pressure <= 3.43e7);
}

/// Constraint 12 evidence: the same keypoints in 0.5 s intervals ask for
/// more oil than the pump has; the plant falls behind.
#[test]
fn exp4_pump_violating_plan_lags() {
    let (kp, _, mode) = planned_plan();
    let iv = vec![0.5; kp.len() - 1];
    let slow = run(&kp, &vec![1.0; kp.len() - 1], mode, "soft", "soft");
    let r = run(&kp, &iv, mode, "soft", "soft");
    print("exp4 0.5 s intervals (pump-violating)", &r);
    hil_sim::plot::fig7(
        &r,
        &svg_path("exp4_fig7_pump_violating.svg"),
        "Constraint 12: 0.5 s intervals, pump-limited plant",
    )
    .expect("svg");
    assert!(
        r.pump_limited_fraction > 2.0 * slow.pump_limited_fraction,
        "pump saturates far more often"
    );
    assert!(
        r.tip_rms > 2.0 * slow.tip_rms,
        "tracking much worse: {} vs {}",
        r.tip_rms,
        slow.tip_rms
    );
    assert!(r.max_pressure <= 3.43e7);
}

/// Constraint 12 with the planner itself: the SQP's variable-time plan made
/// with the pump constraint off asks for more oil than the pump delivers;
/// the plan made with it on is tracked.
#[test]
fn exp4_plan_without_the_pump_constraint_lags() {
    let (k_on, t_on, mode) = sqp_plan("exp2_variable_time", true);
    let (k_off, t_off, _) = sqp_plan("exp2_variable_time", false);
    let on = run(&k_on, &t_on, mode, "soft", "soft");
    let off = run(&k_off, &t_off, mode, "soft", "soft");
    print("exp4 Exp II plan, pump constraint on", &on);
    print("exp4 Exp II plan, pump constraint off", &off);
    hil_sim::plot::fig7(
        &off,
        &svg_path("exp4_fig7_pump_off_plan.svg"),
        "Constraint 12: SQP plan made without the pump limit",
    )
    .expect("svg");
    assert!(
        off.pump_limited_fraction > on.pump_limited_fraction,
        "the pump saturates more: {} vs {}",
        off.pump_limited_fraction,
        on.pump_limited_fraction
    );
    assert!(
        off.tip_rms > on.tip_rms,
        "tracking worse without the constraint: {} vs {}",
        off.tip_rms,
        on.tip_rms
    );
    assert!(
        on.tip_rms <= 0.05,
        "pump-feasible plan tracked: {}",
        on.tip_rms
    );
}
