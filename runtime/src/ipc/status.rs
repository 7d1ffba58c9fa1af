//! `StatusPayload`: planner timings, E2E counters and loop timing on `excavator/status`.

use iceoryx2::prelude::ZeroCopySend;

/// Feedback streams with E2E protection (one row of `StatusPayload::e2e` each).
pub const E2E_STREAMS: usize = 8;
/// Counters per stream, indexed by [`e2e`].
pub const E2E_COUNTERS: usize = 7;
/// Bins of the period-error histogram.
pub const JITTER_BINS: usize = 16;

/// Column index into a row of `StatusPayload::e2e` (AUTOSAR E2E check results).
pub mod e2e {
    /// Frame accepted.
    pub const OK: usize = 0;
    /// Same counter as the previous frame.
    pub const REPEATED: usize = 1;
    /// Counter jumped further than allowed.
    pub const WRONG_SEQUENCE: usize = 2;
    /// Counter jumped, frames lost but within tolerance.
    pub const LOST: usize = 3;
    /// CRC mismatch.
    pub const CRC_ERROR: usize = 4;
    /// No frame within the timeout.
    pub const TIMEOUT: usize = 5;
    /// No new frame this period, not yet a timeout.
    pub const NO_NEW_DATA: usize = 6;
    /// Names indexed by column.
    pub const NAMES: [&str; 7] = [
        "ok",
        "repeated",
        "wrong_sequence",
        "lost",
        "crc_error",
        "timeout",
        "no_new_data",
    ];
}

/// The histogram bin of a period error of `error_us` microseconds (absolute
/// value taken): bin 0 is [0, 1) us, bin i is [2^(i-1), 2^i) us, bin 15 is
/// everything from 2^14 us = 16.384 ms up (NaN lands there too).
pub fn jitter_bin(error_us: f64) -> usize {
    let e = error_us.abs();
    let mut bin = 0;
    let mut edge = 1.0;
    while bin < JITTER_BINS - 1 && e >= edge {
        bin += 1;
        edge *= 2.0;
    }
    if e.is_nan() {
        JITTER_BINS - 1
    } else {
        bin
    }
}

/// Slow-rate health summary; size 720 bytes, alignment 8.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("excavator::StatusPayload")]
pub struct StatusPayload {
    /// @0 u64: publisher's sequence number, +1 per sample.
    pub sequence: u64,
    /// @8 u64: cold-started plans so far (one attempt each; retries are
    /// `retried_plans`).
    pub cold_plans: u64,
    /// @16 u64: warm-started plans so far.
    pub warm_plans: u64,
    /// @24 [u64; 3]: cold plan time last, mean, max, us.
    pub cold_plan_time_us: [u64; 3],
    /// @48 [u64; 3]: warm plan time last, mean, max, us.
    pub warm_plan_time_us: [u64; 3],
    /// @72 [[u64; 7]; 8]: E2E counters, row = feedback stream, column = [`e2e`].
    pub e2e: [[u64; E2E_COUNTERS]; E2E_STREAMS],
    /// @520 u64: streaming periods that missed their deadline.
    pub deadline_misses: u64,
    /// @528 u64: streaming periods measured (sum of the histogram).
    pub periods: u64,
    /// @536 [u64; 16]: period-error histogram, bins as in [`jitter_bin`].
    pub jitter_histogram: [u64; JITTER_BINS],
    /// @664 f64: median absolute period error, us.
    pub period_error_p50_us: f64,
    /// @672 f64: 99th-percentile absolute period error, us.
    pub period_error_p99_us: f64,
    /// @680 f64: largest absolute period error, us.
    pub period_error_max_us: f64,
    /// @688 u64: plans that took a second attempt (the cold retry after a
    /// failed warm start, a hold's second cold replan).
    pub retried_plans: u64,
    /// @696 [u64; 3]: their planning time (both attempts) last, mean, max, us.
    pub retried_plan_time_us: [u64; 3],
}

impl super::Topic for StatusPayload {
    fn service(names: &super::ServiceNames) -> &str {
        &names.status
    }
    fn sequence(&self) -> u64 {
        self.sequence
    }
}

const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<StatusPayload>() == 720);
    assert!(align_of::<StatusPayload>() == 8);
    assert!(offset_of!(StatusPayload, sequence) == 0);
    assert!(offset_of!(StatusPayload, cold_plans) == 8);
    assert!(offset_of!(StatusPayload, warm_plans) == 16);
    assert!(offset_of!(StatusPayload, cold_plan_time_us) == 24);
    assert!(offset_of!(StatusPayload, warm_plan_time_us) == 48);
    assert!(offset_of!(StatusPayload, e2e) == 72);
    assert!(offset_of!(StatusPayload, deadline_misses) == 520);
    assert!(offset_of!(StatusPayload, periods) == 528);
    assert!(offset_of!(StatusPayload, jitter_histogram) == 536);
    assert!(offset_of!(StatusPayload, period_error_p50_us) == 664);
    assert!(offset_of!(StatusPayload, period_error_p99_us) == 672);
    assert!(offset_of!(StatusPayload, period_error_max_us) == 680);
    assert!(offset_of!(StatusPayload, retried_plans) == 688);
    assert!(offset_of!(StatusPayload, retried_plan_time_us) == 696);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_bins_are_log_spaced() {
        assert_eq!(jitter_bin(0.0), 0);
        assert_eq!(jitter_bin(0.99), 0);
        assert_eq!(jitter_bin(1.0), 1);
        assert_eq!(jitter_bin(-1.5), 1);
        assert_eq!(jitter_bin(2.0), 2);
        assert_eq!(jitter_bin(1000.0), 10);
        assert_eq!(jitter_bin(16_383.0), 14);
        assert_eq!(jitter_bin(16_384.0), 15);
        assert_eq!(jitter_bin(1e9), 15);
        assert_eq!(jitter_bin(f64::NAN), 15);
    }
}
