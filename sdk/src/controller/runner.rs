//! A fixed-rate loop with absolute deadlines.
//!
//! Each period's deadline is the start time plus a whole number of
//! periods, so lateness does not accumulate (a relative sleep would drift
//! by the loop's own run time). A tick that ends after the next deadline
//! has missed it; the runner then skips to the next deadline in the future
//! rather than firing a burst of late ticks.

use std::time::Duration;

use crate::clock::monotonic_ns;

/// The loop's clock and sleeping.
#[derive(Debug, Clone)]
pub struct FixedRateRunner {
    period_ns: u64,
    start_ns: u64,
    /// Index of the next tick.
    next: u64,
    missed: u64,
}

/// One tick's timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickTiming {
    /// Tick index.
    pub index: u64,
    /// Its deadline (start of its period), monotonic ns.
    pub deadline_ns: u64,
    /// When it actually started, monotonic ns.
    pub start_ns: u64,
}

impl FixedRateRunner {
    /// A runner with `period`, its first tick due now.
    pub fn new(period: Duration) -> Self {
        FixedRateRunner {
            period_ns: period.as_nanos().max(1) as u64,
            start_ns: monotonic_ns(),
            next: 0,
            missed: 0,
        }
    }

    /// Ticks whose period was overrun, in all.
    pub fn missed_deadlines(&self) -> u64 {
        self.missed
    }

    /// Sleeps until the next tick's deadline and returns its timing.
    pub fn wait(&mut self) -> TickTiming {
        let mut deadline = self.start_ns + self.next * self.period_ns;
        let now = monotonic_ns();
        if now >= deadline + self.period_ns {
            // Overran: count the deadlines passed, resume at the next one.
            let behind = (now - deadline) / self.period_ns;
            self.missed += behind;
            self.next += behind;
            deadline = self.start_ns + self.next * self.period_ns;
        }
        sleep_until(deadline);
        let timing = TickTiming {
            index: self.next,
            deadline_ns: deadline,
            start_ns: monotonic_ns(),
        };
        self.next += 1;
        timing
    }
}

/// Sleeps until the monotonic clock reads `deadline_ns` (absolute: a late
/// wake-up does not push later ticks back).
fn sleep_until(deadline_ns: u64) {
    let ts = rustix::time::Timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as _,
        tv_nsec: (deadline_ns % 1_000_000_000) as _,
    };
    loop {
        match rustix::thread::clock_nanosleep_absolute(rustix::thread::ClockId::Monotonic, &ts) {
            Err(rustix::io::Errno::INTR) => continue,
            _ => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_are_absolute_and_overruns_are_counted() {
        let mut runner = FixedRateRunner::new(Duration::from_millis(2));
        let first = runner.wait();
        for k in 1..5 {
            let t = runner.wait();
            assert_eq!(t.index, k);
            assert_eq!(t.deadline_ns, first.deadline_ns + k * 2_000_000);
            assert!(t.start_ns >= t.deadline_ns);
        }
        assert_eq!(runner.missed_deadlines(), 0);
        // Overrun by three periods or more: at least two deadlines missed.
        std::thread::sleep(Duration::from_millis(7));
        let late = runner.wait();
        assert!(
            runner.missed_deadlines() >= 2,
            "missed {}",
            runner.missed_deadlines()
        );
        assert!(late.deadline_ns > first.deadline_ns + 5 * 2_000_000);
    }
}
