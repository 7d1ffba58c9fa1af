//! Garbage in: typed errors or a verdict, never a panic, never a NaN out.

use planner_core::qp::{solve, QpError, QpProblem, QpSettings, QpStatus, QpWorkspace, WarmStart};
use proptest::prelude::*;

const N: usize = 8;
const M: usize = 12;
type Problem = QpProblem<N, M>;

/// Any f64 a broken caller could pass, weighted towards trouble.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -10.0..10.0f64,
        1 => Just(0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop_oneof![Just(1e300), Just(-1e300), Just(1e-300), Just(1e19), Just(-1e21)],
        1 => any::<f64>(),
    ]
}

fn problem() -> impl Strategy<Value = Problem> {
    (
        0..=N + 2,
        0..=M + 2,
        proptest::collection::vec(wild(), N * N),
        proptest::collection::vec(wild(), N * M),
        proptest::collection::vec(wild(), N * 3),
        proptest::collection::vec(wild(), M * 3),
    )
        .prop_map(|(n, m, h, a, xv, rv)| {
            let mut p = Problem::zeroed();
            p.reset(n, m);
            for i in 0..N {
                for j in 0..N {
                    p.hessian[i][j] = h[i * N + j];
                }
                p.gradient[i] = xv[i];
                p.x_lower[i] = xv[N + i];
                p.x_upper[i] = xv[2 * N + i];
            }
            for i in 0..M {
                for j in 0..N {
                    p.rows[i][j] = a[i * N + j];
                }
                p.row_lower[i] = rv[i];
                p.row_upper[i] = rv[M + i];
                p.row_penalty[i] = rv[2 * M + i];
            }
            p
        })
}

/// Finite numbers of any magnitude.
fn extreme() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -10.0..10.0f64,
        1 => Just(0.0),
        1 => prop_oneof![Just(1e300), Just(-1e300), Just(1e-300), Just(1e19), Just(-1e21), Just(1e150)],
        1 => any::<f64>().prop_filter("finite", |v| v.is_finite()),
    ]
}

/// Valid but extreme data: PSD Hessian `B'B`, ordered bounds (some infinite,
/// some pinned), non-negative penalties, wild magnitudes everywhere else.
fn extreme_problem() -> impl Strategy<Value = Problem> {
    (
        1..=N,
        0..=M,
        proptest::collection::vec(
            prop_oneof![4 => -3.0..3.0f64, 1 => Just(0.0), 1 => Just(1e8)],
            N * N,
        ),
        proptest::collection::vec(extreme(), N * M),
        proptest::collection::vec(extreme(), N * 3),
        proptest::collection::vec(extreme(), M * 3),
        proptest::collection::vec(0..6u8, N + M),
    )
        .prop_map(|(n, m, b, a, xv, rv, kinds)| {
            let mut p = Problem::zeroed();
            p.reset(n, m);
            for i in 0..n {
                for j in 0..n {
                    p.hessian[i][j] = (0..n).map(|k| b[k * N + i] * b[k * N + j]).sum();
                }
                p.gradient[i] = xv[i];
                let (lo, hi) = (xv[N + i].min(xv[2 * N + i]), xv[N + i].max(xv[2 * N + i]));
                let (lo, hi) = match kinds[i] {
                    0 => (f64::NEG_INFINITY, f64::INFINITY),
                    1 => (lo, lo),
                    2 => (f64::NEG_INFINITY, hi),
                    _ => (lo, hi),
                };
                p.x_lower[i] = lo;
                p.x_upper[i] = hi;
            }
            for i in 0..m {
                for j in 0..n {
                    p.rows[i][j] = a[i * N + j];
                }
                let (lo, hi) = (rv[i].min(rv[M + i]), rv[i].max(rv[M + i]));
                let (lo, hi) = match kinds[N + i] {
                    0 => (f64::NEG_INFINITY, hi),
                    1 => (lo, lo),
                    2 => (lo, f64::INFINITY),
                    _ => (lo, hi),
                };
                p.row_lower[i] = lo;
                p.row_upper[i] = hi;
                p.row_penalty[i] = if kinds[N + i] % 2 == 0 {
                    rv[2 * M + i].abs()
                } else {
                    0.0
                };
            }
            p
        })
}

/// Sane data except for one corrupted entry.
fn sane(n: usize, m: usize, seed: u64) -> Problem {
    let mut p = Problem::zeroed();
    p.reset(n, m);
    let mut s = seed | 1;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for i in 0..n {
        for j in 0..n {
            p.hessian[i][j] = if i == j { 1.0 } else { 0.0 };
        }
        p.gradient[i] = r();
        p.x_lower[i] = -1.0;
        p.x_upper[i] = 1.0;
    }
    for i in 0..m {
        for j in 0..n {
            p.rows[i][j] = r();
        }
        p.row_lower[i] = -1.0;
        p.row_upper[i] = 1.0;
        p.row_penalty[i] = if i % 2 == 0 { 1.0 } else { 0.0 };
    }
    p
}

fn check_outcome(
    p: &Problem,
    ws: &QpWorkspace<N, M>,
    r: &Result<planner_core::qp::QpSolution, QpError>,
) {
    if let Ok(s) = r {
        assert!(s.iterations <= QpSettings::default().max_iterations);
        match s.status {
            QpStatus::PrimalInfeasible | QpStatus::DualInfeasible => {}
            _ => {
                assert!(s.objective.is_finite(), "{s:?}");
                assert!(s.max_violation.is_finite(), "{s:?}");
                assert!(ws.x().iter().all(|v| v.is_finite()));
                assert!(ws.row_multipliers().iter().all(|v| v.is_finite()));
                assert_eq!(ws.x().len(), p.n);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    /// Arbitrary data: a typed error or a verdict, never a panic.
    #[test]
    fn wild_data_never_panics(p in problem(), warm in any::<bool>()) {
        let mut ws = Box::new(QpWorkspace::<N, M>::new());
        let ws_mode = if warm { WarmStart::FromWorkspace } else { WarmStart::Cold };
        let r = solve(&p, &mut ws, &QpSettings::default(), ws_mode);
        check_outcome(&p, &ws, &r);
        if p.n > N || p.m > M {
            prop_assert!(matches!(r, Err(QpError::DimensionTooLarge { .. })), "{r:?}");
        }
        // A second, warm solve of the same data is just as safe.
        let r2 = solve(&p, &mut ws, &QpSettings::default(), WarmStart::FromWorkspace);
        check_outcome(&p, &ws, &r2);
    }

    /// Valid data of any magnitude reaches the interior point: a verdict
    /// or a typed error, never a panic or a NaN in the output.
    #[test]
    fn extreme_valid_data_never_panics(p in extreme_problem()) {
        let mut ws = Box::new(QpWorkspace::<N, M>::new());
        let r = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold);
        check_outcome(&p, &ws, &r);
        let r2 = solve(&p, &mut ws, &QpSettings::default(), WarmStart::FromWorkspace);
        check_outcome(&p, &ws, &r2);
        // Nothing the garbage left in the workspace leaks into the next solve.
        let good = sane(6, 9, 11);
        let after = solve(&good, &mut ws, &QpSettings::default(), WarmStart::Cold);
        let mut fresh = Box::new(QpWorkspace::<N, M>::new());
        let clean = solve(&good, &mut fresh, &QpSettings::default(), WarmStart::Cold);
        prop_assert_eq!(after, clean);
        prop_assert_eq!(ws.x(), fresh.x());
    }

    /// One NaN in a field that is read: exactly `NonFinite` naming it.
    #[test]
    fn one_nan_is_named(n in 1..=N, m in 1..=M, seed in any::<u64>(), field in 0..7usize, pick in any::<usize>()) {
        let mut p = sane(n, m, seed);
        let (i, j) = (pick % n, (pick / 7) % n);
        let r = pick % m;
        let (what, index) = match field {
            0 => { p.hessian[i][j] = f64::NAN; ("hessian", i * n + j) }
            1 => { p.gradient[i] = f64::NAN; ("gradient", i) }
            2 => { p.rows[r][j] = f64::INFINITY; ("rows", r * n + j) }
            3 => { p.row_lower[r] = f64::NAN; ("row_lower", r) }
            4 => { p.row_upper[r] = f64::NAN; ("row_upper", r) }
            5 => { p.row_penalty[r] = f64::NAN; ("row_penalty", r) }
            _ => { p.x_upper[i] = f64::NAN; ("x_upper", i) }
        };
        let mut ws = Box::new(QpWorkspace::<N, M>::new());
        let got = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold);
        prop_assert_eq!(got, Err(QpError::NonFinite { what, index }));
    }

    /// Inverted bounds, negative penalties and an indefinite Hessian give
    /// their own errors; the same data without the fault solves.
    #[test]
    fn structural_faults_are_typed(n in 1..=N, m in 1..=M, seed in any::<u64>(), fault in 0..4usize, pick in any::<usize>()) {
        let mut p = sane(n, m, seed);
        let mut ws = Box::new(QpWorkspace::<N, M>::new());
        let ok = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold);
        prop_assert!(matches!(ok.map(|s| s.status), Ok(QpStatus::Solved)), "{ok:?}");
        let (i, r) = (pick % n, pick % m);
        let want = match fault {
            0 => { p.x_lower[i] = 2.0; QpError::InconsistentBounds { what: "x_lower", index: i } }
            1 => { p.row_lower[r] = 3.0; p.row_upper[r] = 2.0; QpError::InconsistentBounds { what: "row_lower", index: r } }
            2 => { p.row_penalty[r] = -1.0; QpError::NegativePenalty { index: r } }
            _ => { p.hessian[i][i] = -1.0; QpError::NotConvex { index: i } }
        };
        let got = solve(&p, &mut ws, &QpSettings::default(), WarmStart::FromWorkspace);
        prop_assert_eq!(got, Err(want));
    }
}

#[test]
fn singular_and_degenerate_data_get_a_verdict() {
    let mut ws = Box::new(QpWorkspace::<N, M>::new());
    // Zero Hessian, zero gradient, no rows, no bounds: every x is optimal.
    let mut p = Problem::zeroed();
    p.reset(4, 0);
    let s = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold).unwrap();
    assert_eq!(s.status, QpStatus::Solved);
    assert!(s.objective.abs() < 1e-9);
    // An LP with a free direction of descent: unbounded.
    p.gradient[0] = -1.0;
    let s = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold).unwrap();
    assert_eq!(s.status, QpStatus::DualInfeasible);
    // Duplicate equality rows and every variable pinned.
    let mut p = Problem::zeroed();
    p.reset(3, 4);
    for j in 0..3 {
        p.x_lower[j] = 0.5;
        p.x_upper[j] = 0.5;
        p.hessian[j][j] = 1.0;
    }
    for i in 0..4 {
        p.rows[i] = [1.0; N];
        p.row_lower[i] = 1.5;
        p.row_upper[i] = 1.5;
    }
    let s = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold).unwrap();
    assert_eq!(s.status, QpStatus::Solved);
    assert!((s.objective - 0.375).abs() < 1e-12);
    // The same pinned point violating a hard row: infeasible.
    p.row_lower[2] = 2.0;
    p.row_upper[2] = 2.0;
    let s = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold).unwrap();
    assert_eq!(s.status, QpStatus::PrimalInfeasible);
    // n = 0 with a soft row: only the constant penalty remains.
    let mut p = Problem::zeroed();
    p.reset(0, 1);
    p.row_lower[0] = 1.0;
    p.row_upper[0] = 2.0;
    p.row_penalty[0] = 3.0;
    let s = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold).unwrap();
    assert_eq!(s.status, QpStatus::Solved);
    assert!((s.objective - 3.0).abs() < 1e-6, "{s:?}");
}

#[test]
fn iteration_cap_and_warm_start_fallback() {
    let mut ws = Box::new(QpWorkspace::<N, M>::new());
    let p = sane(8, 12, 7);
    let settings = QpSettings {
        max_iterations: 2,
        ..QpSettings::default()
    };
    let s = solve(&p, &mut ws, &settings, WarmStart::FromWorkspace).unwrap();
    assert_eq!((s.status, s.iterations), (QpStatus::IterationLimit, 2));
    // No solution of this size in the workspace yet: the solve starts cold.
    assert!(!s.warm_started);
    let full = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold).unwrap();
    assert_eq!(full.status, QpStatus::Solved);
    let again = solve(
        &p,
        &mut ws,
        &QpSettings::default(),
        WarmStart::FromWorkspace,
    )
    .unwrap();
    assert!(again.warm_started);
    assert!((again.objective - full.objective).abs() <= 1e-9 * full.objective.abs().max(1.0));
    // A different size cannot use the stored solution.
    let q = sane(7, 12, 7);
    let other = solve(
        &q,
        &mut ws,
        &QpSettings::default(),
        WarmStart::FromWorkspace,
    )
    .unwrap();
    assert!(!other.warm_started);
    ws.clear_warm_start();
    assert!(!ws.has_warm_start());
    // Settings that cannot work are refused by name.
    let bad = QpSettings {
        gap_tolerance: f64::NAN,
        ..QpSettings::default()
    };
    assert_eq!(
        solve(&p, &mut ws, &bad, WarmStart::Cold),
        Err(QpError::InvalidSettings {
            what: "gap_tolerance"
        })
    );
    let bad = QpSettings {
        warm_start_margin: 0.0,
        ..QpSettings::default()
    };
    assert_eq!(
        solve(&p, &mut ws, &bad, WarmStart::Cold),
        Err(QpError::InvalidSettings {
            what: "warm_start_margin"
        })
    );
    let bad = QpSettings {
        scaling_iterations: usize::MAX,
        ..QpSettings::default()
    };
    assert_eq!(
        solve(&p, &mut ws, &bad, WarmStart::Cold),
        Err(QpError::InvalidSettings {
            what: "scaling_iterations"
        })
    );
}

/// A breakdown leaves nothing behind: after data that overflows inside the
/// interior point, the same workspace solves a sane problem exactly as a
/// fresh one does (a stale non-finite entry of an unused slot once
/// poisoned every later solve).
#[test]
fn breakdown_does_not_poison_the_workspace() {
    let mut ws = Box::new(QpWorkspace::<N, M>::new());
    let mut bad = Problem::zeroed();
    bad.reset(N, M);
    for i in 0..N {
        bad.hessian[i][i] = 1e300;
        bad.gradient[i] = if i % 2 == 0 { 1e300 } else { -1e300 };
        bad.x_lower[i] = -1e19;
        bad.x_upper[i] = 1e19;
    }
    for i in 0..M {
        for j in 0..N {
            bad.rows[i][j] = if (i + j) % 3 == 0 { 1e300 } else { -1e-300 };
        }
        bad.row_lower[i] = -1e300;
        bad.row_upper[i] = 1e300;
        bad.row_penalty[i] = if i % 2 == 0 { 1e300 } else { 0.0 };
    }
    let first = solve(&bad, &mut ws, &QpSettings::default(), WarmStart::Cold);
    check_outcome(&bad, &ws, &first);
    // x = 0 is feasible and H is positive definite: never an infeasibility
    // verdict (huge but finite bounds once fooled the certificate test).
    let verdict = first.map(|s| s.status);
    assert!(
        !matches!(
            verdict,
            Ok(QpStatus::PrimalInfeasible) | Ok(QpStatus::DualInfeasible)
        ),
        "{first:?}"
    );
    let mut good = sane(6, 9, 5);
    for i in 0..9 {
        good.row_upper[i] = f64::INFINITY;
    }
    let after = solve(&good, &mut ws, &QpSettings::default(), WarmStart::Cold);
    let mut fresh = Box::new(QpWorkspace::<N, M>::new());
    let clean = solve(&good, &mut fresh, &QpSettings::default(), WarmStart::Cold);
    assert_eq!(after, clean, "after {first:?}");
    assert_eq!(ws.x(), fresh.x());
    assert_eq!(clean.map(|s| s.status), Ok(QpStatus::Solved));
}

/// A case `extreme_valid_data_never_panics` found (2026-12-25): one
/// variable pinned by its bounds, no curvature, a satisfied row and a zero
/// row that asks for `0 <= -2.3e-8`. The interior point could not keep
/// that row's slack positive: its multiplier grew to 1e177 over the 100
/// iterations (IterationLimit), and the warm solve from there to inf. A
/// hard row with no free variable in it is settled before the interior
/// point: infeasible beyond the tolerance, dropped as met within it.
#[test]
fn a_hard_row_without_free_variables_is_settled_before_the_interior_point() {
    let pinned = |violation: f64| {
        let mut p = Problem::zeroed();
        p.reset(1, 2);
        p.rows[0][0] = -8.374054097045834;
        p.row_lower[0] = -6.044074722223118;
        p.row_upper[0] = f64::INFINITY;
        p.row_lower[1] = f64::NEG_INFINITY;
        p.row_upper[1] = -violation;
        p.x_lower[0] = -0.9539543148349858;
        p.x_upper[0] = -0.9539543148349858;
        p
    };
    let mut ws = Box::new(QpWorkspace::<N, M>::new());
    let p = pinned(2.3091586693442484e-8);
    for start in [WarmStart::Cold, WarmStart::FromWorkspace] {
        let r = solve(&p, &mut ws, &QpSettings::default(), start);
        check_outcome(&p, &ws, &r);
        let s = r.expect("a verdict");
        assert_eq!(
            (s.status, s.iterations),
            (QpStatus::PrimalInfeasible, 0),
            "{s:?}"
        );
    }
    // Within the tolerance (1e-9 relative to the row's value): met.
    let p = pinned(1e-12);
    for start in [WarmStart::Cold, WarmStart::FromWorkspace] {
        let r = solve(&p, &mut ws, &QpSettings::default(), start);
        check_outcome(&p, &ws, &r);
        let s = r.expect("a verdict");
        assert_eq!(s.status, QpStatus::Solved, "{s:?}");
        assert_eq!(ws.x(), &[-0.9539543148349858]);
        // The dropped row's multiplier is 0; the satisfied one, kept, is
        // inactive.
        assert_eq!(ws.row_multipliers()[1], 0.0);
        assert!(
            ws.row_multipliers()[0].abs() < 1e-9,
            "{:?}",
            ws.row_multipliers()
        );
        assert!(s.max_violation <= 1e-12, "{s:?}");
    }
    // The same rows on a free variable whose box holds it still: the zero
    // row is as infeasible, the row on x no longer a constant.
    let mut p = pinned(2.3e-8);
    p.x_lower[0] = -1.0;
    p.x_upper[0] = 1.0;
    let s = solve(&p, &mut ws, &QpSettings::default(), WarmStart::Cold).expect("a verdict");
    assert_eq!(
        (s.status, s.iterations),
        (QpStatus::PrimalInfeasible, 0),
        "{s:?}"
    );
}
