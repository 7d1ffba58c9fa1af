//! Tests of `planner_core::trajectory` against hand-computed values, finite
//! differences, garbage input and the scenario files.

use planner_core::params::{MAX_KEYPOINTS, NJ};
use planner_core::trajectory::{
    waypoints_for_step, InterpolationMode, StateDerivatives, StateKind, Trajectory,
    TrajectoryError, TrajectoryState, MAX_WAYPOINTS_PER_SEGMENT,
};
use proptest::prelude::*;

const PAPER: InterpolationMode = InterpolationMode::Paper;
const SMOOTH: InterpolationMode = InterpolationMode::Smooth;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn assert_vec(what: &str, got: [f64; NJ], want: [f64; NJ], tol: f64) {
    for j in 0..NJ {
        assert!(
            close(got[j], want[j], tol),
            "{what}[{j}]: got {got:?}, want {want:?}"
        );
    }
}

/// Small deterministic generator (xorshift64*), uniform in [lo, hi).
struct Rng(u64);
impl Rng {
    fn next(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
        lo + (hi - lo) * (x as f64 / (1u64 << 53) as f64)
    }
}

fn random_case(rng: &mut Rng, n: usize) -> (Vec<[f64; NJ]>, Vec<f64>) {
    let k = (0..n)
        .map(|_| core::array::from_fn(|_| rng.next(-2.0, 2.0)))
        .collect();
    let t = (0..n - 1).map(|_| rng.next(0.5, 2.0)).collect();
    (k, t)
}

// ---------------------------------------------------------------- paper mode

/// 3 keypoints, Q = 4, T = (1, 2): h0 = 0.25, h1 = 0.5,
/// v0 = (0, 1, 0, 1), v1 = (0, 1, -0.5, 0).
fn hand_paper() -> Trajectory {
    let k = [
        [0.0, 0.0, 1.0, -1.0],
        [0.0, 1.0, 1.0, 0.0],
        [0.0, 3.0, 0.0, 0.0],
    ];
    Trajectory::new(PAPER, 4, &k, &[1.0, 2.0]).unwrap()
}

/// One expected state: (time, q, qd, qdd, weight, segment, kind).
type Row = (f64, [f64; NJ], [f64; NJ], [f64; NJ], f64, usize, StateKind);

#[test]
fn paper_hand_example_every_state() {
    let tr = hand_paper();
    let v0 = [0.0, 1.0, 0.0, 1.0];
    let v1 = [0.0, 1.0, -0.5, 0.0];
    let z = [0.0; NJ];
    let a0 = [0.0, 4.0, 0.0, 4.0]; // v0 / h0
    let a1 = [0.0, 0.0, -4.0 / 3.0, -8.0 / 3.0]; // (v1 - v0) / 0.375
    let a2 = [0.0, -2.0, 1.0, 0.0]; // -v1 / h1
    use StateKind::*;
    // (time, q, qd, qdd, weight, segment, kind)
    #[rustfmt::skip]
    let want: [Row; 12] = [
        (0.0,  [0.0, 0.0,  1.0,  -1.0],  v0, a0, 0.25, 0, Waypoint { j: 0 }),
        (0.25, [0.0, 0.25, 1.0,  -0.75], v0, z,  0.25, 0, Waypoint { j: 1 }),
        (0.5,  [0.0, 0.5,  1.0,  -0.5],  v0, z,  0.25, 0, Waypoint { j: 2 }),
        (0.75, [0.0, 0.75, 1.0,  -0.25], v0, z,  0.25, 0, Waypoint { j: 3 }),
        (1.0,  [0.0, 1.0,  1.0,   0.0],  v1, a1, 0.5,  1, Waypoint { j: 0 }),
        (1.5,  [0.0, 1.5,  0.75,  0.0],  v1, z,  0.5,  1, Waypoint { j: 1 }),
        (2.0,  [0.0, 2.0,  0.5,   0.0],  v1, z,  0.5,  1, Waypoint { j: 2 }),
        (2.5,  [0.0, 2.5,  0.25,  0.0],  v1, z,  0.5,  1, Waypoint { j: 3 }),
        (3.0,  [0.0, 3.0,  0.0,   0.0],  z,  a2, 0.5,  1, Final),
        (0.0,  [0.0, 0.0,  1.0,  -1.0],  z,  a0, 0.0,  0, JunctionIncoming { keypoint: 0 }),
        (1.0,  [0.0, 1.0,  1.0,   0.0],  v0, a1, 0.0,  0, JunctionIncoming { keypoint: 1 }),
        (3.0,  [0.0, 3.0,  0.0,   0.0],  v1, a2, 0.0,  1, JunctionIncoming { keypoint: 2 }),
    ];
    assert_eq!(tr.n_states(), 12);
    assert_eq!(tr.n_waypoints(), 9);
    assert_eq!(tr.total_time(), 3.0);
    assert_eq!(tr.keypoint_times(), &[0.0, 1.0, 3.0]);
    for (idx, w) in want.iter().enumerate() {
        let s = tr.state(idx).unwrap();
        let tag = format!("state {idx}");
        assert!(close(s.time, w.0, 1e-14), "{tag} time {}", s.time);
        assert_vec(&format!("{tag} q"), s.q, w.1, 1e-14);
        assert_vec(&format!("{tag} qd"), s.qd, w.2, 1e-14);
        assert_vec(&format!("{tag} qdd"), s.qdd, w.3, 1e-14);
        assert!(close(s.weight, w.4, 1e-14), "{tag} weight {}", s.weight);
        assert_eq!(s.segment, w.5, "{tag} segment");
        assert_eq!(s.kind, w.6, "{tag} kind");
    }
    assert_eq!(
        tr.state(12),
        Err(TrajectoryError::StateIndex {
            index: 12,
            count: 12
        })
    );
}

/// Junction accelerations written out from problem.md's formulas on 5
/// keypoints with unequal intervals, including the first and final waypoint.
#[test]
fn paper_junction_accelerations() {
    let mut rng = Rng(7);
    let (k, t) = random_case(&mut rng, 5);
    let q = 6;
    let tr = Trajectory::new(PAPER, q, &k, &t).unwrap();
    let h: Vec<f64> = t.iter().map(|x| x / q as f64).collect();
    let v: Vec<[f64; NJ]> = (0..4)
        .map(|i| core::array::from_fn(|j| (k[i + 1][j] - k[i][j]) / t[i]))
        .collect();
    for i in 0..4 {
        for jw in 0..q {
            let s = tr.state(i * q + jw).unwrap();
            let want: [f64; NJ] = match (i, jw) {
                (0, 0) => core::array::from_fn(|j| v[0][j] / h[0]),
                (_, 0) => {
                    core::array::from_fn(|j| (v[i][j] - v[i - 1][j]) / ((h[i - 1] + h[i]) / 2.0))
                }
                _ => [0.0; NJ],
            };
            assert_vec(&format!("qdd seg {i} wp {jw}"), s.qdd, want, 1e-13);
            assert_vec("qd", s.qd, v[i], 1e-13);
        }
    }
    let fin = tr.state(4 * q).unwrap();
    assert_eq!(fin.kind, StateKind::Final);
    assert_vec(
        "final qdd",
        fin.qdd,
        core::array::from_fn(|j| -v[3][j] / h[3]),
        1e-13,
    );
    assert_vec("final qd", fin.qd, [0.0; NJ], 0.0);
    assert_vec("final q", fin.q, k[4], 0.0);
    assert!(close(fin.weight, h[3], 1e-15));
    // The weights integrate the duration plus one final step h_{M-1}.
    let wsum: f64 = (0..tr.n_states())
        .map(|i| tr.state(i).unwrap().weight)
        .sum();
    assert!(close(wsum, t.iter().sum::<f64>() + h[3], 1e-13));
}

#[test]
fn paper_junction_incoming_states() {
    let mut rng = Rng(11);
    let (k, t) = random_case(&mut rng, 6);
    let q = 5;
    let tr = Trajectory::new(PAPER, q, &k, &t).unwrap();
    let m = 5;
    assert_eq!(tr.n_states(), m * q + 1 + m + 1);
    for i in 0..=m {
        let s = tr.state(m * q + 1 + i).unwrap();
        assert_eq!(s.kind, StateKind::JunctionIncoming { keypoint: i });
        assert_eq!(s.weight, 0.0);
        assert_eq!(s.segment, i.saturating_sub(1));
        assert!(close(s.time, tr.keypoint_times()[i], 1e-15));
        assert_vec("q", s.q, k[i], 0.0);
        let vin: [f64; NJ] = if i == 0 {
            [0.0; NJ]
        } else {
            core::array::from_fn(|j| (k[i][j] - k[i - 1][j]) / t[i - 1])
        };
        assert_vec(&format!("incoming qd at {i}"), s.qd, vin, 1e-14);
        // Same acceleration as the waypoint sitting on that keypoint, which
        // carries the outgoing velocity instead.
        let wp = tr.state(i * q).unwrap();
        assert_vec("same qdd", s.qdd, wp.qdd, 0.0);
        assert_vec("same q", s.q, wp.q, 0.0);
        let vout: [f64; NJ] = if i == m {
            [0.0; NJ]
        } else {
            core::array::from_fn(|j| (k[i + 1][j] - k[i][j]) / t[i])
        };
        assert_vec("outgoing qd", wp.qd, vout, 1e-14);
    }
}

// --------------------------------------------------------------- smooth mode

#[test]
fn smooth_hand_spline_smoothstep() {
    // 0 -> 1 -> 0 with T = (1, 1): moments (6, -6, 6), each segment is the
    // smoothstep 3 tau^2 - 2 tau^3 (rising, then mirrored).
    let k = [[0.0; NJ], [0.0, 1.0, 0.0, 0.0], [0.0; NJ]];
    let tr = Trajectory::new(SMOOTH, 4, &k, &[1.0, 1.0]).unwrap();
    assert_eq!(tr.n_states(), 9);
    for idx in 0..9 {
        let s = tr.state(idx).unwrap();
        let (seg, tau) = if idx < 4 {
            (0, idx as f64 * 0.25)
        } else {
            (1, (idx - 4) as f64 * 0.25)
        };
        let (mut q, mut qd, mut qdd) = (
            3.0 * tau * tau - 2.0 * tau.powi(3),
            6.0 * tau - 6.0 * tau * tau,
            6.0 - 12.0 * tau,
        );
        if seg == 1 {
            (q, qd, qdd) = (1.0 - q, -qd, -qdd);
        }
        if idx == 8 {
            (q, qd, qdd) = (0.0, 0.0, 6.0);
        }
        assert!(close(s.q[1], q, 1e-13), "q at {idx}: {} vs {q}", s.q[1]);
        assert!(
            close(s.qd[1], qd, 1e-13),
            "qd at {idx}: {} vs {qd}",
            s.qd[1]
        );
        assert!(close(s.qdd[1], qdd, 1e-13), "qdd at {idx}: {}", s.qdd[1]);
        assert_eq!([s.q[0], s.qd[0], s.qdd[0]], [0.0; 3]);
    }
}

#[test]
fn smooth_hand_spline_unequal_intervals() {
    // 0 -> 1 -> 1 with T = (1, 2). By hand (module doc system):
    // [2 1 0; 1 6 2; 0 2 4] m = [6, -6, 0]  =>  m = (4, -2, 1);
    // segment 0: q = 2 tau^2 - tau^3; segment 1: q = 1 + tau - tau^2 + tau^3/4.
    let k = [[0.0; NJ], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
    let tr = Trajectory::new(SMOOTH, 4, &k, &[1.0, 2.0]).unwrap();
    let seg0 = |tau: f64| {
        (
            2.0 * tau * tau - tau.powi(3),
            4.0 * tau - 3.0 * tau * tau,
            4.0 - 6.0 * tau,
        )
    };
    let seg1 = |tau: f64| {
        (
            1.0 + tau - tau * tau + 0.25 * tau.powi(3),
            1.0 - 2.0 * tau + 0.75 * tau * tau,
            -2.0 + 1.5 * tau,
        )
    };
    for idx in 0..9 {
        let s = tr.state(idx).unwrap();
        let want = if idx < 4 {
            seg0(idx as f64 * 0.25)
        } else if idx < 8 {
            seg1((idx - 4) as f64 * 0.5)
        } else {
            (1.0, 0.0, 1.0)
        };
        assert!(close(s.q[2], want.0, 1e-13), "q at {idx}");
        assert!(close(s.qd[2], want.1, 1e-13), "qd at {idx}");
        assert!(close(s.qdd[2], want.2, 1e-13), "qdd at {idx}");
    }
    // The spot values worked out by hand: q(t = 2) = 1.25 (overshoot above
    // both keypoints), qd = -0.25, qdd = -0.5.
    let mid = tr.state(6).unwrap();
    assert!(close(mid.q[2], 1.25, 1e-14) && close(mid.qd[2], -0.25, 1e-14));
    assert!(close(mid.qdd[2], -0.5, 1e-14));
}

#[test]
fn smooth_interpolates_rests_and_is_c2() {
    for seed in 1..6 {
        let mut rng = Rng(seed);
        let n = 3 + seed as usize;
        let (k, t) = random_case(&mut rng, n);
        let q = 7;
        let tr = Trajectory::new(SMOOTH, q, &k, &t).unwrap();
        assert_eq!(tr.n_states(), (n - 1) * q + 1);
        for (i, ki) in k.iter().enumerate() {
            let s = tr.state(i * q).unwrap();
            assert_vec("keypoint", s.q, *ki, 1e-14);
            assert!(close(s.time, tr.keypoint_times()[i], 1e-15));
        }
        assert_vec("start qd", tr.state(0).unwrap().qd, [0.0; NJ], 1e-12);
        assert_vec("end qd", tr.state((n - 1) * q).unwrap().qd, [0.0; NJ], 0.0);
        let (_, qd_end, _) = tr.sample(tr.total_time()).unwrap();
        assert_vec("sample end qd", qd_end, [0.0; NJ], 0.0);
        let (_, qd_near_end, _) = tr.sample(tr.total_time() * (1.0 - 1e-12)).unwrap();
        assert_vec("qd just before the end", qd_near_end, [0.0; NJ], 1e-9);
        // Left and right limits at each interior junction agree for q, qd, qdd
        // (a C1-only scheme would jump in qdd by O(1)).
        let d = 1e-7;
        for (i, ki) in k.iter().enumerate().take(n - 1).skip(1) {
            let ti = tr.keypoint_times()[i];
            let (ql, qdl, qddl) = tr.sample(ti - d).unwrap();
            let (qr, qdr, qddr) = tr.sample(ti + d).unwrap();
            let (q0, qd0, qdd0) = tr.sample(ti).unwrap();
            assert_vec("q continuous", ql, qr, 1e-5);
            assert_vec("qd continuous", qdl, qdr, 1e-5);
            assert_vec("qdd continuous", qddl, qddr, 1e-4);
            assert_vec("qdd at junction", qdd0, qddl, 1e-4);
            assert_vec("q at junction", q0, *ki, 1e-14);
            assert_vec("qd at junction", qd0, qdl, 1e-5);
        }
    }
}

// ---------------------------------------------------------------- derivatives

fn rebuilt(
    mode: InterpolationMode,
    q: usize,
    k: &[[f64; NJ]],
    t: &[f64],
    idx: usize,
) -> TrajectoryState {
    Trajectory::new(mode, q, k, t).unwrap().state(idx).unwrap()
}

fn check_fd(mode: InterpolationMode, seed: u64, n: usize, q: usize) {
    let mut rng = Rng(seed);
    let (k, t) = random_case(&mut rng, n);
    let tr = Trajectory::new(mode, q, &k, &t).unwrap();
    let mut d = StateDerivatives::new();
    let tol = 1e-6;
    let ok = |fd: f64, an: f64| (fd - an).abs() <= tol * an.abs().max(1.0);
    for idx in 0..tr.n_states() {
        let s = tr.state_derivatives(idx, &mut d).unwrap();
        assert_eq!(s, tr.state(idx).unwrap());
        for m in 0..MAX_KEYPOINTS {
            if !d.keypoints.contains(&m) {
                assert_eq!(
                    [d.dq_dk[m], d.dqd_dk[m], d.dqdd_dk[m]],
                    [0.0; 3],
                    "state {idx} k{m} outside range"
                );
            }
        }
        for l in 0..MAX_KEYPOINTS - 1 {
            if !d.intervals.contains(&l) {
                assert_eq!(d.dq_dt[l], [0.0; NJ]);
                assert_eq!(d.dqd_dt[l], [0.0; NJ]);
                assert_eq!(d.dqdd_dt[l], [0.0; NJ]);
                assert_eq!(d.dweight_dt[l], 0.0);
            }
        }
        // Keypoints: every coordinate, every joint of the state.
        for m in 0..n {
            for jk in 0..NJ {
                let step = 1e-6;
                let (mut kp, mut km) = (k.clone(), k.clone());
                kp[m][jk] += step;
                km[m][jk] -= step;
                let (sp, sm) = (
                    rebuilt(mode, q, &kp, &t, idx),
                    rebuilt(mode, q, &km, &t, idx),
                );
                for j in 0..NJ {
                    let fd = |a: f64, b: f64| (a - b) / (2.0 * step);
                    let an = |c: f64| if j == jk { c } else { 0.0 };
                    let tag = format!("{mode:?} seed {seed} state {idx} d/dk{m}[{jk}] joint {j}");
                    assert!(
                        ok(fd(sp.q[j], sm.q[j]), an(d.dq_dk[m])),
                        "q {tag}: fd {} an {}",
                        fd(sp.q[j], sm.q[j]),
                        an(d.dq_dk[m])
                    );
                    assert!(
                        ok(fd(sp.qd[j], sm.qd[j]), an(d.dqd_dk[m])),
                        "qd {tag}: fd {} an {}",
                        fd(sp.qd[j], sm.qd[j]),
                        an(d.dqd_dk[m])
                    );
                    assert!(
                        ok(fd(sp.qdd[j], sm.qdd[j]), an(d.dqdd_dk[m])),
                        "qdd {tag}: fd {} an {}",
                        fd(sp.qdd[j], sm.qdd[j]),
                        an(d.dqdd_dk[m])
                    );
                }
            }
        }
        // Intervals.
        for l in 0..n - 1 {
            let step = 1e-6 * t[l];
            let (mut tp, mut tm) = (t.clone(), t.clone());
            tp[l] += step;
            tm[l] -= step;
            let (sp, sm) = (
                rebuilt(mode, q, &k, &tp, idx),
                rebuilt(mode, q, &k, &tm, idx),
            );
            let fd = |a: f64, b: f64| (a - b) / (2.0 * step);
            let tag = format!("{mode:?} seed {seed} state {idx} d/dT{l}");
            for j in 0..NJ {
                assert!(
                    ok(fd(sp.q[j], sm.q[j]), d.dq_dt[l][j]),
                    "q[{j}] {tag}: fd {} an {}",
                    fd(sp.q[j], sm.q[j]),
                    d.dq_dt[l][j]
                );
                assert!(
                    ok(fd(sp.qd[j], sm.qd[j]), d.dqd_dt[l][j]),
                    "qd[{j}] {tag}: fd {} an {}",
                    fd(sp.qd[j], sm.qd[j]),
                    d.dqd_dt[l][j]
                );
                assert!(
                    ok(fd(sp.qdd[j], sm.qdd[j]), d.dqdd_dt[l][j]),
                    "qdd[{j}] {tag}: fd {} an {}",
                    fd(sp.qdd[j], sm.qdd[j]),
                    d.dqdd_dt[l][j]
                );
            }
            assert!(
                ok(fd(sp.weight, sm.weight), d.dweight_dt[l]),
                "weight {tag}"
            );
        }
    }
}

#[test]
fn paper_derivatives_match_central_differences() {
    for (seed, n) in [(1, 2), (2, 3), (3, 5), (4, 7)] {
        check_fd(PAPER, seed, n, 4);
    }
}

#[test]
fn smooth_derivatives_match_central_differences() {
    for (seed, n) in [(5, 2), (6, 3), (7, 5), (8, 7)] {
        check_fd(SMOOTH, seed, n, 4);
    }
}

#[test]
fn paper_derivatives_are_sparse() {
    let mut rng = Rng(3);
    let (k, t) = random_case(&mut rng, 7);
    let tr = Trajectory::new(PAPER, 5, &k, &t).unwrap();
    let mut d = StateDerivatives::new();
    for idx in 0..tr.n_states() {
        tr.state_derivatives(idx, &mut d).unwrap();
        assert!(
            d.keypoints.len() <= 3 && d.intervals.len() <= 2,
            "state {idx}: {:?} {:?}",
            d.keypoints,
            d.intervals
        );
    }
}

// ------------------------------------------------------------------- sampling

#[test]
fn sample_agrees_with_states_at_waypoint_times() {
    for mode in [PAPER, SMOOTH] {
        let mut rng = Rng(21);
        let (k, t) = random_case(&mut rng, 6);
        let q = 9;
        let tr = Trajectory::new(mode, q, &k, &t).unwrap();
        for idx in 0..tr.n_waypoints() {
            let s = tr.state(idx).unwrap();
            let (sq, sqd, sqdd) = tr.sample(s.time).unwrap();
            assert_vec(&format!("{mode:?} q at {idx}"), sq, s.q, 1e-12);
            assert_vec(&format!("{mode:?} qd at {idx}"), sqd, s.qd, 1e-12);
            let paper_junction =
                mode == PAPER && matches!(s.kind, StateKind::Waypoint { j: 0 } | StateKind::Final);
            let want_qdd = if paper_junction { [0.0; NJ] } else { s.qdd };
            assert_vec(&format!("{mode:?} qdd at {idx}"), sqdd, want_qdd, 1e-10);
        }
        let total = tr.total_time();
        for bad in [-1e-9, total * (1.0 + 1e-12), f64::NAN, f64::INFINITY] {
            assert!(
                matches!(tr.sample(bad), Err(TrajectoryError::Time { .. })),
                "{bad}"
            );
        }
    }
}

// ----------------------------------------------------------- inputs, errors

#[test]
fn named_errors_and_update_reuse() {
    let k = [[0.0; NJ], [0.1; NJ], [0.2; NJ]];
    let mut tr = Trajectory::new(SMOOTH, 10, &k, &[1.0, 1.0]).unwrap();
    let before = tr.clone();
    let mut bad = k;
    bad[2][1] = f64::NAN;
    let e = tr.update(&bad, &[1.0, 1.0]).unwrap_err();
    assert!(matches!(
        e,
        TrajectoryError::NonFiniteKeypoint {
            keypoint: 2,
            joint: 1,
            ..
        }
    ));
    assert!(e.to_string().contains("boom"), "{e}");
    assert_eq!(
        tr.update(&k, &[1.0, -0.5]),
        Err(TrajectoryError::InvalidInterval {
            interval: 1,
            value: -0.5
        })
    );
    assert_eq!(
        tr.update(&k, &[1.0]),
        Err(TrajectoryError::IntervalCount {
            keypoints: 3,
            intervals: 1
        })
    );
    assert_eq!(
        tr.update(&k[..1], &[]),
        Err(TrajectoryError::TooFewKeypoints { count: 1 })
    );
    let many = [[0.0; NJ]; 11];
    assert_eq!(
        tr.update(&many, &[1.0; 10]),
        Err(TrajectoryError::TooManyKeypoints { count: 11 })
    );
    // Intervals too short for the spread: derived accelerations overflow.
    assert_eq!(
        tr.update(&[[0.0; NJ], [1.0; NJ]], &[1e-200]),
        Err(TrajectoryError::Overflow { keypoint: 0 })
    );
    assert_eq!(tr.keypoints(), before.keypoints());
    assert_eq!(tr.intervals(), before.intervals());
    for i in 0..tr.n_states() {
        assert_eq!(tr.state(i), before.state(i));
    }
    // Different sizes in the same storage, and back.
    let mut rng = Rng(5);
    let (k7, t7) = random_case(&mut rng, 10);
    tr.update(&k7, &t7).unwrap();
    assert_eq!(tr.n_keypoints(), 10);
    assert_eq!(tr.n_states(), 9 * 10 + 1);
    tr.update(&k, &[1.0, 1.0]).unwrap();
    for i in 0..tr.n_states() {
        assert_eq!(tr.state(i), before.state(i));
    }
    for q in [0, MAX_WAYPOINTS_PER_SEGMENT + 1] {
        assert!(matches!(
            Trajectory::new(PAPER, q, &k, &[1.0, 1.0]),
            Err(TrajectoryError::WaypointsPerSegment { value }) if value == q
        ));
    }
    assert_eq!(waypoints_for_step(1.0, 0.02), Ok(50));
    assert_eq!(waypoints_for_step(3.0, 0.02), Ok(MAX_WAYPOINTS_PER_SEGMENT));
    assert_eq!(waypoints_for_step(0.001, 0.02), Ok(1));
    assert!(matches!(
        waypoints_for_step(1.0, f64::NAN),
        Err(TrajectoryError::InvalidStep { .. })
    ));
    assert!(matches!(
        waypoints_for_step(0.0, 0.02),
        Err(TrajectoryError::InvalidInterval { .. })
    ));
}

fn garbage_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -3.0..3.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(1e-300),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE / 4.0),
    ]
}

/// The first problem in the documented order, or None if the input is valid.
fn expected_error(q: usize, k: &[[f64; NJ]], t: &[f64]) -> Option<TrajectoryError> {
    if q == 0 || q > MAX_WAYPOINTS_PER_SEGMENT {
        return Some(TrajectoryError::WaypointsPerSegment { value: q });
    }
    if k.len() < 2 {
        return Some(TrajectoryError::TooFewKeypoints { count: k.len() });
    }
    if k.len() > MAX_KEYPOINTS {
        return Some(TrajectoryError::TooManyKeypoints { count: k.len() });
    }
    if t.len() + 1 != k.len() {
        return Some(TrajectoryError::IntervalCount {
            keypoints: k.len(),
            intervals: t.len(),
        });
    }
    for (i, p) in k.iter().enumerate() {
        for (j, &x) in p.iter().enumerate() {
            if x.is_nan() || x.is_infinite() {
                return Some(TrajectoryError::NonFiniteKeypoint {
                    keypoint: i,
                    joint: j,
                    value: x,
                });
            }
        }
    }
    for (l, &x) in t.iter().enumerate() {
        if x.is_nan() || x.is_infinite() || x <= 0.0 {
            return Some(TrajectoryError::InvalidInterval {
                interval: l,
                value: x,
            });
        }
    }
    None
}

fn same_error(a: &TrajectoryError, b: &TrajectoryError) -> bool {
    use TrajectoryError::*;
    match (a, b) {
        (
            NonFiniteKeypoint {
                keypoint: i,
                joint: j,
                value: x,
            },
            NonFiniteKeypoint {
                keypoint: i2,
                joint: j2,
                value: x2,
            },
        ) => i == i2 && j == j2 && x.to_bits() == x2.to_bits(),
        (
            InvalidInterval {
                interval: l,
                value: x,
            },
            InvalidInterval {
                interval: l2,
                value: x2,
            },
        ) => l == l2 && x.to_bits() == x2.to_bits(),
        _ => a == b,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]
    #[test]
    fn garbage_never_panics(
        mode in prop_oneof![Just(PAPER), Just(SMOOTH)],
        q in 0usize..70,
        k in prop::collection::vec(prop::array::uniform4(garbage_value()), 0..13),
        extra in -1i32..2,
        t in prop::collection::vec(garbage_value(), 0..14),
    ) {
        // Bias the interval count towards the right one.
        let want_len = (k.len() as i32 - 1 + extra).max(0) as usize;
        let t: Vec<f64> = t.iter().cycle().take(if t.is_empty() { 0 } else { want_len }).copied().collect();
        let expected = expected_error(q, &k, &t);
        match (Trajectory::new(mode, q, &k, &t), expected) {
            (Err(e), Some(x)) => prop_assert!(same_error(&e, &x), "got {:?}, want {:?}", e, x),
            (Err(e), None) => prop_assert!(matches!(e, TrajectoryError::Overflow { .. }), "got {:?}", e),
            (Ok(_), Some(x)) => prop_assert!(false, "accepted, want {:?}", x),
            (Ok(tr), None) => {
                // Every state, derivative and sample of an accepted trajectory is finite.
                let mut d = StateDerivatives::new();
                for i in 0..tr.n_states() {
                    let s = tr.state_derivatives(i, &mut d).unwrap();
                    prop_assert!(s.q.iter().chain(&s.qd).chain(&s.qdd).all(|x| x.is_finite()));
                    prop_assert!(s.weight.is_finite() && s.time.is_finite());
                }
                prop_assert!(tr.sample(0.5 * tr.total_time()).is_ok());
            }
        }
        // The same input through update() on a valid trajectory.
        let good = [[0.0; NJ], [0.5; NJ]];
        let mut tr = Trajectory::new(mode, 3, &good, &[1.0]).unwrap();
        let r = tr.update(&k, &t);
        let expected_upd = expected_error(3, &k, &t);
        match (&r, &expected_upd) {
            (Err(e), Some(x)) => prop_assert!(same_error(e, x)),
            (Err(e), None) => prop_assert!(
                matches!(e, TrajectoryError::Overflow { .. }),
                "update: got {:?}",
                e
            ),
            (Ok(()), Some(x)) => prop_assert!(false, "update accepted, want {:?}", x),
            (Ok(()), None) => {}
        }
        if r.is_err() {
            prop_assert_eq!(tr.keypoints(), &good[..]);
            prop_assert_eq!(tr.state(3).unwrap().q, [0.5; NJ]);
        }
        // Garbage state indices and times.
        let n = tr.n_states();
        prop_assert!(
            matches!(tr.state(n + q), Err(TrajectoryError::StateIndex { index, count }) if index == n + q && count == n),
            "state index"
        );
    }
}

// ------------------------------------------------------------- scenario file

#[test]
fn scenario_initial_keypoints_build_in_both_modes() -> Result<(), Box<dyn std::error::Error>> {
    let sc = excavator_config::Config::load_default()?.scenario("exp1_constraint_satisfaction")?;
    let k = &sc.params.initial_keypoints;
    assert_eq!(k.len(), 7);
    let t = vec![sc.params.timing.initial_interval; k.len() - 1];
    assert_eq!(t, vec![1.0; 6]);
    let q = waypoints_for_step(sc.params.timing.initial_interval, 0.02)?;
    assert_eq!(q, 50);
    let mut d = StateDerivatives::new();
    for mode in [PAPER, SMOOTH] {
        let tr = Trajectory::new(mode, q, k, &t)?;
        assert_eq!(tr.total_time(), 6.0);
        let n_expected = 6 * 50 + 1 + if mode == PAPER { 7 } else { 0 };
        assert_eq!(tr.n_states(), n_expected);
        for i in 0..tr.n_states() {
            let s = tr.state_derivatives(i, &mut d)?;
            assert!(s.q.iter().chain(&s.qd).chain(&s.qdd).all(|x| x.is_finite()));
        }
        for (i, kp) in k.iter().enumerate() {
            assert_vec("keypoint", tr.state(i * q)?.q, *kp, 1e-14);
        }
        // The swing joint stays at 0 throughout (planar dig), in both modes.
        for i in 0..=6000 {
            let (qq, _, _) = tr.sample(i as f64 / 1000.0)?;
            assert_eq!(qq[0], 0.0);
        }
    }
    Ok(())
}

fn extreme_finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -3.0..3.0f64,
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN),
        1 => Just(1e-300),
        1 => Just(1e150),
    ]
}

fn extreme_interval() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => 0.01..5.0f64,
        1 => Just(1e-300),
        1 => Just(1e-150),
        1 => Just(1e150),
        1 => Just(1e300),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE / 4.0),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]
    /// Valid but extreme numbers: accepted (then every state, derivative and
    /// sample is finite) or rejected as `Overflow`, never a panic.
    #[test]
    fn extreme_valid_inputs_give_finite_results_or_overflow(
        mode in prop_oneof![Just(PAPER), Just(SMOOTH)],
        q in 1usize..=MAX_WAYPOINTS_PER_SEGMENT,
        kt in (2usize..=MAX_KEYPOINTS).prop_flat_map(|n| (
            prop::collection::vec(prop::array::uniform4(extreme_finite()), n),
            prop::collection::vec(extreme_interval(), n - 1),
        )),
    ) {
        let (k, t) = kt;
        match Trajectory::new(mode, q, &k, &t) {
            Err(e) => prop_assert!(matches!(e, TrajectoryError::Overflow { .. }), "got {:?}", e),
            Ok(tr) => {
                let mut d = StateDerivatives::new();
                for i in 0..tr.n_states() {
                    let s = tr.state_derivatives(i, &mut d).unwrap();
                    let vals = s.q.iter().chain(&s.qd).chain(&s.qdd).chain([&s.weight, &s.time]);
                    prop_assert!(vals.into_iter().all(|x| x.is_finite()), "state {} {:?}", i, s);
                    let ders = d.dq_dk.iter().chain(&d.dqd_dk).chain(&d.dqdd_dk).chain(&d.dweight_dt)
                        .chain(d.dq_dt.iter().flatten()).chain(d.dqd_dt.iter().flatten()).chain(d.dqdd_dt.iter().flatten());
                    prop_assert!(ders.into_iter().all(|x| x.is_finite()), "derivatives of state {} {:?}", i, d);
                }
                for f in [0.0, 0.3, 0.7, 1.0] {
                    let (a, b, c) = tr.sample(f * tr.total_time()).unwrap();
                    prop_assert!(a.iter().chain(&b).chain(&c).all(|x| x.is_finite()));
                }
            }
        }
    }
}
