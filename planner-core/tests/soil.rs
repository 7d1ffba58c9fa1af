//! Soil-bucket element force: zero above ground, growth with depth,
//! dissipativity, a hand computation, partials against finite differences,
//! the bucket's elements and bad numbers.

use excavator_config::Config;
use planner_core::params::{SoilParams, SoilSmoothing};
use planner_core::soil::{
    BucketElements, DefaultBucketElements, ElementState, Mat3, SoilError, SoilModel, Vec3,
    GATE_CUTOFF,
};
use planner_core::terrain::{DefaultTerrain, SmoothedTerrain, Surface};
use proptest::prelude::*;

const G: f64 = 9.81;

fn cfg() -> Config {
    Config::load_default().expect("config loads")
}

fn hard() -> SoilParams {
    cfg().soils["hard"]
}

fn smoothing(eps: f64) -> SoilSmoothing {
    SoilSmoothing {
        eps_v: eps,
        eps_h: eps,
        elements_per_plate: 10,
    }
}

fn model(soil: SoilParams, eps: f64) -> SoilModel {
    SoilModel::new(soil, smoothing(eps), G).expect("valid soil model")
}

fn flat() -> DefaultTerrain {
    DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).unwrap()
}

fn scenario_terrain(name: &str) -> DefaultTerrain {
    let sc = cfg().scenario(name).expect("scenario loads");
    DefaultTerrain::new(&sc.params.terrain).unwrap()
}

fn norm(a: Vec3) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Small deterministic generator (xorshift64*), so failures reproduce.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
    fn unit(&mut self) -> Vec3 {
        loop {
            let v = [
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            ];
            let l = norm(v);
            if l > 0.2 && l < 1.0 {
                return [v[0] / l, v[1] / l, v[2] / l];
            }
        }
    }
}

/// A point at radius `r`, swing angle `th`, depth `d` below `surf`.
fn at_depth<S: Surface>(surf: &S, r: f64, th: f64, d: f64) -> Vec3 {
    [r * th.cos(), r * th.sin(), surf.height_slope(r).0 - d]
}

#[test]
fn exactly_zero_above_the_cutoff() {
    let t = flat();
    let v = [0.4, -0.1, -0.7];
    let n = [0.0, 0.6, 0.8];
    // eps_h = 2e-4: 1 cm above the surface is d/eps_h = -50 < -40.
    let m = model(hard(), 2e-4);
    let p = [6.0, 0.0, 0.01];
    assert_eq!(m.force(&t, p, v, n, 0.1).unwrap(), [0.0; 3]);
    let e = m.force_and_partials(&t, p, v, n, 0.1).unwrap();
    assert_eq!(e.force, [0.0; 3]);
    for mat in [e.d_dp, e.d_dv, e.d_dn] {
        assert_eq!(mat, [[0.0; 3]; 3]);
    }
    // Reference smoothing: exact zero from 40 eps_h = 4 cm up ...
    let m = model(hard(), 1e-3);
    assert_eq!(
        m.force(&t, [6.0, 0.0, 0.0401], v, n, 0.1).unwrap(),
        [0.0; 3]
    );
    // ... and just inside the cutoff a tiny but non-zero force (so the
    // cutoff is where it is documented, not further down).
    let f = m.force(&t, [6.0, 0.0, 0.0399], v, n, 0.1).unwrap();
    let submerged = m.force(&t, [6.0, 0.0, -0.1], v, n, 0.1).unwrap();
    assert!(norm(f) > 0.0, "no force just inside the cutoff");
    assert!(norm(f) < 1e-16 * norm(submerged), "{f:?}");
    assert_eq!(GATE_CUTOFF, 40.0);
}

#[test]
fn force_grows_with_depth() {
    for terrain in ["exp1_constraint_satisfaction", "slope_bank_15deg"] {
        let t = scenario_terrain(terrain);
        let m = model(hard(), 1e-3);
        let (v, n) = ([0.5, 0.0, -0.3], [0.6, 0.0, 0.8]);
        let mut last = 0.0;
        for k in 0..60 {
            let d = -0.02 + 0.025 * k as f64;
            let f = m.force(&t, at_depth(&t, 7.0, 0.0, d), v, n, 0.1).unwrap();
            assert!(norm(f) > last, "{terrain}: |f| not growing at d = {d}");
            last = norm(f);
        }
    }
}

#[test]
fn hand_computed_submerged_element() {
    // Hard soil: rho 2500, kp 3, kv 1000, ks 0.8; g 9.81; eps 1e-3.
    // Flat ground z = 0, element at depth 0.5 m, S = 0.1 m^2,
    // n = (0, 0, 1), v = (0.3, 0, -0.4) m/s.
    //   gate = sigmoid(500) = 1,  h = 0.5 + 1e-3 ln(1 + e^-500) = 0.5
    //   P    = 2500 * 9.81 * 0.5           = 12262.5 Pa
    //   |vn|_s = sqrt(0.16 + 1e-6)         = 0.40000124999805
    //   |vt|_s = sqrt(0.09 + 1e-6)         = 0.30000166666204
    //   mag  = (3 * 12262.5 + 1000 * 0.40000125) * 0.1 = 3718.7501250 N
    //   f_x  = -mag * 0.8 * 0.3 / 0.30000166666 = -2974.9835723592 N
    //   f_z  = -mag * (-0.4) / 0.40000125       =  3718.7385039601 N
    let soil = hard();
    assert_eq!(
        (soil.rho, soil.kp, soil.kv, soil.ks),
        (2500.0, 3.0, 1000.0, 0.8)
    );
    let m = model(soil, 1e-3);
    let f = m
        .force(
            &flat(),
            [6.0, 0.0, -0.5],
            [0.3, 0.0, -0.4],
            [0.0, 0.0, 1.0],
            0.1,
        )
        .unwrap();
    let want = [-2974.983572359241, 0.0, 3718.738503960137];
    for i in 0..3 {
        assert!(
            (f[i] - want[i]).abs() <= 1e-9 * 3718.7,
            "f = {f:?}, want {want:?}"
        );
    }
    // The normal's sign cancels.
    let g = m
        .force(
            &flat(),
            [6.0, 0.0, -0.5],
            [0.3, 0.0, -0.4],
            [0.0, 0.0, -1.0],
            0.1,
        )
        .unwrap();
    assert_eq!(f, g);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// The soil never does positive work on the bucket: f . v <= 0.
    #[test]
    fn force_resists_motion(
        r in 3.5f64..11.5, th in -1.5f64..1.5, d in -0.1f64..2.0,
        v in prop::array::uniform3(-2.0f64..2.0),
        nr in prop::array::uniform3(-1.0f64..1.0),
        eps in prop::sample::select(vec![1e-3, 1e-2]),
        soft in any::<bool>(),
    ) {
        let l = norm(nr);
        prop_assume!(l > 1e-3);
        let n = [nr[0] / l, nr[1] / l, nr[2] / l];
        let soil = if soft { cfg().soils["soft"] } else { hard() };
        let t = scenario_terrain("slope_bank_15deg");
        let m = model(soil, eps);
        let f = m.force(&t, at_depth(&t, r, th, d), v, n, 0.1).unwrap();
        prop_assert!(dot(f, v) <= 1e-12 * norm(f) * norm(v), "f.v = {}", dot(f, v));
        if d > 0.05 && norm(v) > 0.05 {
            prop_assert!(dot(f, v) < 0.0);
        }
    }

    /// Arbitrary numbers (NaN, infinities, huge): a typed error or a finite force.
    #[test]
    fn garbage_never_panics(
        p in prop::array::uniform3(any::<f64>()),
        v in prop::array::uniform3(any::<f64>()),
        n in prop::array::uniform3(any::<f64>()),
        area in any::<f64>(),
    ) {
        let m = model(hard(), 1e-3);
        let finite = p.iter().chain(&v).chain(&n).all(|x| x.is_finite()) && area.is_finite();
        match m.force_and_partials(&flat(), p, v, n, area) {
            Ok(e) => {
                prop_assert!(finite && area >= 0.0);
                let partials = [e.d_dp, e.d_dv, e.d_dn];
                prop_assert!(e.force.iter().chain(partials.iter().flatten().flatten()).all(|x| x.is_finite()));
            }
            Err(SoilError::NonFinite { what: "result" }) => prop_assert!(finite),
            Err(SoilError::NonFinite { .. }) => prop_assert!(!finite),
            Err(SoilError::NegativeArea) => prop_assert!(finite && area < 0.0),
            Err(e) => prop_assert!(false, "unexpected {e:?}"),
        }
        // Physically sized but otherwise random states are always accepted.
        let small = |x: [f64; 3]| x.map(|c| if c.is_finite() { c % 10.0 } else { 0.5 });
        let e = m.force_and_partials(&flat(), small(p), small(v), small(n), 0.1);
        prop_assert!(e.is_ok(), "{e:?}");
    }
}

#[test]
fn non_finite_inputs_are_named() {
    let m = model(hard(), 1e-3);
    let (p, v, n) = ([6.0, 0.0, -0.2], [0.1, 0.0, -0.2], [0.0, 0.0, 1.0]);
    let t = flat();
    let nan = f64::NAN;
    let what = |r: Result<Vec3, SoilError>| match r {
        Err(SoilError::NonFinite { what }) => what,
        other => panic!("expected NonFinite, got {other:?}"),
    };
    assert_eq!(what(m.force(&t, [nan, 0.0, 0.0], v, n, 0.1)), "position");
    assert_eq!(
        what(m.force(&t, p, [0.0, f64::INFINITY, 0.0], n, 0.1)),
        "velocity"
    );
    assert_eq!(what(m.force(&t, p, v, [0.0, 0.0, nan], 0.1)), "normal");
    assert_eq!(what(m.force(&t, p, v, n, nan)), "area");
    assert_eq!(m.force(&t, p, v, n, -0.1), Err(SoilError::NegativeArea));
    // Finite but overflowing: a typed error, not an infinite force.
    assert_eq!(what(m.force(&t, p, [1e200, 0.0, 3e200], n, 0.1)), "result");
    let e = ElementState {
        position: p,
        velocity: v,
        normal: n,
        area: 0.1,
    };
    assert_eq!(
        m.wrench(&t, &[e], [nan, 0.0, 0.0]),
        Err(SoilError::NonFinite { what: "reference" })
    );
    // Bad parameters are refused when the model is built.
    let mut bad = hard();
    bad.rho = -1.0;
    assert_eq!(
        SoilModel::new(bad, smoothing(1e-3), G),
        Err(SoilError::InvalidParameter { what: "rho" })
    );
    assert_eq!(
        SoilModel::new(hard(), smoothing(0.0), G),
        Err(SoilError::InvalidParameter { what: "eps_v" })
    );
    assert_eq!(
        SoilModel::new(hard(), smoothing(1e-3), nan),
        Err(SoilError::InvalidParameter { what: "gravity" })
    );
}

#[test]
fn on_the_swing_axis_no_nan() {
    // A terrain that is sloped at r = 0, so the radial gradient is undefined.
    let t = DefaultTerrain::new(&[[-1.0, 0.5], [2.0, -0.5]]).unwrap();
    let m = model(hard(), 1e-3);
    let e = m
        .force_and_partials(&t, [0.0, 0.0, -0.5], [0.2, 0.1, -0.3], [0.0, 0.0, 1.0], 0.1)
        .unwrap();
    assert!(norm(e.force) > 0.0);
    for mat in [e.d_dp, e.d_dv, e.d_dn] {
        assert!(mat.iter().flatten().all(|x| x.is_finite()));
    }
    assert_eq!((e.d_dp[0][0], e.d_dp[0][1]), (0.0, 0.0));
}

/// Max |a - b| over the entries, relative to the largest entry of `a`.
fn rel_err(a: &Mat3, b: &Mat3) -> f64 {
    let scale = a.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    let diff = a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    if scale == 0.0 {
        diff
    } else {
        diff / scale
    }
}

/// Central differences of the force in p, v and n (columns), step `h`.
fn fd<S: Surface>(m: &SoilModel, s: &S, p: Vec3, v: Vec3, n: Vec3, h: f64) -> [Mat3; 3] {
    let mut out = [[[0.0; 3]; 3]; 3];
    for (arg, mat) in out.iter_mut().enumerate() {
        for j in 0..3 {
            let mut x = [p, v, n];
            x[arg][j] += h;
            let fp = m.force(s, x[0], x[1], x[2], 0.1).unwrap();
            x[arg][j] -= 2.0 * h;
            let fm = m.force(s, x[0], x[1], x[2], 0.1).unwrap();
            for i in 0..3 {
                mat[i][j] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
    }
    out
}

fn check_partials<S: Surface>(m: &SoilModel, s: &S, p: Vec3, v: Vec3, n: Vec3, h: f64) -> f64 {
    let e = m.force_and_partials(s, p, v, n, 0.1).unwrap();
    assert_eq!(e.force, m.force(s, p, v, n, 0.1).unwrap());
    let num = fd(m, s, p, v, n, h);
    let mut worst = 0.0f64;
    for (k, an) in [e.d_dp, e.d_dv, e.d_dn].iter().enumerate() {
        let err = rel_err(an, &num[k]);
        assert!(
            err < 1e-6,
            "partial {k} (p, v, n): rel err {err:e} at p={p:?} v={v:?} n={n:?}\n an={an:?}\n fd={:?}",
            num[k]
        );
        worst = worst.max(err);
    }
    worst
}

/// Reference smoothing (1e-3). The sigmoid and softplus vary on the scale
/// eps_h = 1 mm and the smoothed norms on eps_v = 1 mm/s, so the states keep
/// |d| >= 2 cm, |vn|, |vt| >= 5 cm/s and r >= 1 cm from the terrain's kinks
/// (where s' jumps); a step of 1e-6 then has truncation error ~ (1e-6 /
/// 0.02)^2 and round-off ~ 1e-16 / 1e-6, both far below 1e-6.
#[test]
fn partials_match_finite_differences_reference_smoothing() {
    let mut rng = Rng(0x5eed_1234_abcd_0001);
    for terrain in [
        "slope_bank_15deg",
        "trench_near_edge",
        "exp1_constraint_satisfaction",
    ] {
        let t = scenario_terrain(terrain);
        let kinks: Vec<f64> = t.points().iter().map(|p| p[0]).collect();
        let mut inside = 0;
        let mut checked = 0;
        while checked < 300 {
            let r = rng.range(3.2, 11.8);
            if kinks.iter().any(|k| (r - k).abs() < 0.01) {
                continue;
            }
            let d = if rng.next() < 0.8 {
                rng.range(0.02, 1.5)
            } else {
                -rng.range(0.045, 0.5)
            };
            let n = rng.unit();
            let v = [
                rng.range(-1.5, 1.5),
                rng.range(-1.5, 1.5),
                rng.range(-1.5, 1.5),
            ];
            let vn = dot(v, n);
            let vt = [v[0] - vn * n[0], v[1] - vn * n[1], v[2] - vn * n[2]];
            if vn.abs() < 0.05 || norm(vt) < 0.05 {
                continue;
            }
            let soil = if checked % 2 == 0 {
                hard()
            } else {
                cfg().soils["soft"]
            };
            let m = model(soil, 1e-3);
            let p = at_depth(&t, r, rng.range(-1.5, 1.5), d);
            check_partials(&m, &t, p, v, n, 1e-6);
            checked += 1;
            inside += usize::from(d > 0.0);
        }
        assert!(inside > 200, "{terrain}: too few submerged states");
    }
}

/// Wide smoothing (eps_v = eps_h = 5 cm): here the states do cross the gate
/// band |d| < few eps_h and the region of small |vn|, |vt|, which at 1e-3
/// would need steps so small that round-off dominates; with 5 cm the same
/// formulas are tested there with a 1e-6 step (truncation ~ (1e-6/0.05)^2).
#[test]
fn partials_match_finite_differences_across_the_gate_band() {
    let mut rng = Rng(0x0dd_ba11_5eed_0002);
    let t = scenario_terrain("slope_bank_15deg");
    let m = model(hard(), 0.05);
    let mut checked = 0;
    while checked < 400 {
        let r = rng.range(4.6, 11.8);
        let d = rng.range(-0.3, 0.3);
        let n = rng.unit();
        let v = [
            rng.range(-0.2, 0.2),
            rng.range(-0.2, 0.2),
            rng.range(-0.2, 0.2),
        ];
        let p = at_depth(&t, r, rng.range(-1.5, 1.5), d);
        check_partials(&m, &t, p, v, n, 1e-6);
        checked += 1;
    }
}

/// Through the C1-smoothed terrain the partials also hold right at a kink
/// (the trench edge at r = 5.0 and its foot at r = 5.4).
#[test]
fn partials_match_finite_differences_on_smoothed_kinks() {
    let t = scenario_terrain("trench_near_edge");
    let s = SmoothedTerrain::new(&t, 0.2);
    let m = model(hard(), 1e-3);
    let mut rng = Rng(0xfeed_0003);
    for r in [4.93, 4.99, 5.0, 5.02, 5.35, 5.4, 5.45] {
        let n = [0.6, 0.0, 0.8];
        let v = [0.4, 0.1, -0.5];
        let p = at_depth(&s, r, rng.range(-1.0, 1.0), 0.3);
        check_partials(&m, &s, p, v, n, 1e-6);
    }
}

#[test]
fn bucket_elements_cover_both_plates() {
    let shape = cfg().machine.bucket_shape;
    let b = DefaultBucketElements::new(&shape, 10).unwrap();
    assert_eq!(b.len(), 20);
    let total: f64 = b.elements().iter().map(|e| e.area).sum();
    let want = shape.width * (shape.bottom_length + shape.back_length);
    assert!((total - want).abs() < 1e-12, "{total} vs {want}");
    let centroid = [
        (shape.tip[0] + shape.heel[0]) / 3.0,
        (shape.tip[1] + shape.heel[1]) / 3.0,
    ];
    let plates = [(shape.tip, shape.heel), (shape.heel, [0.0, 0.0])];
    for (k, e) in b.elements().iter().enumerate() {
        let (a, c) = plates[k / 10];
        let seg = [c[0] - a[0], c[1] - a[1]];
        let rel = [e.centre[0] - a[0], e.centre[1] - a[1]];
        let len2 = seg[0] * seg[0] + seg[1] * seg[1];
        let s = (rel[0] * seg[0] + rel[1] * seg[1]) / len2;
        let off = (rel[0] * seg[1] - rel[1] * seg[0]) / len2.sqrt();
        assert!(off.abs() < 1e-12, "element {k} off its plate by {off}");
        let want_s = ((k % 10) as f64 + 0.5) / 10.0;
        assert!((s - want_s).abs() < 1e-12, "element {k} at s = {s}");
        // Unit, normal to the plate, pointing out of the bucket.
        let nn = e.normal;
        assert!(((nn[0] * nn[0] + nn[1] * nn[1]).sqrt() - 1.0).abs() < 1e-12);
        assert!((nn[0] * seg[0] + nn[1] * seg[1]).abs() < 1e-12);
        assert!(nn[0] * (e.centre[0] - centroid[0]) + nn[1] * (e.centre[1] - centroid[1]) > 0.0);
        assert_eq!(e.centre_3d(), [e.centre[0], 0.0, e.centre[1]]);
    }
    // The first element is next to the tip, the last next to the pin.
    assert!(b.elements()[0].centre[0] > 1.3);
    assert!(b.elements()[19].centre[0] < 0.1);
}

#[test]
fn bucket_elements_reject_bad_shapes() {
    let shape = cfg().machine.bucket_shape;
    assert_eq!(
        DefaultBucketElements::new(&shape, 0),
        Err(SoilError::InvalidParameter {
            what: "elements_per_plate"
        })
    );
    assert_eq!(
        BucketElements::<20>::new(&shape, 11),
        Err(SoilError::TooManyElements {
            requested: 22,
            capacity: 20
        })
    );
    assert!(BucketElements::<20>::new(&shape, 10).is_ok());
    let mut bad = shape;
    bad.width = f64::NAN;
    assert!(matches!(
        DefaultBucketElements::new(&bad, 10),
        Err(SoilError::InvalidShape { .. })
    ));
    let mut bad = shape;
    bad.heel = [0.725, 0.0]; // on the pin-tip line
    assert!(matches!(
        DefaultBucketElements::new(&bad, 10),
        Err(SoilError::InvalidShape { .. })
    ));
    let mut bad = shape;
    bad.bottom_length = 1.5;
    assert!(matches!(
        DefaultBucketElements::new(&bad, 10),
        Err(SoilError::InvalidShape { .. })
    ));
}

#[test]
fn wrench_sums_forces_and_moments() {
    let t = scenario_terrain("exp1_constraint_satisfaction");
    let m = model(hard(), 1e-3);
    let mut rng = Rng(0xabc_0004);
    let mut elems = Vec::new();
    for _ in 0..8 {
        elems.push(ElementState {
            position: at_depth(&t, rng.range(5.0, 8.0), 0.3, rng.range(-0.1, 0.6)),
            velocity: [
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ],
            normal: rng.unit(),
            area: 0.1,
        });
    }
    let a = [5.0, 1.0, 1.0];
    let b = [6.0, -0.5, 0.2];
    let wa = m.wrench(&t, &elems, a).unwrap();
    let wb = m.wrench(&t, &elems, b).unwrap();
    let mut f_sum = [0.0; 3];
    let mut m_a = [0.0; 3];
    for e in &elems {
        let f = m
            .force(&t, e.position, e.velocity, e.normal, e.area)
            .unwrap();
        let r = [
            e.position[0] - a[0],
            e.position[1] - a[1],
            e.position[2] - a[2],
        ];
        let mm = [
            r[1] * f[2] - r[2] * f[1],
            r[2] * f[0] - r[0] * f[2],
            r[0] * f[1] - r[1] * f[0],
        ];
        for i in 0..3 {
            f_sum[i] += f[i];
            m_a[i] += mm[i];
        }
    }
    assert!(norm(f_sum) > 1.0);
    // Moment transport: M_b = M_a + (a - b) x F.
    let ab = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let tr = [
        ab[1] * f_sum[2] - ab[2] * f_sum[1],
        ab[2] * f_sum[0] - ab[0] * f_sum[2],
        ab[0] * f_sum[1] - ab[1] * f_sum[0],
    ];
    for i in 0..3 {
        assert!((wa.force[i] - f_sum[i]).abs() < 1e-9 * norm(f_sum));
        assert!((wa.moment[i] - m_a[i]).abs() < 1e-9 * norm(m_a));
        assert!((wb.moment[i] - (m_a[i] + tr[i])).abs() < 1e-9 * norm(m_a));
    }
}
