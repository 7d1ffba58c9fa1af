//! Two independent halves of a computation at once, where the platform has
//! a second core. The planner is `no_std` and starts no threads: the caller
//! brings the [`Fork`], as it brings the [`crate::sqp::Clock`].
//!
//! The SQP splits each evaluation pass over the trajectory's states into two
//! halves (see `sqp::rows`). The split and the order in which the halves'
//! sums are merged do not depend on the `Fork`, so [`Sequential`] and a
//! threaded implementation give the same plans bit for bit. On a host,
//! the crate `plan-threads` has the one the runtime uses (a helper thread
//! that spins while a solve runs).

/// Runs two closures, possibly at the same time.
pub trait Fork {
    /// Runs `a` and `b` and returns once both have returned; `b` may run on
    /// another thread while `a` runs on this one. Each runs exactly once.
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send));
}

/// One thread: `a`, then `b`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Sequential;

impl Fork for Sequential {
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send)) {
        a();
        b();
    }
}
