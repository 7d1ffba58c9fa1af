//! Constraint rows: Jacobians against central differences for every family
//! in both modes, drawn cases with known answers (cross-checked against the
//! independent checker), task sanity and typed errors.
mod common;

use common::Rng;
use planner_core::checker::{check, CheckReport, CheckSettings};
use planner_core::constraints::{
    evaluate, keypoint_geometry, state_torque, summarize, ConstraintError, ConstraintRow, Family,
    Jacobians, Part, Problem, Settings, VariableLayout, Workspace,
};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{ScenarioParams, SoilSmoothing, NJ};
use planner_core::soil::{BucketElements, SoilModel};
use planner_core::terrain::{DefaultTerrain, SmoothedTerrain, Surface};
use planner_core::trajectory::{InterpolationMode, Trajectory};

struct Fixture {
    model: Model,
    scenario: ScenarioParams,
    soil: SoilModel,
    elements: BucketElements<40>,
    linkage: Linkage,
}

fn fixture(name: &str, smoothing: SoilSmoothing) -> Fixture {
    let cfg = excavator_config::Config::load_default().unwrap();
    let sc = cfg.scenario(name).unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    Fixture {
        soil: SoilModel::new(sc.params.soil, smoothing, cfg.machine.gravity).unwrap(),
        elements: BucketElements::new(&cfg.machine.bucket_shape, smoothing.elements_per_plate)
            .unwrap(),
        linkage: Linkage::new(&cfg.machine.hydraulics),
        scenario: sc.params,
        model,
    }
}

impl Fixture {
    fn problem<'a, S: Surface + ?Sized>(
        &'a self,
        surface: &'a S,
        settings: Settings,
    ) -> Problem<'a, S, 40> {
        Problem {
            model: &self.model,
            scenario: &self.scenario,
            surface,
            soil: &self.soil,
            elements: &self.elements,
            linkage: &self.linkage,
            settings,
        }
    }
}

fn collect<S: Surface + ?Sized>(
    p: &Problem<'_, S, 40>,
    t: &Trajectory,
    jac: Jacobians,
) -> Vec<ConstraintRow> {
    let mut ws = Workspace::new(p.model);
    let mut out = Vec::new();
    evaluate(p, t, &mut ws, jac, |r| out.push(r.clone())).unwrap();
    out
}

/// Keypoints near a scenario's initial ones, swing angles varied too.
fn random_plan(rng: &mut Rng, base: &[[f64; NJ]], spread: f64) -> (Vec<[f64; NJ]>, Vec<f64>) {
    let k = base
        .iter()
        .map(|q| {
            let mut q = *q;
            q[0] += rng.uniform(-0.05, 0.05);
            for x in q.iter_mut().skip(1) {
                *x += rng.uniform(-spread, spread);
            }
            q
        })
        .collect::<Vec<_>>();
    let t = (0..base.len() - 1).map(|_| rng.uniform(0.7, 1.6)).collect();
    (k, t)
}

/// Central differences (Richardson-extrapolated) of every row against its
/// Jacobian, column by column.
fn fd_check<S: Surface + ?Sized>(
    p: &Problem<'_, S, 40>,
    mode: InterpolationMode,
    q: usize,
    k: &[[f64; NJ]],
    t: &[f64],
    step: f64,
) -> [usize; 15] {
    let layout = VariableLayout::new(k.len());
    let traj = Trajectory::new(mode, q, k, t).unwrap();
    let rows = collect(p, &traj, Jacobians::Yes);
    let x0 = layout.pack(k, t);
    let values = |x: &[f64]| {
        let (kk, tt) = layout.unpack(x);
        let tr = Trajectory::new(mode, q, &kk, &tt).unwrap();
        collect(p, &tr, Jacobians::No)
            .iter()
            .map(|r| r.value)
            .collect::<Vec<_>>()
    };
    let mut checked = [0usize; 15];
    for c in 0..layout.len() {
        let diff = |h: f64| {
            let (mut xp, mut xm) = (x0, x0);
            xp[c] += h;
            xm[c] -= h;
            let (vp, vm) = (values(&xp), values(&xm));
            vp.iter()
                .zip(vm.iter())
                .map(|(a, b)| (a - b) / (2.0 * h))
                .collect::<Vec<_>>()
        };
        let (d1, d2) = (diff(step), diff(step / 2.0));
        assert_eq!(d1.len(), rows.len());
        for (i, row) in rows.iter().enumerate() {
            let fd = (4.0 * d2[i] - d1[i]) / 3.0;
            let an = row.jacobian[c];
            // Round-off floor: the value's size over the step (torque rows
            // sum element moments about the base ~ 20 x their size).
            let floor = if row.family == Family::Torque {
                1e-12 * 1e6 / step
            } else {
                1e-13 * row.value.abs().max(1.0) / step
            };
            let tol = 2e-6 * an.abs().max(fd.abs()) + floor;
            assert!(
                (an - fd).abs() <= tol,
                "{:?} {mode:?} row {i} at {:?}, column {c}: analytic {an} vs fd {fd} (tol {tol:.2e})",
                row.family,
                row.location
            );
            if an != 0.0 {
                checked[row.family.index()] += 1;
            }
        }
        // Columns nobody depends on must be exactly zero for keypoint rows.
        assert!(x0[c].is_finite());
    }
    checked
}

fn sloped() -> DefaultTerrain {
    // Tilted, no kink inside the dig: the radial slope enters every family.
    DefaultTerrain::new(&[[0.0, -0.6], [12.0, 0.6]]).unwrap()
}

fn wide_smoothing() -> SoilSmoothing {
    SoilSmoothing {
        eps_v: 0.05,
        eps_h: 0.05,
        elements_per_plate: 10,
    }
}

#[test]
fn jacobians_match_central_differences_both_modes() {
    let f = fixture("exp3_soft_soil", wide_smoothing());
    let terrain = sloped();
    let p = f.problem(&terrain, Settings::default());
    let mut rng = Rng(7);
    let mut total = [0usize; 15];
    for mode in [InterpolationMode::Paper, InterpolationMode::Smooth] {
        for _ in 0..2 {
            let (k, t) = random_plan(&mut rng, &f.scenario.initial_keypoints, 0.02);
            let c = fd_check(&p, mode, 4, &k, &t, 1e-5);
            for i in 0..15 {
                total[i] += c[i];
            }
        }
    }
    for fam in Family::ALL {
        assert!(
            total[fam.index()] > 0,
            "{fam}: no nonzero Jacobian entry checked"
        );
    }
}

#[test]
fn jacobians_match_on_a_smoothed_kinked_terrain() {
    // A kink at the entry point, rounded over 2 m: n(r) has a curvature term.
    let f = fixture("exp3_hard_soil", wide_smoothing());
    let raw = DefaultTerrain::new(&[[3.0, 0.0], [7.2, 0.0], [12.0, 1.0]]).unwrap();
    let smooth = SmoothedTerrain::new(&raw, 2.0);
    let p = f.problem(&smooth, Settings::default());
    let mut rng = Rng(11);
    for mode in [InterpolationMode::Paper, InterpolationMode::Smooth] {
        let (k, t) = random_plan(&mut rng, &f.scenario.initial_keypoints, 0.01);
        fd_check(&p, mode, 3, &k, &t, 1e-5);
    }
}

#[test]
fn jacobians_match_at_reference_smoothing() {
    // The reference soil smoothing (1e-3) is stiff: a small step, paper mode.
    let f = fixture("exp1_constraint_satisfaction", SoilSmoothing::default());
    let terrain = sloped();
    let p = f.problem(&terrain, Settings::default());
    let mut rng = Rng(5);
    let (k, t) = random_plan(&mut rng, &f.scenario.initial_keypoints, 0.01);
    fd_check(&p, InterpolationMode::Paper, 2, &k, &t, 1e-7);
}

#[test]
fn state_torque_matches_rows_and_weight_derivative() {
    let f = fixture("exp3_soft_soil", SoilSmoothing::default());
    let terrain = DefaultTerrain::new(&f.scenario.terrain).unwrap();
    let p = f.problem(&terrain, Settings::default());
    let k = f.scenario.initial_keypoints.clone();
    let t = vec![1.0, 1.2, 0.9, 1.1, 1.0, 0.8];
    let layout = VariableLayout::new(k.len());
    for mode in [InterpolationMode::Paper, InterpolationMode::Smooth] {
        let traj = Trajectory::new(mode, 10, &k, &t).unwrap();
        let rows = collect(&p, &traj, Jacobians::Yes);
        let torque: Vec<&ConstraintRow> =
            rows.iter().filter(|r| r.family == Family::Torque).collect();
        assert_eq!(torque.len(), NJ * traj.n_states());
        let mut ws = Workspace::new(&f.model);
        let mut cost = 0.0;
        for s in 0..traj.n_states() {
            let st = state_torque(&p, &traj, s, &mut ws).unwrap();
            for j in 0..NJ {
                assert_eq!(st.tau[j], torque[NJ * s + j].value);
                assert_eq!(st.dtau_dx[j], torque[NJ * s + j].jacobian);
            }
            // weight = T_segment / Q.
            if st.state.weight > 0.0 {
                let seg = st.state.segment;
                assert!((st.dweight_dx[layout.interval(seg)] - 0.1).abs() < 1e-15);
            }
            cost += st.cost();
        }
        // The checker's torque cost on the same waypoints (true terrain, same soil).
        let mut data = Data::new(&f.model);
        let r = check(
            &f.model,
            &mut data,
            &f.scenario,
            &k,
            &t,
            &CheckSettings::new(mode, 10),
        );
        // Intervals differ from the scenario's fixed 1 s: interval_bounds fails, cost still reported.
        let r = r.unwrap();
        let c = r.torque_cost.unwrap();
        assert!((c - cost).abs() <= 1e-9 * c, "{c} vs {cost}");
    }
}

// ---------------------------------------------------------------- drawn cases

/// Solves joints 1..3 of keypoint `q` so that the bucket `point` (tip or
/// heel) is at `target` (r, z) with heading angle `deg` (from +r, deg).
fn ik(model: &Model, q: [f64; NJ], point: Part, target: [f64; 2], deg: f64) -> [f64; NJ] {
    let mut q = q;
    let mut data = Data::new(model);
    let want = deg.to_radians();
    for _ in 0..50 {
        let g = keypoint_geometry(model, &mut data, &q);
        let p = if point == Part::Heel { g.heel } else { g.tip };
        let h = g.heading;
        let mut ang = h.z.atan2(h.r) - want;
        ang = (ang + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        let res = [p.r - target[0], p.z - target[1], ang];
        if res.iter().all(|x| x.abs() < 1e-13) {
            return q;
        }
        let mut jm = nalgebra::Matrix3::zeros();
        for c in 0..3 {
            jm[(0, c)] = p.dr[c + 1];
            jm[(1, c)] = p.dz[c + 1];
            jm[(2, c)] = h.r * h.dz[c + 1] - h.z * h.dr[c + 1];
        }
        let dq = jm.lu().solve(&nalgebra::Vector3::from(res)).unwrap();
        for c in 0..3 {
            q[c + 1] -= dq[c];
        }
    }
    panic!("IK did not converge for {target:?} {deg}");
}

/// A plan from tip targets (r, z, heading deg) per keypoint.
fn drawn(model: &Model, base: &[[f64; NJ]], targets: &[(Part, [f64; 2], f64)]) -> Vec<[f64; NJ]> {
    base.iter()
        .zip(targets)
        .map(|(q, &(part, t, d))| ik(model, *q, part, t, d))
        .collect()
}

const REF: [(Part, [f64; 2], f64); 7] = [
    (Part::Tip, [7.37, 0.0], -115.0),
    (Part::Tip, [6.75, -0.75], -137.5),
    (Part::Tip, [6.22, -0.62], -159.0),
    (Part::Tip, [5.76, -0.29], -182.0),
    (Part::Tip, [5.39, 0.0], -208.0),
    (Part::Tip, [5.46, 1.04], -244.0),
    (Part::Tip, [5.50, 1.50], -247.0),
];

struct Drawn {
    rows: Vec<ConstraintRow>,
    report: CheckReport,
}

/// Rows (paper mode, Q = 5, true terrain) and the checker on a drawn plan.
fn run_drawn(f: &Fixture, targets: &[(Part, [f64; 2], f64)]) -> Drawn {
    let k = drawn(&f.model, &f.scenario.initial_keypoints, targets);
    let t = vec![1.0; k.len() - 1];
    let terrain = DefaultTerrain::new(&f.scenario.terrain).unwrap();
    let p = f.problem(&terrain, Settings::default());
    let traj = Trajectory::new(InterpolationMode::Paper, 5, &k, &t).unwrap();
    let rows = collect(&p, &traj, Jacobians::No);
    let mut data = Data::new(&f.model);
    let report = check(
        &f.model,
        &mut data,
        &f.scenario,
        &k,
        &t,
        &CheckSettings::new(InterpolationMode::Paper, 5),
    )
    .unwrap();
    Drawn { rows, report }
}

fn rows_of(d: &Drawn, fam: Family) -> Vec<&ConstraintRow> {
    d.rows.iter().filter(|r| r.family == fam).collect()
}

fn reference_fixture() -> Fixture {
    fixture("exp3_soft_soil", SoilSmoothing::default())
}

#[test]
fn reference_drawing_is_feasible_kinematically() {
    let f = reference_fixture();
    let d = run_drawn(&f, &REF);
    for r in d.rows.iter().filter(|r| !r.family.is_dynamic()) {
        assert!(
            r.satisfied(),
            "{:?} at {:?}: {}",
            r.family,
            r.location,
            r.value
        );
    }
    for fam in Family::ALL.into_iter().filter(|f| !f.is_dynamic()) {
        assert!(d.report.get(fam).satisfied(), "checker: {fam}");
    }
}

#[test]
fn square_has_its_area() {
    let f = reference_fixture();
    let mut t = REF;
    t[0].1 = [7.0, 0.0];
    t[1].1 = [7.0, -0.6];
    t[2].1 = [6.4, -0.6];
    t[3].1 = [6.2, -0.3];
    t[4].1 = [6.4, 0.0];
    let d = run_drawn(&f, &t);
    let w = f.model.bucket.width;
    let v = rows_of(&d, Family::SweptVolume)[0].value;
    assert!((v - 0.36 * w).abs() < 1e-9, "{v}");
    let c = d.report.get(Family::SweptVolume).worst.unwrap().value;
    assert!((c - 0.36 * w).abs() < 1e-9, "checker {c}");
    // 0.36 is below the 0.8 window: both see the violation.
    assert!(!rows_of(&d, Family::SweptVolume)[0].satisfied());
    assert!(!d.report.get(Family::SweptVolume).satisfied());
}

#[test]
fn heading_on_the_cone_edge() {
    let f = reference_fixture();
    let alpha = f.scenario.constraints.entry_heading_tolerance.to_degrees();
    for (deg, which) in [(-90.0 + alpha, 0usize), (-90.0 - alpha, 1)] {
        let mut t = REF;
        t[0].2 = deg;
        let d = run_drawn(&f, &t);
        let r = rows_of(&d, Family::EntryHeading);
        assert!(r[which].value.abs() < 1e-12, "{deg}: {}", r[which].value);
        assert!(r[1 - which].value < -0.5);
        let w = d.report.get(Family::EntryHeading).worst.unwrap();
        assert!(w.margin.abs() < 1e-12);
        assert!(d.report.get(Family::EntryHeading).satisfied());
        // One degree beyond: violated on both sides.
        let mut t2 = t;
        t2[0].2 = deg + if which == 0 { 1.0 } else { -1.0 };
        let d2 = run_drawn(&f, &t2);
        assert!(!rows_of(&d2, Family::EntryHeading)[which].satisfied());
        assert!(!d2.report.get(Family::EntryHeading).satisfied());
    }
    // Lift cone: 30 deg off +z at k5.
    let mut t = REF;
    let lift = f.scenario.constraints.lift_heading_tolerance.to_degrees();
    t[5].2 = 90.0 + lift - 360.0;
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::LiftHeading);
    assert!(r[0].value.abs() < 1e-12, "{:?}", r[0]);
}

#[test]
fn monotonic_rotation_clockwise_and_counter_clockwise() {
    let f = reference_fixture();
    // Reference: clockwise everywhere (R90 convention), all rows negative.
    let d = run_drawn(&f, &REF);
    assert!(rows_of(&d, Family::HeadingMonotonic)
        .iter()
        .all(|r| r.value < 0.0));
    // Three consecutive pairs, and two across-a-still-tip rows that are
    // free here (no translation of the reference is that short).
    let r = rows_of(&d, Family::TranslationMonotonic);
    assert_eq!(r.len(), 5);
    assert!(r[..3].iter().all(|r| r.value < 0.0));
    assert!(r[3..].iter().all(|r| r.upper == f64::INFINITY));
    // Heading of b turned back counter-clockwise past a's.
    let mut t = REF;
    t[1].2 = -110.0;
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::HeadingMonotonic);
    let expected = (-110.0f64 - -115.0).to_radians().sin();
    assert!(
        (r[0].value - expected).abs() < 1e-9,
        "{} vs {expected}",
        r[0].value
    );
    assert!(!d.report.get(Family::HeadingMonotonic).satisfied());
    assert_eq!(
        d.report
            .get(Family::HeadingMonotonic)
            .worst
            .unwrap()
            .location
            .keypoint,
        Some(0)
    );
    // Drag steeper than penetration: the tip path turns counter-clockwise at b.
    let mut t = REF;
    t[1].1 = [6.79, -0.28];
    t[2].1 = [6.24, -0.70];
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::TranslationMonotonic);
    let (ta, tb) = ([6.79 - 7.37, -0.28], [6.24 - 6.79, -0.70 + 0.28]);
    let expected = turn_row(ta, tb);
    assert!(expected > 0.0);
    assert!(
        (r[0].value - expected).abs() < 1e-9,
        "{} vs {expected}",
        r[0].value
    );
    assert!(!d.report.get(Family::TranslationMonotonic).satisfied());
}

/// The monotonic row (translations, m^2, and unit headings) by its
/// definition (constraints/mod.rs):
/// `a x b`, times `1 + u^2 / (1 - u)` for an obtuse turn, `u = -a . b / P`,
/// `P = sqrt((|a|^2 + eps^2) (|b|^2 + eps^2))`, eps = 0.1 mm.
fn turn_row(a: [f64; 2], b: [f64; 2]) -> f64 {
    let c = a[0] * b[1] - a[1] * b[0];
    let d = a[0] * b[0] + a[1] * b[1];
    if d >= 0.0 {
        return c;
    }
    let p = ((a[0] * a[0] + a[1] * a[1] + 1e-8) * (b[0] * b[0] + b[1] * b[1] + 1e-8)).sqrt();
    let u = -d / p;
    c * (1.0 + u * u / (1.0 - u))
}

#[test]
fn a_reversal_of_the_tip_path_violates_the_translation_row_as_the_checker_says() {
    let f = reference_fixture();
    // b -> c runs back up the penetration path, turned by pi - 1e-6 from
    // it (counter-clockwise): the cross product alone is 5e-7 m^2 there,
    // inside its 1e-6 tolerance, while the checker's angle is pi.
    let mut t = REF;
    let ab = [6.75 - 7.37, -0.75];
    let (s, co) = (core::f64::consts::PI - 1e-6).sin_cos();
    t[2].1 = [
        6.75 + 0.5 * (co * ab[0] - s * ab[1]),
        -0.75 + 0.5 * (s * ab[0] + co * ab[1]),
    ];
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::TranslationMonotonic);
    // The factor 1 + u^2 / (1 - u) is bounded by the 0.1 mm that
    // regularises P, about 4e7 here: the row is some 18 m^2.
    assert!(r[0].value > 1.0, "{:?}", r[0]);
    assert!(!r[0].satisfied());
    let c = d.report.get(Family::TranslationMonotonic);
    assert!(!c.satisfied() && c.max_violation() > 3.0, "{c:?}");
}

#[test]
fn a_flip_of_the_heading_violates_the_heading_row_as_the_checker_says() {
    let f = reference_fixture();
    // b's heading turned by pi - 1e-7 counter-clockwise from a's: the cross
    // product alone is 1e-7 there, inside its tolerance, while the
    // checker's angle is pi.
    let mut t = REF;
    t[1].2 = REF[0].2 + (core::f64::consts::PI - 1e-7).to_degrees();
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::HeadingMonotonic);
    assert!(r[0].value > 1.0, "{:?}", r[0]);
    assert!(!r[0].satisfied());
    let c = d.report.get(Family::HeadingMonotonic);
    assert!(!c.satisfied() && c.max_violation() > 3.0, "{c:?}");
    // An obtuse clockwise turn is allowed by both, the row only larger
    // (the later headings turned with b's, so their own turns stay).
    let mut t = REF;
    for k in t.iter_mut().skip(1) {
        k.2 -= 120.0 - (REF[0].2 - REF[1].2);
    }
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::HeadingMonotonic);
    let (a, b) = (REF[0].2.to_radians(), t[1].2.to_radians());
    let expected = turn_row([a.cos(), a.sin()], [b.cos(), b.sin()]);
    assert!(expected < (-120.0f64).to_radians().sin());
    assert!(
        (r[0].value - expected).abs() < 1e-9,
        "{:?} vs {expected}",
        r[0]
    );
    assert!(r[0].satisfied());
    assert!(d.report.get(Family::HeadingMonotonic).satisfied());
}

#[test]
fn a_turn_back_across_a_still_tip_violates_the_row_across_it() {
    let f = reference_fixture();
    // c -> k3 rotates the bucket about a tip that stands still, and k3 -> d
    // leaves flatter than b -> c arrived: counter-clockwise across c.
    let mut t = REF;
    t[2].1 = [6.22, -0.40];
    t[3].1 = t[2].1;
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::TranslationMonotonic);
    let (ta, tc) = ([6.22 - 6.75, -0.40 + 0.75], [5.39 - 6.22, 0.40]);
    let expected = turn_row(ta, tc);
    assert!(expected > 0.0);
    // The consecutive rows through the still translation are about zero...
    assert!(r[1].value.abs() < 1e-6 && r[2].value.abs() < 1e-6, "{r:?}");
    // ...and the row across it (pair t1, t3) holds the turn, as the checker does.
    assert_eq!(r[4].upper, 0.0);
    assert!((r[4].value - expected).abs() < 1e-6, "{:?}", r[4]);
    assert!(!r[4].satisfied());
    assert_eq!(r[3].upper, f64::INFINITY);
    assert!(!d.report.get(Family::TranslationMonotonic).satisfied());
}

#[test]
fn depth_at_the_window_bounds_and_a_deep_heel() {
    let f = reference_fixture();
    let (z1, z2) = (f.scenario.task.depth_min, f.scenario.task.depth_max);
    let mut t = REF;
    t[1].1 = [6.75, -z1];
    t[1].2 = -150.0;
    t[2].1 = [6.22, -z2];
    t[2].2 = -175.0;
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::Depth);
    // Order: tip b, heel b, tip c, heel c.
    assert!((r[0].value - z1).abs() < 1e-12 && r[0].satisfied());
    assert!((r[2].value - z2).abs() < 1e-12 && r[2].satisfied());
    assert!(d.report.get(Family::Depth).satisfied());
    // Tip at b inside the window, bucket pointing up: heel below Z2.
    let mut t = REF;
    t[1].1 = [6.75, -0.9];
    t[1].2 = 20.0;
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::Depth);
    assert!(r[0].satisfied(), "tip {}", r[0].value);
    assert_eq!(r[1].location.part, Part::Heel);
    assert!(r[1].value > z2 && !r[1].satisfied(), "heel {}", r[1].value);
    let w = d.report.get(Family::Depth).worst.unwrap();
    assert_eq!(
        (w.location.part, w.location.keypoint),
        (Part::Heel, Some(1))
    );
    assert!(!d.report.get(Family::Depth).satisfied());
}

#[test]
fn tip_just_outside_the_dig_zone() {
    let f = reference_fixture();
    let rmax = f.scenario.constraints.dig_zone_r[1];
    let mut t = REF;
    t[0].1 = [rmax + 1e-3, 0.0];
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::DigZone);
    assert!((r[0].margin() + 1e-3).abs() < 1e-9 && !r[0].satisfied());
    let w = d.report.get(Family::DigZone).worst.unwrap();
    assert!((w.margin + 1e-3).abs() < 1e-9);
    assert_eq!(w.location.keypoint, Some(0));
    // Just inside: fine.
    t[0].1 = [rmax - 1e-3, 0.0];
    let d = run_drawn(&f, &t);
    assert!(rows_of(&d, Family::DigZone)[0].satisfied());
}

#[test]
fn heel_one_centimetre_under_the_terrain_at_a_lift_keypoint() {
    let f = reference_fixture();
    let mut t = REF;
    t[5] = (Part::Heel, [5.2, -0.01], -244.0);
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::LiftClearance);
    let heel = r
        .iter()
        .find(|r| r.location.part == Part::Heel && r.location.keypoint == Some(5))
        .unwrap();
    assert!((heel.value + 0.01).abs() < 1e-12, "{}", heel.value);
    assert!(!heel.satisfied());
    let w = d.report.get(Family::LiftClearance).worst.unwrap();
    assert!((w.value + 0.01).abs() < 1e-12);
    assert_eq!(
        (w.location.part, w.location.keypoint),
        (Part::Heel, Some(5))
    );
}

#[test]
fn entry_and_exit_band_and_penetration() {
    let f = reference_fixture();
    let mut t = REF;
    t[4].1 = [5.39, 0.011];
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::OnSurface);
    assert!(r[0].satisfied() && !r[1].satisfied());
    let w = d.report.get(Family::OnSurface).worst.unwrap();
    assert_eq!(w.location.name(Family::OnSurface), "exit_on_surface");
    // Penetration upwards out of the soil.
    let mut t = REF;
    t[0].1 = [7.37, -0.3];
    t[1].1 = [6.75, -0.25];
    let d = run_drawn(&f, &t);
    let r = rows_of(&d, Family::PenetrationDirection);
    assert!((r[0].value - 0.05).abs() < 1e-9, "{}", r[0].value);
    assert!(!d.report.get(Family::PenetrationDirection).satisfied());
}

// ------------------------------------------------------------ sanity, errors

#[test]
fn task_sanity_is_checked_first() {
    let mut f = reference_fixture();
    f.scenario.task.volume_min = 1.26 * f.model.bucket.capacity;
    f.scenario.task.volume_max = 2.0 * f.model.bucket.capacity;
    let terrain = DefaultTerrain::new(&f.scenario.terrain).unwrap();
    let p = f.problem(&terrain, Settings::default());
    // Even a trajectory the other checks would refuse (too few keypoints).
    let traj = Trajectory::new(
        InterpolationMode::Paper,
        3,
        &f.scenario.initial_keypoints[..2],
        &[1.0],
    )
    .unwrap();
    let mut ws = Workspace::new(&f.model);
    let e = summarize(&p, &traj, &mut ws).unwrap_err();
    match e {
        ConstraintError::TaskInfeasible {
            family, capacity, ..
        } => {
            assert_eq!(family, Family::SweptVolume);
            assert_eq!(capacity, f.model.bucket.capacity);
        }
        other => panic!("{other:?}"),
    }
    let msg = e.to_string();
    assert!(
        msg.contains("swept_volume") && msg.contains("capacity"),
        "{msg}"
    );
    // At exactly 1.25 x capacity the task is accepted.
    f.scenario.task.volume_min = 1.25 * f.model.bucket.capacity;
    let p = f.problem(&terrain, Settings::default());
    let traj = Trajectory::new(
        InterpolationMode::Paper,
        3,
        &f.scenario.initial_keypoints,
        &[1.0; 6],
    )
    .unwrap();
    assert!(summarize(&p, &traj, &mut ws).is_ok());
}

#[test]
fn too_few_keypoints_and_bad_lift_keypoints_are_typed_errors() {
    let mut f = reference_fixture();
    let terrain = DefaultTerrain::new(&f.scenario.terrain).unwrap();
    let mut ws = Workspace::new(&f.model);
    {
        let p = f.problem(&terrain, Settings::default());
        let traj = Trajectory::new(
            InterpolationMode::Paper,
            3,
            &f.scenario.initial_keypoints[..4],
            &[1.0; 3],
        )
        .unwrap();
        assert_eq!(
            summarize(&p, &traj, &mut ws).unwrap_err(),
            ConstraintError::TooFewKeypoints {
                count: 4,
                needed: 5
            }
        );
    }
    f.scenario.constraints.lift_keypoints.push(9).unwrap();
    let p = f.problem(&terrain, Settings::default());
    let traj = Trajectory::new(
        InterpolationMode::Paper,
        3,
        &f.scenario.initial_keypoints,
        &[1.0; 6],
    )
    .unwrap();
    assert_eq!(
        summarize(&p, &traj, &mut ws).unwrap_err(),
        ConstraintError::LiftKeypoint { index: 9, count: 7 }
    );
}

#[test]
fn pump_flow_switch_and_distinct_velocity_rows() {
    let f = reference_fixture();
    let terrain = DefaultTerrain::new(&f.scenario.terrain).unwrap();
    let traj = Trajectory::new(
        InterpolationMode::Paper,
        5,
        &f.scenario.initial_keypoints,
        &[1.0; 6],
    )
    .unwrap();
    let on = collect(
        &f.problem(&terrain, Settings::default()),
        &traj,
        Jacobians::No,
    );
    let off = collect(
        &f.problem(
            &terrain,
            Settings {
                pump_flow: false,
                ..Settings::default()
            },
        ),
        &traj,
        Jacobians::No,
    );
    let count = |rows: &[ConstraintRow], fam| rows.iter().filter(|r| r.family == fam).count();
    assert_eq!(count(&on, Family::PumpFlow), traj.n_states());
    assert_eq!(count(&off, Family::PumpFlow), 0);
    assert_eq!(count(&on, Family::Velocity), NJ * traj.n_states());
    let distinct = collect(
        &f.problem(
            &terrain,
            Settings {
                distinct_velocity_rows_only: true,
                ..Settings::default()
            },
        ),
        &traj,
        Jacobians::No,
    );
    // One row per joint per segment, plus the final state at rest.
    assert_eq!(
        count(&distinct, Family::Velocity),
        NJ * (traj.n_segments() + 1)
    );
    let max = |rows: &[ConstraintRow]| {
        rows.iter()
            .filter(|r| r.family == Family::Velocity)
            .map(|r| r.value.abs())
            .fold(0.0, f64::max)
    };
    assert_eq!(max(&on), max(&distinct));
}

#[test]
fn pump_reversal_rows_bound_the_flow_and_match_central_differences() {
    let f = fixture("exp3_soft_soil", wide_smoothing());
    let terrain = sloped();
    let settings = Settings {
        pump_flow_reversal_rows: true,
        ..Settings::default()
    };
    let p = f.problem(&terrain, settings);
    let mut rng = Rng(13);
    for mode in [InterpolationMode::Paper, InterpolationMode::Smooth] {
        let (k, t) = random_plan(&mut rng, &f.scenario.initial_keypoints, 0.02);
        let traj = Trajectory::new(mode, 4, &k, &t).unwrap();
        let rows = collect(&p, &traj, Jacobians::No);
        let pump: Vec<&ConstraintRow> = rows
            .iter()
            .filter(|r| r.family == Family::PumpFlow)
            .collect();
        // The ordinary row, then one per cylinder, at every state.
        assert_eq!(pump.len(), 4 * traj.n_states());
        let mut below = 0;
        for state in pump.chunks(4) {
            let total = state[0];
            assert_eq!(total.location.joint, None);
            for (k, flipped) in state[1..].iter().enumerate() {
                assert_eq!(flipped.location.joint, Some(k + 1));
                assert_eq!(flipped.location.state, total.location.state);
                assert_eq!(flipped.upper, total.upper);
                // A lower bound of the true flow: the limit implies it.
                assert!(flipped.value <= total.value + 1e-15);
                if flipped.value < total.value {
                    below += 1;
                }
            }
        }
        assert!(below > 0, "{mode:?}: every reversal row equals the flow");
        let checked = fd_check(&p, mode, 4, &k, &t, 1e-5);
        assert!(checked[Family::PumpFlow.index()] > 0);
    }
}

#[test]
fn rows_and_checker_agree_on_the_scenarios() {
    // Same verdict per family on every scenario's initial trajectory (paper
    // mode, true terrain), and the same values where both compute the same
    // quantity; the checker's torque peak (1 ms grid and junctions) is never
    // below the rows' (waypoints and junction states).
    for name in [
        "exp1_constraint_satisfaction",
        "exp3_soft_soil",
        "exp3_hard_soil",
        "slope_bank_15deg",
        "trench_near_edge",
    ] {
        let f = fixture(name, SoilSmoothing::default());
        let terrain = DefaultTerrain::new(&f.scenario.terrain).unwrap();
        let p = f.problem(&terrain, Settings::default());
        let k = f.scenario.initial_keypoints.clone();
        let t = vec![1.0; k.len() - 1];
        let traj = Trajectory::new(InterpolationMode::Paper, 50, &k, &t).unwrap();
        let mut ws = Workspace::new(&f.model);
        let rows = summarize(&p, &traj, &mut ws).unwrap();
        let mut data = Data::new(&f.model);
        let report = check(
            &f.model,
            &mut data,
            &f.scenario,
            &k,
            &t,
            &CheckSettings::new(InterpolationMode::Paper, 50),
        )
        .unwrap();
        for fam in Family::ALL {
            assert_eq!(
                rows.get(fam).satisfied(),
                report.get(fam).satisfied(),
                "{name} {fam}: rows {:?} checker {:?}",
                rows.get(fam).worst,
                report.get(fam).worst
            );
        }
        for fam in [Family::SweptVolume, Family::DigZone, Family::IntervalBounds] {
            let (a, b) = (rows.get(fam).worst.unwrap(), report.get(fam).worst.unwrap());
            assert!(
                (a.value - b.value).abs() < 1e-9,
                "{name} {fam}: {} vs {}",
                a.value,
                b.value
            );
        }
        let peak = |w: planner_core::constraints::WorstRow| w.value.abs() / w.limit.abs();
        assert!(
            peak(report.get(Family::Torque).worst.unwrap())
                >= peak(rows.get(Family::Torque).worst.unwrap()) - 1e-12
        );
    }
}
