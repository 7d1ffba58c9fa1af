//! Terrain profile: hand values on the scenario terrains, errors, lowering by
//! a cut, capacity, and the C1 kink smoothing.

use excavator_config::Config;
use planner_core::terrain::{
    area_between, DefaultTerrain, SmoothedTerrain, Surface, Terrain, TerrainError,
    SIMPLIFY_TOLERANCE, WALL_WIDTH,
};
use proptest::prelude::*;

fn scenario_terrain(name: &str) -> DefaultTerrain {
    let cfg = Config::load_default().expect("config loads");
    let sc = cfg.scenario(name).expect("scenario loads");
    DefaultTerrain::new(&sc.params.terrain).expect("scenario terrain is valid")
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// Strictly increasing, finite, within capacity.
fn valid<const P: usize>(t: &Terrain<P>) -> bool {
    let p = t.points();
    p.len() >= 2
        && p.len() <= P
        && p.iter().flatten().all(|x| x.is_finite())
        && p.windows(2).all(|w| w[1][0] > w[0][0])
}

#[test]
fn flat_terrain() {
    let t = scenario_terrain("exp1_constraint_satisfaction");
    assert_eq!(t.points(), &[[3.0, 0.0], [12.0, 0.0]]);
    for r in [0.0, 3.0, 7.3, 12.0, 30.0] {
        assert_eq!(t.height(r), 0.0);
        assert_eq!(t.slope(r), 0.0);
        assert_eq!(t.normal(r), [-0.0, 1.0]);
    }
    assert_eq!(t.depth(7.0, -0.4), 0.4);
}

#[test]
fn bank_of_15_degrees() {
    // [[3, 0], [4.5, 0], [12, 2.0096]]: slope 2.0096 / 7.5 = tan(15 deg) to 2e-6.
    let t = scenario_terrain("slope_bank_15deg");
    let m = 2.0096 / 7.5;
    assert!(close(m, 15f64.to_radians().tan(), 3e-6));
    assert!(close(t.height(8.0), 2.0096 * 3.5 / 7.5, 1e-12)); // 0.937813...
    assert!(close(t.height(8.0), 0.9378133333333, 1e-12));
    assert!(close(t.slope(8.0), m, 1e-15));
    let n = t.normal(8.0);
    let a = 15f64.to_radians();
    assert!(
        close(n[0], -a.sin(), 3e-6) && close(n[1], a.cos(), 3e-6),
        "{n:?}"
    );
    // Kink convention: the segment on the left.
    assert_eq!(t.slope(4.5), 0.0);
    assert!(close(t.slope(4.5 + 1e-9), m, 1e-15));
    assert!(close(t.slope(12.0), m, 1e-15));
    // Constant extrapolation, slope 0 and normal up outside the points.
    assert_eq!(t.height(15.0), 2.0096);
    assert_eq!(t.slope(12.0 + 1e-9), 0.0);
    assert_eq!(t.normal(20.0), [-0.0, 1.0]);
    assert_eq!(t.height(1.0), 0.0);
    // Depth sign: positive below the surface.
    assert!(close(t.depth(8.0, 0.5), 0.4378133333333, 1e-12));
    assert!(t.depth(8.0, 1.5) < 0.0);
}

#[test]
fn trench_wall() {
    // [[3, 0], [5, 0], [5.4, -1.5], [12, -1.5]]: wall slope -1.5 / 0.4 = -3.75.
    let t = scenario_terrain("trench_near_edge");
    assert!(close(t.height(5.2), -0.75, 1e-12));
    assert!(close(t.height(5.1), -0.375, 1e-12));
    assert!(close(t.slope(5.2), -3.75, 1e-14));
    let n = t.normal(5.2);
    let l = (1.0f64 + 3.75 * 3.75).sqrt(); // 3.881043...
    assert!(close(n[0], 3.75 / l, 1e-15) && close(n[1], 1.0 / l, 1e-15));
    assert!(close(n[0], 0.9662349, 1e-7) && close(n[1], 0.2576626, 1e-7));
    assert_eq!(t.slope(5.0), 0.0); // edge: left segment (flat)
    assert!(close(t.slope(5.4), -3.75, 1e-14)); // foot: left segment (the wall)
    assert_eq!(t.slope(6.0), 0.0);
    assert_eq!(t.height(40.0), -1.5);
    assert_eq!(t.depth(6.0, -2.0), 0.5);
    assert_eq!(t.depth(6.0, 0.0), -1.5);
}

#[test]
fn construction_errors() {
    use TerrainError::*;
    assert_eq!(DefaultTerrain::new(&[]), Err(TooFewPoints));
    assert_eq!(DefaultTerrain::new(&[[1.0, 2.0]]), Err(TooFewPoints));
    assert_eq!(
        DefaultTerrain::new(&[[0.0, 0.0], [1.0, f64::NAN]]),
        Err(NonFinite { index: 1 })
    );
    assert_eq!(
        DefaultTerrain::new(&[[f64::NEG_INFINITY, 0.0], [1.0, 0.0]]),
        Err(NonFinite { index: 0 })
    );
    assert_eq!(
        DefaultTerrain::new(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]),
        Err(NotIncreasing { index: 2 })
    );
    assert_eq!(
        DefaultTerrain::new(&[[0.0, 0.0], [-1.0, 0.0]]),
        Err(NotIncreasing { index: 1 })
    );
    let many: Vec<[f64; 2]> = (0..65).map(|i| [i as f64, 0.0]).collect();
    assert_eq!(
        DefaultTerrain::new(&many),
        Err(TooManyPoints { capacity: 64 })
    );
    assert!(DefaultTerrain::new(&many[..64]).is_ok());
    assert_eq!(
        Terrain::<3>::new(&many[..4]),
        Err(TooManyPoints { capacity: 3 })
    );
}

#[test]
fn lower_with_a_cut_crossing_the_surface() {
    // Flat ground z = 0 on [0, 10]; a V-shaped cut from (2, 0.5) down to
    // (4, -1) and up to (6, 0.5). It crosses z = 0 at r = 2 + 2 (0.5 / 1.5)
    // = 8/3 and r = 4 + 2 (1 / 1.5) = 16/3: the removed cross-section is the
    // triangle of base 16/3 - 8/3 = 8/3 and depth 1, area 4/3 m^2.
    let mut t = DefaultTerrain::new(&[[0.0, 0.0], [10.0, 0.0]]).unwrap();
    let before = t;
    let area = t.lower(&[[2.0, 0.5], [4.0, -1.0], [6.0, 0.5]]).unwrap();
    assert!(close(area, 4.0 / 3.0, 1e-12), "area {area}");
    assert!(close(area_between(&before, &t), area, 1e-15));
    let want = [
        [0.0, 0.0],
        [8.0 / 3.0, 0.0],
        [4.0, -1.0],
        [16.0 / 3.0, 0.0],
        [10.0, 0.0],
    ];
    assert_eq!(t.points().len(), want.len(), "{:?}", t.points());
    for (p, w) in t.points().iter().zip(&want) {
        assert!(
            close(p[0], w[0], 1e-12) && close(p[1], w[1], 1e-12),
            "{p:?} vs {w:?}"
        );
    }
    assert!(close(t.height(3.0), -0.25, 1e-12));
    assert_eq!(t.height(1.0), 0.0);
    assert_eq!(t.height(7.0), 0.0);
    // A cut entirely above the ground changes nothing.
    let again = t;
    assert_eq!(t.lower(&[[1.0, 0.2], [9.0, 0.1]]).unwrap(), 0.0);
    assert_eq!(t, again);
}

#[test]
fn lower_with_a_cut_beginning_below_the_surface() {
    // A flat-bottomed cut 0.5 m deep over [2, 4]: walls of width WALL_WIDTH
    // join it to the ground, each removing a triangle 0.5 * WALL_WIDTH * 0.5.
    let mut t = DefaultTerrain::new(&[[0.0, 0.0], [10.0, 0.0]]).unwrap();
    let area = t.lower(&[[2.0, -0.5], [4.0, -0.5]]).unwrap();
    assert!(close(area, 1.0 + 0.5 * WALL_WIDTH, 1e-12), "area {area}");
    let want = [
        [0.0, 0.0],
        [2.0 - WALL_WIDTH, 0.0],
        [2.0, -0.5],
        [4.0, -0.5],
        [4.0 + WALL_WIDTH, 0.0],
        [10.0, 0.0],
    ];
    assert_eq!(t.points(), &want);
}

#[test]
fn lower_on_the_scenario_terrains_matches_min_of_old_and_cut() {
    for name in ["slope_bank_15deg", "trench_near_edge"] {
        let old = scenario_terrain(name);
        let cut = [
            [4.0, 0.3],
            [5.2, -1.0],
            [6.5, -2.0],
            [8.0, -1.2],
            [9.0, 2.5],
        ];
        let cut_t = DefaultTerrain::new(&cut).unwrap();
        let mut t = old;
        let area = t.lower(&cut).unwrap();
        assert!(valid(&t));
        for k in 0..=2000 {
            let r = 2.0 + 12.0 * k as f64 / 2000.0;
            let want = if (4.0..=9.0).contains(&r) {
                old.height(r).min(cut_t.height(r))
            } else {
                old.height(r)
            };
            assert!(close(t.height(r), want, 1e-12), "{name}: r = {r}");
        }
        // Trapezoid integration on a fine grid agrees with the exact area.
        let n = 200_000;
        let h = 8.0 / n as f64;
        let num: f64 = (0..n)
            .map(|k| {
                let r = 3.0 + (k as f64 + 0.5) * h;
                (old.height(r) - t.height(r)) * h
            })
            .sum();
        assert!(
            area > 0.5 && close(area, num, 1e-6),
            "{name}: {area} vs {num}"
        );
    }
}

#[test]
fn lower_rejects_bad_cuts_and_keeps_the_terrain() {
    use TerrainError::*;
    let mut t = scenario_terrain("trench_near_edge");
    let before = t;
    assert_eq!(t.lower(&[]), Err(TooFewPoints));
    assert_eq!(t.lower(&[[5.0, -1.0]]), Err(TooFewPoints));
    assert_eq!(
        t.lower(&[[5.0, -1.0], [6.0, f64::NAN]]),
        Err(NonFinite { index: 1 })
    );
    assert_eq!(
        t.lower(&[[5.0, -1.0], [6.0, -2.0], [6.0, -2.5]]),
        Err(NotIncreasing { index: 2 })
    );
    // Finite but overflowing arithmetic: a typed error, the terrain kept.
    assert_eq!(
        t.lower(&[[-1e308, -1e308], [1e308, 1e308]]),
        Err(NonFinite { index: usize::MAX })
    );
    assert_eq!(
        t.lower(&[[4.0, -1e308], [6.0, 1e308]]),
        Err(NonFinite { index: usize::MAX })
    );
    assert_eq!(t, before);
}

#[test]
fn repeated_lowering_stays_within_capacity() {
    // 40 passes deepening the same trench: the breakpoints do not pile up,
    // since the old ones become collinear and are merged.
    let mut t = scenario_terrain("exp1_constraint_satisfaction");
    let mut total = 0.0;
    for k in 1..=40 {
        let z = -0.05 * k as f64;
        let cut = [[5.0, 0.1], [5.5, z], [7.0, z], [7.5, 0.1]];
        total += t.lower(&cut).unwrap();
        assert!(valid(&t));
        assert!(t.points().len() <= 8, "pass {k}: {:?}", t.points());
    }
    // Final trench: depth 2 m, bottom [5.5, 7], walls to the crossing points.
    assert!(close(t.height(6.0), -2.0, 1e-12));
    let final_area = area_between(&scenario_terrain("exp1_constraint_satisfaction"), &t);
    assert!(close(total, final_area, 1e-9), "{total} vs {final_area}");

    // A small capacity: a finely sampled V-shaped cut with wiggles of
    // 0.4 mm (< SIMPLIFY_TOLERANCE) at every other point is merged to fit ...
    let mut small = Terrain::<6>::new(&[[0.0, 0.0], [10.0, 0.0]]).unwrap();
    let wiggly: Vec<[f64; 2]> = (0..=20)
        .map(|i| {
            let r = 2.0 + 0.3 * i as f64;
            let wiggle = if i % 2 == 0 { 0.0 } else { 4e-4 };
            [r, -0.3 + 0.12 * (r - 5.0).abs() + wiggle]
        })
        .collect();
    let curve = DefaultTerrain::new(&wiggly).unwrap();
    assert!(small.lower(&wiggly).is_ok());
    assert!(valid(&small));
    // ... and the merged surface stays within the tolerance of the exact
    // min(ground, cut) (each merge drops a point within 1 mm of its chord).
    let mut worst = 0.0f64;
    for k in 0..=1000 {
        let r = 2.0 + 6.0 * k as f64 / 1000.0;
        worst = worst.max((small.height(r) - curve.height(r).min(0.0)).abs());
    }
    assert!(
        worst <= SIMPLIFY_TOLERANCE,
        "simplified surface off by {worst}"
    );
    assert!(worst > 0.0, "nothing was merged");
    // A zig-zag of 5 cm cannot be merged within 1 mm: typed error, unchanged.
    let mut small = Terrain::<6>::new(&[[0.0, 0.0], [10.0, 0.0]]).unwrap();
    let before = small;
    let zigzag: Vec<[f64; 2]> = (0..=20)
        .map(|i| [2.0 + 0.3 * i as f64, if i % 2 == 0 { -0.5 } else { -0.55 }])
        .collect();
    assert_eq!(
        small.lower(&zigzag),
        Err(TerrainError::TooManyPoints { capacity: 6 })
    );
    assert_eq!(small, before);
    assert_eq!(SIMPLIFY_TOLERANCE, 1e-3);
}

/// `height_slope` finds the segment once; it must give `height` and
/// `slope` bit for bit: at the ends, on every breakpoint, just beside it,
/// outside the profile and for NaN (the soil forces depend on it).
#[test]
fn height_slope_is_height_and_slope_bit_for_bit() {
    let cfg = Config::load_default().expect("config loads");
    let bits = |(a, b): (f64, f64)| (a.to_bits(), b.to_bits());
    for path in cfg.scenario_paths().expect("scenarios listed") {
        let name = path.file_stem().and_then(|n| n.to_str()).expect("name");
        let t = scenario_terrain(name);
        let mut rs = vec![f64::NEG_INFINITY, -1e9, f64::INFINITY, 1e9];
        for p in t.points() {
            rs.extend([p[0], p[0] - 1e-12, p[0] + 1e-12, p[0] + 0.137]);
        }
        rs.extend((0..=200).map(|k| -1.0 + 0.1 * k as f64));
        for r in rs {
            let separate = (t.height(r), t.slope(r));
            assert_eq!(bits(t.height_slope(r)), bits(separate), "{name} r = {r}");
            assert_eq!(
                bits(t.smooth_height(r, 0.0)),
                bits(separate),
                "{name} r = {r}"
            );
        }
        let (h, s) = t.height_slope(f64::NAN);
        assert!(h.is_nan() && s.is_nan());
        let (h, s) = t.smooth_height(f64::NAN, 0.2);
        assert!(h.is_nan() && s.is_nan());
    }
}

#[test]
fn smooth_height_is_exact_away_from_kinks_and_c1_across_them() {
    let t = scenario_terrain("trench_near_edge");
    let width = 0.2; // w = 0.1 at every kink (the wall segment is 0.4 long)
    for r in [
        1.0, 2.85, 3.2, 4.0, 4.89, 5.2, 5.29, 5.51, 7.0, 11.0, 12.2, 20.0,
    ] {
        assert_eq!(
            t.smooth_height(r, width),
            (t.height(r), t.slope(r)),
            "r = {r}"
        );
    }
    // Hand values at the trench edge (r = 5, m_L = 0, m_R = -3.75):
    // q(5) = 0 + (m_R - m_L) w^2 / (4 w) = -3.75 * 0.1 / 4 = -0.09375,
    // q'(5) = (m_L + m_R) / 2 = -1.875.
    let (h, s) = t.smooth_height(5.0, width);
    assert!(
        close(h, -0.09375, 1e-12) && close(s, -1.875, 1e-12),
        "{h} {s}"
    );
    // At the foot (r = 5.4, m_L = -3.75, m_R = 0): q = -1.5 + 3.75 * 0.1 / 4.
    let (h, s) = t.smooth_height(5.4, width);
    assert!(close(h, -1.5 + 0.09375, 1e-12) && close(s, -1.875, 1e-12));
    // C1: the slope is the derivative of the height everywhere, and neither
    // jumps at the blend ends or at the kinks.
    let dr = 1e-7;
    for k in 0..=4000 {
        let r = 4.7 + 1.0 * k as f64 / 4000.0;
        let (h0, s0) = t.smooth_height(r, width);
        let (hp, sp) = t.smooth_height(r + dr, width);
        let (hm, sm) = t.smooth_height(r - dr, width);
        assert!(close((hp - hm) / (2.0 * dr), s0, 1e-6), "slope at {r}");
        assert!(
            close(hp, h0, 4.0 * dr) && close(hm, h0, 4.0 * dr),
            "height jump at {r}"
        );
        // |q''| = |m_R - m_L| / (2 w) = 18.75, so the slope moves by <= 18.75 dr.
        assert!(
            close(sp, s0, 20.0 * dr) && close(sm, s0, 20.0 * dr),
            "slope jump at {r}"
        );
    }
    // The raw terrain is not C1 there (so the test above means something).
    assert!((t.slope(5.0 + 1e-9) - t.slope(5.0)).abs() > 3.0);
    // No smoothing for width <= 0 or NaN.
    assert_eq!(t.smooth_height(5.0, 0.0), (0.0, 0.0));
    assert_eq!(t.smooth_height(5.0, f64::NAN), (0.0, 0.0));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Arbitrary point lists: a typed error or a valid profile, never a panic.
    #[test]
    fn construction_never_panics(pts in prop::collection::vec(prop::array::uniform2(any::<f64>()), 0..70)) {
        match DefaultTerrain::new(&pts) {
            Ok(t) => {
                prop_assert!(valid(&t));
                let h = t.height(pts[0][0]);
                prop_assert!(h.is_finite());
            }
            Err(_) => prop_assert!(
                pts.len() < 2 || pts.len() > 64
                    || pts.iter().flatten().any(|x| !x.is_finite())
                    || pts.windows(2).any(|w| w[1][0] <= w[0][0])
            ),
        }
    }

    /// Random cuts, valid or not: the result is valid, never above the old
    /// surface, equal to min(old, cut) inside and unchanged outside (away
    /// from the walls), the area is non-negative; or a typed error and the
    /// terrain is unchanged.
    #[test]
    fn lowering_never_panics_and_only_removes(
        cut in prop::collection::vec((0.05f64..3.0, -3.0f64..2.0), 2..8),
        start in 0.0f64..10.0,
        nan_at in prop::option::of(0usize..8),
        probe in prop::collection::vec(0.0f64..20.0, 30),
    ) {
        let old = scenario_terrain("slope_bank_15deg");
        let mut pts = Vec::new();
        let mut r = start;
        for (dr, z) in &cut {
            pts.push([r, *z]);
            r += dr;
        }
        if let Some(k) = nan_at {
            if k < pts.len() {
                pts[k][1] = f64::NAN;
            }
        }
        let mut t = old;
        match t.lower(&pts) {
            Ok(area) => {
                prop_assert!(valid(&t));
                prop_assert!(area >= -1e-12);
                let c = DefaultTerrain::new(&pts).unwrap();
                let (lo, hi) = (pts[0][0], pts[pts.len() - 1][0]);
                for &r in &probe {
                    let h = t.height(r);
                    prop_assert!(h <= old.height(r) + 1e-9);
                    if r > lo + WALL_WIDTH && r < hi - WALL_WIDTH {
                        prop_assert!((h - old.height(r).min(c.height(r))).abs() < 1e-9);
                    } else if r < lo - WALL_WIDTH || r > hi + WALL_WIDTH {
                        prop_assert!((h - old.height(r)).abs() < 1e-9);
                    }
                }
            }
            Err(e) => {
                prop_assert_eq!(t, old);
                prop_assert!(matches!(e, TerrainError::NonFinite { .. }), "{:?}", e);
            }
        }
    }
}

#[test]
fn max_height_is_exact_on_the_profile_and_bounds_the_smoothed_view() {
    for name in ["exp3_hard_soil", "slope_bank_15deg", "trench_near_edge"] {
        let t = scenario_terrain(name);
        let smoothed = SmoothedTerrain::new(&t, 0.5);
        let mut k = 0u64;
        for lo_i in 0..60 {
            for len_i in 0..12 {
                let lo = -1.0 + 0.25 * lo_i as f64;
                let hi = lo + 0.2 * len_i as f64;
                // Sampled maxima: the raw one is attained (at an end or a
                // breakpoint), the smoothed one is bounded.
                let n = 400;
                let r = |i: usize| lo + (hi - lo) * i as f64 / n as f64;
                let raw = (0..=n)
                    .map(|i| t.height(r(i)))
                    .fold(f64::NEG_INFINITY, f64::max);
                let raw = t
                    .points()
                    .iter()
                    .filter(|p| p[0] > lo && p[0] < hi)
                    .fold(raw, |m, p| m.max(p[1]));
                assert_eq!(t.max_height(lo, hi), raw, "{name} [{lo}, {hi}]");
                let bound = smoothed.max_height(lo, hi);
                for i in 0..=n {
                    let h = smoothed.height_slope(r(i)).0;
                    assert!(h <= bound + 1e-12, "{name} r = {}: {h} > {bound}", r(i));
                }
                k += 1;
            }
        }
        assert_eq!(k, 720);
        // An empty or NaN range has no bound.
        assert_eq!(t.max_height(2.0, 1.0), f64::INFINITY);
        assert_eq!(t.max_height(f64::NAN, 1.0), f64::INFINITY);
    }
}

/// Largest `|a(r) - b(r)|` over the breakpoints of both: exact for two
/// piecewise-linear profiles.
fn distance<const A: usize, const B: usize>(a: &Terrain<A>, b: &Terrain<B>) -> f64 {
    a.points()
        .iter()
        .chain(b.points())
        .map(|p| (a.height(p[0]) - b.height(p[0])).abs())
        .fold(0.0, f64::max)
}

#[test]
fn simplify_thins_a_dug_pit_to_the_budget_within_the_tolerance() {
    // A pit floor in 5 cm bins with 2 mm of scatter, as a measured cut leaves it.
    let mut pts = vec![[3.0, 0.0]];
    for i in 0..=60 {
        let r = 5.0 + 0.05 * i as f64;
        let scatter = if i % 3 == 0 {
            2e-3
        } else {
            -1e-3 * (i % 2) as f64
        };
        pts.push([r, -0.8 + 0.2 * ((r - 6.5) / 1.5).powi(2) + scatter]);
    }
    pts.push([12.0, 0.0]);
    let fine = Terrain::<128>::new(&pts).unwrap();
    let mut t = fine;
    let moved = t.simplify(32, 0.01).unwrap();
    assert!(valid(&t));
    assert!(t.points().len() <= 32, "{} points", t.points().len());
    // The ends stay; every kept point is one of the original ones.
    assert_eq!(t.points()[0], fine.points()[0]);
    assert_eq!(t.points().last(), fine.points().last());
    assert!(t.points().iter().all(|p| fine.points().contains(p)));
    // The returned move is the measured one, within the tolerance.
    let d = distance(&fine, &t);
    assert!((moved - d).abs() <= 1e-12, "returned {moved}, measured {d}");
    assert!(moved > 0.0 && moved <= 0.01, "{moved}");
    // Already within the budget: unchanged, nothing moved.
    let mut same = fine;
    assert_eq!(same.simplify(128, 0.0), Ok(0.0));
    assert_eq!(same, fine);
}

#[test]
fn simplify_refuses_what_it_cannot_do_and_leaves_the_profile_unchanged() {
    use TerrainError::*;
    // A zig-zag of 5 cm cannot lose a point within 1 cm.
    let zigzag: Vec<[f64; 2]> = (0..=20)
        .map(|i| [2.0 + 0.3 * i as f64, if i % 2 == 0 { -0.5 } else { -0.55 }])
        .collect();
    let before = DefaultTerrain::new(&zigzag).unwrap();
    let mut t = before;
    assert_eq!(t.simplify(10, 0.01), Err(TooManyPoints { capacity: 10 }));
    assert_eq!(t, before);
    assert_eq!(t.simplify(1, 1.0), Err(TooFewPoints));
    for bad in [-1e-3, f64::NAN, f64::INFINITY] {
        assert_eq!(t.simplify(10, bad), Err(InvalidTolerance), "{bad}");
    }
    assert_eq!(t, before);
    // Down to the two ends when the tolerance allows it.
    assert!(t.simplify(2, 1.0).is_ok());
    assert_eq!(t.points(), &[zigzag[0], zigzag[20]]);
}

#[test]
fn lower_thinned_keeps_a_pit_dug_cycle_after_cycle_within_the_capacity() {
    use TerrainError::*;
    // Cuts in 5 cm bins with up to 6 mm of scatter, each 0.15 m deeper
    // than the last, their centres wandering by +-0.5 m as the bites do.
    let cut = |k: usize| -> Vec<[f64; 2]> {
        let centre = 6.5 + 0.5 * (1.3 * k as f64).sin();
        (0..=48)
            .map(|i| {
                let r = centre - 1.2 + 0.05 * i as f64;
                let scatter = 2e-3 * ((i * 7 + k * 3) % 4) as f64;
                let depth = 0.15 * (k + 1) as f64 * (1.0 - ((r - centre) / 1.3).powi(2));
                [r, -depth + scatter]
            })
            .collect()
    };
    let ground = scenario_terrain("exp3_soft_soil");
    let (mut plain, mut thinned) = (ground, ground);
    let mut plain_full_at = None;
    let mut most_thinned = 0.0f64;
    for k in 0..12 {
        let before = thinned;
        let l = thinned.lower_thinned::<256>(&cut(k), 0.01).unwrap();
        assert!(valid(&thinned), "cycle {k}");
        assert!(l.thinned_by <= 0.01, "cycle {k}: {}", l.thinned_by);
        most_thinned = most_thinned.max(l.thinned_by);
        assert!(close(l.area, area_between(&before, &thinned), 1e-12));
        // Against the exact min(before, cut) in a profile wide enough to hold it.
        let mut exact = Terrain::<256>::new(before.points()).unwrap();
        exact.lower(&cut(k)).unwrap();
        assert!(
            close(distance(&exact, &thinned), l.thinned_by, 1e-12),
            "cycle {k}"
        );
        if plain_full_at.is_none() && plain.lower(&cut(k)).is_err() {
            plain_full_at = Some(k);
        }
    }
    // `lower` alone runs out of capacity on the same cuts; that is the point.
    assert!(plain_full_at.is_some(), "the cuts never filled the profile");
    assert!(most_thinned > 0.0, "never thinned");
    // The last cut's deepest bin is the bottom of the pit, within the tolerance.
    let bottom = cut(11).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let lowest = thinned
        .points()
        .iter()
        .map(|p| p[1])
        .fold(f64::INFINITY, f64::min);
    assert!(close(lowest, bottom, 0.01), "{lowest} vs {bottom}");

    // Errors leave the profile unchanged.
    let before = thinned;
    for bad in [-1.0, f64::NAN] {
        assert_eq!(
            thinned.lower_thinned::<256>(&cut(0), bad),
            Err(InvalidTolerance)
        );
    }
    assert_eq!(
        thinned.lower_thinned::<256>(&[[5.0, -1.0]], 0.01),
        Err(TooFewPoints)
    );
    // A zig-zag of 5 cm cannot be thinned to 64 points within 1 cm ...
    let zigzag: Vec<[f64; 2]> = (0..=100)
        .map(|i| [4.0 + 0.05 * i as f64, if i % 2 == 0 { -2.5 } else { -2.55 }])
        .collect();
    assert_eq!(
        thinned.lower_thinned::<256>(&zigzag, 0.01),
        Err(TooManyPoints { capacity: 64 })
    );
    // ... and its 101 points do not fit 100 before thinning.
    assert_eq!(
        thinned.lower_thinned::<100>(&zigzag, 1.0),
        Err(TooManyPoints { capacity: 100 })
    );
    assert_eq!(thinned, before);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Random profiles and budgets: within the budget and the tolerance,
    /// a subset of the points with the same ends, the move reported as
    /// measured; or `TooManyPoints` and unchanged.
    #[test]
    fn simplify_keeps_its_promises(
        steps in prop::collection::vec((0.01f64..0.5, -0.3f64..0.3), 2..120),
        budget in 2usize..60,
        tolerance in 0.0f64..0.2,
    ) {
        let mut pts = Vec::new();
        let (mut r, mut z) = (2.0, 0.0);
        for (dr, dz) in &steps {
            pts.push([r, z]);
            r += dr;
            z += dz;
        }
        let fine = Terrain::<128>::new(&pts).unwrap();
        let mut t = fine;
        match t.simplify(budget, tolerance) {
            Ok(moved) => {
                prop_assert!(valid(&t));
                prop_assert!(t.points().len() <= budget);
                prop_assert_eq!(t.points()[0], pts[0]);
                prop_assert_eq!(t.points().last(), pts.last());
                prop_assert!(t.points().iter().all(|p| pts.contains(p)));
                prop_assert!(moved <= tolerance);
                prop_assert!((moved - distance(&fine, &t)).abs() <= 1e-12);
            }
            Err(e) => {
                prop_assert_eq!(e, TerrainError::TooManyPoints { capacity: budget });
                prop_assert_eq!(t, fine);
            }
        }
    }
}
