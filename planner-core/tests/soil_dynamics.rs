//! The soil wrench through the kinematics: torques and exact derivatives.
mod common;

use common::{model, Rng};
use planner_core::dynamics::{rnea, ExternalWrench};
use planner_core::kinematics::{bucket_twist, forward_kinematics};
use planner_core::model::Data;
use planner_core::params::{SoilSmoothing, NJ};
use planner_core::soil::{BucketElements, SoilModel};
use planner_core::soil_dynamics::{
    rnea_derivatives_with_soil, rnea_with_soil, soil_load, SoilContext,
};
use planner_core::terrain::{DefaultTerrain, Surface};

fn setup(smoothing: SoilSmoothing, soil: &str) -> (SoilModel, BucketElements<40>) {
    let cfg = excavator_config::Config::load_default().unwrap();
    let sm = SoilModel::new(cfg.soils[soil], smoothing, cfg.machine.gravity).unwrap();
    let el =
        BucketElements::<40>::new(&cfg.machine.bucket_shape, smoothing.elements_per_plate).unwrap();
    (sm, el)
}

/// Digging states near Exp III's keypoints (tip 0.2-0.8 m deep on flat ground).
fn dig_state(rng: &mut Rng) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let q = [
        rng.uniform(-0.2, 0.2),
        rng.uniform(0.25, 0.35),
        rng.uniform(-1.46, -1.42),
        rng.uniform(-1.2, -0.3),
    ];
    let qd = [
        rng.uniform(-0.1, 0.1),
        rng.uniform(-0.1, 0.1),
        rng.uniform(-0.2, 0.2),
        rng.uniform(-0.6, -0.2),
    ];
    (q, qd, rng.vector(1.0))
}

#[test]
fn no_soil_wrench_above_the_ground() {
    let (sm, el) = setup(SoilSmoothing::default(), "hard");
    let model = model();
    let mut d = Data::new(&model);
    let flat = DefaultTerrain::new(&[[0.0, -3.0], [12.0, -3.0]]).unwrap();
    let ctx = SoilContext {
        soil: &sm,
        surface: &flat,
        elements: &el,
    };
    let q = [0.0, 0.35161, -1.45451, -0.14451];
    let qd = [0.0, 0.1, -0.2, -0.5];
    let (tau, load) = rnea_with_soil(&model, &mut d, &ctx, &q, &qd, &[0.0; NJ]).unwrap();
    assert_eq!(load.base.f.norm(), 0.0);
    let bare = rnea(&model, &mut d, &q, &qd, &[0.0; NJ], &ExternalWrench::None).unwrap();
    assert_eq!(tau, bare);
}

#[test]
fn soil_resists_the_motion_and_grows_with_depth() {
    let (sm, el) = setup(SoilSmoothing::default(), "soft");
    let model = model();
    let mut d = Data::new(&model);
    let mut rng = Rng(17);
    let mut last = 0.0;
    let q = [0.0, 0.31, -1.44, -0.7];
    let qd = [0.0, -0.05, 0.02, -0.4];
    forward_kinematics(&model, &mut d, &q).unwrap();
    let tip_z = d.tip.translation.z;
    for depth in [0.1, 0.3, 0.6, 0.9] {
        // Surface `depth` above the tooth tip.
        let terrain = DefaultTerrain::new(&[[0.0, tip_z + depth], [12.0, tip_z + depth]]).unwrap();
        let ctx = SoilContext {
            soil: &sm,
            surface: &terrain,
            elements: &el,
        };
        let load = soil_load(&d, &ctx, &qd).unwrap();
        let mag = load.base.f.norm();
        assert!(mag > last, "depth {depth}: {mag} <= {last}");
        last = mag;
        // Power of the soil on the bucket never positive.
        let tw = bucket_twist(&d, &qd);
        assert!(tw.dot(&load.base) <= 1e-9);
    }
    for _ in 0..500 {
        let (q, qd, _) = dig_state(&mut rng);
        let terrain = DefaultTerrain::new(&[[0.0, 0.0], [12.0, 0.0]]).unwrap();
        let ctx = SoilContext {
            soil: &sm,
            surface: &terrain,
            elements: &el,
        };
        forward_kinematics(&model, &mut d, &q).unwrap();
        let load = soil_load(&d, &ctx, &qd).unwrap();
        assert!(bucket_twist(&d, &qd).dot(&load.base) <= 1e-9);
    }
}

fn check(smoothing: SoilSmoothing, soil: &str, seed: u64, h_q: f64, h_qd: f64) {
    let (sm, el) = setup(smoothing, soil);
    let model = model();
    let mut d = Data::new(&model);
    let mut rng = Rng(seed);
    // Sloped (so the radial depth gradient matters) but without kinks inside the
    // dig, where the surface's slope jumps and no difference quotient converges.
    let terrain = DefaultTerrain::new(&[[0.0, -0.6], [12.0, 0.6]]).unwrap();
    let ctx = SoilContext {
        soil: &sm,
        surface: &terrain,
        elements: &el,
    };
    let mut in_soil = 0;
    for _ in 0..150 {
        let (q, qd, qdd) = dig_state(&mut rng);
        let (der, load) = rnea_derivatives_with_soil(&model, &mut d, &ctx, &q, &qd, &qdd).unwrap();
        if load.base.f.norm() > 1.0 {
            in_soil += 1;
        }
        let (tau, _) = rnea_with_soil(&model, &mut d, &ctx, &q, &qd, &qdd).unwrap();
        assert_eq!(der.tau, tau);
        // Round-off scale: the torques and the element moments about the
        // base origin that cancel in them (20 elements, ~10 m lever).
        let scale = tau
            .iter()
            .fold(1e3_f64, |a, b| a.max(b.abs()))
            .max(20.0 * load.base.m.norm());
        for j in 0..NJ {
            for (which, h) in [(0usize, h_q), (1, h_qd)] {
                // Richardson-extrapolated central difference: O(h^4) truncation,
                // so the step can stay well above the round-off floor.
                let mut diff = |step: f64| {
                    let (mut p, mut m) = ([q, qd], [q, qd]);
                    p[which][j] += step;
                    m[which][j] -= step;
                    let (tp, _) = rnea_with_soil(&model, &mut d, &ctx, &p[0], &p[1], &qdd).unwrap();
                    let (tm, _) = rnea_with_soil(&model, &mut d, &ctx, &m[0], &m[1], &qdd).unwrap();
                    let mut out = [0.0; NJ];
                    for i in 0..NJ {
                        out[i] = (tp[i] - tm[i]) / (2.0 * step);
                    }
                    out
                };
                let (d1, d2) = (diff(h), diff(h / 2.0));
                let an = if which == 0 {
                    der.dtau_dq
                } else {
                    der.dtau_dqd
                };
                let col = (0..NJ).fold(1.0_f64, |a, r| a.max(an[(r, j)].abs()));
                for i in 0..NJ {
                    let fd = (4.0 * d2[i] - d1[i]) / 3.0;
                    let err = (an[(i, j)] - fd).abs();
                    let tol =
                        1e-6 * fd.abs().max(an[(i, j)].abs()).max(1e-3 * col) + 5e-14 * scale / h;
                    assert!(
                        err <= tol,
                        "d tau_{i}/d x{which}_{j}: {} vs fd {fd} (err {err:.3e} tol {tol:.3e})",
                        an[(i, j)]
                    );
                }
            }
        }
    }
    assert!(in_soil > 100, "only {in_soil} states in the soil");
}

#[test]
fn derivatives_with_soil_match_central_differences_smooth() {
    // Wider smoothing: the difference quotient resolves the gate and the
    // velocity kinks, so the check covers the band around the surface too.
    check(
        SoilSmoothing {
            eps_v: 0.05,
            eps_h: 0.05,
            elements_per_plate: 10,
        },
        "hard",
        41,
        1e-4,
        1e-4,
    );
}

#[test]
fn derivatives_with_soil_match_central_differences_reference_smoothing() {
    // Reference smoothing (1e-3 m, 1e-3 m/s): a step of 1e-7 moves a bucket
    // element by ~1 um (or 1 um/s), small against the smoothing scales, so the
    // extrapolated quotient stays within 1e-6 even next to the kinks.
    check(SoilSmoothing::default(), "soft", 42, 1e-7, 1e-7);
}

/// The terrain without a height bound: every element is evaluated.
struct Unbounded<'a>(&'a DefaultTerrain);

impl Surface for Unbounded<'_> {
    fn height_slope(&self, r: f64) -> (f64, f64) {
        self.0.height_slope(r)
    }
}

#[test]
fn skipping_a_bucket_clear_of_the_ground_changes_nothing() {
    // The whole-bucket test (`Surface::max_height` against the soil's reach)
    // must give bit for bit what the element-by-element evaluation gives,
    // at every height of the ground around the bucket's lowest point.
    let (sm, el) = setup(SoilSmoothing::default(), "hard");
    let model = model();
    let mut d = Data::new(&model);
    let mut rng = Rng(5);
    let mut skipped_or_not = [0usize; 2];
    for _ in 0..40 {
        let (q, qd, qdd) = dig_state(&mut rng);
        forward_kinematics(&model, &mut d, &q).unwrap();
        let (lowest, r_lowest) = el
            .elements()
            .iter()
            .map(|e| {
                let c = e.centre_3d();
                let p = d.link[NJ - 1].apply(&nalgebra::Vector3::new(c[0], c[1], c[2]));
                (p.z, p.x.hypot(p.y))
            })
            .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a });
        for k in -40..=40 {
            // Ground from 0.2 m above to 0.2 m below the lowest element,
            // finest around the soil's reach.
            let gap = sm.reach() * (1.0 + 0.025 * k as f64) + 0.004 * k as f64;
            let z = lowest - gap;
            // Flat up to the lowest element, falling away beyond it.
            let terrain = DefaultTerrain::new(&[[0.0, z], [r_lowest, z], [12.0, z - 0.5]]).unwrap();
            let bounded = SoilContext {
                soil: &sm,
                surface: &terrain,
                elements: &el,
            };
            let unbounded = Unbounded(&terrain);
            let every = SoilContext {
                soil: &sm,
                surface: &unbounded,
                elements: &el,
            };
            let a = rnea_with_soil(&model, &mut d, &bounded, &q, &qd, &qdd).unwrap();
            let b = rnea_with_soil(&model, &mut d, &every, &q, &qd, &qdd).unwrap();
            assert_eq!(a, b, "gap {gap}");
            let a = rnea_derivatives_with_soil(&model, &mut d, &bounded, &q, &qd, &qdd).unwrap();
            let b = rnea_derivatives_with_soil(&model, &mut d, &every, &q, &qd, &qdd).unwrap();
            assert_eq!(a, b, "gap {gap}");
            skipped_or_not[usize::from(a.1.base.f.norm() == 0.0)] += 1;
        }
    }
    // Both sides of the threshold were exercised.
    assert!(
        skipped_or_not.iter().all(|&n| n > 100),
        "{skipped_or_not:?}"
    );
}
