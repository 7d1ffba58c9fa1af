//! The planner's threads: with two, the SQP runs inside a two-thread rayon
//! pool and each of its evaluation passes over the trajectory's states is
//! split in two halves, one per core ([`planner_core::fork`]). The plan is
//! the same bit for bit with one thread or two; only the time differs.

use planner_core::fork::{Fork, Sequential};

/// Stack of the planning threads: the SQP and checker workspaces are large
/// fixed-size values (built on the stack before they are boxed in debug
/// builds).
pub const PLAN_STACK: usize = 64 << 20;

/// One thread, or a pool of two the solve runs in.
#[derive(Debug)]
pub struct PlanThreads {
    pool: Option<rayon::ThreadPool>,
}

impl PlanThreads {
    /// `threads` 1 (the caller's thread) or 2 (a pool, started here).
    pub fn new(threads: usize) -> Result<Self, String> {
        let pool = match threads {
            1 => None,
            2 => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(2)
                    .stack_size(PLAN_STACK)
                    .thread_name(|i| format!("plan-{i}"))
                    .build()
                    .map_err(|e| format!("cannot start the planning threads: {e}"))?,
            ),
            n => return Err(format!("planner threads: {n} (1 or 2)")),
        };
        Ok(Self { pool })
    }

    /// Threads in use.
    pub fn threads(&self) -> usize {
        if self.pool.is_some() {
            2
        } else {
            1
        }
    }

    /// Runs `solve` with the [`Fork`] to hand the SQP: on the pool (which
    /// blocks this thread until it returns) or here.
    pub fn run<R: Send>(&self, solve: impl FnOnce(&dyn Fork) -> R + Send) -> R {
        match &self.pool {
            Some(pool) => pool.install(|| solve(&RayonJoin)),
            None => solve(&Sequential),
        }
    }
}

/// Both halves as a rayon join: from inside the pool, the second half is
/// queued for the other thread while this one runs the first.
struct RayonJoin;

impl Fork for RayonJoin {
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send)) {
        rayon::join(a, b);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_halves_run_once_with_either_count() {
        for n in [1, 2] {
            let threads = PlanThreads::new(n).unwrap();
            assert_eq!(threads.threads(), n);
            let (mut x, mut y) = (0, 0);
            threads.run(|fork| fork.join(&mut || x += 1, &mut || y += 2));
            assert_eq!((x, y), (1, 2));
        }
    }

    #[test]
    fn other_counts_are_refused_by_name() {
        for n in [0, 3] {
            let e = PlanThreads::new(n).unwrap_err();
            assert!(e.contains("planner threads"), "{e}");
        }
    }
}
