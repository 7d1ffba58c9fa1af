//! [`SetOnDrop`]: a flag that says a thread is done, set on every way out
//! of it, unwinding included.
//!
//! The session's threads (the streaming thread, the plant, the candump
//! recorder) run until a stop flag, which the thread that started them sets
//! when it is done. A panic on that thread (a defect) skipped the store, and
//! `std::thread::scope` then waited for the loop threads forever: the session
//! hung instead of ending with the panic. Held across the work, this guard
//! sets the flag however the work ends. Without its setpoints, each valve
//! controller stops its axis on its own setpoint timeout. The other way
//! round, the streaming thread sets `Shared::streaming_ended` with it, so
//! that the cycle loop stops waiting for a thread that has gone.

use std::sync::atomic::{AtomicBool, Ordering};

/// Sets its flag when dropped (see the module doc).
#[must_use = "the flag is set when the guard is dropped"]
pub struct SetOnDrop<'a>(pub &'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::time::Duration;

    #[test]
    fn a_panic_on_the_starting_thread_still_ends_the_loop_thread() {
        // On a thread of its own, so that a hang fails the test instead of
        // hanging it.
        let (done, ended) = mpsc::channel();
        std::thread::spawn(move || {
            let stop = AtomicBool::new(false);
            let unwound = std::panic::catch_unwind(|| {
                std::thread::scope(|s| {
                    s.spawn(|| {
                        while !stop.load(Ordering::Acquire) {
                            std::thread::sleep(Duration::from_millis(1));
                        }
                    });
                    let _stop = SetOnDrop(&stop);
                    panic!("a defect on the starting thread");
                })
            });
            let _ = done.send(unwound.is_err());
        });
        let unwound = ended
            .recv_timeout(Duration::from_secs(20))
            .expect("the scope ends: the guard stopped the loop thread");
        assert!(unwound, "the panic comes out of the scope");
    }
}
