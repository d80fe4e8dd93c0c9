//! Running statistics of a control loop, readable at any time.
//!
//! Invariants: every counter only grows and saturates at `u64::MAX` instead of wrapping.
//! A tick has at most one guard fault (the first that fired: read failure, non-finite,
//! out of range, bad action) and may also have a failed write; `faults` counts ticks
//! with either, so `faults <= nonfinite + out_of_range + read_failures + bad_actions +
//! write_failures`, with equality when no faulted tick also failed its write.

/// Counters and compute-time figures, in clock ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stats {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks on which at least one fault was detected.
    pub faults: u64,
    /// Observations with a NaN or infinite entry.
    pub nonfinite: u64,
    /// Observations with a finite entry outside its bounds.
    pub out_of_range: u64,
    /// Plant reads that failed.
    pub read_failures: u64,
    /// Policy outputs with a non-finite entry.
    pub bad_actions: u64,
    /// Plant writes that failed.
    pub write_failures: u64,
    /// Ticks whose compute time exceeded the period.
    pub overruns: u64,
    /// Ticks that started after their release time plus the allowed jitter.
    pub late: u64,
    /// Release slots skipped because a tick started a whole period or more late.
    pub missed_slots: u64,
    /// Shortest compute time (`u64::MAX` before the first tick).
    pub compute_min: u64,
    /// Longest compute time.
    pub compute_max: u64,
    /// Sum of compute times (saturating), for the mean.
    pub compute_sum: u64,
}

impl Stats {
    /// Statistics before the first tick.
    pub const fn new() -> Self {
        Self {
            ticks: 0,
            faults: 0,
            nonfinite: 0,
            out_of_range: 0,
            read_failures: 0,
            bad_actions: 0,
            write_failures: 0,
            overruns: 0,
            late: 0,
            missed_slots: 0,
            compute_min: u64::MAX,
            compute_max: 0,
            compute_sum: 0,
        }
    }

    /// Mean compute time in clock ticks (0 before the first tick).
    pub fn compute_mean(&self) -> u64 {
        self.compute_sum.checked_div(self.ticks).unwrap_or(0)
    }

    pub(crate) fn record_compute(&mut self, compute: u64) {
        self.compute_min = self.compute_min.min(compute);
        self.compute_max = self.compute_max.max(compute);
        self.compute_sum = self.compute_sum.saturating_add(compute);
    }
}

impl Default for Stats {
    fn default() -> Self {
        Self::new()
    }
}

/// Adds one to a counter without ever wrapping.
pub(crate) fn bump(counter: &mut u64) {
    *counter = counter.saturating_add(1);
}
