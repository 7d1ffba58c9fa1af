//! The initial trajectory: planar IK, the reachability map and the search.
mod common;

use std::sync::OnceLock;

use planner_core::checker::{check, CheckError, CheckReport, CheckSettings};
use planner_core::constraints::{Family, Problem, Settings};
use planner_core::init::{
    planar_ik, search, DefaultReachabilityMap, IkError, InitError, InitSettings, InitialTrajectory,
    PlanarArm,
};
use planner_core::kinematics::{forward_kinematics, heading, plane_coordinates, tip_position};
use planner_core::linkage::Linkage;
use planner_core::model::{Data, Model};
use planner_core::params::{ScenarioParams, SoilSmoothing};
use planner_core::soil::{bucket_soil, MAX_BUCKET_ELEMENTS};
use planner_core::sqp::{self, DefaultSqpWorkspace, NoClock, SqpSettings, SqpStatus};
use planner_core::terrain::DefaultTerrain;
use planner_core::trajectory::{waypoints_for_step, InterpolationMode};

const SCENARIOS: [&str; 6] = [
    "exp1_constraint_satisfaction",
    "exp2_variable_time",
    "exp3_soft_soil",
    "exp3_hard_soil",
    "slope_bank_15deg",
    "trench_near_edge",
];

fn model() -> &'static Model {
    static M: OnceLock<Model> = OnceLock::new();
    M.get_or_init(common::model)
}

fn map() -> &'static DefaultReachabilityMap {
    static M: OnceLock<Box<DefaultReachabilityMap>> = OnceLock::new();
    M.get_or_init(|| Box::new(DefaultReachabilityMap::build(model())))
}

fn scenario(name: &str) -> ScenarioParams {
    excavator_config::Config::load_default()
        .unwrap()
        .scenario(name)
        .unwrap()
        .params
}

/// Runs the search on `sc` with the true terrain as the surface.
fn run(sc: &ScenarioParams) -> Result<InitialTrajectory, InitError> {
    run_with(sc, &InitSettings::default())
}

fn run_with(sc: &ScenarioParams, settings: &InitSettings) -> Result<InitialTrajectory, InitError> {
    with_problem(sc, Settings::default(), |problem| {
        search(problem, map(), settings)
    })
}

/// Calls `f` with `sc`'s problem on its true terrain (a flat stand-in for
/// a terrain that does not build, so that the search reports it).
fn with_problem<R>(
    sc: &ScenarioParams,
    settings: Settings,
    f: impl FnOnce(&Problem<'_, DefaultTerrain, MAX_BUCKET_ELEMENTS>) -> R,
) -> R {
    let m = model();
    let (soil, elements) = match bucket_soil(&m.params, sc.soil, SoilSmoothing::default()) {
        Ok(x) => x,
        Err(_) => panic!("soil"),
    };
    let terrain = match DefaultTerrain::new(&sc.terrain) {
        Ok(t) => t,
        Err(_) => DefaultTerrain::new(&[[0.0, 0.0], [1.0, 0.0]]).unwrap(),
    };
    let linkage = Linkage::new(&m.params.hydraulics);
    f(&Problem {
        model: m,
        scenario: sc,
        surface: &terrain,
        soil: &soil,
        elements: &elements,
        linkage: &linkage,
        settings,
    })
}

fn checker(sc: &ScenarioParams, k: &[[f64; 4]], t: &[f64]) -> CheckReport {
    let q = waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap();
    let mut data = Data::new(model());
    let s = CheckSettings::new(InterpolationMode::Paper, q);
    check(model(), &mut data, sc, k, t, &s).unwrap()
}

fn print(name: &str, r: &CheckReport) {
    for f in r.families.iter() {
        if let Some(w) = f.worst {
            eprintln!(
                "{name} {:24} value={:12.6} limit={:12.6} margin={:12.6} ok={}",
                f.family.name(),
                w.value,
                w.limit,
                w.margin,
                f.satisfied()
            );
        }
    }
}

#[test]
fn scenarios_give_feasible_initial_trajectories() {
    for name in SCENARIOS {
        let sc = scenario(name);
        let t0 = std::time::Instant::now();
        let res = run(&sc);
        eprintln!("{name}: {:?} in {:?}", res.as_ref().err(), t0.elapsed());
        let init = res.unwrap();
        assert_eq!(init.keypoints.len(), 7);
        assert_eq!(init.intervals.len(), 6);
        assert!(init
            .intervals
            .iter()
            .all(|&t| t == sc.timing.initial_interval));
        let r = checker(&sc, &init.keypoints, &init.intervals);
        print(name, &r);
        let arm = PlanarArm::new(model());
        for k in init.keypoints.iter() {
            let p = arm.pose(k);
            eprintln!("  tip {:?} heading {:.1}", p.tip, p.heading.to_degrees());
        }
        assert!(r.feasible(), "{name}");
        // Entry and exit on the surface to rounding; the volume mid-window.
        let on = r.get(Family::OnSurface).worst.unwrap();
        assert!(on.value.abs() < 1e-9, "{name}: {on:?}");
        let v = r.get(Family::SweptVolume).worst.unwrap().value;
        let mid = 0.5 * (sc.task.volume_min + sc.task.volume_max);
        assert!((v - mid).abs() < 1e-9, "{name}: V {v}");
    }
    // Another swing angle: the same cut in a turned plane.
    let sc = scenario("slope_bank_15deg");
    let settings = InitSettings {
        swing: 0.4,
        ..Default::default()
    };
    let init = run_with(&sc, &settings).unwrap();
    assert!(init.keypoints.iter().all(|k| k[0] == 0.4));
    assert!(checker(&sc, &init.keypoints, &init.intervals).feasible());
}

/// The planning pipelines skip the checker run (`for_planning`); on the
/// reference scenarios that must not change the start they get.
#[test]
fn planning_settings_give_the_verified_start() {
    for name in SCENARIOS {
        let sc = scenario(name);
        let q = waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap();
        let verified = InitSettings {
            waypoints_per_segment: q,
            ..Default::default()
        };
        assert!(verified.verify && !InitSettings::for_planning(q).verify);
        let a = run_with(&sc, &verified).unwrap();
        let b = run_with(&sc, &InitSettings::for_planning(q)).unwrap();
        assert_eq!(a, b, "{name}");
    }
}

#[test]
fn memory() {
    use planner_core::constraints::Workspace;
    use planner_core::trajectory::Trajectory;
    let sizes = [
        ("map", std::mem::size_of::<DefaultReachabilityMap>()),
        ("constraints::Workspace", std::mem::size_of::<Workspace>()),
        ("Trajectory", std::mem::size_of::<Trajectory>()),
        ("Data", std::mem::size_of::<Data>()),
        (
            "InitialTrajectory",
            std::mem::size_of::<InitialTrajectory>(),
        ),
    ];
    eprintln!("sizes: {sizes:?}");
    assert_eq!(sizes[0].1, DefaultReachabilityMap::BYTES + 32);
}

/// Tip (r, z) and heading angle of `q` by the model's forward kinematics.
fn fk(q: &[f64; 4]) -> ([f64; 2], f64) {
    let m = model();
    let mut data = Data::new(m);
    forward_kinematics(m, &mut data, q).unwrap();
    let tip = plane_coordinates(&tip_position(&data));
    let d = heading(m, &data);
    let (s, c) = q[0].sin_cos();
    (tip, (d.z).atan2(d.x * c + d.y * s))
}

fn max_diff(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn ik_round_trips_the_scenario_keypoints() {
    for name in SCENARIOS {
        let sc = scenario(name);
        let cfg = excavator_config::Config::load_default().unwrap();
        let stated = cfg.scenario(name).unwrap().initial.stated.clone();
        for (i, q) in sc.initial_keypoints.iter().enumerate() {
            let (tip, h) = fk(q);
            let back = planar_ik(model(), q[0], tip, h).unwrap();
            assert!(max_diff(&back, q) < 1e-9, "{name} k{i}: {back:?} vs {q:?}");
            // The scenario's stated tip and heading (rounded in the file).
            if let Some(st) = &stated {
                let hs = st.heading_deg[i].to_radians();
                let qs = planar_ik(model(), q[0], st.tip[i], hs).unwrap();
                assert!(max_diff(&qs, q) < 2e-3, "{name} k{i}: {qs:?} vs {q:?}");
            }
            // The heading may be given in any turn.
            let q2 = planar_ik(model(), q[0], tip, h - std::f64::consts::TAU).unwrap();
            assert!(max_diff(&q2, q) < 1e-9);
        }
    }
}

#[test]
fn ik_round_trips_random_poses_and_rejects_bad_ones() {
    let m = model();
    let mut rng = common::Rng(0x1d2c3b4a);
    let mut n_ok = 0;
    for _ in 0..2000 {
        let mut q = rng.position(m);
        q[0] = rng.uniform(-1.0, 1.0);
        if PlanarArm::new(m).pose(&q).tip[0] < 0.05 {
            continue; // behind the swing axis: (r, z) is another plane's
        }
        let (tip, h) = fk(&q);
        let back = planar_ik(m, q[0], tip, h).unwrap();
        assert!(max_diff(&back, &q) < 1e-9, "{back:?} vs {q:?}");
        n_ok += 1;
        // Random targets: a solution round-trips, else a typed error.
        let t = [rng.uniform(-2.0, 14.0), rng.uniform(-9.0, 11.0)];
        let hh = rng.uniform(-7.0, 7.0);
        match planar_ik(m, 0.0, t, hh) {
            Ok(q) => {
                let (tip, h2) = fk(&q);
                assert!((tip[0] - t[0]).abs() < 1e-9 && (tip[1] - t[1]).abs() < 1e-9);
                assert!(planner_core::init::ik::PlanarArm::new(m).pose(&q).tip[0].is_finite());
                let dh = (h2 - hh).rem_euclid(std::f64::consts::TAU);
                assert!(!(1e-9..=std::f64::consts::TAU - 1e-9).contains(&dh));
            }
            Err(e) => assert!(matches!(
                e,
                IkError::OutOfReach | IkError::JointLimit { .. }
            )),
        }
    }
    assert!(n_ok > 1500, "{n_ok}");
    let arm = PlanarArm::new(m);
    // Far away, NaN, infinite.
    assert_eq!(
        planar_ik(m, 0.0, [50.0, 0.0], -2.0),
        Err(IkError::OutOfReach)
    );
    assert_eq!(
        planar_ik(m, 0.0, [f64::NAN, 0.0], -2.0),
        Err(IkError::NonFinite)
    );
    assert_eq!(
        planar_ik(m, 0.0, [7.0, 0.0], f64::INFINITY),
        Err(IkError::NonFinite)
    );
    assert_eq!(
        planar_ik(m, f64::NAN, [7.0, 0.0], -2.0),
        Err(IkError::NonFinite)
    );
    // Swing out of range.
    let ok = sc_q();
    let (tip, h) = fk(&ok);
    assert_eq!(
        planar_ik(m, 4.0, tip, h),
        Err(IkError::JointLimit { joint: 0 })
    );
    // Each arm joint beyond its stop (same branch, so the IK finds it).
    for (j, x) in [(1usize, 1.2), (2, -0.3), (2, -2.9), (3, -2.6), (3, 0.7)] {
        let mut q = ok;
        q[j] = x;
        let p = arm.pose(&q);
        assert_eq!(
            planar_ik(m, 0.0, p.tip, p.heading),
            Err(IkError::JointLimit { joint: j }),
            "joint {j} at {x}"
        );
    }
}

/// exp1's entry keypoint.
fn sc_q() -> [f64; 4] {
    [0.0, 0.35161, -1.45451, -0.14451]
}

#[test]
fn map_marks_reachable_poses() {
    let m = model();
    let t0 = std::time::Instant::now();
    let fresh = DefaultReachabilityMap::build(m);
    eprintln!("map built in {:?}", t0.elapsed());
    let map = map();
    assert_eq!(fresh.bounds(), map.bounds());
    assert_eq!(DefaultReachabilityMap::BYTES, 48 * 48 * 8);
    assert!(std::mem::size_of::<DefaultReachabilityMap>() <= DefaultReachabilityMap::BYTES + 32);
    let mut rng = common::Rng(77);
    let (mut hit, n) = (0, 5000);
    for _ in 0..n {
        let q = rng.position(m);
        let (tip, h) = fk(&q);
        if map.reachable(tip[0], tip[1], h) {
            hit += 1;
        }
        let range = map.heading_range(tip[0], tip[1]).expect("some heading");
        assert!(range.hi > range.lo);
    }
    eprintln!("map: {hit} of {n} reachable poses marked");
    assert!(hit as f64 >= 0.995 * n as f64, "{hit} of {n}");
    // Over-approximation near the boundary only: random cells marked but
    // unreachable at the cell's sample stay rare.
    let (mut marked, mut false_pos) = (0, 0);
    for _ in 0..20000 {
        let (r, z, h) = (
            rng.uniform(0.0, 11.0),
            rng.uniform(-8.0, 10.0),
            rng.uniform(-6.0, 1.0),
        );
        if map.reachable(r, z, h) {
            marked += 1;
            if planar_ik(m, 0.0, [r, z], h).is_err() {
                false_pos += 1;
            }
        }
    }
    eprintln!("map: {false_pos} of {marked} marked random points unreachable");
    assert!(marked > 1000 && (false_pos as f64) < 0.25 * marked as f64);
    // Scenario entry: (7.37, 0) at -115 deg.
    let range = map.heading_range(7.37, 0.0).unwrap();
    eprintln!(
        "heading range at (7.37, 0): {:.1} .. {:.1} deg",
        range.lo.to_degrees(),
        range.hi.to_degrees()
    );
    assert!(range.contains((-115.0f64).to_radians()));
    assert!(map.reachable(7.37, 0.0, (-115.0f64).to_radians()));
    // Garbage and far away.
    assert!(!map.reachable(f64::NAN, 0.0, 0.0));
    assert!(!map.reachable(7.0, 0.0, f64::NAN));
    assert!(!map.reachable(40.0, 0.0, -2.0));
    assert!(map.heading_range(40.0, 0.0).is_none());
    assert!(map.heading_range(f64::NAN, 0.0).is_none());
    let b = map.bounds();
    assert!(
        b[0] >= 0.0 && b[1] > 9.0 && b[2] < -6.0 && b[3] > 5.0,
        "{b:?}"
    );
}

fn expect_invalid(sc: &ScenarioParams) {
    match run(sc) {
        Err(InitError::InvalidInput { field }) => eprintln!("invalid: {field}"),
        other => panic!("expected InvalidInput, got {other:?}"),
    }
}

fn expect_unreachable(sc: &ScenarioParams, family: Family) {
    assert_eq!(run(sc), Err(InitError::Unreachable { family }));
}

#[test]
fn garbage_gives_typed_errors() {
    let base = scenario("exp1_constraint_satisfaction");
    let mut sc = base.clone();
    sc.terrain[1][1] = f64::NAN;
    expect_invalid(&sc);
    let mut sc = base.clone();
    sc.terrain.clear();
    expect_invalid(&sc);
    let mut sc = base.clone();
    sc.terrain[1][0] = 2.0; // r not increasing
    expect_invalid(&sc);
    for f in [
        |s: &mut ScenarioParams| s.task.volume_min = f64::NAN,
        |s: &mut ScenarioParams| s.task.volume_max = f64::NAN,
        |s: &mut ScenarioParams| s.task.volume_max = 0.5,
        |s: &mut ScenarioParams| s.task.depth_min = f64::NAN,
        |s: &mut ScenarioParams| s.task.depth_max = -1.0,
        |s: &mut ScenarioParams| s.constraints.dig_zone_r = [f64::NAN, 8.0],
        |s: &mut ScenarioParams| s.constraints.dig_zone_r = [8.0, 5.0],
        |s: &mut ScenarioParams| s.constraints.entry_heading_tolerance = f64::NAN,
        |s: &mut ScenarioParams| s.constraints.lift_heading_tolerance = 2.0,
        |s: &mut ScenarioParams| s.timing.initial_interval = f64::NAN,
        |s: &mut ScenarioParams| s.timing.initial_interval = 0.0,
        |s: &mut ScenarioParams| {
            s.constraints.lift_keypoints.clear();
            s.constraints.lift_keypoints.push(3).unwrap();
        },
    ] {
        let mut sc = base.clone();
        f(&mut sc);
        expect_invalid(&sc);
    }
    // Bad settings.
    for st in [
        InitSettings {
            swing: f64::NAN,
            ..Default::default()
        },
        InitSettings {
            waypoints_per_segment: 1000,
            ..Default::default()
        },
        InitSettings {
            pump_fraction: f64::NAN,
            ..Default::default()
        },
        InitSettings {
            depth_margin: -1.0,
            ..Default::default()
        },
    ] {
        assert!(matches!(
            run_with(&base, &st),
            Err(InitError::InvalidInput { .. })
        ));
    }
    // Relaxed passes: each factor in 1..=2, rising until a 1 ends them.
    for r in [[2.5, 1.0], [1.6, f64::NAN], [2.0, 1.6], [0.5, 1.0]] {
        let st = InitSettings {
            dynamic_relaxations: r,
            ..InitSettings::for_planning(0)
        };
        assert_eq!(
            run_with(&base, &st),
            Err(InitError::InvalidInput {
                field: "settings.dynamic_relaxations"
            }),
            "{r:?}"
        );
    }
    for r in [[1.6, 1.0], [1.0, 1.0], [1.3, 2.0]] {
        let st = InitSettings {
            dynamic_relaxations: r,
            ..InitSettings::for_planning(0)
        };
        assert!(run_with(&base, &st).is_ok(), "{r:?}");
    }
    // Above the bucket's capacity (1.25 x 1 m^3).
    let mut sc = base.clone();
    sc.task.volume_min = 1.3;
    sc.task.volume_max = 1.5;
    expect_unreachable(&sc, Family::SweptVolume);
    // Dig zone far out of reach.
    let mut sc = base.clone();
    sc.constraints.dig_zone_r = [20.0, 25.0];
    expect_unreachable(&sc, Family::DigZone);
    // Terrain far below the reach.
    let mut sc = base.clone();
    sc.terrain[0][1] = -12.0;
    sc.terrain[1][1] = -12.0;
    expect_unreachable(&sc, Family::OnSurface);
    // A dig zone too short for any cut.
    let mut sc = base.clone();
    sc.constraints.dig_zone_r = [6.0, 6.3];
    expect_unreachable(&sc, Family::DigZone);
    // An interval outside its bounds.
    let mut sc = base.clone();
    sc.timing.initial_interval = 2.0;
    expect_unreachable(&sc, Family::IntervalBounds);
}

/// A random piecewise-linear terrain: slopes up to `slope_deg`, steps up to
/// `step` m (over 0.1 m), offset `offset`.
fn random_terrain(rng: &mut common::Rng, slope_deg: f64, step: f64, offset: f64) -> Vec<[f64; 2]> {
    let mut pts = vec![[3.0, offset]];
    let mut r = 3.0;
    let mut z = offset;
    while r < 12.0 {
        if rng.next_f64() < 0.25 {
            let dz = rng.uniform(-step, step);
            r += 0.1;
            z += dz;
        } else {
            let len = rng.uniform(0.5, 3.0);
            let s = rng.uniform(-slope_deg, slope_deg).to_radians().tan();
            r += len;
            z += s * len;
        }
        pts.push([r, z]);
    }
    pts
}

fn random_scenario(rng: &mut common::Rng) -> ScenarioParams {
    let mut sc = scenario("exp3_soft_soil");
    let offset = rng.uniform(-1.0, 1.0);
    let pts = random_terrain(rng, 20.0, 0.5, offset);
    sc.terrain.clear();
    for p in pts {
        sc.terrain.push(p).unwrap();
    }
    let vmin = rng.uniform(0.3, 1.1);
    sc.task.volume_min = vmin;
    sc.task.volume_max = vmin + rng.uniform(0.05, 0.3);
    let z0 = rng.uniform(4.0, 7.5);
    sc.constraints.dig_zone_r = [z0, z0 + rng.uniform(1.5, 4.0)];
    sc
}

#[test]
fn random_terrains_feasible_or_named() {
    let mut rng = common::Rng(0x5eed);
    let n = 150;
    let mut ok = 0;
    let mut why: std::collections::BTreeMap<&str, usize> = Default::default();
    let t0 = std::time::Instant::now();
    let mut slowest = std::time::Duration::ZERO;
    for _ in 0..n {
        let sc = random_scenario(&mut rng);
        let t1 = std::time::Instant::now();
        let res = run(&sc);
        slowest = slowest.max(t1.elapsed());
        match res {
            Ok(init) => {
                let r = checker(&sc, &init.keypoints, &init.intervals);
                assert!(r.feasible(), "{:?}", sc.terrain);
                ok += 1;
            }
            Err(InitError::Unreachable { family }) => {
                let zc = 0.5 * (sc.constraints.dig_zone_r[0] + sc.constraints.dig_zone_r[1]);
                let t = DefaultTerrain::new(&sc.terrain).unwrap();
                eprintln!(
                    "  {:16} zone {:.2?} s(zc) {:+.2} slope {:+.2} v {:.2}..{:.2}",
                    family.name(),
                    sc.constraints.dig_zone_r,
                    t.height(zc),
                    t.slope(zc),
                    sc.task.volume_min,
                    sc.task.volume_max
                );
                *why.entry(family.name()).or_default() += 1
            }
            Err(e) => panic!("{e:?} for {:?}", sc.terrain),
        }
    }
    eprintln!(
        "random terrains: {ok} of {n} feasible in {:?} (slowest search {slowest:?}); unreachable: {why:?}",
        t0.elapsed()
    );
    // Zones far out (r > 6.3 m) rarely fit a 1-s lift under the pump; the
    // scenarios' zones start at 5.1-5.7 m. 80 of the 150 get a start, 76
    // without the cuts over a whole short zone
    // (`a_short_dig_zone_gets_a_cut_over_its_whole_length`).
    assert!(ok >= 78, "{ok} of {n}");
}

/// Where the dig zone lies between two of the fixed chord lengths, cuts
/// over the whole zone come after the fixed ones: on Exp III's flat ground
/// with a 1.56 m zone, where only the 1.3 m cuts fit, the start is the
/// 1.5 m cut over the zone inside its margins (so no fixed cut passed), and
/// it passes the checker.
#[test]
fn a_short_dig_zone_gets_a_cut_over_its_whole_length() {
    let mut sc = scenario("exp3_soft_soil");
    sc.constraints.dig_zone_r = [4.4, 5.96];
    let init = run(&sc).unwrap();
    let (a, _) = fk(&init.keypoints[0]);
    let (d, _) = fk(&init.keypoints[4]);
    let span = 5.96 - 4.4 - 2.0 * InitSettings::default().zone_margin;
    assert!((a[0] - d[0] - span).abs() < 1e-6, "chord {}", a[0] - d[0]);
    assert!(checker(&sc, &init.keypoints, &init.intervals).feasible());
    // Shorter than every fixed length, a zone still reports itself.
    sc.constraints.dig_zone_r = [4.4, 5.3];
    expect_unreachable(&sc, Family::DigZone);
}

/// Where every fixed lift option above the exit needs more oil than the
/// pump gives in one interval, the least-oil pose of the lift cone still
/// makes a start that passes the checker, and its lift keypoints meet the
/// cone and the clearance with the search's margins.
#[test]
fn least_oil_lift_reaches_the_cone_where_the_fixed_options_cannot() {
    let m = model();
    let arm = PlanarArm::new(m);
    let mut rng = common::Rng(0x5eed);
    let without = InitSettings {
        max_least_oil_lifts: 0,
        ..InitSettings::default()
    };
    let mut rescued = 0;
    for _ in 0..150 {
        let sc = random_scenario(&mut rng);
        let fixed_only = run_with(&sc, &without);
        let with = run(&sc);
        match (&fixed_only, &with) {
            (Err(InitError::Unreachable { family }), Ok(init)) => {
                assert!(
                    matches!(family, Family::PumpFlow | Family::Velocity),
                    "{family:?}"
                );
                let report = checker(&sc, &init.keypoints, &init.intervals);
                assert!(report.feasible(), "{:?}", sc.constraints.dig_zone_r);
                let t = DefaultTerrain::new(&sc.terrain).unwrap();
                let alpha = sc.constraints.lift_heading_tolerance;
                for k in [5, 6] {
                    let pose = arm.pose(&init.keypoints[k]);
                    let off_up = (pose.heading - std::f64::consts::FRAC_PI_2).abs();
                    assert!(off_up <= alpha, "k{k} heading {}", pose.heading);
                    for p in [pose.tip, pose.heel, pose.pin] {
                        assert!(p[1] >= t.height(p[0]), "k{k} below the ground at {p:?}");
                    }
                }
                rescued += 1;
            }
            // The least-oil lift only adds options: a start found without
            // it is found with it, unchanged.
            (Ok(a), b) => assert_eq!(Ok(a), b.as_ref()),
            _ => {}
        }
    }
    eprintln!("least-oil lift: {rescued} of 150 random terrains get a start only through it");
    assert!(rescued >= 6, "{rescued}");
    // Exp I's flat ground with the dig zone 0.6 m further out.
    let mut far = scenario("exp1_constraint_satisfaction");
    far.constraints.dig_zone_r = [6.2, 8.7];
    assert_eq!(
        run_with(&far, &without),
        Err(InitError::Unreachable {
            family: Family::PumpFlow
        })
    );
    let init = run(&far).unwrap();
    assert!(checker(&far, &init.keypoints, &init.intervals).feasible());
}

mod props {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn never_panics(seed in any::<u64>(), slope in 0.0f64..20.0, step in 0.0f64..0.5,
                        offset in -1.0f64..1.0, vmin in 0.2f64..1.2, width in 0.02f64..0.3,
                        z0 in 3.0f64..9.0, zw in 0.5f64..5.0) {
            let mut rng = common::Rng(seed | 1);
            let mut sc = scenario("exp1_constraint_satisfaction");
            sc.terrain.clear();
            for p in random_terrain(&mut rng, slope, step, offset) {
                sc.terrain.push(p).unwrap();
            }
            sc.task.volume_min = vmin;
            sc.task.volume_max = vmin + width;
            sc.constraints.dig_zone_r = [z0, z0 + zw];
            match run(&sc) {
                Ok(init) => {
                    let r = checker(&sc, &init.keypoints, &init.intervals);
                    prop_assert!(r.feasible());
                }
                Err(InitError::Unreachable { .. }) => {}
                Err(e) => prop_assert!(false, "{e:?}"),
            }
        }

        #[test]
        fn garbage_never_panics(x in prop::num::f64::ANY, i in 0usize..8) {
            let mut sc = scenario("slope_bank_15deg");
            match i {
                0 => sc.terrain[1][1] = x,
                1 => sc.terrain[2][0] = x,
                2 => sc.task.volume_min = x,
                3 => sc.task.volume_max = x,
                4 => sc.task.depth_max = x,
                5 => sc.constraints.dig_zone_r[0] = x,
                6 => sc.constraints.entry_heading_tolerance = x,
                _ => sc.timing.initial_interval = x,
            }
            if let Ok(init) = run(&sc) {
                let r = checker(&sc, &init.keypoints, &init.intervals);
                prop_assert!(r.feasible());
            }
        }
    }
}

/// Where the limits stop every candidate, the planning settings search
/// again with 1.6 x the speed, pump and torque fractions, and where that
/// finds nothing either, with 2 x: more random terrains get a start, each
/// with its factor, and a relaxed start breaks only those limits (the
/// geometry is the strict pass's).
#[test]
fn planning_search_relaxes_the_limits_only_where_they_stop_it() {
    let mut rng = common::Rng(0x5eed);
    let n = 150;
    let (mut strict_ok, mut relaxed_ok, mut last_ok) = (0, 0, 0);
    let dynamic = [Family::Velocity, Family::PumpFlow, Family::Torque];
    for _ in 0..n {
        let sc = random_scenario(&mut rng);
        let q = waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap();
        let planning = InitSettings::for_planning(q);
        assert_eq!(planning.dynamic_relaxations, [1.6, 2.0]);
        let strict = run_with(
            &sc,
            &InitSettings {
                dynamic_relaxations: [1.0; 2],
                ..planning
            },
        );
        let first = run_with(
            &sc,
            &InitSettings {
                dynamic_relaxations: [1.6, 1.0],
                ..planning
            },
        );
        let res = run_with(&sc, &planning);
        match (&strict, &res) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a, b, "the strict pass decides where it finds a start");
                assert!(!a.relaxed() && a.relaxation == 1.0);
                strict_ok += 1;
            }
            (Err(InitError::Unreachable { family }), Ok(b)) => {
                assert!(dynamic.contains(family), "relaxed after {family:?}");
                assert!(b.relaxed());
                // The pass at 2 x only where the one at 1.6 x found nothing.
                match &first {
                    Ok(f) => assert!(f == b && b.relaxation == 1.6),
                    Err(e) => {
                        assert_eq!(e, strict.as_ref().unwrap_err(), "the strict family");
                        assert_eq!(b.relaxation, 2.0);
                        last_ok += 1;
                    }
                }
                let r = checker(&sc, &b.keypoints, &b.intervals);
                let broken: Vec<_> = r
                    .violated()
                    .map(|(_, f)| f.family)
                    .filter(|f| !dynamic.contains(f))
                    .collect();
                assert!(broken.is_empty(), "geometry broken: {broken:?}");
                relaxed_ok += 1;
            }
            (Err(a), Err(b)) => {
                assert_eq!(a, b, "the strict pass's error");
                assert_eq!(first.as_ref(), Err(a));
            }
            (Ok(_), Err(e)) => panic!("strict start lost: {e:?}"),
            (Err(e), Ok(_)) => panic!("relaxed after {e:?}"),
        }
    }
    eprintln!(
        "random terrains, planning search: {strict_ok} strict starts, {relaxed_ok} relaxed ({last_ok} of them at 2 x), of {n}"
    );
    assert!(relaxed_ok > last_ok, "the pass at 1.6 x found nothing");
    assert!(last_ok > 0, "the pass at 2 x found nothing");
}

/// Exp I's flat ground with the dig zone moved out: at 6.5 m the pass at
/// 1.6 x gives the start, at 6.7 m only the one at 2 x does, and the SQP
/// plans that start into a checker-feasible trajectory (smooth mode, pump
/// limit on); at 6.9 m no pass finds one and the strict family is named.
#[test]
fn a_far_dig_zone_gets_a_start_at_twice_the_limits_that_plans_feasible() {
    let mut sc = scenario("exp1_constraint_satisfaction");
    let q = waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap();
    let planning = InitSettings::for_planning(q);
    sc.constraints.dig_zone_r = [6.5, 8.9];
    assert_eq!(run_with(&sc, &planning).unwrap().relaxation, 1.6);
    sc.constraints.dig_zone_r = [6.9, 9.3];
    assert_eq!(
        run_with(&sc, &planning),
        Err(InitError::Unreachable {
            family: Family::PumpFlow
        })
    );
    sc.constraints.dig_zone_r = [6.7, 9.1];
    let start = run_with(&sc, &planning).unwrap();
    assert_eq!(start.relaxation, 2.0);
    let mut ws = Box::new(DefaultSqpWorkspace::new(model()));
    let (status, report) = plan_smooth(&sc, &start, q, &mut ws);
    let report = report.unwrap();
    assert!(
        report.feasible(),
        "{status:?}: {:?}",
        report.violated().collect::<Vec<_>>()
    );
}

/// Plans `start` with the SQP in smooth mode (the onboard mode) with the
/// pump limit, and judges the plan with the checker.
fn plan_smooth(
    sc: &ScenarioParams,
    start: &InitialTrajectory,
    q: usize,
    ws: &mut DefaultSqpWorkspace,
) -> (SqpStatus, Result<CheckReport, CheckError>) {
    let m = model();
    let settings = Settings {
        pump_flow: true,
        distinct_velocity_rows_only: true,
        ..Settings::default()
    };
    let mode = InterpolationMode::Smooth;
    let out = with_problem(sc, settings, |problem| {
        sqp::solve(
            problem,
            mode,
            q,
            &start.keypoints,
            &start.intervals,
            false,
            &SqpSettings::default(),
            ws,
            &NoClock,
        )
    });
    let cs = CheckSettings {
        pump_flow: true,
        ..CheckSettings::new(mode, q)
    };
    let report = check(
        m,
        &mut Data::new(m),
        sc,
        &out.keypoints,
        &out.intervals,
        &cs,
    );
    (out.status, report)
}

/// The point of a relaxed start: the SQP repairs it. Every start the
/// planning search gives on the random terrains, strict or relaxed at
/// 1.6 x, plans into a checker-feasible trajectory in smooth mode (the
/// onboard mode) with the pump limit, bar a tenth of each kind; of the
/// last-chance starts at 2 x, at least a third do (3 of 6 on these
/// terrains).
#[test]
fn planning_search_starts_plan_feasible_on_random_terrains() {
    let mut rng = common::Rng(0x5eed);
    let mut ws = Box::new(DefaultSqpWorkspace::new(model()));
    // (starts, feasible plans) from strict, relaxed and last-chance starts.
    let (mut strict, mut relaxed, mut last) = ((0, 0), (0, 0), (0, 0));
    for _ in 0..150 {
        let sc = random_scenario(&mut rng);
        let q = waypoints_for_step(sc.timing.initial_interval, 0.02).unwrap();
        let Ok(start) = run_with(&sc, &InitSettings::for_planning(q)) else {
            continue;
        };
        let feasible = plan_smooth(&sc, &start, q, &mut ws)
            .1
            .is_ok_and(|r| r.feasible());
        let tally = if !start.relaxed() {
            &mut strict
        } else if start.relaxation < 2.0 {
            &mut relaxed
        } else {
            &mut last
        };
        tally.0 += 1;
        tally.1 += usize::from(feasible);
    }
    eprintln!(
        "random terrains, smooth plans from the planning search: strict starts {} (feasible {}), relaxed at 1.6 x {} (feasible {}), at 2 x {} (feasible {}), of 150",
        strict.0, strict.1, relaxed.0, relaxed.1, last.0, last.1
    );
    assert!(strict.1 * 10 >= strict.0 * 9, "strict: {strict:?}");
    assert!(
        relaxed.0 > 0 && relaxed.1 * 10 >= relaxed.0 * 9,
        "relaxed: {relaxed:?}"
    );
    assert!(last.0 > 0 && last.1 * 3 >= last.0, "at 2 x: {last:?}");
}
