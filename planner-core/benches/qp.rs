//! One QP of the SQP's size (n = 27, m = 120: 7 keypoints x 3 joints + 6
//! intervals, a Gauss-Newton Hessian, mostly soft rows, a trust-region box),
//! solved cold and warm-started from the solution of a nearby problem.
#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, Criterion};
use planner_core::qp::{solve, QpProblem, QpSettings, QpStatus, QpWorkspace, WarmStart};
use std::hint::black_box;

const N: usize = 40;
const M: usize = 192;

/// Deterministic SQP-like QP; `shift` moves the gradient and row bounds the
/// way one SQP iteration does.
fn fill(p: &mut QpProblem<N, M>, shift: f64) {
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let (n, m) = (27, 120);
    p.reset(n, m);
    // Torque Jacobian: 60 waypoints x 3 joints, coupling neighbouring
    // keypoints, with column scales spanning three decades.
    let mut j = vec![[0.0; 27]; 180];
    for (w, row) in j.iter_mut().enumerate() {
        let seg = (w / 30).min(5);
        for k in 0..3 {
            row[3 * seg + k] = r() * 10f64.powf(k as f64 - 1.0);
            row[3 * (seg + 1) + k] = r() * 10f64.powf(k as f64 - 1.0);
        }
        row[21 + seg] = 5.0 * r();
    }
    for a in 0..n {
        for b in 0..n {
            p.hessian[a][b] = j.iter().map(|row| row[a] * row[b]).sum::<f64>();
        }
        p.hessian[a][a] += 1e-4;
        p.gradient[a] = 10.0 * r() + shift * r();
        p.x_lower[a] = -0.3;
        p.x_upper[a] = 0.3;
    }
    // Pinned swing-free start keypoint component.
    p.x_lower[0] = 0.0;
    p.x_upper[0] = 0.0;
    for i in 0..m {
        for c in 0..n {
            if r() > 0.4 {
                p.rows[i][c] = r();
            }
        }
        let c = 0.2 * r() + 0.01 * shift * r();
        if i % 5 == 0 {
            // Hard: joint-limit-like one-sided rows.
            p.row_upper[i] = c + 0.5;
        } else {
            p.row_penalty[i] = 20.0 + 10.0 * r();
            if i % 3 == 0 {
                p.row_lower[i] = c;
                p.row_upper[i] = c;
            } else {
                p.row_lower[i] = c - 0.1;
                p.row_upper[i] = c + 0.1;
            }
        }
    }
}

fn bench(c: &mut Criterion) {
    let settings = QpSettings::default();
    let mut base = Box::new(QpProblem::<N, M>::zeroed());
    let mut next = Box::new(QpProblem::<N, M>::zeroed());
    fill(&mut base, 0.0);
    fill(&mut next, 1.0);
    let mut ws = Box::new(QpWorkspace::<N, M>::new());
    let cold = solve(&next, &mut ws, &settings, WarmStart::Cold).expect("cold solve");
    solve(&base, &mut ws, &settings, WarmStart::Cold).expect("base solve");
    let warm = solve(&next, &mut ws, &settings, WarmStart::FromWorkspace).expect("warm solve");
    assert_eq!(cold.status, QpStatus::Solved);
    assert_eq!(warm.status, QpStatus::Solved);
    println!(
        "qp n=27 m=120: cold {} iterations, warm {} iterations, objective {:.9e} / {:.9e}",
        cold.iterations, warm.iterations, cold.objective, warm.objective
    );
    if std::env::var("QP_ONLY_COUNT").is_ok() {
        return;
    }
    c.bench_function("qp_n27_m120_cold", |b| {
        b.iter(|| solve(black_box(&*next), &mut ws, &settings, WarmStart::Cold))
    });
    // Each warm iteration starts from the base problem's solution.
    let mut ws_base = Box::new(QpWorkspace::<N, M>::new());
    solve(&base, &mut ws_base, &settings, WarmStart::Cold).expect("base solve");
    c.bench_function("qp_n27_m120_warm", |b| {
        b.iter(|| {
            ws.clone_from(&ws_base);
            solve(
                black_box(&*next),
                &mut ws,
                &settings,
                WarmStart::FromWorkspace,
            )
        })
    });
    c.bench_function("qp_workspace_copy_only", |b| {
        b.iter(|| ws.clone_from(black_box(&ws_base)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
