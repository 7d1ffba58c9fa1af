//! The planner's threads on a host with two cores.
//!
//! The SQP splits every evaluation pass over the trajectory's states into
//! two halves and hands them to a [`Fork`] (`planner_core::fork`); the plan
//! is the same bit for bit whichever `Fork` runs them. Start at
//! [`PlanThreads`]: `PlanThreads::new(2)?.run(|fork| sqp::solve_forked(..,
//! fork))`.
//!
//! Why not a thread pool: a pass takes 0.1-0.5 ms and the solve does a QP
//! on one thread between two passes, long enough for an idle pool thread
//! to go to sleep. Waking it again cost about 160 us per pass on the
//! 2-vCPU KVM guests here (an idle vCPU halts, and the host has to
//! schedule it back), so a rayon `join` gained a fifth of the time instead
//! of nearly half. [`SecondCore`] keeps its helper thread running while a
//! solve is in progress: it spins (yielding to other threads on its core
//! every [`YIELD_EVERY`] turns, so the machine's other threads still run)
//! and takes a pass's second half within a microsecond; between solves it
//! parks. On a controller the helper is the thread to pin to the second
//! core.
//!
//! The crate allows `unsafe` code (the workspace denies it by default;
//! planner-core forbids it): handing a borrowed closure to a thread that
//! outlives it needs its lifetime erased, as rayon and `std::thread::scope`
//! do inside, and the scheduling policy is a system call. Every `unsafe`
//! block states why it holds.
#![allow(unsafe_code)]
#![warn(missing_docs)]

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::{self, JoinHandle};

use planner_core::fork::{Fork, Sequential};

/// Stack of a thread that runs whole solves (as `excavator plan` starts
/// one), bytes: the SQP's workspaces are large fixed-size values, and
/// debug builds keep big temporaries on the stack.
pub const PLAN_STACK: usize = 64 << 20;

/// Stack of the helper, bytes. It runs pass halves only, which the
/// solving thread also runs on its own stack (a main thread's 8 MB in the
/// runtime); kept small because under `mlockall(MCL_FUTURE)` a thread's
/// whole stack is locked in memory.
pub const HELPER_STACK: usize = 16 << 20;

/// Spin turns between two `yield_now` calls of a waiting thread.
pub const YIELD_EVERY: u32 = 64;

/// The slot is free.
const IDLE: u8 = 0;
/// A `join` owns the slot and is writing the job.
const CLAIMED: u8 = 1;
/// The job is in the slot for the helper.
const POSTED: u8 = 2;
/// The helper took the job and is running it.
const RUNNING: u8 = 3;
/// The helper has run the job (its panic, if any, is stored).
const DONE: u8 = 4;

/// The second half of a pass, its lifetime erased (see [`SecondCore::join`]).
type Job = *mut (dyn FnMut() + Send + 'static);

/// What the caller's thread and the helper share.
struct Shared {
    state: AtomicU8,
    /// Written by the `join` that moved `state` from `IDLE` to `CLAIMED`,
    /// before it publishes `POSTED` (release). Taken by whoever moves
    /// `state` on from `POSTED` (compare-exchange, acquire): the helper
    /// (to `RUNNING`, then `DONE` with release once it has run it), or the
    /// `join` itself (back to `CLAIMED`) when the helper had not started
    /// it by the time the caller's half was done.
    job: UnsafeCell<Option<Job>>,
    /// The helper spins under `SCHED_IDLE` and runs jobs under
    /// `SCHED_OTHER` (see [`IdlePolicy`]).
    idle_policy: bool,
    /// The panic of the last job, for `join` to resume on its own thread.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    /// Solves in progress: the helper spins while this is above 0.
    sessions: AtomicUsize,
    exit: AtomicBool,
    /// Tests: the helper leaves posted jobs alone (as if descheduled).
    #[cfg(test)]
    hold: AtomicBool,
}

// SAFETY: the only non-`Sync` field, `job`, is accessed by one thread at a
// time, as its comment states: the `state` transitions IDLE -> CLAIMED
// (compare-exchange, acquire) -> POSTED (release) -> RUNNING (helper,
// compare-exchange, acquire) -> DONE (release) -> IDLE (release), or
// POSTED -> CLAIMED (the joining thread, compare-exchange, acquire) ->
// IDLE, hand it from the joining thread to the helper and back, each
// access ordered after the transition that gave that thread the slot. The
// raw pointer it holds is to a `Send` closure.
unsafe impl Sync for Shared {}
// SAFETY: as above; the pointer in `job` is only dereferenced by the helper
// while the `join` that posted it waits, and that closure is `Send`.
unsafe impl Send for Shared {}

/// A helper thread for the second half of every pass, spinning while a
/// solve is in progress ([`SecondCore::session`]) and parked otherwise.
///
/// As a [`Fork`], `join(a, b)` runs `a` on the caller's thread and `b` on
/// the helper, and returns when both have; a panic in either is resumed on
/// the caller's thread after both have finished. When the helper has not
/// started `b` by the time `a` is done (another thread had its core), the
/// caller takes `b` back and runs it itself, so a `join` never waits for a
/// descheduled helper. A `join` that finds the helper busy (another
/// thread's `join`, or a `join` inside a half) runs both halves itself.
///
/// Where the process may (root, or `CAP_SYS_NICE`; probed once at
/// [`SecondCore::start`]), the helper spins under Linux's `SCHED_IDLE`
/// policy and runs each job under `SCHED_OTHER`: a spinning helper then
/// counts as an idle core, so the machine's other threads (the streaming
/// thread, an in-process plant) wake on its core, not on the solver's.
pub struct SecondCore {
    shared: Arc<Shared>,
    helper: Option<JoinHandle<()>>,
}

impl core::fmt::Debug for SecondCore {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("SecondCore")
            .field("sessions", &self.shared.sessions.load(Ordering::Relaxed))
            .finish_non_exhaustive()
    }
}

/// A solve in progress on a [`SecondCore`]: the helper spins until it is
/// dropped.
#[derive(Debug)]
pub struct Session<'a> {
    core: &'a SecondCore,
}

impl Drop for Session<'_> {
    fn drop(&mut self) {
        self.core.shared.sessions.fetch_sub(1, Ordering::AcqRel);
    }
}

impl SecondCore {
    /// Starts the helper thread (`plan-1`, a [`HELPER_STACK`] stack).
    pub fn start() -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: AtomicU8::new(IDLE),
            job: UnsafeCell::new(None),
            idle_policy: IdlePolicy::usable(),
            panic: Mutex::new(None),
            sessions: AtomicUsize::new(0),
            exit: AtomicBool::new(false),
            #[cfg(test)]
            hold: AtomicBool::new(false),
        });
        let theirs = Arc::clone(&shared);
        let helper = thread::Builder::new()
            .name("plan-1".into())
            .stack_size(HELPER_STACK)
            .spawn(move || helper(&theirs))?;
        Ok(Self {
            shared,
            helper: Some(helper),
        })
    }

    /// Keeps the helper spinning until the returned guard is dropped.
    pub fn session(&self) -> Session<'_> {
        self.shared.sessions.fetch_add(1, Ordering::AcqRel);
        self.wake();
        Session { core: self }
    }

    /// Whether the helper spins under `SCHED_IDLE` (the probe at
    /// [`SecondCore::start`] found that it may leave that policy again).
    pub fn spins_idle(&self) -> bool {
        self.shared.idle_policy
    }

    fn wake(&self) {
        if let Some(h) = &self.helper {
            h.thread().unpark();
        }
    }
}

impl Fork for SecondCore {
    fn join(&self, a: &mut (dyn FnMut() + Send), b: &mut (dyn FnMut() + Send)) {
        let s = &*self.shared;
        if s.state
            .compare_exchange(IDLE, CLAIMED, Ordering::Acquire, Ordering::Relaxed)
            .is_err()
        {
            a();
            b();
            return;
        }
        let b: *mut (dyn FnMut() + Send + '_) = b;
        // SAFETY: only the lifetime changes. The helper calls the closure
        // before it stores DONE, and this function does not return or
        // unwind before it has seen DONE (the caller's half runs under
        // `catch_unwind`), so the closure outlives every use of the pointer.
        let job = unsafe { core::mem::transmute::<*mut (dyn FnMut() + Send + '_), Job>(b) };
        // SAFETY: this thread owns the slot (CLAIMED), see `Shared::job`.
        unsafe { *s.job.get() = Some(job) };
        s.state.store(POSTED, Ordering::Release);
        self.wake();
        let ours = panic::catch_unwind(AssertUnwindSafe(a));
        let theirs = if s
            .state
            .compare_exchange(POSTED, CLAIMED, Ordering::Acquire, Ordering::Relaxed)
            .is_ok()
        {
            // The helper never started it: run it here.
            // SAFETY: the compare-exchange gave this thread the slot back.
            let job = unsafe { (*s.job.get()).take() };
            // SAFETY: `job` is `b`, whose borrow this call still holds.
            job.and_then(|job| panic::catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() })).err())
        } else {
            wait_for(|| s.state.load(Ordering::Acquire) == DONE);
            s.panic
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take()
        };
        s.state.store(IDLE, Ordering::Release);
        if let Err(p) = ours {
            panic::resume_unwind(p);
        }
        if let Some(p) = theirs {
            panic::resume_unwind(p);
        }
    }
}

impl Drop for SecondCore {
    fn drop(&mut self) {
        self.shared.exit.store(true, Ordering::Release);
        self.wake();
        if let Some(h) = self.helper.take() {
            // The helper catches the jobs' panics; it cannot end in one.
            let _ = h.join();
        }
    }
}

/// Spins until `ready`, yielding every [`YIELD_EVERY`] turns.
fn wait_for(ready: impl Fn() -> bool) {
    let mut turns = 0u32;
    while !ready() {
        turns = turns.wrapping_add(1);
        if turns % YIELD_EVERY == 0 {
            thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
}

/// The helper's loop: run posted jobs; spin while a session is open; park
/// otherwise; leave on `exit`.
fn helper(s: &Shared) {
    let mut turns = 0u32;
    if s.idle_policy {
        IdlePolicy::Spin.apply();
    }
    loop {
        #[cfg(test)]
        let held = s.hold.load(Ordering::Relaxed);
        #[cfg(not(test))]
        let held = false;
        if !held
            && s.state.load(Ordering::Relaxed) == POSTED
            && s.state
                .compare_exchange(POSTED, RUNNING, Ordering::Acquire, Ordering::Relaxed)
                .is_ok()
        {
            if s.idle_policy {
                IdlePolicy::Work.apply();
            }
            // SAFETY: RUNNING gives the helper the slot, see `Shared::job`.
            let job = unsafe { (*s.job.get()).take() };
            if let Some(job) = job {
                // SAFETY: the posting `join` keeps the closure alive and
                // unused until it sees DONE, stored below.
                let run = panic::catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() }));
                if let Err(p) = run {
                    *s.panic.lock().unwrap_or_else(PoisonError::into_inner) = Some(p);
                }
            }
            s.state.store(DONE, Ordering::Release);
            if s.idle_policy {
                IdlePolicy::Spin.apply();
            }
            turns = 0;
        } else if s.exit.load(Ordering::Acquire) {
            return;
        } else if s.sessions.load(Ordering::Acquire) > 0 {
            turns = turns.wrapping_add(1);
            if turns % YIELD_EVERY == 0 {
                thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        } else {
            // `session` and `join` unpark after they publish, so a wake-up
            // between the checks above and this call is not lost.
            thread::park();
        }
    }
}

/// The helper's scheduling policy: `SCHED_IDLE` while it spins, so that
/// its core counts as idle for the scheduler's wake-up placement, and
/// `SCHED_OTHER` while it runs a job. Linux only; elsewhere a no-op.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum IdlePolicy {
    Spin,
    Work,
}

impl IdlePolicy {
    /// Whether a thread may go to `SCHED_IDLE` and come back: leaving it
    /// needs `CAP_SYS_NICE` or an `RLIMIT_NICE` of 20, so a throwaway
    /// thread tries both ways (a refused return would leave it idle).
    fn usable() -> bool {
        if !cfg!(target_os = "linux") {
            return false;
        }
        thread::Builder::new()
            .name("plan-probe".into())
            .spawn(|| IdlePolicy::Spin.apply() && IdlePolicy::Work.apply())
            .ok()
            .and_then(|h| h.join().ok())
            .unwrap_or(false)
    }

    /// Sets the calling thread's policy; `false` if refused.
    #[cfg(target_os = "linux")]
    fn apply(self) -> bool {
        let policy = match self {
            IdlePolicy::Spin => libc::SCHED_IDLE,
            IdlePolicy::Work => libc::SCHED_OTHER,
        };
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: plain system call on the calling thread (pid 0) with a
        // valid, initialised parameter block.
        unsafe { libc::sched_setscheduler(0, policy, &param) == 0 }
    }

    #[cfg(not(target_os = "linux"))]
    fn apply(self) -> bool {
        false
    }
}

/// One thread or two (the caller's plus a [`SecondCore`]). The solve runs
/// on the caller's thread either way: a thread per solve would cost its
/// stack every time, and under `mlockall` (the runtime's real-time
/// streaming) a [`PLAN_STACK`] stack is locked and faulted in whole, which
/// took longer than the solve.
#[derive(Debug)]
pub struct PlanThreads {
    second: Option<SecondCore>,
}

impl PlanThreads {
    /// `threads` 1 or 2 (the helper is started here); other counts are an
    /// error naming the setting.
    pub fn new(threads: usize) -> Result<Self, String> {
        let second = match threads {
            1 => None,
            2 => Some(
                SecondCore::start()
                    .map_err(|e| format!("cannot start the second planning thread: {e}"))?,
            ),
            n => return Err(format!("planner threads: {n} (1 or 2)")),
        };
        Ok(Self { second })
    }

    /// With two threads, the helper (for its [`SecondCore::spins_idle`]).
    pub fn second_core(&self) -> Option<&SecondCore> {
        self.second.as_ref()
    }

    /// Threads in use.
    pub fn threads(&self) -> usize {
        if self.second.is_some() {
            2
        } else {
            1
        }
    }

    /// Runs `solve` on this thread with the [`Fork`] to hand the SQP (with
    /// two threads, the helper spins until `solve` returns).
    pub fn run<R>(&self, solve: impl FnOnce(&dyn Fork) -> R) -> R {
        match &self.second {
            Some(core) => {
                let _session = core.session();
                solve(core)
            }
            None => solve(&Sequential),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;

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

    #[test]
    fn the_second_half_runs_on_the_helper() {
        let core = SecondCore::start().unwrap();
        let _s = core.session();
        let me = thread::current().id();
        let started = AtomicBool::new(false);
        let mut other = None;
        core.join(
            // Long enough for the helper to take the job (or give up: the
            // caller would then take it back and the assertion fail).
            &mut || {
                let t0 = std::time::Instant::now();
                while !started.load(Ordering::Acquire) && t0.elapsed().as_secs() < 10 {
                    std::hint::spin_loop();
                }
            },
            &mut || {
                started.store(true, Ordering::Release);
                other = Some(thread::current().id());
            },
        );
        assert!(other.is_some_and(|id| id != me), "{other:?} vs {me:?}");
    }

    #[test]
    fn a_second_half_the_helper_has_not_started_is_taken_back() {
        let core = SecondCore::start().unwrap();
        let _s = core.session();
        core.shared.hold.store(true, Ordering::Relaxed);
        let me = thread::current().id();
        let mut other = None;
        core.join(&mut || {}, &mut || other = Some(thread::current().id()));
        assert_eq!(other, Some(me));
        core.shared.hold.store(false, Ordering::Relaxed);
        // And the helper takes the next one as before.
        let mut y = 0;
        core.join(&mut || {}, &mut || y = 1);
        assert_eq!(y, 1);
    }

    #[test]
    fn many_joins_inside_and_outside_sessions_add_up() {
        let core = SecondCore::start().unwrap();
        let sum = AtomicU64::new(0);
        for round in 0..200u64 {
            // Every other round without a session: the helper is woken
            // from its park by the join itself.
            let session = (round % 2 == 0).then(|| core.session());
            let (mut a, mut b) = (0u64, 0u64);
            core.join(&mut || a = (0..round).sum(), &mut || {
                b = (0..round).map(|v| 2 * v).sum()
            });
            sum.fetch_add(a + b, Ordering::Relaxed);
            drop(session);
        }
        let want: u64 = (0..200u64).map(|r| 3 * r * r.saturating_sub(1) / 2).sum();
        assert_eq!(sum.load(Ordering::Relaxed), want);
    }

    #[test]
    fn a_join_inside_a_half_runs_both_its_halves_in_place() {
        let core = SecondCore::start().unwrap();
        let _s = core.session();
        let mut inner = (0, 0);
        let mut outer = 0;
        core.join(
            &mut || core.join(&mut || inner.0 = 1, &mut || inner.1 = 2),
            &mut || outer = 3,
        );
        assert_eq!((inner, outer), ((1, 2), 3));
    }

    #[test]
    fn a_panic_in_either_half_reaches_the_caller_and_the_core_stays_usable() {
        let core = SecondCore::start().unwrap();
        let _s = core.session();
        for helper_panics in [false, true] {
            let mut other_ran = false;
            let r = panic::catch_unwind(AssertUnwindSafe(|| {
                if helper_panics {
                    core.join(&mut || other_ran = true, &mut || panic!("second half"));
                } else {
                    core.join(&mut || panic!("first half"), &mut || other_ran = true);
                }
            }));
            let p = r.unwrap_err();
            let msg = p.downcast_ref::<&str>().copied().unwrap_or("");
            assert_eq!(
                msg,
                if helper_panics {
                    "second half"
                } else {
                    "first half"
                }
            );
            assert!(other_ran, "the other half ran to its end");
            let mut y = 0;
            core.join(&mut || {}, &mut || y = 7);
            assert_eq!(y, 7);
        }
    }

    #[test]
    fn a_panicking_solve_reaches_the_caller_and_the_threads_stay_usable() {
        let threads = PlanThreads::new(2).unwrap();
        let r = panic::catch_unwind(AssertUnwindSafe(|| threads.run(|_| panic!("solve"))));
        assert!(r.is_err());
        let mut x = 0;
        threads.run(|fork| fork.join(&mut || x += 1, &mut || {}));
        assert_eq!(x, 1);
    }
}
