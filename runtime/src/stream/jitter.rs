//! Period statistics of the streaming loop: deadline misses, the period
//! error (actual period minus nominal) as the log-spaced histogram of
//! `StatusPayload` and as a 1 us-resolution histogram for p50 / p99 / max.
//! Fixed storage, allocated once; `record` never allocates.

use crate::ipc::{jitter_bin, JITTER_BINS};

/// Period errors up to this many us are binned at 1 us; larger ones go to
/// the last bin (the maximum is still exact).
pub const FINE_BINS: usize = 20_000;

/// Period statistics.
#[derive(Debug, Clone)]
pub struct JitterStats {
    fine: Box<[u32; FINE_BINS]>,
    coarse: [u64; JITTER_BINS],
    periods: u64,
    misses: u64,
    max_us: f64,
    last_woke_ns: Option<u64>,
    period_ns: u64,
}

impl JitterStats {
    /// Statistics for a nominal period of `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        Self {
            fine: Box::new([0; FINE_BINS]),
            coarse: [0; JITTER_BINS],
            periods: 0,
            misses: 0,
            max_us: 0.0,
            last_woke_ns: None,
            period_ns,
        }
    }

    /// Records one wake-up at `woke_ns`; `missed` counts a deadline miss.
    /// The first wake-up only starts the measurement.
    pub fn record(&mut self, woke_ns: u64, missed: bool) {
        if missed {
            self.misses += 1;
        }
        if let Some(last) = self.last_woke_ns {
            let actual = woke_ns.saturating_sub(last) as f64;
            let err_us = ((actual - self.period_ns as f64) / 1e3).abs();
            self.add_error_us(err_us);
        }
        self.last_woke_ns = Some(woke_ns);
    }

    /// Adds one absolute period error, us.
    pub fn add_error_us(&mut self, err_us: f64) {
        let e = if err_us.is_finite() {
            err_us.abs()
        } else {
            f64::MAX
        };
        self.periods += 1;
        self.coarse[jitter_bin(e)] += 1;
        let i = (e as usize).min(FINE_BINS - 1);
        self.fine[i] = self.fine[i].saturating_add(1);
        if e > self.max_us {
            self.max_us = e;
        }
    }

    /// Periods measured.
    pub fn periods(&self) -> u64 {
        self.periods
    }

    /// Deadline misses.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// The log-spaced histogram of `StatusPayload::jitter_histogram`.
    pub fn histogram(&self) -> [u64; JITTER_BINS] {
        self.coarse
    }

    /// Largest period error, us.
    pub fn max_us(&self) -> f64 {
        self.max_us
    }

    /// The `p`-quantile (0..=1) of the period error, us: the upper edge of
    /// its 1 us bin, but never above the largest error recorded (a report
    /// must not show p99 > max); 0 with no data.
    pub fn quantile_us(&self, p: f64) -> f64 {
        if self.periods == 0 {
            return 0.0;
        }
        let rank = ((p.clamp(0.0, 1.0) * self.periods as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in self.fine.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                return if i == FINE_BINS - 1 {
                    self.max_us
                } else {
                    ((i + 1) as f64).min(self.max_us)
                };
            }
        }
        self.max_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_from_wakeups() {
        let mut s = JitterStats::new(10_000_000);
        s.record(0, false);
        s.record(10_000_000, false); // exact: 0 us
        s.record(20_050_000, true); // 50 us late
        s.record(30_000_000, false); // 50 us early
        assert_eq!(s.periods(), 3);
        assert_eq!(s.misses(), 1);
        assert_eq!(s.max_us(), 50.0);
        let h = s.histogram();
        assert_eq!(h[0], 1);
        assert_eq!(h[jitter_bin(50.0)], 2);
    }

    #[test]
    fn quantiles() {
        let mut s = JitterStats::new(1_000_000);
        for i in 0..100 {
            s.add_error_us(i as f64);
        }
        assert_eq!(s.quantile_us(0.5), 50.0);
        assert_eq!(s.quantile_us(0.99), 99.0);
        // The bin's upper edge would be 100: capped at the largest error.
        assert_eq!(s.quantile_us(1.0), 99.0);
        let mut one = JitterStats::new(1_000_000);
        one.add_error_us(57.397);
        assert_eq!(one.quantile_us(0.5), 57.397);
        s.add_error_us(1e6);
        assert_eq!(s.quantile_us(1.0), 1e6);
        assert_eq!(JitterStats::new(1).quantile_us(0.5), 0.0);
    }
}
