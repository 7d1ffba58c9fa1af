//! Solving a QP allocates nothing: a counting global allocator observes
//! every heap allocation of this test binary while `solve` runs.
//!
//! The allocator is `stats_alloc`'s instrumented system allocator, because
//! planner-core forbids `unsafe_code` in all its targets and implementing
//! `GlobalAlloc` needs `unsafe impl`. It counts every thread, so the binary
//! has its own `main` (`harness = false`): no libtest thread can allocate
//! while the count is taken.

use std::alloc::System;

use planner_core::qp::{solve, QpProblem, QpSettings, QpStatus, QpWorkspace, WarmStart};
use stats_alloc::{Region, StatsAlloc, INSTRUMENTED_SYSTEM};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

const N: usize = 40;
const M: usize = 192;

/// An SQP-sized QP (n = 27, m = 120): a Gauss-Newton Hessian, soft
/// two-sided rows, hard rows, an equality, a trust-region box and a pinned
/// variable. Deterministic pseudo-random numbers.
fn fill(p: &mut QpProblem<N, M>, seed: u64) {
    let mut s = seed;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let (n, m) = (27, 120);
    p.reset(n, m);
    let mut j = [[0.0; 27]; 40];
    for row in j.iter_mut() {
        for v in row.iter_mut() {
            *v = r();
        }
    }
    for a in 0..n {
        for b in 0..n {
            p.hessian[a][b] = (0..40).map(|k| j[k][a] * j[k][b]).sum::<f64>();
        }
        p.hessian[a][a] += 1e-6;
        p.gradient[a] = 3.0 * r();
        p.x_lower[a] = -0.5 + 0.1 * r();
        p.x_upper[a] = 0.5 + 0.1 * r();
    }
    p.x_lower[5] = 0.1;
    p.x_upper[5] = 0.1;
    for i in 0..m {
        for c in 0..n {
            p.rows[i][c] = r();
        }
        let c = 0.3 * r();
        if i % 4 == 0 {
            p.row_lower[i] = c - 1.0;
            p.row_upper[i] = c + 1.0;
        } else {
            p.row_penalty[i] = 10.0 * (1.5 + r());
            p.row_lower[i] = c - 0.2;
            p.row_upper[i] = c + 0.2;
        }
    }
    p.row_lower[1] = 0.0;
    p.row_upper[1] = 0.0;
    p.row_penalty[1] = 0.0;
}

fn main() {
    solve_allocates_nothing_cold_or_warm();
    println!("qp_alloc: 1 passed, 0 failed");
}

/// Cold, warm and erroring solves under the counting allocator, then the
/// documented sizes.
fn solve_allocates_nothing_cold_or_warm() {
    let mut p = Box::new(QpProblem::<N, M>::zeroed());
    let mut ws = Box::new(QpWorkspace::<N, M>::new());
    let settings = QpSettings::default();
    fill(&mut p, 0x1234_5678_9abc_def1);
    let region = Region::new(GLOBAL);
    let cold = solve(&p, &mut ws, &settings, WarmStart::Cold);
    fill(&mut p, 0x1234_5678_9abc_def2);
    let warm = solve(&p, &mut ws, &settings, WarmStart::FromWorkspace);
    // An erroring solve must not allocate either.
    p.gradient[3] = f64::NAN;
    let bad = solve(&p, &mut ws, &settings, WarmStart::Cold);
    let change = region.change();
    assert_eq!(
        (
            change.allocations,
            change.reallocations,
            change.bytes_allocated
        ),
        (0, 0, 0),
        "solve allocated: {change:?}"
    );
    assert_eq!(cold.map(|s| s.status), Ok(QpStatus::Solved));
    assert_eq!(
        warm.map(|s| (s.status, s.warm_started)),
        Ok((QpStatus::Solved, true))
    );
    assert!(bad.is_err());
    // The documented workspace size is the real one, and so is the
    // 64-bit formula of the docs.
    for (n, m, bytes) in [(40usize, 192usize, 193_944usize), (27, 40, 49_408)] {
        let formula = 8 * (2 * n * n + n * m + 45 * n + 60 * m + 14) + (n + m).div_ceil(8) * 8;
        assert_eq!(formula, bytes);
    }
    assert_eq!(std::mem::size_of::<QpWorkspace<27, 40>>(), 49_408);
    assert_eq!(std::mem::size_of::<QpProblem<40, 192>>(), 79_824);
    assert_eq!(
        std::mem::size_of::<QpWorkspace<40, 192>>(),
        QpWorkspace::<40, 192>::BYTES
    );
    assert_eq!(
        std::mem::size_of::<QpWorkspace<8, 16>>(),
        QpWorkspace::<8, 16>::BYTES
    );
    assert_eq!(
        std::mem::size_of::<QpWorkspace<3, 5>>(),
        QpWorkspace::<3, 5>::BYTES
    );
}
