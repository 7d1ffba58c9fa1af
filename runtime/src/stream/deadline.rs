//! Absolute-deadline sleeping and real-time set-up of the streaming thread.
//!
//! [`Deadline`] sleeps to `start + k * period` on `CLOCK_MONOTONIC` with
//! `clock_nanosleep(TIMER_ABSTIME)` (Linux), so a late period does not shift
//! the following ones. [`realtime_setup`] asks for `SCHED_FIFO` and
//! `mlockall`; when the OS refuses (no `CAP_SYS_NICE` / `RLIMIT_MEMLOCK`),
//! it logs a warning and the loop runs with normal priority.
#![allow(unsafe_code)]

/// Monotonic time, ns (`CLOCK_MONOTONIC`).
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the monotonic clock reads `t_ns` (returns at once if past).
/// Interrupted sleeps are resumed.
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be
        // null with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            return;
        }
    }
}

/// Periodic absolute deadlines: period `k` is due at `start + k * period`.
#[derive(Debug, Clone)]
pub struct Deadline {
    start_ns: u64,
    period_ns: u64,
    k: u64,
}

/// What one wait measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// Index of the period that starts now.
    pub period: u64,
    /// When it was due, ns (monotonic).
    pub due_ns: u64,
    /// When the thread actually woke, ns.
    pub woke_ns: u64,
    /// The period's deadline had already passed when the wait began (the
    /// previous period overran).
    pub missed: bool,
}

impl Deadline {
    /// Deadlines every `period_ns`, the first one period after now.
    pub fn new(period_ns: u64) -> Self {
        Self {
            start_ns: now_ns(),
            period_ns: period_ns.max(1),
            k: 0,
        }
    }

    /// Start time, ns (monotonic).
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// Sleeps to the next deadline. A deadline that already passed is not
    /// slept for and is reported as missed; deadlines are never skipped,
    /// so the count of periods stays exact.
    pub fn wait(&mut self) -> Wake {
        self.k += 1;
        let due = self.start_ns + self.k * self.period_ns;
        let missed = now_ns() > due;
        if !missed {
            sleep_until_ns(due);
        }
        Wake {
            period: self.k,
            due_ns: due,
            woke_ns: now_ns(),
            missed,
        }
    }
}

/// What [`realtime_setup`] obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RealtimeStatus {
    /// SCHED_FIFO at this priority (None: normal scheduling).
    pub fifo_priority: Option<u8>,
    /// Memory locked.
    pub memory_locked: bool,
}

/// Asks for SCHED_FIFO at `priority` for the calling thread (0: don't) and
/// locks memory if `lock_memory`; logs a warning for each refusal.
pub fn realtime_setup(priority: u8, lock_memory: bool) -> RealtimeStatus {
    let mut status = RealtimeStatus {
        fifo_priority: None,
        memory_locked: false,
    };
    if priority > 0 {
        let param = libc::sched_param {
            sched_priority: i32::from(priority),
        };
        // SAFETY: pthread_self() is the calling thread; `param` is valid.
        let r =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if r == 0 {
            status.fifo_priority = Some(priority);
            log::info!("streaming thread runs SCHED_FIFO at priority {priority}");
        } else {
            log::warn!(
                "SCHED_FIFO {priority} refused ({}): streaming with normal priority",
                std::io::Error::from_raw_os_error(r)
            );
        }
    }
    if lock_memory {
        // SAFETY: plain syscall with flag arguments.
        let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if r == 0 {
            status.memory_locked = true;
            log::info!("memory locked (mlockall)");
        } else {
            log::warn!(
                "mlockall refused ({}): pages may fault during streaming",
                std::io::Error::last_os_error()
            );
        }
    }
    status
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_are_absolute_and_monotonic() {
        let mut d = Deadline::new(2_000_000);
        let mut last = d.start_ns();
        for k in 1..=5 {
            let w = d.wait();
            assert_eq!(w.period, k);
            assert_eq!(w.due_ns, d.start_ns() + k * 2_000_000);
            assert!(w.woke_ns >= w.due_ns, "woke before the deadline");
            assert!(w.woke_ns > last);
            last = w.woke_ns;
        }
    }

    #[test]
    fn an_overrun_is_reported_as_missed_and_not_skipped() {
        let mut d = Deadline::new(1_000_000);
        std::thread::sleep(std::time::Duration::from_millis(5));
        let w = d.wait();
        assert!(w.missed);
        assert_eq!(w.period, 1);
        assert!(w.woke_ns - w.due_ns >= 4_000_000);
    }
}
